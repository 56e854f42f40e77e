"""PillarGroup (C++) against the independent numpy reference, on random, adversarial and real clouds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mojito
from test_lidar_reference import reference_features, reference_pillar_group

DEFAULTS = dict(x_range=(0.0, 32.0), y_range=(-16.0, 16.0), z_range=(-3.0, 100.0), grid=(32, 32),
                num_pillars=512)


def with_row_index(points: np.ndarray) -> np.ndarray:
    """The cloud plus a last column holding each row's index (exact in float32 below 2^24 rows)."""
    return np.column_stack([points, np.arange(len(points), dtype=points.dtype)])


def check_against_reference(points, *, features=("dx", "dy", "z"), pad="empty_cells", seed=0, **opts):
    """Every deterministic output equal to the reference; sampled rows drawn from the right pillar."""
    o = {**DEFAULTS, **opts}
    n = o.pop("points_per_pillar", 64)
    cloud = with_row_index(points)
    idx_feature = f"c{cloud.shape[1] - 1}"
    tok = mojito.pillar_group(cloud, features=(*features, idx_feature), pad=pad, seed=seed,
                              points_per_pillar=n, **o)
    ref = reference_pillar_group(cloud, o["x_range"], o["y_range"], o["z_range"], o["grid"], o["num_pillars"])
    K, R = o["num_pillars"], len(ref.cells)
    assert tok.points.shape == (K, n, len(features) + 1) and tok.points.dtype == np.float32
    assert tok.centers.shape == (K, 3) and tok.centers.dtype == np.float32
    assert tok.cells.dtype == np.int32 and tok.counts.dtype == np.int32 and tok.mask.dtype == np.bool_
    np.testing.assert_array_equal(tok.cells[:R], ref.cells)
    np.testing.assert_array_equal(tok.counts[:R], ref.counts)
    np.testing.assert_array_equal(tok.centers[:R], ref.centers)
    assert tok.mask[:R].all() and not tok.mask[R:].any()
    assert (tok.counts[R:] == 0).all() and (tok.points[R:] == 0).all()
    for r in range(R):
        members = ref.members[r]
        picked = tok.points[r, :, -1].astype(np.int64)
        if len(members) >= n:  # a subset without repeats
            assert len(set(picked.tolist())) == n
            assert set(picked.tolist()) <= set(members.tolist())
        else:  # cyclic repeats in cloud order, exactly
            np.testing.assert_array_equal(picked, members[np.arange(n) % len(members)])
        expect = reference_features(cloud, picked, ref.centers[r], features)
        np.testing.assert_array_equal(tok.points[r, :, :-1], expect)
    if pad == "empty_cells":
        assert np.isin(tok.cells[R:], ref.empty_cells).all()
        nx = o["grid"][0]
        sx = (o["x_range"][1] - o["x_range"][0]) / nx
        sy = (o["y_range"][1] - o["y_range"][0]) / o["grid"][1]
        c = tok.cells[R:]
        np.testing.assert_array_equal(tok.centers[R:, 0], (o["x_range"][0] + (c % nx + 0.5) * sx).astype(np.float32))
        np.testing.assert_array_equal(tok.centers[R:, 1], (o["y_range"][0] + (c // nx + 0.5) * sy).astype(np.float32))
        assert (tok.centers[R:, 2] == 0).all()
    else:
        assert (tok.cells[R:] == -1).all() and (tok.centers[R:] == 0).all()
    return tok, ref


def uniform_cloud(n, seed=0, lo=(-40, -40, -3), hi=(40, 40, 5), dtype=np.float32):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, (n, 3)).astype(dtype)


def lidar_like_cloud(n, seed=0, dtype=np.float32):
    """Dense near the sensor, sparse far away, so that top-K is a real choice and pillars exceed 64 points."""
    rng = np.random.default_rng(seed)
    r = np.exp(rng.uniform(np.log(1), np.log(50), n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), rng.normal(0, 1.5, n), rng.uniform(0, 255, n)]).astype(dtype)


# ---------------------------------------------------------------- differential: random and real clouds
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_matches_reference_on_lidar_like_clouds(dtype):
    tok, ref = check_against_reference(lidar_like_cloud(60_000, 1, dtype))
    assert len(ref.cells) == 512 and ref.counts.max() > 64 and ref.counts.min() < 64  # both regimes hit


def test_matches_reference_on_the_benchmark_cloud():
    check_against_reference(uniform_cloud(120_000, 2))


def test_matches_reference_with_few_nonempty_cells_and_both_pad_modes():
    pts = uniform_cloud(3000, 3, lo=(0, -16, -3), hi=(8, 0, 5))  # 8 x 16 = 128 cells of 1024
    for pad in ("empty_cells", "zeros"):
        tok, ref = check_against_reference(pts, pad=pad, seed=5)
        assert len(ref.cells) == 128


def test_matches_reference_with_other_grids_and_features():
    pts = lidar_like_cloud(20_000, 4)
    check_against_reference(pts, x_range=(-20.0, 20.0), y_range=(-10.0, 30.0), z_range=(-2.0, 2.0),
                            grid=(40, 25), num_pillars=300, points_per_pillar=16,
                            features=("x", "y", "z", "dx", "dy", "dz", "c3"))
    check_against_reference(pts, x_range=(-7.3, 11.1), y_range=(-3.3, 9.9), grid=(7, 13), num_pillars=50,
                            points_per_pillar=5)  # cell sizes that are not powers of two


def test_matches_reference_on_real_scans(shared):
    clouds = [mojito.read_lidar(shared / "data/kitti/000000.bin")[0]]
    clouds += [mojito.read_lidar(p)[0] for p in sorted((shared / "data/nuscenes").glob("*.pcd.bin"))]
    for pts in clouds:
        check_against_reference(pts[:, :3])
        # a nuScenes-style square around the sensor, with intensity
        check_against_reference(pts, x_range=(-32.0, 32.0), y_range=(-32.0, 32.0), z_range=(-5.0, 3.0),
                                grid=(64, 64), features=("dx", "dy", "z", "c3"))


def test_default_options_reproduce_the_authors_layout():
    """x in [0, 32), y in [-16, 16): 1 m cells, centres (ix + 0.5, -16 + iy + 0.5, 0), flat cell iy*32+ix."""
    pts = np.array([[0.0, -16.0, 0.0], [31.999, 15.999, 50.0], [10.2, 3.7, -2.9]], np.float32)
    tok = mojito.pillar_group(pts, seed=0, pad="zeros")
    assert tok.cells[:3].tolist() == [0, 19 * 32 + 10, 31 * 32 + 31]  # ascending cell order (< K non-empty)
    assert tok.centers[:3].tolist() == [[0.5, -15.5, 0.0], [10.5, 3.5, 0.0], [31.5, 15.5, 0.0]]
    np.testing.assert_allclose(tok.points[1, 0], [10.2 - 10.5, 3.7 - 3.5, -2.9], rtol=1e-6)
    assert tok.counts[:4].tolist() == [1, 1, 1, 0]


# ---------------------------------------------------------------- randomness
def test_seed_reproducible_and_none_fresh():
    pts = lidar_like_cloud(30_000, 6)
    a, b = mojito.pillar_group(pts, seed=7), mojito.pillar_group(pts, seed=7)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = mojito.pillar_group(pts, seed=8)
    assert not np.array_equal(a.points, c.points)
    assert not np.array_equal(mojito.pillar_group(pts).points, mojito.pillar_group(pts).points)


def test_sampling_is_uniform_without_replacement():
    """One pillar of 100 points, 64 drawn: each point is picked with probability 0.64."""
    pts = np.column_stack([np.full(100, 0.5), np.full(100, 0.5), np.arange(100.0)]).astype(np.float64)
    hits = np.zeros(100)
    trials = 400
    for s in range(trials):
        picked = mojito.pillar_group(pts, seed=s, num_pillars=1, features=("z",)).points[0, :, 0].astype(int)
        assert len(set(picked.tolist())) == 64
        hits[picked] += 1
    freq = hits / trials
    assert abs(freq.mean() - 0.64) < 1e-9
    assert np.all(np.abs(freq - 0.64) < 0.12)  # ~5 sigma for a binomial(400, 0.64)


def test_padding_cells_are_uniform_with_replacement():
    pts = np.array([[0.5, -15.5, 0.0]], np.float32)  # one non-empty cell of 4 -> 3 empty ones to draw from
    seen = np.concatenate([mojito.pillar_group(pts, grid=(2, 2), x_range=(0, 2), y_range=(-16, -14),
                                               num_pillars=4, seed=s).cells[1:] for s in range(300)])
    assert set(seen.tolist()) == {1, 2, 3}
    counts = np.bincount(seen, minlength=4)[1:]
    assert np.all(np.abs(counts / counts.sum() - 1 / 3) < 0.06)


# ---------------------------------------------------------------- properties (hypothesis)
EDGES = [0.0, 2.0, 4.0, 1.0, 3.0, -0.0, np.nextafter(4.0, 0.0), np.nextafter(0.0, -1.0), 1e30, -1e30,
         np.inf, -np.inf, np.nan, 1e-40]
coord = st.one_of(st.floats(-1.0, 5.0, width=32), st.sampled_from(EDGES))


@st.composite
def small_clouds(draw):
    n = draw(st.integers(0, 120))
    cols = draw(st.integers(3, 5))
    vals = draw(st.lists(coord, min_size=n * cols, max_size=n * cols))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    return np.array(vals, dtype=np.float64).reshape(n, cols).astype(dtype)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=small_clouds(), k=st.integers(1, 16), n=st.integers(1, 6), pad=st.sampled_from(["empty_cells", "zeros"]),
       seed=st.integers(0, 2**64 - 1))
def test_property_matches_reference(pts, k, n, pad, seed):
    """Empty clouds, one cell, exact edges, NaN/inf/huge rows, < K and > K non-empty cells, both dtypes."""
    check_against_reference(pts, x_range=(0.0, 4.0), y_range=(0.0, 4.0), z_range=(0.0, 4.0), grid=(4, 4),
                            num_pillars=k, points_per_pillar=n, pad=pad, seed=seed)


def test_all_points_in_one_cell_and_empty_cloud():
    one = np.tile([[3.3, 2.2, 1.0]], (500, 1)).astype(np.float32)
    tok, ref = check_against_reference(one)
    assert tok.mask.sum() == 1 and tok.counts[0] == 500
    tok, _ = check_against_reference(np.zeros((0, 3), np.float32))
    assert not tok.mask.any() and (tok.counts == 0).all()


def test_strided_and_fortran_inputs_equal_contiguous():
    base = lidar_like_cloud(20_000, 9, np.float64)
    wide = np.zeros((len(base) * 2, 7))
    wide[::2, 1:5] = base
    views = [wide[::2, 1:5], np.asfortranarray(base), base[::-1][::-1], base.astype(">f8")]
    want = mojito.pillar_group(base, seed=3, features=("dx", "dy", "z", "c3"))
    for v in views:
        got = mojito.pillar_group(v, seed=3, features=("dx", "dy", "z", "c3"))
        for x, y in zip(want, got):
            np.testing.assert_array_equal(x, y)
    rev = base[::-1]  # negative strides: a different cloud order, same pillars
    check_against_reference(rev)


def test_torch_in_torch_out():
    torch = pytest.importorskip("torch")
    pts = lidar_like_cloud(10_000, 10)
    t = mojito.pillar_group(torch.from_numpy(pts), seed=1)
    n = mojito.pillar_group(pts, seed=1)
    assert isinstance(t.points, torch.Tensor) and t.points.dtype == torch.float32
    assert t.mask.dtype == torch.bool and t.cells.dtype == torch.int32
    for x, y in zip(t.numpy(), n):
        np.testing.assert_array_equal(x, y)
    strided = torch.from_numpy(np.ascontiguousarray(pts.T)).T.double().requires_grad_(True)
    np.testing.assert_array_equal(mojito.pillar_group(strided, seed=1).points.numpy(),
                                  mojito.pillar_group(pts.astype(np.float64), seed=1).points)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad, exc, words", [
    (np.zeros((10, 2), np.float32), ValueError, "at least 3 columns"),
    (np.zeros(10, np.float32), ValueError, "shape"),
    (np.zeros((2, 10, 3), np.float32), ValueError, "shape"),
    (np.zeros((10, 3), np.int32), TypeError, "float32 or float64"),
    (np.zeros((10, 3), np.float16), TypeError, "float32 or float64"),
    (np.zeros((10, 3), np.complex64), TypeError, "float32 or float64"),
    ("points.pcd", TypeError, "array"),
    (None, TypeError, "array"),
])
def test_bad_points_raise(bad, exc, words):
    with pytest.raises(exc, match=words):
        mojito.pillar_group(bad)


@pytest.mark.parametrize("kwargs, exc, words", [
    (dict(x_range=(1.0, 1.0)), ValueError, "x_range"),
    (dict(y_range=(0.0, np.nan)), ValueError, "y_range"),
    (dict(z_range=5.0), TypeError, "z_range"),
    (dict(grid=(0, 32)), ValueError, "grid"),
    (dict(grid=(32.5, 32)), TypeError, "grid"),
    (dict(num_pillars=0), ValueError, "num_pillars"),
    (dict(num_pillars=2000), ValueError, "pad='zeros'"),
    (dict(points_per_pillar=-1), ValueError, "points_per_pillar"),
    (dict(features=("dx", "w")), ValueError, "unknown feature 'w'"),
    (dict(features=("c7",)), ValueError, "c7"),
    (dict(features="dx"), TypeError, "features"),
    (dict(features=()), TypeError, "features"),
    (dict(pad="edge"), ValueError, "pad mode"),
    (dict(seed=-1), ValueError, "seed"),
    (dict(seed=2**64), ValueError, "seed"),
    (dict(seed=1.5), TypeError, "seed"),
])
def test_bad_options_raise(kwargs, exc, words):
    with pytest.raises(exc, match=words):
        mojito.pillar_group(np.zeros((10, 4), np.float32), **kwargs)


def test_cuda_tensor_is_refused_or_skipped():
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        with pytest.raises(TypeError):
            mojito.pillar_group(torch.zeros(10, 3, dtype=torch.int64))
        return
    with pytest.raises(ValueError, match="CPU"):
        mojito.pillar_group(torch.zeros(10, 3, device="cuda"))


def test_zero_pad_allows_more_tokens_than_cells():
    tok = mojito.pillar_group(uniform_cloud(1000, 11), grid=(4, 4), num_pillars=20, pad="zeros", seed=0)
    assert tok.mask.sum() <= 16 and (tok.cells[~tok.mask] == -1).all()


@pytest.mark.parametrize("cols", [3, 4, 5])
def test_row_layouts_take_the_same_path_to_the_same_tokens(cols):
    """Rows of 3 and 4 floats are loaded as whole vectors and transposed; other strides element-wise."""
    pts = lidar_like_cloud(20_001, 12)[:, :min(cols, 4)]
    if cols == 5:
        pts = np.column_stack([pts, pts[:, 0]])
    pts = np.ascontiguousarray(pts)
    wide = np.zeros((len(pts), cols + 3), np.float32)
    wide[:, 1:cols + 1] = pts
    a = mojito.pillar_group(pts, seed=4, features=("dx", "dy", "z", "x", "y"))
    b = mojito.pillar_group(wide[:, 1:cols + 1], seed=4, features=("dx", "dy", "z", "x", "y"))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    ref = reference_pillar_group(pts, **DEFAULTS)
    np.testing.assert_array_equal(a.cells, ref.cells)
    np.testing.assert_array_equal(a.counts, ref.counts)
    for r in range(0, 512, 37):  # repeated pillars are exact: cyclic rows in cloud order
        if ref.counts[r] < 64:
            rows = ref.members[r][np.arange(64) % ref.counts[r]]
            np.testing.assert_array_equal(a.points[r, :, 3], pts[rows, 0])
            np.testing.assert_array_equal(a.points[r, :, 4], pts[rows, 1])


@settings(max_examples=100, deadline=None)
@given(vals=st.lists(coord, min_size=0, max_size=3 * 90), k=st.integers(1, 16), seed=st.integers(0, 2**32))
def test_property_vector_paths_agree_on_edges(vals, k, seed):
    """Rows of 3 (AVX2 blends), of 4 (AVX2 transpose) and of 7 (SSE2 element loads), float32, on edge values."""
    n = len(vals) // 3
    pts = np.array(vals[:3 * n], np.float64).reshape(n, 3).astype(np.float32)
    opts = dict(x_range=(0.0, 4.0), y_range=(0.0, 4.0), z_range=(0.0, 4.0), grid=(4, 4), num_pillars=k,
                points_per_pillar=3, features=("x", "y", "z", "dx", "dy"), seed=seed)
    four = np.column_stack([pts, np.zeros(n, np.float32)])
    seven = np.zeros((n, 7), np.float32)
    seven[:, 2:5] = pts
    a = mojito.pillar_group(pts, **opts)
    for other in (four, seven[:, 2:5]):
        for x, y in zip(a, mojito.pillar_group(other, **opts)):
            np.testing.assert_array_equal(x, y)
    ref = reference_pillar_group(pts, (0.0, 4.0), (0.0, 4.0), (0.0, 4.0), (4, 4), k)
    np.testing.assert_array_equal(a.cells[:len(ref.cells)], ref.cells)
    np.testing.assert_array_equal(a.counts[:len(ref.cells)], ref.counts)
