"""The official NAVSIM test vectors (../shared/navsim_vectors): every case, v1 and v2, EC pairs included.

Discrete sub-metrics must be exactly equal; EP, scores and raw progress within 1e-6; the simulated agent,
PDM-Closed and human states within 1e-6 of the official simulator."""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np
import pytest

from conftest import shared_dir
from mojito.scoring import load_metric_cache, pdm_score, prepare

DISCRETE = {
    "no_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
    "traffic_light_compliance", "time_to_collision_within_bound", "lane_keeping", "history_comfort", "comfort",
    "multiplicative_metrics_prod", "two_frame_extended_comfort",
}  # fmt: skip


def _cases() -> list[dict]:
    root = shared_dir()
    if root is None:
        return []
    return json.loads((root / "navsim_vectors" / "cases.json").read_text())


CASES = _cases()
BY_ID = {c["id"]: c for c in CASES}
pytestmark = pytest.mark.skipif(not CASES, reason="../shared/navsim_vectors is not present")


@lru_cache(maxsize=None)
def _scene(case_id: str, version: str):
    return load_metric_cache(shared_dir() / "navsim_vectors" / BY_ID[case_id]["files"][version])


@lru_cache(maxsize=1)
def _sim_states() -> dict[str, np.ndarray]:
    with np.load(shared_dir() / "navsim_vectors" / "sim_states.npz") as z:
        return {k: z[k] for k in z.files}


def _compare(got: dict, expected: dict, skip: set[str] = frozenset()) -> None:
    for key, want in expected.items():
        if key in skip or not isinstance(want, (int, float)) or want is None:
            continue
        assert key in got, f"missing column {key}"
        if key in DISCRETE:
            assert got[key] == want, f"{key}: {got[key]} != {want}"
        else:
            assert got[key] == pytest.approx(want, abs=1e-6), key


def _first(idx: int) -> float | None:
    return None if idx < 0 else float(idx)


@pytest.mark.parametrize("case_id", [c["id"] for c in CASES])
def test_v1_case(case_id: str) -> None:
    case = BY_ID[case_id]
    scene = _scene(case_id, "v1")
    assert scene.version == "v1" and scene.num_steps == 51 and scene.token == case["token"]
    got = pdm_score(scene, case["trajectory"]["poses"], details=True)
    assert set(got) - {"debug"} == set(case["v1"])
    _compare(got, case["v1"])
    dbg, want = got["debug"], case["v1_debug"]
    assert dbg["progress_raw"] == pytest.approx(want["progress_raw_m"][1], abs=1e-6)
    assert dbg["pdm_progress_raw"] == pytest.approx(want["progress_raw_m"][0], abs=1e-6)
    assert _first(dbg["first_collision_idx"]) == want["first_collision_idx"][1]
    assert _first(dbg["first_ttc_idx"]) == want["first_ttc_idx"][1]
    sim = _sim_states()
    np.testing.assert_allclose(dbg["simulated_states"], sim[case["sim_states_key"]], atol=1e-6, rtol=0)
    np.testing.assert_allclose(prepare(scene).pdm_simulated_states, sim[case["sim_states_key"] + "__pdm_closed"], atol=1e-6, rtol=0)


@pytest.mark.parametrize("case_id", [c["id"] for c in CASES])
def test_v2_case(case_id: str) -> None:
    case = BY_ID[case_id]
    scene = _scene(case_id, "v2")
    assert scene.version == "v2" and scene.num_steps == 41 and scene.log_name == case["log_name"]
    assert scene.timepoint_us * 1e-6 == pytest.approx(case["start_time_s"], abs=1e-6)
    got = pdm_score(scene, case["trajectory"]["poses"], details=True)
    want = case["v2"]
    # `score` of a case with known EC is the /16 form; without `previous` we return the /14 form
    ec_known = want["two_frame_extended_comfort"] is not None
    _compare(got, want, skip={"score", "two_frame_extended_comfort", "epdms"})
    if not ec_known:
        assert got["score"] == pytest.approx(want["score"], abs=1e-6)
    dbg = got["debug"]
    per_proposal = DISCRETE - {"multiplicative_metrics_prod"}
    _compare(dbg["no_filter"], {k: v for k, v in case["v2_debug"]["no_filter"].items() if k in per_proposal})
    if scene.human_trajectory is not None:
        _compare(dbg["human"], {k: v for k, v in case["v2_debug"]["human"].items() if k in per_proposal})
    assert dbg["progress_raw"] == pytest.approx(case["v2_debug"]["progress_raw_m"][1], abs=1e-6)
    assert _first(dbg["first_collision_idx"]) == case["v2_debug"]["first_collision_idx"][1]
    assert _first(dbg["first_ttc_idx"]) == case["v2_debug"]["first_ttc_idx"][1]
    sim = _sim_states()
    np.testing.assert_allclose(dbg["simulated_states"], sim[case["sim_states_key"]], atol=1e-6, rtol=0)
    if case["sim_states_key"] + "__human" in sim:
        np.testing.assert_allclose(prepare(scene).human_simulated_states, sim[case["sim_states_key"] + "__human"], atol=1e-6, rtol=0)


EC_NOW = [c["id"] for c in CASES if c["ec_pair"] and c["ec_pair"]["role"] == "now"]


@pytest.mark.parametrize("case_id", EC_NOW)
def test_v2_extended_comfort_pair(case_id: str) -> None:
    case = BY_ID[case_id]
    prev = BY_ID[case["ec_pair"]["partner"]]
    got = pdm_score(_scene(case_id, "v2"), case["trajectory"]["poses"],
                    previous=(_scene(prev["id"], "v2"), prev["trajectory"]["poses"]))  # fmt: skip
    assert got["two_frame_extended_comfort"] == case["v2"]["two_frame_extended_comfort"] == case["ec_pair"]["ec"]
    assert got["epdms"] == pytest.approx(case["v2"]["epdms"], abs=1e-6)
    assert got["epdms"] == pytest.approx(case["v2"]["score"], abs=1e-6)


def test_every_family_is_covered() -> None:
    assert len(CASES) == 48 and len(EC_NOW) == 6
    assert {c["family"] for c in CASES} >= {"red_light", "human_fail", "heading_wrap", "carpark", "intersection"}


def _assert_same(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key, value in want.items():
        if isinstance(value, dict):
            _assert_same(got[key], value)
        else:
            np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(value), err_msg=key)


@pytest.mark.parametrize("version", ["v1", "v2"])
def test_first_call_equals_prepare_then_score(version: str) -> None:
    """pdm_score on a fresh scene prepares and scores in one call (one map pass for the PDM-Closed reference,
    the human and the proposal): bit for bit what a kept prepare() handle gives, with either map index."""
    rng = np.random.default_rng(5)
    for case in CASES:
        scene = load_metric_cache(shared_dir() / "navsim_vectors" / case["files"][version])
        base = np.asarray(case["trajectory"]["poses"])
        traj = base + rng.normal(scale=[0.5, 0.3, 0.03], size=base.shape).cumsum(axis=0)
        first = pdm_score(scene, traj, details=True)  # the fresh-scene path
        for dense in (False, True):
            handle = prepare(scene, dense_index=dense)
            _assert_same(pdm_score(handle, traj, details=True), first)
            _assert_same(pdm_score(handle, traj, details=True), first)  # the handle is not consumed
