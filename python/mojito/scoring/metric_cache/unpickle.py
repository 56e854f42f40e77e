"""What a NAVSIM metric cache may construct: every class such a file contains, mapped to an inert stand-in
(a record of attributes, no behaviour), and a lazy WKB holder standing in for `shapely.io.from_wkb`. The
file is read by `mojito.safe_pickle` (numpy's arrays by its own checked builders); any other global is refused
with `UnsafeCacheError`: a pickle is a program.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from mojito.safe_pickle import UnsafePickleError, read_pickle_file

UnsafeCacheError = UnsafePickleError  # the name this reader has always raised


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


METRIC_CACHE_MAX_BYTES = 64 << 20  # an official cache decompresses to a fraction of a MB


@functools.cache
def cache_globals() -> dict[tuple[str, str], Any]:
    """Every global a metric cache names, mapped to its stand-in (built once, so isinstance checks hold)."""
    table = _make_classes()
    table[("shapely.io", "from_wkb")] = _from_wkb
    table[("shapely.wkb", "loads")] = _from_wkb
    table[("pathlib", "PosixPath")] = _posix_path
    return table


def read_records(path: str | Path) -> Any:
    """The records of a metric-cache file (xz-compressed pickle), through the memory-safe restricted unpickler:
    any global but the table's is refused with `UnsafeCacheError`, every other defect is a ValueError."""
    return read_pickle_file(path, allowed=cache_globals(), what="NAVSIM metric cache", max_bytes=METRIC_CACHE_MAX_BYTES)
