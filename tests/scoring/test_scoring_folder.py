"""`mojito score` over a NAVSIM-layout cache folder: per-scene rows equal the official one-stage scores
(EC pairs included), failures are reported per token, submission pickles are read safely."""

from __future__ import annotations

import csv
import json
import pickle
import shutil
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from mojito.cli.main import main
from mojito.scoring.folder import score_folder
from mojito.scoring.submission import load_trajectories

IDS = ["vis_000_now", "vis_000_prev", "vis_034_now", "vis_034_prev", "vis_001", "vis_013"]


@pytest.fixture()
def folder(shared, tmp_path: Path) -> tuple[Path, dict, dict]:
    vectors = shared / "navsim_vectors"
    cases = {c["id"]: c for c in json.loads((vectors / "cases.json").read_text())}
    root = tmp_path / "metric_cache"
    trajs = {}
    for cid in IDS:
        c = cases[cid]
        d = root / c["log_name"] / "unknown" / c["token"]
        d.mkdir(parents=True)
        shutil.copy(vectors / c["files"]["v2"], d / "metric_cache.pkl")
        trajs[c["token"]] = np.asarray(c["trajectory"]["poses"])
    return root, trajs, cases


def test_rows_match_official_one_stage_scores(folder) -> None:
    root, trajs, cases = folder
    rows = {r.token: r for r in score_folder(root, trajs, version=None, interval=0.5, progress=False)}
    for cid in IDS:
        c = cases[cid]
        r = rows[c["token"]]
        assert r.valid, r.reason
        assert r.metrics["score"] == pytest.approx(c["v2"]["score"], abs=1e-6), cid
        want_ec = c["v2"]["two_frame_extended_comfort"]
        got_ec = r.metrics["two_frame_extended_comfort"]
        assert (np.isnan(got_ec) if want_ec is None else got_ec == want_ec), cid


def test_command_writes_csv_and_reports_failures(folder, tmp_path: Path, capsys) -> None:
    root, trajs, _ = folder
    trajs = dict(trajs)
    trajs["ffffffffffffffff"] = np.zeros((8, 3))  # no such scene
    first = next(iter(trajs))
    trajs[first] = np.full((8, 3), np.nan)  # a scene that fails to score
    np.savez(tmp_path / "t.npz", **trajs)
    out = tmp_path / "scores.csv"
    rc = main(["score", str(root), str(tmp_path / "t.npz"), "--out", str(out), "--no-progress"])
    assert rc == 1
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == len(IDS) + 1
    failed = {r["token"]: r["reason"] for r in rows if r["valid"] == "False"}
    assert "NaN" in failed[first] and "no scene" in failed["ffffffffffffffff"]
    err = capsys.readouterr().err
    assert first in err and "ffffffffffffffff" in err


def test_submission_pickle_is_read_with_a_restricted_unpickler(tmp_path: Path, monkeypatch) -> None:
    mod = types.ModuleType("navsim.common.dataclasses")

    class Trajectory:
        def __init__(self, poses, sampling=None):
            self.poses = poses
            self.trajectory_sampling = sampling

    class TrajectorySampling:
        def __init__(self, interval_length):
            self.interval_length = interval_length

    for cls in (Trajectory, TrajectorySampling):
        cls.__module__ = mod.__name__
        cls.__qualname__ = cls.__name__
        setattr(mod, cls.__name__, cls)
    for name in ("navsim", "navsim.common", "navsim.common.dataclasses"):
        monkeypatch.setitem(sys.modules, name, mod if name.endswith("dataclasses") else types.ModuleType(name))
    sub = {"team_name": "x", "predictions": [{"tok1": Trajectory(np.ones((8, 3))),
                                              "tok2": Trajectory(np.zeros((40, 3)), TrajectorySampling(0.1))}]}  # fmt: skip
    f = tmp_path / "submission.pkl"
    f.write_bytes(pickle.dumps(sub))
    intervals: dict = {}
    got = load_trajectories(f, intervals)
    np.testing.assert_array_equal(got["tok1"], np.ones((8, 3)))
    assert got["tok2"].shape == (40, 3) and intervals == {"tok2": 0.1}

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    f.write_bytes(pickle.dumps({"tok": Evil()}))
    with pytest.raises(ValueError, match="refusing"):
        load_trajectories(f)


def test_scene_file_folder(folder, tmp_path: Path) -> None:
    from mojito.scoring import load_metric_cache, save_scene

    root, trajs, cases = folder
    scenes_dir = tmp_path / "scenes"
    scenes_dir.mkdir()
    for cid in ("vis_001", "vis_013"):
        c = cases[cid]
        scene = load_metric_cache(root / c["log_name"] / "unknown" / c["token"] / "metric_cache.pkl")
        save_scene(scene, scenes_dir / f"{c['token']}.npz")
    rows = score_folder(scenes_dir, trajs, version="v2", interval=0.5, progress=False)
    by_token = {r.token: r for r in rows if r.valid}
    for cid in ("vis_001", "vis_013"):
        c = cases[cid]
        assert by_token[c["token"]].metrics["score"] == pytest.approx(c["v2"]["score"], abs=1e-6)


def test_jobs_give_the_same_csv_over_every_official_case(shared, tmp_path: Path) -> None:
    """All 48 official cases (v1 and v2 caches) in one NAVSIM-layout folder: `--jobs 2` writes the CSV that
    `--jobs 1` writes."""
    vectors = shared / "navsim_vectors"
    cases = json.loads((vectors / "cases.json").read_text())
    root, trajs = tmp_path / "cache", {}
    for c in cases:
        for version, rel in c["files"].items():
            d = root / f"{c['log_name']}_{version}" / "unknown" / f"{c['token']}{version}"
            d.mkdir(parents=True)
            shutil.copy(vectors / rel, d / "metric_cache.pkl")
            trajs[f"{c['token']}{version}"] = np.asarray(c["trajectory"]["poses"])
    np.savez(tmp_path / "t.npz", **trajs)
    outs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"scores{jobs}.csv"
        assert main(["score", str(root), str(tmp_path / "t.npz"), "--out", str(out), "--no-progress",
                     "--jobs", jobs]) in (0, 1)
        outs.append(out.read_bytes())
    assert outs[0] == outs[1] and outs[0].count(b"\n") == len(trajs) + 1


def test_two_stage_scenes_are_refused_unless_first_stage_only(folder, tmp_path: Path, capsys) -> None:
    from mojito.scoring import load_metric_cache, save_scene

    root, trajs, cases = folder
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    for i, (token, path) in enumerate(sorted((p.parent.name, p) for p in root.glob("*/*/*/metric_cache.pkl"))):
        scene = load_metric_cache(path)
        if i == 0:
            scene.scene_type = 1  # a SYNTHETIC (second-stage) scene, as navhard caches hold
            synthetic = token
        save_scene(scene, scenes / f"{token}.npz")
    np.savez(tmp_path / "t.npz", **trajs)
    with pytest.raises(ValueError, match="two-stage"):
        score_folder(scenes, trajs, version=None, interval=0.5, progress=False)
    rows = score_folder(scenes, trajs, version=None, interval=0.5, progress=False, first_stage_only=True)
    left_out = [r for r in rows if r.token == synthetic]
    assert len(left_out) == 1 and not left_out[0].valid and "first-stage-only" in left_out[0].reason
    assert sum(r.valid for r in rows) == len(trajs) - 1
    out = tmp_path / "s.csv"
    assert main(["score", str(scenes), str(tmp_path / "t.npz"), "--out", str(out), "--no-progress"]) == 2
    assert "two-stage" in capsys.readouterr().err
    main(["score", str(scenes), str(tmp_path / "t.npz"), "--out", str(out), "--no-progress", "--first-stage-only"])
    assert "first stage only" in capsys.readouterr().out
