"""Differential test of the scorer's map logic (classified grid + banded point-in-polygon index) against an
independent shapely reference of NAVSIM's ego areas (docs/navsim_scoring.md §5.1): DAC and DDC of random plans over random maps
with many-vertex, non-convex, holed polygons, lanes and roadblocks, corners exactly on shared edges."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

shapely = pytest.importorskip("shapely")
from shapely.geometry import Point, Polygon  # noqa: E402

from mojito.scoring import MAP_LAYERS, PolygonSet, ScoringScene, pdm_score  # noqa: E402

T0 = 1_700_000_000_000_000
LANE, ROADBLOCK, CARPARK = MAP_LAYERS["LANE"], MAP_LAYERS["ROADBLOCK"], MAP_LAYERS["CARPARK_AREA"]


def wavy_strip(y0: float, y1: float, amp: float, n: int = 120) -> np.ndarray:
    """A strip along x with wavy long sides (many vertices, non-convex)."""
    x = np.linspace(-40, 160, n)
    lo = np.stack([x, y0 + amp * np.sin(x / 7.0)], 1)
    hi = np.stack([x[::-1], y1 + amp * np.sin(x[::-1] / 7.0)], 1)
    return np.concatenate([lo, hi])


def make_scene(lanes: int, width: float, amp: float, hole: bool, carpark: bool, y0: float, v0: float) -> ScoringScene:
    polys, layers, ids, route = [], [], [], []
    for i in range(lanes):
        strip = wavy_strip(i * width - width / 2, (i + 1) * width - width / 2, amp)
        polys.append(strip), layers.append(LANE), ids.append(f"lane{i}")
        if i < 2:
            route.append(f"lane{i}")
    rb = wavy_strip(-width / 2, lanes * width - width / 2, amp)
    if hole:  # a traffic island inside the roadblock
        polys.append((rb, [np.array([[30, 0.2], [60, 0.2], [60, width * 0.8], [30, width * 0.8]], float)]))
    else:
        polys.append(rb)
    layers.append(ROADBLOCK), ids.append("rb")
    if carpark:
        polys.append(np.array([[0, -width / 2 - 12], [40, -width / 2 - 12], [40, -width / 2], [0, -width / 2]], float))
        layers.append(CARPARK), ids.append("cp")
    t = np.arange(51) * 0.1
    pdm = np.zeros((51, 11))
    pdm[:, 0], pdm[:, 3] = v0 * t, v0
    ego = np.zeros(11)
    ego[1], ego[3] = y0, v0
    return ScoringScene.from_boxes(
        token="r", log_name="l", timepoint_us=T0, version="v1", scene_type=0, ego_state=ego, pdm_states=pdm,
        pdm_times_us=T0 + np.arange(51, dtype=np.int64) * 100_000, box_step=[], box_track=[], box_pose=[],
        box_size=[], box_velocity=[], track_types=[], track_tokens=[], num_steps=51,
        map_polygons=PolygonSet.from_list(polys), map_layers=layers, map_ids=ids, route_lane_ids=route,
        centerline=np.stack([np.linspace(-40, 160, 201), np.zeros(201), np.zeros(201)], 1),
    )  # fmt: skip


def reference_dac_ddc(scene: ScoringScene, states: np.ndarray) -> tuple[float, float]:
    shapes = []
    for p in range(len(scene.map_polygons)):
        rings = [scene.map_polygons.xy[scene.map_polygons.ring_start[r] : scene.map_polygons.ring_start[r + 1]]
                 for r in range(scene.map_polygons.poly_ring_start[p], scene.map_polygons.poly_ring_start[p + 1])]  # fmt: skip
        shapes.append(Polygon(rings[0], rings[1:]))
    drivable = [s for s, l in zip(shapes, scene.map_layers) if l in (ROADBLOCK, CARPARK, MAP_LAYERS["INTERSECTION"])]
    route = [s for s, l, i in zip(shapes, scene.map_layers, scene.map_ids) if l == LANE and i in scene.route_lane_ids]
    off_road, oncoming, centres = False, [], []
    for s in states:
        c, sn = np.cos(s[2]), np.sin(s[2])
        ctr = np.array([s[0] + 1.461 * c, s[1] + 1.461 * sn])
        corners = [ctr + lo * 2.588 * np.array([c, sn]) + la * 1.1485 * np.array([-sn, c])
                   for lo, la in ((1, 1), (-1, 1), (-1, -1), (1, -1))]  # fmt: skip
        if not all(any(d.contains(Point(*q)) for d in drivable) for q in corners):
            off_road = True
        oncoming.append(not any(r.contains(Point(*ctr)) for r in route))
        centres.append(ctr)
    centres = np.array(centres)
    prog = np.zeros(len(states))
    prog[1:] = np.linalg.norm(centres[1:] - centres[:-1], axis=-1)
    prog[~np.array(oncoming)] = 0.0
    worst = max(prog[max(0, k - 10) : k + 1].sum() for k in range(len(prog)))
    ddc = 1.0 if worst < 2.0 else (0.5 if worst < 6.0 else 0.0)
    return (0.0 if off_road else 1.0), ddc


@settings(max_examples=40, deadline=None)
@given(
    lanes=st.integers(1, 4),
    width=st.sampled_from([3.0, 3.5, 3.7]),
    amp=st.sampled_from([0.0, 0.3, 1.2]),
    hole=st.booleans(),
    carpark=st.booleans(),
    y0=st.sampled_from([-2.5, -1.0, 0.0, 0.35, 1.75, 3.5, 5.0]),
    v0=st.sampled_from([2.0, 6.0, 11.0]),
    swerve=st.floats(-1.5, 1.5),
)
def test_dac_ddc_match_shapely_reference(lanes, width, amp, hole, carpark, y0, v0, swerve) -> None:
    scene = make_scene(lanes, width, amp, hole, carpark, y0, v0)
    k = np.arange(1, 9)
    traj = np.stack([0.5 * k * v0, swerve * (k / 8.0) ** 2 * 3, swerve * 0.1 * k / 8], 1)
    got = pdm_score(scene, traj, details=True)
    dac, ddc = reference_dac_ddc(scene, got["debug"]["simulated_states"])
    assert got["drivable_area_compliance"] == dac
    assert got["driving_direction_compliance"] == ddc
