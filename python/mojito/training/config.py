"""What a training run depends on (`TrainConfig`) and the pure functions of it: the lr schedule and derived seeds.

The recipe is the paper's (docs/model.md) with the released recipe's mistakes fixed: AdamW with lr 6e-4 at a
total batch of 512, scaled linearly with the batch, weight decay 1e-4; linear warm-up, then a cosine to a floor
that the lr never leaves (no rise past the end of the schedule); gradient clipping.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from typing import Any

from mojito._config import option
from mojito.agents.registry import AGENT_KINDS


@dataclass
class TrainConfig:
    """Everything a training run depends on; saved in the run folder and in every checkpoint."""

    # what to train
    agent: str = option("mojito", "what to train: MOJITO or NAVSIM's ego-status MLP baseline", choices=AGENT_KINDS)
    preset: str = option("tiny", "model preset ('tiny' | 'paper' for mojito)")
    model: dict[str, Any] = option(factory=dict, help="model-config overrides, e.g. {'depth': 3}")
    init_sensors: str = option("", "start MOJITO's image and LiDAR encoders from this sensor-encoder file "
                               "(`mojito pretrain`); the rest of the model starts from scratch")
    # data
    data: str = option("", "a feature cache / data root (see mojito.data); empty when datasets are passed in")
    train_split: str = option("train", "split (log folder) to train on")
    scene_filter: str = option("", "NAVSIM split file (train_test_split/*.yaml) picking the training scenes")
    max_scenes: int = option(0, "train on at most this many scenes of the training split (0 = all)")
    val_split: str = option("val", "split for validation loss and PDMS ('' for none)")
    metric_cache: str = option("", "NAVSIM metric-cache folder of a NAVSIM root: BEV targets when bev_weight > 0")
    num_workers: int = option(0, "DataLoader workers per process")
    # optimisation
    batch_size: int = option(64, "global batch per optimiser step (all processes, all accumulation steps)")
    micro_batch_size: int = option(0, "per forward pass; 0 = batch_size / world size (no accumulation)")
    lr: float = option(0.0, "peak lr; 0 = 6e-4 · batch_size / 512 (the paper's rate, scaled linearly)")
    min_lr: float = option(1e-6, "the floor of the cosine (reference scheduler's min_lr)")
    weight_decay: float = option(1e-4, "on every parameter, as the reference")
    warmup_steps: int = option(100, "linear warm-up steps")
    max_steps: int = option(2000, "optimiser steps")
    grad_clip: float = option(1.0, "max global grad norm; 0 disables (the reference has none)")
    ema_decay: float = option(0.0, "exponential moving average of the weights, used for evaluation and plans; 0 = off")
    precision: str = option("auto", "auto: bf16 autocast on GPU, fp32 on CPU", choices=("auto", "fp32", "bf16"))
    # bookkeeping
    out: str = option("runs/train", "run folder (checkpoint, logs, config)")
    seed: int = option(0, "seed of weights, data order and noise")
    checkpoint_every: int = option(500, "steps; a checkpoint is also written at the end")
    eval_every: int = option(500, "steps between validation loss (+ PDMS when an evaluator is given); 0 = only at end")
    val_batches: int = option(8, "micro-batches of the validation split per validation")
    log_every: int = option(10, "steps between CSV rows")
    device: str = option("auto", "where to train", choices=("auto", "cpu", "cuda"))
    resume: bool = option(False, "continue the run in --out from its checkpoint")

    def peak_lr(self) -> float:
        """The lr at the end of warm-up: the configured one, or the paper's 6e-4 at batch 512 scaled linearly."""
        return self.lr if self.lr > 0 else 6e-4 * self.batch_size / 512

    def validate(self) -> None:
        """Reject inconsistent settings with a message naming the field."""
        if self.agent not in AGENT_KINDS:
            raise ValueError(f"agent must be one of {AGENT_KINDS}, got {self.agent!r}")
        if self.init_sensors and self.agent != "mojito":
            raise ValueError(f"init_sensors starts MOJITO's sensor encoders; the {self.agent} agent has none")
        for name in ("batch_size", "max_steps", "checkpoint_every", "log_every"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("warmup_steps", "micro_batch_size", "eval_every", "val_batches", "num_workers", "max_scenes"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        for name in ("lr", "min_lr", "weight_decay", "grad_clip", "ema_decay"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be a finite number, got {getattr(self, name)}")
        if self.min_lr < 0 or self.lr < 0 or self.weight_decay < 0 or self.grad_clip < 0:
            raise ValueError("lr, min_lr, weight_decay and grad_clip must be >= 0")
        if self.warmup_steps >= self.max_steps:
            raise ValueError(f"warmup_steps ({self.warmup_steps}) must be below max_steps ({self.max_steps})")
        if self.min_lr > self.peak_lr():
            raise ValueError(f"min_lr {self.min_lr} exceeds the peak lr {self.peak_lr()}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise ValueError(f"precision must be auto, fp32 or bf16, got {self.precision!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def lr_at(step: int, cfg: TrainConfig) -> float:
    """The lr of optimiser step `step` (0-based): linear warm-up, cosine to min_lr, then min_lr for good."""
    peak, floor = cfg.peak_lr(), cfg.min_lr
    if step < cfg.warmup_steps:  # 1) warm-up from peak/warmup to peak
        return peak * (step + 1) / cfg.warmup_steps
    decay_steps = max(1, cfg.max_steps - cfg.warmup_steps)
    progress = min(1.0, (step - cfg.warmup_steps) / decay_steps)  # 2) clamped: never past π, never rising
    return floor + 0.5 * (peak - floor) * (1.0 + math.cos(math.pi * progress))  # 3) cosine to the floor


def derive_seed(*keys: int) -> int:
    """A 63-bit seed from integer keys (stable across processes, platforms and Python versions)."""
    digest = hashlib.blake2b(",".join(map(str, keys)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1
