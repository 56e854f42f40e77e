"""Scoring a folder of scenes: every scene of a NAVSIM metric-cache folder (or of our scene files) against the
trajectories handed in, one row per scene with every sub-metric, failures as rows with their reason.

v2 applies NAVSIM's one-stage EC protocol: a scene gets `two_frame_extended_comfort` and the /16 score when
the same log holds an original frame 0.5 s earlier (|Δt| ≤ 0.55 s) that was scored too; otherwise EC is NaN
and the score is the /14 form.
"""

from __future__ import annotations

import csv
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mojito.scoring.api import extended_comfort, pdm_score
from mojito.scoring.metrics import EC_KEY, V1_COLUMNS, V2_COLUMNS, Frame, one_stage_pairs, weighted_score
from mojito.scoring.metric_cache import iter_metric_cache_folder, load_metric_cache
from mojito.scoring.scene import ScoringScene, load_scene


def scene_files(root: Path) -> list[tuple[str, Path]]:
    """(token, file) of every scene under root (cache folder, scene folder, or one file)."""
    if root.is_file():
        return [(root.parent.name if root.suffix == ".pkl" else root.stem, root)]
    if not root.is_dir():
        raise ValueError(f"{root}: no such scene file or folder")
    npz = sorted(root.glob("*.npz"))
    if npz:
        return [(p.stem, p) for p in npz]
    return list(iter_metric_cache_folder(root))


def _load(path: Path) -> ScoringScene:
    return load_scene(path) if path.suffix == ".npz" else load_metric_cache(path)


@dataclass
class Row:
    """One scene's result: its sub-metrics when `valid`, else the reason it was not scored."""

    token: str
    log_name: str = ""
    timepoint_us: int = 0
    valid: bool = False
    reason: str = ""
    metrics: dict = field(default_factory=dict)
    states: np.ndarray | None = None
    original: bool = True  # NAVSIM's SceneFrameType ORIGINAL (False: a synthetic, second-stage scene)
    version: str = ""


TWO_STAGE = ("the scenes include SYNTHETIC (second-stage) scenes of NAVSIM's two-stage protocol (navhard): their "
             "reactive IDM traffic and the two-stage aggregation are not implemented here, so the result would not "
             "be NAVSIM's; pass --first-stage-only to score just the ORIGINAL scenes (labelled as such)")


def _score_one(job: tuple) -> Row:
    """Score one scene file (a worker's unit); every failure is the row's reason."""
    token, path, poses, version, interval = job
    row = Row(token)
    try:
        scene = _load(path)
        row.log_name, row.timepoint_us, row.original = scene.log_name, scene.timepoint_us, scene.scene_type == 0
        if poses is None:
            row.reason = "no trajectory for this token"
            return row
        row.version = version or scene.version
        res = pdm_score(scene, poses, version=version, interval=interval, details=True)
        row.states = res.pop("debug")["simulated_states"]
        row.metrics, row.valid = res, True
    except Exception as err:  # noqa: BLE001 - every failure is reported per scene, never dropped
        row.reason = f"{type(err).__name__}: {err}"
    return row


def score_folder(scenes_root: Path, trajectories: dict[str, np.ndarray], *, version: str | None, interval: float,
                 progress: bool = True, intervals: dict[str, float] | None = None, jobs: int = 1,
                 first_stage_only: bool = False) -> list[Row]:
    """Scores every scene (in `jobs` processes; the rows do not depend on it); failures become invalid rows
    with the reason. v2 rows get one-stage EC. `intervals` overrides `interval` per token (a submission's own
    trajectory sampling). Synthetic (two-stage) scenes are refused unless `first_stage_only` leaves them out."""
    from tqdm import tqdm

    if not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    intervals = intervals or {}
    files = scene_files(scenes_root)
    work = [(token, path, trajectories.get(token), version, intervals.get(token, interval)) for token, path in files]
    bar = tqdm(total=len(work), desc="scoring", unit="scene", disable=not progress)
    rows: list[Row] = []
    if jobs == 1 or len(work) < 2:
        for job in work:
            rows.append(_score_one(job))
            bar.update()
    else:
        with ProcessPoolExecutor(min(jobs, len(work))) as pool:
            for row in pool.map(_score_one, work, chunksize=max(1, len(work) // (8 * jobs))):
                rows.append(row)
                bar.update()
    bar.close()
    synthetic = [r for r in rows if not r.original]
    if synthetic and not first_stage_only:
        raise ValueError(f"{scenes_root}: {len(synthetic)} of {len(rows)} {TWO_STAGE}")
    for r in synthetic:
        r.valid, r.metrics, r.states = False, {}, None
        r.reason = "synthetic (second-stage) scene: left out by --first-stage-only"
    _one_stage_extended_comfort(rows)
    missing = set(trajectories) - {t for t, _ in files}
    for token in sorted(missing):
        rows.append(Row(token, reason="trajectory given but no scene with this token"))
    return rows


def _one_stage_extended_comfort(rows: list[Row]) -> None:
    """NAVSIM's one-stage protocol (`mojito.scoring.metrics.one_stage_pairs`, the rule `mojito eval` uses too):
    each scored v2 ORIGINAL frame paired with the one before it in its log; EC goes to the later frame, whose
    score becomes the /16 form. A pair NAVSIM could not compare keeps EC NaN and says why in `reason`."""
    scored = [r for r in rows if r.valid and r.version == "v2"]
    for r in scored:
        r.metrics[EC_KEY] = math.nan
    for pair in one_stage_pairs([Frame(r.log_name, r.timepoint_us, r.original) for r in scored]):
        now, prev = scored[pair.now], scored[pair.previous]
        if pair.reason:
            now.reason = pair.reason
            continue
        now.metrics[EC_KEY] = extended_comfort(now.states, prev.states, pair.dt_s)
        now.metrics["score"] = weighted_score(now.metrics, "v2")


def write_csv(rows: list[Row], path: Path) -> list[str]:
    versions = {r.version for r in rows if r.valid}
    cols = list(V2_COLUMNS if "v2" in versions else V1_COLUMNS)
    if "v2" in versions:
        cols.insert(cols.index("score"), "two_frame_extended_comfort")
    header = ["token", "log_name", "valid", "reason", *cols]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([r.token, r.log_name, r.valid, r.reason, *[r.metrics.get(c, "") for c in cols]])
    return cols


def aggregate(rows: list[Row], cols: list[str]) -> dict[str, float]:
    valid = [r for r in rows if r.valid]
    out = {}
    for c in cols:
        vals = np.array([r.metrics.get(c, math.nan) for r in valid], dtype=float)
        out[c] = float(np.nanmean(vals)) if len(vals) and not np.all(np.isnan(vals)) else math.nan
    return out
