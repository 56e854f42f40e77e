"""mojito.scoring.metrics: the column table against what pdm_score returns and what the table users list, the
one weighted-score formula against the C++ scorer and the official vectors, and the one-stage pairing rule
against the official one-stage run over the vectors (and an independent reading of NAVSIM's rule)."""

from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import shared_dir
from mojito import _core
from mojito.scoring import load_metric_cache, pdm_score, prepare
from mojito.scoring.api import extended_comfort
from mojito.scoring.metrics import (
    EC_COLUMNS,
    EC_KEY,
    V1_COLUMNS,
    V2_COLUMNS,
    Frame,
    frame_gap_reason,
    frame_gap_s,
    one_stage_pairs,
    paper_columns,
    result_columns,
    weighted_score,
)
from test_scoring_spec import cv, straight_scene


def _cases() -> list[dict]:
    root = shared_dir()
    return [] if root is None else json.loads((root / "navsim_vectors" / "cases.json").read_text())


CASES = _cases()
needs_vectors = pytest.mark.skipif(not CASES, reason="../shared/navsim_vectors is not present")


@lru_cache(maxsize=None)
def _scene(case_id: str, version: str):
    case = next(c for c in CASES if c["id"] == case_id)
    return load_metric_cache(shared_dir() / "navsim_vectors" / case["files"][version])


# ---------------------------------------------------------------------------------------------------------
# columns
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("version, columns", [("v1", V1_COLUMNS), ("v2", V2_COLUMNS)])
def test_result_columns_are_what_pdm_score_returns(version: str, columns: tuple) -> None:
    got = pdm_score(straight_scene(version=version), cv(5.0))
    assert tuple(got) == columns == result_columns(version)


def test_extended_comfort_columns() -> None:
    now, prev = straight_scene(version="v2"), straight_scene(version="v2")
    prev.timepoint_us -= 500_000
    got = pdm_score(now, cv(5.0), previous=(prev, cv(5.0)))
    assert tuple(got) == V2_COLUMNS + EC_COLUMNS
    assert result_columns("v2", extended_comfort=True) == (*V2_COLUMNS[:-1], EC_KEY, "score")


def test_paper_columns_serve_the_table_users() -> None:
    """The tables that evaluate.py and studies.py list by hand are the table's (so the lists cannot drift)."""
    evaluate = pytest.importorskip("mojito.evaluate")
    studies = pytest.importorskip("mojito.studies")
    assert list(paper_columns("v1")) == evaluate.V1_COLUMNS
    assert list(paper_columns("v2")) == evaluate.V2_COLUMNS
    assert paper_columns("v1") == tuple((t, k.removeprefix("v1_")) for t, k in studies.V1)
    assert paper_columns("v2") == tuple((t, k.removeprefix("v2_")) for t, k in studies.V2)
    no_ec = [c for c in evaluate.V2_COLUMNS if c[0] not in ("EC", "EPDMS")] + [("EPDMS (no EC)", "score")]
    assert list(paper_columns("v2", with_ec=False)) == no_ec


def test_csv_columns_of_the_cli(tmp_path) -> None:
    cli = pytest.importorskip("mojito.scoring.cli")
    for version in ("v1", "v2"):
        cols = cli.write_csv([cli.Row("t", valid=True, version=version)], tmp_path / "s.csv")
        assert tuple(cols) == result_columns(version, extended_comfort=version == "v2")


# ---------------------------------------------------------------------------------------------------------
# weighted_score
# ---------------------------------------------------------------------------------------------------------


def test_weighted_score_by_hand() -> None:
    v1 = dict(no_at_fault_collisions=1.0, drivable_area_compliance=1.0, ego_progress=0.75,
              time_to_collision_within_bound=1.0, comfort=1.0, driving_direction_compliance=0.0)  # fmt: skip
    assert weighted_score(v1, "v1") == pytest.approx((0.75 * 5 + 5 + 2) / 12)  # DDC has weight 0 in v1
    v2 = dict(no_at_fault_collisions=1.0, drivable_area_compliance=1.0, driving_direction_compliance=0.5,
              traffic_light_compliance=1.0, ego_progress=1.0, time_to_collision_within_bound=1.0,
              lane_keeping=0.0, history_comfort=1.0)  # fmt: skip
    assert weighted_score(v2, "v2") == pytest.approx(0.5 * 12 / 14)
    assert weighted_score({**v2, EC_KEY: math.nan}, "v2") == weighted_score(v2, "v2")
    assert weighted_score({**v2, EC_KEY: 0.0}, "v2") == pytest.approx(0.5 * 12 / 16)
    assert weighted_score({**v2, EC_KEY: 1.0}, "v2") == pytest.approx(0.5 * 14 / 16)


@needs_vectors
@pytest.mark.parametrize("version", ["v1", "v2"])
def test_weighted_score_equals_the_cpp_score(version: str) -> None:
    """On every official case: the Python formula gives the C++ `score` bit for bit, and the official one."""
    for case in CASES:
        got = pdm_score(_scene(case["id"], version), case["trajectory"]["poses"])
        assert weighted_score(got, version) == got["score"], case["id"]
        if version == "v1" or case["v2"][EC_KEY] is None:
            assert got["score"] == pytest.approx(case[version]["score"], abs=1e-9)


# ---------------------------------------------------------------------------------------------------------
# one-stage pairing
# ---------------------------------------------------------------------------------------------------------


@needs_vectors
def test_pairs_of_the_official_one_stage_run() -> None:
    """The official one-stage post-processing ran over all 48 v2 cases: exactly the frames it wrote EC to
    are paired, each with its partner, and EC and the /16 score follow."""
    scenes = [_scene(c["id"], "v2") for c in CASES]
    frames = [Frame(s.log_name, s.timepoint_us, s.scene_type == 0) for s in scenes]
    pairs = one_stage_pairs(frames)
    assert {CASES[p.now]["id"] for p in pairs} == {c["id"] for c in CASES if c["v2"][EC_KEY] is not None}
    for p in pairs:
        now, prev = CASES[p.now], CASES[p.previous]
        assert now["ec_pair"]["partner"] == prev["id"] and not p.reason
        assert p.dt_s == now["start_time_s"] - prev["start_time_s"]  # NAVSIM's start_time difference
        a = pdm_score(scenes[p.now], now["trajectory"]["poses"], details=True)
        b = pdm_score(scenes[p.previous], prev["trajectory"]["poses"], details=True)
        ec = extended_comfort(a["debug"]["simulated_states"], b["debug"]["simulated_states"], p.dt_s)
        assert ec == now["v2"][EC_KEY]
        assert weighted_score({**a, EC_KEY: ec}, "v2") == pytest.approx(now["v2"]["score"], abs=1e-9)


def _reference_pairs(frames: list[Frame]) -> set[tuple[int, int]]:
    """NAVSIM's infer_start_adjacent_mapping, read independently: per log, ORIGINAL rows sorted by start time
    (seconds), each row mapped to the previous row when the difference is within 0.55 s."""
    out = set()
    for log in {f.log_name for f in frames if f.log_name}:
        rows = sorted((f.timepoint_us * 1e-6, i) for i, f in enumerate(frames) if f.log_name == log and f.original)
        for (t0, i0), (t1, i1) in zip(rows, rows[1:]):
            if abs(t1 - t0) <= 0.55:
                out.add((i1, i0))
    return out


frame_lists = st.lists(
    st.tuples(st.sampled_from(["a", "b", "c"]), st.integers(0, 12), st.integers(-3000, 3000), st.booleans()),
    max_size=24,
    unique_by=lambda f: (f[0], f[1]),
)


@settings(max_examples=200, deadline=None)
@given(frame_lists)
def test_pairing_matches_navsims_rule(raw) -> None:
    """Random logs of frames about 0.5 s apart (jittered, some gaps, some synthetic), in random order."""
    t0 = 1_650_000_000_000_000
    frames = [Frame(log, t0 + k * 500_000 + jitter + (k > 6) * 120_000, original) for log, k, jitter, original in raw]
    pairs = one_stage_pairs(frames)
    assert {(p.now, p.previous) for p in pairs} == _reference_pairs(frames)
    for p in pairs:
        assert frames[p.now].log_name == frames[p.previous].log_name and frames[p.now].original
        assert (p.reason == "") == (0 < p.dt_s < 0.55 and round(p.dt_s / 0.1) >= 1)


def test_unpairable_gaps_become_reasons_not_crashes() -> None:
    """NAVSIM asserts 0 < dt < 0.55 s after pairing |dt| <= 0.55 s: equal start times (and a gap rounding to
    no 0.1 s sample) are paired but cannot be scored; they get a reason, and the C++ refuses them alike."""
    t0 = 1_650_000_000_000_000
    frames = [Frame("a", t0), Frame("a", t0), Frame("b", t0), Frame("b", t0 + 20_000), Frame("c", 2),
              Frame("c", 550_002), Frame("d", t0), Frame("d", t0 + 500_000), Frame("", t0), Frame("", t0 + 1)]  # fmt: skip
    pairs = {p.now: p for p in one_stage_pairs(frames)}
    assert set(pairs) == {1, 3, 5, 7}  # no log name: never paired
    assert pairs[5].dt_s == 0.55 and pairs[5].reason  # exactly 0.55 s (in floats): NAVSIM's assert would fail
    assert pairs[1].reason and pairs[3].reason and not pairs[7].reason
    states = prepare(straight_scene(version="v2")).pdm_simulated_states
    for p in pairs.values():
        if p.reason:
            with pytest.raises(ValueError, match="0 < dt < 0.55"):
                extended_comfort(states, states, p.dt_s)
            with pytest.raises(ValueError, match="0 < dt < 0.55"):
                _core.extended_comfort(states, states, p.dt_s)
        else:
            assert extended_comfort(states, states, p.dt_s) == 1.0


def test_cpp_shift_is_pythons_round() -> None:
    """The C++ overlap shift is round(dt / 0.1) (half to even), 0 outside NAVSIM's domain, over a sweep
    that crosses every half-sample boundary."""
    for dt in np.concatenate([np.linspace(-0.1, 0.7, 8001), [0.05, 0.15, 0.25, 0.35, 0.45, 0.55]]):
        want = round(dt / 0.1) if 0 < dt < 0.55 else 0
        assert _core.extended_comfort_shift(float(dt)) == want, dt
        assert (frame_gap_reason(float(dt)) == "") == (want >= 1)


def test_pdm_score_refuses_an_unpairable_previous_frame() -> None:
    now, prev = straight_scene(version="v2"), straight_scene(version="v2")
    with pytest.raises(ValueError, match="cannot be compared"):
        pdm_score(now, cv(5.0), previous=(prev, cv(5.0)))  # same start time
    prev.timepoint_us -= 600_000
    with pytest.raises(ValueError, match="cannot be compared"):
        pdm_score(now, cv(5.0), previous=(prev, cv(5.0)))
    prev.timepoint_us += 100_000
    assert frame_gap_s(prev.timepoint_us, now.timepoint_us) == pytest.approx(0.5)
    assert pdm_score(now, cv(5.0), previous=(prepare(prev), cv(5.0)))[EC_KEY] == 1.0
