"""`mojito pretrain` at a toy size: it writes a sensor-encoder file the tiny preset loads, and never overwrites one."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ (support.py)

from support import small_world  # noqa: E402

from mojito.experiments.pretrain import PretrainConfig, run_pretrain  # noqa: E402
from mojito.model import Mojito, MojitoConfig  # noqa: E402
from mojito.model.weights import load_sensor_encoders, read_sensor_encoders  # noqa: E402


def test_pretrain_writes_encoders_the_tiny_preset_loads(tmp_path_factory, tmp_path):
    world = small_world(tmp_path_factory)
    cfg = PretrainConfig(out=str(tmp_path / "run"), world=str(world), steps=2, batch_size=2, threads=1)
    path = run_pretrain(cfg)
    about = read_sensor_encoders(path)["about"]
    assert about["command"] == "mojito pretrain" and about["steps"] == 2 and about["world"] == str(world)
    assert about["world_version"] is None and about["train_scenes"] > 0  # a given world's version is not assumed
    report = load_sensor_encoders(Mojito(MojitoConfig.preset("tiny")), path)
    assert report.loaded and all(k.startswith("bev_head.") for k in report.skipped)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="never overwritten"):
        run_pretrain(cfg)
    assert path.read_bytes() == before
    with pytest.raises(ValueError, match="logs >= 1"):
        run_pretrain(PretrainConfig(out=str(tmp_path / "none"), logs=0))
