"""What every planning agent is: a `plan(batch, num_samples, steps, generator) -> (B, S, 8, 3)`.

Trainable agents are `torch.nn.Module`s that also keep their config as `.config` and have
`loss(batch) -> {"loss": ...}`, so the trainer, the evaluator and the NAVSIM adapter treat MOJITO and the
baselines alike. Trajectories are (x, y, heading) at 0.5 s in the ego rear-axle frame (metres, radians).
"""

from __future__ import annotations

from typing import Protocol

import torch

HORIZON = 8  # waypoints per plan (NAVSIM TrajectorySampling: 4 s at 0.5 s)
DT = 0.5  # seconds between waypoints


class StatusIndex:
    """Columns of the 8-d `status` feature (docs/model.md §2.3): command one-hot, velocity, acceleration."""

    COMMAND = slice(0, 4)
    VELOCITY = slice(4, 6)
    ACCELERATION = slice(6, 8)


class Planner(Protocol):
    """What evaluation needs of an agent: `plan(batch, num_samples, steps, generator) -> (B, S, 8, 3)`."""

    def plan(self, batch: dict[str, torch.Tensor], num_samples: int = 1, steps: int = 2,
             generator: torch.Generator | None = None) -> torch.Tensor: ...


class SensorsMasked:
    """A planner with a `drop_sensors` switch (MOJITO) planning every scene with all its sensor keys masked:
    what its plans are without perception. Its PDMS below the planner's is what the sensors are worth."""

    def __init__(self, planner) -> None:
        self.planner = planner

    def plan(self, batch: dict[str, torch.Tensor], num_samples: int = 1, steps: int = 2,
             generator: torch.Generator | None = None) -> torch.Tensor:
        drop = torch.ones(batch["status"].shape[0], dtype=torch.bool, device=batch["status"].device)
        return self.planner.plan(batch, num_samples=num_samples, steps=steps, generator=generator, drop_sensors=drop)
