from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from bevtraj.model.config import model_preset
from bevtraj.train.config import (
    ConfigError,
    from_dict,
    load_config,
    packaged_configs,
    parse_devices,
    parse_max_time,
    save_config,
    to_dict,
)


def test_packaged_configs_load() -> None:
    assert {"tiny", "paper", "nuscenes", "av2", "demo", "mlp"} <= set(packaged_configs())
    tiny = load_config("tiny")
    assert tiny.preset == "tiny" and tiny.model.d_model == model_preset("tiny").d_model
    paper = load_config("paper")
    assert paper.model.d_model == 256 and paper.model.num_modes == 10
    assert (paper.optim.lr, paper.optim.final_lr, paper.optim.weight_decay) == (1e-4, 5e-6, 0.01)
    assert (paper.optim.warmup_epochs, paper.optim.schedule_epochs, paper.train.max_epochs) == (3, 15, 15)
    demo = load_config("demo")  # extends tiny; budgeted in optimizer steps, never wall-clock
    assert demo.train.max_time is None and demo.train.max_steps > 0 and demo.preset == "tiny"
    assert demo.optim.schedule_steps == demo.train.max_steps
    assert demo.optim.grad_clip == tiny.optim.grad_clip and demo.data.source == "sim"
    mlp = load_config("mlp")  # extends demo: the same world and windows
    assert mlp.architecture == "mlp" and mlp.data.root == demo.data.root
    assert mlp.data.options == demo.data.options and mlp.optim.schedule_steps == mlp.train.max_steps
    # bev_channels follows the sensor encoder
    assert tiny.model.bev_channels == tiny.sensor.out_channels


def test_demo_long_is_the_demo_with_twice_the_steps() -> None:
    demo, long = asdict(load_config("demo")), asdict(load_config("demo_long"))
    assert long["train"]["max_steps"] == long["optim"]["schedule_steps"] == 2 * demo["train"]["max_steps"]
    for section in ("train", "optim"):
        for key in ("max_steps", "schedule_steps"):
            demo[section].pop(key, None)
            long[section].pop(key, None)
    assert long == demo  # model, loss, data, warm-up and everything else unchanged


def test_overrides_and_types() -> None:
    cfg = load_config("tiny", ["train.max_epochs=3", "optim.lr=0.01", "model.use_bev=false", "data.root=/x"])
    assert cfg.train.max_epochs == 3 and cfg.optim.lr == 0.01 and cfg.model.use_bev is False
    assert cfg.data.root == "/x"
    assert load_config("tiny", ["preset=paper"]).model.d_model == 256


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["train.max_epoch=3"], r"train\.max_epoch.*not in 'TrainConfig'"),
        (["train.max_epochs=three"], r"train\.max_epochs.*Integer"),
        (["model.use_bev=maybe"], r"model\.use_bev"),
        (["nonsense=1"], r"nonsense"),
        (["train.max_epochs"], r"key=value"),
        (["preset=huge"], r"preset"),
        (["data.batch_size=0"], r"batch_size"),
        (["optim.final_lr=1.0"], r"final_lr"),
        (["train.devices=two"], r"devices"),
        (["train.max_time=1h"], r"max_time"),
        (["model.d_model=30"], r"d_model"),
        (["data.source=nuscenes"], r"data\.root"),
    ],
)
def test_bad_overrides(overrides: list[str], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_config("tiny", overrides)


def test_bad_yaml_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  max_epochs: 2\n  learning_rate: 3\n")
    with pytest.raises(ConfigError, match=rf"{bad}.*learning_rate"):
        load_config(bad)
    worse = tmp_path / "worse.yaml"
    worse.write_text("train: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(worse)
    with pytest.raises(FileNotFoundError, match="tiny"):
        load_config("no_such_config")


def test_a_folder_named_like_a_packaged_config_does_not_shadow_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demo").mkdir()  # e.g. the output of `bevtraj demo --out demo`
    (tmp_path / "mlp").mkdir()  # mlp extends demo: the parent is looked up the same way
    assert load_config("mlp").data.root == load_config("demo").data.root == "demo_out/world"
    (tmp_path / "mine").write_text("extends: tiny\ntrain:\n  max_epochs: 4\n")  # a file needs no suffix
    assert load_config("mine").train.max_epochs == 4
    (tmp_path / "folder").mkdir()
    with pytest.raises(FileNotFoundError, match="tiny"):  # neither a file nor a packaged name
        load_config("folder")


def test_extends_relative_file(tmp_path: Path) -> None:
    (tmp_path / "base.yaml").write_text("extends: tiny\ntrain:\n  max_epochs: 4\n")
    (tmp_path / "child.yaml").write_text("extends: base.yaml\ndata:\n  batch_size: 3\n")
    cfg = load_config(tmp_path / "child.yaml")
    assert (cfg.train.max_epochs, cfg.data.batch_size, cfg.train.name) == (4, 3, "tiny")
    (tmp_path / "loop.yaml").write_text("extends: loop.yaml\n")
    with pytest.raises(ConfigError, match="loops"):
        load_config(tmp_path / "loop.yaml")


def test_round_trip(tmp_path: Path) -> None:
    cfg = load_config("tiny", ["train.max_epochs=2", "model.use_bev=false"])
    path = save_config(cfg, tmp_path / "config.yaml")
    again = load_config(path)
    assert to_dict(again) == to_dict(cfg)
    assert to_dict(from_dict(to_dict(cfg))) == to_dict(cfg)
    assert OmegaConf.load(path).train.max_epochs == 2


def test_parsers() -> None:
    assert parse_devices("auto") == "auto" and parse_devices("4") == 4 and parse_devices("0,1") == [0, 1]
    assert parse_max_time("00:00:04:00") == {"days": 0, "hours": 0, "minutes": 4, "seconds": 0}
    assert parse_max_time("10:30") == {"days": 0, "hours": 0, "minutes": 10, "seconds": 30}
