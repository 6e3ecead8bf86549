"""The bad-input catalogue: every case runs through ``bevtraj.cli.main`` in-process.

Each case asserts the exit code (2 for an error, 0 where the input is skipped with a warning),
that stderr has exactly one ``bevtraj COMMAND: error: ...`` line and no traceback, that the line
names the culprit (file / key / value: the ``expect`` strings), and that nothing was written
outside the case's output folder ``{out}`` (the inputs are unchanged too). Cases marked ``early``
must be refused before any work starts: the functions that do the work (evaluate, predict, fit,
pretrain, world generation) are replaced by ones that fail the case if they are reached.

Command lines are templates formatted with the inputs of conftest.py (``{sn}``, ``{traj_ckpt}``...),
``{out}`` (an empty output folder) and ``{tmp}`` (the case's own folder).
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from bevtraj.cli import main


@dataclass(frozen=True)
class Case:
    """One bad input: the command line, what its one message line must contain, and how it ends."""

    id: str
    command: str
    expect: tuple[str, ...]
    early: bool = False
    code: int = 2
    fixtures: tuple[str, ...] = ()

    @property
    def kind(self) -> str:
        return "error" if self.code else "warning"


EVAL = "evaluate --no-progress --model cv --split mini_val --source"
SN = f"{EVAL} scenarionet --root {{sn}}"
SIM = f"{EVAL} sim --root {{out}}/sim --source-option config=tiny"
AV2 = "evaluate --no-progress --model cv --split val --source av2 --root {av2}"
NUSC = "evaluate --no-progress --model cv --split mini_val --source nuscenes --root {tmp}/nowhere"
PRED = "predict --no-progress --checkpoint {traj_ckpt} --out {out}/p.npz"
TRAIN = "train tiny train.out_dir={out}/runs train.progress_bar=false"
TRAIN_SN = f"{TRAIN} data.source=scenarionet data.root={{sn}}"
PRETRAIN = "pretrain --source sim --source-option config=tiny --out {out}/enc.ckpt"
PREVIEW = "sim preview --preset tiny --out {out}/p.png"
GENERATE = "sim generate --preset tiny --root {out}/world --train 1 --val 1 --test 1"


def case(id: str, command: str, *expect: str, **kwargs: object) -> Case:
    return Case(id, command, expect, **kwargs)  # type: ignore[arg-type]


COMMAND_LINE = [
    case("unknown-command", "frobnicate", "invalid choice: 'frobnicate'", early=True),
    case("evaluate-unknown-flag", f"{SN} --bogus", "unrecognized arguments: --bogus", early=True),
    case("evaluate-batch-size-0", f"{SN} --batch-size 0", "--batch-size", "must be >= 1, got 0", early=True),
    case("evaluate-batch-size-abc", f"{SN} --batch-size abc", "--batch-size", "'abc'", early=True),
    case("evaluate-num-workers-negative", f"{SN} --num-workers -1", "--num-workers", "got -1", early=True),
    case(
        "evaluate-device-banana", f"{SN} --device banana", "--device", "'banana' is not a device", early=True
    ),
    case(
        "evaluate-device-cuda", f"{SN} --device cuda", "--device", "cuda: CUDA is not available", early=True
    ),
    case("evaluate-device-cuda-index", f"{SN} --device cuda:7", "--device", "cuda:7: CUDA", early=True),
    case("evaluate-device-meta", f"{SN} --device meta", "--device", "'meta'", "not supported", early=True),
    case("evaluate-protocol", f"{SN} --protocol bogus", "--protocol", "invalid choice: 'bogus'", early=True),
    case(
        "evaluate-top-mode-bogus",
        f"{SN} --top-mode median",
        "--top-mode",
        "invalid choice: 'median'",
        early=True,
    ),
    case(
        "evaluate-top-mode-without-checkpoint",
        f"{SN} --top-mode probability",
        "--top-mode",
        "--checkpoint",
        early=True,
    ),
    case("evaluate-source", f"{EVAL} bogus", "--source", "invalid choice: 'bogus'", early=True),
    case("evaluate-unknown-model", f"{SN.replace('cv', 'xx')}", "unknown --model 'xx'", early=True),
    case(
        "evaluate-missing-split",
        "evaluate --source scenarionet --root {sn} --model cv",
        "--split",
        early=True,
    ),
    case(
        "evaluate-checkpoint-model-without-file", f"{SN} --model checkpoint", "--checkpoint CKPT", early=True
    ),
    case("predict-batch-size-0", f"{PRED} --batch-size 0", "--batch-size", "got 0", early=True),
    case("predict-max-samples-0", f"{PRED} --max-samples 0", "--max-samples", "got 0", early=True),
    case("predict-device-banana", f"{PRED} --device banana", "--device", "'banana'", early=True),
    case("predict-device-cuda", f"{PRED} --device cuda", "--device", "CUDA is not available", early=True),
    case("predict-no-checkpoint", "predict --out {out}/p.npz", "--checkpoint", early=True),
    case("pretrain-epochs-0", f"{PRETRAIN} --epochs 0", "--epochs", "got 0", early=True),
    case("pretrain-batch-size-0", f"{PRETRAIN} --batch-size 0", "--batch-size", "got 0", early=True),
    case("pretrain-lr-0", f"{PRETRAIN} --lr 0", "--lr", "> 0, got 0", early=True),
    case("pretrain-lr-nan", f"{PRETRAIN} --lr nan", "--lr", "got nan", early=True),
    case("pretrain-max-frames-0", f"{PRETRAIN} --max-frames 0", "--max-frames", "got 0", early=True),
    case("pretrain-cache-size-0", f"{PRETRAIN} --cache-size 0", "--cache-size", "got 0", early=True),
    case("pretrain-num-workers-negative", f"{PRETRAIN} --num-workers -1", "--num-workers", early=True),
    case(
        "pretrain-device-cuda", f"{PRETRAIN} --device cuda", "--device", "CUDA is not available", early=True
    ),
    case("pretrain-mode", f"{PRETRAIN} --mode bogus", "--mode", "'bogus'", early=True),
    case("pretrain-source", "pretrain --source bogus --out {out}/e.ckpt", "--source", "'bogus'", early=True),
    case("preview-seed-negative", f"{PREVIEW} --seed -1", "--seed", "got -1", early=True),
    case("preview-layout", f"{PREVIEW} --layout X", "--layout", "invalid choice: 'X'", early=True),
    case("preview-preset", "sim preview --preset X --out {out}/p.png", "--preset", "'X'", early=True),
    case("preview-step-negative", f"{PREVIEW} --step -3", "--step", "got -3", early=True),
    case("preview-step-beyond", f"{PREVIEW} --step 99999", "--step 99999", "outside 0..", early=True),
    case("generate-train-negative", f"{GENERATE} --train -5", "--train", "got -5", early=True),
    case("generate-workers-0", f"{GENERATE} --workers 0", "--workers", "got 0", early=True),
    case("generate-val-abc", f"{GENERATE} --val abc", "--val", "'abc'", early=True),
    case("generate-preset", "sim generate --preset X --root {out}/w", "--preset", "'X'", early=True),
]

OUTPUT_PATHS = [
    case(
        "evaluate-json-under-a-file", f"{SN} --json {{file}}/r.json", "--json", "{file} is a file", early=True
    ),
    case("evaluate-json-is-a-folder", f"{SN} --json {{out}}", "--json {out}", "is a folder", early=True),
    case(
        "predict-out-is-a-folder", "predict --checkpoint {traj_ckpt} --out {out}", "--out {out}", early=True
    ),
    case(
        "predict-out-under-a-file",
        f"{PRED.split('--out')[0]} --out {{file}}/p.npz",
        "{file} is a",
        early=True,
    ),
    case("predict-out-suffix", f"{PRED.split('--out')[0]} --out {{out}}/p.txt", "--out", ".npz", early=True),
    case("pretrain-out-is-a-folder", "pretrain --out {out}", "--out {out}", early=True),
    case("pretrain-out-suffix", "pretrain --out {out}/enc.txt", "--out", ".ckpt", early=True),
    case("pretrain-out-exists", "pretrain --out {pretrained}", "{pretrained}", "--overwrite", early=True),
    case("preview-out-suffix", "sim preview --out {out}/p.txt", "--out", ".png", early=True),
    case("preview-out-folder-name", "sim preview --out {out}/preview", "{out}/preview", ".png", early=True),
    case("preview-out-under-a-file", "sim preview --out {file}/p.png", "{file} is a file", early=True),
    case("generate-root-is-a-file", "sim generate --root {file}", "--root {file}", "is a file", early=True),
    case(
        "train-out-dir-under-a-file", "train tiny train.out_dir={file}/runs", "{file} is a file", early=True
    ),
    case(
        "train-earlier-run-folder",
        "train tiny train.out_dir={earlier_runs} train.name=run",
        "{earlier_runs}/run",
        "last.ckpt",
        "train.resume=last",
        "train.overwrite=true",
        early=True,
    ),
]

SOURCE_OPTIONS = [
    case(
        "option-without-equals", f"{SN} --source-option include_ego", "KEY=VALUE", "'include_ego'", early=True
    ),
    case("option-unknown", f"{SN} --source-option bogus=1", "no option 'bogus'", "include_ego", early=True),
    case("option-root", f"{SN} --source-option root=/x", "root=/x", "--root", early=True),
    case("option-name", f"{SN} --source-option name=x", "no option 'name'", early=True),
    case("option-bool-nope", f"{SN} --source-option include_ego=nope", "include_ego='nope'", "true or false"),
    case("option-bool-number", f"{SN} --source-option include_ego=1", "include_ego=1", "true or false"),
    case("option-float-abc", f"{SN} --source-option min_moving_distance=abc", "min_moving_distance='abc'"),
    case(
        "option-float-negative",
        f"{SN} --source-option min_moving_distance=-1",
        "min_moving_distance=-1",
        ">= 0",
    ),
    case("option-float-inf", f"{SN} --source-option min_moving_distance=.inf", "min_moving_distance=inf"),
    case("option-types-unknown", f"{SN} --source-option types=TRUCK", "types='TRUCK'", "PEDESTRIAN"),
    case("option-types-empty", f"{SN} --source-option types=[]", "types=[]", "at least one"),
    case("option-stride-0", f"{SN} --source-option stride=0", "stride=0", ">= 1"),
    case("option-stride-float", f"{SN} --source-option stride=1.5", "stride=1.5", "integer"),
    case("option-min-past-valid", f"{SN} --source-option min_past_valid=99", "min_past_valid=99", "1..21"),
    case("option-av2-sweeps", f"{AV2} --source-option sweeps=-1", "av2 option sweeps=-1", ">= 0"),
    case("option-av2-default-split", f"{AV2} --source-option default_split=x", "default_split='x'", "train"),
    case("option-av2-image-size", f"{AV2} --source-option image_size=[0,5]", "image_size=0", ">= 1"),
    case("option-av2-rules-field", f"{AV2} --source-option rules.bogus=1", "rules has no field", "first_now"),
    case("option-av2-rules-stride", f"{AV2} --source-option rules.stride=0", "rules.stride=0", ">= 1"),
    case(
        "option-av2-rules-fraction", f"{AV2} --source-option rules.min_seen_fraction=2", "min_seen_fraction=2"
    ),
    case(
        "option-sim-preset", f"{EVAL} sim --root {{out}}/sim --source-option config=bogus", "'bogus'", "tiny"
    ),
    case("option-sim-config-key", f"{EVAL} sim --source-option config.bogus=1", "bogus", "WorldConfig"),
    case("option-sim-workers", f"{SIM} --source-option workers=0", "sim option workers=0", ">= 1"),
    case("option-sim-scenes", f"{SIM} --source-option num_scenes.val=-1", "num_scenes.val=-1", "0..999999"),
    case("option-sim-split", f"{SIM} --source-option num_scenes.bogus=1", "unknown split 'bogus'"),
    case("option-nuscenes-version", f"{NUSC} --source-option version=v2", "version='v2'", "v1.0-mini"),
    case("option-nuscenes-sweeps", f"{NUSC} --source-option sweeps=-2", "nuscenes option sweeps=-2"),
    case("option-nuscenes-cameras", f"{NUSC} --source-option cameras=maybe", "cameras='maybe'"),
]

DATA = [
    case("scenarionet-root-missing", f"{EVAL} scenarionet --root {{tmp}}/nope", "{tmp}/nope does not exist"),
    case("scenarionet-root-is-a-file", f"{EVAL} scenarionet --root {{file}}", "{file} is not a folder"),
    case("scenarionet-no-root", f"{EVAL} scenarionet", "source 'scenarionet' needs --root"),
    case(
        "scenarionet-no-pickles",
        f"{EVAL} scenarionet --root {{sn_empty}}",
        "{sn_empty}",
        "no scenario pickles",
    ),
    case("scenarionet-unknown-split", f"{SN.replace('mini_val', 'bogus')}", "no split 'bogus'", "mini_val"),
    case("scenarionet-random-bytes", f"{EVAL} scenarionet --root {{sn_random}}", "{sn_random}/sd_", "pickle"),
    case("scenarionet-evil-pickle", f"{EVAL} scenarionet --root {{sn_evil}}", "{sn_evil}/sd_", "system"),
    case(
        "scenarionet-not-a-dict",
        f"{EVAL} scenarionet --root {{sn_list}}",
        "{sn_list}/sd_",
        "not a ScenarioNet",
    ),
    case(
        "scenarionet-not-10hz", f"{EVAL} scenarionet --root {{sn_slow}}", "{sn_slow}/sd_", "sample_rate 0.5"
    ),
    case(
        "scenarionet-no-ego", f"{EVAL} scenarionet --root {{sn_noego}}", "{sn_noego}/sd_", "sdc_id='nobody'"
    ),
    case(
        "scenarionet-position-1e308",
        f"{EVAL} scenarionet --root {{sn_huge}}",
        "{sn_huge}/sd_",
        "'car'",
        "1e+308",
    ),
    case(
        "scenarionet-mapping-outside",
        f"{EVAL} scenarionet --root {{sn_mapping}}",
        "dataset_mapping.pkl",
        "outside",
    ),
    case(
        "scenarionet-truncated-in-named-split",
        f"{EVAL} scenarionet --root {{sn_trunc}}",
        "skipped 1 of 2 scenes",
        "{sn_trunc}/sd_nuscenes_v1.0-mini_scene-0103.pkl",
        "truncated",
        code=0,
    ),
    case("av2-root-missing", f"{AV2.replace('{av2}', '{tmp}/nope')}", "{tmp}/nope", "not found"),
    case("av2-no-logs", f"{AV2.replace('{av2}', '{av2_empty}')}", "{av2_empty}", "no AV2 log folders"),
    case("av2-unknown-split", f"{AV2} --split mini_val", "no split 'mini_val'", "train, val, test, all"),
    case("nuscenes-no-tables", NUSC, "{tmp}/nowhere/v1.0-mini", "not found", fixtures=("nuscenes_devkit",)),
    case(
        "nuscenes-annotation-without-translation",
        f"{NUSC.replace('{tmp}/nowhere', '{nuscenes_no_translation}')} --split mini_train",
        "sample_annotation.json",
        "'translation'",
        fixtures=("nuscenes_no_translation",),
    ),
    case("sim-unknown-split", SIM, "no split 'mini_val'", "train, val, test"),
]

CHECKPOINTS = [
    case(
        "evaluate-checkpoint-missing", "evaluate --checkpoint {tmp}/no.ckpt", "{tmp}/no.ckpt", "no such file"
    ),
    case("evaluate-checkpoint-empty", "evaluate --checkpoint {empty_ckpt}", "{empty_ckpt}", "empty"),
    case(
        "evaluate-checkpoint-truncated",
        "evaluate --checkpoint {truncated_ckpt}",
        "{truncated_ckpt}",
        "truncated",
    ),
    case("evaluate-checkpoint-random", "evaluate --checkpoint {random_ckpt}", "{random_ckpt}", "corrupt"),
    case("evaluate-checkpoint-list", "evaluate --checkpoint {list_ckpt}", "{list_ckpt}", "no 'state_dict'"),
    case(
        "evaluate-checkpoint-no-state", "evaluate --checkpoint {nostate_ckpt}", "{nostate_ckpt}", "state_dict"
    ),
    case(
        "evaluate-checkpoint-no-config",
        "evaluate --checkpoint {noconfig_ckpt}",
        "{noconfig_ckpt}",
        "bevtraj config",
    ),
    case("evaluate-checkpoint-evil", "evaluate --checkpoint {evil_ckpt}", "{evil_ckpt}", "not a checkpoint"),
    case(
        "evaluate-checkpoint-bad-config",
        "evaluate --checkpoint {badconfig_ckpt}",
        "{badconfig_ckpt}",
        "bogus_key",
    ),
    case(
        "evaluate-checkpoint-other-num-modes",
        "evaluate --no-progress --checkpoint {modes_ckpt}",
        "{modes_ckpt}",
        "has shape (4",
        "needs (6",
    ),
    case(
        "predict-checkpoint-missing", "predict --checkpoint {tmp}/no.ckpt --out {out}/p.npz", "no such file"
    ),
    case(
        "predict-checkpoint-truncated", "predict --checkpoint {truncated_ckpt} --out {out}/p.npz", "truncated"
    ),
    case(
        "predict-checkpoint-other-num-modes",
        "predict --no-progress --checkpoint {modes_ckpt} --out {out}/p.npz",
        "{modes_ckpt}",
        "has shape (4",
    ),
    case(
        "evaluate-fused-checkpoint-without-sensors",
        "evaluate --no-progress --checkpoint {fused_ckpt}",
        "scenarionet/mini_val",
        "the model reads lidar + cameras",
        "without lidar",
    ),
    case(
        "evaluate-fused-checkpoint-on-av2-log",
        "evaluate --no-progress --checkpoint {fused_ckpt} --source av2 --root {av2} --split val",
        "av2/val",
        "lidar + cameras",
        "without cameras",
    ),
    case(
        "evaluate-fused-checkpoint-on-av2-fixtures",
        "evaluate --no-progress --checkpoint {fused_ckpt} --source av2 --root {av2_root} --split val",
        "av2/val: none of its 400 windows",
        "400 without lidar, 400 without cameras",
        fixtures=("av2_root",),
    ),
    case(
        "evaluate-fused-checkpoint-on-nuscenes-keyframe",
        "evaluate --no-progress --checkpoint {fused_ckpt} --source nuscenes --root {nuscenes_keyframe} "
        "--split mini_train",
        "nuscenes/mini_train: none of its 32 windows",
        "32 without lidar, 32 without cameras",
        fixtures=("nuscenes_keyframe",),
    ),
    case(
        "predict-fused-checkpoint-without-sensors",
        "predict --no-progress --checkpoint {fused_ckpt} --out {out}/p.npz",
        "scenarionet/mini_val",
        "lidar + cameras",
    ),
    case("train-resume-missing", f"{TRAIN} train.resume={{tmp}}/no.ckpt", "{tmp}/no.ckpt", "no such file"),
    case("train-resume-random", f"{TRAIN} train.resume={{random_ckpt}}", "{random_ckpt}", "corrupt"),
    case("train-sensor-init-missing", f"{TRAIN} train.sensor_init={{tmp}}/no.ckpt", "{tmp}/no.ckpt"),
    case(
        "train-sensor-init-random", f"{TRAIN} train.sensor_init={{random_ckpt}}", "{random_ckpt}", "corrupt"
    ),
]

CONFIGS = [
    case("train-unknown-config", "train nosuchconfig", "'nosuchconfig'", "tiny", early=True),
    case("train-config-not-yaml", "train {bad_yaml}", "{bad_yaml}", "not valid YAML", early=True),
    case("train-config-file-missing", "train {tmp}/none.yaml", "{tmp}/none.yaml", "not found", early=True),
    case("train-unknown-key", f"{TRAIN} train.max_epoch=2", "max_epoch", early=True),
    case("train-wrong-type", f"{TRAIN} optim.lr=fast", "optim.lr", early=True),
    case(
        "train-override-without-equals",
        f"{TRAIN} train.max_epochs",
        "'train.max_epochs'",
        "key=value",
        early=True,
    ),
    case("train-batch-size-0", f"{TRAIN} data.batch_size=0", "data.batch_size must be >= 1", early=True),
    case("train-devices", f"{TRAIN} train.devices=abc", "train.devices", "'abc'", early=True),
    case(
        "train-gpu-without-cuda",
        f"{TRAIN} train.accelerator=gpu",
        "train.accelerator=gpu",
        "CUDA",
        early=True,
    ),
    case("train-strategy", f"{TRAIN} train.strategy=bogus", "train.strategy", "'bogus'", early=True),
    case("train-unknown-source", f"{TRAIN} data.source=bogus", "unknown source 'bogus'"),
    case("train-source-without-root", f"{TRAIN} data.source=scenarionet", "data.root", early=True),
    case("train-source-option", f"{TRAIN_SN} data.options.bogus=1", "no option 'bogus'"),
    case("train-source-option-value", f"{TRAIN_SN} data.options.stride=0", "stride=0", ">= 1"),
    case("train-source-option-root", f"{TRAIN_SN} data.options.root=/x", "data.options.root", early=True),
    case("train-split", f"{TRAIN_SN} data.train_split=bogus", "no split 'bogus'"),
    case(
        "train-fused-model-without-sensors",
        f"{TRAIN_SN} data.train_split=mini_val data.val_split=mini_val train.num_sanity_val_steps=0",
        "scenarionet/mini_val",
        "the model reads lidar + cameras",
    ),
    case("pretrain-encoder-override", f"{PRETRAIN} camera.depth_step=abc", "camera.depth_step", early=True),
    case(
        "pretrain-av2-without-labels",
        "pretrain --source av2 --root {av2} --train-split val --val-split val --mode lidar "
        "--out {out}/e.ckpt",
        "av2/val",
        "lidar + bev_labels",
        "without bev_labels",
    ),
    case("demo-unknown-config", "demo --config nosuchconfig --out {out}/demo", "'nosuchconfig'", early=True),
    case(
        "demo-pretrain-epochs-0",
        "demo --pretrain-epochs 0 --out {out}/demo",
        "--pretrain-epochs",
        "got 0",
        early=True,
    ),
    case("demo-plots-negative", "demo --plots -1 --out {out}/demo", "--plots", "got -1", early=True),
]

CATALOGUE = [*COMMAND_LINE, *OUTPUT_PATHS, *SOURCE_OPTIONS, *DATA, *CHECKPOINTS, *CONFIGS]


def test_catalogue_is_large_and_unique() -> None:
    ids = [c.id for c in CATALOGUE]
    assert len(ids) == len(set(ids))
    assert len(CATALOGUE) >= 60


class WorkStarted(AssertionError):
    """Raised when a case that must be refused up front reached the real work."""


def _forbid_work(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise WorkStarted("the work started before the bad input was refused")

    targets = {
        "bevtraj.eval.evaluate": ("evaluate",),
        "bevtraj.train.predictor": ("write_predictions",),
        "bevtraj.train.trainer": ("build_model", "build_datamodule", "build_trainer"),
        "bevtraj.train.pretrain": ("pretrain", "frame_loader"),
        "bevtraj.sim.world": ("build_world",),
        "bevtraj.data.sources.sim.scene": ("build_world",),
    }
    # Import them all first: a module first imported while another is patched would bind the stub
    # by its `from ... import`, and monkeypatch would later "restore" the stub.
    for module in targets:
        importlib.import_module(module)
    for module, names in targets.items():
        for name in names:
            monkeypatch.setattr(f"{module}.{name}", refuse)
    monkeypatch.setattr("bevtraj.data.sources.sim.source.SimSource.ensure", refuse)


def _files(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``root`` (relative path -> size, mtime) and every folder."""
    out: dict[str, tuple[int, int]] = {}
    for path in root.rglob("*"):
        stat = path.lstat()
        out[str(path.relative_to(root))] = (stat.st_size, stat.st_mtime_ns) if path.is_file() else (-1, 0)
    return out


@pytest.mark.parametrize("case", CATALOGUE, ids=[c.id for c in CATALOGUE])
def test_bad_input(
    case: Case,
    inputs: dict[str, Path],
    request: pytest.FixtureRequest,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out, work = tmp_path / "out", tmp_path / "work"
    out.mkdir()
    work.mkdir()
    names = {key: str(path) for key, path in inputs.items()}
    names.update({name: str(request.getfixturevalue(name)) for name in case.fixtures})
    names.update(out=str(out), tmp=str(tmp_path))
    monkeypatch.chdir(work)
    monkeypatch.setenv("BEVTRAJ_SIM_CACHE", str(out / "sim-cache"))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    if case.early:
        _forbid_work(monkeypatch)
    input_folder = inputs["file"].parent
    inputs_before, tmp_before = _files(input_folder), _files(tmp_path)

    threads = torch.get_num_threads()  # the demo sets its own thread count
    try:
        code = main(case.command.format(**names).split())
    finally:
        torch.set_num_threads(threads)

    err = capsys.readouterr().err
    assert code == case.code, err
    assert "Traceback" not in err and "internal error" not in err, err
    errors = [line for line in err.splitlines() if re.match(r"^bevtraj( [a-z ]+)?: error: ", line)]
    assert len(errors) == (1 if case.code else 0), err
    lines = [line for line in err.splitlines() if f": {case.kind}: " in line]
    expected = [text.format(**names) for text in case.expect]
    assert any(all(text in line for text in expected) for line in lines), (expected, err)
    assert _files(input_folder) == inputs_before, "an input was changed"
    written = set(_files(tmp_path)) - set(tmp_before)
    assert all(path.startswith("out") for path in written), sorted(written)
