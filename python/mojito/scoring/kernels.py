"""The scorer's geometry, one call each, with shapely / GEOS semantics: where points lie relative to a polygon,
and their projection on a polyline. The scorer uses the same C++ functions; BEV targets and figures use these."""

from __future__ import annotations

import numpy as np

from mojito import _core
from mojito.scoring.scene import PolygonSet


def _points(a, name: str) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 2:
        raise ValueError(f"{name} must be an (N, 2) array, got shape {out.shape}")
    return out


def points_in_polygon(points, xy, ring_start) -> np.ndarray:
    """Where each (N, 2) point lies relative to one polygon (rings of `xy` split at `ring_start`, exterior
    first): 1 interior, 0 boundary, -1 exterior (GEOS's locate)."""
    return _core.points_in_polygon(_points(points, "points"), _points(xy, "xy"),
                                   np.ascontiguousarray(ring_start, dtype=np.int64))


def points_in_polygon_set(points, polygons: PolygonSet, index: int) -> np.ndarray:
    """`points_in_polygon` for polygon `index` of a `PolygonSet`."""
    r0, r1 = polygons.poly_ring_start[index], polygons.poly_ring_start[index + 1]
    v0, v1 = polygons.ring_start[r0], polygons.ring_start[r1]
    return points_in_polygon(points, polygons.xy[v0:v1], polygons.ring_start[r0:r1 + 1] - v0)


def polyline_project(line, points) -> tuple[np.ndarray, np.ndarray]:
    """(arc length of the nearest point, distance) of each (N, 2) point on a polyline, as shapely's
    `line.project(p)` and `line.distance(p)`."""
    return _core.polyline_project(_points(line, "line"), _points(points, "points"))
