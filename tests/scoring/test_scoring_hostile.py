"""Hostile scenes and trajectories: each ends in ValueError / TypeError naming what is wrong, or in the correct
result, within seconds; never a crash, a hang, a MemoryError or a RuntimeError.

Scenes are edited in place after construction (bypassing ScoringScene.validate), so the checks exercised are
the C++ ones (src/scoring/validation.cpp) that every C++ caller gets too."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from mojito import _core
from mojito.scoring import MAP_LAYERS, PolygonSet, pdm_score, pdm_score_many, prepare
from test_scoring_spec import cv, straight_scene

shapely = pytest.importorskip("shapely")
from shapely.geometry import LineString, Point  # noqa: E402

SECONDS = 10.0  # generous for a loaded 2-core machine; the cases below take milliseconds when idle


def _fast(fn):
    start = time.perf_counter()
    out = fn()
    assert time.perf_counter() - start < SECONDS
    return out


# ---------------------------------------------------------------------------------------------------------
# times
# ---------------------------------------------------------------------------------------------------------


def test_past_time_far_in_the_past_is_refused() -> None:
    """past_times_us[0] = -1 once grew the HC history loop to ~1.6e10 samples (MemoryError)."""
    scene = straight_scene(version="v2")
    scene.past_times_us[0] = -1
    with pytest.raises(ValueError, match=r"past_times_us spans \d+ µs, more than the 20000000"):
        _fast(lambda: pdm_score(scene, cv(5.0)))


@pytest.mark.parametrize("field", ["past_times_us", "pdm_times_us"])
def test_non_monotonic_times_are_refused(field: str) -> None:
    scene = straight_scene(version="v2")
    times = getattr(scene, field)
    times[1], times[2] = times[2], times[1]
    with pytest.raises(ValueError, match=f"{field} must increase strictly"):
        pdm_score(scene, cv(5.0))


@pytest.mark.parametrize("t0", [2**62, -(2**62)])
def test_absurd_timepoint_is_refused(t0: int) -> None:
    scene = straight_scene()
    scene.timepoint_us = t0
    with pytest.raises(ValueError, match="timepoint_us = .* outside"):
        pdm_score(scene, cv(5.0))


def test_history_within_the_span_bound_is_scored() -> None:
    """A 19 s history (190 samples, beyond NAVSIM's 1.5 s) is still a valid scene: HC is computed."""
    scene = straight_scene(version="v2")
    tp = np.linspace(-19.0, 0.0, 39)
    past = np.zeros((39, 11))
    past[:, 0], past[:, 3] = 5.0 * tp, 5.0
    scene.past_states, scene.past_times_us = past, scene.timepoint_us + (tp * 1e6).astype(np.int64)
    assert _fast(lambda: pdm_score(scene, cv(5.0)))["history_comfort"] == 1.0


# ---------------------------------------------------------------------------------------------------------
# intervals
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("interval", [np.inf, -np.inf, np.nan, 0.0, -0.5, 1e-9, 1e6])
def test_bad_interval_is_refused(interval: float) -> None:
    with pytest.raises(ValueError, match="interval must be within"):
        pdm_score(straight_scene(), cv(5.0), interval=interval)
    with pytest.raises(ValueError, match="interval must be within"):
        pdm_score_many(straight_scene(), np.stack([cv(5.0)] * 3), interval=interval)


@pytest.mark.parametrize("interval", [np.inf, np.nan, 0.0])
def test_bad_human_interval_is_refused(interval: float) -> None:
    scene = straight_scene(version="v2")
    scene.human_trajectory = cv(5.0)
    scene.human_interval = interval
    with pytest.raises(ValueError, match="human_interval must be within"):
        pdm_score(scene, cv(5.0))


def test_interval_at_the_bounds_is_scored() -> None:
    k = np.arange(1, 4001)[:, None]
    fine = np.hstack([5.0 * 0.001 * k, 0 * k, 0 * k])  # 4 s at 1 ms
    assert pdm_score(straight_scene(), fine, interval=1e-3)["score"] == 1.0


# ---------------------------------------------------------------------------------------------------------
# finite but huge values
# ---------------------------------------------------------------------------------------------------------


def _obstacle_scene():
    car = dict(type="VEHICLE", length=4.0, width=2.0, x=lambda t: 30.0, y=lambda t: 0.0)
    return straight_scene(version="v2", obstacles=[car])


HUGE = [
    ("ego_state", lambda s: s.ego_state.__setitem__(0, 1e300), r"ego_state x = 1e\+300 is outside ±1e\+07 m"),
    ("ego speed", lambda s: s.ego_state.__setitem__(3, 1e300), r"ego_state vx = 1e\+300 is outside ±1000 m/s"),
    ("pdm_states", lambda s: s.pdm_states.__setitem__((7, 5), -1e300), r"pdm_states\[7\] ax"),
    ("past_states", lambda s: s.past_states.__setitem__((1, 9), 1e300), r"past_states\[1\] yaw_rate"),
    ("box_corners", lambda s: s.box_corners.__setitem__((3, 2, 1), 1e300), r"box_corners\[3\]\[2\] y"),
    ("track_velocity", lambda s: s.track_velocity.__setitem__((0, 0), 1e300), r"track_velocity\[0\] x"),
    ("map", lambda s: s.map_polygons.xy.__setitem__((2, 1), -1e300), r"map_polygons.xy\[2\] y"),
    ("centerline", lambda s: s.centerline.__setitem__((4, 0), 1e300), r"centerline\[4\] x"),
    ("nan centerline", lambda s: s.centerline.__setitem__((4, 0), np.nan), r"centerline\[4\] x holds NaN"),
    ("human", lambda s: setattr(s, "human_trajectory", cv(5.0) * [1e300, 1, 1]), r"human_trajectory\[0\] x"),
]  # fmt: skip


@pytest.mark.parametrize("name, edit, match", HUGE, ids=[h[0] for h in HUGE])
def test_huge_scene_values_are_refused(name, edit, match) -> None:
    scene = _obstacle_scene()
    edit(scene)
    with pytest.raises(ValueError, match=match):
        pdm_score(scene, cv(5.0))


@pytest.mark.parametrize("column, value", [(0, 1e300), (1, -1e8), (2, 1e4), (0, np.inf)])
def test_huge_trajectory_values_are_refused(column: int, value: float) -> None:
    traj = cv(5.0)
    traj[3, column] = value
    with pytest.raises(ValueError, match=r"trajectory\[3\] (x|y|heading)"):
        pdm_score(straight_scene(), traj)
    with pytest.raises(ValueError, match=r"trajectories\[1\]\[3\]"):
        pdm_score_many(straight_scene(), np.stack([cv(5.0), traj]))


def test_extreme_values_inside_the_bounds_score_finite() -> None:
    """Poses at the coordinate bound and dynamics at theirs: finite scores in [0, 1] (or a named refusal)."""
    rng = np.random.default_rng(0)
    for i in range(60):
        scene = _obstacle_scene()
        scene.ego_state[3:] = rng.uniform(-1e3, 1e3, 8)
        scene.pdm_states[:, 3:] = rng.uniform(-1e3, 1e3, (51, 8))
        scale = 10.0 ** (i % 8)
        traj = rng.uniform(-1.0, 1.0, (8, 3)) * [scale, scale, min(scale, 1e3)]
        values = np.array(list(pdm_score(scene, traj).values()))
        assert np.all(np.isfinite(values)) and values.min() >= 0.0 and values.max() <= 1.0


# ---------------------------------------------------------------------------------------------------------
# structure and sizes
# ---------------------------------------------------------------------------------------------------------

STRUCTURE = [
    ("num_steps", lambda s: setattr(s, "num_steps", 10**9), "num_steps must be in"),
    ("num_steps low", lambda s: setattr(s, "num_steps", 30), "must be ascending within"),
    ("box_step order", lambda s: s.box_step.__setitem__(slice(None), s.box_step[::-1].copy()), "box_step must be ascending"),
    ("box_track", lambda s: s.box_track.__setitem__(0, 7), r"box_track\[0\] = 7 indexes outside the 1 tracks"),
    ("ring offsets", lambda s: s.map_polygons.ring_start.__setitem__(-1, 10**6), "map_polygons: ring offsets"),
    ("polygon offsets", lambda s: s.map_polygons.poly_ring_start.__setitem__(1, 0), "map_polygons: polygon 0 has no ring"),
    ("map_layers", lambda s: setattr(s, "map_layers", s.map_layers[:2]), "map_ids needs one entry per map polygon|map_layers"),
    ("past lengths", lambda s: setattr(s, "past_times_us", s.past_times_us[:2]), "past_states and past_times_us differ"),
]  # fmt: skip


@pytest.mark.parametrize("name, edit, match", STRUCTURE, ids=[h[0] for h in STRUCTURE])
def test_inconsistent_structure_is_refused(name, edit, match) -> None:
    scene = _obstacle_scene()
    edit(scene)
    with pytest.raises(ValueError, match=match):
        _fast(lambda: pdm_score(scene, cv(5.0)))


def test_core_scene_refuses_non_numeric_arrays() -> None:
    scene = straight_scene()
    m, r = scene.map_polygons, scene.red_light_polygons
    args = dict(
        original=True, timepoint_us=scene.timepoint_us, ego_state=scene.ego_state, pdm_states=scene.pdm_states,
        pdm_times_us=scene.pdm_times_us, track_types=scene.track_types, track_is_agent=scene.track_is_agent,
        track_velocity=scene.track_velocity, num_steps=scene.num_steps, box_step=scene.box_step,
        box_track=scene.box_track, box_corners=scene.box_corners, map_xy=m.xy, map_ring_start=m.ring_start,
        map_poly_ring_start=m.poly_ring_start, map_layers=scene.map_layers, map_ids=scene.map_ids,
        route_lane_ids=scene.route_lane_ids, centerline=scene.centerline, red_xy=r.xy, red_ring_start=r.ring_start,
        red_poly_ring_start=r.poly_ring_start, red_light_step=scene.red_light_step,
    )  # fmt: skip
    native = _core.PreparedScene(_core.Scene(**args), 1)
    assert native.score(cv(5.0), 0.5, False)["score"] == 1.0
    for key, bad in (("ego_state", scene.ego_state.astype(complex)), ("pdm_states", "abc"),
                     ("map_xy", m.xy > 0), ("pdm_times_us", scene.pdm_times_us.astype(float))):  # fmt: skip
        with pytest.raises(TypeError, match=key):
            _core.Scene(**{**args, key: bad})
    with pytest.raises(ValueError, match=r"box_corners: expected shape \(N, 4, 2\)"):
        _core.Scene(**{**args, "box_corners": np.zeros((3, 4))})
    with pytest.raises(TypeError, match="unexpected keyword argument 'ego'"):
        _core.Scene(**args, ego=scene.ego_state)
    with pytest.raises(TypeError, match="missing keyword argument 'centerline'"):
        _core.Scene(**{k: v for k, v in args.items() if k != "centerline"})


# ---------------------------------------------------------------------------------------------------------
# trajectories: types and shapes
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad",
    [cv(5.0).astype(complex), cv(5.0) > 1.0, cv(5.0).astype(str), [[None, 1.0, 2.0]] * 8, "poses", {"x": 1}],
    ids=["complex", "bool", "str", "object", "string", "dict"],
)
def test_non_numeric_trajectories_raise_type_error(bad) -> None:
    with pytest.raises(TypeError, match="real numbers"):
        pdm_score(straight_scene(), bad)
    with pytest.raises(TypeError):  # the private binding refuses them too, rather than casting
        prepare(straight_scene()).native.score(bad, 0.5, False)


def test_non_scenes_raise_type_error() -> None:
    with pytest.raises(TypeError, match="ScoringScene or a PreparedScene, got dict"):
        pdm_score({"token": "t"}, cv(5.0))
    with pytest.raises(TypeError, match="prepare\\(\\) takes a ScoringScene, got PreparedScene"):
        prepare(prepare(straight_scene()))


@pytest.mark.parametrize("shape", [(8,), (8, 2), (0, 3), (2, 8, 3), (8, 4)])
def test_wrong_trajectory_shapes_raise_value_error(shape) -> None:
    with pytest.raises(ValueError, match=r"\(T, 3\)"):
        pdm_score(straight_scene(), np.zeros(shape))


def test_torch_tensors_are_detached() -> None:
    torch = pytest.importorskip("torch")
    want = pdm_score(straight_scene(), cv(5.0) + [0.0, 0.3, 0.01])
    t = torch.tensor(cv(5.0) + [0.0, 0.3, 0.01], requires_grad=True)
    assert pdm_score(straight_scene(), t) == want
    assert pdm_score(straight_scene(), t.float())["score"] == pytest.approx(want["score"], abs=1e-6)
    many = pdm_score_many(straight_scene(), torch.stack([t, t]))
    assert many["score"].tolist() == [want["score"]] * 2
    with pytest.raises(TypeError, match="real numbers"):
        pdm_score(straight_scene(), torch.zeros(8, 3, dtype=torch.complex64))


# ---------------------------------------------------------------------------------------------------------
# maps and centerlines that would blow up an index
# ---------------------------------------------------------------------------------------------------------


def _with_extra_map(scene, polygons: list[np.ndarray]):
    """The scene with extra ROADBLOCK polygons appended to its map."""
    base = [scene.map_polygons.exterior(p) for p in range(len(scene.map_polygons))]
    scene.map_polygons = PolygonSet.from_list(base + polygons)
    scene.map_layers = np.concatenate([scene.map_layers, np.full(len(polygons), MAP_LAYERS["ROADBLOCK"], np.int8)])
    scene.map_ids = scene.map_ids + [f"x{i}" for i in range(len(polygons))]
    return scene


def _proposals(k: int) -> np.ndarray:
    rng = np.random.default_rng(3)
    return cv(5.0)[None] + rng.normal(scale=[0.5, 0.4, 0.03], size=(k, 8, 3)).cumsum(axis=1)


def test_many_huge_overlapping_polygons_fall_back_to_the_walk() -> None:
    """3,000 triangles spanning the whole map: a dense grid would hold ~1e8 entries; the index drops it
    (has_map_grid False) and answers as the edge walk does."""
    rng = np.random.default_rng(1)
    tris = [rng.uniform(-2000.0, 2000.0, (3, 2)) for _ in range(3000)]
    scene = _with_extra_map(straight_scene(), tris)
    dense = _fast(lambda: prepare(scene, dense_index=True))
    assert not dense.native.has_map_grid
    props = _proposals(80)
    got = _fast(lambda: pdm_score_many(dense, props))
    want = pdm_score_many(prepare(scene), props)
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_polygon_of_long_edges_is_located_without_bands() -> None:
    """A zigzag polygon whose 4,000 edges each cross its whole height: no band table (it would hold 128
    entries per edge); DAC / DDC as the walk gives them, and as in the real-scene grid (has_map_grid)."""
    x = np.linspace(-50.0, 200.0, 2000)
    zig = np.stack([x, np.where(np.arange(2000) % 2 == 0, -300.0, -250.0)], axis=1)
    poly = np.concatenate([zig, [[200.0, 400.0], [-50.0, 400.0]]])
    scene = _with_extra_map(straight_scene(y0=-0.8), [poly])
    dense = _fast(lambda: prepare(scene, dense_index=True))
    assert dense.native.has_map_grid
    props = _proposals(80)
    got, want = pdm_score_many(dense, props), pdm_score_many(prepare(scene), props)
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_centerline_of_long_crossing_segments_keeps_exact_distances() -> None:
    """40,000 centerline segments, each across the whole extent (a segment grid would hold ~1.7e8 entries):
    lane keeping from the exact distances, checked against shapely on the simulated centres."""
    n = 40_000
    corners = np.array([[-1e4, -1e4], [1e4, 1e4], [-1e4, 1e4], [1e4, -1e4]])
    line = np.concatenate([np.stack([np.arange(-50.0, 201.0), np.zeros(251)], 1), corners[np.arange(n) % 4]])
    scene = straight_scene(version="v2", y0=-0.45)
    scene.centerline = np.hstack([line, np.zeros((len(line), 1))])
    traj = cv(5.0) + [0.0, -0.2, 0.0]
    got = _fast(lambda: pdm_score(scene, traj, details=True))
    states = got["debug"]["simulated_states"]
    centres = states[:, :2] + 1.461 * np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], 1)
    ls, run, lk = LineString(line), 0, 1.0
    for c in centres:
        run = run + 1 if ls.distance(Point(*c)) > 0.5 else 0
        lk = 0.0 if run >= 20 else lk
    assert got["lane_keeping"] == lk


# ---------------------------------------------------------------------------------------------------------
# kernels and threads
# ---------------------------------------------------------------------------------------------------------


def test_oversized_filters_are_refused() -> None:
    with pytest.raises(ValueError, match="window <= 1024"):
        _fast(lambda: _core.savgol_filter(np.zeros(5000), 2001, 2))
    with pytest.raises(ValueError, match="polyorder and deriv <= 16"):
        _fast(lambda: _core.savgol_filter(np.zeros(1000), 1000, 999))
    with pytest.raises(ValueError, match="window <= 1024"):
        _fast(lambda: _core.comfort_checks(np.zeros((5000, 11)), 1))


def test_absurd_thread_counts_are_capped() -> None:
    props = _proposals(16)
    want = pdm_score_many(straight_scene(), props, num_threads=1)
    got = _fast(lambda: pdm_score_many(straight_scene(), props, num_threads=10**6))
    for key in want:
        np.testing.assert_array_equal(got[key], want[key])


def test_concurrent_python_threads_equal_serial() -> None:
    """The binding releases the GIL while scoring: two Python threads sharing one prepared scene get what
    a serial loop gets."""
    handle = prepare(straight_scene(version="v2"))
    props = _proposals(40)
    serial = [pdm_score(handle, p) for p in props]
    results: dict[int, dict] = {}

    def work(part: range) -> None:
        for i in part:
            results[i] = pdm_score(handle, props[i])

    threads = [threading.Thread(target=work, args=(range(k, 40, 2),)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [results[i] for i in range(40)] == serial
