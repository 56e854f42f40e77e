"""The synthetic world: reproducibility, the expert's behaviour and score, cameras and LiDAR against geometry."""

from __future__ import annotations

import numpy as np
import pytest

from mojito.synth.camera import render_camera
from mojito.synth.lidar_scan import cast_lidar
from mojito.synth.render import LIDARS, MATERIALS, Boxes, GroundTexture, intrinsics, scene_boxes
from mojito.synth.writer import SynthConfig, driving_command, log_frames, scoring_scenes
from mojito.synth.world import FRAME_STEPS, WorldConfig, make_world

CFG = SynthConfig(world=WorldConfig(num_frames=16))


def test_world_is_a_pure_function_of_seed_and_index():
    a, b, c = make_world(3, 1, CFG.world), make_world(3, 1, CFG.world), make_world(4, 1, CFG.world)
    np.testing.assert_array_equal(a.ego_pose(), b.ego_pose())
    assert [t.token for t in a.tracks] == [t.token for t in b.tracks]
    for ta, tb in zip(a.tracks, b.tracks):
        np.testing.assert_array_equal(ta.pose, tb.pose)
    assert not np.allclose(a.ego_pose()[:5], c.ego_pose()[:5])


@pytest.mark.parametrize("turn, command", [("left", 0), ("straight", 1), ("right", 2)])
def test_every_turn_occurs_and_its_command_announces_it(turn, command):
    logs = [make_world(0, i, WorldConfig(num_frames=40)) for i in range(12)]
    assert {w.info["turn"] for w in logs[:3]} == {"left", "straight", "right"}
    through = [w for w in logs if w.info["turn"] == turn and w.ego_s[-1] > w.info["stop_s"] + 10.0]
    assert through, f"no log drives {turn} through its junction"
    world = through[0]
    # OpenScene's 20 m look-ahead rule: in the last 15 m before the stop line the command names the turn.
    steps = [t for t in range(world.num_steps) if 0.0 < world.info["stop_s"] - world.ego_s[t] < 15.0]
    assert steps
    assert int(np.argmax(driving_command(world, steps[-1]))) == command
    # Its route turns the way the command says: the heading change over the junction.
    pose = world.ego_pose()
    turned = float(np.angle(np.exp(1j * (pose[-1, 2] - pose[steps[0], 2]))))
    assert {0: turned > 0.8, 1: abs(turned) < 0.5, 2: turned < -0.8}[command]


def test_expert_stops_for_red_lights_and_never_collides():
    for i in range(9):
        w = make_world(1, i, WorldConfig(num_frames=30))
        front = w.ego_s + 4.049
        stop = w.info["stop_s"]
        red = w.lights[0].red
        # Never enters the junction on red: whenever the light is red, the front is before the line or already past it
        # from before the light turned.
        crossed = np.flatnonzero(front > stop)
        if len(crossed):
            assert not red[crossed[0]], f"{w.name} crossed the stop line on red"
        assert np.all(w.ego_v >= 0.0) and np.all(np.abs(w.ego_a) <= 6.0 + 1e-9)


def _scores(seed: int, logs: int):
    from mojito.scoring import pdm_score

    expert, cv = [], []
    for i in range(logs):
        w = make_world(seed, i, CFG.world)
        for scene in scoring_scenes(w, log_frames(w, CFG), CFG):
            expert.append(pdm_score(scene, scene.human_trajectory)["score"])
            v = scene.ego_state[3]
            const = np.stack([np.arange(1, 9) * 0.5 * v, np.zeros(8), np.zeros(8)], axis=1)
            cv.append(pdm_score(scene, const)["score"])
    return np.array(expert), np.array(cv)


def test_expert_scores_high_and_constant_velocity_clearly_lower():
    pytest.importorskip("mojito.scoring.api")
    expert, cv = _scores(seed=0, logs=12)
    assert len(expert) == 12 * 3
    assert expert.mean() >= 0.95
    assert cv.mean() <= expert.mean() - 0.15


def _stalled_scene():
    """A scene whose ego is 10-40 m behind a stalled vehicle in its lane, and that vehicle."""
    cfg = SynthConfig(world=WorldConfig(num_frames=30, p_stalled=1.0, p_lead=0.0))
    for i in range(20):
        w = make_world(5, i, cfg.world)
        for tr in w.tracks:
            if tr.kind != "vehicle" or np.any(tr.velocity != 0):
                continue
            s, lat = w.ego_path.project(tr.pose[0, :2])
            if abs(lat[0]) > 0.2:
                continue
            for k, scene in enumerate(scoring_scenes(w, log_frames(w, cfg), cfg)):
                step = (k + 3) * FRAME_STEPS
                if 10.0 < s[0] - w.ego_s[step] < 40.0:
                    return scene, w.ego_pose()[step], tr
    raise AssertionError("no log with a stalled vehicle ahead")


def test_driving_into_a_parked_car_scores_no_collision_zero():
    from mojito.scoring import pdm_score

    scene, pose, car = _stalled_scene()
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = car.pose[0, :2] - pose[:2]
    target = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    heading = np.arctan2(target[1], target[0])
    dist = np.linspace(0.0, np.linalg.norm(target) + 6.0, 9)[1:]  # straight through the car's centre
    traj = np.stack([dist * np.cos(heading), dist * np.sin(heading), np.full(8, heading)], axis=1)
    assert pdm_score(scene, traj)["no_at_fault_collisions"] == 0.0
    assert pdm_score(scene, scene.human_trajectory)["no_at_fault_collisions"] == 1.0


# --- sensors against geometry ------------------------------------------------------------------------------


def _flat_texture(material: int = 2) -> GroundTexture:
    mat = np.full((100, 100), material, np.uint8)
    color = np.broadcast_to(np.array(MATERIALS[material][0], np.uint8), (100, 100, 3)).copy()
    return GroundTexture(np.array([-200.0, -200.0]), 4.0, mat, color)


def _one_box(center, half, yaw=0.0, color=(255, 0, 0)) -> Boxes:
    return Boxes(np.array([center], float), np.array([yaw]), np.array([half], float), np.array([color], float),
                 np.array([0.5]), np.array([False]))  # fmt: skip


def test_lidar_hits_the_box_face_and_the_ground_where_geometry_says():
    box = _one_box((12.0, 0.0, 1.0), (1.0, 1.0, 1.0))
    pts = cast_lidar(_flat_texture(), box, np.zeros(3), np.random.default_rng(0), noise=0.0, dropout=False)
    xyz = pts[:, :3]
    on_ground = np.abs(xyz[:, 2]) < 1e-6
    local = np.abs(xyz - np.array([12.0, 0.0, 1.0]))
    on_box = np.isclose(local.max(axis=1), 1.0, atol=1e-6) & np.all(local <= 1.0 + 1e-6, axis=1)
    assert np.all(on_ground | on_box), "every return lies on the ground plane or on the box surface"
    # The roof LiDAR's beams toward the box stop at its rear face x = 11 ...
    roof = (pts[:, 5] == 0) & on_box
    assert roof.sum() > 20 and np.allclose(xyz[roof & (np.abs(xyz[:, 1]) < 0.9), 0], 11.0, atol=1e-6)
    # ... and nothing on the ground inside its shadow (straight behind it, below the roof sensor's sight line).
    x0, y0, z0 = LIDARS[0][:3]
    shadow = on_ground & (np.abs(xyz[:, 1]) < 0.3) & (xyz[:, 0] > 13.0) & (pts[:, 5] == 0)
    assert not shadow.any()
    # A ground return of roof ring r lies at the horizontal range the ring's elevation gives.
    ring = 5
    elev = np.deg2rad(np.linspace(LIDARS[0][5], LIDARS[0][6], LIDARS[0][3]))[ring]
    sel = (pts[:, 5] == 0) & (pts[:, 4] == ring) & on_ground
    r = np.hypot(xyz[sel, 0] - x0, xyz[sel, 1] - y0)
    np.testing.assert_allclose(r, z0 / np.tan(-elev), rtol=1e-6)


def test_lidar_channels_are_plausible_on_a_world_frame():
    from mojito.synth.render import paint_ground

    w = make_world(0, 4, CFG.world)
    pts = cast_lidar(paint_ground(w), scene_boxes(w, 20), w.ego_pose()[20], np.random.default_rng(1))
    assert pts.dtype == np.float32 and pts.shape[1] == 6 and len(pts) > 5000
    assert set(np.unique(pts[:, 5]).astype(int)) == {0, 1, 2, 3, 4}
    assert pts[:, 3].min() >= 0 and pts[:, 3].max() <= 255
    r = np.linalg.norm(pts[:, :2], axis=1)
    near, far = (r < 20).sum() / (np.pi * 20**2), ((r > 40) & (r < 60)).sum() / (np.pi * (60**2 - 40**2))
    assert near > 10 * far, "density falls with range"


def test_camera_sees_sky_ground_and_a_box_where_it_projects():
    box = _one_box((15.0, 0.0, 1.0), (1.0, 1.0, 1.0), color=(250, 20, 20))
    mount = (0.0, 0.0, 1.5, 0.0)
    img = render_camera(_flat_texture(), box, np.zeros(3), mount, 96, 54)
    K = intrinsics(96, 54)
    u = int(K[0, 2])
    v = int(K[1, 2] + K[1, 1] * (1.5 - 1.0) / 14.0)  # the box's rear face centre (x = 14, z = 1)
    r, g, b = img[v, u].astype(int)
    assert r > 100 and g < 60 and b < 60, "the box colour at its projection"
    assert img[0, 5, 2] > img[0, 5, 0], "the sky is blue at the top"
    np.testing.assert_allclose(img[-1, 5].astype(float), MATERIALS[2][0], atol=3)  # asphalt below


@pytest.mark.parametrize("world", [WorldConfig(num_frames=14), WorldConfig.v2(num_frames=14)], ids=["v1", "v2"])
def test_synth_output_is_byte_reproducible(tmp_path, world):
    from mojito.synth.writer import synthesize

    cfg = SynthConfig(logs=1, seed=11, width=64, height=36, workers=1, ground_res=0.5, sensor_frames="all",
                      world=world)  # fmt: skip
    files = {}
    for run in ("a", "b"):
        synthesize(tmp_path / run, cfg, progress=False)
        root = tmp_path / run
        files[run] = {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    assert files["a"].keys() == files["b"].keys() and len(files["a"]) > 14 * 4
    assert all(files["a"][k] == files["b"][k] for k in files["a"]), "same seed, same bytes"
