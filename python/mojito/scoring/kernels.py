"""The scorer's building blocks, one call each: planar geometry with shapely / GEOS semantics, NAVSIM's
two-stage controller simulation, its comfort checks and Savitzky-Golay filter. The scorer uses them inside
C++; these are the same functions for BEV targets, figures and tests that check them against references."""

from __future__ import annotations

import numpy as np

from mojito import _core
from mojito.scoring.scene import PolygonSet


def _f64(a, name: str, cols: int | None = None) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=np.float64)
    if cols is not None and (out.ndim != 2 or out.shape[1] != cols):
        raise ValueError(f"{name} must be an (N, {cols}) array, got shape {out.shape}")
    return out


def points_in_polygon(points, xy, ring_start) -> np.ndarray:
    """Where each (N, 2) point lies relative to one polygon (rings of `xy` split at `ring_start`, exterior
    first): 1 interior, 0 boundary, -1 exterior (GEOS's locate)."""
    return _core.points_in_polygon(_f64(points, "points", 2), _f64(xy, "xy", 2),
                                   np.ascontiguousarray(ring_start, dtype=np.int64))


def points_in_polygon_set(points, polygons: PolygonSet, index: int) -> np.ndarray:
    """`points_in_polygon` for polygon `index` of a `PolygonSet`."""
    r0, r1 = polygons.poly_ring_start[index], polygons.poly_ring_start[index + 1]
    v0, v1 = polygons.ring_start[r0], polygons.ring_start[r1]
    return points_in_polygon(points, polygons.xy[v0:v1], polygons.ring_start[r0:r1 + 1] - v0)


def polygons_intersect(a, b_xy, b_ring_start) -> bool:
    """Whether simple polygon `a` (N, 2) and polygon b (rings of `b_xy` split at `b_ring_start`) share a point."""
    return bool(_core.polygons_intersect(_f64(a, "a", 2), _f64(b_xy, "b_xy", 2),
                                         np.ascontiguousarray(b_ring_start, dtype=np.int64)))


def polyline_project(line, points) -> tuple[np.ndarray, np.ndarray]:
    """(arc length of the nearest point, distance) of each (N, 2) point on a polyline, as shapely's
    `line.project(p)` and `line.distance(p)`."""
    return _core.polyline_project(_f64(line, "line", 2), _f64(points, "points", 2))


def savgol_filter(x, window_length: int, polyorder: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """Savitzky-Golay filter with `scipy.signal.savgol_filter(mode="interp")` semantics."""
    return _core.savgol_filter(_f64(x, "x"), window_length, polyorder, deriv, delta)


def simulate(reference, initial) -> np.ndarray:
    """NAVSIM's LQR tracker + kinematic bicycle over a 10 Hz reference of states: the simulated states."""
    return _core.simulate(_f64(reference, "reference"), _f64(initial, "initial"))


def comfort_checks(states, version: int) -> list[bool]:
    """The six comfort checks [lon acc, lat acc, jerk, lon jerk, yaw acc, yaw rate] of states at 0.1 s."""
    return list(_core.comfort_checks(_f64(states, "states"), version))


def extended_comfort(now, previous, dt_s: float) -> float:
    """Two-frame extended comfort (1 or 0) of the simulated states of two frames `dt_s` apart."""
    return float(_core.extended_comfort(_f64(now, "now"), _f64(previous, "previous"), dt_s))
