"""The trainable agent kinds: how to build each one's config and model, and how to read them back from a checkpoint."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mojito._config import from_dict, tuples
from mojito.agents.baselines import EgoMLPConfig, EgoStatusMLP

AGENT_KINDS = ("mojito", "ego_mlp")


def build_config(kind: str, preset: str, overrides: dict[str, Any] | None = None) -> Any:
    """The model config of an agent kind from a preset name and field overrides."""
    overrides = {k: tuples(v) for k, v in (overrides or {}).items()}
    if kind == "mojito":
        from mojito.model import MojitoConfig

        return MojitoConfig.preset(preset, **overrides)
    if kind == "ego_mlp":
        return EgoMLPConfig.preset(preset if preset != "tiny" else "navsim", **overrides)
    raise ValueError(f"unknown agent kind {kind!r}; choose one of {AGENT_KINDS}")


def build_model(kind: str, config: Any) -> nn.Module:
    """The (untrained) model of an agent kind."""
    if kind == "mojito":
        from mojito.model import Mojito

        return Mojito(config)
    if kind == "ego_mlp":
        return EgoStatusMLP(config)
    raise ValueError(f"unknown agent kind {kind!r}; choose one of {AGENT_KINDS}")


def config_to_dict(config: Any) -> dict[str, Any]:
    """A plain dict of a (dataclass) model config, for checkpoints and run folders."""
    if dataclasses.is_dataclass(config):
        return dataclasses.asdict(config)
    raise TypeError(f"cannot serialise model config of type {type(config).__name__}")


def config_from_dict(kind: str, values: dict[str, Any]) -> Any:
    """Rebuild a model config saved by `config_to_dict` (tuples restored where the dataclass default is one)."""
    if kind == "mojito":
        from mojito.model import MojitoConfig as cls
    elif kind == "ego_mlp":
        cls = EgoMLPConfig
    else:
        raise ValueError(f"unknown agent kind {kind!r}; choose one of {AGENT_KINDS}")
    return from_dict(cls, values, "saved model config")


DISPLAY_NAMES = {"mojito": "MOJITO", "ego_mlp": "Ego-status MLP"}  # how tables name each kind


def agent_kind(model: nn.Module) -> str:
    """The kind of a built model ("mojito" or "ego_mlp")."""
    from mojito.model import Mojito

    if isinstance(model, Mojito):
        return "mojito"
    if isinstance(model, EgoStatusMLP):
        return "ego_mlp"
    raise TypeError(f"{type(model).__name__} is not a mojito agent model")


def load_weights_only(path: str | Path, map_location: str | torch.device = "cpu") -> Any:
    """`torch.load(path, weights_only=True)`: tensors and plain data only, so a file cannot run code when it is
    read (a pickle that tries is refused); an unreadable file is a ValueError naming it."""
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError, TypeError, AttributeError,
            KeyError, IndexError, MemoryError, OverflowError) as err:
        raise ValueError(f"{path}: not a readable checkpoint ({type(err).__name__}: {err})") from err


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The contents of a `mojito train` checkpoint (read with `load_weights_only`)."""
    ckpt = load_weights_only(path, map_location)
    if not isinstance(ckpt, dict) or "model" not in ckpt or "kind" not in ckpt:
        raise ValueError(f"{path} is not a mojito training checkpoint (keys kind, model_config, model expected)")
    return ckpt


def load_checkpoint_model(path: str | Path, map_location: str | torch.device = "cpu") -> nn.Module:
    """The trained model stored in a `mojito train` checkpoint, in eval mode."""
    ckpt = read_checkpoint(path, map_location)
    model = build_model(ckpt["kind"], config_from_dict(ckpt["kind"], ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    return model.eval()
