"""`mojito data synth`'s sensor frames: which frames get blobs, what the others hold, what the reader says."""

from __future__ import annotations

import json
import pickle
from dataclasses import replace
from pathlib import Path

import pytest

from mojito.cli.main import main
from mojito.data import FeatureConfig, SceneFilter, SceneLoader, build_features, load_log
from mojito.synth import SynthConfig, synthesize
from mojito.synth.writer import recorded_frames
from mojito.synth.world import WorldConfig

CFG = SynthConfig(logs=1, seed=5, width=64, height=36, workers=1, ground_res=0.5, world=WorldConfig(num_frames=16))
CAMS = ("CAM_F0", "CAM_L0", "CAM_R0")


def test_recorded_frames_follow_the_scene_windows():
    cfg = SynthConfig()  # 24 frames, windows of 4 + 10 at stride 1: current frames 3..13
    assert recorded_frames(replace(cfg, sensor_frames="all")) == list(range(24))
    assert recorded_frames(replace(cfg, sensor_frames="current")) == list(range(3, 14))
    assert recorded_frames(cfg) == list(range(0, 14))  # "scenes": the current frames and their history
    sparse = replace(cfg, frame_interval=5, sensor_frames="scenes")  # windows start at 0, 5, 10
    assert recorded_frames(sparse) == [0, 1, 2, 3, 5, 6, 7, 8, 10, 11, 12, 13]
    assert recorded_frames(replace(sparse, sensor_frames="current")) == [3, 8, 13]
    with pytest.raises(ValueError, match="sensor_frames"):
        synthesize("unused", replace(cfg, sensor_frames="some"))


@pytest.fixture(scope="module")
def worlds(tmp_path_factory) -> dict[str, Path]:
    out = {}
    for mode in ("all", "scenes", "current"):
        out[mode] = tmp_path_factory.mktemp(mode)
        synthesize(out[mode], replace(CFG, sensor_frames=mode), progress=False)
    return out


def _files(root: Path, sub: str) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted((root / sub).rglob("*")) if p.is_file()}


def test_each_mode_writes_the_blobs_of_its_frames_and_no_path_to_a_missing_file(worlds):
    for mode, root in worlds.items():
        (log,) = (root / "navsim_logs" / "synthetic").glob("*.pkl")
        frames = load_log(log)
        recorded = set(recorded_frames(replace(CFG, sensor_frames=mode)))
        assert len(frames) == 16 and len(recorded) == {"all": 16, "scenes": 6, "current": 3}[mode]
        blobs = root / "sensor_blobs" / "synthetic"
        expected = set()
        for f, frame in enumerate(frames):
            paths = [frame["cams"][c]["data_path"] for c in CAMS] + [frame["lidar_path"]]
            if f in recorded:
                assert all(p and (blobs / p).is_file() for p in paths), f"{mode}: frame {f} lacks a blob"
                expected |= set(paths)
            else:
                assert paths == [None] * 4, f"{mode}: frame {f} points at a blob it does not have"
            assert set(frame["cams"]) == {"CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2",
                                          "CAM_B0"}  # fmt: skip
        written = {str(p.relative_to(blobs)) for p in blobs.rglob("*") if p.is_file()}
        assert written == expected, f"{mode}: exactly the recorded frames' files"
        assert json.loads((root / "synth-synthetic.json").read_text())["config"]["sensor_frames"] == mode


def test_modes_differ_only_in_which_blobs_exist(worlds):
    """The world, its scoring scenes and each frame's sensor bytes do not depend on the mode; the log pickles
    differ only in the sensor paths of the frames without blobs."""
    full = worlds["all"]
    for mode in ("scenes", "current"):
        root = worlds[mode]
        assert _files(root, "scoring_scenes") == _files(full, "scoring_scenes")
        blobs = _files(root, "sensor_blobs")
        full_blobs = _files(full, "sensor_blobs")
        assert blobs and all(full_blobs[k] == v for k, v in blobs.items()), "a frame's sensors are its own"
        (log,) = (root / "navsim_logs" / "synthetic").glob("*.pkl")
        frames, all_frames = load_log(log), load_log(full / "navsim_logs" / "synthetic" / log.name)
        for frame, ref in zip(frames, all_frames):
            if frame["lidar_path"] is None:  # put the paths back: the rest is the same frame
                cams = {c: {**v, "data_path": ref["cams"][c]["data_path"]} for c, v in frame["cams"].items()}
                frame = {**frame, "lidar_path": ref["lidar_path"], "cams": cams}
            assert pickle.dumps(frame, protocol=4) == pickle.dumps(ref, protocol=4)


def test_reader_names_the_frame_whose_sensors_were_not_recorded(worlds):
    loader = SceneLoader(worlds["current"], "synthetic", SceneFilter(frame_interval=1))
    assert len(loader) == 3  # 16 frames: windows start at frames 0, 1 and 2
    scene = loader[loader.tokens[0]]
    assert scene.camera("CAM_F0").shape == (36, 64, 3) and len(scene.lidar()) > 100  # the current frame
    first = scene.frames[0]
    with pytest.raises(ValueError, match=f"CAM_F0 was not recorded in frame {first['token']} \\(frame_idx 0\\)"):
        scene.camera("CAM_F0", index=0)
    with pytest.raises(ValueError, match=f"LiDAR was not recorded in frame {first['token']}"):
        scene.lidar(index=0)
    with pytest.raises(ValueError, match="was not recorded"):
        scene.sensor_paths(["CAM_L0"], index=-2)
    feats = build_features(scene, FeatureConfig.preset("tiny"))  # features read the current frame only
    assert feats["image"].shape[0] == 3
    # "scenes" also has the history frames an agent may ask for.
    history = SceneLoader(worlds["scenes"], "synthetic", SceneFilter(frame_interval=1))
    for token in history.tokens:
        for index in range(4):
            assert history[token].camera("CAM_L0", index=index).shape == (36, 64, 3)
            assert len(history[token].lidar(index=index)) > 100


def test_cli_flag(tmp_path):
    args = ["data", "synth", "--out", str(tmp_path), "--logs", "1", "--frames", "14", "--width", "32",
            "--height", "18", "--workers", "1", "--sensor-frames", "current"]  # fmt: skip
    assert main(args) == 0
    (log,) = (tmp_path / "navsim_logs" / "synthetic").glob("*.pkl")
    assert [f["lidar_path"] is not None for f in load_log(log)] == [k == 3 for k in range(14)]
    with pytest.raises(SystemExit):
        main(args[:-1] + ["every"])
