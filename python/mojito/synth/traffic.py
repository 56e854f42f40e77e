"""Traffic of one log at t0: the expert ego, vehicles, pedestrians, static objects and the approach's light.

`place_traffic` draws who stands where: the ego somewhere on its approach lane at a speed from which any red
light is a comfortable stop, vehicles ahead of it and beside it that drive through the junction with it,
free-flowing traffic on the other lanes, vehicles waiting at the exits' stop lines, perhaps a stalled vehicle
in the ego's lane, parked cars on the approach's straights, static objects and pedestrians on the sidewalks,
and perhaps a pedestrian who crosses the approach as the ego comes near; world v2's `Events` add drivers who
differ, a blocked lane ahead, vehicles that halt, lights that turn at varied distances and starts in a queue.
`mojito.synth.simulation` then moves them. The random draws happen in one fixed order, so a seed always gives
the same traffic.

Frames: global map frame; the ego's reference point is its rear axle (NAVSIM), other agents' are box centres.
About 420 lines: the placement is one sequence of random draws whose order fixes every world, so it stays in
one file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mojito.synth.curves import Curve
from mojito.synth.roads import STEP, Junction, Route

DT = 0.1  # simulation step (s), NAVSIM's 10 Hz

# Ego vehicle: nuPlan's Chrysler Pacifica (docs/navsim_scoring.md §3.1).
EGO_LENGTH, EGO_WIDTH, EGO_HEIGHT = 5.176, 2.297, 1.777
EGO_REAR_TO_CENTER = 1.461
EGO_FRONT = EGO_REAR_TO_CENTER + EGO_LENGTH / 2  # rear axle to front bumper
EGO_BACK = EGO_LENGTH / 2 - EGO_REAR_TO_CENTER  # rear axle to rear bumper

VEHICLE_COLORS = [(200, 30, 30), (30, 60, 170), (230, 230, 230), (40, 40, 40), (150, 150, 160), (20, 120, 60),
                  (210, 170, 30), (120, 70, 40)]  # fmt: skip
STATIC_OBJECTS = [  # (gt_names kind, length width height, colour) of what stands on the sidewalks
    ("traffic_cone", (0.4, 0.4, 0.75), (250, 110, 20)),
    ("barrier", (2.0, 0.4, 1.0), (230, 200, 40)),
    ("czone_sign", (0.6, 0.2, 1.8), (250, 140, 0)),
    ("generic_object", (0.8, 0.8, 1.0), (90, 90, 100)),
]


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


@dataclass(frozen=True)
class Driver:
    """How one driver drives: IDM's gains and gaps, and how fast it takes curves (the defaults: world v1's one
    driver for every vehicle)."""

    a_max: float = 1.5  # m/s², IDM's acceleration
    b: float = 2.0  # m/s², IDM's comfortable deceleration
    s0: float = 2.5  # m, standstill gap
    headway: float = 1.5  # s, time gap
    curve: float = 1.0  # times the world's lateral-acceleration limit in curves
    yields: bool = False  # stops before a crossing that a pedestrian is walking onto (v1: only behind one in its way)

    @classmethod
    def draw(cls, rng: np.random.Generator) -> "Driver":
        """A human driver: gentle or brisk, close or far behind, slow or quick through curves; yields at crossings."""
        return cls(rng.uniform(0.9, 2.2), rng.uniform(1.5, 3.0), rng.uniform(2.0, 4.0), rng.uniform(0.8, 2.2),
                   rng.uniform(0.75, 1.35), True)  # fmt: skip


@dataclass
class Halt:
    """A vehicle that brakes to a stop for its own reasons (parking, a passenger, a turn into a driveway) at step
    `at`, at deceleration `decel`, and drives on after `hold` steps standing."""

    at: int
    decel: float
    hold: int
    stopped: int | None = None  # the step it came to rest


@dataclass
class Detour:
    """The ego's lane blocked between arc lengths lo and hi of its path: it passes in the lane beside it (`side`
    +1 left, -1 right, `width` away) once that lane has a gap, returning before `latest` (short of the stop line),
    and waits behind the block until then."""

    lo: float
    hi: float
    side: float
    width: float
    latest: float
    committed: bool = False


@dataclass
class Follower:
    """A vehicle on a path: arc length of its reference point, speed, acceleration."""

    path: Curve
    s: float
    v: float
    v_max: float
    front: float  # reference point to front bumper
    half_width: float
    stops: list[float]  # arc lengths of the stop lines of the approach's light on `path`
    track: int | None  # index in the track list (None: the ego)
    a: float = 0.0
    v_limit: np.ndarray | None = None  # curvature speed limit per path vertex
    driver: Driver = field(default_factory=Driver)
    halt: Halt | None = None
    detour: Detour | None = None

    def advance(self) -> None:
        """One step at the current acceleration, stopping within the step rather than reversing."""
        dv = self.a * DT
        if self.v + dv < 0.0:
            self.s += self.v**2 / (2 * -self.a) if self.a < 0 else 0.0
            self.v, self.a = 0.0, 0.0
        else:
            self.s += self.v * DT + 0.5 * self.a * DT**2
            self.v += dv


@dataclass
class Walker:
    """A pedestrian walking a path at speed u from step `start`, or, with start None, from the step the ego's
    front comes within trigger_dist of arc length `trigger` on its path."""

    track: int
    path: Curve
    s: float
    u: float
    start: int | None = 0
    trigger: float | None = None
    trigger_dist: float = 0.0

    def step(self, t: int, ego_front: float, track: Track) -> None:
        """Moves on (or sets off) at step t and writes the pedestrian's pose and velocity into `track`."""
        if self.start is None and self.trigger is not None:
            if self.trigger - ego_front < self.trigger_dist:
                self.start = t
        started = self.start is not None and t >= self.start
        u = self.u if started else 0.0
        self.s = min(self.s + u * DT, self.path.length) if started else self.s
        pose = self.path.pose_at(self.s)
        moving = started and self.s < self.path.length
        track.pose[t] = pose
        track.velocity[t] = (u * np.cos(pose[2]), u * np.sin(pose[2])) if moving else (0.0, 0.0)


@dataclass
class Signal:
    """The approach's light: always green, red until step `green_at`, or red for `duration` steps from the step
    the ego comes near enough to stop comfortably before the line."""

    mode: str  # "green", "red_then_green" or "turns_red"
    red: np.ndarray  # (T,) bool, written as the simulation runs
    stop_s: float  # the stop line's arc length on the ego's path
    green_at: int
    duration: int
    onset: int | None = None  # the step a "turns_red" light turned red
    decel: float | None = None  # turns red where stopping takes this deceleration (None: 45 m or more ahead)

    def update(self, t: int, ego: Follower) -> None:
        if self.mode == "turns_red" and self.onset is None:
            d = self.stop_s - (ego.s + ego.front)
            near = max(45.0, ego.v**2 / 3.0 + 12.0) if self.decel is None else ego.v**2 / (2 * self.decel) + 6.0
            if d < near:
                self.onset = t
        self.red[t] = (self.mode == "red_then_green" and t < self.green_at) or (
            self.mode == "turns_red" and self.onset is not None and self.onset <= t < self.onset + self.duration
        )


@dataclass(frozen=True)
class Events:
    """World v2's traffic (the defaults: v1's, none of it): drivers who differ, the ego's lane blocked ahead,
    vehicles ahead halting for their own reasons, a light that turns red at a varied distance, a start in the
    queue of a red light."""

    drivers: bool = False
    p_blocked: float = 0.0
    p_halt: float = 0.0
    red_decel: tuple[float, float] | None = None  # m/s², the stop a turning light asks of the ego
    p_queued: float = 0.0  # the ego starts at rest in the queue of a red light that turns green at a varied time


@dataclass
class Traffic:
    """Everything that moves or stands in a log: the tracks, and what drives them."""

    signal: Signal
    tracks: list[Track] = field(default_factory=list)
    followers: list[Follower] = field(default_factory=list)  # the ego first
    walkers: list[Walker] = field(default_factory=list)
    statics: list[int] = field(default_factory=list)  # tracks standing still at their first pose


def place_traffic(
    rng: np.random.Generator,
    junction: Junction,
    route: Route,
    steps: int,
    p_lead: float,
    p_stalled: float,
    p_crossing: float,
    events: Events | None = None,
    extra: np.random.Generator | None = None,
) -> Traffic:
    """The traffic of a log of `steps` simulation steps at t0 (tracks hold their first pose; movers only their
    size until simulated). `p_lead`: a vehicle ahead of the ego in its lane; `p_stalled`: a stopped vehicle
    blocking it; `p_crossing`: a pedestrian crossing ahead of it. Paints that pedestrian's crosswalk. `events`
    (world v2) draw from `extra`, their own generator: without events, `rng` draws exactly what it did in v1."""
    placer = _Placer(rng, junction, route, steps, events or Events(), extra)
    placer.blocked_lane()
    placer.approach_traffic(p_lead)
    placer.other_traffic()
    placer.stalled_vehicle(p_stalled)
    placer.parked_vehicles()
    walk_paths = junction.walk_paths()
    placer.static_objects(walk_paths)
    placer.pedestrians(walk_paths)
    placer.crossing_pedestrian(p_crossing)
    return placer.traffic


class _Placer:
    """Draws one log's traffic into `traffic`, keeping vehicles 12-15 m apart where they start on a lane."""

    def __init__(self, rng: np.random.Generator, junction: Junction, route: Route, steps: int, events: Events,
                 extra: np.random.Generator | None) -> None:
        self.rng, self.junction, self.route, self.steps = rng, junction, route, steps
        self.events, self.extra = events, extra
        mode = rng.choice(["green", "red_then_green", "turns_red"], p=[0.3, 0.35, 0.35])
        signal = Signal(str(mode), np.zeros(steps, bool), route.stop_s, int(rng.uniform(5.0, 11.0) / DT),
                        int(rng.uniform(5.0, 9.0) / DT))  # fmt: skip
        if events.red_decel is not None:
            signal.decel = float(extra.uniform(*events.red_decel))
        self.traffic = Traffic(signal)
        limit = junction.speed_limit
        self.start_dist = rng.uniform(30.0, min(170.0, route.stop_s - 15.0))  # the ego's, to the stop line
        self.s0 = route.stop_s - self.start_dist
        self.v0 = min(limit, rng.uniform(0.6, 1.0) * limit, np.sqrt(2 * 1.2 * max(self.start_dist - 10.0, 1.0)))
        if events.p_queued > 0 and extra.random() < events.p_queued:
            signal.mode, signal.green_at = "red_then_green", int(extra.uniform(0.5, 9.0) / DT)
            self.start_dist = float(extra.uniform(EGO_FRONT + 2.0, 30.0))
            self.s0, self.v0 = route.stop_s - self.start_dist, 0.0
        ego = Follower(route.path, self.s0, self.v0, limit, EGO_FRONT, EGO_WIDTH / 2, [route.stop_s], None)
        if events.drivers:  # the ego's driver has a preferred speed around the limit
            ego.v_max, ego.driver = limit * float(extra.uniform(0.85, 1.1)), Driver.draw(extra)
        self.traffic.followers.append(ego)
        self.occupied = [(route.lanes[0], self.s0 - EGO_BACK, self.s0 + EGO_FRONT)]  # (lane, s_lo, s_hi) at t0

    def new_track(self, kind: str, size: tuple, color: tuple[int, int, int] | None = None) -> int:
        """A track of `kind` and `size` (a vehicle colour drawn if none is given); returns its index."""
        rng, tracks = self.rng, self.traffic.tracks
        color = color or tuple(int(c) for c in VEHICLE_COLORS[int(rng.integers(len(VEHICLE_COLORS)))])
        pose, velocity = np.zeros((self.steps, 3)), np.zeros((self.steps, 2))
        tracks.append(Track(f"{rng.integers(1 << 62):016x}", kind, np.asarray(size, float), pose, velocity, color))
        return len(tracks) - 1

    def car_size(self) -> tuple[float, float, float]:
        rng = self.rng
        return rng.uniform(4.2, 5.2), rng.uniform(1.8, 2.05), rng.uniform(1.45, 1.9)

    def add_vehicle(self, lane_id: int, path: Curve, s: float, v: float, v_max: float, stops: list[float],
                    approach: bool = False) -> None:
        """A vehicle driving `path` from arc length s, which starts on lane `lane_id`. With world v2's events it has
        its own driver; on the `approach` with the ego it keeps to about the limit and may halt."""
        i = self.new_track("vehicle", self.car_size())
        size = self.traffic.tracks[i].size
        follower = Follower(path, s, v, v_max, size[0] / 2, size[1] / 2, stops, i)
        extra, events = self.extra, self.events
        if events.drivers:
            follower.driver = Driver.draw(extra)
            if approach:
                follower.v_max = self.junction.speed_limit * float(extra.uniform(0.8, 1.1))
        if approach and events.p_halt > 0 and extra.random() < events.p_halt:
            follower.halt = Halt(int(extra.integers(0, self.steps)), float(extra.uniform(1.5, 3.0)),
                                 int(extra.uniform(2.0, 8.0) / DT))  # fmt: skip
        self.traffic.followers.append(follower)
        self.occupied.append((lane_id, s - 3, s + 3))

    def add_static(self, kind: str, size: tuple, color: tuple[int, int, int] | None = None) -> Track:
        """A standing track; the caller sets its first pose."""
        i = self.new_track(kind, size, color)
        self.traffic.statics.append(i)
        return self.traffic.tracks[i]

    def free(self, lane_id: int, s: float, margin: float = 12.0) -> bool:
        return all(lid != lane_id or not (lo - margin < s < hi + margin) for lid, lo, hi in self.occupied)

    def approach_traffic(self, p_lead: float) -> None:
        """Vehicles on the approach lanes, driving with the ego through the junction (ahead of it: p_lead)."""
        rng, junction, route, limit = self.rng, self.junction, self.route, self.junction.speed_limit
        arms = junction.arms
        for i, lid in enumerate(junction.approach.in_lanes):
            name = "straight" if "straight" in arms else ("left" if i == 0 and "left" in arms else "right")
            lanes = junction.lanes_through(lid, name)
            if lanes is None:
                continue
            path = junction.road.path_through(lanes)
            ego_lane = i == route.lane_index
            n_cars = int(rng.random() < p_lead) if ego_lane else int(rng.integers(0, 3))
            for _ in range(n_cars):
                s = self.s0 + rng.uniform(15.0, 60.0) if ego_lane else self.s0 + rng.uniform(-40.0, 80.0)
                if self.free(lid, s) and s < route.stop_s - 3:
                    self.add_vehicle(lid, path, s, min(self.v0, limit * 0.8), limit * rng.uniform(0.6, 0.9),
                                     [route.stop_s], approach=True)  # fmt: skip

    def other_traffic(self) -> None:
        """Oncoming and exit-road traffic (free-flowing), and vehicles waiting at the exits' own stop lines."""
        rng, lanes, limit = self.rng, self.junction.road.lanes, self.junction.speed_limit
        for arm_name, arm in self.junction.arms.items():
            for lid in arm.out_lanes:
                for _ in range(int(rng.integers(0, 3))):
                    s = rng.uniform(0.0, lanes[lid].path.length * 0.7)
                    if self.free(lid, s, 15.0):
                        v = limit * rng.uniform(0.5, 0.9)
                        self.add_vehicle(lid, lanes[lid].path, s, v, v, [])
            for lid in arm.in_lanes if arm_name != "approach" else []:
                if rng.random() < 0.5:
                    track = self.add_static("vehicle", self.car_size())
                    track.pose[0] = lanes[lid].path.pose_at(lanes[lid].path.length - 2.0 - track.size[0] / 2)

    def stalled_vehicle(self, p_stalled: float) -> None:
        """A stalled vehicle in the ego's lane, far enough ahead to stop behind comfortably."""
        rng, route = self.rng, self.route
        if rng.random() < p_stalled:
            d = rng.uniform(60.0, 110.0)
            if self.s0 + d < route.stop_s - 10 and self.free(route.lanes[0], self.s0 + d):
                track = self.add_static("vehicle", self.car_size())
                track.pose[0] = route.path.pose_at(self.s0 + d)

    def blocked_lane(self) -> None:
        """World v2: the ego's lane blocked 25-80 m ahead by a stalled car or a row of cones, to be passed in the
        lane beside it (when there is one, and there is room to return before the junction) or waited behind.
        Placed first: no other vehicle starts between the ego and the block."""
        events, extra, route = self.events, self.extra, self.route
        if events.p_blocked <= 0 or extra.random() >= events.p_blocked:
            return
        w = self.junction.road.lanes[route.lanes[0]].width
        lo = self.s0 + EGO_FRONT + float(extra.uniform(25.0, 80.0))
        cones = extra.random() < 0.5
        extent = float(extra.uniform(6.0, 14.0)) if cones else 0.0
        if lo + extent + 45.0 > route.stop_s - 8.0:
            return  # no room to pass and return before the junction
        if cones:  # a taper across the lane, a barrier closing it
            n = int(extra.integers(4, 7))
            for x, lat in zip(np.linspace(0.0, extent, n), np.linspace(w / 2 - 0.5, 0.5 - w / 2, n)):
                p = route.path.pose_at(lo + x)
                track = self.add_static("traffic_cone", (0.4, 0.4, 0.75), (250, 110, 20))
                track.pose[0] = (p[0] - lat * np.sin(p[2]), p[1] + lat * np.cos(p[2]), p[2])
            p = route.path.pose_at(lo + extent + 0.3)
            track = self.add_static("barrier", (0.4, w - 1.0, 1.0), (230, 200, 40))
            track.pose[0] = p
            extent += 0.5
        else:
            track = self.add_static("vehicle", self.car_size())
            track.pose[0] = route.path.pose_at(lo + track.size[0] / 2)
            extent = float(track.size[0])
        self.occupied.append((route.lanes[0], self.s0, lo + extent))
        i, n = route.lane_index, len(self.junction.approach.in_lanes)
        sides = [side for side, j in ((1.0, i - 1), (-1.0, i + 1)) if 0 <= j < n]  # passing on the left first
        if sides:
            self.traffic.followers[0].detour = Detour(lo, lo + extent, sides[0], w, route.stop_s - 8.0)

    def parked_vehicles(self) -> None:
        """Vehicles parked against the curb of the approach's shoulder, on its straights, facing the traffic."""
        rng, ref = self.rng, self.junction.approach.ref
        curb = Curve.from_points(ref.offset(self.junction.approach.half_width_in - 1.25))
        for s in np.arange(rng.uniform(5, 20), ref.length - 10, rng.uniform(9.0, 25.0)):
            k = int(np.clip(ref.length - s, 0, ref.length) / STEP)
            if rng.random() < 0.5 and abs(ref.curvature[min(k, len(ref.curvature) - 1)]) < 1 / 400:  # straights
                p = curb.pose_at(ref.length - s)
                track = self.add_static("vehicle", (rng.uniform(4.2, 5.0), 1.9, 1.6))
                track.pose[0] = (p[0], p[1], p[2] + np.pi)  # parked facing the traffic direction

    def static_objects(self, walk_paths: list[Curve]) -> None:
        """Cones, barriers, signs and other objects on either edge of the sidewalks."""
        rng = self.rng
        for _ in range(int(rng.integers(3, 9))):
            kind, size, color = STATIC_OBJECTS[int(rng.integers(len(STATIC_OBJECTS)))]
            wp = walk_paths[int(rng.integers(len(walk_paths)))]
            p = wp.pose_at(rng.uniform(5, wp.length - 5))
            p[:2] += rng.choice([-0.7, 1.6]) * np.array([-np.sin(p[2]), np.cos(p[2])])  # the sidewalk's two edges
            track = self.add_static(kind, size, color)
            track.pose[0] = (p[0], p[1], p[2] + rng.uniform(-0.3, 0.3))

    def pedestrians(self, walk_paths: list[Curve]) -> None:
        """Pedestrians walking along the sidewalks, either way."""
        rng = self.rng
        for _ in range(int(rng.integers(2, 6))):
            wp = walk_paths[int(rng.integers(len(walk_paths)))]
            if rng.random() < 0.5:
                wp = Curve.from_points(wp.xy[::-1])
            size = (0.6, 0.6, rng.uniform(1.6, 1.9))
            i = self.new_track("pedestrian", size, tuple(int(c) for c in rng.integers(40, 220, 3)))
            self.traffic.walkers.append(Walker(i, wp, rng.uniform(0, wp.length * 0.8), rng.uniform(0.9, 1.6)))

    def crossing_pedestrian(self, p_crossing: float) -> None:
        """A pedestrian crossing the approach road ahead, stepping out as the ego comes near."""
        rng, route = self.rng, self.route
        if rng.random() < p_crossing and self.start_dist > 70:
            ahead = self.s0 + rng.uniform(55.0, min(self.start_dist - 10, 120.0))  # on the ego's path
            crossing = self.junction.add_crosswalk(self.junction.approach.ref.length - (route.stop_s - ahead))
            i = self.new_track("pedestrian", (0.6, 0.6, 1.75), (200, 40, 160))
            trigger_s = float(route.path.project(0.5 * (crossing[0] + crossing[1]))[0][0])
            self.traffic.walkers.append(Walker(i, Curve.from_points(crossing), 0.0, rng.uniform(1.2, 1.6), None,
                                               trigger_s, rng.uniform(32.0, 45.0)))  # fmt: skip
