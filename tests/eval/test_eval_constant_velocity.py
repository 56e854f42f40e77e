"""`mojito eval` of the constant-velocity agent reproduces hand-computable PDM scores (docs/navsim_scoring.md §13).

The scenes are the straight-road vectors of docs/navsim_scoring.md §13: on-route lane + roadblock y ∈ [−1.85, 1.85], oncoming lane +
roadblock y ∈ [1.85, 5.55], centerline y = 0, ego rear axle at (0, y0) driving +x at v0. The agent sees only
its status (speed v0), plans (0.5k·v0, 0, 0), and the whole evaluation path (batching, planning, scoring,
tables, CSV) runs on it.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

scoring = pytest.importorskip("mojito.scoring")
if not hasattr(scoring, "pdm_score"):
    pytest.skip("mojito.scoring.pdm_score is not built yet", allow_module_level=True)

from mojito.agents import ConstantVelocityAgent, constant_velocity_plan  # noqa: E402
from mojito.eval.evaluate import evaluate, hard_subset, subset, write_csv  # noqa: E402
from mojito.eval.scenes import EvalScene  # noqa: E402
from mojito.report.tables import agent_table as table  # noqa: E402

FRONT = 4.049  # Pacifica: rear axle to front bumper


def _rect(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def straight_scene(token: str, v0: float, *, y0: float = 0.0, pdm_speed: float | None = None,
                   obstacle: tuple[str, float] | None = None) -> scoring.ScoringScene:
    """The common set-up of docs/navsim_scoring.md §13; `obstacle` = (kind, gap from the ego's front bumper to its rear face)."""
    from mojito.scoring import MAP_LAYERS, OBJECT_TYPES, PolygonSet, ScoringScene

    steps, t0 = 51, 1_000_000
    ref = v0 if pdm_speed is None else pdm_speed
    k = np.arange(steps)
    pdm = np.zeros((steps, 11))
    pdm[:, 0], pdm[:, 3] = ref * 0.1 * k, ref
    ego = np.zeros(11)
    ego[1], ego[3] = y0, v0
    cx = np.arange(-50.0, 201.0)
    box = dict(box_step=[], box_track=[], box_pose=[], box_size=[], box_velocity=[], track_types=[], track_tokens=[])
    if obstacle is not None:
        kind, gap = obstacle
        length, width = (4.0, 2.0) if kind == "VEHICLE" else (1.0, 1.0)
        box.update(box_step=k, box_track=np.zeros(steps, int), box_pose=[[FRONT + gap + length / 2, 0.0, 0.0]] * steps,
                   box_size=[[length, width]] * steps, box_velocity=np.zeros((steps, 2)),
                   track_types=[OBJECT_TYPES[kind]], track_tokens=["obstacle"])
    return ScoringScene.from_boxes(
        token=token, log_name=f"log_{token}", timepoint_us=t0, version="v1", scene_type=0, ego_state=ego,
        pdm_states=pdm, pdm_times_us=t0 + 100_000 * k, num_steps=steps,
        map_polygons=PolygonSet.from_list([_rect(-50, 200, -1.85, 1.85), _rect(-50, 200, -1.85, 1.85),
                                           _rect(-50, 200, 1.85, 5.55), _rect(-50, 200, 1.85, 5.55)]),
        map_layers=[MAP_LAYERS["LANE"], MAP_LAYERS["ROADBLOCK"], MAP_LAYERS["LANE"], MAP_LAYERS["ROADBLOCK"]],
        map_ids=["lane1", "rb1", "lane2", "rb2"], route_lane_ids=["lane1"],
        centerline=np.stack([cx, np.zeros_like(cx), np.zeros_like(cx)], axis=1), **box)


# id: (scene arguments, expected v1 sub-scores, expected PDMS) — docs/docs/navsim_scoring.md §13, T1-T6, T12
VECTORS = {
    "T1": (dict(v0=5.0), dict(no_at_fault_collisions=1, drivable_area_compliance=1, ego_progress=1,
                              time_to_collision_within_bound=1, comfort=1), 1.0),
    "T2": (dict(v0=5.0, pdm_speed=4.0, obstacle=("VEHICLE", 14.9)),
           dict(no_at_fault_collisions=0, time_to_collision_within_bound=0, ego_progress=0), 0.0),
    "T3": (dict(v0=5.0, obstacle=("VEHICLE", 22.0)),
           dict(no_at_fault_collisions=1, time_to_collision_within_bound=0, ego_progress=1), 7 / 12),
    "T4": (dict(v0=5.0, obstacle=("VEHICLE", 30.0)), dict(no_at_fault_collisions=1, time_to_collision_within_bound=1), 1.0),
    "T5": (dict(v0=5.0, pdm_speed=4.0, obstacle=("BARRIER", 14.9)),
           dict(no_at_fault_collisions=0.5, time_to_collision_within_bound=0, ego_progress=1), 0.5 * 7 / 12),
    "T6": (dict(v0=5.0, y0=-0.8), dict(drivable_area_compliance=0, ego_progress=0), 0.0),
    "T12": (dict(v0=1.0), dict(ego_progress=1), 1.0),
}


def _status(v0: float) -> torch.Tensor:
    return torch.tensor([0.0, 1.0, 0.0, 0.0, v0, 0.0, 0.0, 0.0])  # command "straight", velocity (v0, 0)


def test_constant_velocity_plan_is_navsims():
    status = torch.stack([_status(5.0), torch.tensor([0, 0, 1.0, 0, 3.0, 4.0, 1.0, 0])])
    plan = constant_velocity_plan(status)
    assert plan.shape == (2, 8, 3)
    torch.testing.assert_close(plan[0, :, 0], 2.5 * torch.arange(1, 9.0))
    torch.testing.assert_close(plan[1, :, 0], 2.5 * torch.arange(1, 9.0))  # |(3, 4)| = 5, still straight ahead
    assert torch.all(plan[..., 1:] == 0)
    with pytest.raises(ValueError, match="status"):
        constant_velocity_plan(torch.zeros(2, 7))


def test_constant_velocity_eval_reproduces_hand_computed_scores(tmp_path):
    scenes = [EvalScene(token=name, features={"status": _status(args["v0"])}, scene=straight_scene(name, **args))
              for name, (args, _, _) in VECTORS.items()]
    result = evaluate(ConstantVelocityAgent(), scenes, "Constant velocity", batch_size=3)
    rows = {r["token"]: r for r in result.rows}
    for name, (_, expected, pdms) in VECTORS.items():
        for key, value in expected.items():
            assert rows[name][f"v1_{key}"] == pytest.approx(value, abs=1e-9), (name, key)
        assert rows[name]["v1_score"] == pytest.approx(pdms, abs=1e-9), name
    assert result.pdms == pytest.approx(np.mean([p for _, _, p in VECTORS.values()]))

    write_csv(result, tmp_path / "scenes.csv")
    with open(tmp_path / "scenes.csv", newline="") as f:
        saved = {r["token"]: r for r in csv.DictReader(f)}
    assert float(saved["T3"]["v1_score"]) == pytest.approx(7 / 12, abs=1e-6)
    assert saved["T1"]["trajectory"].split()[:3] == ["2.5000", "0.0000", "0.0000"]
    text = table([result], "v1")
    assert "| Constant velocity |" in text and f"{100 * result.pdms:.1f}" in text


def test_navtest_style_filter_keeps_the_scenes_constant_velocity_fails():
    scenes = [EvalScene(token=name, features={"status": _status(args["v0"])}, scene=straight_scene(name, **args))
              for name, (args, _, _) in VECTORS.items()]
    result = evaluate(ConstantVelocityAgent(), scenes, "Constant velocity")
    hard = hard_subset(scenes, result)
    assert [scenes[i].token for i in hard] == ["T2", "T3", "T5", "T6"]  # PDMS 0, 7/12, 7/24, 0 < 0.8
    assert subset(result, hard).pdms == pytest.approx((0 + 7 / 12 + 7 / 24 + 0) / 4)
    v2 = table([result], "v2")
    assert "EPDMS" in v2 and "| Constant velocity |" in v2


def test_v2_pairs_frames_half_a_second_apart_for_extended_comfort():
    scenes = []
    for name, t_us, log in (("a0", 1_000_000, "log_a"), ("a1", 1_501_400, "log_a"), ("b0", 1_500_000, "log_b")):
        scene = straight_scene(name, 5.0)
        scene.log_name, scene.timepoint_us = log, t_us  # a1 follows a0 by 0.5014 s (real logs jitter)
        scenes.append(EvalScene(token=name, features={"status": _status(5.0)}, scene=scene))
    rows = {r["token"]: r for r in evaluate(ConstantVelocityAgent(), scenes, "Constant velocity").rows}
    assert "v2_epdms" not in rows["a0"] and "v2_epdms" not in rows["b0"]  # no frame 0.5 s earlier in its log
    assert rows["a1"]["v2_two_frame_extended_comfort"] == 1.0  # the same straight plan twice is comfortable
    assert rows["a1"]["v2_epdms"] == pytest.approx(1.0)
