"""A `ScoringScene` from the records of an unpickled metric cache: ego states, tracks and boxes, map polygons,
the route, red lights and (v2) the human trajectory and past states."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mojito.scoring.metric_cache.wkb import box_corners_from_wkb, polygon_set
from mojito.scoring.scene import ScoringScene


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


def scene_from_cache(cache: Any, source: str) -> ScoringScene:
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
            corners[have] = box_corners_from_wkb([box_wkb[i] for i in have])
    else:
        corners = box_corners_from_wkb(box_wkb)

    # drivable map
    dm_tokens, dm_layers, dm_polys = d["drivable_area_map"]._args[:3]
    map_polygons = polygon_set(dm_polys)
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
        red_light_polygons=polygon_set(rl_wkbs),
        **extra,
    )
