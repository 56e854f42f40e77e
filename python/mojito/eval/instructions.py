"""Planning under instructions, and the check that plans follow commands.

MOJITO follows instructions through its command input: `mojito.instruct` maps the text to a command vector
over NAVSIM's (left, straight, right, unknown), which replaces the first four entries of the scene's status
before planning. `command_following` measures how well that works: at junction scenes, does "turn left" put the
endpoint to the left of where "turn right" puts it (and on the left/right side of the ego)?
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from mojito.instruct import command_vector

LEFT_RIGHT = ("left", "right")


def with_commands(item: dict, commands: np.ndarray) -> dict[str, torch.Tensor]:
    """A batch of one scene's features repeated once per command vector (C, 4), status[:4] replaced."""
    commands = np.asarray(commands, dtype=np.float32)
    if commands.ndim != 2 or commands.shape[1] != 4:
        raise ValueError(f"commands must be (C, 4) vectors over (left, straight, right, unknown), got {commands.shape}")
    n = len(commands)
    batch = {k: v.unsqueeze(0).expand(n, *v.shape).clone() for k, v in item.items() if torch.is_tensor(v)}
    if "status" not in batch:
        raise ValueError("the scene's features have no 'status' entry")
    batch["status"][:, :4] = torch.from_numpy(commands)
    return batch


def plan_commands(model, item: dict, commands: np.ndarray, *, num_samples: int = 1, steps: int = 2,
                  seed: int = 0) -> np.ndarray:
    """Plans (C, S, 8, 3) of one scene under each command vector, with the same noise for every command."""
    batch = with_commands(item, commands)
    n = len(commands)
    g = torch.Generator().manual_seed(seed)
    noise_seed = int(torch.randint(0, 2**62, (1,), generator=g))
    # plan() draws x_T for the whole batch from one generator: run each command with the same generator
    # state so that the commands differ only in the condition, not in the noise.
    out = []
    for i in range(n):
        gi = torch.Generator().manual_seed(noise_seed)
        sub = {k: v[i: i + 1] for k, v in batch.items()}
        out.append(model.plan(sub, num_samples=num_samples, steps=steps, generator=gi)[0])
    return torch.stack(out).double().numpy()


@dataclass
class FollowResult:
    """Per junction scene: the endpoints' lateral offsets (m, + = left) under "left" and "right"."""

    tokens: list[str] = field(default_factory=list)
    y_left: list[float] = field(default_factory=list)
    y_right: list[float] = field(default_factory=list)

    @property
    def ordered(self) -> float:
        """Fraction of scenes where the left plan ends left of the right plan."""
        return float(np.mean(np.greater(self.y_left, self.y_right))) if self.tokens else float("nan")

    @property
    def sides(self) -> float:
        """Fraction of scenes where the left plan ends left of the ego (y > 0) and the right one right of it."""
        if not self.tokens:
            return float("nan")
        return float(np.mean((np.asarray(self.y_left) > 0) & (np.asarray(self.y_right) < 0)))

    def summary(self) -> dict[str, float]:
        return {"junction_scenes": len(self.tokens), "left_of_right": self.ordered, "correct_sides": self.sides,
                "mean_y_left": float(np.mean(self.y_left)) if self.tokens else float("nan"),
                "mean_y_right": float(np.mean(self.y_right)) if self.tokens else float("nan")}


def command_following(model, features, tokens: Sequence[str] | None = None, *, num_samples: int = 4,
                      steps: int = 2, seed: int = 0) -> FollowResult:
    """Plan every scene of `features` (a map-style dataset of feature dicts; `tokens` picks some) under the
    "left" and "right" commands; endpoints are the mean over `num_samples` samples."""
    wanted = None if tokens is None else set(tokens)
    commands = np.stack([command_vector(c) for c in LEFT_RIGHT])
    result = FollowResult()
    for i in range(len(features)):
        item = features[i]
        if wanted is not None and item["token"] not in wanted:
            continue
        plans = plan_commands(model, item, commands, num_samples=num_samples, steps=steps, seed=seed + i)
        y_end = plans[:, :, -1, 1].mean(axis=1)
        result.tokens.append(item["token"])
        result.y_left.append(float(y_end[0]))
        result.y_right.append(float(y_end[1]))
    return result
