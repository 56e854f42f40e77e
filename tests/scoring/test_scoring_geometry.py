"""Property tests of the scorer's kernels against independent references: geometry vs shapely (touching
counts as intersecting, point-in-polygon strict), polyline projection / distance vs shapely, and the
Savitzky–Golay filter vs scipy.signal.savgol_filter(mode="interp"), odd and even windows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

shapely = pytest.importorskip("shapely")
scipy_signal = pytest.importorskip("scipy.signal")
from shapely.geometry import LineString, Point, Polygon  # noqa: E402

from mojito import _core  # noqa: E402

SETTINGS = settings(max_examples=150, deadline=None)
# coordinates on a 0.25 m lattice make exact touches, shared edges and on-boundary points common
coord = st.integers(-40, 40).map(lambda i: i * 0.25)


@st.composite
def boxes(draw) -> np.ndarray:
    """An oriented rectangle (as the scorer's ego / agent boxes), sometimes axis-aligned on the lattice."""
    cx, cy = draw(coord), draw(coord)
    length, width = draw(st.integers(1, 24)) * 0.25, draw(st.integers(1, 12)) * 0.25
    h = draw(st.sampled_from([0.0, np.pi / 2])) if draw(st.booleans()) else draw(st.floats(-np.pi, np.pi))
    c, s = np.cos(h), np.sin(h)
    out = []
    for lo, la in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        out.append((cx + lo * length / 2 * c - la * width / 2 * s, cy + lo * length / 2 * s + la * width / 2 * c))
    return np.array(out)


@st.composite
def star_polygons(draw) -> np.ndarray:
    """A simple (possibly non-convex) polygon: vertices at sorted angles around a centre."""
    n = draw(st.integers(3, 9))
    angles = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi, exclude_max=True), min_size=n, max_size=n, unique=True))))
    radii = np.array(draw(st.lists(st.integers(1, 24), min_size=n, max_size=n))) * 0.25
    cx, cy = draw(coord), draw(coord)
    pts = np.stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)], axis=1)
    if not Polygon(pts).is_valid:
        pts = np.array([[cx - 1, cy - 1], [cx + 1, cy - 1], [cx, cy + 1]], dtype=float)
    return pts


@st.composite
def polygons_with_holes(draw) -> tuple[np.ndarray, list[np.ndarray]]:
    x0, y0 = draw(coord), draw(coord)
    w, h = draw(st.integers(8, 40)) * 0.25, draw(st.integers(8, 40)) * 0.25
    outer = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]])
    holes = []
    if draw(st.booleans()):
        hx, hy = x0 + w / 4, y0 + h / 4
        holes.append(np.array([[hx, hy], [hx + w / 2, hy], [hx + w / 2, hy + h / 2], [hx, hy + h / 2]]))
    return outer, holes


def _rings(outer: np.ndarray, holes: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    rings = [outer, *holes]
    xy = np.concatenate(rings)
    starts = np.cumsum([0] + [len(r) for r in rings]).astype(np.int64)
    return xy, starts


@SETTINGS
@given(boxes(), boxes())
def test_box_box_intersects_matches_shapely(a: np.ndarray, b: np.ndarray) -> None:
    want = Polygon(a).intersects(Polygon(b))
    assert _core.polygons_intersect(a, b, np.array([0, 4])) == want


@SETTINGS
@given(boxes(), star_polygons())
def test_box_polygon_intersects_matches_shapely(a: np.ndarray, b: np.ndarray) -> None:
    want = Polygon(a).intersects(Polygon(b))
    assert _core.polygons_intersect(a, b, np.array([0, len(b)])) == want


@SETTINGS
@given(boxes(), polygons_with_holes())
def test_box_holed_polygon_intersects_matches_shapely(a: np.ndarray, poly) -> None:
    outer, holes = poly
    xy, starts = _rings(outer, holes)
    assert _core.polygons_intersect(a, xy, starts) == Polygon(outer, holes).intersects(Polygon(a))


def test_touching_edges_and_corners_intersect() -> None:
    a = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert _core.polygons_intersect(a, a + [1, 0], np.array([0, 4]))  # shared edge
    assert _core.polygons_intersect(a, a + [1, 1], np.array([0, 4]))  # shared corner
    assert not _core.polygons_intersect(a, a + [1.0000001, 0], np.array([0, 4]))
    assert _core.polygons_intersect(a * 0.2 + 0.4, a * 3 - 1, np.array([0, 4]))  # containment


@SETTINGS
@given(polygons_with_holes(), st.lists(st.tuples(coord, coord), min_size=1, max_size=20))
def test_point_location_matches_shapely(poly, pts) -> None:
    outer, holes = poly
    shape = Polygon(outer, holes)
    xy, starts = _rings(outer, holes)
    loc = _core.points_in_polygon(np.array(pts, float), xy, starts)
    for (x, y), got in zip(pts, loc):
        p = Point(x, y)
        want = 1 if shape.contains(p) else (0 if shape.touches(p) else -1)
        assert got == want, (x, y)


@SETTINGS
@given(star_polygons(), st.lists(st.tuples(coord, coord), min_size=1, max_size=20))
def test_point_location_nonconvex_matches_shapely(pts_poly, pts) -> None:
    shape = Polygon(pts_poly)
    loc = _core.points_in_polygon(np.array(pts, float), pts_poly, np.array([0, len(pts_poly)]))
    for (x, y), got in zip(pts, loc):
        p = Point(x, y)
        want = 1 if shape.contains(p) else (0 if shape.touches(p) else -1)
        assert got == want, (x, y)


@SETTINGS
@given(
    st.lists(st.tuples(coord, coord), min_size=2, max_size=12),
    st.lists(st.tuples(st.floats(-15, 15), st.floats(-15, 15)), min_size=1, max_size=10),
    st.booleans(),
)
def test_polyline_project_and_distance_match_shapely(line, pts, duplicate) -> None:
    line = np.array(line, float)
    if duplicate:  # duplicated vertices at lane joins, as real centerlines have
        line = np.repeat(line, 2, axis=0)
    if LineString(line).length == 0:
        return
    proj, dist = _core.polyline_project(line, np.array(pts, float))
    ls = LineString(line)
    for (x, y), p, d in zip(pts, proj, dist):
        assert d == pytest.approx(ls.distance(Point(x, y)), abs=1e-9)
        assert p == pytest.approx(ls.project(Point(x, y)), abs=1e-9)


@settings(max_examples=120, deadline=None)
@given(
    st.integers(8, 60),
    st.integers(2, 15),
    st.integers(0, 3),
    st.integers(0, 2),
    st.floats(0.05, 2.0),
    st.integers(0, 2**31 - 1),
)
def test_savgol_matches_scipy(n: int, window: int, poly: int, deriv: int, delta: float, seed: int) -> None:
    window = min(window, n)
    if poly >= window:
        return
    x = np.random.default_rng(seed).normal(size=n).cumsum()
    want = scipy_signal.savgol_filter(x, window, poly, deriv=deriv, delta=delta, mode="interp")
    got = _core.savgol_filter(x, window, poly, deriv, delta)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * (1 + np.abs(want).max()))


@pytest.mark.parametrize("window", [5, 8, 15, 41])
def test_savgol_known_windows(window: int) -> None:
    x = np.sin(np.arange(41) * 0.3) + np.arange(41) * 0.05
    for poly, deriv in ((2, 0), (2, 1), (3, 2)):
        if poly >= window:
            continue
        want = scipy_signal.savgol_filter(x, window, poly, deriv=deriv, delta=0.1, mode="interp")
        np.testing.assert_allclose(_core.savgol_filter(x, window, poly, deriv, 0.1), want, rtol=1e-10, atol=1e-10)


def test_savgol_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError):
        _core.savgol_filter(np.zeros(5), 8, 2)
    with pytest.raises(ValueError):
        _core.savgol_filter(np.zeros(10), 3, 3)
