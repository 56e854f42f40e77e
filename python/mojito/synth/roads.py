"""The junction map of one log: an approach road into a 3- or 4-arm junction, and the exits beyond it.

Each arm is a reference (divider) line with lanes on both sides (right-hand traffic), a roadblock per
direction, lane markings and sidewalks. Lane connectors join the approach's lanes to the exits (and the exits'
crossing traffic to the approach's out-lanes) through the intersection polygon; the ego's route takes one of
them. Buildings and trees line the arms beyond the sidewalks (`scenery`).

Frames: global map frame, x east, y north, headings counter-clockwise from +x.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mojito.geometry import rot2
from mojito.synth.curves import Curve, convex_hull, curvy_profile, integrate_curvature, quintic_connector, strip_polygon

STEP = 0.5  # metres per sample of a curvature profile, the vertex spacing of the arms' reference curves

Marking = tuple[np.ndarray, str, float, bool]  # (polyline, colour name, width m, dashed)
Scenery = tuple[np.ndarray, np.ndarray, tuple[int, int, int]]  # (centre xyz + yaw (4,), lwh, colour)


@dataclass
class Lane:
    """A lane (or lane connector through the junction) of the map, driven along its centreline."""

    id: int
    path: Curve  # centreline in driving direction
    width: float
    roadblock: int
    connector: bool
    speed_limit: float

    def polygon(self) -> np.ndarray:
        return strip_polygon(self.path.offset(self.width / 2), self.path.offset(-self.width / 2))


class Ids:
    """Consecutive ids after `base`: lanes, roadblocks and polygons of one log share one id space."""

    def __init__(self, base: int) -> None:
        self.next = base

    def __call__(self) -> int:
        self.next += 1
        return self.next


@dataclass
class RoadMap:
    """What the map holds: lanes by id, roadblocks, polygons by layer, and what is painted on the ground."""

    lanes: dict[int, Lane] = field(default_factory=dict)
    roadblocks: dict[int, list[int]] = field(default_factory=dict)  # roadblock / connector block -> lane ids
    map_objects: list[tuple[int, str, np.ndarray]] = field(default_factory=list)  # (id, layer, polygon)
    markings: list[Marking] = field(default_factory=list)
    sidewalks: list[np.ndarray] = field(default_factory=list)  # polygons (not drivable)
    crosswalks: list[np.ndarray] = field(default_factory=list)  # (2, 2) ends of each crossing, painted on the road

    def add_lane(self, lane: Lane, layer: str) -> None:
        self.lanes[lane.id] = lane
        self.map_objects.append((lane.id, layer, lane.polygon()))

    def path_through(self, lane_ids: list[int]) -> Curve:
        """One path along consecutive lanes (each lane's last vertex is the next one's first)."""
        pts = [self.lanes[lid].path.xy[:-1] for lid in lane_ids[:-1]] + [self.lanes[lane_ids[-1]].path.xy]
        return Curve.from_points(np.concatenate(pts))


@dataclass
class Arm:
    """One road of the junction, described from the junction mouth outward."""

    ref: Curve  # reference (divider) line, from the junction mouth outward
    in_lanes: list[int]  # lanes driving toward the junction, innermost first
    out_lanes: list[int]  # lanes driving away from it, innermost first
    half_width_in: float  # in-lanes (+ shoulder) width, on the left of the outward reference
    half_width_out: float

    def sides(self) -> tuple[tuple[int, float], tuple[int, float]]:
        """(sign of the offset, road width) of the arm's left and right sides of the outward reference."""
        return (+1, self.half_width_in), (-1, self.half_width_out)


@dataclass
class Junction:
    """The approach road and its exits meeting at a signalised junction, drawn into `road`."""

    road: RoadMap
    arms: dict[str, Arm]  # "approach", then the exits ("straight", "left", "right") the junction has
    connectors: dict[str, list[int]]  # exit name -> connector lanes from the approach into it
    centre: np.ndarray
    lanes_each_way: tuple[int, int]  # approach lanes toward and away from the junction
    speed_limit: float
    signal_xy: np.ndarray  # where the approach's signal head stands, beside the stop line
    signal_yaw: float  # facing the approaching traffic

    @property
    def approach(self) -> Arm:
        return self.arms["approach"]

    def lanes_through(self, lane_id: int, exit_name: str) -> list[int] | None:
        """The approach lane, the connector it continues into toward `exit_name` and the exit lane that connector
        ends on; None when no connector of that exit starts at the lane's end."""
        lanes = self.road.lanes
        end = lanes[lane_id].path.xy[-1]
        conns = [c for c in self.connectors.get(exit_name, []) if np.allclose(lanes[c].path.xy[0], end)]
        if not conns:
            return None
        end = lanes[conns[0]].path.xy[-1]
        out = next(x for x in self.arms[exit_name].out_lanes if np.allclose(lanes[x].path.xy[0], end))
        return [lane_id, conns[0], out]

    def walk_paths(self) -> list[Curve]:
        """The middle line of every sidewalk."""
        return [Curve.from_points(arm.ref.offset(sign * (width + 1.0)))
                for arm in self.arms.values() for sign, width in arm.sides() if width > 0]  # fmt: skip

    def add_crosswalk(self, s_ref: float) -> np.ndarray:
        """Paints a crossing over the approach at arc length s_ref of its reference (kept 5 m from either end),
        from sidewalk to sidewalk; returns its (2, 2) ends."""
        app = self.approach
        k = int(np.clip(s_ref, 5.0, app.ref.length - 5.0) / STEP)
        a = app.ref.offset(app.half_width_in + 1.0)[k]
        b = app.ref.offset(-(app.half_width_out + 1.0))[k]
        self.road.crosswalks.append(np.stack([a, b]))
        return self.road.crosswalks[-1]


@dataclass(frozen=True)
class Bends:
    """The approach road's arcs: radius range (m), clothoid transition length range (m), largest turn (rad)."""

    radius: tuple[float, float] = (70.0, 250.0)
    transition: tuple[float, float] = (15.0, 30.0)
    max_turn: float = np.inf


@dataclass
class Route:
    """The ego's way through the junction: its approach lane, a connector and an exit lane, as one path."""

    lanes: list[int]  # approach lane, connector, exit lane
    lane_index: int  # of the approach lane among the approach's in-lanes
    path: Curve  # followed by the rear axle
    stop_s: float  # arc length of the stop line on `path` (the end of the approach lane)
    roadblocks: list[int]


def build_junction(
    rng: np.random.Generator,
    ids: Ids,
    turn: str,
    lane_width: tuple[float, float],
    speed_limit: tuple[float, float],
    curvy: float,
    p_three_way: float,
    bends: "Bends | None" = None,
    skew: float = 0.12,
    corner: float = 0.0,
) -> Junction:
    """The map of one log: lane width, speed limit and lane counts drawn, the approach (curved with probability
    `curvy` after each straight, its arcs as `bends` says) ending at the junction, the exits (one dropped with
    probability `p_three_way`, never `turn`; each up to `skew` rad off square), the connectors and the
    intersection, `corner` m larger than the lanes need (wider turns)."""
    road = RoadMap()
    bends = bends or Bends()
    w = rng.uniform(*lane_width)
    limit = rng.uniform(*speed_limit)
    n_fwd = int(rng.choice([1, 2, 3], p=[0.35, 0.4, 0.25]))
    n_back = int(rng.choice([0, 1, 2], p=[0.2, 0.5, 0.3]))

    # Approach road: a curvature profile integrated, then placed so it ends at the junction mouth. Its tightest
    # arc keeps the inner roadside and sidewalk 10 m clear of the bend's centre (`scenery` keeps buildings clear).
    r_min = max(bends.radius[0], max(n_fwd * w + 3.0, n_back * w + 1.0) + 3.0 + 10.0)
    kappa = curvy_profile(rng, rng.uniform(160.0, 260.0), STEP, curvy, (r_min, max(r_min, bends.radius[1])),
                          bends.transition, bends.max_turn)  # fmt: skip
    kappa[-int(25 / STEP) :] = 0.0  # straight into the junction
    pts = integrate_curvature(kappa, STEP)
    heading_in = rng.uniform(-np.pi, np.pi)
    end_dir = pts[-1] - pts[-2]
    pts = (pts - pts[-1]) @ rot2(heading_in - np.arctan2(end_dir[1], end_dir[0])).T
    half = (n_fwd + n_back) * w + 7.0 + corner  # junction centre to each mouth: turn radii of 10-20 m (+ corner)
    mouth = np.zeros(2)  # where the approach ends
    centre = mouth + half * np.array([np.cos(heading_in), np.sin(heading_in)])
    shoulder = 3.0  # a parking strip beside the approach lanes
    arms = {"approach": _build_arm(road, ids, Curve.from_points(pts[::-1]), n_fwd, n_back, w, limit, shoulder)}

    exits = {"straight": 0.0, "left": np.pi / 2, "right": -np.pi / 2}
    if rng.random() < p_three_way:
        exits.pop(rng.choice([k for k in exits if k != turn]))
    for name, rel in exits.items():
        h = heading_in + rel + rng.uniform(-skew, skew)
        start = centre + half * np.array([np.cos(h), np.sin(h)])
        k2 = curvy_profile(rng, 160.0, STEP, 0.3)
        k2[: int(30 / STEP)] = 0.0
        ref = integrate_curvature(k2, STEP, (start[0], start[1], h))
        arms[name] = _build_arm(road, ids, Curve.from_points(ref), n_back, n_fwd, w, limit, 1.0)

    # Connectors from the approach to each exit, the intersection polygon, the stop line.
    app = arms["approach"]
    connectors: dict[str, list[int]] = {}
    for name in exits:
        block = ids()
        pairs = {"straight": list(zip(range(n_fwd), range(n_fwd))), "left": [(0, 0)],
                 "right": [(n_fwd - 1, n_fwd - 1)]}[name]  # fmt: skip
        outs = arms[name].out_lanes
        connectors[name] = [_connect(road, ids, block, app.in_lanes[i], outs[j], limit) for i, j in pairs]
    for name in exits:  # crossing traffic lanes: exit arms' in-lanes into the approach's out-lanes
        if arms[name].in_lanes and app.out_lanes:
            _connect(road, ids, ids(), arms[name].in_lanes[0], app.out_lanes[0], limit)
    mouths = [arm.ref.offset(d)[0] for arm in arms.values() for d in (arm.half_width_in, -arm.half_width_out, 0.0)]
    conn_pts = [road.lanes[c].polygon() for cs in connectors.values() for c in cs]
    road.map_objects.append((ids(), "INTERSECTION", convex_hull(np.concatenate([np.array(mouths), *conn_pts]))))
    road.markings.append((np.stack([app.ref.offset(0.0)[0], app.ref.offset(n_fwd * w)[0]]), "white", 0.5, False))
    signal_xy = app.ref.offset(app.half_width_in + 1.0)[6]  # beside the stop line, right-hand side
    return Junction(road, arms, connectors, centre, (n_fwd, n_back), limit, signal_xy, heading_in + np.pi)


def _build_arm(
    road: RoadMap, ids: Ids, ref: Curve, n_in: int, n_out: int, w: float, limit: float, shoulder: float
) -> Arm:
    """Lanes, roadblocks, markings and sidewalks of one arm (outward reference; right-hand traffic)."""
    arm = Arm(ref, [], [], n_in * w + shoulder, n_out * w + 1.0)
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
            road.add_lane(lane, "LANE")
            lane_ids.append(lane.id)
            if i > 0:  # dashed white between lanes of one direction
                road.markings.append((ref.offset(sign * i * w), "white", 0.15, True))
        edge = sign * (n * w + (shoulder if direction == "in" else 1.0))
        inner = -sign * 1.0 if (n_in == 0 or n_out == 0) else 0.0  # one-way road: a margin on both sides
        road.map_objects.append((block, "ROADBLOCK", strip_polygon(ref.offset(edge), ref.offset(inner))))
        road.markings.append((ref.offset(sign * n * w), "white", 0.15, False))
        road.sidewalks.append(strip_polygon(ref.offset(edge + sign * 3.0), ref.offset(edge)))
        road.roadblocks[block] = lane_ids
        if direction == "in":
            arm.in_lanes = lane_ids
        else:
            arm.out_lanes = lane_ids
    if n_in and n_out:
        road.markings.append((ref.offset(0.12), "yellow", 0.12, False))
        road.markings.append((ref.offset(-0.12), "yellow", 0.12, False))
    elif n_in or n_out:
        road.markings.append((ref.xy, "white", 0.15, False))
    return arm


def _connect(road: RoadMap, ids: Ids, block: int, a_id: int, b_id: int, limit: float) -> int:
    """A lane connector of connector block `block` from the end of lane a_id to the start of lane b_id."""
    a, b = road.lanes[a_id], road.lanes[b_id]
    pts = quintic_connector(a.path.xy[-1], a.path.heading[-1], b.path.xy[0], b.path.heading[0])
    lane = Lane(ids(), Curve.from_points(pts), a.width, block, True, limit)
    road.add_lane(lane, "LANE_CONNECTOR")
    road.roadblocks.setdefault(block, []).append(lane.id)
    return lane.id


def plan_route(rng: np.random.Generator, junction: Junction, turn: str) -> Route:
    """The ego's route: an approach lane from which `turn` is legal (the innermost for a left turn, the outermost
    for a right turn, any for straight on), through its connector to the exit."""
    app = junction.approach
    n_fwd = len(app.in_lanes)
    lane_index = {"left": 0, "right": n_fwd - 1, "straight": int(rng.integers(n_fwd))}[turn]  # always one draw
    lanes = junction.lanes_through(app.in_lanes[lane_index], turn)
    road = junction.road
    stop_s = road.lanes[lanes[0]].path.length
    return Route(lanes, lane_index, road.path_through(lanes), stop_s, [road.lanes[lid].roadblock for lid in lanes])


def scenery(rng: np.random.Generator, arms: dict[str, Arm]) -> list[Scenery]:
    """Buildings and trees beyond the sidewalks (camera and LiDAR context; not annotated, like real maps)."""
    out = []
    for arm in arms.values():
        for sign, width in arm.sides():
            for s in np.arange(rng.uniform(0, 15), arm.ref.length, rng.uniform(14.0, 26.0)):
                p = arm.ref.pose_at(s)
                if s < 25.0:
                    continue  # keep the junction corners open
                depth = rng.uniform(6.0, 14.0)
                off = sign * (max(width, 1.0) + 4.5 + depth / 2 + rng.uniform(0, 3))
                c = p[:2] + off * np.array([-np.sin(p[2]), np.cos(p[2])])
                if rng.random() < 0.3:  # a tree: trunk-sized box with a green crown
                    item = (np.array([c[0], c[1], 2.5, p[2]]), np.array([2.5, 2.5, 5.0]), (40, 110, 40))
                else:
                    color = tuple(int(x) for x in rng.integers(90, 200, 3))
                    size = np.array([rng.uniform(8.0, 16.0), depth, rng.uniform(5.0, 18.0)])
                    item = (np.array([c[0], c[1], size[2] / 2, p[2]]), size, color)
                kappa = float(np.interp(s, arm.ref.s, arm.ref.curvature))
                if kappa * off * (abs(off) + depth / 2) < 0.8 * abs(off):  # not past the centre of a tight bend
                    out.append(item)
    return out
