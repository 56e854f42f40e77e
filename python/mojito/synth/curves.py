"""Small planar geometry for the synthetic world: arc-length paths, curves with continuous curvature, hulls.

Everything is numpy on (N, 2) float64 arrays in a right-handed frame (x forward/east, y left/north,
heading counter-clockwise from +x).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mojito.geometry import wrap_angle


@dataclass
class Curve:
    """A polyline resampled at a fixed spacing, with arc length, heading and curvature per vertex."""

    xy: np.ndarray  # (N, 2)
    s: np.ndarray  # (N,) arc length from the first vertex
    heading: np.ndarray  # (N,) tangent direction, unwrapped
    curvature: np.ndarray  # (N,) signed, 1/m (positive = turning left)

    @classmethod
    def from_points(cls, xy: np.ndarray, spacing: float = 0.5) -> "Curve":
        xy = np.asarray(xy, dtype=np.float64)
        keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9]
        xy = xy[keep]
        seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        n = max(2, int(np.ceil(s[-1] / spacing)) + 1)
        s_new = np.linspace(0.0, s[-1], n)
        xy = np.stack([np.interp(s_new, s, xy[:, 0]), np.interp(s_new, s, xy[:, 1])], axis=1)
        d = np.gradient(xy, s_new, axis=0)
        heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        curvature = np.gradient(heading, s_new)
        return cls(xy, s_new, heading, curvature)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def pose_at(self, s: np.ndarray | float) -> np.ndarray:
        """(..., 3) poses (x, y, heading) at arc length(s) s, extrapolated linearly past both ends."""
        s = np.asarray(s, dtype=np.float64)
        sc = np.clip(s, 0.0, self.length)
        x = np.interp(sc, self.s, self.xy[:, 0])
        y = np.interp(sc, self.s, self.xy[:, 1])
        h = np.interp(sc, self.s, self.heading)
        extra = s - sc  # straight extrapolation beyond the ends
        return np.stack([x + extra * np.cos(h), y + extra * np.sin(h), h], axis=-1)

    def project(self, pts: np.ndarray, s_lo: float = -np.inf, s_hi: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (left positive) of each point's nearest vertex in [s_lo, s_hi]."""
        pts = np.atleast_2d(np.asarray(pts, dtype=np.float64))
        lo, hi = np.searchsorted(self.s, [s_lo, s_hi])
        lo, hi = max(0, lo - 1), min(len(self.s), hi + 1)
        xy, hd = self.xy[lo:hi], self.heading[lo:hi]
        d2 = ((pts[:, None, :] - xy[None]) ** 2).sum(-1)
        k = d2.argmin(axis=1)
        rel = pts - xy[k]
        c, sn = np.cos(hd[k]), np.sin(hd[k])
        lon = rel[:, 0] * c + rel[:, 1] * sn
        lat = -rel[:, 0] * sn + rel[:, 1] * c
        return self.s[lo:hi][k] + lon, lat

    def offset(self, d: float) -> np.ndarray:
        """The polyline shifted by d metres to the left (negative: right)."""
        n = np.stack([-np.sin(self.heading), np.cos(self.heading)], axis=1)
        return self.xy + d * n


def integrate_curvature(
    kappa: np.ndarray, ds: float, start: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """Points of the curve with curvature kappa[i] on each step of length ds (clothoids where kappa ramps)."""
    heading = start[2] + np.r_[0.0, np.cumsum(kappa * ds)]
    mid = 0.5 * (heading[1:] + heading[:-1])
    x = start[0] + np.r_[0.0, np.cumsum(np.cos(mid) * ds)]
    y = start[1] + np.r_[0.0, np.cumsum(np.sin(mid) * ds)]
    return np.stack([x, y], axis=1)


def curvy_profile(rng: np.random.Generator, length: float, ds: float, curvy: float,
                  radius: tuple[float, float] = (70.0, 250.0), transition: tuple[float, float] = (15.0, 30.0),
                  max_turn: float = np.inf) -> np.ndarray:
    """A curvature profile: straights and arcs (radius in `radius` m, each turning at most `max_turn` rad) joined
    by linear ramps of `transition` m (clothoids)."""
    n = int(length / ds)
    kappa = np.zeros(n)
    i = int(rng.uniform(10, 40) / ds)
    while i < n:
        if rng.random() < curvy:
            sign = rng.choice([-1, 1])
            r = rng.uniform(*radius)
            k = sign / r
            ramp_m, hold_m = rng.uniform(*transition), rng.uniform(15, 60)
            hold_m = min(hold_m, max(0.0, max_turn * r - ramp_m))  # an arc with its two ramps turns hold/r + ramp/r
            ramp, hold = int(ramp_m / ds), int(hold_m / ds)
            prof = np.r_[np.linspace(0, k, ramp), np.full(hold, k), np.linspace(k, 0, ramp)]
            m = min(len(prof), n - i)
            kappa[i : i + m] = prof[:m]
            i += m
        i += int(rng.uniform(20, 60) / ds)
    return kappa


def quintic_connector(p0: np.ndarray, h0: float, p1: np.ndarray, h1: float, n: int = 80) -> np.ndarray:
    """A quintic Hermite curve from pose (p0, h0) to (p1, h1) with zero end curvature (no yaw-rate jumps)."""
    chord = float(np.linalg.norm(p1 - p0))
    turn = abs(float(wrap_angle(h1 - h0)))
    mag = chord * (1.0 + 0.25 * turn)  # longer tangents for sharper turns keep the curve round
    t0 = mag * np.array([np.cos(h0), np.sin(h0)])
    t1 = mag * np.array([np.cos(h1), np.sin(h1)])
    t = np.linspace(0.0, 1.0, n)[:, None]
    h00 = 1 - 10 * t**3 + 15 * t**4 - 6 * t**5
    h10 = t - 6 * t**3 + 8 * t**4 - 3 * t**5
    h01 = 10 * t**3 - 15 * t**4 + 6 * t**5
    h11 = -4 * t**3 + 7 * t**4 - 3 * t**5
    return h00 * p0 + h10 * t0 + h01 * p1 + h11 * t1


def strip_polygon(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The polygon between two polylines of the same direction (left edge forward, right edge back)."""
    return np.concatenate([left, right[::-1]], axis=0)


def convex_hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain)."""
    pts = np.unique(np.round(np.asarray(pts, dtype=np.float64), 9), axis=0)
    if len(pts) < 3:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    def half(points: np.ndarray) -> list:
        out: list = []
        for p in points:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])
