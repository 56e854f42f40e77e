"""`mojito pretrain`: MOJITO-tiny's sensor encoders pretrained on synthetic logs, the weights the demo starts from.

The paper's planner starts from pretrained encoders (DINOv3 for the camera, Uni3D for the LiDAR) that already
know what a scene looks like; a planner that learns its encoders from the demo's few dozen logs memorises its
training roads instead. This job plays the part of that pretraining on the synthetic world: it writes a world of
its own (seeded apart from the demo's worlds, so none of its logs is a demo log), trains the tiny preset on it
with every scene's sensors (no sensor dropout) and the auxiliary BEV loss (drivable area, route, objects, red
lights: what the encoders must see), and keeps only the sensor encoders (`mojito.model.weights`): the action
stream, whose behaviour is the planner's own, is left to the demo. `mojito.pretrained` ships the result.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from mojito._config import option
from mojito.agents import load_checkpoint_model
from mojito.data.dataset import collate
from mojito.data.split import training_datasets
from mojito.model import MojitoConfig
from mojito.model.weights import save_sensor_encoders
from mojito.synth.splits import WorldSpec, synthesize_world
from mojito.synth.world import WorldConfig
from mojito.training import TrainConfig, train

log = logging.getLogger("mojito.pretrain")

# Demo seeds whose worlds would share logs with a pretraining world of seed s: the demo writes its splits with
# seeds seed + 0 / 1000 / 2000 and the pretraining world its train / val splits with s + 0 / 1000.
SPLIT_OFFSETS = (0, 1_000, 2_000)


@dataclass
class PretrainConfig:
    """What `mojito pretrain` runs; the defaults made the shipped file (its `about` records them)."""

    out: str = option("runs/pretrain", "run folder: the world, the training run and tiny_sensors.pt")
    seed: int = option(100_000, "seed of the pretraining world and weights (far from the demo's seeds)")
    logs: int = option(192, "synthetic training logs (11 scenes each)")
    camera_width: int = option(160, "rendered camera width (the demo's)")
    camera_height: int = option(90, "rendered camera height (the demo's)")
    steps: int = option(1500, "optimiser steps")
    batch_size: int = option(32, "batch")
    lr: float = option(1e-3, "peak lr")
    bev_weight: float = option(20.0, "weight of the BEV loss beside the planning loss")
    threads: int = option(0, "torch threads; 0 = all cores")
    world: str = option("", "reuse this pretraining world instead of writing one into --out")


def demo_seed_overlaps(demo_seed: int, pretrain_seed: int) -> bool:
    """Whether a demo of `demo_seed` would share a log with the pretraining world of `pretrain_seed`."""
    demo = {demo_seed + o for o in SPLIT_OFFSETS}
    return bool(demo & {pretrain_seed + o for o in SPLIT_OFFSETS[:2]})


def run_pretrain(cfg: PretrainConfig) -> Path:
    """Synthesise the world, train, write `out/tiny_sensors.pt`; returns its path."""
    if cfg.logs < 1 or cfg.threads < 0 or min(cfg.camera_width, cfg.camera_height) < 1:
        raise ValueError(f"pretrain needs logs >= 1, threads >= 0 and a camera size >= 1, got {cfg}")
    out = Path(cfg.out)
    target = out / "tiny_sensors.pt"
    if target.exists():
        raise ValueError(f"{target} exists; choose another --out (weights are never overwritten)")
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads or torch.get_num_threads())
    t0 = time.perf_counter()
    world = Path(cfg.world) if cfg.world else synthesize_world(
        out / "world", WorldSpec(train_logs=cfg.logs, val_logs=1, test_logs=0, seed=cfg.seed,
                                 width=cfg.camera_width, height=cfg.camera_height, world=WorldConfig.v2()))
    log.info("world ready in %.0f s", time.perf_counter() - t0)
    overrides = {"sensor_dropout": 0.0, "bev_weight": cfg.bev_weight}
    model_cfg = MojitoConfig.preset("tiny", **overrides)
    train_set, val_set = training_datasets(world, "train", "val", model_cfg)
    run = train(TrainConfig(agent="mojito", preset="tiny", model=overrides, max_steps=cfg.steps,
                            batch_size=cfg.batch_size, lr=cfg.lr, min_lr=cfg.lr / 50, ema_decay=0.995,
                            warmup_steps=max(1, cfg.steps // 20), checkpoint_every=max(1, cfg.steps // 4),
                            eval_every=max(1, cfg.steps // 4), seed=cfg.seed, device="cpu", out=str(out / "train")),
                train_set, val_set, collate_fn=collate)
    model = load_checkpoint_model(run.checkpoint)  # the EMA of the weights
    about = {"command": "mojito pretrain", **asdict(cfg), "world_version": None if cfg.world else "v2",
             "train_scenes": len(train_set), "seconds": round(time.perf_counter() - t0)}
    about.pop("out")
    save_sensor_encoders(model, target, about)
    log.info("sensor encoders: %s (%.1f MB)", target, target.stat().st_size / 1e6)
    return target
