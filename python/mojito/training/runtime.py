"""Where a training run executes and what it leaves on disk: the process group (torchrun DDP), random states,
atomic checkpoints and their resumption, CSV logs and the run's YAML config.

A checkpoint is plain data and tensors only (configs as dicts, random states as tensors), so it loads with
`torch.load(weights_only=True)`: a checkpoint file cannot run code.
"""

from __future__ import annotations

import csv
import logging
import os
import random
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from mojito.agents.registry import config_to_dict, read_checkpoint
from mojito.training.config import TrainConfig
from mojito.training.ema import WeightAverage

log = logging.getLogger("mojito.train")

CHECKPOINT = "checkpoint.pt"  # the latest checkpoint inside a run folder
TRAIN_LOG = "train_log.csv"
VAL_LOG = "val_log.csv"


@dataclass
class Distributed:
    """Where this process sits: rank, world size and device (torchrun's environment, or a single process)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: str) -> Distributed:
    """Join the torchrun process group when WORLD_SIZE > 1 (NCCL on GPUs, gloo on CPUs); pick the device."""
    use_cuda = torch.cuda.is_available() if device == "auto" else device == "cuda"
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but no CUDA device is available")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    dev = torch.device(f"cuda:{local}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo", init_method="env://")
    return Distributed(rank=rank, world_size=world, local_rank=local, device=dev)


def barrier(env: Distributed) -> None:
    if env.world_size > 1:
        dist.barrier()


def mean_over_ranks(value: torch.Tensor, env: Distributed) -> float:
    if env.world_size > 1:
        value = value.clone()
        dist.all_reduce(value)
        value /= env.world_size
    return float(value)


def rng_state() -> dict[str, Any]:
    """This process's random states (torch, numpy, Python, CUDA) as tensors and plain numbers only, so a
    checkpoint that holds them loads with `weights_only=True`."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(gauss)},
        "python": {"version": version, "internal": torch.tensor(internal, dtype=torch.int64),
                   "gauss_next": gauss_next},
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state

def set_rng_state(state: dict[str, Any]) -> None:
    """Restore the random states saved by `rng_state`."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["internal"].tolist()), p["gauss_next"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])

def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def save_atomic(obj: Any, path: Path) -> None:
    """torch.save to a temporary file in the same folder, fsync, then rename over `path` (never half-written)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class TensorBoard:
    """TensorBoard event files of a run (`<out>/tensorboard/`), as NAVSIM's Lightning runs write them, when the
    optional `tensorboard` package is installed; without it nothing is written (the CSV logs hold the same
    numbers). On resume, events past the resumed step are dropped (they will be redone)."""

    def __init__(self, folder: Path, purge_step: int | None = None):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            self._writer = None
            return
        self._writer = SummaryWriter(str(folder), purge_step=purge_step)

    @property
    def enabled(self) -> bool:
        return self._writer is not None

    def scalars(self, prefix: str, step: int, values: dict[str, Any]) -> None:
        for key, value in values.items():
            if self._writer is not None and key != "step" and isinstance(value, (int, float)):
                self._writer.add_scalar(f"{prefix}/{key}", value, step)

    def figure(self, tag: str, step: int, fig: Any) -> None:
        if self._writer is not None:
            self._writer.add_figure(tag, fig, step, close=True)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


class CsvLog:
    """Append-only CSV with a header; on resume, rows past the resumed step are dropped (they will be redone)."""

    def __init__(self, path: Path, columns: Sequence[str], keep_until_step: int | None):
        self.path, self.columns = path, list(columns)
        rows: list[dict[str, str]] = []
        if keep_until_step is not None and path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= keep_until_step]
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows(rows)

    def write(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.columns, extrasaction="ignore").writerow(row)


def save_checkpoint(path: Path, cfg: TrainConfig, model_cfg: Any, model: nn.Module, optimizer: torch.optim.Optimizer,
                    scheduler: Any, step: int, env: Distributed, ema: WeightAverage | None = None) -> None:
    """Write the checkpoint atomically on the main process; every rank contributes its RNG state.
    With an EMA, the checkpoint's `model` is the average (what plans use) and `trained` the optimiser's iterate."""
    rng = [rng_state()]
    if env.world_size > 1:
        gathered: list[Any] = [None] * env.world_size
        dist.all_gather_object(gathered, rng[0])
        rng = gathered
    if env.is_main:
        weights = {"model": model.state_dict()}
        if ema is not None:
            weights = {"model": ema.shadow, "trained": model.state_dict(), "ema_updates": ema.updates}
        save_atomic({
            "kind": cfg.agent, "model_config": config_to_dict(model_cfg), "train_config": cfg.to_dict(),
            "step": step, **weights, "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(), "rng": rng, "world_size": env.world_size,
        }, path)
    barrier(env)


RESUME_FREE = {"resume", "num_workers", "device", "eval_every", "log_every", "checkpoint_every", "val_batches"}


def load_for_resume(path: Path, cfg: TrainConfig, model: nn.Module, optimizer: torch.optim.Optimizer,
                    scheduler: Any, env: Distributed, ema: WeightAverage | None = None) -> int:
    """Restore model, optimiser, scheduler and RNG from the run's checkpoint; returns the step to continue at."""
    if not path.exists():
        raise ValueError(f"--resume: no checkpoint at {path}")
    ckpt = read_checkpoint(path, map_location="cpu")  # RNG states must stay CPU tensors
    saved = ckpt["train_config"]
    diff = {k: (saved.get(k), v) for k, v in cfg.to_dict().items() if k not in RESUME_FREE and saved.get(k) != v}
    if diff:
        raise ValueError(f"--resume with a different configuration (field: saved vs now): {diff}")
    model.load_state_dict(ckpt["trained"] if ema is not None else ckpt["model"])
    if ema is not None:
        ema.load(ckpt["model"], ckpt["ema_updates"])
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    if ckpt.get("world_size") == env.world_size:
        set_rng_state(ckpt["rng"][env.rank])
    if env.is_main:
        log.info("resuming %s at step %d", path, ckpt["step"])
    return int(ckpt["step"])


def write_yaml(path: Path, data: dict[str, Any]) -> None:
    import yaml

    with open(path, "w") as f:
        yaml.safe_dump(data, f, sort_keys=False)
