"""fps_knn_group (FPS + kd-tree KNN in C++) against brute-force numpy references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mojito
from test_lidar import lidar_like_cloud


def reference_fps(xyz: np.ndarray, count: int, first: int = 0) -> np.ndarray:
    """Plain farthest point sampling in float32 (ties: lowest index)."""
    xyz = xyz.astype(np.float32)
    mind = np.full(len(xyz), np.inf, np.float32)
    chosen = [first]
    for _ in range(count - 1):
        d = xyz - xyz[chosen[-1]]
        mind = np.minimum(mind, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        chosen.append(int(np.argmax(mind)))
    return np.array(chosen)


def check(points, G, S, seed=None):
    tok = mojito.fps_knn_group(points, num_groups=G, group_size=S, seed=seed)
    xyz = points[:, :3]
    valid = np.flatnonzero(np.isfinite(xyz).all(1))
    v = xyz[valid].astype(np.float32)
    g = min(G, len(valid))
    assert tok.points.shape == (G, S, 3) and tok.mask.sum() == g
    if seed is None and g:
        np.testing.assert_array_equal(tok.cells[:g], valid[reference_fps(v, g)])
    if len(np.unique(v, axis=0)) == len(v):
        assert len(set(tok.cells[:g].tolist())) == g  # distinct points give distinct centres
    k = min(S, len(valid))
    for j in range(g):
        c = tok.cells[j]
        np.testing.assert_array_equal(tok.centers[j], xyz[c].astype(np.float32))
        d = v - xyz[c].astype(np.float32)
        d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
        order = np.lexsort((np.arange(len(v)), d2))[:k]  # exact: nearest first, ties by row
        want = (xyz[valid[order[np.arange(S) % k]]] - xyz[c]).astype(np.float32)
        np.testing.assert_array_equal(tok.points[j], want)
        assert tok.counts[j] == k
    assert (tok.cells[g:] == -1).all() and (tok.points[g:] == 0).all()
    return tok


def test_matches_brute_force_on_a_lidar_like_cloud():
    check(lidar_like_cloud(6000, 1), 64, 32)


def test_float64_strided_nan_rows_and_seeded_start():
    pts = lidar_like_cloud(3000, 2, np.float64)
    pts[::7, 1] = np.nan
    wide = np.zeros((len(pts), 9))
    wide[:, 2:6] = pts
    tok = check(wide[:, 2:6], 40, 16)
    a = check(pts, 40, 16, seed=3)
    b = mojito.fps_knn_group(pts, num_groups=40, group_size=16, seed=3)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(tok.cells, a.cells)


def test_tiny_clouds_pad_and_repeat():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0]], np.float32)
    tok = check(pts, 5, 4)
    assert tok.counts[:3].tolist() == [3, 3, 3] and tok.mask.tolist() == [True] * 3 + [False] * 2
    empty = mojito.fps_knn_group(np.zeros((0, 3), np.float32), num_groups=4, group_size=2)
    assert not empty.mask.any()


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 200), G=st.integers(1, 20), S=st.integers(1, 20), seed=st.integers(0, 100),
       dup=st.booleans())
def test_property_matches_brute_force(n, G, S, seed, dup):
    rng = np.random.default_rng(seed)
    pts = rng.normal(0, 5, (n, 3)).astype(np.float32)
    if dup:  # many exact duplicates and equal distances: the tie rules matter
        pts = np.round(pts[rng.integers(0, max(1, n // 4), n)])
    check(pts, G, S)


def test_torch_and_bad_input():
    torch = pytest.importorskip("torch")
    pts = lidar_like_cloud(2000, 4)
    t = mojito.fps_knn_group(torch.from_numpy(pts), num_groups=8, group_size=8)
    np.testing.assert_array_equal(t.points.numpy(), mojito.fps_knn_group(pts, num_groups=8, group_size=8).points)
    with pytest.raises(ValueError, match="num_groups"):
        mojito.fps_knn_group(pts, num_groups=0)
    with pytest.raises(ValueError, match="at least 3 columns"):
        mojito.fps_knn_group(pts[:, :2])
