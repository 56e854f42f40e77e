"""The metric-cache reader's C-level records and one-pass polygon assembly (round 5b): the same results as
the per-polygon path, and a clear ValueError (never a crash, never a constructed foreign class) for
malformed records, WKB and mutated files."""

from __future__ import annotations

import gc
import lzma
import pickle
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mojito.scoring import ScoringScene, UnsafeCacheError, load_metric_cache
from mojito.safe_pickle import loads
from mojito.scoring.metric_cache import unpickle as U
from mojito.scoring.metric_cache import wkb as W
from mojito.scoring.scene import PolygonSet


def _records(raw: bytes):
    """Pickle bytes through the metric-cache reader's unpickler and allow-list."""
    return loads(raw, allowed=U.cache_globals(), what="NAVSIM metric cache", max_bytes=64 << 20)


@pytest.fixture(scope="module")
def vectors(shared) -> Path:
    return shared / "navsim_vectors"


def _xz(raw: bytes) -> bytes:
    return lzma.compress(raw, preset=0)


def _wkb(rings: list[np.ndarray], little: bool = True) -> bytes:
    e = "<" if little else ">"
    out = bytes([1 if little else 0]) + struct.pack(e + "II", 3, len(rings))
    for r in rings:
        r = np.asarray(r, np.float64).reshape(-1, 2)
        out += struct.pack(e + "I", len(r)) + r.astype(e + "f8").tobytes()
    return out


def _reference(wkbs: list[bytes]) -> PolygonSet:
    """The loader's previous path: parse each polygon's rings, then PolygonSet.from_list."""
    items = []
    for w in wkbs:
        rings = W.parse_polygon_wkb(w)
        items.append(rings[0] if len(rings) == 1 else (rings[0], rings[1:]))
    return PolygonSet.from_list(items)


def _same(a: PolygonSet, b: PolygonSet) -> None:
    for part in ("xy", "ring_start", "poly_ring_start"):
        x, y = getattr(a, part), getattr(b, part)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), part


def test_polygon_set_matches_the_per_polygon_path_on_every_cached_polygon(vectors: Path) -> None:
    n = 0
    for f in sorted(vectors.glob("v[12]/*.pkl")):
        cache = _records(lzma.decompress(f.read_bytes()))
        polys = cache["drivable_area_map"]._args[2]
        _same(W.polygon_set(polys), _reference(polys))
        n += len(polys)
    assert n > 1000


def test_polygon_set_closing_vertices_holes_and_byte_order() -> None:
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    hole = np.array([[0.2, 0.2], [0.4, 0.2], [0.3, 0.4]])
    cases = [
        _wkb([sq]),  # open ring
        _wkb([np.vstack([sq, sq[:1]])]),  # closed ring
        _wkb([np.vstack([sq, sq[:1], sq[:1]])]),  # closing vertex twice: from_list drops the second one
        _wkb([np.vstack([sq, sq[:1]]), np.vstack([hole, hole[:1]])]),  # a hole
        _wkb([np.vstack([sq, sq[:1]])], little=False),  # big endian
        _wkb([np.array([[0.0, 0.0], [1, 0], [1, 1], [-0.0, 0.0]])]),  # -0.0 == 0.0: closed, as np.array_equal
    ]
    _same(W.polygon_set(cases), _reference(cases))
    _same(W.polygon_set([]), PolygonSet.from_list([]))
    assert W.polygon_set(cases).xy.flags.writeable


@pytest.mark.parametrize(
    "blob",
    [
        b"",
        b"\x01\x03\x00\x00",  # shorter than a header
        b"\x01\x02\x00\x00\x00\x01\x00\x00\x00",  # a LineString
        b"\x01\x03\x00\x00\x00\x00\x00\x00\x00",  # no rings
        b"\x01\x03\x00\x00\x00\x01\x00\x00\x00\x05\x00",  # truncated ring header
        _wkb([np.zeros((5, 2))])[:-8],  # truncated coordinates
        _wkb([np.array([[0.0, 0.0], [1, 0], [0, 0]])]),  # 2 distinct vertices
        _wkb([np.zeros((0, 2))]),  # an empty ring
        b"\x01\x03\x00\x00\x00\xff\xff\xff\xff",  # 4 G rings announced
    ],
)
def test_polygon_set_refuses_malformed_wkb(blob: bytes) -> None:
    with pytest.raises(ValueError):
        W.polygon_set([blob])


@pytest.mark.parametrize("bad", [None, 3, "text", [b"\x01"]])
def test_polygon_set_refuses_non_bytes(bad) -> None:
    with pytest.raises(ValueError):
        W.polygon_set([bad])


def _record_pickle(module: str, name: str, state_ops: bytes) -> bytes:
    """PROTO 5; module.name via STACK_GLOBAL; NEWOBJ(); <state_ops>; BUILD; STOP."""

    def uni(s: str) -> bytes:
        b = s.encode()
        return b"\x8c" + bytes([len(b)]) + b

    return b"\x80\x05" + uni(module) + uni(name) + b"\x93" + b")" + b"\x81" + state_ops + b"b."


MC = ("navsim.planning.metric_caching.metric_cache", "MetricCache")
SE2 = ("nuplan.common.actor_state.state_representation", "StateSE2")


@pytest.mark.parametrize(
    "state_ops",
    [
        b"K\x05",  # an int
        b"N",  # None
        b"X\x03\x00\x00\x00abc",  # a str: dict.update refuses a sequence of non-pairs
        b"]K\x01a",  # a list of non-pairs
        b"}",  # an empty dict: no fields
    ],
)
def test_malformed_record_states_are_value_errors(tmp_path: Path, state_ops: bytes) -> None:
    f = tmp_path / "bad.pkl"
    f.write_bytes(_xz(_record_pickle(*MC, state_ops)))
    with pytest.raises(ValueError):
        load_metric_cache(f)


def test_records_hold_their_state_without_running_code() -> None:

    raw = _record_pickle(*SE2, b"N}(X\x01\x00\x00\x00xG?\xf0\x00\x00\x00\x00\x00\x00u\x86")  # (None, {x: 1.0})
    rec = _records(raw)
    assert isinstance(rec, U.SlotRecord) and type(rec).__name__ == "StateSE2" and rec == [None, {"x": 1.0}]
    with pytest.raises(TypeError):
        pickle.dumps(rec)
    mc = _records(_record_pickle(*MC, b"}(X\x01\x00\x00\x00aK\x01u"))
    assert isinstance(mc, U.Record) and mc == {"a": 1}
    with pytest.raises(TypeError):
        pickle.dumps(mc)


def test_a_foreign_global_in_a_build_state_is_refused(tmp_path: Path) -> None:
    state = b"\x8c\x02os\x8c\x06system\x93"  # BUILD(os.system): find_class must refuse it first
    f = tmp_path / "evil.pkl"
    f.write_bytes(_xz(_record_pickle(*MC, state)))
    with pytest.raises(UnsafeCacheError, match="refusing to construct os.system"):
        load_metric_cache(f)


@pytest.mark.parametrize("enabled", [True, False])
def test_the_collector_is_left_as_found(vectors: Path, enabled: bool) -> None:
    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        load_metric_cache(vectors / "v2" / "vis_001.pkl")
        assert gc.isenabled() is enabled
        with pytest.raises(ValueError):
            load_metric_cache(vectors / "README.md")
        assert gc.isenabled() is enabled
    finally:
        (gc.enable if was else gc.disable)()


@pytest.fixture(scope="module")
def raw_caches(vectors: Path) -> list[bytes]:
    return [lzma.decompress((vectors / v / "vis_003.pkl").read_bytes()) for v in ("v1", "v2")]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    which=st.integers(0, 1),
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), max_size=4),
)
def test_fuzz_truncated_and_flipped_pickles(tmp_path_factory, raw_caches, which, cut, flips) -> None:
    raw = bytearray(raw_caches[which])
    for pos, x in flips:
        raw[int(pos * (len(raw) - 1))] ^= x
    raw = bytes(raw[: max(1, int(cut * len(raw)))]) if cut < 1.0 else bytes(raw)
    f = tmp_path_factory.mktemp("fuzz") / "m.pkl"
    f.write_bytes(_xz(raw))
    try:
        scene = load_metric_cache(f)
    except ValueError:  # UnsafeCacheError is one too
        return
    assert isinstance(scene, ScoringScene)


def test_fuzz_flipped_xz_bytes(tmp_path: Path, vectors: Path) -> None:
    data = (vectors / "v2" / "vis_003.pkl").read_bytes()
    rng = np.random.default_rng(5)
    for i in range(40):
        blob = bytearray(data)
        for p in rng.integers(0, len(blob), 1 + i % 3):
            blob[p] ^= int(rng.integers(1, 256))
        f = tmp_path / f"x{i}.pkl"
        f.write_bytes(bytes(blob))
        try:
            load_metric_cache(f)
        except ValueError:
            pass


def _object_array_pickle(shape_from: int, shape_to: int) -> bytes:
    raw = pickle.dumps(np.array([None] * shape_from, dtype=object), protocol=5)
    old, new = b"K" + bytes([shape_from]) + b"\x85", b"K" + bytes([shape_to]) + b"\x85"  # BININT1 n, TUPLE1
    assert raw.count(old) == 1
    return raw.replace(old, new)


def test_object_arrays_are_checked_before_numpy_sees_them(tmp_path: Path) -> None:
    """numpy's ndarray.__setstate__ crashes the process on an object array whose shape disagrees with
    its objects (found fuzzing a real v2 cache: one flipped shape byte); the reader refuses it."""

    ok = _records(_object_array_pickle(5, 5))
    assert list(ok) == [None] * 5 and len(ok) == 5
    f = tmp_path / "shape.pkl"
    f.write_bytes(_xz(_object_array_pickle(5, 179)))
    with pytest.raises(UnsafeCacheError, match="one object per element"):
        load_metric_cache(f)


def test_numeric_reconstructed_arrays_are_checked(tmp_path: Path) -> None:

    a = np.arange(6.0).reshape(2, 3)
    out = _records(pickle.dumps(a, protocol=4))
    np.testing.assert_array_equal(np.asarray(out), a)
    bad = pickle.dumps(a, protocol=4).replace(b"K\x02K\x03\x86", b"K\x07K\x03\x86")
    f = tmp_path / "short.pkl"
    f.write_bytes(_xz(bad))
    with pytest.raises(ValueError, match="bytes"):
        load_metric_cache(f)
