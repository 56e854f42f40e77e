"""Checkpoints are read with weights_only: a file cannot run code, and a foreign one is a clear ValueError."""

from __future__ import annotations

import pickle
import subprocess
import sys
import zipfile

import pytest
import torch

from mojito.agents import EgoMLPConfig, EgoStatusMLP, agent_kind, build_config, build_model, load_checkpoint_model
from mojito.agents.registry import read_checkpoint


class _RunsCode:
    """A pickle payload that runs a shell command when it is unpickled by an unrestricted loader."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.marker}",)


def test_a_checkpoint_that_runs_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    torch.save({"kind": "ego_mlp", "model_config": {}, "model": _RunsCode(str(marker))}, path)
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint_model(path)
    assert not marker.exists()
    # the same payload as a plain pickle, and through the command line, in a fresh process
    raw = tmp_path / "evil.pkl"
    raw.write_bytes(pickle.dumps(_RunsCode(str(marker))))
    with pytest.raises(ValueError):
        read_checkpoint(raw)
    out = subprocess.run([sys.executable, "-m", "mojito.cli", "eval", "--data", str(tmp_path), "--checkpoint",
                          str(path)], capture_output=True, text=True)
    assert out.returncode == 2 and "Traceback" not in out.stderr and "not a readable checkpoint" in out.stderr
    assert not marker.exists()


@pytest.mark.parametrize("content", [b"", b"garbage" * 10, b"PK\x03\x04broken zip"])
def test_garbage_is_a_value_error_naming_the_file(tmp_path, content):
    path = tmp_path / "ckpt.pt"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="ckpt.pt"):
        load_checkpoint_model(path)


def test_a_state_dict_alone_is_not_a_training_checkpoint(tmp_path):
    path = tmp_path / "weights.pt"
    torch.save(EgoStatusMLP().state_dict(), path)
    with pytest.raises(ValueError, match="not a mojito training checkpoint"):
        load_checkpoint_model(path)
    assert zipfile.is_zipfile(path)


def test_round_trip_and_kinds(tmp_path):
    model = build_model("ego_mlp", build_config("ego_mlp", "navsim", {"hidden": 16}))
    path = tmp_path / "ckpt.pt"
    torch.save({"kind": "ego_mlp", "model_config": {"hidden": 16, "depth": 3, "horizon": 8},
                "model": model.state_dict()}, path)
    loaded = load_checkpoint_model(path)
    assert agent_kind(loaded) == "ego_mlp" and loaded.config == EgoMLPConfig(hidden=16)
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k])
    with pytest.raises(TypeError):
        agent_kind(torch.nn.Linear(2, 2))


def test_a_mojito_checkpoint_saved_before_command_dropout_still_loads(tmp_path):
    from mojito.agents.registry import config_to_dict

    config = build_config("mojito", "tiny", {"depth": 1, "width": 32, "heads": 1, "joint_heads": 2,
                                            "action_heads": 2, "command_dropout": 0.25})
    model = build_model("mojito", config)
    saved = config_to_dict(config)
    del saved["command_dropout"]  # the config as checkpoints wrote it before the field existed
    path = tmp_path / "old.pt"
    torch.save({"kind": "mojito", "model_config": saved, "model": model.state_dict()}, path)
    loaded = load_checkpoint_model(path)
    assert loaded.config.command_dropout == 0.0  # trained without it
    assert loaded.config == config.replace(command_dropout=0.0)
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k])
