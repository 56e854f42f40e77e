"""The hand-checkable vectors of docs/navsim_scoring.md §13 (S1–S4, T1–T14, C1–C11, EC), on scenes built directly
as ScoringScene: a flat straight road along +x, on-route lane/roadblock y ∈ [−1.85, 1.85] and an oncoming
lane/roadblock y ∈ [1.85, 5.55], centerline y = 0."""

from __future__ import annotations

import numpy as np
import pytest

from mojito import _core
from mojito.scoring import MAP_LAYERS, OBJECT_TYPES, PolygonSet, ScoringScene, pdm_score

T0_US = 1_650_000_000_123_456
FRONT = 4.049  # rear axle -> front bumper
REAR = 1.127  # rear axle -> rear bumper


def rect(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def straight_scene(
    v0: float = 5.0,
    pdm_speed: float | None = None,
    y0: float = 0.0,
    obstacles: list[dict] = (),
    version: str = "v1",
) -> ScoringScene:
    """The §13 common setup; obstacles: dicts with type, length, width, x(t), y(t), velocity."""
    pdm_speed = v0 if pdm_speed is None else pdm_speed
    steps = 51 if version == "v1" else 41
    t = np.arange(51) * 0.1
    pdm = np.zeros((51, 11))
    pdm[:, 0], pdm[:, 3] = pdm_speed * t, pdm_speed
    ego = np.zeros(11)
    ego[1], ego[3] = y0, v0
    box_step, box_track, box_pose, box_size, box_vel, types, tokens = [], [], [], [], [], [], []
    for i, ob in enumerate(obstacles):
        tokens.append(f"obj{i}")
        types.append(OBJECT_TYPES[ob["type"]])
        for k in range(steps):
            tk = 0.1 * k
            box_step.append(k)
            box_track.append(i)
            box_pose.append((ob["x"](tk), ob["y"](tk), 0.0))
            box_size.append((ob["length"], ob["width"]))
            box_vel.append(ob.get("velocity", (0.0, 0.0)))
    centerline = np.stack([np.arange(-50.0, 201.0), np.zeros(251), np.zeros(251)], axis=1)
    extra = {}
    if version == "v2":
        tp = np.array([-1.5, -1.0, -0.5, 0.0])
        past = np.zeros((4, 11))
        past[:, 0], past[:, 1], past[:, 3] = v0 * tp, y0, v0
        extra = dict(past_states=past, past_times_us=T0_US + (tp * 1e6).astype(np.int64))
    return ScoringScene.from_boxes(
        token="t", log_name="log", timepoint_us=T0_US, version=version, scene_type=0, ego_state=ego,
        pdm_states=pdm, pdm_times_us=T0_US + np.arange(51, dtype=np.int64) * 100_000,
        box_step=box_step, box_track=box_track, box_pose=box_pose, box_size=box_size, box_velocity=box_vel,
        track_types=types, track_tokens=tokens, num_steps=steps,
        map_polygons=PolygonSet.from_list([rect(-50, 200, -1.85, 1.85), rect(-50, 200, -1.85, 1.85),
                                           rect(-50, 200, 1.85, 5.55), rect(-50, 200, 1.85, 5.55)]),
        map_layers=[MAP_LAYERS["ROADBLOCK"], MAP_LAYERS["LANE"], MAP_LAYERS["ROADBLOCK"], MAP_LAYERS["LANE"]],
        map_ids=["rb1", "lane1", "rb2", "lane2"], route_lane_ids=["lane1"], centerline=centerline, **extra,
    )  # fmt: skip


def cv(v0: float) -> np.ndarray:
    k = np.arange(1, 9)
    return np.stack([0.5 * k * v0, np.zeros(8), np.zeros(8)], axis=1)


def stopped(kind: str, gap: float, length: float, width: float) -> dict:
    cx = FRONT + gap + length / 2
    return dict(type=kind, length=length, width=width, x=lambda t: cx, y=lambda t: 0.0)


def epdms16(r: dict, ec: float = 1.0) -> float:
    return r["multiplicative_metrics_prod"] * (
        5 * r["ego_progress"] + 5 * r["time_to_collision_within_bound"] + 2 * r["lane_keeping"]
        + 2 * r["history_comfort"] + 2 * ec
    ) / 16  # fmt: skip


# ----------------------------------------------------------------------------------------------------
# S1–S4: simulator
# ----------------------------------------------------------------------------------------------------


def simulated(v0: float, poses: np.ndarray) -> np.ndarray:
    return pdm_score(straight_scene(v0), poses, details=True)["debug"]["simulated_states"]


def test_s1_constant_velocity_is_exact() -> None:
    s = simulated(5.0, cv(5.0))
    np.testing.assert_allclose(s[:, 0], 5.0 * np.arange(41) * 0.1, atol=1e-12)
    np.testing.assert_allclose(s[:, 3], 5.0, atol=1e-12)
    assert np.abs(s[:, 5]).max() < 1e-12 and np.abs(s[:, 7]).max() < 1e-12


@pytest.mark.parametrize(
    "v0, poses, x, v, ax",
    [
        (10.0, lambda t: (10 * t - 1.25 * t**2, 0 * t, 0 * t), [9.1851, 15.8340, 19.8800, 21.7714],
         [7.8550, 5.2036, 2.6723, 1.2131], [-2.6164, -2.5363, -2.3305, -0.8390]),
        (5.0, lambda t: (5 * t + 0.75 * t**2, 0 * t, 0 * t), [5.4889, 12.4996, 21.0720, 30.9372],
         [6.2870, 7.8778, 9.3966, 10.2722], [1.5698, 1.5218, 1.3983, 0.5034]),
    ],
)  # fmt: skip
def test_s2_s4_braking_and_accelerating(v0, poses, x, v, ax) -> None:
    t = 0.5 * np.arange(1, 9)
    s = simulated(v0, np.stack(poses(t), axis=1))
    idx = [10, 20, 30, 40]
    np.testing.assert_allclose(s[idx, 0], x, atol=1e-4)
    np.testing.assert_allclose(s[idx, 3], v, atol=1e-4)
    np.testing.assert_allclose(s[idx, 5], ax, atol=1e-4)


def test_s3_left_arc() -> None:
    t = 0.5 * np.arange(1, 9)
    poses = np.stack([40 * np.sin(0.2 * t), 40 * (1 - np.cos(0.2 * t)), 0.2 * t], axis=1)
    s = simulated(8.0, poses)
    idx = [10, 20, 30, 40]
    want = [(7.9859, 0.3159, 0.14143), (15.6509, 2.4793, 0.44146), (22.4315, 6.6780, 0.67030), (28.3429, 12.0487, 0.81356)]
    np.testing.assert_allclose(s[idx, :3], want, atol=1e-4)
    np.testing.assert_allclose(s[idx, 3], 7.994, atol=2e-3)
    np.testing.assert_allclose(s[idx, 7], [0.10631, 0.10886, 0.06419, 0.05365], atol=1e-5)


def test_correct_difference_matrix_would_differ() -> None:
    """S2 depends on the banded-matrix quirk: the official x(4) = 21.7714 (a correct fit moves it 1.6 cm)."""
    t = 0.5 * np.arange(1, 9)
    s = simulated(10.0, np.stack([10 * t - 1.25 * t**2, 0 * t, 0 * t], axis=1))
    assert abs(s[40, 0] - 21.7714) < 1e-4


# ----------------------------------------------------------------------------------------------------
# T1–T14: end-to-end
# ----------------------------------------------------------------------------------------------------

CAR = dict(length=4.0, width=2.0)


def scenes(**kw) -> tuple[dict, dict]:
    v0 = kw.get("v0", 5.0)
    traj = kw.pop("trajectory", cv(v0))
    r1 = pdm_score(straight_scene(version="v1", **kw), traj)
    r2 = pdm_score(straight_scene(version="v2", **kw), traj)
    return r1, r2


def test_t1_free_road() -> None:
    r1, r2 = scenes(v0=5.0)
    assert r1["score"] == 1.0 and all(r1[k] == 1.0 for k in r1)
    assert r2["score"] == 1.0 and epdms16(r2) == 1.0


def test_t2_stopped_car_collision() -> None:
    r1, r2 = scenes(v0=5.0, pdm_speed=4.0, obstacles=[stopped("VEHICLE", 14.9, **CAR)])
    assert (r1["no_at_fault_collisions"], r1["time_to_collision_within_bound"], r1["ego_progress"], r1["score"]) == (0, 0, 0, 0)
    assert (r2["no_at_fault_collisions"], r2["time_to_collision_within_bound"], r2["ego_progress"], r2["score"]) == (0, 0, 1, 0)


def test_t3_ttc_horizon_differs_between_versions() -> None:
    r1, r2 = scenes(v0=5.0, obstacles=[stopped("VEHICLE", 22.0, **CAR)])
    assert r1["no_at_fault_collisions"] == 1 and r1["time_to_collision_within_bound"] == 0 and r1["ego_progress"] == 1
    assert r1["score"] == pytest.approx(7 / 12)
    assert r2["time_to_collision_within_bound"] == 1 and r2["score"] == 1.0


def test_t4_unreachable_car() -> None:
    r1, r2 = scenes(v0=5.0, obstacles=[stopped("VEHICLE", 30.0, **CAR)])
    assert r1["score"] == 1.0 and r2["score"] == 1.0


def test_t5_static_barrier_half_penalty() -> None:
    r1, r2 = scenes(v0=5.0, pdm_speed=4.0, obstacles=[stopped("BARRIER", 14.9, 1.0, 1.0)])
    assert r1["no_at_fault_collisions"] == 0.5 and r1["time_to_collision_within_bound"] == 0 and r1["ego_progress"] == 1
    assert r1["score"] == pytest.approx(0.5 * 7 / 12)
    assert r2["score"] == pytest.approx(0.5 * 9 / 14) and epdms16(r2) == pytest.approx(0.5 * 11 / 16)


def test_t6_off_road() -> None:
    r1, r2 = scenes(v0=5.0, y0=-0.8)
    assert r1["drivable_area_compliance"] == 0 and r1["ego_progress"] == 0 and r1["score"] == 0
    assert r2["drivable_area_compliance"] == 0 and r2["lane_keeping"] == 0 and r2["ego_progress"] == 1 and r2["score"] == 0


def test_t7_corners_in_different_drivable_polygons() -> None:
    r1, r2 = scenes(v0=5.0, y0=0.8)
    assert r1["score"] == 1.0
    assert r2["drivable_area_compliance"] == 1 and r2["lane_keeping"] == 0
    assert r2["score"] == pytest.approx(12 / 14) and epdms16(r2) == pytest.approx(14 / 16)


@pytest.mark.parametrize("v0, ddc", [(5.0, 0.5), (6.0, 0.0)])
def test_t8_t9_oncoming_lane(v0: float, ddc: float) -> None:
    r1, r2 = scenes(v0=v0, y0=3.7)
    assert r1["driving_direction_compliance"] == ddc and r1["score"] == 1.0  # DDC has weight 0 in v1
    assert r2["driving_direction_compliance"] == ddc and r2["lane_keeping"] == 0
    assert r2["score"] == pytest.approx(ddc * 12 / 14) and epdms16(r2) == pytest.approx(ddc * 14 / 16)


@pytest.mark.parametrize("y0, lk", [(-0.6, 0.0), (-0.4, 1.0)])
def test_t10_t11_lane_keeping(y0: float, lk: float) -> None:
    r1, r2 = scenes(v0=5.0, y0=y0)
    assert r1["score"] == 1.0
    assert r2["lane_keeping"] == lk and r2["score"] == pytest.approx((12 + 2 * lk) / 14)


def test_t12_small_progress_rule() -> None:
    r1, r2 = scenes(v0=1.0, pdm_speed=1.0)
    assert r1["ego_progress"] == 1 and r1["score"] == 1.0 and r2["score"] == 1.0


def test_t13_rear_end_while_stopped_is_not_at_fault() -> None:
    follower = dict(type="VEHICLE", length=4.0, width=2.0, x=lambda t: -REAR - 1.05 - 2.0 + 5 * t, y=lambda t: 0.0,
                    velocity=(5.0, 0.0))  # fmt: skip
    r1, r2 = scenes(v0=0.0, pdm_speed=0.0, trajectory=np.zeros((8, 3)), obstacles=[follower])
    assert r1["no_at_fault_collisions"] == 1 and r1["time_to_collision_within_bound"] == 1 and r1["score"] == 1.0
    assert r2["score"] == 1.0


def test_t14_cut_in_lateral_not_at_fault_but_ttc() -> None:
    cut_in = dict(type="VEHICLE", length=4.0, width=2.0, x=lambda t: 1.461 + 5 * t, y=lambda t: 3.7 - 0.5 * t,
                  velocity=(5.0, -0.5))  # fmt: skip
    r1, r2 = scenes(v0=5.0, obstacles=[cut_in])
    assert r1["no_at_fault_collisions"] == 1 and r1["time_to_collision_within_bound"] == 0
    assert r1["score"] == pytest.approx(7 / 12)
    assert r2["score"] == pytest.approx(9 / 14) and epdms16(r2) == pytest.approx(11 / 16)


def test_weighting_examples() -> None:
    assert (0.75 * 5 + 5 + 2) / 12 == pytest.approx(0.8958, abs=1e-4)
    assert epdms16(dict(multiplicative_metrics_prod=1, ego_progress=1, time_to_collision_within_bound=1,
                        lane_keeping=0, history_comfort=1)) == pytest.approx(0.875)  # fmt: skip


# ----------------------------------------------------------------------------------------------------
# C1–C11: comfort
# ----------------------------------------------------------------------------------------------------

T = np.arange(41) * 0.1


def states(**cols) -> np.ndarray:
    s = np.zeros((41, 11))
    s[:, 3] = 10.0
    index = dict(heading=2, ax=5, ay=6, yaw_rate=9)
    for k, v in cols.items():
        s[:, index[k]] = v
    return s


PASS = [True] * 6
COMFORT_VECTORS = [
    ("C1", dict(ax=-5.0 + 0 * T), [False, True, True, True, True, True], None),
    ("C2", dict(ax=-4.0 + 0 * T), PASS, None),
    ("C3", dict(ax=2.5 + 0 * T), [False, True, True, True, True, True], None),
    ("C4", dict(heading=1.0 * T), [True, True, True, True, True, False], None),
    ("C5", dict(heading=0.9 * T), PASS, None),
    ("C6", dict(heading=0.9 * T, yaw_rate=0.9 + 0 * T, ax=1.5 + 0 * T), PASS, [False, True, True, True, True, True]),
    ("C7", dict(ay=5.0 + 0 * T), [True, False, True, True, True, True], None),
    ("C8", dict(heading=0.5 * T**2), [True, True, True, True, True, False], None),
    ("C9", dict(heading=T**2), [True, True, True, True, False, False], None),
    # C10: docs/navsim_scoring.md §13: the filtered lon accel reaches 4.0 > 2.40, so the lon-acc
    # check must fail; the jerk checks (the point of the vector) pass.
    ("C10", dict(ax=T), [False, True, True, True, True, True], None),
    ("C11", dict(heading=0.35 * np.sin(2.5 * T)), [True, True, True, True, False, True], None),
]


@pytest.mark.parametrize("name, cols, v1, v2", COMFORT_VECTORS, ids=[c[0] for c in COMFORT_VECTORS])
def test_comfort_vectors(name, cols, v1, v2) -> None:
    s = states(**cols)
    assert list(_core.comfort_checks(s, 1)) == v1
    assert list(_core.comfort_checks(s, 2)) == (v1 if v2 is None else v2)


def test_c10_filter_values() -> None:
    acc = np.round(_core.savgol_filter(T.copy(), 8, 2), 8)
    np.testing.assert_allclose(acc[:7], [0, 0.1, 0.2, 0.3, 0.45, 0.55, 0.65], atol=1e-9)
    np.testing.assert_allclose(acc[-6:], [3.55, 3.65, 3.7, 3.8, 3.9, 4.0], atol=1e-9)
    jerk15 = np.round(_core.savgol_filter(acc, 15, 2, 1, 0.1), 8)
    assert jerk15[0] == pytest.approx(1.12639, abs=1e-5)
    assert jerk15.max() == pytest.approx(1.12639, abs=1e-5) and jerk15.min() == pytest.approx(0.87361, abs=1e-5)
    jerk41 = np.round(_core.savgol_filter(acc, 41, 2, 1, 0.1), 8)
    assert jerk41[0] == pytest.approx(1.05074, abs=1e-5) and jerk41[-1] == pytest.approx(0.94926, abs=1e-5)
    np.testing.assert_allclose(np.round(_core.savgol_filter(T.copy(), 41, 2), 8), T, atol=1e-9)


# ----------------------------------------------------------------------------------------------------
# EC
# ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "other, ec",
    [(dict(), 1.0), (dict(ax=0.69 + 0 * T), 1.0), (dict(ax=0.71 + 0 * T), 0.0), (dict(heading=0.11 * T), 0.0)],
)
def test_extended_comfort_vectors(other: dict, ec: float) -> None:
    assert _core.extended_comfort(states(), states(**other), 0.5) == ec
    assert _core.extended_comfort(states(**other), states(), 0.5) == ec


def test_extended_comfort_rejects_bad_frame_gap() -> None:
    with pytest.raises(ValueError, match="0 < dt < 0.55"):
        _core.extended_comfort(states(), states(), 0.6)
