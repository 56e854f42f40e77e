"""Cache reading, scene files, batch scoring and malformed input."""

from __future__ import annotations

import json
import lzma
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from mojito.scoring import (
    ScoringScene,
    UnsafeCacheError,
    iter_metric_cache_folder,
    load_metric_cache,
    load_scene,
    pdm_score,
    pdm_score_many,
    save_scene,
)


@pytest.fixture(scope="module")
def vectors(shared) -> Path:
    return shared / "navsim_vectors"


@pytest.fixture(scope="module")
def cases(vectors) -> dict:
    return {c["id"]: c for c in json.loads((vectors / "cases.json").read_text())}


# ----------------------------------------------------------------------------------------------------
# restricted unpickler
# ----------------------------------------------------------------------------------------------------


class Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def _xz(obj_bytes: bytes) -> bytes:
    return lzma.compress(obj_bytes, preset=0)


def test_refuses_unknown_classes(tmp_path: Path) -> None:
    import collections
    import datetime

    for payload in (Evil(), datetime.date(2020, 1, 1), collections.OrderedDict(a=1)):
        f = tmp_path / "evil.pkl"
        f.write_bytes(_xz(pickle.dumps(payload, protocol=5)))
        with pytest.raises(UnsafeCacheError, match="refusing to construct"):
            load_metric_cache(f)


def test_refuses_os_system_even_inside_a_cache(tmp_path: Path, vectors: Path) -> None:
    raw = lzma.decompress((vectors / "v1" / "vis_001.pkl").read_bytes())
    # swap the first nuPlan global for os.system: the reader must refuse, not call it
    hacked = raw.replace(b"navsim.planning.metric_caching.metric_cache", b"os", 1)
    f = tmp_path / "hacked.pkl"
    f.write_bytes(_xz(hacked))
    with pytest.raises((UnsafeCacheError, ValueError)):
        load_metric_cache(f)


def test_truncated_and_garbage_files(tmp_path: Path, vectors: Path) -> None:
    data = (vectors / "v2" / "vis_001.pkl").read_bytes()
    for name, blob in {"truncated_xz": data[: len(data) // 2], "garbage": b"not a cache",
                       "truncated_pickle": _xz(lzma.decompress(data)[:5000])}.items():  # fmt: skip
        f = tmp_path / f"{name}.pkl"
        f.write_bytes(blob)
        with pytest.raises(ValueError, match=str(f.name)):
            load_metric_cache(f)


def test_not_a_metric_cache(tmp_path: Path) -> None:
    f = tmp_path / "list.pkl"
    f.write_bytes(_xz(pickle.dumps([1, 2, 3])))
    with pytest.raises(ValueError, match="not a MetricCache"):
        load_metric_cache(f)


def test_reads_every_visible_cache(vectors: Path, cases: dict) -> None:
    for case in cases.values():
        for v in ("v1", "v2"):
            s = load_metric_cache(vectors / case["files"][v])
            assert s.version == v and s.token == case["token"]
            assert len(s.map_polygons) > 0 and len(s.centerline) > 1
            if v == "v2":
                assert s.human_trajectory.shape == (8, 3) and s.past_states.shape == (4, 11)


def test_red_light_polygons_are_read(vectors: Path, cases: dict) -> None:
    red = [c for c in cases.values() if c["family"] == "red_light"]
    assert any(len(load_metric_cache(vectors / c["files"]["v2"]).red_light_step) > 0 for c in red)


def test_cache_folder_layout(tmp_path: Path, vectors: Path, cases: dict) -> None:
    ids = ["vis_001", "vis_002"]
    for cid in ids:
        c = cases[cid]
        dst = tmp_path / c["log_name"] / "unknown" / c["token"] / "metric_cache.pkl"
        dst.parent.mkdir(parents=True)
        shutil.copy(vectors / c["files"]["v2"], dst)
    found = dict(iter_metric_cache_folder(tmp_path))
    assert set(found) == {cases[i]["token"] for i in ids}
    (tmp_path / "metadata").mkdir()
    rows = ["file_name"] + [f"/elsewhere/cache/{cases[i]['log_name']}/unknown/{cases[i]['token']}/metric_cache.pkl" for i in ids]
    (tmp_path / "metadata" / "cache_metadata.csv").write_text("\n".join(rows) + "\n")
    assert dict(iter_metric_cache_folder(tmp_path)) == found  # re-rooted index entries


# ----------------------------------------------------------------------------------------------------
# scene files
# ----------------------------------------------------------------------------------------------------


def test_scene_roundtrip_scores_identically(tmp_path: Path, vectors: Path, cases: dict) -> None:
    for cid, v in (("vis_012", "v1"), ("vis_012", "v2"), ("vis_040_now", "v2")):
        scene = load_metric_cache(vectors / cases[cid]["files"][v])
        path = tmp_path / f"{cid}_{v}.npz"
        save_scene(scene, path)
        back = load_scene(path)
        for name in ("box_corners", "ego_state", "pdm_states", "centerline", "map_layers"):
            np.testing.assert_array_equal(getattr(back, name), getattr(scene, name))
        assert back.track_tokens == scene.track_tokens and back.route_lane_ids == scene.route_lane_ids
        traj = cases[cid]["trajectory"]["poses"]
        assert pdm_score(back, traj) == pdm_score(scene, traj)
    with np.load(path, allow_pickle=False) as z:  # no object arrays: readable without pickle
        assert "header.json" in z.files


def test_load_scene_rejects_foreign_files(tmp_path: Path) -> None:
    f = tmp_path / "x.npz"
    np.savez(f, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a mojito scene"):
        load_scene(f)
    f.write_bytes(b"garbage")
    with pytest.raises(ValueError):
        load_scene(f)


def test_scene_validation_names_the_field(vectors: Path, cases: dict) -> None:
    scene = load_metric_cache(vectors / cases["vis_027_now"]["files"]["v1"])
    assert len(scene.box_track) > 0
    kwargs = {k: getattr(scene, k) for k in scene.__dataclass_fields__}
    with pytest.raises(ValueError, match="ego_state"):
        ScoringScene(**{**kwargs, "ego_state": np.zeros(7)})
    with pytest.raises(ValueError, match="box_track"):
        ScoringScene(**{**kwargs, "box_track": kwargs["box_track"][:-1]})
    with pytest.raises(ValueError, match="version"):
        ScoringScene(**{**kwargs, "version": "v3"})
    with pytest.raises(ValueError, match="ego_state holds non-finite"):
        ScoringScene(**{**kwargs, "ego_state": np.full(11, np.nan)})
    with pytest.raises(ValueError, match="centerline"):
        ScoringScene(**{**kwargs, "centerline": np.zeros((1, 3))})


# ----------------------------------------------------------------------------------------------------
# batch scoring and bad trajectories
# ----------------------------------------------------------------------------------------------------


def test_many_proposals_equal_single_calls_whatever_the_threads(vectors: Path, cases: dict) -> None:
    case = cases["vis_020"]
    scene = load_metric_cache(vectors / case["files"]["v2"])
    rng = np.random.default_rng(0)
    base = np.asarray(case["trajectory"]["poses"])
    props = base[None] + rng.normal(scale=[0.8, 0.4, 0.05], size=(24, 8, 3)).cumsum(axis=1)
    one = pdm_score_many(scene, props, num_threads=1)
    two = pdm_score_many(scene, props, num_threads=2)
    for k in one:
        np.testing.assert_array_equal(one[k], two[k])
    for i in (0, 7, 23):
        single = pdm_score(scene, props[i])
        for k in single:
            assert single[k] == one[k][i], k


@pytest.mark.parametrize("case_id, version", [("vis_020", "v2"), ("vis_005", "v1"), ("vis_033_now", "v2")])
def test_no_index_equals_map_index_even_far_outside(vectors: Path, cases: dict, case_id: str, version: str) -> None:
    """One proposal gets no map index (one edge walk per polygon for all its points), a batch of >= 64 a grid
    over the whole map: the same answers, also for fast, far-off and backwards proposals."""
    case = cases[case_id]
    scene = load_metric_cache(vectors / case["files"][version])
    rng = np.random.default_rng(3)
    base = np.asarray(case["trajectory"]["poses"])
    props = base[None] + rng.normal(scale=[0.8, 0.4, 0.05], size=(64, 8, 3)).cumsum(axis=1)
    props[1:8, :, :2] *= np.arange(2, 9)[:, None, None]  # up to 8x the speed
    props[8:16, :, 1] += np.linspace(10, 150, 8)[:, None]  # far to the side
    props[16:20] = -props[16:20]  # backwards
    many = pdm_score_many(scene, props, num_threads=2)
    for i in range(len(props)):
        single = pdm_score(scene, props[i])
        for k in single:
            assert single[k] == many[k][i], (i, k)


def test_many_scenes(vectors: Path, cases: dict) -> None:
    ids = ["vis_001", "vis_005", "vis_010", "vis_015"]
    scenes = [load_metric_cache(vectors / cases[i]["files"]["v1"]) for i in ids]
    trajs = [cases[i]["trajectory"]["poses"] for i in ids]
    results = pdm_score_many(scenes, trajs, num_threads=2)
    for r, i in zip(results, ids):
        assert r["score"] == pytest.approx(cases[i]["v1"]["score"], abs=1e-6)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.full((8, 3), np.nan), "NaN"),
        (np.zeros((8, 2)), r"\(T, 3\)"),
        (np.zeros((0, 3)), r"\(T, 3\)"),
        (np.zeros(24), r"\(T, 3\)"),
        ([[0, 0, np.inf]] * 8, "NaN or infinite"),
    ],
)
def test_bad_trajectories_raise(vectors: Path, cases: dict, bad, match: str) -> None:
    scene = load_metric_cache(vectors / cases["vis_001"]["files"]["v1"])
    with pytest.raises(ValueError, match=match):
        pdm_score(scene, bad)


def test_bad_batches_and_versions(vectors: Path, cases: dict) -> None:
    scene = load_metric_cache(vectors / cases["vis_001"]["files"]["v2"])
    with pytest.raises(ValueError, match=r"\(K, T, 3\)"):
        pdm_score_many(scene, np.zeros((4, 8)))
    with pytest.raises(ValueError, match="NaN"):
        pdm_score_many(scene, np.full((2, 8, 3), np.nan))
    with pytest.raises(ValueError, match="50"):
        pdm_score(scene, np.zeros((8, 3)), version="v1")  # a v2 cache has only 41 steps
    with pytest.raises(ValueError, match="version"):
        pdm_score(scene, np.zeros((8, 3)), version="v9")
    with pytest.raises(ValueError, match="same log"):
        other = load_metric_cache(vectors / cases["vis_002"]["files"]["v2"])
        pdm_score(scene, np.zeros((8, 3)), previous=(other, np.zeros((8, 3))))


def test_plain_columns_equal_detailed(vectors: Path, cases: dict) -> None:
    """pdm_score without details (the binding's scalar-only result) gives the columns of details=True."""
    for version in ("v1", "v2"):
        for i in ("vis_001", "vis_010"):
            scene = load_metric_cache(vectors / cases[i]["files"][version])
            poses = np.asarray(cases[i]["trajectory"]["poses"])
            for traj in (poses, poses + [0.5, -0.3, 0.02]):
                full = pdm_score(scene, traj, details=True)
                assert pdm_score(scene, traj) == {k: v for k, v in full.items() if k != "debug"}


@pytest.mark.parametrize("header, match", [([1, 2], "not a mojito scene"), (None, "not a mojito scene"),
                                           ({"format": "mojito.ScoringScene", "format_version": "1"}, "integer"),
                                           ({"format": "mojito.ScoringScene", "format_version": 99}, "newer")])
def test_load_scene_rejects_headers_of_the_wrong_kind(tmp_path: Path, header, match: str) -> None:
    f = tmp_path / "x.npz"
    np.savez(f, **{"header.json": np.frombuffer(json.dumps(header).encode(), np.uint8)})
    with pytest.raises(ValueError, match=match):
        load_scene(f)
    np.savez(f, **{"header.json": np.frombuffer(b"\xff{not json", np.uint8)})
    with pytest.raises(ValueError, match="not JSON"):
        load_scene(f)


def test_an_array_header_numpy_cannot_parse_is_a_value_error(tmp_path: Path) -> None:
    """Found fuzzing scene files: a damaged .npy header inside the zip makes numpy raise tokenize.TokenError
    (the fuzz corpus's reproducer: an unclosed bracket in the first array's header)."""
    f = Path(__file__).resolve().parents[2] / "fuzz" / "corpus" / "scene_file" / "regress_npy_header_token_error.npz"
    with pytest.raises(ValueError, match="not a readable scene file"):
        load_scene(f)
