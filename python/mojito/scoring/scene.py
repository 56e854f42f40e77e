"""`ScoringScene`: everything the NAVSIM PDM scorer needs about one scene, as plain numpy arrays.

A scene comes either from an official NAVSIM metric cache (`mojito.scoring.load_metric_cache`) or is built
directly (synthetic worlds, tests). It is saved in a neutral format, one `.npz` of arrays plus a JSON header
inside it (`save_scene` / `load_scene`): no pickle, nothing executable.

Conventions (those of NAVSIM / nuPlan, `docs/navsim_scoring.md` §0):
- Units: metres, radians, seconds (times in integer microseconds), m/s, m/s².
- Frame: everything is in the GLOBAL (map) frame unless a field says otherwise; headings in radians,
  counter-clockwise from +x.
- Ego state arrays use NAVSIM's 11-float layout `STATE_FIELDS`: x, y, heading of the REAR AXLE (global),
  vx, vy, ax, ay in the ego BODY frame at the rear axle, steering angle, steering rate, yaw rate, yaw
  acceleration.
- Observation steps are 10 Hz, index 0 = the scene's current time t0 (v1 caches: 51 steps = 0 … 5 s,
  v2 caches: 41 steps = 0 … 4 s).
- Object types are nuPlan `TrackedObjectType` values (`OBJECT_TYPES`); map layers are nuPlan
  `SemanticMapLayer` values (`MAP_LAYERS`).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Sequence

import numpy as np

from mojito.npz import NPZ_ERRORS

STATE_FIELDS = (
    "x", "y", "heading", "vx", "vy", "ax", "ay",
    "steering_angle", "steering_rate", "yaw_rate", "yaw_acceleration",
)  # fmt: skip

# nuPlan TrackedObjectType values (EGO never occurs in a scene).
OBJECT_TYPES = {
    "VEHICLE": 0, "PEDESTRIAN": 1, "BICYCLE": 2, "TRAFFIC_CONE": 3,
    "BARRIER": 4, "CZONE_SIGN": 5, "GENERIC_OBJECT": 6, "EGO": 7,
}  # fmt: skip
AGENT_TYPES = (0, 1, 2, 7)  # nuPlan AGENT_TYPES: a collision with these scores NC 0 (others 0.5)

# nuPlan SemanticMapLayer values used by the drivable map.
MAP_LAYERS = {
    "LANE": 0, "INTERSECTION": 1, "ROADBLOCK": 17, "ROADBLOCK_CONNECTOR": 18,
    "LANE_CONNECTOR": 11, "CARPARK_AREA": 15, "DRIVABLE_AREA": 5,
}  # fmt: skip

SCENE_TYPES = {"ORIGINAL": 0, "SYNTHETIC": 1}  # navsim SceneFrameType
FORMAT_VERSION = 1


@dataclass
class PolygonSet:
    """Polygons with holes, flattened: `xy` holds every ring's vertices back to back (no repeated
    closing vertex); ring r is xy[ring_start[r]:ring_start[r+1]]; polygon p owns rings
    poly_ring_start[p] … poly_ring_start[p+1]−1, the first being its exterior, the rest holes."""

    xy: np.ndarray  # (V, 2) float64, metres, global frame
    ring_start: np.ndarray  # (R + 1,) int64
    poly_ring_start: np.ndarray  # (P + 1,) int64

    def __len__(self) -> int:
        return len(self.poly_ring_start) - 1

    @classmethod
    def empty(cls) -> PolygonSet:
        return cls(np.zeros((0, 2)), np.zeros(1, np.int64), np.zeros(1, np.int64))

    @classmethod
    def from_list(cls, polygons: Sequence) -> PolygonSet:
        """From a list whose items are an exterior (K, 2) array, or (exterior, [holes...])."""
        xy, ring_start, poly_ring_start = [], [0], [0]
        for poly in polygons:
            rings = [poly[0], *poly[1]] if isinstance(poly, tuple) else [poly]
            for ring in rings:
                ring = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
                if len(ring) > 1 and np.array_equal(ring[0], ring[-1]):
                    ring = ring[:-1]  # drop the closing vertex
                if len(ring) < 3:
                    raise ValueError(f"a polygon ring needs at least 3 distinct vertices, got {len(ring)}")
                xy.append(ring)
                ring_start.append(ring_start[-1] + len(ring))
            poly_ring_start.append(poly_ring_start[-1] + len(rings))
        return cls(
            np.concatenate(xy) if xy else np.zeros((0, 2)),
            np.asarray(ring_start, np.int64),
            np.asarray(poly_ring_start, np.int64),
        )

    def exterior(self, p: int) -> np.ndarray:
        """Exterior ring of polygon p, (K, 2)."""
        r = self.poly_ring_start[p]
        return self.xy[self.ring_start[r] : self.ring_start[r + 1]]

    def validate(self, name: str) -> None:
        self.xy = np.ascontiguousarray(self.xy, dtype=np.float64)
        self.ring_start = np.ascontiguousarray(self.ring_start, dtype=np.int64)
        self.poly_ring_start = np.ascontiguousarray(self.poly_ring_start, dtype=np.int64)
        if self.xy.ndim != 2 or self.xy.shape[1] != 2:
            raise ValueError(f"{name}.xy must be (V, 2), got {self.xy.shape}")
        if not np.isfinite(self.xy).all():
            raise ValueError(f"{name}.xy holds non-finite coordinates")
        rs, ps = self.ring_start, self.poly_ring_start
        if rs[0] != 0 or rs[-1] != len(self.xy) or (_diff(rs) < 3).any():
            raise ValueError(f"{name}.ring_start must run from 0 to {len(self.xy)} with rings of >= 3 vertices")
        if ps[0] != 0 or ps[-1] != len(rs) - 1 or (_diff(ps) < 1).any():
            raise ValueError(f"{name}.poly_ring_start must run from 0 to {len(rs) - 1}, one ring or more each")


def box_corners(pose: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Corners FL, RL, RR, FR (M, 4, 2) of boxes with centre pose (M, 3) and (length, width) (M, 2),
    in nuPlan's OrientedBox order and arithmetic."""
    pose = np.asarray(pose, np.float64).reshape(-1, 3)
    size = np.asarray(size, np.float64).reshape(-1, 2)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    hl, hw = size[:, 0] / 2.0, size[:, 1] / 2.0
    fx, fy = c * hl, s * hl  # half length along the heading
    lx, ly = -s * hw, c * hw  # half width to the left
    x, y = pose[:, 0], pose[:, 1]
    return np.stack(
        [
            np.stack([x + fx + lx, y + fy + ly], -1),
            np.stack([x - fx + lx, y - fy + ly], -1),
            np.stack([x - fx - lx, y - fy - ly], -1),
            np.stack([x + fx - lx, y + fy - ly], -1),
        ],
        axis=1,
    )


@dataclass
class ScoringScene:
    """One scene for the PDM scorer (fields stable; new optional fields may be added at the end)."""

    # --- identity ---
    token: str  # scene token (the initial frame's token)
    log_name: str  # log the scene comes from ("" if unknown); EC pairs frames of one log
    timepoint_us: int  # time of the initial ego state, integer microseconds
    version: str  # "v1" (NAVSIM v1.1 cache: 51 steps) or "v2" (v2.x cache: 41 steps, red lights, history)
    scene_type: int  # SCENE_TYPES: 0 ORIGINAL, 1 SYNTHETIC (the v2 human filter runs on ORIGINAL only)

    # --- ego ---
    ego_state: np.ndarray  # (11,) initial ego state, STATE_FIELDS layout (steering/yaw terms usually 0)

    # --- PDM-Closed reference (EP normaliser; re-simulated by the scorer) ---
    pdm_states: np.ndarray  # (N, 11) PDM-Closed trajectory states, STATE_FIELDS layout, 10 Hz
    pdm_times_us: np.ndarray  # (N,) int64 time of each PDM-Closed state, microseconds (pdm_times_us[0] = t0)

    # --- tracked objects: a track table and a per-step box table ---
    track_tokens: list[str]  # (A,) track tokens
    track_types: np.ndarray  # (A,) int8 OBJECT_TYPES value
    track_is_agent: np.ndarray  # (A,) bool: nuPlan Agent (moving class) vs StaticObject
    track_velocity: np.ndarray  # (A, 2) global-frame velocity of the track's FIRST occurrence (NC typing)
    box_step: np.ndarray  # (M,) int32 observation step (10 Hz index) of each box, ascending
    box_track: np.ndarray  # (M,) int32 index into the track table
    box_pose: np.ndarray  # (M, 3) box centre x, y, heading (global)
    box_size: np.ndarray  # (M, 2) box length, width
    box_velocity: np.ndarray  # (M, 2) global-frame velocity at that step (informational)
    box_corners: np.ndarray  # (M, 4, 2) polygon corners FL, RL, RR, FR as scored (from the cache's WKB)
    num_steps: int  # observation steps (51 v1, 41 v2)

    # --- map ---
    map_polygons: PolygonSet  # drivable-map polygons (holes allowed)
    map_layers: np.ndarray  # (P,) int8 MAP_LAYERS value per polygon
    map_ids: list[str]  # (P,) map object id per polygon
    route_lane_ids: list[str]  # ids of on-route lanes / lane connectors
    centerline: np.ndarray  # (C, 3) centerline poses x, y, heading (duplicates at lane joins allowed)

    # --- traffic lights: red-light polygons per step (v2 caches; empty for v1) ---
    red_light_step: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # (L,) step of each
    red_light_ids: list[str] = field(default_factory=list)  # (L,) lane-connector id of each red polygon
    red_light_polygons: PolygonSet = field(default_factory=PolygonSet.empty)  # (L polygons)

    # --- human (v2) ---
    human_trajectory: np.ndarray | None = None  # (8, 3) logged future poses at 0.5 s, rear-axle frame of t0
    past_states: np.ndarray | None = None  # (H, 11) logged past ego states (t−1.5 … 0 s), STATE_FIELDS
    past_times_us: np.ndarray | None = None  # (H,) int64 their times, microseconds

    # --- map metadata (informational) ---
    map_name: str = ""
    human_interval: float = 0.5  # s between human_trajectory poses

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Coerces dtypes and checks shapes/consistency; raises ValueError naming the bad field."""
        if self.version not in ("v1", "v2"):
            raise ValueError(f"version must be 'v1' or 'v2', got {self.version!r}")
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        self.ego_state = f64(self.ego_state)
        _shape(self.ego_state, (11,), "ego_state")
        self.pdm_states = f64(self.pdm_states)
        self.pdm_times_us = np.ascontiguousarray(self.pdm_times_us, dtype=np.int64)
        _shape(self.pdm_states, (None, 11), "pdm_states")
        if len(self.pdm_states) < 2 or len(self.pdm_times_us) != len(self.pdm_states):
            raise ValueError("pdm_states needs >= 2 states and one time per state")
        if (_diff(self.pdm_times_us) <= 0).any():
            raise ValueError("pdm_times_us must increase strictly")
        a = len(self.track_tokens)
        self.track_tokens = [str(t) for t in self.track_tokens]
        self.track_types = np.ascontiguousarray(self.track_types, dtype=np.int8)
        self.track_is_agent = np.ascontiguousarray(self.track_is_agent, dtype=bool)
        self.track_velocity = f64(self.track_velocity).reshape(-1, 2)
        for name in ("track_types", "track_is_agent", "track_velocity"):
            if len(getattr(self, name)) != a:
                raise ValueError(f"{name} must have one row per track ({a})")
        self.box_step = np.ascontiguousarray(self.box_step, dtype=np.int32)
        self.box_track = np.ascontiguousarray(self.box_track, dtype=np.int32)
        m = len(self.box_step)
        self.box_pose = f64(self.box_pose).reshape(-1, 3)
        self.box_size = f64(self.box_size).reshape(-1, 2)
        self.box_velocity = f64(self.box_velocity).reshape(-1, 2)
        self.box_corners = f64(self.box_corners).reshape(-1, 4, 2)
        for name in ("box_track", "box_pose", "box_size", "box_velocity", "box_corners"):
            if len(getattr(self, name)) != m:
                raise ValueError(f"{name} must have one row per box ({m})")
        if m and (self.box_track.min() < 0 or self.box_track.max() >= a):
            raise ValueError("box_track indexes outside the track table")
        if m and (self.box_step.min() < 0 or self.box_step.max() >= self.num_steps or (_diff(self.box_step) < 0).any()):
            raise ValueError(f"box_step must be ascending within [0, {self.num_steps})")
        for name in ("ego_state", "pdm_states", "track_velocity", "box_corners", "box_pose"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name} holds non-finite values")
        self.map_polygons.validate("map_polygons")
        self.map_layers = np.ascontiguousarray(self.map_layers, dtype=np.int8)
        self.map_ids = [str(t) for t in self.map_ids]
        if len(self.map_layers) != len(self.map_polygons) or len(self.map_ids) != len(self.map_polygons):
            raise ValueError("map_layers and map_ids need one entry per map polygon")
        self.route_lane_ids = [str(t) for t in self.route_lane_ids]
        self.centerline = f64(self.centerline)
        _shape(self.centerline, (None, 3), "centerline")
        if len(self.centerline) < 2 or not np.isfinite(self.centerline).all():
            raise ValueError("centerline needs at least 2 finite poses")
        self.red_light_step = np.ascontiguousarray(self.red_light_step, dtype=np.int32)
        self.red_light_ids = [str(t) for t in self.red_light_ids]
        self.red_light_polygons.validate("red_light_polygons")
        if not (len(self.red_light_step) == len(self.red_light_ids) == len(self.red_light_polygons)):
            raise ValueError("red_light_step, red_light_ids and red_light_polygons must have equal length")
        if self.human_trajectory is not None:
            self.human_trajectory = f64(self.human_trajectory)
            _shape(self.human_trajectory, (None, 3), "human_trajectory")
            if not np.isfinite(self.human_trajectory).all():
                raise ValueError("human_trajectory holds non-finite values")
        if (self.past_states is None) != (self.past_times_us is None):
            raise ValueError("past_states and past_times_us go together")
        if self.past_states is not None:
            self.past_states = f64(self.past_states)
            self.past_times_us = np.ascontiguousarray(self.past_times_us, dtype=np.int64)
            _shape(self.past_states, (None, 11), "past_states")
            if len(self.past_times_us) != len(self.past_states) or len(self.past_states) < 2:
                raise ValueError("past_states needs >= 2 states and one time per state")
            if not np.isfinite(self.past_states).all() or (_diff(self.past_times_us) <= 0).any():
                raise ValueError("past_states must be finite with strictly increasing times")

    @classmethod
    def from_boxes(
        cls, *, box_step, box_track, box_pose, box_size, box_velocity, track_types, track_tokens, **kwargs
    ) -> ScoringScene:
        """Builds a scene from box poses/sizes (corners computed; first-occurrence velocity per track)."""
        box_step = np.asarray(box_step, np.int32)
        box_track = np.asarray(box_track, np.int32)
        box_velocity = np.asarray(box_velocity, np.float64).reshape(-1, 2)
        order = np.argsort(box_step, kind="stable")
        box_step, box_track, box_velocity = box_step[order], box_track[order], box_velocity[order]
        box_pose = np.asarray(box_pose, np.float64).reshape(-1, 3)[order]
        box_size = np.asarray(box_size, np.float64).reshape(-1, 2)[order]
        track_types = np.asarray(track_types, np.int8)
        velocity = np.zeros((len(track_tokens), 2))
        seen = np.zeros(len(track_tokens), bool)
        for i, t in enumerate(box_track):
            if not seen[t]:
                seen[t], velocity[t] = True, box_velocity[i]
        kwargs.setdefault("track_is_agent", np.isin(track_types, AGENT_TYPES))
        return cls(
            track_tokens=list(track_tokens), track_types=track_types, track_velocity=velocity,
            box_step=box_step, box_track=box_track, box_pose=box_pose, box_size=box_size,
            box_velocity=box_velocity, box_corners=box_corners(box_pose, box_size), **kwargs,
        )  # fmt: skip


def _diff(a: np.ndarray) -> np.ndarray:
    """np.diff of a 1-D array (the same subtraction, without np.diff's Python-level argument handling)."""
    return a[1:] - a[:-1]


def _shape(a: np.ndarray, shape: tuple, name: str) -> None:
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        raise ValueError(f"{name} must have shape {tuple('N' if s is None else s for s in shape)}, got {a.shape}")


_POLYGON_FIELDS = ("map_polygons", "red_light_polygons")
_STRING_LIST_FIELDS = ("track_tokens", "map_ids", "route_lane_ids", "red_light_ids")
_SCALAR_FIELDS = (
    "token", "log_name", "timepoint_us", "version", "scene_type", "num_steps", "map_name", "human_interval",
)  # fmt: skip


def save_scene(scene: ScoringScene, path: str | Path | io.IOBase) -> None:
    """Writes a scene as an uncompressed .npz: numeric arrays plus a JSON header (strings, scalars)."""
    header: dict = {"format": "mojito.ScoringScene", "format_version": FORMAT_VERSION}
    arrays: dict[str, np.ndarray] = {}
    for f in fields(scene):
        value = getattr(scene, f.name)
        if f.name in _SCALAR_FIELDS:
            header[f.name] = value
        elif f.name in _STRING_LIST_FIELDS:
            header[f.name] = list(value)
        elif f.name in _POLYGON_FIELDS:
            for part in ("xy", "ring_start", "poly_ring_start"):
                arrays[f"{f.name}.{part}"] = getattr(value, part)
        elif value is not None:
            arrays[f.name] = np.asarray(value)
    arrays["header.json"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    if hasattr(path, "write"):
        np.savez(path, **arrays)
        return
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def load_scene(path: str | Path | io.IOBase) -> ScoringScene:
    """Reads a scene written by `save_scene` (never unpickles: allow_pickle=False)."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except NPZ_ERRORS as err:
        raise ValueError(f"{path}: not a readable scene file ({type(err).__name__}: {err})") from err
    if "header.json" not in data:
        raise ValueError(f"{path}: not a mojito scene file (no header)")
    try:
        header = json.loads(data.pop("header.json").tobytes().decode())
    except ValueError as err:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise ValueError(f"{path}: the scene header is not JSON ({err})") from err
    if not isinstance(header, dict) or header.get("format") != "mojito.ScoringScene":
        raise ValueError(f"{path}: not a mojito scene file")
    version = header.get("format_version", 0)
    if type(version) is not int:
        raise ValueError(f"{path}: format_version must be an integer, got {version!r}")
    if version > FORMAT_VERSION:
        raise ValueError(f"{path}: scene format {version} is newer than this reader")
    kwargs = {k: header[k] for k in (*_SCALAR_FIELDS, *_STRING_LIST_FIELDS) if k in header}
    for name in _POLYGON_FIELDS:
        parts = [data.pop(f"{name}.{p}", None) for p in ("xy", "ring_start", "poly_ring_start")]
        if all(p is not None for p in parts):
            kwargs[name] = PolygonSet(*parts)
    known = {f.name for f in fields(ScoringScene)}
    kwargs.update({k: v for k, v in data.items() if k in known})
    try:
        return ScoringScene(**kwargs)
    except (TypeError, AttributeError, IndexError, OverflowError) as err:  # fields of the wrong kind
        raise ValueError(f"{path}: malformed scene file ({type(err).__name__}: {err})") from err


def scene_to_bytes(scene: ScoringScene) -> bytes:
    """The `save_scene` bytes in memory (for tests and transport)."""
    buf = io.BytesIO()
    save_scene(scene, buf)
    return buf.getvalue()
