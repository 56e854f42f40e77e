"""Planned trajectories as NAVSIM's leaderboard takes them: submission pickles, read in every format and written.

Formats (NAVSIM `navsim/planning/script/run_create_submission_pickle.py`):
- v1.1 / v2.0: `{"team_name", "authors", "email", "institution", "country / region", "predictions": [dict]}`;
- v2.1 and later: the same metadata with `"first_stage_predictions": [dict]` and `"second_stage_predictions":
  [dict]` (the two-stage protocol's original and synthetic scenes);
- a bare `{token: Trajectory}` dict, and our `.npz` (one (T, 3) array per token).
Each dict maps a scene token to NAVSIM's `Trajectory(poses, trajectory_sampling)`. Pickles are read with the
restricted unpickler (a pickle is code); written ones hold NAVSIM's own classes, so NAVSIM reads them.
"""

from __future__ import annotations

import contextlib
import math
import pickle
import sys
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from mojito.npz import NPZ_ERRORS

from mojito.safe_pickle import read_pickle_file

SUBMISSION_MAX_BYTES = 256 << 20  # a navtest submission is a few MB
NAVSIM_DATACLASSES = "navsim.common.dataclasses"
NUPLAN_SAMPLING = "nuplan.planning.simulation.trajectory.trajectory_sampling"
METADATA = ("team_name", "authors", "email", "institution", "country / region")
FORMATS = ("v1", "v2")  # v1: one "predictions" list (NAVSIM v1.1, v2.0); v2: first / second stage (v2.1+)


class _Record:
    """What a submission's NAVSIM objects unpickle into: their attributes, nothing else."""

    __slots__ = ("__dict__",)


_SUBMISSION_CLASSES = {
    (NAVSIM_DATACLASSES, "Trajectory"): _Record,
    (NAVSIM_DATACLASSES, "TrajectorySampling"): _Record,
    (NUPLAN_SAMPLING, "TrajectorySampling"): _Record,
}


@dataclass
class Submission:
    """A submission's predictions by stage (token -> (T, 3) poses), their pose intervals where the file says
    (token -> s), and its metadata."""

    first_stage: dict[str, np.ndarray] = field(default_factory=dict)
    second_stage: dict[str, np.ndarray] = field(default_factory=dict)
    intervals: dict[str, float] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    def trajectories(self) -> dict[str, np.ndarray]:
        """Every prediction, first stage and second."""
        return {**self.first_stage, **self.second_stage}

    def stage(self, token: str) -> int:
        return 2 if token in self.second_stage else 1


def _poses_of(value: Any, token: str) -> np.ndarray:
    if isinstance(value, _Record):
        value = value.__dict__.get("poses")
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"trajectory of {token} must hold real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"trajectory of {token} must be (T, 3), got {arr.shape}")
    return arr


def _interval_of(value: Any) -> float | None:
    """interval_length of a submitted navsim Trajectory's TrajectorySampling, if it carries one."""
    sampling = value.__dict__.get("trajectory_sampling") if isinstance(value, _Record) else None
    interval = sampling.__dict__.get("interval_length") if isinstance(sampling, _Record) else None
    return float(interval) if isinstance(interval, (int, float)) else None


def _merge(path: Path, parts: Any, what: str) -> dict:
    merged: dict = {}
    for part in parts if isinstance(parts, list) else [parts]:
        if not isinstance(part, dict):
            raise ValueError(f"{path}: {what} must be dicts token -> Trajectory, got {type(part).__name__}")
        merged.update(part)
    return merged


def read_submission(path: str | Path) -> Submission:
    """Any submission format (module docstring) as a `Submission`; ValueError/TypeError naming what is wrong."""
    path = Path(path)
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                return Submission(first_stage={k: _poses_of(z[k], k) for k in z.files})
        except NPZ_ERRORS as err:
            raise ValueError(f"{path}: not a readable trajectory .npz ({type(err).__name__}: {err})") from err
    try:
        data = read_pickle_file(path, allowed=_SUBMISSION_CLASSES, what="NAVSIM submission",
                                max_bytes=SUBMISSION_MAX_BYTES)
    except OSError as err:
        raise ValueError(f"{path}: cannot read the submission ({err.strerror or err})") from err
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a submission is a dict, got {type(data).__name__}")
    stages: tuple[dict, dict]
    if "first_stage_predictions" in data or "second_stage_predictions" in data:
        stages = (_merge(path, data.get("first_stage_predictions", []), "first_stage_predictions"),
                  _merge(path, data.get("second_stage_predictions", []), "second_stage_predictions"))
    elif "predictions" in data:
        stages = (_merge(path, data["predictions"], "predictions"), {})
    else:
        stages = (data, {})
    meta = {k: data[k] for k in METADATA if k in data and isinstance(data[k], (str, list))}
    out = Submission(metadata=meta)
    for stage, target in zip(stages, (out.first_stage, out.second_stage)):
        for key, value in stage.items():
            token = str(key)
            target[token] = _poses_of(value, token)
            if (interval := _interval_of(value)) is not None:
                out.intervals[token] = interval
    return out


def load_trajectories(path: str | Path, intervals: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """token -> (T, 3) poses of every stage of a submission; its own pose intervals go into `intervals`."""
    submission = read_submission(path)
    if intervals is not None:
        intervals.update(submission.intervals)
    return submission.trajectories()


# --- writing ----------------------------------------------------------------------------------------------

@contextlib.contextmanager
def _navsim_classes() -> Iterator[tuple[type, type]]:
    """(Trajectory, TrajectorySampling): NAVSIM's and nuPlan's classes when they are installed; otherwise
    stand-ins with the same module, name and attributes, importable under those names while the file is
    written, so that the pickle holds exactly what NAVSIM's own script writes."""
    try:
        from navsim.common.dataclasses import Trajectory
        from nuplan.planning.simulation.trajectory.trajectory_sampling import TrajectorySampling

        yield Trajectory, TrajectorySampling
        return
    except ImportError:
        pass
    trajectory = type("Trajectory", (), {"__module__": NAVSIM_DATACLASSES, "__init__": _init_trajectory})
    sampling = type("TrajectorySampling", (), {"__module__": NUPLAN_SAMPLING, "__init__": _init_sampling})
    added = []
    for name, attrs in ((NAVSIM_DATACLASSES, {"Trajectory": trajectory}),
                        (NUPLAN_SAMPLING, {"TrajectorySampling": sampling})):
        parts = name.split(".")
        for i in range(1, len(parts) + 1):
            module = ".".join(parts[:i])
            if module not in sys.modules:
                sys.modules[module] = types.ModuleType(module)
                added.append(module)
        if module not in added:
            raise ValueError(f"{module} is importable but not NAVSIM's: cannot write NAVSIM classes")
        sys.modules[module].__dict__.update(attrs)
    try:
        yield trajectory, sampling
    finally:
        for module in added:
            del sys.modules[module]


def _init_trajectory(self: Any, poses: np.ndarray, trajectory_sampling: Any) -> None:
    self.poses, self.trajectory_sampling = poses, trajectory_sampling


def _init_sampling(self: Any, num_poses: int, time_horizon: float, interval_length: float) -> None:
    self.num_poses, self.time_horizon, self.interval_length = num_poses, time_horizon, interval_length


def write_submission(path: str | Path, first_stage: dict[str, np.ndarray], *, team_name: str, authors: list[str],
                     email: str, institution: str, country: str, format: str = "v2",
                     second_stage: dict[str, np.ndarray] | None = None, interval: float = 0.5) -> Path:
    """NAVSIM's submission pickle of (T, 3) plans at `interval` s: `format` "v2" (first / second stage, NAVSIM
    v2.1+) or "v1" (one `predictions` list, NAVSIM v1.1 / v2.0). Never overwrites an existing file."""
    path = Path(path)
    if format not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {format!r}")
    if format == "v1" and second_stage:
        raise ValueError("the v1 format has no second stage")
    if not (isinstance(interval, (int, float)) and math.isfinite(interval) and interval > 0):
        raise ValueError(f"interval must be a positive number of seconds, got {interval!r}")
    if path.exists():
        raise ValueError(f"{path} exists; choose another path (a submission is never overwritten)")
    with _navsim_classes() as (trajectory, sampling):
        def stage(plans: dict[str, np.ndarray]) -> dict[str, Any]:
            out = {}
            for token, poses in plans.items():
                arr = np.asarray(poses, dtype=np.float32)
                if arr.ndim != 2 or arr.shape[1] != 3 or not np.isfinite(arr).all():
                    raise ValueError(f"plan of {token} must be finite (T, 3) poses, got shape {arr.shape}")
                out[str(token)] = trajectory(arr, sampling(len(arr), len(arr) * interval, interval))
            return out

        meta = {"team_name": team_name, "authors": list(authors), "email": email, "institution": institution,
                "country / region": country}
        body = ({"predictions": [stage(first_stage)]} if format == "v1" else
                {"first_stage_predictions": [stage(first_stage)],
                 "second_stage_predictions": [stage(second_stage or {})]})
        data = pickle.dumps({**meta, **body})
    with open(path, "xb") as f:
        f.write(data)
    return path
