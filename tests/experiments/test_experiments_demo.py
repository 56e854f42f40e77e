"""`mojito demo` end to end at a toy size, and its refusal to overwrite a user's earlier run."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ (support.py)

from support import small_world  # noqa: E402

from mojito.experiments.demo import DemoConfig, prepare_out, run_demo, sensor_encoders  # noqa: E402
from mojito.experiments.pretrain import demo_seed_overlaps  # noqa: E402
from mojito.model import Mojito, MojitoConfig  # noqa: E402
from mojito.model.weights import load_sensor_encoders, save_sensor_encoders  # noqa: E402
from mojito.pretrained import TINY_SENSORS, shipped  # noqa: E402


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return small_world(tmp_path_factory)


def test_refuses_a_non_empty_out_without_overwrite(tmp_path):
    (tmp_path / "report.md").write_text("an earlier run")
    with pytest.raises(ValueError, match="--overwrite"):
        prepare_out(tmp_path, overwrite=False)
    assert (tmp_path / "report.md").read_text() == "an earlier run"
    prepare_out(tmp_path, overwrite=True)
    assert not any(tmp_path.iterdir())
    prepare_out(tmp_path / "fresh", overwrite=False)  # a new or empty folder is fine


def encoders(path: Path, depth: int = 1, **about) -> Path:
    """A sensor-encoder file of a tiny model of `depth` layers, made by the pretraining job of seed 100000."""
    model = Mojito(MojitoConfig.preset("tiny", depth=depth))
    return save_sensor_encoders(model, path, {"seed": 100_000, "camera_width": 160, "camera_height": 90,
                                              "logs": 2, "steps": 3, **about})


def test_demo_writes_the_report_tables_and_figures(world, tmp_path):
    out = tmp_path / "demo"
    init = encoders(tmp_path / "sensors.pt")
    report = run_demo(DemoConfig(out=str(out), world=str(world), train_logs=4, test_logs=3, steps=4, batch_size=4,
                                 mlp_steps=20, model={"depth": 1}, figures=2, threads=1, init_sensors=str(init)))
    text = report.read_text()
    assert "encoders start from weights pretrained on 2 synthetic logs of their own (world seed 100000" in text
    for needle in ("| MOJITO |", "| Ego-status MLP |", "| Constant velocity |", "| MOJITO, sensors masked |",
                   "with every sensor masked at planning time", "PDMS", "EPDMS",
                   "bev_scenes.png", "camera_strip.png", "loss_curve.png", "## World ladder", "| Expert (logged future) |"):
        assert needle in text, needle
    for png in ("bev_scenes.png", "camera_strip.png", "loss_curve.png"):
        assert (out / png).stat().st_size > 10_000, png  # a real picture, not an empty canvas
    assert (out / "mojito" / "checkpoint.pt").exists() and (out / "scenes_mojito.csv").exists()
    with pytest.raises(ValueError, match="--overwrite"):
        run_demo(DemoConfig(out=str(out), world=str(world)))


@pytest.mark.parametrize("camera_size", [(1080, 1920), (90, 160)])
def test_plan_projection_into_the_camera_strip(camera_size):
    """A point on the ground straight ahead lands on the strip's centre column below the horizon, further points
    higher; a point 60° to the left lands in the left camera's part; points behind are not drawn."""
    import numpy as np

    from mojito.synth.render import CAMERA_MOUNTS, intrinsics, sensor2lidar_rotation
    from mojito.report.figures import project_to_strip

    h, w = camera_size
    cams = {name.lower(): {"sensor2lidar_rotation": sensor2lidar_rotation(CAMERA_MOUNTS[name][3]),
                           "sensor2lidar_translation": np.array(CAMERA_MOUNTS[name][:3]),
                           "cam_intrinsic": intrinsics(w, h)} for name in ("CAM_L0", "CAM_F0", "CAM_R0")}
    size = (64, 256)
    near, far = (project_to_strip(np.array([[x, 0.0, 0.0]]), cams, np.eye(4), size, camera_size)[1][0]
                 for x in (10.0, 40.0))
    assert abs(near[0] - 128) < 1.5 and abs(far[0] - 128) < 1.5  # the front camera's optical axis
    assert 32 < far[1] < near[1] < 64  # below the horizon (row 32), nearer points lower
    left = project_to_strip(np.array([[10.0, 17.3, 0.0]]), cams, np.eye(4), size, camera_size)
    assert len(left[0]) == 1 and len(left[1]) == 0 and left[0][0][0] < 256 / 3
    behind = project_to_strip(np.array([[-10.0, 0.0, 0.0]]), cams, np.eye(4), size, camera_size)
    assert all(len(uv) == 0 for uv in behind)


def test_sensor_encoders_pretrained_on_the_demos_logs_or_cameras_are_refused(world, tmp_path):
    init = encoders(tmp_path / "sensors.pt")
    assert sensor_encoders(DemoConfig(init_sensors=""))[0] == ""
    assert sensor_encoders(DemoConfig(init_sensors=str(init)))[0] == str(init)
    for seed in (100_000, 99_000, 98_000, 101_000):  # the demo's train, val or test split is a pretraining split
        assert demo_seed_overlaps(seed, 100_000)
        with pytest.raises(ValueError, match="shares logs"):
            sensor_encoders(DemoConfig(init_sensors=str(init), seed=seed))
    assert not any(demo_seed_overlaps(seed, 100_000) for seed in range(1000))
    with pytest.raises(ValueError, match="240 x 135"):
        sensor_encoders(DemoConfig(init_sensors=str(init), camera_width=240, camera_height=135))
    sensor_encoders(DemoConfig(init_sensors=str(init), world=str(world)))  # the small world: seed 0, 160 x 90
    with pytest.raises(ValueError, match="not found"):
        sensor_encoders(DemoConfig(init_sensors=str(tmp_path / "missing.pt")))


def test_the_shipped_encoders_fit_the_tiny_preset_and_none_of_the_demos_seeds():
    path = shipped(TINY_SENSORS)
    report = load_sensor_encoders(Mojito(MojitoConfig.preset("tiny")), path)
    assert report.loaded and all(k.startswith("bev_head.") for k in report.skipped)
    about = sensor_encoders(DemoConfig())[1]
    assert about["command"] == "mojito pretrain" and about["world_version"] == "v2"
    assert (about["camera_width"], about["camera_height"]) == (DemoConfig.camera_width, DemoConfig.camera_height)
    with pytest.raises(ValueError, match="no shipped weight file"):
        shipped("nothing.pt")
