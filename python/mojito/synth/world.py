"""A procedural driving world: a junction map, traffic, pedestrians, traffic lights and an expert ego.

One log is one approach road (straight and curved, 1-3 lanes each way) into a 3- or 4-arm junction with a
traffic light, and the exits beyond it. Vehicles (the ego included) follow lane paths with IDM
(Treiber et al. 2000) against whatever stands in their corridor (vehicles, pedestrians, static objects, a red
light's stop line), with a curvature speed limit and a jerk limit, simulated at 10 Hz. Events are triggered by
the ego's distance (a pedestrian steps onto the crossing, the light turns red) so they are always visible early
enough to stop comfortably: the expert is a good driver by construction, and a driver that ignores the
sensors (constant velocity) is not.

Frames: global map frame; the ego pose is its rear axle (NAVSIM), other agents' poses are box centres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mojito.geometry import rot2, wrap_angle
from mojito.synth.curves import Curve, convex_hull, curvy_profile, integrate_curvature, quintic_connector, strip_polygon

DT = 0.1  # simulation step (s), NAVSIM's 10 Hz
FRAME_STEPS = 5  # simulation steps per 2 Hz log frame

# Ego vehicle: nuPlan's Chrysler Pacifica (docs/navsim_scoring.md §3.1).
EGO_LENGTH, EGO_WIDTH, EGO_HEIGHT = 5.176, 2.297, 1.777
EGO_REAR_TO_CENTER = 1.461
EGO_FRONT = EGO_REAR_TO_CENTER + EGO_LENGTH / 2  # rear axle to front bumper
EGO_BACK = EGO_LENGTH / 2 - EGO_REAR_TO_CENTER  # rear axle to rear bumper


@dataclass
class WorldConfig:
    """Knobs of the procedural world."""

    num_frames: int = 24  # 2 Hz frames per log (12 s): 11 scenes of 4 + 10 frames each
    lane_width: tuple[float, float] = (3.4, 3.8)
    speed_limit: tuple[float, float] = (9.0, 14.0)  # m/s
    curvy: float = 0.7  # probability of an arc after each straight on the approach road
    lat_accel: float = 1.8  # m/s², the curvature speed limit
    p_lead: float = 0.55  # a vehicle ahead of the ego in its lane
    p_stalled: float = 0.2  # a stopped vehicle blocking the ego's lane
    p_crossing: float = 0.35  # a pedestrian crossing the approach road ahead of the ego
    p_three_way: float = 0.3


@dataclass
class Lane:
    id: int
    path: Curve  # centreline in driving direction
    width: float
    roadblock: int
    connector: bool
    speed_limit: float

    def polygon(self) -> np.ndarray:
        return strip_polygon(self.path.offset(self.width / 2), self.path.offset(-self.width / 2))


@dataclass
class Track:
    """An object over the simulation steps: box centre pose, global velocity, fixed size."""

    token: str
    kind: str  # gt_names vocabulary: vehicle, pedestrian, bicycle, traffic_cone, barrier, czone_sign, generic_object
    size: np.ndarray  # (3,) length, width, height
    pose: np.ndarray  # (T, 3) x, y, heading
    velocity: np.ndarray  # (T, 2) global vx, vy
    color: tuple[int, int, int] = (128, 128, 128)


@dataclass
class Light:
    """A traffic signal governing some lane connectors; `red[t]` per simulation step."""

    connector_ids: list[int]
    red: np.ndarray  # (T,) bool
    head_xy: np.ndarray  # where the signal head stands (for rendering)
    head_yaw: float


@dataclass
class World:
    """One synthetic log: its map, its traffic over T steps, and the expert ego."""

    name: str
    seed: int
    lanes: dict[int, Lane]
    roadblocks: dict[int, list[int]]  # roadblock / roadblock-connector id -> lane ids
    map_objects: list[tuple[int, str, np.ndarray]]  # (id, layer, polygon) of the drivable map
    markings: list[tuple[np.ndarray, str, float, bool]]  # (polyline, colour name, width m, dashed)
    sidewalks: list[np.ndarray]  # polygons (not drivable)
    crosswalks: list[np.ndarray]  # polygons painted on the road
    tracks: list[Track]
    scenery: list[tuple[np.ndarray, np.ndarray, tuple[int, int, int]]]  # (centre xyz+yaw (4,), lwh, colour)
    lights: list[Light]
    route_roadblocks: list[int]
    ego_path: Curve  # rear-axle route path
    ego_s: np.ndarray  # (T,) arc length of the rear axle on ego_path
    ego_v: np.ndarray  # (T,) speed
    ego_a: np.ndarray  # (T,) longitudinal acceleration
    speed_limit: float
    info: dict = field(default_factory=dict)

    @property
    def num_steps(self) -> int:
        return len(self.ego_s)

    def ego_pose(self) -> np.ndarray:
        """(T, 3) rear-axle poses, heading wrapped."""
        p = self.ego_path.pose_at(self.ego_s)
        p[:, 2] = wrap_angle(p[:, 2])
        return p

    def ego_dynamics(self) -> np.ndarray:
        """(T, 4) body-frame vx, vy, ax, ay (lateral acceleration from path curvature)."""
        kappa = np.interp(self.ego_s, self.ego_path.s, self.ego_path.curvature)
        zeros = np.zeros_like(self.ego_v)
        return np.stack([self.ego_v, zeros, self.ego_a, self.ego_v**2 * kappa], axis=1)

    def light_red(self, connector_id: int, step: int) -> bool:
        return any(connector_id in lt.connector_ids and bool(lt.red[step]) for lt in self.lights)


# ---------------------------------------------------------------------------------------------------------
# Map


class _Ids:
    def __init__(self, base: int) -> None:
        self.next = base

    def __call__(self) -> int:
        self.next += 1
        return self.next


@dataclass
class _Arm:
    ref: Curve  # reference (divider) line, from the junction mouth outward
    in_lanes: list[int]  # lanes driving toward the junction, innermost first
    out_lanes: list[int]  # lanes driving away from it, innermost first
    in_block: int | None
    out_block: int | None
    half_width_in: float  # in-lanes (+ shoulder) width, on the left of the outward reference
    half_width_out: float


def _build_arm(
    ref: Curve, n_in: int, n_out: int, w: float, limit: float, ids: _Ids, world: dict, shoulder: float
) -> _Arm:
    """Lanes, roadblocks, markings and sidewalks of one arm (outward reference; right-hand traffic)."""
    arm = _Arm(ref, [], [], None, None, n_in * w + shoulder, n_out * w + 1.0)
    for direction, n, sign in (("in", n_in, +1.0), ("out", n_out, -1.0)):
        if n == 0:
            continue
        block = ids()
        lane_ids = []
        for i in range(n):
            pts = ref.offset(sign * (i + 0.5) * w)
            if direction == "in":
                pts = pts[::-1]
            lane = Lane(ids(), Curve.from_points(pts), w, block, False, limit)
            world["lanes"][lane.id] = lane
            world["map"].append((lane.id, "LANE", lane.polygon()))
            lane_ids.append(lane.id)
            if i > 0:  # dashed white between lanes of one direction
                world["markings"].append((ref.offset(sign * i * w), "white", 0.15, True))
        edge = sign * (n * w + (shoulder if direction == "in" else 1.0))
        inner = -sign * 1.0 if (n_in == 0 or n_out == 0) else 0.0  # one-way road: a margin on both sides
        world["map"].append((block, "ROADBLOCK", strip_polygon(ref.offset(edge), ref.offset(inner))))
        world["markings"].append((ref.offset(sign * n * w), "white", 0.15, False))
        walk = strip_polygon(ref.offset(edge + sign * 3.0), ref.offset(edge))
        world["sidewalks"].append(walk)
        world["roadblocks"][block] = lane_ids
        if direction == "in":
            arm.in_lanes, arm.in_block = lane_ids, block
        else:
            arm.out_lanes, arm.out_block = lane_ids, block
    if n_in and n_out:
        world["markings"].append((ref.offset(0.12), "yellow", 0.12, False))
        world["markings"].append((ref.offset(-0.12), "yellow", 0.12, False))
    elif n_in or n_out:
        world["markings"].append((ref.xy, "white", 0.15, False))
    return arm


def _connect(world: dict, ids: _Ids, block: int, a: Lane, b: Lane, limit: float) -> int:
    pts = quintic_connector(a.path.xy[-1], a.path.heading[-1], b.path.xy[0], b.path.heading[0])
    lane = Lane(ids(), Curve.from_points(pts), a.width, block, True, limit)
    world["lanes"][lane.id] = lane
    world["map"].append((lane.id, "LANE_CONNECTOR", lane.polygon()))
    world["roadblocks"].setdefault(block, []).append(lane.id)
    return lane.id


# ---------------------------------------------------------------------------------------------------------
# Traffic simulation


@dataclass
class _Follower:
    """A vehicle on a path: arc length of its reference point, speed, acceleration."""

    path: Curve
    s: float
    v: float
    v_max: float
    front: float  # reference point to front bumper
    half_width: float
    stop_at: list[tuple[float, int]]  # (arc length of a stop line, light index)
    track: int | None  # index in the track list (None: the ego)
    a: float = 0.0
    v_limit: np.ndarray | None = None  # curvature speed limit per path vertex


def _speed_limit_profile(path: Curve, v_max: float, lat_accel: float, decel: float = 1.0) -> np.ndarray:
    """Speed allowed at each vertex: curvature limit, propagated backwards at a comfortable deceleration."""
    v = np.minimum(v_max, np.sqrt(lat_accel / np.maximum(np.abs(path.curvature), 1e-6)))
    ds = np.diff(path.s)
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * decel * ds[i]))
    return v


def _idm(
    v: float, v0: float, gap: float, dv: float, a_max: float = 1.5, b: float = 2.0, s0: float = 2.5, hw: float = 1.5
) -> float:
    v0 = max(v0, 0.1)
    free = 1.0 - (v / v0) ** 4
    if not np.isfinite(gap):
        return a_max * free
    s_star = s0 + max(0.0, v * hw + v * dv / (2 * np.sqrt(a_max * b)))
    return a_max * (free - (s_star / max(gap, 0.1)) ** 2)


def _simulate(
    world: dict,
    followers: list[_Follower],
    walkers: list[dict],
    statics: list[int],
    steps: int,
    lights: list[dict],
    ego_index: int,
) -> None:
    """Runs every follower and walker for `steps` steps, writing tracks in place and the ego in world['ego']."""
    tracks: list[Track] = world["tracks"]
    ego_s, ego_v, ego_a = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    for f in followers:
        f.v_limit = _speed_limit_profile(f.path, f.v_max, world["cfg"].lat_accel)
    for t in range(steps):
        ego = followers[ego_index]
        # 1. events triggered by the ego's distance
        for lt in lights:
            if lt["mode"] == "turns_red" and lt["onset"] is None:
                d = lt["stop_s"] - (ego.s + ego.front)
                if d < max(45.0, ego.v**2 / 3.0 + 12.0):
                    lt["onset"] = t
            red = (lt["mode"] == "red_then_green" and t < lt["green_at"]) or (
                lt["mode"] == "turns_red"
                and lt["onset"] is not None
                and lt["onset"] <= t < lt["onset"] + lt["duration"]
            )
            lt["red"][t] = red
        for wk in walkers:
            if wk["start"] is None and wk.get("trigger") is not None:
                if wk["trigger"] - (ego.s + ego.front) < wk["trigger_dist"]:
                    wk["start"] = t
            started = wk["start"] is not None and t >= wk["start"]
            u = wk["u"] if started else 0.0
            wk["s"] = min(wk["s"] + u * DT, wk["path"].length) if started else wk["s"]
            pose = wk["path"].pose_at(wk["s"])
            moving = started and wk["s"] < wk["path"].length
            tracks[wk["track"]].pose[t] = pose
            tracks[wk["track"]].velocity[t] = (u * np.cos(pose[2]), u * np.sin(pose[2])) if moving else (0.0, 0.0)
        for i in statics:
            tracks[i].pose[t] = tracks[i].pose[0]
        # 2. every follower's current box, then its leader and IDM acceleration
        fposes = [f.path.pose_at(f.s) for f in followers]
        rows = []  # every object's box this step: x, y, yaw, length, width, vx, vy, owning follower (-1: none)
        for k, f in enumerate(followers):
            x, y, yaw = fposes[k]
            size = (EGO_LENGTH, EGO_WIDTH) if f.track is None else tracks[f.track].size[:2]
            if f.track is None:  # the ego's box centre is ahead of its rear axle
                x, y = x + EGO_REAR_TO_CENTER * np.cos(yaw), y + EGO_REAR_TO_CENTER * np.sin(yaw)
            rows.append((x, y, yaw, *size, f.v * np.cos(yaw), f.v * np.sin(yaw), k))
        for i in [wk["track"] for wk in walkers] + statics:
            tr = tracks[i]
            rows.append((*tr.pose[t], *tr.size[:2], *tr.velocity[t], -1))
        objs = np.array(rows)
        obj_xy, obj_yaw, obj_l, obj_w = objs[:, :2], objs[:, 2], objs[:, 3], objs[:, 4]
        obj_v, obj_owner = objs[:, 5:7], objs[:, 7].astype(int)
        for k, f in enumerate(followers):
            others = obj_owner != k
            s_obj, lat = f.path.project(obj_xy[others], f.s - 5.0, f.s + 90.0)
            hd = np.interp(np.clip(s_obj, 0, f.path.length), f.path.s, f.path.heading)
            rel = obj_yaw[others] - hd
            length, width = obj_l[others], obj_w[others]
            lat_ext = 0.5 * (length * np.abs(np.sin(rel)) + width * np.abs(np.cos(rel)))
            lon_ext = 0.5 * (length * np.abs(np.cos(rel)) + width * np.abs(np.sin(rel)))
            ref_to_center = EGO_REAR_TO_CENTER if f.track is None else 0.0
            ahead = s_obj - (f.s + ref_to_center) > 0.0
            inside = (np.abs(lat) < f.half_width + lat_ext + 0.35) & ahead & (s_obj < f.path.length + 5)
            gap, dv = np.inf, 0.0
            if inside.any():
                gaps = s_obj[inside] - lon_ext[inside] - (f.s + f.front)
                j = int(np.argmin(gaps))
                along = obj_v[others][inside][j] @ np.array([np.cos(hd[inside][j]), np.sin(hd[inside][j])])
                gap, dv = float(gaps[j]), f.v - max(along, 0.0)
            for stop_s, li in f.stop_at:
                if lights[li]["red"][t] and f.s + f.front < stop_s + 0.5:
                    g = stop_s - 1.5 - (f.s + f.front)
                    if g < gap:
                        gap, dv = g, f.v
            v0 = float(np.interp(f.s, f.path.s, f.v_limit))
            a = float(np.clip(_idm(f.v, v0, gap, dv), -6.0, 2.0))
            jerk = 2.0 if a > -3.0 else 6.0  # comfortable jerk unless braking hard is needed
            f.a = float(np.clip(a, f.a - jerk * DT, f.a + jerk * DT))
            if f.v <= 0.0 and f.a < 0.0:
                f.a = 0.0
        # 3. record, then integrate
        for k, f in enumerate(followers):
            p = fposes[k]
            if f.track is None:
                ego_s[t], ego_v[t], ego_a[t] = f.s, f.v, f.a
            else:
                tracks[f.track].pose[t] = p
                tracks[f.track].velocity[t] = f.v * np.array([np.cos(p[2]), np.sin(p[2])])
            dv_ = f.a * DT
            if f.v + dv_ < 0.0:  # stop within the step
                f.s += f.v**2 / (2 * -f.a) if f.a < 0 else 0.0
                f.v, f.a = 0.0, 0.0
            else:
                f.s += f.v * DT + 0.5 * f.a * DT**2
                f.v += dv_
    world["ego"] = (ego_s, ego_v, ego_a)


# ---------------------------------------------------------------------------------------------------------
# The log


VEHICLE_COLORS = [(200, 30, 30), (30, 60, 170), (230, 230, 230), (40, 40, 40), (150, 150, 160), (20, 120, 60),
                  (210, 170, 30), (120, 70, 40)]  # fmt: skip


def make_world(seed: int, index: int = 0, cfg: WorldConfig | None = None, turn: str | None = None) -> World:
    """The log `index` of a world seeded by `seed`; `turn` forces "left"/"straight"/"right" at the junction."""
    cfg = cfg or WorldConfig()
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    ids = _Ids(100_000 + 1000 * index)
    w = rng.uniform(*cfg.lane_width)
    limit = rng.uniform(*cfg.speed_limit)
    n_fwd = int(rng.choice([1, 2, 3], p=[0.35, 0.4, 0.25]))
    n_back = int(rng.choice([0, 1, 2], p=[0.2, 0.5, 0.3]))
    turn = turn or ("left", "straight", "right")[(seed + index) % 3]  # every turn occurs, evenly
    world: dict = {"lanes": {}, "map": [], "markings": [], "sidewalks": [], "roadblocks": {}, "tracks": [], "cfg": cfg}

    # Approach road: a curvature profile integrated, then placed so it ends at the junction mouth.
    ds = 0.5
    approach_len = rng.uniform(160.0, 260.0)
    kappa = curvy_profile(rng, approach_len, ds, cfg.curvy)
    kappa[-int(25 / ds) :] = 0.0  # straight into the junction
    pts = integrate_curvature(kappa, ds)
    heading_in = rng.uniform(-np.pi, np.pi)
    end_dir = pts[-1] - pts[-2]
    pts = (pts - pts[-1]) @ rot2(heading_in - np.arctan2(end_dir[1], end_dir[0])).T
    half = (n_fwd + n_back) * w + 7.0  # junction centre to each mouth: turn radii of 10-20 m
    mouth = np.zeros(2)
    centre = mouth + half * np.array([np.cos(heading_in), np.sin(heading_in)])
    shoulder = 3.0  # a parking strip beside the approach lanes
    arms = {"approach": _build_arm(Curve.from_points(pts[::-1]), n_fwd, n_back, w, limit, ids, world, shoulder)}

    exits = {"straight": 0.0, "left": np.pi / 2, "right": -np.pi / 2}
    if rng.random() < cfg.p_three_way:
        exits.pop(rng.choice([k for k in exits if k != turn]))
    for name, rel in exits.items():
        h = heading_in + rel + rng.uniform(-0.12, 0.12)
        start = centre + half * np.array([np.cos(h), np.sin(h)])
        k2 = curvy_profile(rng, 160.0, ds, 0.3)
        k2[: int(30 / ds)] = 0.0
        ref = integrate_curvature(k2, ds, (start[0], start[1], h))
        arms[name] = _build_arm(Curve.from_points(ref), n_back, n_fwd, w, limit, ids, world, 1.0)

    # Junction: connectors from the approach to each exit, the intersection polygon, the stop line.
    lanes = world["lanes"]
    app = arms["approach"]
    connectors: dict[str, list[int]] = {}
    for name in exits:
        block = ids()
        outs = arms[name].out_lanes
        pairs = {
            "straight": list(zip(range(n_fwd), range(n_fwd))),
            "left": [(0, 0)],
            "right": [(n_fwd - 1, n_fwd - 1)],
        }[name]
        connectors[name] = [
            _connect(world, ids, block, lanes[app.in_lanes[i]], lanes[outs[j]], limit) for i, j in pairs
        ]
    for name in exits:  # crossing traffic lanes: exit arms' in-lanes into the approach's out-lanes
        if arms[name].in_lanes and app.out_lanes:
            block = ids()
            _connect(world, ids, block, lanes[arms[name].in_lanes[0]], lanes[app.out_lanes[0]], limit)
    mouths = [arm.ref.offset(d)[0] for arm in arms.values() for d in (arm.half_width_in, -arm.half_width_out, 0.0)]
    conn_pts = [lanes[c].polygon() for cs in connectors.values() for c in cs]
    hull = convex_hull(np.concatenate([np.array(mouths), *conn_pts]))
    world["map"].append((ids(), "INTERSECTION", hull))
    stop_a = app.ref.offset(0.0)[0]
    stop_b = app.ref.offset(n_fwd * w)[0]
    world["markings"].append((np.stack([stop_a, stop_b]), "white", 0.5, False))
    head_xy = app.ref.offset(n_fwd * w + shoulder + 1.0)[6]  # beside the stop line, right-hand side

    # Ego route: its lane, chosen so the turn is legal, through the connector to the exit.
    ego_lane_idx = {"left": 0, "right": n_fwd - 1, "straight": int(rng.integers(n_fwd))}[turn]
    route_conn = next(
        c for c in connectors[turn] if np.allclose(lanes[c].path.xy[0], lanes[app.in_lanes[ego_lane_idx]].path.xy[-1])
    )
    exit_lane = next(
        lid for lid in arms[turn].out_lanes if np.allclose(lanes[lid].path.xy[0], lanes[route_conn].path.xy[-1])
    )
    ego_lanes = [app.in_lanes[ego_lane_idx], route_conn, exit_lane]
    ego_path = Curve.from_points(
        np.concatenate([lanes[lid].path.xy[:-1] for lid in ego_lanes[:-1]] + [lanes[exit_lane].path.xy])
    )
    stop_s = lanes[ego_lanes[0]].path.length
    route_blocks = [lanes[lid].roadblock for lid in ego_lanes]

    steps = (cfg.num_frames - 1) * FRAME_STEPS + 1
    tracks: list[Track] = world["tracks"]
    tok = lambda: f"{rng.integers(1 << 62):016x}"  # noqa: E731

    def new_track(kind: str, size, color=None) -> int:
        color = color or tuple(int(c) for c in VEHICLE_COLORS[int(rng.integers(len(VEHICLE_COLORS)))])
        tracks.append(Track(tok(), kind, np.asarray(size, float), np.zeros((steps, 3)), np.zeros((steps, 2)), color))
        return len(tracks) - 1

    def car_size():
        return (rng.uniform(4.2, 5.2), rng.uniform(1.8, 2.05), rng.uniform(1.45, 1.9))

    # Light on the approach: always green, red then green, or turns red as the ego comes near.
    mode = rng.choice(["green", "red_then_green", "turns_red"], p=[0.3, 0.35, 0.35])
    light = {"mode": str(mode), "red": np.zeros(steps, bool), "stop_s": stop_s, "onset": None,
             "green_at": int(rng.uniform(5.0, 11.0) / DT), "duration": int(rng.uniform(5.0, 9.0) / DT)}  # fmt: skip
    lights = [light]

    # Ego start: somewhere on the approach, at a speed from which any red light is a comfortable stop.
    start_dist = rng.uniform(30.0, min(170.0, lanes[ego_lanes[0]].path.length - 15.0))
    s0 = stop_s - start_dist
    v0 = min(limit, rng.uniform(0.6, 1.0) * limit, np.sqrt(2 * 1.2 * max(start_dist - 10.0, 1.0)))
    followers = [_Follower(ego_path, s0, v0, limit, EGO_FRONT, EGO_WIDTH / 2, [(stop_s, 0)], None)]

    def add_vehicle(path: Curve, s: float, v: float, v_max: float, stop: list) -> None:
        i = new_track("vehicle", car_size())
        followers.append(_Follower(path, s, v, v_max, tracks[i].size[0] / 2, tracks[i].size[1] / 2, stop, i))

    occupied: list[tuple[int, float, float]] = []  # (lane id, s_lo, s_hi) taken by a vehicle at t0

    def free(lane_id: int, s: float, margin: float = 12.0) -> bool:
        return all(lid != lane_id or not (lo - margin < s < hi + margin) for lid, lo, hi in occupied)

    occupied.append((ego_lanes[0], s0 - EGO_BACK, s0 + EGO_FRONT))
    # Vehicles on the approach lanes, driving with the ego through the junction.
    for i, lid in enumerate(app.in_lanes):
        name = "straight" if "straight" in exits else ("left" if i == 0 and "left" in exits else "right")
        conn = [c for c in connectors.get(name, []) if np.allclose(lanes[c].path.xy[0], lanes[lid].path.xy[-1])]
        if not conn:
            continue
        out = next(x for x in arms[name].out_lanes if np.allclose(lanes[x].path.xy[0], lanes[conn[0]].path.xy[-1]))
        path = Curve.from_points(
            np.concatenate([lanes[lid].path.xy[:-1], lanes[conn[0]].path.xy[:-1], lanes[out].path.xy])
        )
        n_cars = int(rng.integers(0, 3)) if i != ego_lane_idx else int(rng.random() < cfg.p_lead)
        for _ in range(n_cars):
            s = s0 + rng.uniform(15.0, 60.0) if i == ego_lane_idx else s0 + rng.uniform(-40.0, 80.0)
            if free(lid, s) and s < stop_s - 3:
                add_vehicle(path, s, min(v0, limit * 0.8), limit * rng.uniform(0.6, 0.9), [(stop_s, 0)])
                occupied.append((lid, s - 3, s + 3))
    # Oncoming and exit-road traffic (free-flowing), and vehicles waiting at the exits' own stop lines.
    statics: list[int] = []
    for arm_name, arm in arms.items():
        for lid in arm.out_lanes:
            for _ in range(int(rng.integers(0, 3))):
                s = rng.uniform(0.0, lanes[lid].path.length * 0.7)
                if free(lid, s, 15.0):
                    v = limit * rng.uniform(0.5, 0.9)
                    add_vehicle(lanes[lid].path, s, v, v, [])
                    occupied.append((lid, s - 3, s + 3))
        for lid in arm.in_lanes if arm_name != "approach" else []:
            if rng.random() < 0.5:
                i = new_track("vehicle", car_size())
                tracks[i].pose[0] = lanes[lid].path.pose_at(lanes[lid].path.length - 2.0 - tracks[i].size[0] / 2)
                statics.append(i)
    # A stalled vehicle in the ego's lane, far enough ahead to stop behind comfortably.
    if rng.random() < cfg.p_stalled:
        d = rng.uniform(60.0, 110.0)
        if s0 + d < stop_s - 10 and free(ego_lanes[0], s0 + d):
            i = new_track("vehicle", car_size())
            tracks[i].pose[0] = ego_path.pose_at(s0 + d)
            statics.append(i)
    # Parked vehicles on the approach shoulder, static objects and pedestrians on the sidewalks.
    curb = Curve.from_points(app.ref.offset(n_fwd * w + shoulder - 1.25))  # cars parked against the curb
    for s in np.arange(rng.uniform(5, 20), app.ref.length - 10, rng.uniform(9.0, 25.0)):
        k = int(np.clip(app.ref.length - s, 0, app.ref.length) / ds)
        if rng.random() < 0.5 and abs(app.ref.curvature[min(k, len(app.ref.curvature) - 1)]) < 1 / 400:  # straights
            p = curb.pose_at(app.ref.length - s)
            i = new_track("vehicle", (rng.uniform(4.2, 5.0), 1.9, 1.6))
            tracks[i].pose[0] = (p[0], p[1], p[2] + np.pi)  # parked facing the traffic direction
            statics.append(i)
    kinds = [
        ("traffic_cone", (0.4, 0.4, 0.75), (250, 110, 20)),
        ("barrier", (2.0, 0.4, 1.0), (230, 200, 40)),
        ("czone_sign", (0.6, 0.2, 1.8), (250, 140, 0)),
        ("generic_object", (0.8, 0.8, 1.0), (90, 90, 100)),
    ]
    walk_paths = []
    for arm in arms.values():
        for sign, width in ((+1, arm.half_width_in), (-1, arm.half_width_out)):
            if width > 0:
                walk_paths.append(Curve.from_points(arm.ref.offset(sign * (width + 1.0))))
    for _ in range(int(rng.integers(3, 9))):
        kind, size, color = kinds[int(rng.integers(len(kinds)))]
        wp = walk_paths[int(rng.integers(len(walk_paths)))]
        p = wp.pose_at(rng.uniform(5, wp.length - 5))
        p[:2] += rng.choice([-0.7, 1.6]) * np.array([-np.sin(p[2]), np.cos(p[2])])  # the sidewalk's two edges
        i = new_track(kind, size, color)
        tracks[i].pose[0] = (p[0], p[1], p[2] + rng.uniform(-0.3, 0.3))
        statics.append(i)
    walkers: list[dict] = []
    for _ in range(int(rng.integers(2, 6))):
        wp = walk_paths[int(rng.integers(len(walk_paths)))]
        if rng.random() < 0.5:
            wp = Curve.from_points(wp.xy[::-1])
        i = new_track("pedestrian", (0.6, 0.6, rng.uniform(1.6, 1.9)), tuple(int(c) for c in rng.integers(40, 220, 3)))
        walkers.append(
            {"track": i, "path": wp, "s": rng.uniform(0, wp.length * 0.8), "u": rng.uniform(0.9, 1.6), "start": 0}
        )
    if rng.random() < cfg.p_crossing and start_dist > 70:
        # A pedestrian crosses the approach road ahead, stepping out as the ego comes near.
        s_ref = app.ref.length - (stop_s - (s0 + rng.uniform(55.0, min(start_dist - 10, 120.0))))
        k = int(np.clip(s_ref, 5.0, app.ref.length - 5.0) / ds)
        a = app.ref.offset(app.half_width_in + 1.0)[k]
        b = app.ref.offset(-(app.half_width_out + 1.0))[k]
        world["crosswalks"] = [np.stack([a, b])]
        i = new_track("pedestrian", (0.6, 0.6, 1.75), (200, 40, 160))
        trigger_s = float(ego_path.project(0.5 * (a + b))[0][0])
        walkers.append({"track": i, "path": Curve.from_points(np.stack([a, b])), "s": 0.0, "u": rng.uniform(1.2, 1.6),
                        "start": None, "trigger": trigger_s, "trigger_dist": rng.uniform(32.0, 45.0)})  # fmt: skip

    _simulate(world, followers, walkers, statics, steps, lights, 0)
    ego_s, ego_v, ego_a = world["ego"]

    route_connectors = lanes[route_conn].roadblock
    light_objs = [Light(connector_ids=[c for cs in connectors.values() for c in cs], red=light["red"],
                        head_xy=head_xy, head_yaw=heading_in + np.pi)]  # fmt: skip
    scenery = _scenery(rng, arms)
    return World(
        name=f"synth-{seed:04d}-{index:04d}",
        seed=seed,
        lanes=lanes,
        roadblocks=world["roadblocks"],
        map_objects=world["map"],
        markings=world["markings"],
        sidewalks=world["sidewalks"],
        crosswalks=world.get("crosswalks", []),
        tracks=tracks,
        scenery=scenery,
        lights=light_objs,
        route_roadblocks=route_blocks,
        ego_path=ego_path,
        ego_s=ego_s,
        ego_v=ego_v,
        ego_a=ego_a,
        speed_limit=limit,
        info={
            "turn": turn,
            "light": light["mode"],
            "lanes": (n_fwd, n_back),
            "stop_s": stop_s,
            "route_connector_block": route_connectors,
            "junction": centre,
            "ego_lanes": ego_lanes,
        },  # fmt: skip
    )


def _scenery(rng: np.random.Generator, arms: dict[str, _Arm]) -> list:
    """Buildings and trees beyond the sidewalks (camera and LiDAR context; not annotated, like real maps)."""
    out = []
    for arm in arms.values():
        for sign, width in ((+1, arm.half_width_in), (-1, arm.half_width_out)):
            for s in np.arange(rng.uniform(0, 15), arm.ref.length, rng.uniform(14.0, 26.0)):
                p = arm.ref.pose_at(s)
                if s < 25.0:
                    continue  # keep the junction corners open
                depth = rng.uniform(6.0, 14.0)
                off = sign * (max(width, 1.0) + 4.5 + depth / 2 + rng.uniform(0, 3))
                c = p[:2] + off * np.array([-np.sin(p[2]), np.cos(p[2])])
                if rng.random() < 0.3:  # a tree: trunk-sized box with a green crown
                    out.append((np.array([c[0], c[1], 2.5, p[2]]), np.array([2.5, 2.5, 5.0]), (40, 110, 40)))
                else:
                    color = tuple(int(x) for x in rng.integers(90, 200, 3))
                    size = np.array([rng.uniform(8.0, 16.0), depth, rng.uniform(5.0, 18.0)])
                    out.append((np.array([c[0], c[1], size[2] / 2, p[2]]), size, color))
    return out
