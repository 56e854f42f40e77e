"""`mojito data synth` on disk, read back by the NAVSIM reader; camera preprocessing; features; cache; Dataset."""

from __future__ import annotations

import os
import pickle
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from mojito.cli.main import main
from mojito.data import (
    FeatureCache,
    FeatureConfig,
    FeatureDataset,
    SceneFilter,
    SceneLoader,
    StaleEntry,
    build_features,
    collate,
    load_log,
    resize_bilinear,
    stitch_cameras,
    to_item,
)
from mojito.data.features import camera_feature
from mojito.scoring import load_scene

SPLIT = "synthetic"
W, H = 160, 90

# OpenScene frame keys (docs/navsim_scoring.md §9.1).
FRAME_KEYS = {
    "token", "frame_idx", "timestamp", "log_name", "log_token", "scene_name", "scene_token", "map_location",
    "vehicle_name", "roadblock_ids", "can_bus", "ego2global_translation", "ego2global_rotation", "ego2global",
    "lidar2ego", "lidar2global", "lidar2ego_translation", "lidar2ego_rotation", "ego_dynamic_state",
    "driving_command", "traffic_lights", "cams", "lidar_path", "sample_prev", "sample_next", "anns",
}  # fmt: skip
CAMS = {"CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0"}
CAM_KEYS = {"data_path", "sensor2lidar_rotation", "sensor2lidar_translation", "cam_intrinsic", "distortion"}
ANN_KEYS = {"gt_boxes", "gt_names", "gt_velocity_3d", "instance_tokens", "track_tokens"}


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth")
    args = ["data", "synth", "--out", str(out), "--logs", "2", "--seed", "7", "--frames", "15",
            "--width", str(W), "--height", str(H), "--workers", "2"]  # fmt: skip
    assert main(args) == 0
    return out


def test_layout_and_frames_key_by_key(world):
    logs = sorted((world / "navsim_logs" / SPLIT).glob("*.pkl"))
    assert len(logs) == 2
    for log in logs:
        frames = load_log(log)
        assert len(frames) == 15
        for k, f in enumerate(frames):
            recorded = k < 5  # the default sensor frames: the history of the windows starting at frames 0 and 1
            assert set(f) == FRAME_KEYS
            assert len(f["token"]) == 16 and int(f["token"], 16) >= 0
            assert f["frame_idx"] == k and f["log_name"] == log.stem
            assert f["timestamp"] - frames[0]["timestamp"] == 500_000 * k
            assert f["sample_prev"] == (frames[k - 1]["token"] if k else None)
            assert f["sample_next"] == (frames[k + 1]["token"] if k + 1 < len(frames) else None)
            assert all(isinstance(r, str) for r in f["roadblock_ids"]) and f["roadblock_ids"]
            # poses: can_bus, translation/quaternion and the 4x4 agree
            np.testing.assert_allclose(f["can_bus"][:3], f["ego2global_translation"])
            np.testing.assert_allclose(f["can_bus"][3:7], f["ego2global_rotation"])
            assert len(f["can_bus"]) == 18
            w_, _, _, z_ = f["ego2global_rotation"]
            yaw = 2 * np.arctan2(z_, w_)
            np.testing.assert_allclose(
                f["ego2global"][:2, :2], [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]], atol=1e-12
            )
            np.testing.assert_allclose(f["ego2global"][:3, 3], f["ego2global_translation"])
            np.testing.assert_allclose(f["lidar2global"], f["ego2global"] @ f["lidar2ego"])
            assert f["ego_dynamic_state"].shape == (4,)
            assert f["driving_command"].sum() == 1 and f["driving_command"].shape == (4,)
            assert all(isinstance(c, int) and isinstance(r, bool) for c, r in f["traffic_lights"])
            assert set(f["cams"]) == CAMS
            for name, cam in f["cams"].items():
                assert set(cam) == CAM_KEYS
                R = cam["sensor2lidar_rotation"]
                np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
                assert cam["cam_intrinsic"].shape == (3, 3) and cam["cam_intrinsic"][0, 2] == W / 2
                if name in ("CAM_F0", "CAM_L0", "CAM_R0") and recorded:
                    assert (world / "sensor_blobs" / SPLIT / cam["data_path"]).is_file()
                else:
                    assert cam["data_path"] is None  # listed, not rendered
            if recorded:
                assert (world / "sensor_blobs" / SPLIT / f["lidar_path"]).is_file()
            else:
                assert f["lidar_path"] is None
            anns = f["anns"]
            assert set(anns) == ANN_KEYS
            n = len(anns["gt_names"])
            assert anns["gt_boxes"].shape == (n, 7) and anns["gt_velocity_3d"].shape == (n, 3)
            assert len(anns["track_tokens"]) == len(anns["instance_tokens"]) == n
            assert set(anns["gt_names"]) <= {"vehicle", "pedestrian", "bicycle", "traffic_cone", "barrier",
                                             "czone_sign", "generic_object"}  # fmt: skip


def test_scenes_windows_filters_and_targets(world):
    all_scenes = SceneLoader(world, SPLIT, SceneFilter(frame_interval=1))
    assert len(all_scenes) == 2 * 2  # 15 frames: windows of 14 start at frames 0 and 1
    assert len(SceneLoader(world, SPLIT)) == 2  # NAVSIM's default stride: non-overlapping windows
    one_log = sorted(p.stem for p in (world / "navsim_logs" / SPLIT).glob("*.pkl"))[0]
    assert len(SceneLoader(world, SPLIT, SceneFilter(frame_interval=1, log_names=(one_log,)))) == 2
    token = all_scenes.tokens[1]
    assert SceneLoader(world, SPLIT, SceneFilter(frame_interval=1, tokens=(token,))).tokens == [token]
    # log names the split lacks are ignored, as NAVSIM ignores them; max_scenes stops early
    assert len(SceneLoader(world, SPLIT, SceneFilter(frame_interval=1, log_names=(one_log, "nope")))) == 2
    assert SceneLoader(world, SPLIT, SceneFilter(frame_interval=1, max_scenes=3)).tokens == all_scenes.tokens[:3]

    scene = all_scenes[token]
    assert scene.current["token"] == token and scene.num_future == 10
    # Target: the future ego poses in the current frame, from the 4x4 matrices (an independent path).
    inv = np.linalg.inv(scene.current["ego2global"])
    expected = []
    for f in scene.frames[4:12]:
        m = inv @ f["ego2global"]
        expected.append([m[0, 3], m[1, 3], np.arctan2(m[1, 0], m[0, 0])])
    np.testing.assert_allclose(scene.future_trajectory(), expected, atol=1e-9)
    assert np.all(np.abs(scene.future_trajectory()[:, 2]) <= np.pi)
    np.testing.assert_allclose(scene.history_trajectory()[-1], 0.0, atol=1e-12)
    st = scene.status_vector()
    assert st.dtype == np.float32 and st.shape == (8,)
    np.testing.assert_array_equal(st[:4], scene.current["driving_command"])
    np.testing.assert_allclose(st[4:], scene.current["ego_dynamic_state"], rtol=1e-6)
    with pytest.raises(ValueError, match="future frames"):
        scene.future_trajectory(11)
    # Its scoring scene holds the same future as the human trajectory.
    sc = load_scene(world / "scoring_scenes" / SPLIT / f"{token}.npz")
    np.testing.assert_allclose(sc.human_trajectory, scene.future_trajectory(), atol=1e-9)


def test_lazy_sensors_and_errors_that_name_the_file(world, tmp_path):
    loader = SceneLoader(world, SPLIT, SceneFilter(frame_interval=1))
    scene = loader[loader.tokens[0]]
    img = scene.camera("CAM_F0")
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    pts = scene.lidar()
    assert pts.shape[1] == 6 and pts.dtype == np.float32 and len(pts) > 1000
    with pytest.raises(ValueError, match="CAM_B0 was not recorded"):
        scene.camera("CAM_B0")

    copy = tmp_path / "copy"
    shutil.copytree(world, copy)
    moved = SceneLoader(copy, SPLIT, SceneFilter(frame_interval=1))[scene.token]
    jpg = moved.sensor_paths(["CAM_F0"])[0]
    jpg.unlink()
    with pytest.raises(ValueError, match=str(jpg.name)):
        moved.camera("CAM_F0")
    pcd = moved.sensor_paths(lidar=True)[0]
    pcd.write_bytes(pcd.read_bytes()[:300])  # truncated
    with pytest.raises(ValueError, match=str(pcd.name)):
        moved.lidar()
    log = next((copy / "navsim_logs" / SPLIT).glob("*.pkl"))
    log.write_bytes(log.read_bytes()[:1000])
    with pytest.raises(ValueError, match=log.name):
        SceneLoader(copy, SPLIT)
    log.write_bytes(pickle.dumps(os.system))  # a pickle that would construct a foreign callable
    with pytest.raises(ValueError, match="refusing"):
        load_log(log)
    with pytest.raises(ValueError, match="no such log folder"):
        SceneLoader(copy, "other-split")


# --- camera preprocessing ----------------------------------------------------------------------------------


def test_resize_matches_hand_computed_opencv_bilinear():
    down = resize_bilinear(np.array([[[0], [10], [20], [30]]], np.uint8), 1, 2)
    assert down[0, :, 0].tolist() == [5, 25]  # samples at x = 0.5 and 2.5
    up = resize_bilinear(np.array([[[0], [100]]], np.uint8), 1, 4)
    assert up[0, :, 0].tolist() == [0, 25, 75, 100]  # x = -0.25 (clamped), 0.25, 0.75, 1.25 (clamped)
    two_d = resize_bilinear(np.array([[[0], [40]], [[80], [120]]], np.uint8), 1, 1)
    assert two_d[0, 0, 0] == 60  # the centre of a 2 x 2 block


def test_transfuser_crop_stitch_resize_at_full_resolution():
    rng = np.random.default_rng(0)
    cams = [rng.integers(0, 256, (1080, 1920, 3), dtype=np.uint8) for _ in range(3)]
    pano = stitch_cameras(*cams)
    assert pano.shape == (1024, 4096, 3)
    np.testing.assert_array_equal(pano[:, :1088], cams[0][28:-28, 416:-416])
    np.testing.assert_array_equal(pano[:, 1088:3008], cams[1][28:-28])
    np.testing.assert_array_equal(pano[:, 3008:], cams[2][28:-28, 416:-416])
    feat = camera_feature(*cams, (256, 1024))
    assert feat.shape == (3, 256, 1024) and feat.dtype == np.uint8
    # A 4x downscale samples at 4i + 1.5: the mean of rows 4i+1..4i+2 and columns 4j+1..4j+2, rounded half up.
    block = 0.5 * (pano[1::4].astype(np.float64) + pano[2::4].astype(np.float64))
    block = 0.5 * (block[:, 1::4] + block[:, 2::4])
    np.testing.assert_array_equal(feat.transpose(1, 2, 0), np.floor(block + 0.5).astype(np.uint8))
    with pytest.raises(ValueError, match="share one size"):
        stitch_cameras(cams[0][:540], cams[1], cams[2])


# --- features, cache, dataset ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scenes(world):
    return SceneLoader(world, SPLIT, SceneFilter(frame_interval=1))


def test_features_are_the_model_batch_and_reproducible(scenes):
    cfg = FeatureConfig.preset("tiny")
    scene = scenes[scenes.tokens[0]]
    a, b = build_features(scene, cfg), build_features(scene, cfg)
    assert a["image"].shape == (3, 64, 256) and a["lidar_points"].shape == (64, 32, 3)
    assert a["lidar_centers"].shape == (64, 3) and a["lidar_mask"].dtype == bool
    assert a["status"].shape == (8,) and a["target"].shape == (8, 3)
    np.testing.assert_array_equal(a["lidar_points"], b["lidar_points"])  # seeded by the scene token
    other = build_features(scenes[scenes.tokens[1]], cfg)
    assert not np.array_equal(a["lidar_points"], other["lidar_points"])
    with pytest.raises(ValueError, match="unknown feature preset"):
        FeatureConfig.preset("huge")
    with pytest.raises(ValueError, match="image_size"):
        FeatureConfig(image_size=(0, 256))


def test_cache_reuses_detects_stale_and_corrupt_entries(scenes, tmp_path):
    cfg = FeatureConfig.preset("tiny")
    cache = FeatureCache(tmp_path, cfg)
    assert cache.build(scenes, workers=2, progress=False) == {"built": 4, "reused": 0, "skipped": 0}
    assert cache.build(scenes, progress=False) == {"built": 0, "reused": 4, "skipped": 0}
    token = scenes.tokens[0]
    fresh = build_features(scenes[token], cfg)
    cached = cache.load(token)
    for k in ("image", "lidar_points", "lidar_centers", "lidar_mask", "status", "target"):
        np.testing.assert_array_equal(cached[k], fresh[k])

    other = FeatureCache(tmp_path, replace(cfg, num_pillars=32))  # a changed configuration
    assert other.dir != cache.dir and not other.is_valid(scenes[token])
    shutil.copy(cache.path(token), other.path(token))  # even an entry copied across is refused
    with pytest.raises(StaleEntry, match="configuration"):
        other.load(token)

    path = cache.path(token)
    path.write_bytes(path.read_bytes()[:-200])  # truncated
    with pytest.raises(StaleEntry):
        cache.load(token)
    assert cache.build(scenes, progress=False) == {"built": 1, "reused": 3, "skipped": 0}
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside the arrays
    path.write_bytes(bytes(data))
    with pytest.raises(StaleEntry):
        cache.load(token)
    assert not cache.is_valid(scenes[token])
    cache.build(scenes, progress=False)
    jpg = scenes[token].sensor_paths(["CAM_F0"])[0]
    st = jpg.stat()
    os.utime(jpg, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # the source changed
    assert not cache.is_valid(scenes[token])
    assert cache.build(scenes, progress=False) == {"built": 1, "reused": 3, "skipped": 0}


def test_dataset_collate_and_per_epoch_resampling(scenes, tmp_path):
    cfg = replace(FeatureConfig.preset("tiny"), keep_points=True)
    cache = FeatureCache(tmp_path, cfg)
    cache.build(scenes, workers=1, progress=False)
    ds = FeatureDataset(cache, scenes.tokens, resample_pillars=True)
    batch = collate([ds[i] for i in range(len(ds))])
    assert batch["token"] == scenes.tokens
    assert batch["image"].shape == (4, 3, 64, 256) and batch["image"].dtype == torch.float32
    assert 0.0 <= batch["image"].min() and batch["image"].max() <= 1.0
    assert batch["lidar_points"].shape == (4, 64, 32, 3) and batch["lidar_mask"].dtype == torch.bool
    assert batch["status"].shape == (4, 8) and batch["target"].shape == (4, 8, 3)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=collate)
    assert [b["image"].shape[0] for b in loader] == [2, 2]
    direct = to_item(build_features(scenes[scenes.tokens[0]], cfg))  # what an agent computes at evaluation
    for k in ("image", "lidar_points", "lidar_mask", "status", "target"):
        assert torch.equal(direct[k], ds[0][k])
    epoch0 = ds[0]["lidar_points"]
    ds.set_epoch(1)
    epoch1 = ds[0]["lidar_points"]
    assert not torch.equal(epoch0, epoch1) and torch.equal(epoch1, ds[0]["lidar_points"])
    with pytest.raises(ValueError, match="keep_points"):
        FeatureDataset(FeatureCache(tmp_path, FeatureConfig.preset("tiny")), scenes.tokens, resample_pillars=True)


def test_show_draws_a_scene(world, tmp_path):
    out = tmp_path / "scene.png"
    assert main(["data", "show", "--data", str(world), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_every_damaged_cache_entry_is_stale_and_rebuilt(scenes, tmp_path):
    """Bit flips anywhere (the zip directory included: it can claim encryption or another codec) and meta
    records of the wrong JSON kind make StaleEntry, never another exception, and `build` rebuilds them."""
    import json
    import random

    cfg = FeatureConfig.preset("tiny")
    cache = FeatureCache(tmp_path, cfg)
    cache.build(scenes, progress=False)
    token = scenes.tokens[0]
    path = cache.path(token)
    good = path.read_bytes()
    rng = random.Random(0)
    tail = len(good) - 400  # the zip's central directory and end record sit in the last few hundred bytes
    for k in range(300):
        data = bytearray(good)
        data[rng.randrange(tail, len(good)) if k % 2 else rng.randrange(len(good))] ^= 1 << rng.randrange(8)
        path.write_bytes(bytes(data))
        try:
            cache.load(token)
        except StaleEntry:
            pass
    for meta in (["a list"], None, "text", 3):
        arrays = {k: v for k, v in np.load(tmp_path / cfg.key() / f"{scenes.tokens[1]}.npz").items() if k != "meta"}
        np.savez(path, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
        with pytest.raises(StaleEntry, match="meta"):
            cache.load(token)
    assert cache.build(scenes, progress=False) == {"built": 1, "reused": 3, "skipped": 0}
    np.testing.assert_array_equal(cache.load(token)["image"], build_features(scenes[token], cfg)["image"])


def test_navsim_split_files_filter_as_navsims_scene_filter(world, tmp_path):
    """A NAVSIM split as released: `train_test_split/<name>.yaml` naming `scene_filter/<name>.yaml`, with
    Hydra's keys, NAVSIM's field names, a log the split does not hold, and tokens."""
    logs = sorted(p.stem for p in (world / "navsim_logs" / SPLIT).glob("*.pkl"))
    everything = SceneLoader(world, SPLIT, SceneFilter(frame_interval=1))
    keep = [t for t in everything.tokens if everything[t].log_name == logs[1]][:1]
    (tmp_path / "scene_filter").mkdir()
    (tmp_path / "scene_filter" / "mysplit.yaml").write_text(
        "_target_: navsim.common.dataclasses.SceneFilter\n_convert_: 'all'\n\nnum_history_frames: 4\n"
        "num_future_frames: 10\nframe_interval: 1\nhas_route: true\n\nmax_scenes: null\nlog_names:\n"
        f"  - '{logs[1]}'\n  - '2099.01.01.00.00.00_veh-00_00000_00001'\ntokens:\n  - '{keep[0]}'\n")
    (tmp_path / "mysplit.yaml").write_text("defaults:\n  - scene_filter: mysplit\n\ndata_split: test\n")
    for path in (tmp_path / "mysplit.yaml", tmp_path / "scene_filter" / "mysplit.yaml"):
        f = SceneFilter.from_yaml(path)
        assert (f.num_history, f.num_future, f.frame_interval, f.max_scenes) == (4, 10, 1, None)
        assert SceneLoader(world, SPLIT, f).tokens == keep
    assert SceneFilter.from_yaml(tmp_path / "mysplit.yaml", tokens=None).frame_interval == 1
    assert len(SceneLoader(world, SPLIT, SceneFilter.from_yaml(tmp_path / "mysplit.yaml", tokens=None))) == 2
    (tmp_path / "bad.yaml").write_text("num_history_frame: 4\n")
    with pytest.raises(ValueError, match="num_history_frame"):
        SceneFilter.from_yaml(tmp_path / "bad.yaml")
    (tmp_path / "bad.yaml").write_text("- a list\n")
    with pytest.raises(ValueError, match="mapping"):
        SceneFilter.from_yaml(tmp_path / "bad.yaml")


def test_headings_are_pyquaternions_yaw_to_1e12():
    """NAVSIM's yaw (pyquaternion: normalise, atan2(2(wz - xy), 1 - 2(y² + z²))), with pitch and roll of a few
    degrees and quaternions that are not quite unit, against pyquaternion itself."""
    pyquaternion = pytest.importorskip("pyquaternion")
    from mojito.data.openscene import quaternion_yaw

    rng = np.random.default_rng(0)
    for _ in range(500):
        yaw, pitch, roll = rng.uniform(-np.pi, np.pi), rng.uniform(-0.07, 0.07), rng.uniform(-0.07, 0.07)
        q = pyquaternion.Quaternion(axis=[0, 0, 1], angle=yaw) * pyquaternion.Quaternion(axis=[0, 1, 0], angle=pitch) \
            * pyquaternion.Quaternion(axis=[1, 0, 0], angle=roll)
        wxyz = np.array(q.elements) * rng.choice([1.0, 1.0 + 1e-9, 0.999])
        want = pyquaternion.Quaternion(*wxyz).yaw_pitch_roll[0]
        assert abs(quaternion_yaw(wxyz) - want) <= 1e-12
    with pytest.raises(ValueError, match="rotation"):
        quaternion_yaw([0.0, 0.0, 0.0, 0.0])


def test_a_missing_sensor_file_loses_that_scene_only_reported_and_resumed(world, tmp_path, capsys):
    """`data cache` over a copy of the world with one scene's camera deleted: that scene is skipped with its
    reason in the report and the count, the others are built; with the file back, a rerun builds it alone.
    Shards K/N built into one folder give the same cache as one run."""
    import shutil

    copy = tmp_path / "world"
    shutil.copytree(world, copy)
    scenes = SceneLoader(copy, SPLIT, SceneFilter(frame_interval=1))
    victim = scenes.tokens[0]
    jpg = scenes[victim].sensor_paths(["CAM_F0"])[0]
    saved = jpg.read_bytes()
    shared = {t: scenes[t].sensor_paths(["CAM_F0"])[0] for t in scenes.tokens}
    assert list(shared.values()).count(jpg) == 1  # the file belongs to that scene alone
    jpg.unlink()
    args = ["data", "cache", "--data", str(copy), "--split", SPLIT, "--out", str(tmp_path / "cache"), "--preset",
            "tiny", "--workers", "1"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "3 built, 0 reused, 1 skipped of 4 scenes" in out
    cache = FeatureCache(tmp_path / "cache", FeatureConfig.preset("tiny"))
    assert set(cache.skipped()) == {victim} and "CAM_F0" in cache.skipped()[victim]
    assert not cache.path(victim).exists() and all(cache.path(t).exists() for t in scenes.tokens[1:])
    jpg.write_bytes(saved)
    assert main(args) == 0
    assert "1 built, 3 reused, 0 skipped" in capsys.readouterr().out and cache.skipped() == {}

    for k in range(3):
        sharded_args = [*args[:7], str(tmp_path / "sharded"), *args[8:], "--shard", f"{k}/3"]
        assert main(sharded_args) == 0
    sharded = FeatureCache(tmp_path / "sharded", FeatureConfig.preset("tiny"))
    for t in scenes.tokens:
        a, b = cache.load(t), sharded.load(t)
        assert all(np.array_equal(a[k], b[k]) for k in a if k != "token")
    with pytest.raises(SystemExit):
        main(args + ["--shard", "3/3"])


def test_data_cache_reads_a_navsim_split_file(world, tmp_path, capsys):
    scenes = SceneLoader(world, SPLIT, SceneFilter(frame_interval=1))
    split_file = tmp_path / "two.yaml"
    split_file.write_text("num_history_frames: 4\nnum_future_frames: 10\nframe_interval: 1\ntokens:\n"
                          + "".join(f"  - '{t}'\n" for t in scenes.tokens[:2]))
    assert main(["data", "cache", "--data", str(world), "--split", SPLIT, "--out", str(tmp_path / "c"),
                 "--preset", "tiny", "--scene-filter", str(split_file), "--workers", "1"]) == 0
    assert "2 built, 0 reused, 0 skipped of 2 scenes" in capsys.readouterr().out
    assert main(["data", "cache", "--data", str(world), "--split", SPLIT, "--out", str(tmp_path / "c"),
                 "--preset", "tiny", "--scene-filter", str(split_file), "--max-scenes", "1", "--workers", "1"]) == 0
    assert "0 built, 1 reused, 0 skipped of 1 scenes" in capsys.readouterr().out


def test_a_released_openscene_log_reads_with_navsims_tokens_windows_commands_and_poses(world, tmp_path):
    """A log as OpenScene's converter writes it (pickle.HIGHEST_PROTOCOL, numpy arrays inside), with a few
    degrees of pitch and roll in every pose: NAVSIM's tokens, windows and commands, and poses whose headings
    are pyquaternion's (NAVSIM's reader) to 1e-12."""
    pyquaternion = pytest.importorskip("pyquaternion")
    import pickle
    import shutil

    root = tmp_path / "openscene"
    shutil.copytree(world / "sensor_blobs", root / "sensor_blobs")
    (root / "navsim_logs" / SPLIT).mkdir(parents=True)
    rng = np.random.default_rng(3)
    originals = {}
    for log in sorted((world / "navsim_logs" / SPLIT).glob("*.pkl")):
        frames = load_log(log)
        for f in frames:
            w, x, y, z = f["ego2global_rotation"]
            yaw = 2 * np.arctan2(z, w)
            q = pyquaternion.Quaternion(axis=[0, 0, 1], angle=yaw) \
                * pyquaternion.Quaternion(axis=[0, 1, 0], angle=rng.uniform(-0.06, 0.06)) \
                * pyquaternion.Quaternion(axis=[1, 0, 0], angle=rng.uniform(-0.06, 0.06))
            f["ego2global_rotation"] = np.array(q.elements)
            f["can_bus"] = np.asarray(f["can_bus"], dtype=np.float64)
        originals[log.stem] = frames
        (root / "navsim_logs" / SPLIT / log.name).write_bytes(pickle.dumps(frames, protocol=pickle.HIGHEST_PROTOCOL))
    assert pickle.HIGHEST_PROTOCOL == 5 and b"_frombuffer" in (root / "navsim_logs" / SPLIT / log.name).read_bytes()
    loader = SceneLoader(root, SPLIT, SceneFilter())  # NAVSIM's defaults: 4 + 10 frames, non-overlapping windows
    want_tokens = []
    for name, frames in originals.items():
        for start in range(0, len(frames) - 14 + 1, 14):
            want_tokens.append(frames[start + 3]["token"])
    assert loader.tokens == want_tokens
    from mojito.data.openscene import frame_pose

    for token in loader.tokens:
        scene = loader[token]
        yaws = [pyquaternion.Quaternion(*f["ego2global_rotation"]).yaw_pitch_roll[0] for f in scene.frames]
        for f, want in zip(scene.frames, yaws):
            pose = frame_pose(f)
            assert abs(pose[2] - want) <= 1e-12
            assert pose[:2].tolist() == [float(f["ego2global_translation"][0]), float(f["ego2global_translation"][1])]
        np.testing.assert_array_equal(scene.status_vector()[:4], np.asarray(scene.current["driving_command"]))
        assert scene.future_trajectory().shape == (8, 3)
