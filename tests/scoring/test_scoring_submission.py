"""NAVSIM submission pickles, every format read and written, against stand-ins of NAVSIM's classes; and the
round trip `mojito eval --submission` -> `mojito score` gives the numbers `mojito eval` gives."""

from __future__ import annotations

import csv
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parents[1]  # tests/ (support.py, navsim_standin.py)
sys.path.insert(0, str(TESTS))

import navsim_standin as ns  # noqa: E402
from support import small_world  # noqa: E402

from mojito.cli.main import main  # noqa: E402
from mojito.scoring.submission import read_submission, write_submission  # noqa: E402

META = dict(team_name="team", authors=["A. Author", "B. Author"], email="a@b.c", institution="inst",
            country="nowhere")


def _plans(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {f"{i:016x}": np.cumsum(rng.uniform(0, 2, (8, 3)), axis=0).astype(np.float32) for i in range(n)}


def _navsim_pickle(monkeypatch, body: dict, interval: float = 0.5) -> bytes:
    """A submission as NAVSIM's own script pickles it: real-shaped Trajectory / TrajectorySampling objects."""
    ns.install(monkeypatch)

    def stage(plans):
        return {t: ns.Trajectory(p, ns.TrajectorySampling(time_horizon=len(p) * interval, interval_length=interval))
                for t, p in plans.items()}

    return pickle.dumps({k: [stage(v)] if k.endswith("predictions") else v for k, v in body.items()})


@pytest.mark.parametrize("layout", ["v1.1", "v2.1", "bare"])
def test_reads_every_navsim_format(tmp_path, monkeypatch, layout):
    first, second = _plans(3), _plans(2, seed=1)
    second = {f"s{t}": p for t, p in second.items()}
    meta = {"team_name": "t", "authors": ["x"], "email": "e", "institution": "i", "country / region": "c"}
    body = {"v1.1": {**meta, "predictions": first},
            "v2.1": {**meta, "first_stage_predictions": first, "second_stage_predictions": second},
            "bare": None}[layout]
    path = tmp_path / "submission.pkl"
    if layout == "bare":
        ns.install(monkeypatch)
        path.write_bytes(pickle.dumps({t: ns.Trajectory(p) for t, p in first.items()}))
    else:
        path.write_bytes(_navsim_pickle(monkeypatch, body, interval=0.5))
    sub = read_submission(path)
    assert set(sub.first_stage) == set(first)
    for t, p in first.items():
        np.testing.assert_array_equal(sub.first_stage[t], p)
        assert sub.stage(t) == 1 and sub.intervals.get(t, 0.5) == 0.5
    if layout == "v2.1":
        assert set(sub.second_stage) == set(second) and all(sub.stage(t) == 2 for t in second)
        assert sub.metadata["country / region"] == "c"
    else:
        assert sub.second_stage == {}


@pytest.mark.parametrize("fmt", ["v1", "v2"])
def test_written_submissions_are_navsims_and_read_back(tmp_path, monkeypatch, fmt):
    plans = _plans(4)
    path = write_submission(tmp_path / "submission.pkl", plans, format=fmt, **META)
    sub = read_submission(path)
    assert sub.metadata == {"team_name": "team", "authors": ["A. Author", "B. Author"], "email": "a@b.c",
                            "institution": "inst", "country / region": "nowhere"}
    assert set(sub.first_stage) == set(plans) and sub.second_stage == {}
    for t, p in plans.items():
        np.testing.assert_array_equal(sub.first_stage[t], p)
    # with NAVSIM's classes importable (the stand-in), plain pickle builds NAVSIM's own objects from the file
    ns.install(monkeypatch)
    data = pickle.loads(path.read_bytes())
    stage = data["predictions" if fmt == "v1" else "first_stage_predictions"][0]
    traj = stage[next(iter(plans))]
    assert type(traj) is ns.Trajectory and type(traj.trajectory_sampling) is ns.TrajectorySampling
    assert traj.poses.shape == (8, 3) and traj.trajectory_sampling.interval_length == 0.5
    assert traj.trajectory_sampling.num_poses == 8 and traj.trajectory_sampling.time_horizon == 4.0
    if fmt == "v2":
        assert data["second_stage_predictions"] == [{}]
    # and a file written while NAVSIM is importable holds the same objects
    again = write_submission(tmp_path / "again.pkl", plans, format=fmt, **META)
    assert again.read_bytes() == path.read_bytes()


def test_submission_writer_refuses_bad_input_and_never_overwrites(tmp_path):
    path = tmp_path / "s.pkl"
    path.write_text("a file the user wrote")
    with pytest.raises(ValueError, match="exists"):
        write_submission(path, _plans(1), **META)
    assert path.read_text() == "a file the user wrote"
    for plans, match in (({"t": np.full((8, 3), np.nan)}, "finite"), ({"t": np.zeros((8, 2))}, "finite")):
        with pytest.raises(ValueError, match=match):
            write_submission(tmp_path / "x.pkl", plans, **META)
    with pytest.raises(ValueError, match="format"):
        write_submission(tmp_path / "y.pkl", _plans(1), format="v3", **META)
    with pytest.raises(ValueError, match="second stage"):
        write_submission(tmp_path / "z.pkl", _plans(1), format="v1", second_stage=_plans(1), **META)


def test_hostile_submissions_are_value_errors(tmp_path, monkeypatch):
    class RunsCode:
        def __reduce__(self):
            import os

            return os.system, ("true",)

    cases = {"global": pickle.dumps({"predictions": [{"t": RunsCode()}]}), "list": pickle.dumps([1, 2]),
             "garbage": b"\x80\x04garbage", "empty": b""}
    for name, blob in cases.items():
        path = tmp_path / f"{name}.pkl"
        path.write_bytes(blob)
        with pytest.raises(ValueError):
            read_submission(path)
    ns.install(monkeypatch)
    path = tmp_path / "strings.pkl"
    bad = ns.Trajectory.__new__(ns.Trajectory)
    bad.__dict__.update(poses=np.array([["a", "b", "c"]] * 8))
    path.write_bytes(pickle.dumps({"t": bad}))
    with pytest.raises(TypeError, match="real numbers"):
        read_submission(path)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return small_world(tmp_path_factory)


def test_eval_submission_round_trips_through_score(world, tmp_path, capsys):
    """`mojito eval --submission` plans every scene once, writes NAVSIM's pickle and scores what it can;
    `mojito score` on that pickle and the same scoring scenes gives the same per-scene scores."""
    sub = tmp_path / "submission.pkl"
    assert main(["eval", "--data", str(world), "--split", "test", "--agent", "constant_velocity", "--out",
                 str(tmp_path / "eval"), "--submission", str(sub), "--team-name", "t", "--authors", "a",
                 "--authors", "b", "--email", "e", "--institution", "i", "--country", "c"]) == 0
    assert read_submission(sub).metadata["authors"] == ["a", "b"]
    with open(tmp_path / "eval" / "scenes.csv", newline="") as f:
        evaluated = {r["token"]: r for r in csv.DictReader(f)}
    scored = tmp_path / "scores.csv"
    assert main(["score", str(world / "scoring_scenes" / "test"), str(sub), "--out", str(scored), "--jobs", "2",
                 "--no-progress"]) == 0
    with open(scored, newline="") as f:
        rows = {r["token"]: r for r in csv.DictReader(f)}
    assert set(rows) == set(evaluated) and len(rows) > 10
    paired = 0
    for token, row in rows.items():
        final = evaluated[token]["v2_epdms"]  # /16 with EC where the frame 0.5 s earlier was scored, else /14
        paired += final != "nan"
        want = float(final) if final != "nan" else float(evaluated[token]["v2_score"])
        assert float(row["score"]) == pytest.approx(want, abs=1e-6), token
        assert float(row["ego_progress"]) == pytest.approx(float(evaluated[token]["v2_ego_progress"]), abs=1e-6)
    assert paired > 0
    with pytest.raises(ValueError, match="exists"):
        main(["eval", "--data", str(world), "--split", "test", "--agent", "constant_velocity", "--out",
              str(tmp_path / "eval2"), "--submission", str(sub)])
