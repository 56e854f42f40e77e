"""`prepare` / `pdm_score` / `pdm_score_many`: the NAVSIM PDM score of trajectories, computed by the C++ core.

A `ScoringScene` is plain data. `prepare(scene, version)` builds the C++ side once (spatial index, the
simulated and scored PDM-Closed reference, v2's human) and returns a `PreparedScene` handle that the caller
keeps: pass it instead of the scene to score more proposals without preparing again. Given a
`ScoringScene`, `pdm_score` / `pdm_score_many` prepare it, score, and discard the preparation (nothing is
cached on the scene).

The columns returned per version are `metrics.V1_COLUMNS` / `metrics.V2_COLUMNS` (NAVSIM v1.1 `PDMResults`,
v2.2 `pdm_score()` rows). v2's `pdm_score` is NAVSIM's own column (computed before the human filter) and
`score` = NC·DAC·DDC·TLC·(5EP+5TTC+2LK+2HC)/14 from the post-filter values (the one-stage final score
without EC). With `previous`, also two_frame_extended_comfort and epdms (the /16 form with EC).

Trajectories are (T, 3) poses (x, y, heading) of real numbers: numpy arrays, nested lists or torch tensors
(detached and moved to the CPU; scores carry no gradient). Bool, complex and string data raise TypeError,
wrong shapes ValueError; values outside the scorer's bounds raise ValueError naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from mojito import _core
from mojito.scoring.metrics import EC_KEY, frame_gap_reason, frame_gap_s, result_columns, weighted_score
from mojito.scoring.scene import ScoringScene

# Few proposals: no map index (each evaluation walks the map polygons' edges once for all its points; cheap
# to set up); batches: a classified grid over the whole map with this many cells along its longer side
# (more cells answer more point queries without an edge test). Same answers either way.
INDEX_CELLS_DENSE = 192
DENSE_BATCH = 64  # pdm_score_many of a ScoringScene builds the grid from this many proposals on


@dataclass(frozen=True, eq=False)
class PreparedScene:
    """A scene prepared for scoring with one NAVSIM version; immutable, safe to share between threads.

    Keep it and pass it to `pdm_score` / `pdm_score_many` in place of the `ScoringScene`; it holds the
    C++ scene (and keeps it alive), the scene's identity for extended-comfort pairing, and nothing else."""

    version: str  # "v1" or "v2"
    token: str
    log_name: str
    timepoint_us: int
    dense_index: bool  # a grid over the whole map (faster per proposal, slower to build)
    native: Any = field(repr=False)  # the private _core.PreparedScene

    @property
    def pdm_simulated_states(self) -> np.ndarray:
        """(41, 11) PDM-Closed states as re-simulated by the scorer."""
        return self.native.pdm_simulated_states

    @property
    def human_simulated_states(self) -> np.ndarray:
        """(41, 11) simulated human states of the v2 filter ((0, 11) when there is none)."""
        return self.native.human_simulated_states

    @property
    def pdm_metrics(self) -> dict[str, float]:
        """PDM-Closed's NC, DAC, DDC, TLC and raw progress (the metrics of its EP normalisation)."""
        return self.native.pdm_metrics


def _version(scene: ScoringScene | PreparedScene, version: str | None) -> str:
    if not isinstance(scene, (ScoringScene, PreparedScene)):
        raise TypeError(f"expected a ScoringScene or a PreparedScene, got {type(scene).__name__}")
    if isinstance(scene, PreparedScene):
        if version is not None and version != scene.version:
            raise ValueError(f"the scene was prepared for {scene.version}, not {version!r}")
        return scene.version
    v = scene.version if version is None else version
    if v not in ("v1", "v2"):
        raise ValueError(f"version must be 'v1' or 'v2', got {v!r}")
    return v


def _core_scene(scene: ScoringScene) -> Any:
    """The C++ Scene of a ScoringScene (its arrays, validated by the C++ scorer when it is prepared)."""
    if any("red_light" in t for t in scene.track_tokens):  # NAVSIM would skip such tracks entirely
        raise ValueError("track tokens containing 'red_light' are reserved for red-light polygons")
    m, r = scene.map_polygons, scene.red_light_polygons
    return _core.Scene(
        original=scene.scene_type == 0, timepoint_us=int(scene.timepoint_us), ego_state=scene.ego_state,
        pdm_states=scene.pdm_states, pdm_times_us=scene.pdm_times_us, track_types=scene.track_types,
        track_is_agent=scene.track_is_agent, track_velocity=scene.track_velocity, num_steps=int(scene.num_steps),
        box_step=scene.box_step, box_track=scene.box_track, box_corners=scene.box_corners, map_xy=m.xy,
        map_ring_start=m.ring_start, map_poly_ring_start=m.poly_ring_start, map_layers=scene.map_layers,
        map_ids=scene.map_ids, route_lane_ids=scene.route_lane_ids, centerline=scene.centerline, red_xy=r.xy,
        red_ring_start=r.ring_start, red_poly_ring_start=r.poly_ring_start, red_light_step=scene.red_light_step,
        human_trajectory=scene.human_trajectory, human_interval=float(scene.human_interval),
        past_states=scene.past_states, past_times_us=scene.past_times_us,
    )  # fmt: skip


def _handle(scene: ScoringScene, version: str, dense_index: bool, native: Any) -> PreparedScene:
    return PreparedScene(version, scene.token, scene.log_name, int(scene.timepoint_us), dense_index, native)


def prepare(scene: ScoringScene, version: str | None = None, *, dense_index: bool = False) -> PreparedScene:
    """The scene prepared for scoring with `version` (default: the scene's own).

    dense_index: a fine grid over the whole map, slower to build but faster per proposal (for batches);
    otherwise no map index: each evaluation walks the polygons' edges once (same answers either way).
    The handle does not follow later edits of `scene`: prepare again after changing it."""
    if not isinstance(scene, ScoringScene):
        raise TypeError(f"prepare() takes a ScoringScene, got {type(scene).__name__}")
    v = _version(scene, version)
    native = _core.PreparedScene(_core_scene(scene), 1 if v == "v1" else 2, INDEX_CELLS_DENSE, dense_index)
    return _handle(scene, v, dense_index, native)


def _poses(value: Any, name: str, ndim: int = 2) -> np.ndarray:
    """Trajectory poses as a dense float64 array: (T, 3) (ndim 2) or (K, T, 3) (ndim 3)."""
    if not isinstance(value, np.ndarray):
        if type(value).__module__.startswith("torch") and hasattr(value, "detach"):
            value = value.detach().cpu()  # a tensor that requires grad has no numpy view
        value = np.asarray(value)
    arr: np.ndarray = value
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must hold real numbers (float or int), got dtype {arr.dtype}")
    shape = "(T, 3)" if ndim == 2 else "(K, T, 3)"
    if arr.ndim != ndim or arr.shape[-1] != 3 or arr.shape[-2] == 0:
        raise ValueError(f"{name} must be {shape} poses (x, y, heading), got shape {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def extended_comfort(now_states: np.ndarray, previous_states: np.ndarray, dt_s: float) -> float:
    """Two-frame extended comfort (1.0 or 0.0) of the simulated states of a frame and of the frame dt_s
    earlier (`debug["simulated_states"]` of pdm_score(details=True)); ValueError where NAVSIM cannot pair
    them (metrics.frame_gap_reason)."""
    reason = frame_gap_reason(dt_s)
    if reason:
        raise ValueError(reason)
    return _core.extended_comfort(now_states, previous_states, dt_s)


def _score_one(scene: ScoringScene | PreparedScene, traj: np.ndarray, version: str, interval: float,
               full: bool) -> dict:  # fmt: skip
    """The binding's result dict of one trajectory; a ScoringScene is prepared and scored in one call (the
    reference and the proposal share one pass over the map) and the preparation discarded."""
    if isinstance(scene, PreparedScene):
        return scene.native.score(traj, interval, full)
    v = 1 if version == "v1" else 2
    _, raw = _core.prepare_and_score(_core_scene(scene), v, INDEX_CELLS_DENSE, False, traj, interval, full)
    return raw


def pdm_score(
    scene: ScoringScene | PreparedScene,
    trajectory: Any,
    *,
    version: str | None = None,
    previous: tuple[ScoringScene | PreparedScene, Any] | None = None,
    interval: float = 0.5,
    details: bool = False,
) -> dict:
    """PDM score of one trajectory ((T, 3) poses at `interval` s in the ego rear-axle frame).

    `previous=(scene_prev, trajectory_prev)` (v2): the frame 0.5 s earlier of the same log; adds
    `two_frame_extended_comfort` and `epdms`. `details=True` adds diagnostics under "debug"."""
    traj = _poses(trajectory, "trajectory")
    v = _version(scene, version)
    # the diagnostics and simulated states only where they are read (details, extended comfort)
    full = details or previous is not None
    raw = _score_one(scene, traj, v, interval, full)
    out: dict = {k: float(raw[k]) for k in result_columns(v)}
    if previous is not None:
        if v != "v2":
            raise ValueError("extended comfort (previous=...) is a v2 metric")
        prev_scene, prev_traj = previous
        if prev_scene.log_name != scene.log_name:
            raise ValueError("the previous scene must come from the same log")
        dt = frame_gap_s(prev_scene.timepoint_us, scene.timepoint_us)
        reason = frame_gap_reason(dt)
        if reason:
            raise ValueError(reason)
        prev_raw = _score_one(prev_scene, _poses(prev_traj, "previous trajectory"), _version(prev_scene, "v2"),
                              interval, True)  # fmt: skip
        out[EC_KEY] = _core.extended_comfort(raw["simulated_states"], prev_raw["simulated_states"], dt)
        out["epdms"] = weighted_score(out, "v2")
    if details:
        out["debug"] = {k: raw[k] for k in raw if k not in out}
    return out


def pdm_score_many(
    scenes: ScoringScene | PreparedScene | Sequence[ScoringScene | PreparedScene],
    trajectories: Any,
    *,
    version: str | None = None,
    interval: float = 0.5,
    num_threads: int = 0,
) -> dict[str, np.ndarray] | list[dict[str, float]]:
    """Many proposals of one scene, or one trajectory per scene, scored in parallel in C++.

    - one scene + (K, T, 3) trajectories -> dict of (K,) arrays (the version's columns); a ScoringScene
      is prepared for the call (with the dense map grid from 64 proposals on), a PreparedScene reused;
    - a sequence of N scenes + N (T, 3) trajectories -> list of N result dicts.
    Results do not depend on `num_threads` (<= 0: all cores)."""
    if isinstance(scenes, (ScoringScene, PreparedScene)):
        t = _poses(trajectories, "trajectories", ndim=3)
        prepared = scenes
        if isinstance(scenes, ScoringScene):
            prepared = prepare(scenes, version, dense_index=len(t) >= DENSE_BATCH)
        v = _version(prepared, version)
        raw = prepared.native.score_many(t, interval, num_threads)
        return {k: np.asarray(raw[k]) for k in result_columns(v)}
    scenes = list(scenes)
    trajs = [_poses(t, f"trajectories[{i}]") for i, t in enumerate(trajectories)]
    if len(trajs) != len(scenes):
        raise ValueError(f"{len(scenes)} scenes but {len(trajs)} trajectories")
    prepared = [s if isinstance(s, PreparedScene) else prepare(s, version) for s in scenes]
    versions = [_version(p, version) for p in prepared]
    raws = _core.score_scenes([p.native for p in prepared], trajs, interval, num_threads)
    return [{k: float(r[k]) for k in result_columns(v)} for r, v in zip(raws, versions)]
