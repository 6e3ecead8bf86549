"""``bevtraj evaluate --checkpoint``: the defaults it takes from the checkpoint's data config."""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from bevtraj.commands.evaluate import checkpoint_data_defaults
from bevtraj.train.checkpoint import CONFIG_KEY
from bevtraj.train.config import load_config, to_dict


def _args(**given: object) -> argparse.Namespace:
    values: dict[str, object] = {
        "checkpoint": None,
        "model": None,
        "source": None,
        "root": None,
        "split": None,
    }
    return argparse.Namespace(**{**values, **given})


def test_unset_arguments_come_from_the_checkpoint() -> None:
    config = load_config("tiny", ["data.root=/data/w", "data.val_split=val", "data.options.stride=8"])
    args = _args()
    assert checkpoint_data_defaults(args, config) == {"stride": 8}
    assert (args.model, args.source, args.root, args.split) == ("checkpoint", "sim", Path("/data/w"), "val")


def test_given_arguments_are_kept_and_another_source_takes_no_checkpoint_data() -> None:
    config = load_config("tiny", ["data.root=/data/w", "data.options.stride=8"])
    args = _args(model="cv", source="sim", root=Path("/elsewhere"), split="test")
    assert checkpoint_data_defaults(args, config) == {"stride": 8}
    assert (args.model, args.source, args.root, args.split) == ("cv", "sim", Path("/elsewhere"), "test")
    other = _args(source="scenarionet")
    assert checkpoint_data_defaults(other, config) == {}
    assert (other.source, other.root, other.split) == ("scenarionet", None, None)


def test_the_config_is_read_from_the_checkpoint_when_not_given(tmp_path: Path) -> None:
    path = tmp_path / "only_config.ckpt"
    torch.save({"state_dict": {}, CONFIG_KEY: to_dict(load_config("tiny", ["data.val_split=test"]))}, path)
    args = _args(checkpoint=path, model="cv")
    assert checkpoint_data_defaults(args) == {}
    assert (args.model, args.source, args.split) == ("cv", "sim", "test")
