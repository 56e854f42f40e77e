"""`pdm_score` / `pdm_score_many`: the NAVSIM PDM score of trajectories, computed by the C++ core.

The official result columns (NAVSIM v1.1 `PDMResults`, v2.2 `pdm_score()` rows) are returned per version:
- v1: no_at_fault_collisions, drivable_area_compliance, ego_progress, time_to_collision_within_bound, comfort,
  driving_direction_compliance (weight 0), score (= PDMS).
- v2: no_at_fault_collisions, drivable_area_compliance, driving_direction_compliance,
  traffic_light_compliance, ego_progress, time_to_collision_within_bound, lane_keeping, history_comfort,
  multiplicative_metrics_prod, pdm_score (NAVSIM's own column: computed before the human filter), and score
  = NC·DAC·DDC·TLC·(5EP+5TTC+2LK+2HC)/14 from the post-filter values (the one-stage final score without
  EC). With `previous`, also two_frame_extended_comfort and epdms (the /16 form with EC).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from mojito import _core
from mojito.scoring.scene import ScoringScene

V1_COLUMNS = (
    "no_at_fault_collisions", "drivable_area_compliance", "ego_progress",
    "time_to_collision_within_bound", "comfort", "driving_direction_compliance", "score",
)  # fmt: skip
V2_COLUMNS = (
    "no_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
    "traffic_light_compliance", "ego_progress", "time_to_collision_within_bound", "lane_keeping",
    "history_comfort", "multiplicative_metrics_prod", "pdm_score", "score",
)  # fmt: skip
EC_COLUMNS = ("two_frame_extended_comfort", "epdms")

# Few proposals: no map index (each evaluation walks the map polygons' edges once for all its points; cheap
# to set up); batches: a classified grid over the whole map with this many cells along its longer side
# (more cells answer more point queries without an edge test). Same answers either way.
INDEX_CELLS_DENSE = 192


def _version(scene: ScoringScene, version: str | None) -> int:
    v = scene.version if version is None else version
    if v not in ("v1", "v2"):
        raise ValueError(f"version must be 'v1' or 'v2', got {v!r}")
    return 1 if v == "v1" else 2


def prepare(scene: ScoringScene, version: str | None = None, *, dense_index: bool = False) -> _core.PreparedScene:
    """The C++ scene (spatial index, simulated PDM-Closed and human), cached on the scene object.

    dense_index: a fine grid over the whole map, slower to build but faster per proposal (used for batches);
    otherwise no map index: each evaluation walks the polygons' edges once (same answers everywhere).
    A `ScoringScene` is treated as immutable once scored; call `scene.__dict__.pop('_prepared', None)` after
    editing one in place."""
    v = _version(scene, version)
    cache = scene.__dict__.setdefault("_prepared", {})
    key = (v, dense_index)
    if key in cache:
        return cache[key]
    prepared = _core.PreparedScene(_core_scene(scene), v, INDEX_CELLS_DENSE, dense_index)
    cache[key] = prepared
    return prepared


def _core_scene(scene: ScoringScene):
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


def _check_trajectory(trajectory) -> np.ndarray:
    t = np.asarray(trajectory, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0:
        raise ValueError(f"trajectory must be (T, 3) poses (x, y, heading), got shape {t.shape}")
    # NaN / infinite values: the C++ binding rejects them with the same ValueError while copying the poses
    return np.ascontiguousarray(t)


def _columns(raw: dict, version: int) -> dict[str, float]:
    names = V1_COLUMNS if version == 1 else V2_COLUMNS
    return {k: float(raw[k]) for k in names}


def pdm_score(
    scene: ScoringScene,
    trajectory,
    *,
    version: str | None = None,
    previous: tuple[ScoringScene, object] | None = None,
    interval: float = 0.5,
    details: bool = False,
) -> dict:
    """PDM score of one trajectory ((T, 3) poses at `interval` s in the ego rear-axle frame).

    `previous=(scene_prev, trajectory_prev)` (v2): the frame 0.5 s earlier of the same log; adds
    `two_frame_extended_comfort` and `epdms`. `details=True` adds diagnostics under "debug"."""
    traj = _check_trajectory(trajectory)
    v = _version(scene, version)
    # the diagnostics and simulated states only where they are read (details, extended comfort)
    full = details or previous is not None
    cache = scene.__dict__.setdefault("_prepared", {})
    prepared = cache.get((v, False))
    if prepared is None:
        # a fresh scene: prepared (PDM-Closed simulated and scored) and scored in one call, the reference and
        # the proposal sharing one pass over the map polygons; the same results as prepare() then score()
        prepared, raw = _core.prepare_and_score(_core_scene(scene), v, INDEX_CELLS_DENSE, False, traj, interval, full)
        cache[(v, False)] = prepared
    else:
        raw = prepared.score(traj, interval, full)
    out: dict = _columns(raw, v)
    if previous is not None:
        if v != 2:
            raise ValueError("extended comfort (previous=...) is a v2 metric")
        prev_scene, prev_traj = previous
        if prev_scene.log_name != scene.log_name:
            raise ValueError("the previous scene must come from the same log")
        dt = (scene.timepoint_us - prev_scene.timepoint_us) * 1e-6
        prev_raw = prepare(prev_scene, "v2").score(_check_trajectory(prev_traj), interval)
        ec = _core.extended_comfort(raw["simulated_states"], prev_raw["simulated_states"], dt)
        out["two_frame_extended_comfort"] = ec
        out["epdms"] = out["multiplicative_metrics_prod"] * (
            5 * out["ego_progress"] + 5 * out["time_to_collision_within_bound"] + 2 * out["lane_keeping"]
            + 2 * out["history_comfort"] + 2 * ec
        ) / 16.0  # fmt: skip
    if details:
        out["debug"] = {k: raw[k] for k in raw if k not in out}
    return out


def pdm_score_many(
    scenes: ScoringScene | Sequence[ScoringScene],
    trajectories,
    *,
    version: str | None = None,
    interval: float = 0.5,
    num_threads: int = 0,
) -> dict[str, np.ndarray] | list[dict[str, float]]:
    """Many proposals of one scene, or one trajectory per scene, scored in parallel in C++.

    - one scene + (K, T, 3) trajectories -> dict of (K,) arrays (official column names);
    - a sequence of N scenes + N (T, 3) trajectories -> list of N result dicts.
    Results do not depend on `num_threads` (<= 0: all cores)."""
    if isinstance(scenes, ScoringScene):
        t = np.asarray(trajectories, dtype=np.float64)
        if t.ndim != 3 or t.shape[2] != 3 or t.shape[1] == 0:
            raise ValueError(f"trajectories must be (K, T, 3), got shape {t.shape}")
        if not np.all(np.isfinite(t)):  # before the scene is prepared (the binding would say the same after)
            raise ValueError("trajectory holds NaN or infinite values")
        v = 1 if (version or scenes.version) == "v1" else 2
        prepared = prepare(scenes, version, dense_index=len(t) >= 64)
        raw = prepared.score_many(np.ascontiguousarray(t), interval, num_threads)
        names = V1_COLUMNS if v == 1 else V2_COLUMNS
        return {k: np.asarray(raw[k]) for k in names}
    scenes = list(scenes)
    trajs = [_check_trajectory(t) for t in trajectories]
    if len(trajs) != len(scenes):
        raise ValueError(f"{len(scenes)} scenes but {len(trajs)} trajectories")
    prepared = [prepare(s, version) for s in scenes]
    raws = _core.score_scenes(prepared, trajs, interval, num_threads)
    return [_columns(r, 1 if (version or s.version) == "v1" else 2) for r, s in zip(raws, scenes)]
