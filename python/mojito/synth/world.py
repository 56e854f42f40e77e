"""A procedural driving world: a junction map, traffic, pedestrians, traffic lights and an expert ego.

One log is one approach road (straight and curved, 1-3 lanes each way) into a 3- or 4-arm junction with a
traffic light, and the exits beyond it (`mojito.synth.roads`). Vehicles, pedestrians and static objects are
placed on it (`mojito.synth.traffic`) and simulated at 10 Hz with IDM, the ego included, which makes the ego
an expert driver (`mojito.synth.simulation`). `make_world` composes the three. `WorldConfig()` is world v1;
`WorldConfig.v2()` is calibrated so that, as on real roads, the ego status predicts little of the future.

Frames: global map frame; the ego pose is its rear axle (NAVSIM), other agents' poses are box centres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mojito.geometry import wrap_angle
from mojito.synth.curves import Curve
from mojito.synth.roads import Bends, Ids, Lane, Marking, Scenery, build_junction, plan_route, scenery
from mojito.synth.simulation import simulate
from mojito.synth.traffic import Events, Light, Track, place_traffic

FRAME_STEPS = 5  # simulation steps per 2 Hz log frame
TURNS = ("left", "straight", "right")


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
    # World v2's knobs. Their defaults are v1's, and v2's draws come from a generator of their own, so a v1
    # world is written byte for byte as before.
    bends: Bends = field(default_factory=Bends)  # the approach road's arcs
    junction_skew: float = 0.12  # rad, how far each exit may lie off square
    corner: tuple[float, float] = (0.0, 0.0)  # m, the junction drawn this much larger (wider, varied turn radii)
    events: Events = field(default_factory=Events)  # drivers who differ, blocked lanes, halts, lights

    @classmethod
    def v2(cls, **overrides) -> "WorldConfig":
        """World v2: the ego status predicts about as little of the future as on real roads (the reasons for each
        knob: benchmarks/RESULTS.md, "world v2")."""
        knobs = dict(p_lead=0.8, p_stalled=0.0, p_crossing=0.7, curvy=0.9,
                     bends=Bends(radius=(25.0, 200.0), transition=(5.0, 20.0), max_turn=1.6),
                     junction_skew=0.4, corner=(0.0, 10.0),
                     events=Events(drivers=True, p_blocked=0.5, p_halt=0.35, red_decel=(1.2, 2.4), p_queued=0.25))
        return cls(**{**knobs, **overrides})

    @classmethod
    def version(cls, name: str, **overrides) -> "WorldConfig":
        """The world of a version name: "v2" (what every command writes unless told) or "v1" (the earlier one)."""
        if name not in WORLD_VERSIONS:
            raise ValueError(f"world version must be one of {WORLD_VERSIONS}, got {name!r}")
        return cls.v2(**overrides) if name == "v2" else cls(**overrides)


WORLD_VERSIONS = ("v2", "v1")


@dataclass
class World:
    """One synthetic log: its map, its traffic over T steps, and the expert ego."""

    name: str
    seed: int
    lanes: dict[int, Lane]
    roadblocks: dict[int, list[int]]  # roadblock / roadblock-connector id -> lane ids
    map_objects: list[tuple[int, str, np.ndarray]]  # (id, layer, polygon) of the drivable map
    markings: list[Marking]  # (polyline, colour name, width m, dashed)
    sidewalks: list[np.ndarray]  # polygons (not drivable)
    crosswalks: list[np.ndarray]  # (2, 2) ends of each crossing, painted as zebra stripes
    tracks: list[Track]
    scenery: list[Scenery]  # (centre xyz+yaw (4,), lwh, colour)
    lights: list[Light]
    route_roadblocks: list[int]
    route_path: Curve  # the route's lane centrelines (the scorer's centreline)
    ego_path: Curve  # rear-axle path: the route, or the route with a detour around a blocked lane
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


def make_world(seed: int, index: int = 0, cfg: WorldConfig | None = None, turn: str | None = None) -> World:
    """The log `index` of a world seeded by `seed`; `turn` forces "left"/"straight"/"right" at the junction.

    Every random draw comes from one generator in a fixed order (map, route, traffic, scenery), so the log
    is a pure function of (seed, index, cfg, turn)."""
    cfg = cfg or WorldConfig()
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    extra = np.random.default_rng(np.random.SeedSequence([seed, index, 2]))  # world v2's draws
    turn = turn or TURNS[(seed + index) % 3]  # every turn occurs, evenly
    junction = build_junction(rng, Ids(100_000 + 1000 * index), turn, cfg.lane_width, cfg.speed_limit, cfg.curvy,
                              cfg.p_three_way, cfg.bends, cfg.junction_skew, float(extra.uniform(*cfg.corner)))
    route = plan_route(rng, junction, turn)
    steps = (cfg.num_frames - 1) * FRAME_STEPS + 1
    traffic = place_traffic(rng, junction, route, steps, cfg.p_lead, cfg.p_stalled, cfg.p_crossing, cfg.events, extra)
    ego_path, ego_s, ego_v, ego_a = simulate(traffic, steps, cfg.lat_accel)
    buildings = scenery(rng, junction.arms)
    light = Light([c for cs in junction.connectors.values() for c in cs], traffic.signal.red, junction.signal_xy,
                  junction.signal_yaw)  # fmt: skip
    road = junction.road
    return World(
        name=f"synth-{seed:04d}-{index:04d}",
        seed=seed,
        lanes=road.lanes,
        roadblocks=road.roadblocks,
        map_objects=road.map_objects,
        markings=road.markings,
        sidewalks=road.sidewalks,
        crosswalks=road.crosswalks,
        tracks=traffic.tracks,
        scenery=buildings,
        lights=[light],
        route_roadblocks=route.roadblocks,
        route_path=route.path,
        ego_path=ego_path,
        ego_s=ego_s,
        ego_v=ego_v,
        ego_a=ego_a,
        speed_limit=junction.speed_limit,
        info={
            "turn": turn,
            "light": traffic.signal.mode,
            "lanes": junction.lanes_each_way,
            "stop_s": traffic.signal.stop_s,  # on ego_path
            "route_connector_block": route.roadblocks[1],
            "junction": junction.centre,
            "ego_lanes": route.lanes,
        },
    )
