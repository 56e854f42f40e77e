"""Shared fixtures of the training tests: small configs and datasets that train in seconds on 2 cores."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from mojito.training import TrainConfig

# A MOJITO small enough for CI: the tiny preset with one block.
TINY_MODEL: dict[str, Any] = {"depth": 1}


def run_config(out: str, agent: str, **overrides: Any) -> TrainConfig:
    """A short run: 6 steps, warm-up 2, a checkpoint every 2 steps, fixed seed, CPU."""
    values: dict[str, Any] = dict(
        agent=agent, preset="tiny", model=dict(TINY_MODEL) if agent == "mojito" else {},
        batch_size=8 if agent == "ego_mlp" else 4, max_steps=6, warmup_steps=2, lr=1e-3, min_lr=1e-5,
        checkpoint_every=2, eval_every=0, log_every=1, seed=3, device="cpu", out=out)
    values.update(overrides)
    return TrainConfig(**values)


class ListDataset(torch.utils.data.Dataset):
    """A map-style dataset over a list of sample dicts."""

    def __init__(self, samples: list[dict[str, torch.Tensor]]):
        self.samples = samples

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return self.samples[i]


def synthetic_status_dataset(n: int, seed: int = 0) -> ListDataset:
    """Status -> trajectory pairs with a learnable rule: drive at the current speed, bend with the command."""
    g = torch.Generator().manual_seed(seed)
    samples = []
    for _ in range(n):
        command = torch.zeros(4)
        command[int(torch.randint(0, 3, (1,), generator=g))] = 1.0
        v = torch.tensor([float(torch.rand(1, generator=g)) * 10.0, 0.0])
        acc = torch.randn(2, generator=g) * 0.3
        t = torch.arange(1, 9) * 0.5
        curvature = 0.02 * (float(command[0]) - float(command[2]))
        x = v[0] * t
        target = torch.stack([x, curvature * x ** 2, 2 * curvature * x], dim=-1)
        samples.append({"status": torch.cat([command, v, acc]), "target": target})
    return ListDataset(samples)


def tiny_mojito_dataset(n: int, seed: int = 0) -> ListDataset:
    """`n` random valid MOJITO samples (example_batch of the CI-sized tiny config)."""
    from mojito.model import MojitoConfig, example_batch

    cfg = MojitoConfig.preset("tiny", **TINY_MODEL)
    batch = example_batch(cfg, n, generator=torch.Generator().manual_seed(seed))
    return ListDataset([{k: v[i] for k, v in batch.items()} for i in range(n)])


def small_world(tmp_path_factory) -> Path:
    """A small synthetic world (train 4 logs, val 1, test 3; 160 × 90 cameras), written once per test session
    and shared by the modules that need one (it takes about a minute on 2 cores)."""
    from pathlib import Path

    from mojito.experiments.demo import BUSY_WORLD_KNOBS
    from mojito.synth import WorldConfig, WorldSpec, synthesize_world

    root = Path(tmp_path_factory.getbasetemp()) / "small_world"
    done = root / ".complete"
    if not done.exists():
        synthesize_world(root, WorldSpec(train_logs=4, val_logs=1, test_logs=3, seed=0, width=160, height=90,
                                         world=WorldConfig(**BUSY_WORLD_KNOBS)), progress=False)
        done.touch()
    return root


def junction_log(index: int) -> tuple[Any, list]:
    """Log `index` of a synthetic world (seed 0, 30 frames; maps and scoring scenes only, nothing rendered, so
    it takes well under a second) and its junction scenes: the scoring scenes whose expert future enters the
    intersection. Log 0: a four-way junction, one approach lane with a connector to every exit, the expert
    turning left; log 8: a three-way junction without a left exit."""
    from mojito.eval.exits import entered_intersection
    from mojito.synth.world import WorldConfig, make_world
    from mojito.synth.writer import SynthConfig, log_frames, scoring_scenes

    cfg = SynthConfig(world=WorldConfig(num_frames=30))
    world = make_world(0, index, cfg.world)
    scenes = [s for s in scoring_scenes(world, log_frames(world, cfg), cfg)
              if entered_intersection(s, s.human_trajectory) is not None]
    return world, scenes
