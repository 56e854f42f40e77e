"""Reading official NAVSIM metric caches without nuPlan or NAVSIM: a restricted unpickler.

A metric cache is `lzma.compress(pickle.dumps(MetricCache))` (`navsim_scoring.md` §8). A pickle is a
program; this reader runs it with a `find_class` that knows exactly the classes these files contain and
maps each to an inert record (`_Record`: attributes only, no behaviour), a handful of numpy reconstructors,
and a WKB parser standing in for `shapely.io.from_wkb`. Any other global is refused with `UnsafeCacheError`.
The records are then converted to a `ScoringScene` of numpy arrays.
"""

from __future__ import annotations

import csv
import lzma
import math
import pickle
import struct
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from mojito.scoring.scene import PolygonSet, ScoringScene


class UnsafeCacheError(pickle.UnpicklingError, ValueError):
    """The pickle names a global that a NAVSIM metric cache never contains."""


class _Record(dict):
    """An inert stand-in for a nuPlan / NAVSIM object pickled as NEWOBJ + BUILD with a `__dict__` state:
    a dict of its attributes. NEWOBJ runs `dict.__new__` and BUILD `dict.update` (a C method found as
    `__setstate__`): no Python code runs per object and no attribute is set through `setattr`."""

    __slots__ = ()
    __setstate__ = dict.update

    def __reduce__(self):  # never re-pickled
        raise TypeError("cache records cannot be pickled")


class _SlotRecord(list):
    """Stand-in for a `__slots__` class (StateSE2, StateVector2D, TimePoint), whose BUILD state is
    `(None, {slot: value})`: `list.extend` (as `__setstate__`, in C) keeps it as `[None, slots]`."""

    __slots__ = ()
    __setstate__ = list.extend

    def __reduce__(self):  # never re-pickled
        raise TypeError("cache records cannot be pickled")


class _Reduced:
    """Stand-in for a class the pickle calls with arguments (REDUCE): the arguments are kept."""

    __slots__ = ("_args",)

    def __init__(self, *args: Any) -> None:
        self._args = args

    def __reduce__(self):  # never re-pickled
        raise TypeError("cache records cannot be pickled")


class _Enum(_Reduced):
    """Stand-in for an enum member pickled as Class(value)."""

    __slots__ = ()

    @property
    def value(self) -> Any:
        return self._args[0]


# Every nuPlan / NAVSIM class a v1.1 or v2.x metric cache holds (navsim_vectors/README.md, "What a reader
# must handle"). NEWOBJ classes become _Record subclasses (_SlotRecord for the `__slots__` classes), REDUCE
# classes _Reduced, enums _Enum.
_NEWOBJ = {
    "navsim.common.dataclasses": ["Trajectory"],
    "navsim.planning.metric_caching.metric_cache": ["MapParameters", "MetricCache"],
    "navsim.planning.simulation.planner.pdm_planner.observation.pdm_observation": ["PDMObservation"],
    "nuplan.common.actor_state.agent": ["Agent"],
    "nuplan.common.actor_state.car_footprint": ["CarFootprint"],
    "nuplan.common.actor_state.dynamic_car_state": ["DynamicCarState"],
    "nuplan.common.actor_state.ego_state": ["EgoState"],
    "nuplan.common.actor_state.oriented_box": ["OrientedBox"],
    "nuplan.common.actor_state.scene_object": ["SceneObjectMetadata"],
    "nuplan.common.actor_state.static_object": ["StaticObject"],
    "nuplan.common.actor_state.tracked_objects": ["TrackedObjects"],
    "nuplan.planning.simulation.observation.observation_type": ["DetectionsTracks"],
    "nuplan.planning.simulation.trajectory.trajectory_sampling": ["TrajectorySampling"],
}
_SLOTS = {
    "nuplan.common.actor_state.state_representation": ["StateSE2", "StateVector2D", "TimePoint"],
}
_REDUCE = {
    "navsim.planning.simulation.planner.pdm_planner.observation.pdm_occupancy_map": [
        "PDMDrivableMap",
        "PDMOccupancyMap",
    ],
    "navsim.planning.simulation.planner.pdm_planner.utils.pdm_path": ["PDMPath"],
    "nuplan.common.actor_state.vehicle_parameters": ["VehicleParameters"],
    "nuplan.planning.simulation.trajectory.interpolated_trajectory": ["InterpolatedTrajectory"],
}
_ENUMS = {
    "navsim.common.enums": ["SceneFrameType"],
    "nuplan.common.actor_state.tracked_objects_types": ["TrackedObjectType"],
    "nuplan.common.maps.maps_datatypes": ["SemanticMapLayer"],
}


def _make_classes() -> dict[tuple[str, str], Any]:
    table: dict[tuple[str, str], Any] = {}
    groups = ((_NEWOBJ, _Record), (_SLOTS, _SlotRecord), (_REDUCE, _Reduced), (_ENUMS, _Enum))
    for group, base in groups:
        for module, names in group.items():
            for name in names:
                table[(module, name)] = type(name, (base,), {"__slots__": (), "__module__": "mojito.scoring.cache"})
    return table


class _Wkb(bytes):
    """A polygon's WKB, parsed lazily (most polygons are boxes, parsed in one batch later)."""

    __slots__ = ()


def _from_wkb(data: bytes) -> _Wkb:
    if not isinstance(data, (bytes, bytearray)):
        raise UnsafeCacheError("shapely.io.from_wkb called with a non-bytes argument")
    return _Wkb(data)


def _posix_path(*parts: str) -> str:
    if not all(isinstance(p, str) for p in parts):
        raise UnsafeCacheError("pathlib.PosixPath called with non-string parts")
    return "/".join(parts)


class _LazyArray:
    """A numpy array pickled by value (numpy's `_frombuffer(buffer, dtype, shape, order)`), built only when
    read through `np.asarray`. A cache holds hundreds of 2-float `StateVector2D._array`s that the conversion
    never reads (it takes `_x` / `_y`); building each as an ndarray was about a fifth of a v2 file's
    unpickling time."""

    __slots__ = ("_args",)
    _build: Any = None  # numpy's _frombuffer, set with the unpickler's table

    def __init__(self, *args: Any) -> None:
        self._args = args

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        a = _LazyArray._build(*self._args)
        return a if dtype is None else a.astype(dtype, copy=False)

    def __reduce__(self):  # never re-pickled
        raise TypeError("cache records cannot be pickled")


def _numpy_globals() -> dict[tuple[str, str], Any]:
    try:  # numpy >= 2 (numpy.core is a deprecated alias there)
        from numpy._core import multiarray, numeric
    except ImportError:  # numpy 1.x
        from numpy.core import multiarray, numeric  # type: ignore[no-redef]

    table: dict[tuple[str, str], Any] = {}
    for core in ("numpy.core", "numpy._core"):
        table[(f"{core}.multiarray", "scalar")] = multiarray.scalar
        table[(f"{core}.multiarray", "_reconstruct")] = multiarray._reconstruct
        table[(f"{core}.numeric", "_frombuffer")] = _LazyArray
    _LazyArray._build = numeric._frombuffer
    table[("numpy", "dtype")] = np.dtype
    table[("numpy", "ndarray")] = np.ndarray
    return table


class _ReconstructedArray:
    """Stand-in for numpy's `_reconstruct(ndarray, (0,), b'b')` + BUILD `(1, shape, dtype, fortran, data)`
    (the object arrays of occupancy-map geometries). numpy's own `ndarray.__setstate__` trusts the state:
    an object array whose shape disagrees with its list of objects crashes the process (seen fuzzing
    real caches). Here the state is checked first, then kept as a plain list (object dtype, what the
    conversion iterates) or a checked ndarray (numeric dtypes)."""

    __slots__ = ("_value",)

    def __init__(self, *args: Any) -> None:
        self._value: Any = None

    def __setstate__(self, state: Any) -> None:
        if type(state) is tuple and len(state) == 5:  # fast path: a 1-D object array, what caches hold
            _, shape, dtype, fortran, data = state
            if (
                type(shape) is tuple and len(shape) == 1 and type(data) is list and type(shape[0]) is int
                and shape[0] == len(data) and type(fortran) is bool and isinstance(dtype, np.dtype)
                and dtype.kind == "O"
            ):  # fmt: skip
                self._value = data
                return
        if not (isinstance(state, tuple) and len(state) == 5):
            raise UnsafeCacheError("a numpy array state is not (version, shape, dtype, fortran, data)")
        _, shape, dtype, fortran, data = state
        if not (isinstance(shape, tuple) and all(type(n) is int and n >= 0 for n in shape)):
            raise UnsafeCacheError(f"a numpy array state has the shape {shape!r}")
        if not isinstance(dtype, np.dtype) or type(fortran) is not bool:
            raise UnsafeCacheError("a numpy array state has no dtype")
        size = math.prod(shape)
        if dtype.hasobject:
            if dtype != np.dtype(object) or type(data) is not list or len(data) != size or len(shape) > 1:
                raise UnsafeCacheError("an object array state does not hold one object per element")
            self._value = data
            return
        if not isinstance(data, (bytes, bytearray)) or len(data) != size * dtype.itemsize:
            raise UnsafeCacheError("a numpy array state does not hold its elements' bytes")
        self._value = np.frombuffer(bytearray(data), dtype=dtype).reshape(shape, order="F" if fortran else "C")

    def __iter__(self) -> Iterator[Any]:
        return iter(self._value if self._value is not None else ())

    def __len__(self) -> int:
        return len(self._value) if self._value is not None else 0

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return np.asarray(self._value if self._value is not None else [], dtype=dtype)

    def __reduce__(self):  # never re-pickled
        raise TypeError("cache records cannot be pickled")


class _CacheUnpickler(pickle.Unpickler):
    _classes: dict[tuple[str, str], Any] = {}

    def find_class(self, module: str, name: str) -> Any:
        try:
            return self._classes[(module, name)]
        except KeyError:
            raise UnsafeCacheError(
                f"refusing to load {module}.{name}: not a class of a NAVSIM metric cache (a pickle is code)"
            ) from None


def _init_unpickler() -> None:
    if not _CacheUnpickler._classes:
        table = _make_classes()
        table.update(_numpy_globals())
        for core in ("numpy.core", "numpy._core"):  # (the submission reader keeps numpy's own)
            table[(f"{core}.multiarray", "_reconstruct")] = _ReconstructedArray
        table[("shapely.io", "from_wkb")] = _from_wkb
        table[("shapely.wkb", "loads")] = _from_wkb
        table[("pathlib", "PosixPath")] = _posix_path
        _CacheUnpickler._classes = table


def _unpickle(raw: bytes) -> Any:
    import gc
    import io

    _init_unpickler()
    # a cache is some 10^4 small objects that all stay alive: the cyclic collector's passes over them while
    # they are created (about 5 % of a v2 file's load in instructions) find nothing, so it pauses meanwhile
    # (re-enabled only if it was on: nested or concurrent loads leave it as they found it)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _CacheUnpickler(io.BytesIO(raw)).load()
    finally:
        if was_enabled:
            gc.enable()


# --------------------------------------------------------------------------------------------------------
# WKB (ISO, polygons only)
# --------------------------------------------------------------------------------------------------------

_BOX_WKB_LEN = 1 + 4 + 4 + 4 + 5 * 16  # one ring of 5 points (4 corners + closing vertex)


_D2 = struct.Struct("<2d")
_D2_BE = struct.Struct(">2d")
_U32 = struct.Struct("<I")
_U32_BE = struct.Struct(">I")


def _parse_polygon_wkb(data: bytes) -> list[np.ndarray]:
    """Rings (open, (K, 2)) of one WKB Polygon."""
    return [
        np.frombuffer(data, dtype="<f8" if little else ">f8", count=2 * k, offset=off).reshape(k, 2)
        for little, off, k, _ in _polygon_rings(data)
    ]


def _polygon_rings(data: Any) -> list[tuple[bool, int, int, int]]:
    """(little-endian, byte offset, open vertex count, stored vertex count) of each ring of one WKB
    Polygon; the closing vertex (a last vertex equal to the first) is not counted in the open count."""
    if not isinstance(data, (bytes, bytearray)):
        raise ValueError(f"a WKB polygon is {type(data).__name__}, not bytes")
    if len(data) < 9:
        raise ValueError("truncated WKB polygon")
    little = data[0] == 1
    u32, d2 = (_U32, _D2) if little else (_U32_BE, _D2_BE)
    (gtype,) = u32.unpack_from(data, 1)
    if gtype != 3:
        raise ValueError(f"WKB geometry type {gtype} is not a Polygon")
    (nrings,) = u32.unpack_from(data, 5)
    off, rings, size = 9, [], len(data)
    for _ in range(nrings):
        if off + 4 > size:
            raise ValueError("truncated WKB polygon")
        (npts,) = u32.unpack_from(data, off)
        off += 4
        if off + 16 * npts > size:
            raise ValueError("truncated WKB polygon")
        k = npts
        if npts > 1 and d2.unpack_from(data, off) == d2.unpack_from(data, off + 16 * (npts - 1)):
            k -= 1  # the closing vertex (compared as floats, as np.array_equal does)
        rings.append((little, off, k, npts))
        off += 16 * npts
    return rings


def _polygon_set(wkbs: list) -> PolygonSet:
    """A `PolygonSet` of WKB polygons in one pass: the same vertices, ring and polygon starts (and the same
    errors) as `PolygonSet.from_list` of the parsed rings, with one numpy call for all coordinates."""
    chunks: list[bytes] = []
    ring_start, poly_ring_start = [0], [0]
    n = 0
    for w in wkbs:
        rings = _polygon_rings(w)
        if not rings:
            raise ValueError("a WKB polygon has no rings")
        for little, off, k, _ in rings:
            d2 = _D2 if little else _D2_BE
            if k > 1 and d2.unpack_from(w, off) == d2.unpack_from(w, off + 16 * (k - 1)):
                k -= 1  # PolygonSet.from_list drops a (second) repeated closing vertex too
            if k < 3:
                raise ValueError(f"a polygon ring needs at least 3 distinct vertices, got {k}")
            part = bytes(w[off : off + 16 * k])
            chunks.append(part if little else np.frombuffer(part, ">f8").astype("<f8").tobytes())
            n += k
            ring_start.append(n)
        poly_ring_start.append(len(ring_start) - 1)
    xy = np.frombuffer(bytearray(b"".join(chunks)), dtype="<f8").reshape(-1, 2) if chunks else np.zeros((0, 2))
    return PolygonSet(xy, np.asarray(ring_start, np.int64), np.asarray(poly_ring_start, np.int64))


def _box_corners_from_wkb(wkbs: list[bytes]) -> np.ndarray:
    """Corners (M, 4, 2) of M box polygons, batch-parsed when all are little-endian 5-point rings."""
    if not wkbs:
        return np.zeros((0, 4, 2))
    blob = b"".join(wkbs)
    if len(blob) == _BOX_WKB_LEN * len(wkbs):
        rows = np.frombuffer(blob, dtype=np.uint8).reshape(len(wkbs), _BOX_WKB_LEN)
        head = rows[:, :13]
        expected = np.frombuffer(b"\x01\x03\x00\x00\x00\x01\x00\x00\x00\x05\x00\x00\x00", np.uint8)
        if np.all(head == expected):
            pts = rows[:, 13:].copy().view("<f8").reshape(len(wkbs), 5, 2)
            return np.ascontiguousarray(pts[:, :4])
    out = np.empty((len(wkbs), 4, 2))
    for i, w in enumerate(wkbs):
        rings = _parse_polygon_wkb(w)
        if len(rings) != 1 or len(rings[0]) != 4:
            raise ValueError("an object box polygon is not a 4-corner ring")
        out[i] = rings[0]
    return out


# --------------------------------------------------------------------------------------------------------
# records -> arrays
# --------------------------------------------------------------------------------------------------------


def _ego_rows(states: Any) -> tuple[list[tuple[float, ...]], list[int]]:
    """NAVSIM 11-float states (rear axle) and times (µs) of cached EgoStates, as rows for one numpy call."""
    rows, times = [], []
    cos, sin = math.cos, math.sin
    for ego in states:
        fp = ego["_car_footprint"]
        dyn = ego["_dynamic_car_state"]
        if "rear_axle" in fp:
            ra = fp["rear_axle"][1]
            x, y, h = float(ra["x"]), float(ra["y"]), float(ra["heading"])
        else:
            c = fp["_center"][1]
            cx, cy, h = float(c["x"]), float(c["y"]), float(c["heading"])
            d = float(dyn["_rear_axle_to_center_dist"])
            x, y = cx - d * cos(h), cy - d * sin(h)
        v, a = dyn["_rear_axle_velocity_2d"][1], dyn["_rear_axle_acceleration_2d"][1]
        rows.append(
            (
                x, y, h, float(v["_x"]), float(v["_y"]), float(a["_x"]), float(a["_y"]),
                float(ego["_tire_steering_angle"]), float(dyn["_tire_steering_rate"]),
                float(dyn["_angular_velocity"]), float(dyn["_angular_acceleration"]),
            )
        )  # fmt: skip
        times.append(int(ego["_time_point"][1]["time_us"]))
    return rows, times


def _ego_states(states: Any) -> tuple[np.ndarray, np.ndarray]:
    rows, times = _ego_rows(states)
    if not rows:
        raise ValueError("an ego trajectory holds no states")
    return np.array(rows, dtype=np.float64), np.asarray(times, dtype=np.int64)


class _Tracks:
    """The track table being built: first occurrence of each token."""

    __slots__ = ("tokens", "index", "types", "is_agent", "velocity")

    def __init__(self) -> None:
        self.tokens: list[str] = []
        self.index: dict[str, int] = {}
        self.types: list[int] = []
        self.is_agent: list[bool] = []
        self.velocity: list[tuple[float, float]] = []

    def add(self, token: str, d: dict, vel: tuple[float, float]) -> int:
        i = len(self.tokens)
        self.index[token] = i
        self.tokens.append(token)
        self.types.append(int(d["_tracked_object_type"].value))
        self.is_agent.append("_velocity" in d)
        self.velocity.append(vel)
        return i


def _velocity_of(d: dict) -> tuple[float, float]:
    vel = d["_velocity"] if "_velocity" in d else d.get("velocity")
    if vel is None:
        return 0.0, 0.0
    v = vel[1]
    return float(v["_x"]), float(v["_y"])


class _Boxes:
    """The per-step box table being built (one list per column)."""

    __slots__ = ("step", "track", "pose", "size", "vel", "wkb")

    def __init__(self) -> None:
        self.step: list[int] = []
        self.track: list[int] = []
        self.pose: list[tuple[float, float, float]] = []
        self.size: list[tuple[float, float]] = []
        self.vel: list[tuple[float, float]] = []
        self.wkb: list[Any] = []

    def add(self, k: int, track: int, d: dict, vel: tuple[float, float], wkb: Any) -> None:
        box = d["_box"]
        c = box["_center"][1]
        self.step.append(k)
        self.track.append(track)
        self.pose.append((float(c["x"]), float(c["y"]), float(c["heading"])))
        self.size.append((float(box["_length"]), float(box["_width"])))
        self.vel.append(vel)
        self.wkb.append(wkb)


def _red_light_id(tok: str) -> str:
    return tok[len("red_light_") :] if tok.startswith("red_light_") else tok


def _scene_from_cache(cache: Any, source: str) -> ScoringScene:
    d = cache
    version = "v2" if "timepoint" in d else "v1"
    (ego_row,), (t0,) = _ego_rows([d["ego_state"]])
    ego_state = np.array(ego_row, dtype=np.float64)
    pdm_states, pdm_times = _ego_states(d["trajectory"]._args[0])

    obs = d["observation"]
    maps = obs["_occupancy_maps"]
    unique = obs["_unique_objects"]

    # track table: first occurrence of each token (v2 rebuilds it from the detections, as
    # PDMObservation.update_detections_tracks does; v1 keeps the cached _unique_objects)
    tracks = _Tracks()
    boxes = _Boxes()
    rl_step, rl_ids, rl_wkbs = [], [], []
    detections = obs.get("_detections_tracks")
    if detections is None:
        for token, obj in unique.items():
            tracks.add(token, obj, _velocity_of(obj))

    # per-step boxes: v2 stores the detections (with poses/velocities); v1 only the occupancy polygons
    index = tracks.index
    if detections is not None:
        for k, det in enumerate(detections):
            for od in det["tracked_objects"]["tracked_objects"]:
                tok = od["_metadata"]["track_token"]
                vel = _velocity_of(od)
                i = index.get(tok)
                if i is None:
                    i = tracks.add(tok, od, vel)
                boxes.add(k, i, od, vel, od["_box"].get("geometry"))
        for k, (tokens, polys) in enumerate(obs["_occupancy_maps_tl"]):
            for tok, poly in zip(tokens, polys):
                rl_step.append(k)
                rl_ids.append(_red_light_id(tok))
                rl_wkbs.append(poly)
        num_steps = len(detections)
    else:
        for k, occ in enumerate(maps):
            tokens, polys = occ._args[0], occ._args[1]
            for tok, poly in zip(tokens, polys):
                if "red_light" in tok:
                    rl_step.append(k)
                    rl_ids.append(_red_light_id(tok))
                    rl_wkbs.append(poly)
                    continue
                od = unique[tok]
                boxes.add(k, index[tok], od, _velocity_of(od), poly)
        num_steps = len(maps)

    pose_arr = np.array(boxes.pose, dtype=np.float64).reshape(-1, 3)
    size_arr = np.array(boxes.size, dtype=np.float64).reshape(-1, 2)
    box_wkb = boxes.wkb
    if any(w is None for w in box_wkb):  # geometry not cached: recompute as nuPlan's OrientedBox does
        from mojito.scoring.scene import box_corners

        corners = box_corners(pose_arr, size_arr)
        have = [i for i, w in enumerate(box_wkb) if w is not None]
        if have:
            corners[have] = _box_corners_from_wkb([box_wkb[i] for i in have])
    else:
        corners = _box_corners_from_wkb(box_wkb)

    # drivable map
    dm_tokens, dm_layers, dm_polys = d["drivable_area_map"]._args[:3]
    map_polygons = _polygon_set(dm_polys)
    poses = [s[1] for s in d["centerline"]._args[0]]  # StateSE2 records: [None, {x, y, heading}]
    centerline = np.array([(float(p["x"]), float(p["y"]), float(p["heading"])) for p in poses], dtype=np.float64)

    extra: dict[str, Any] = {}
    if version == "v2":
        human = d.get("human_trajectory")
        if human is not None:
            extra["human_trajectory"] = np.asarray(human["poses"], dtype=np.float64)
            sampling = human.get("trajectory_sampling")
            if sampling is not None and sampling.get("interval_length") is not None:
                extra["human_interval"] = float(sampling["interval_length"])
        past = d.get("past_human_trajectory")
        if past is not None:
            extra["past_states"], extra["past_times_us"] = _ego_states(past._args[0])
        st = d.get("scene_type")
        extra["scene_type"] = int(st.value) if st is not None else 0
        mp = d.get("map_parameters")
        extra["map_name"] = str(mp["map_name"]) if mp is not None else ""
        log_name = str(d.get("log_name", ""))
    else:
        extra["scene_type"] = 0
        log_name = ""
    file_path = str(d.get("file_path", ""))
    parts = file_path.split("/")
    token = parts[-2] if len(parts) >= 2 else ""
    if not log_name and len(parts) >= 4:
        log_name = parts[-4]

    return ScoringScene(
        token=token,
        log_name=log_name,
        timepoint_us=t0,
        version=version,
        ego_state=ego_state,
        pdm_states=pdm_states,
        pdm_times_us=pdm_times,
        track_tokens=tracks.tokens,
        track_types=np.array(tracks.types, np.int8),
        track_is_agent=np.array(tracks.is_agent, bool),
        track_velocity=np.array(tracks.velocity, np.float64).reshape(-1, 2),
        box_step=np.array(boxes.step, np.int32),
        box_track=np.array(boxes.track, np.int32),
        box_pose=pose_arr,
        box_size=size_arr,
        box_velocity=np.array(boxes.vel, np.float64).reshape(-1, 2),
        box_corners=corners,
        num_steps=num_steps,
        map_polygons=map_polygons,
        map_layers=np.array([int(x.value) for x in dm_layers], np.int8),
        map_ids=[str(t) for t in dm_tokens],
        route_lane_ids=[str(t) for t in d["route_lane_ids"]],
        centerline=centerline,
        red_light_step=np.array(rl_step, np.int32),
        red_light_ids=rl_ids,
        red_light_polygons=_polygon_set(rl_wkbs),
        **extra,
    )


# --------------------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------------------


def load_metric_cache(path: str | Path) -> ScoringScene:
    """Reads an official NAVSIM metric cache file (v1.1 or v2.x) into a `ScoringScene`.

    Raises `UnsafeCacheError` for a pickle naming any class a metric cache never holds, and ValueError
    for a truncated or malformed file (with the path and the reason)."""
    import gc

    # the cyclic collector stays paused through the conversion too: re-enabled after the unpickling, its
    # first young-generation pass would walk every record of the cache just built (and find nothing)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _load(Path(path))
    finally:
        if was_enabled:
            gc.enable()


def _load(path: Path) -> ScoringScene:
    try:
        raw = lzma.decompress(path.read_bytes())
    except lzma.LZMAError as err:
        raise ValueError(f"{path}: not a readable lzma metric cache ({err})") from err
    except EOFError as err:
        raise ValueError(f"{path}: truncated metric cache ({err})") from err
    try:
        cache = _unpickle(raw)
    except UnsafeCacheError as err:
        raise UnsafeCacheError(f"{path}: {err}") from None
    except (
        pickle.UnpicklingError, EOFError, TypeError, AttributeError, IndexError, KeyError, ValueError,
        OverflowError, MemoryError, RecursionError,
    ) as err:  # fmt: skip
        raise ValueError(f"{path}: malformed metric cache pickle ({type(err).__name__}: {err})") from err
    if type(cache).__name__ != "MetricCache" or not isinstance(cache, _Record):
        raise ValueError(f"{path}: the pickle holds {type(cache).__name__}, not a MetricCache")
    try:
        return _scene_from_cache(cache, str(path))
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
    except (KeyError, AttributeError, TypeError, IndexError, OverflowError) as err:
        raise ValueError(f"{path}: metric cache lacks an expected field ({type(err).__name__}: {err})") from err


def iter_metric_cache_folder(root: str | Path) -> Iterator[tuple[str, Path]]:
    """(token, file) of every cache of a NAVSIM metric-cache folder: the `metadata/*.csv` index when
    present (first line a header, then one file path per line; relative paths resolved under `root`), else
    the layout `<log>/unknown/<token>/metric_cache.pkl`. The token is the file's parent folder name."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: not a metric-cache folder")
    csvs = sorted((root / "metadata").glob("*.csv")) if (root / "metadata").is_dir() else []
    seen: set[Path] = set()
    if csvs:
        for index in csvs:
            with open(index, newline="") as fh:
                rows = list(csv.reader(fh))
            for row in rows[1:]:
                if not row or not row[0].strip():
                    continue
                p = Path(row[0].strip())
                if not p.is_absolute():
                    p = root / p
                if not p.exists():  # an index written on another machine: re-root at this folder
                    parts = p.parts
                    if len(parts) >= 4:
                        p = root.joinpath(*parts[-4:])
                if p not in seen:
                    seen.add(p)
                    yield p.parent.name, p
        return
    for p in sorted(root.glob("*/*/*/metric_cache.pkl")):
        yield p.parent.name, p
