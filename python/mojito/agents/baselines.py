"""NAVSIM's two baselines behind the agent interface (`mojito.agents.base`).

They follow NAVSIM (docs/navsim_scoring.md): constant velocity drives straight at the current speed;
the ego-status MLP maps the 8-d status (command one-hot, velocity, acceleration) through three hidden layers of
512 to 8 × 3, trained with an L1 loss.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from mojito.agents.base import DT, HORIZON, StatusIndex


def constant_velocity_plan(status: torch.Tensor, horizon: int = HORIZON, dt: float = DT) -> torch.Tensor:
    """NAVSIM's ConstantVelocityAgent: poses (k·dt·|v|, 0, 0), k = 1..horizon. status (B, 8) -> (B, horizon, 3)."""
    if status.ndim != 2 or status.shape[1] != 8:
        raise ValueError(f"status must have shape (B, 8), got {tuple(status.shape)}")
    speed = status[:, StatusIndex.VELOCITY].norm(dim=-1)  # (B,)
    t = torch.arange(1, horizon + 1, dtype=status.dtype, device=status.device) * dt  # (T,)
    plan = torch.zeros(status.shape[0], horizon, 3, dtype=status.dtype, device=status.device)
    plan[..., 0] = speed[:, None] * t[None, :]
    return plan


class ConstantVelocityAgent:
    """The constant-velocity baseline: no parameters, no training; the same `plan` signature as the models."""

    name = "constant_velocity"

    def plan(self, batch: dict[str, torch.Tensor], num_samples: int = 1, steps: int = 2,
             generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, S, 8, 3): every sample is the same straight line at the current speed."""
        del steps, generator  # deterministic
        return constant_velocity_plan(batch["status"]).unsqueeze(1).expand(-1, num_samples, -1, -1)


@dataclass
class EgoMLPConfig:
    """NAVSIM's EgoStatusMLPAgent: 8 inputs -> `depth` hidden layers of `hidden` -> 8 × 3."""

    hidden: int = 512  # ego_status_mlp_agent.py
    depth: int = 3  # hidden layers
    horizon: int = HORIZON

    @classmethod
    def preset(cls, name: str = "navsim", **overrides: Any) -> EgoMLPConfig:
        """The only preset is NAVSIM's ("navsim"; "tiny" and "paper" are accepted as aliases for CLI symmetry)."""
        if name not in ("navsim", "tiny", "paper"):
            raise ValueError(f"unknown ego_mlp preset {name!r}; use 'navsim'")
        unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown EgoMLPConfig fields: {sorted(unknown)}")
        return cls(**overrides)


class EgoStatusMLP(nn.Module):
    """The ego-status MLP baseline: a plan from the ego's command, velocity and acceleration alone."""

    def __init__(self, config: EgoMLPConfig | None = None):
        super().__init__()
        self.config = config or EgoMLPConfig()
        c = self.config
        layers: list[nn.Module] = []
        width = 8
        for _ in range(c.depth):
            layers += [nn.Linear(width, c.hidden), nn.ReLU()]
            width = c.hidden
        layers.append(nn.Linear(width, c.horizon * 3))
        self.mlp = nn.Sequential(*layers)

    def forward(self, status: torch.Tensor) -> torch.Tensor:
        """status (B, 8) -> trajectory (B, horizon, 3)."""
        return self.mlp(status).view(status.shape[0], self.config.horizon, 3)

    def loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """L1 between the predicted and the logged future trajectory, as NAVSIM trains this agent."""
        loss = torch.nn.functional.l1_loss(self(batch["status"]), batch["target"])
        return {"loss": loss}

    @torch.no_grad()
    def plan(self, batch: dict[str, torch.Tensor], num_samples: int = 1, steps: int = 2,
             generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, S, horizon, 3): the MLP is deterministic, so every sample is the same."""
        del steps, generator
        return self(batch["status"]).unsqueeze(1).expand(-1, num_samples, -1, -1)
