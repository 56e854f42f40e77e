"""The traffic simulation: every vehicle (the ego included) follows its path with IDM (Treiber et al. 2000)
against whatever stands in its corridor (vehicles, pedestrians, static objects, a red light's stop line), with
a curvature speed limit and a jerk limit, at 10 Hz.

Events are triggered by the ego's distance (a pedestrian steps onto the crossing, the light turns red), so they
are always visible early enough to stop: the expert is a good driver by construction, and a driver that ignores
the sensors (constant velocity) is not. In world v2 each vehicle has its own driver (`Driver`), vehicles ahead
may halt for reasons of their own, and the ego yields at crossings and passes a blocked lane when the lane
beside it has a gap (`Detour`), or waits.
"""

from __future__ import annotations

import numpy as np

from mojito.synth.curves import Curve
from mojito.synth.traffic import DT, EGO_BACK, EGO_LENGTH, EGO_REAR_TO_CENTER, EGO_WIDTH, Follower, Traffic

DETOUR_WAIT = 17.0  # m: waiting for a gap, the ego stands this much farther back, room to pull out around the block


def simulate(traffic: Traffic, steps: int, lat_accel: float) -> tuple[Curve, np.ndarray, np.ndarray, np.ndarray]:
    """Runs the traffic for `steps` steps, writing the tracks' poses and velocities and the light's state in
    place; returns the ego's path (its route, or the route with a detour around a blocked lane) and its (T,)
    arc length on that path, speed and acceleration. `lat_accel` (m/s²) sets the curvature speed limit."""
    tracks, followers, signal = traffic.tracks, traffic.followers, traffic.signal
    ego_s, ego_v, ego_a = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    for f in followers:
        f.v_limit = speed_limit_profile(f.path, f.v_max, lat_accel * f.driver.curve)
    ego = followers[0]
    for t in range(steps):
        # 1. events triggered by the ego's distance
        signal.update(t, ego)
        for wk in traffic.walkers:
            wk.step(t, ego.s + ego.front, tracks[wk.track])
        for i in traffic.statics:
            tracks[i].pose[t] = tracks[i].pose[0]
        # 2. every object's box, then each follower's leader and IDM acceleration
        fposes = [f.path.pose_at(f.s) for f in followers]
        objs = _object_boxes(traffic, fposes, t)
        owner = objs[:, 7].astype(int)
        if ego.detour is not None and not ego.detour.committed:
            _try_detour(traffic, objs[owner > 0], lat_accel)
        crossing = _yield_point(traffic, t) if ego.driver.yields else None
        for k, f in enumerate(followers):
            f.a = _acceleration(f, objs[owner != k], bool(signal.red[t]), t, crossing if k == 0 else None)
        # 3. record, then integrate
        for f, p in zip(followers, fposes):
            if f.track is None:
                ego_s[t], ego_v[t], ego_a[t] = f.s, f.v, f.a
            else:
                tracks[f.track].pose[t] = p
                tracks[f.track].velocity[t] = f.v * np.array([np.cos(p[2]), np.sin(p[2])])
            f.advance()
    return ego.path, ego_s, ego_v, ego_a


def _yield_point(traffic: Traffic, t: int) -> float | None:
    """Arc length on the ego's path of a crossing that a pedestrian is walking on, until it has walked past the
    far side of the ego's lane (None: no one crossing)."""
    ego, tracks = traffic.followers[0], traffic.tracks
    for wk in traffic.walkers:
        if wk.trigger is None or wk.start is None or t < wk.start or wk.s >= wk.path.length:
            continue
        s_w, lat = ego.path.project(tracks[wk.track].pose[t, :2])
        _, lat_end = ego.path.project(wk.path.xy[-1])
        if np.sign(lat[0]) != np.sign(lat_end[0]) or abs(lat[0]) < ego.half_width + 1.5:
            return float(s_w[0])
    return None


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """The quintic 0 -> 1 ramp on [0, 1] (zero slope and curvature at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2)


def _try_detour(traffic: Traffic, vehicles: np.ndarray, lat_accel: float) -> None:
    """The ego's gap acceptance before its blocked lane: when the lane change fits before the block (its length
    set by speed and the driver's curve comfort) and the lane beside is free from a safe gap behind to the block,
    the ego's path becomes the route shifted into that lane past the block and back. `vehicles`: the other
    followers' `_object_boxes` rows."""
    ego, signal = traffic.followers[0], traffic.signal
    det, drv = ego.detour, ego.driver
    lat_limit = lat_accel * drv.curve
    length = max(15.0, ego.v * np.sqrt(5.77 * det.width / (0.9 * lat_limit)))  # peak lateral accel 0.9 x limit
    start = ego.s + 0.5
    back = det.hi + EGO_BACK + 3.0  # the return starts with the rear bumper 3 m past the block
    if start + length + ego.front + 2.0 > det.lo or back + 15.0 > det.latest:
        return
    if len(vehicles):
        s_obj, lat = ego.path.project(vehicles[:, :2], ego.s - 80.0, det.hi + 20.0)
        speed = np.hypot(vehicles[:, 5], vehicles[:, 6])
        rel = s_obj - ego.s
        beside = np.abs(lat - det.side * det.width) < det.width / 2 + 0.6
        behind = -(8.0 + 3.0 * drv.headway * np.maximum(speed - ego.v, 0.0))
        if np.any(beside & (rel > behind) & (rel < det.lo - ego.s + 5.0)):
            return
    path = ego.path
    ret = min(length, det.latest - back)
    d = det.side * det.width * (_smoothstep((path.s - start) / length) - _smoothstep((path.s - back) / ret))
    stop_xy = [path.pose_at(x)[:2] for x in ego.stops]
    ego.path = Curve.from_points(path.xy + d[:, None] * np.stack([-np.sin(path.heading), np.cos(path.heading)], 1))
    ego.v_limit = speed_limit_profile(ego.path, ego.v_max, lat_limit)
    ego.stops = [float(ego.path.project(xy)[0][0]) for xy in stop_xy]
    signal.stop_s = ego.stops[0]
    det.committed = True


def speed_limit_profile(path: Curve, v_max: float, lat_accel: float, decel: float = 1.0) -> np.ndarray:
    """Speed allowed at each vertex: curvature limit, propagated backwards at a comfortable deceleration."""
    v = np.minimum(v_max, np.sqrt(lat_accel / np.maximum(np.abs(path.curvature), 1e-6)))
    ds = np.diff(path.s)
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * decel * ds[i]))
    return v


def idm(
    v: float, v0: float, gap: float, dv: float, a_max: float = 1.5, b: float = 2.0, s0: float = 2.5, hw: float = 1.5
) -> float:
    """The Intelligent Driver Model's acceleration at speed v toward desired speed v0, `gap` metres behind a
    leader dv slower (no leader: gap inf)."""
    v0 = max(v0, 0.1)
    free = 1.0 - (v / v0) ** 4
    if not np.isfinite(gap):
        return a_max * free
    s_star = s0 + max(0.0, v * hw + v * dv / (2 * np.sqrt(a_max * b)))
    return a_max * (free - (s_star / max(gap, 0.1)) ** 2)


def _object_boxes(traffic: Traffic, fposes: list[np.ndarray], t: int) -> np.ndarray:
    """(N, 8) every object's box at step t: x, y, yaw, length, width, vx, vy, owning follower (-1: none). The
    followers' are at `fposes` (the ego's box centre is ahead of its rear axle)."""
    rows = []
    for k, (f, (x, y, yaw)) in enumerate(zip(traffic.followers, fposes)):
        size = (EGO_LENGTH, EGO_WIDTH) if f.track is None else traffic.tracks[f.track].size[:2]
        if f.track is None:
            x, y = x + EGO_REAR_TO_CENTER * np.cos(yaw), y + EGO_REAR_TO_CENTER * np.sin(yaw)
        rows.append((x, y, yaw, *size, f.v * np.cos(yaw), f.v * np.sin(yaw), k))
    for i in [wk.track for wk in traffic.walkers] + traffic.statics:
        tr = traffic.tracks[i]
        rows.append((*tr.pose[t], *tr.size[:2], *tr.velocity[t], -1))
    return np.array(rows)


def _acceleration(f: Follower, objs: np.ndarray, red: bool, t: int, crossing: float | None = None) -> float:
    """Follower f's next acceleration at step t: IDM (its driver's) behind the nearest of the other objects `objs`
    (`_object_boxes` rows) in its corridor, or behind the stop line while the light is red, or before a
    `crossing` (arc length) it yields at, or braking to a halt of its own; then limited in jerk."""
    s_obj, lat = f.path.project(objs[:, :2], f.s - 5.0, f.s + 90.0)
    hd = np.interp(np.clip(s_obj, 0, f.path.length), f.path.s, f.path.heading)
    rel = objs[:, 2] - hd
    length, width = objs[:, 3], objs[:, 4]
    lat_ext = 0.5 * (length * np.abs(np.sin(rel)) + width * np.abs(np.cos(rel)))
    lon_ext = 0.5 * (length * np.abs(np.cos(rel)) + width * np.abs(np.sin(rel)))
    ref_to_center = EGO_REAR_TO_CENTER if f.track is None else 0.0
    ahead = s_obj - (f.s + ref_to_center) > 0.0
    inside = (np.abs(lat) < f.half_width + lat_ext + 0.35) & ahead & (s_obj < f.path.length + 5)
    gap, dv = np.inf, 0.0
    if inside.any():
        gaps = s_obj[inside] - lon_ext[inside] - (f.s + f.front)
        j = int(np.argmin(gaps))
        along = objs[inside, 5:7][j] @ np.array([np.cos(hd[inside][j]), np.sin(hd[inside][j])])
        gap, dv = float(gaps[j]), f.v - max(along, 0.0)
    for stop_s in f.stops:
        if red and f.s + f.front < stop_s + 0.5:
            g = stop_s - 1.5 - (f.s + f.front)
            if g < gap:
                gap, dv = g, f.v
    if crossing is not None and f.s + f.front < crossing - 1.0:
        g = crossing - 2.5 - (f.s + f.front)
        if g < gap:
            gap, dv = g, f.v
    if f.detour is not None and not f.detour.committed and f.s + f.front < f.detour.lo:
        g = f.detour.lo - DETOUR_WAIT - (f.s + f.front)  # waiting for a gap: stand back from the block
        if g < gap:
            gap, dv = max(g, 0.1), f.v
    v0 = float(np.interp(f.s, f.path.s, f.v_limit))
    drv = f.driver
    a = float(np.clip(idm(f.v, v0, gap, dv, drv.a_max, drv.b, drv.s0, drv.headway), -6.0, 2.0))
    halt = f.halt
    if halt is not None and t >= halt.at:
        if halt.stopped is None and f.v <= 0.0:
            halt.stopped = t
        if halt.stopped is None:
            a = min(a, -halt.decel)
        elif t < halt.stopped + halt.hold:
            a = min(a, 0.0)
        else:
            f.halt = None  # drives on
    jerk = 2.0 if a > -3.0 else 6.0  # comfortable jerk unless braking hard is needed
    a = float(np.clip(a, f.a - jerk * DT, f.a + jerk * DT))
    return 0.0 if f.v <= 0.0 and a < 0.0 else a
