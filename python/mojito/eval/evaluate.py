"""Plan every scene of a split with an agent and score the plans with the PDM scorer.

Each scene is scored with NAVSIM v1.1 (PDMS) and NAVSIM v2 (EPDMS; the two-frame extended comfort pairs a scene
with the scene 0.5 s earlier of the same log when that one is in the split too). Results are per-scene rows and
their means over scenes, as NAVSIM aggregates (docs/navsim_scoring.md).
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import default_collate

from mojito.agents.base import Planner
from mojito.data.split import Split
from mojito.eval.scenes import EvalScene, eval_scenes
from mojito.scoring.metrics import Frame, one_stage_pairs, paper_columns

log = logging.getLogger("mojito.eval")

@dataclass
class EvalResult:
    """Per-scene rows (token, trajectory, v1_* and v2_* metrics) and their means."""

    agent: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    trajectories: dict[str, np.ndarray] = field(default_factory=dict)  # token -> (8, 3)
    notes: dict[str, str] = field(default_factory=dict)  # token -> why its extended comfort is missing

    def mean(self, key: str) -> float:
        """NaN-skipping mean of a column over scenes (NAVSIM's dataset aggregate)."""
        values = [r[key] for r in self.rows if key in r and not _isnan(r[key])]
        return float(np.mean(values)) if values else float("nan")

    @property
    def pdms(self) -> float:
        return self.mean("v1_score")

    @property
    def epdms(self) -> float:
        value = self.mean("v2_epdms")
        return value if not math.isnan(value) else self.mean("v2_score")

    def summary(self) -> dict[str, float]:
        out = {f"{v}_{k}": self.mean(f"{v}_{k}") for v in ("v1", "v2") for _, k in paper_columns(v)}
        out["scenes"] = len(self.rows)
        return out


def _isnan(x: Any) -> bool:
    return isinstance(x, float) and math.isnan(x)


def plan_scenes(planner: Planner, scenes: Sequence[EvalScene], *, batch_size: int = 16, num_samples: int = 1,
                steps: int = 2, seed: int = 0, device: str | torch.device = "cpu",
                collate=default_collate) -> dict[str, np.ndarray]:
    """token -> (8, 3) float64 plan (the first of `num_samples` samples), batched, seeded, without gradients."""
    generator = torch.Generator(device=device).manual_seed(seed)
    if isinstance(planner, torch.nn.Module):
        planner.eval()
    plans: dict[str, np.ndarray] = {}
    with torch.no_grad():
        for start in range(0, len(scenes), batch_size):
            chunk = scenes[start:start + batch_size]
            batch = collate([s.features for s in chunk])
            batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
            out = planner.plan(batch, num_samples=num_samples, steps=steps, generator=generator)
            if out.ndim != 4 or out.shape[0] != len(chunk) or out.shape[-1] != 3:
                raise ValueError(f"planner returned shape {tuple(out.shape)}, expected ({len(chunk)}, S, T, 3)")
            for s, traj in zip(chunk, out[:, 0].double().cpu().numpy()):
                plans[s.token] = traj
    return plans


def score_plans(scenes: Sequence[EvalScene], plans: dict[str, np.ndarray], agent: str,
                versions: Sequence[str] = ("v1", "v2")) -> EvalResult:
    """Score every plan with each NAVSIM version; v2 adds EC/EPDMS where the previous frame is available."""
    from mojito.scoring import pdm_score

    previous, reasons = _previous_frames(scenes)
    result = EvalResult(agent=agent)
    for s in _progress(scenes, f"score {agent}"):
        traj = plans[s.token]
        row: dict[str, Any] = {"token": s.token, "log_name": s.scene.log_name}
        if s.token in reasons:
            result.notes[s.token] = reasons[s.token]
        for version in versions:
            kwargs: dict[str, Any] = {"version": version}
            prev = previous.get(s.token)
            if version == "v2" and prev is not None:
                kwargs["previous"] = (prev.scene, plans[prev.token])
            metrics = pdm_score(s.scene, traj, **kwargs)
            row.update({f"{version}_{k}": float(v) for k, v in metrics.items()})
        result.rows.append(row)
        result.trajectories[s.token] = traj
    return result


def _previous_frames(scenes: Sequence[EvalScene]) -> tuple[dict[str, EvalScene], dict[str, str]]:
    """(token -> the scene NAVSIM's one-stage protocol pairs it with for extended comfort, token -> why a pair
    cannot be compared): `mojito.scoring.metrics.one_stage_pairs`, the rule `mojito score` uses too."""
    frames = [Frame(s.scene.log_name, int(s.scene.timepoint_us), s.scene.scene_type == 0) for s in scenes]
    previous, reasons = {}, {}
    for pair in one_stage_pairs(frames):
        now = scenes[pair.now].token
        if pair.reason:
            reasons[now] = pair.reason
        else:
            previous[now] = scenes[pair.previous]
    return previous, reasons


def evaluate(planner: Planner, scenes: Sequence[EvalScene], agent: str, **plan_kwargs: Any) -> EvalResult:
    """Plan and score every scene."""
    return score_plans(scenes, plan_scenes(planner, scenes, **plan_kwargs), agent)


def hard_subset(scenes: Sequence[EvalScene], constant_velocity: EvalResult, threshold: float = 0.8) -> list[int]:
    """Indices of the scenes NAVSIM would keep for navtrain / navtest: those where the constant-velocity agent
    scores PDMS < `threshold` (the NAVSIM paper; docs/navsim_scoring.md), i.e. where planning matters."""
    scores = {r["token"]: r["v1_score"] for r in constant_velocity.rows}
    return [i for i, s in enumerate(scenes) if scores[s.token] < threshold]


def subset(result: EvalResult, indices: Sequence[int]) -> EvalResult:
    """The result restricted to some scenes (same order as the scenes it was computed on)."""
    rows = [result.rows[i] for i in indices]
    return EvalResult(agent=result.agent, rows=rows,
                      trajectories={r["token"]: result.trajectories[r["token"]] for r in rows})


def _progress(items: Sequence, desc: str) -> Iterable:
    from tqdm.auto import tqdm

    return tqdm(items, desc=desc, unit="scene", leave=False, disable=len(items) < 20)


# --- output ------------------------------------------------------------------------------------------------

def write_csv(result: EvalResult, path: str | Path) -> None:
    """One row per scene: token, the plan's 8 poses, every v1_* and v2_* metric."""
    keys = sorted({k for r in result.rows for k in r} - {"token", "log_name"})
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["token", "log_name", *keys, "trajectory"])
        for r in result.rows:
            traj = " ".join(f"{v:.4f}" for v in result.trajectories[r["token"]].ravel())
            w.writerow([r["token"], r["log_name"], *(f"{r.get(k, float('nan')):.6g}" for k in keys), traj])


class HeldOutEvaluator:
    """A training-time evaluator: `evaluator(model)` -> held-out PDMS / EPDMS of the model on fixed scenes; the
    plans of the last call stay in `last` (token -> (8, 3)), for figures of them."""

    def __init__(self, scenes: Sequence[EvalScene], seed: int = 0):
        self.scenes, self.seed = list(scenes), seed
        self.last: dict[str, np.ndarray] = {}

    def __call__(self, model: torch.nn.Module) -> dict[str, float]:
        device = next(model.parameters()).device
        result = evaluate(model, self.scenes, "model", seed=self.seed, device=device)
        self.last = result.trajectories
        return {"pdms": result.pdms, "epdms": result.epdms, "scenes": len(self.scenes)}


def held_out_evaluator(split: Split | None, model_config: Any = None, limit: int = 48,
                       seed: int = 0) -> HeldOutEvaluator | None:
    """The evaluator of the first `limit` scenes of `split` (None without a split or its scoring scenes)."""
    if split is None or not split.scored_tokens():
        return None
    return HeldOutEvaluator(eval_scenes(split, model_config, limit=limit, progress=False), seed)
