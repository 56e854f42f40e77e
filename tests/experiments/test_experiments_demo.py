"""`mojito demo` end to end at a toy size, and its refusal to overwrite a user's earlier run."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ (support.py)

from support import small_world  # noqa: E402

from mojito.experiments.demo import DemoConfig, prepare_out, run_demo  # noqa: E402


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


def test_demo_writes_the_report_tables_and_figures(world, tmp_path):
    out = tmp_path / "demo"
    report = run_demo(DemoConfig(out=str(out), world=str(world), train_logs=4, test_logs=3, steps=4, batch_size=4,
                                 mlp_steps=20, model={"depth": 1}, figures=2, threads=1))
    text = report.read_text()
    for needle in ("| MOJITO |", "| Ego-status MLP |", "| Constant velocity |", "PDMS", "EPDMS",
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
