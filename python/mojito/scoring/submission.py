"""Planned trajectories to score, as users hand them in: an `.npz` (one (T, 3) array per token) or NAVSIM's
submission pickle (`{"predictions": [{token: Trajectory}], ...}` or `{token: Trajectory}`), read with a
restricted unpickler (a pickle is code)."""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from mojito.safe_pickle import read_pickle_file


class _Trajectory:
    """Stand-in for navsim.common.dataclasses.Trajectory (and its TrajectorySampling) in submissions."""

    __slots__ = ("__dict__",)


SUBMISSION_MAX_BYTES = 256 << 20  # a navtest submission is a few MB
_SUBMISSION_CLASSES = {
    ("navsim.common.dataclasses", "Trajectory"): _Trajectory,
    ("navsim.common.dataclasses", "TrajectorySampling"): _Trajectory,
    ("nuplan.planning.simulation.trajectory.trajectory_sampling", "TrajectorySampling"): _Trajectory,
}


def _poses_of(value: Any, token: str) -> np.ndarray:
    if isinstance(value, _Trajectory):
        value = value.__dict__.get("poses")
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"trajectory of {token} must be (T, 3), got {arr.shape}")
    return arr


def _interval_of(value: Any) -> float | None:
    """interval_length of a submitted navsim Trajectory's TrajectorySampling, if it carries one."""
    sampling = value.__dict__.get("trajectory_sampling") if isinstance(value, _Trajectory) else None
    interval = sampling.__dict__.get("interval_length") if isinstance(sampling, _Trajectory) else None
    return float(interval) if interval is not None else None


def load_trajectories(path: Path, intervals: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """token -> (T, 3) poses from an .npz or a NAVSIM submission pickle; a submission's own pose
    intervals (TrajectorySampling.interval_length) are stored into `intervals` when given."""
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: _poses_of(z[k], k) for k in z.files}
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, KeyError, RuntimeError, NotImplementedError) as err:
            raise ValueError(f"{path}: not a readable trajectory .npz ({type(err).__name__}: {err})") from err
    try:
        data = read_pickle_file(path, allowed=_SUBMISSION_CLASSES, what="NAVSIM submission",
                                max_bytes=SUBMISSION_MAX_BYTES)
    except OSError as err:
        raise ValueError(f"{path}: cannot read the submission ({err.strerror or err})") from err
    if isinstance(data, dict) and "predictions" in data:
        preds = data["predictions"]
        merged: dict = {}
        for part in preds if isinstance(preds, list) else [preds]:
            merged.update(part)
        data = merged
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a dict token -> trajectory")
    if intervals is not None:
        intervals.update({str(k): i for k, v in data.items() if (i := _interval_of(v)) is not None})
    return {str(k): _poses_of(v, str(k)) for k, v in data.items()}
