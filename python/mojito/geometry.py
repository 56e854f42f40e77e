"""Planar frames shared by every part of the package: angle wrapping and the global-to-ego transform.

Conventions are NAVSIM's and nuPlan's: a right-handed frame, x forward (east in a map), y left (north),
headings counter-clockwise from +x in radians; an ego frame has its origin at the rear axle.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def rot2(yaw: float) -> np.ndarray:
    """The 2 x 2 rotation by `yaw`."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def to_local(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Global (N, 2) points, or (N, 3) poses (x, y, heading), in the frame of `origin` = (x, y, heading).

    Poses get their heading relative to the origin's, wrapped to [-pi, pi)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must be (N, 2) or poses (N, 3), got shape {pts.shape}")
    c, s = np.cos(origin[2]), np.sin(origin[2])
    d = pts[:, :2] - origin[:2]
    xy = [c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]
    if pts.shape[1] == 3:
        xy.append(wrap_angle(pts[:, 2] - origin[2]))
    return np.stack(xy, axis=1)
