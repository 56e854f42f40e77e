"""The restricted unpickler of NAVSIM metric caches: every class such a file contains, mapped to an inert
stand-in (a record of attributes, no behaviour), a handful of checked numpy reconstructors, and a lazy WKB
holder standing in for `shapely.io.from_wkb`. Any other global is refused with `UnsafeCacheError`: a pickle
is a program.
"""

from __future__ import annotations

import math
import pickle
from typing import Any, Iterator

import numpy as np


class UnsafeCacheError(pickle.UnpicklingError, ValueError):
    """The pickle names a global that a NAVSIM metric cache never contains."""


class Record(dict):
    """An inert stand-in for a nuPlan / NAVSIM object pickled as NEWOBJ + BUILD with a `__dict__` state:
    a dict of its attributes. NEWOBJ runs `dict.__new__` and BUILD `dict.update` (a C method found as
    `__setstate__`): no Python code runs per object and no attribute is set through `setattr`."""

    __slots__ = ()
    __setstate__ = dict.update

    def __reduce__(self):  # never re-pickled
        raise TypeError("cache records cannot be pickled")


class SlotRecord(list):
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
    groups = ((_NEWOBJ, Record), (_SLOTS, SlotRecord), (_REDUCE, _Reduced), (_ENUMS, _Enum))
    for group, base in groups:
        for module, names in group.items():
            for name in names:
                table[(module, name)] = type(name, (base,), {"__slots__": (), "__module__": "mojito.scoring.metric_cache"})
    return table


class Wkb(bytes):
    """A polygon's WKB, parsed lazily (most polygons are boxes, parsed in one batch later)."""

    __slots__ = ()


def _from_wkb(data: bytes) -> Wkb:
    if not isinstance(data, (bytes, bytearray)):
        raise UnsafeCacheError("shapely.io.from_wkb called with a non-bytes argument")
    return Wkb(data)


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


def numpy_globals() -> dict[tuple[str, str], Any]:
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


class CacheUnpickler(pickle.Unpickler):
    _classes: dict[tuple[str, str], Any] = {}

    def find_class(self, module: str, name: str) -> Any:
        try:
            return self._classes[(module, name)]
        except KeyError:
            raise UnsafeCacheError(
                f"refusing to load {module}.{name}: not a class of a NAVSIM metric cache (a pickle is code)"
            ) from None


def init_unpickler() -> None:
    if not CacheUnpickler._classes:
        table = _make_classes()
        table.update(numpy_globals())
        for core in ("numpy.core", "numpy._core"):  # (the submission reader keeps numpy's own)
            table[(f"{core}.multiarray", "_reconstruct")] = _ReconstructedArray
        table[("shapely.io", "from_wkb")] = _from_wkb
        table[("shapely.wkb", "loads")] = _from_wkb
        table[("pathlib", "PosixPath")] = _posix_path
        CacheUnpickler._classes = table


def unpickle_records(raw: bytes) -> Any:
    import gc
    import io

    init_unpickler()
    # a cache is some 10^4 small objects that all stay alive: the cyclic collector's passes over them while
    # they are created (about 5 % of a v2 file's load in instructions) find nothing, so it pauses meanwhile
    # (re-enabled only if it was on: nested or concurrent loads leave it as they found it)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return CacheUnpickler(io.BytesIO(raw)).load()
    finally:
        if was_enabled:
            gc.enable()
