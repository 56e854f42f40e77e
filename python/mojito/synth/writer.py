"""Writes synthetic worlds in the OpenScene/NAVSIM layout, plus one `ScoringScene` per scene.

    OUT/navsim_logs/<split>/<log>.pkl                         list of frame dicts (OpenScene keys, docs/navsim_scoring.md §9.1)
    OUT/sensor_blobs/<split>/<log>/CAM_*/<token>.jpg          cameras
    OUT/sensor_blobs/<split>/<log>/MergedPointCloud/<token>.pcd
    OUT/scoring_scenes/<split>/<token>.npz                    `mojito.scoring.save_scene` files
    OUT/synth-<split>.json                                    the configuration and what was written

The reader (`mojito.data.openscene`) loads this like the real dataset; the scorer scores these scenes like
NAVSIM metric caches. Everything is a pure function of (seed, log index, configuration), and a frame's sensors
of (seed, log index, frame index, configuration): which other frames are rendered does not change them.

Sensor blobs are written for the frames `SynthConfig.sensor_frames` names (`recorded_frames`); every frame
keeps its full dict, and one without blobs has `cams[*]["data_path"]` and `lidar_path` None (as the cameras
NAVSIM lists but this writer never renders, CAM_L1 and the like): nothing points at a missing file, and the
reader raises an error naming the frame if asked for its sensors. NAVSIM itself opens a frame's sensor files
only when an agent's SensorConfig asks for that frame.
"""

from __future__ import annotations

import json
import os
import pickle
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from mojito.geometry import to_local, wrap_angle
from mojito.lidar import write_pcd
from mojito.synth.camera import render_camera
from mojito.synth.lidar_scan import cast_lidar
from mojito.synth.render import CAMERA_MOUNTS, intrinsics, paint_ground, scene_boxes, sensor2lidar_rotation
from mojito.synth.traffic import DT
from mojito.synth.world import FRAME_STEPS, World, WorldConfig, make_world
from mojito.scoring.scene import MAP_LAYERS, OBJECT_TYPES, SCENE_TYPES, PolygonSet, ScoringScene, save_scene

FRAME_US = 500_000  # 2 Hz
STEP_US = int(DT * 1e6)
MERGED_FIELDS = ("x", "y", "z", "intensity", "ring", "lidar_info")  # NAVSIM's MergedPointCloud layout
MERGED_TYPES = (np.float32, np.float32, np.float32, np.float32, np.uint8, np.uint8)
CAMERAS_ALL = ("CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0")
SENSOR_FRAMES = ("scenes", "current", "all")


@dataclass
class SynthConfig:
    """What `mojito data synth` writes."""

    logs: int = 8
    seed: int = 0
    split: str = "synthetic"
    width: int = 1920
    height: int = 1080
    cameras: tuple[str, ...] = ("CAM_F0", "CAM_L0", "CAM_R0")  # rendered; the others are listed, not recorded
    jpeg_quality: int = 90
    ground_res: float = 0.12  # metres per texel of the painted ground
    lidar: bool = True
    num_history: int = 4  # scene windows for the scoring scenes (NAVSIM's SceneFilter defaults)
    num_future: int = 10
    frame_interval: int = 1
    # Frames that get sensor blobs: "scenes" every history frame of a scene window (what a NAVSIM agent may
    # ask for; the features use the current frame), "current" only the windows' current frames, "all" all.
    sensor_frames: str = "scenes"
    world: WorldConfig = field(default_factory=WorldConfig)
    workers: int = 0  # 0: one per CPU


def synthesize(out: str | os.PathLike, cfg: SynthConfig, progress: bool = True) -> dict:
    """Writes cfg.logs logs under `out` in worker processes; returns the summary saved as synth-<split>.json."""
    out = Path(out)
    unknown = set(cfg.cameras) - set(CAMERAS_ALL)
    if unknown:
        raise ValueError(f"unknown cameras {sorted(unknown)}; NAVSIM has {CAMERAS_ALL}")
    if cfg.sensor_frames not in SENSOR_FRAMES:
        raise ValueError(f"sensor_frames must be one of {SENSOR_FRAMES}, got {cfg.sensor_frames!r}")
    if cfg.logs < 1 or cfg.width < 16 or cfg.height < 16:
        raise ValueError("need logs >= 1 and an image of at least 16 x 16 pixels")
    if cfg.world.num_frames < cfg.num_history + cfg.num_future:
        raise ValueError(
            f"a log of {cfg.world.num_frames} frames cannot hold a scene of {cfg.num_history}+{cfg.num_future}"
        )
    for sub in ("navsim_logs", "scoring_scenes"):
        (out / sub / cfg.split).mkdir(parents=True, exist_ok=True)
    workers = cfg.workers or min(cfg.logs, os.cpu_count() or 1)
    results = []
    jobs = [(str(out), cfg, i) for i in range(cfg.logs)]
    bar = tqdm(total=cfg.logs, desc="synth logs", unit="log", disable=not progress)
    if workers == 1:
        for job in jobs:
            results.append(_write_log(*job))
            bar.update()
    else:
        with ProcessPoolExecutor(workers) as pool:
            for r in pool.map(_write_log_job, jobs):
                results.append(r)
                bar.update()
    bar.close()
    summary = {
        "config": asdict(cfg),
        "logs": [r["log"] for r in results],
        "scenes": sum(len(r["scenes"]) for r in results),
        "scene_tokens": [t for r in results for t in r["scenes"]],
        "turns": {r["log"]: r["turn"] for r in results},
    }
    (out / f"synth-{cfg.split}.json").write_text(json.dumps(summary, indent=1))  # one per split
    return summary


def _write_log_job(job: tuple) -> dict:
    return _write_log(*job)


def _write_log(out: str, cfg: SynthConfig, index: int) -> dict:
    world = make_world(cfg.seed, index, cfg.world)
    root = Path(out)
    frames = log_frames(world, cfg)
    blobs = root / "sensor_blobs" / cfg.split
    texture = paint_ground(world, res=cfg.ground_res, seed=cfg.seed * 1000 + index)
    poses = world.ego_pose()
    for f in recorded_frames(cfg):
        frame, step = frames[f], f * FRAME_STEPS
        boxes = scene_boxes(world, step)
        for cam in cfg.cameras:
            path = blobs / frame["cams"][cam]["data_path"]
            path.parent.mkdir(parents=True, exist_ok=True)
            img = render_camera(texture, boxes, poses[step], CAMERA_MOUNTS[cam], cfg.width, cfg.height)
            Image.fromarray(img).save(path, quality=cfg.jpeg_quality)
        if cfg.lidar:
            path = blobs / frame["lidar_path"]
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.pcd")
            rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, index, 7, f]))  # per frame, not per log
            write_pcd(tmp, cast_lidar(texture, boxes, poses[step], rng), MERGED_FIELDS, types=MERGED_TYPES)
            os.replace(tmp, path)
    log_path = root / "navsim_logs" / cfg.split / f"{world.name}.pkl"
    tmp = log_path.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(frames, protocol=pickle.HIGHEST_PROTOCOL))  # as OpenScene writes logs
    os.replace(tmp, log_path)
    tokens = []
    for scene in scoring_scenes(world, frames, cfg):
        save_scene(scene, root / "scoring_scenes" / cfg.split / f"{scene.token}.npz")
        tokens.append(scene.token)
    return {"log": world.name, "scenes": tokens, "turn": world.info["turn"]}


def scoring_scenes(world: World, frames: list[dict], cfg: SynthConfig) -> list[ScoringScene]:
    """The scoring scene of every scene window of the log (the reader's windows with cfg.frame_interval)."""
    return [scoring_scene(world, frames, start + cfg.num_history - 1) for start in _window_starts(len(frames), cfg)]


def _window_starts(num_frames: int, cfg: SynthConfig) -> range:
    return range(0, num_frames - cfg.num_history - cfg.num_future + 1, cfg.frame_interval)


def recorded_frames(cfg: SynthConfig) -> list[int]:
    """Indices of the frames of a log that get sensor blobs under cfg.sensor_frames (ascending).

    The windows are cfg's (num_history + num_future at stride frame_interval), so a reader with those window
    sizes finds the sensors of every current frame, at any stride that is a multiple of frame_interval.
    """
    n, h = cfg.world.num_frames, cfg.num_history
    if cfg.sensor_frames == "all":
        return list(range(n))
    if cfg.sensor_frames == "current":
        return [start + h - 1 for start in _window_starts(n, cfg)]
    return sorted({f for start in _window_starts(n, cfg) for f in range(start, start + h)})


# ---------------------------------------------------------------------------------------------------------
# OpenScene frame dicts


def _quat_yaw(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _se3(x: float, y: float, yaw: float) -> np.ndarray:
    m = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = x, y
    return m


def driving_command(world: World, step: int) -> np.ndarray:
    """OpenScene's rule: left/right iff the route point 20 m ahead is >= 2 m / <= -2 m lateral; else straight."""
    s = world.ego_s[step]
    here, ahead = world.ego_path.pose_at(s), world.ego_path.pose_at(s + 20.0)
    d = ahead[:2] - here[:2]
    lateral = -np.sin(here[2]) * d[0] + np.cos(here[2]) * d[1]
    cmd = np.zeros(4, dtype=np.int64)
    cmd[0 if lateral >= 2.0 else 2 if lateral <= -2.0 else 1] = 1
    return cmd


def log_frames(world: World, cfg: SynthConfig) -> list[dict]:
    """The log's frames at 2 Hz as OpenScene frame dicts (plain Python and numpy only)."""
    name_key = zlib.crc32(world.name.encode())
    rng = np.random.default_rng(np.random.SeedSequence([world.seed, name_key, 3]))
    n = cfg.world.num_frames
    tokens = [f"{t:016x}" for t in rng.integers(1 << 62, size=n)]
    log_token, scene_token = (f"{t:016x}" for t in rng.integers(1 << 62, size=2))
    poses, dyn = world.ego_pose(), world.ego_dynamics()
    t0_us = 1_600_000_000_000_000 + (name_key % 1_000_000) * 1_000_000_000
    route = [str(r) for r in world.route_roadblocks]
    connectors = sorted({c for lt in world.lights for c in lt.connector_ids})
    K = intrinsics(cfg.width, cfg.height)
    recorded = set(recorded_frames(cfg))
    frames = []
    for f in range(n):
        step = f * FRAME_STEPS
        x, y, yaw = poses[step]
        vx, vy, ax, ay = dyn[step]
        ego2global = _se3(x, y, yaw)
        quat = _quat_yaw(yaw)
        yaw_rate = vx * np.interp(world.ego_s[step], world.ego_path.s, world.ego_path.curvature)
        can_bus = np.concatenate([[x, y, 0.0], quat, [ax, ay, 0.0], [0.0, 0.0, yaw_rate], [vx, vy, 0.0], [0.0, 0.0]])
        cams = {}
        for cam in CAMERAS_ALL:
            mx, my, mz, myaw = CAMERA_MOUNTS[cam]
            cams[cam] = {
                "data_path": f"{world.name}/{cam}/{tokens[f]}.jpg" if cam in cfg.cameras and f in recorded else None,
                "sensor2lidar_rotation": sensor2lidar_rotation(myaw),
                "sensor2lidar_translation": np.array([mx, my, mz]),
                "cam_intrinsic": K.copy(),
                "distortion": np.zeros(5),
            }
        gt_boxes, names, vel, track_tokens = [], [], [], []
        c, s = np.cos(yaw), np.sin(yaw)
        for tr in world.tracks:
            px, py, pyaw = tr.pose[step]
            dx, dy = px - x, py - y
            if dx * dx + dy * dy > 100.0**2:
                continue
            gt_boxes.append([c * dx + s * dy, -s * dx + c * dy, tr.size[2] / 2, *tr.size, wrap_angle(pyaw - yaw)])
            gvx, gvy = tr.velocity[step]
            vel.append([c * gvx + s * gvy, -s * gvx + c * gvy, 0.0])
            names.append(tr.kind)
            track_tokens.append(tr.token)
        frames.append({
            "token": tokens[f],
            "frame_idx": f,
            "timestamp": t0_us + f * FRAME_US,
            "log_name": world.name,
            "log_token": log_token,
            "scene_name": f"{world.name}-scene",
            "scene_token": scene_token,
            "map_location": "synthetic",
            "vehicle_name": "synthetic-pacifica",
            "roadblock_ids": list(route),
            "can_bus": can_bus,
            "ego2global_translation": np.array([x, y, 0.0]),
            "ego2global_rotation": quat,
            "ego2global": ego2global,
            "lidar2ego": np.eye(4),
            "lidar2global": ego2global.copy(),
            "lidar2ego_translation": np.zeros(3),
            "lidar2ego_rotation": np.array([1.0, 0.0, 0.0, 0.0]),
            "ego_dynamic_state": np.array([vx, vy, ax, ay]),
            "driving_command": driving_command(world, step),
            "traffic_lights": [(int(cid), bool(world.light_red(cid, step))) for cid in connectors],
            "cams": cams,
            "lidar_path": f"{world.name}/MergedPointCloud/{tokens[f]}.pcd" if cfg.lidar and f in recorded else None,
            "sample_prev": tokens[f - 1] if f > 0 else None,
            "sample_next": tokens[f + 1] if f + 1 < n else None,
            "anns": {
                "gt_boxes": np.array(gt_boxes, dtype=np.float64).reshape(-1, 7),
                "gt_names": np.array(names, dtype=str),
                "gt_velocity_3d": np.array(vel, dtype=np.float64).reshape(-1, 3),
                "instance_tokens": np.array(track_tokens, dtype=str),
                "track_tokens": np.array(track_tokens, dtype=str),
            },
        })  # fmt: skip
    return frames


# ---------------------------------------------------------------------------------------------------------
# Scoring scenes


def _states(world: World, steps: np.ndarray) -> np.ndarray:
    """(N, 11) STATE_FIELDS rows of the ego at simulation steps."""
    pose, dyn = world.ego_pose()[steps], world.ego_dynamics()[steps]
    kappa = np.interp(world.ego_s[steps], world.ego_path.s, world.ego_path.curvature)
    out = np.zeros((len(steps), 11))
    out[:, 0:3], out[:, 3:7] = pose, dyn
    out[:, 9] = dyn[:, 0] * kappa  # yaw rate
    return out


def scoring_scene(
    world: World, frames: list[dict], current: int, num_steps: int = 51, pdm_steps: int = 51
) -> ScoringScene:
    """The `ScoringScene` (NAVSIM v2 layout, scene type ORIGINAL: a frame of its log, as NAVSIM's one-stage
    scenes are) of the scene whose current frame is `current`.

    Agents are the world's exact 10 Hz tracks; the PDM-Closed reference (the EP normaliser) is the expert's
    own 10 Hz rollout; the human trajectory is the expert's logged 8-pose future.
    """
    t0 = current * FRAME_STEPS
    last = world.num_steps - 1
    if t0 + pdm_steps - 1 > last or current < 3:
        raise ValueError(f"frame {current} of {world.name} lacks 1.5 s of history or 5 s of future")
    steps = np.arange(t0, t0 + num_steps)
    ego_xy = world.ego_pose()[t0, :2]
    box_step, box_track, box_pose, box_size, box_vel, types, tokens = [], [], [], [], [], [], []
    for tr in world.tracks:
        if np.linalg.norm(tr.pose[t0, :2] - ego_xy) > 150.0:
            continue
        k = len(tokens)
        tokens.append(tr.token)
        types.append(OBJECT_TYPES[tr.kind.upper()])
        box_step.append(np.arange(num_steps))
        box_track.append(np.full(num_steps, k))
        box_pose.append(tr.pose[steps])
        box_size.append(np.broadcast_to(tr.size[:2], (num_steps, 2)))
        box_vel.append(tr.velocity[steps])
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731

    polys, layers, ids = [], [], []
    for oid, layer, poly in world.map_objects:
        polys.append(poly), layers.append(MAP_LAYERS[layer]), ids.append(str(oid))
    route_lanes = [str(lid) for rb in world.route_roadblocks for lid in world.roadblocks[rb]]
    cl = world.route_path.pose_at(world.route_path.s)
    cl[:, 2] = wrap_angle(cl[:, 2])

    route_connectors = world.roadblocks[world.info["route_connector_block"]]
    red_step, red_ids, red_polys = [], [], []
    for k, t in enumerate(steps):
        for cid in route_connectors:
            if world.light_red(cid, int(t)):
                red_step.append(k), red_ids.append(str(cid)), red_polys.append(world.lanes[cid].polygon())

    frame = frames[current]
    pose0 = world.ego_pose()[t0]
    fut = world.ego_pose()[t0 + FRAME_STEPS * np.arange(1, 9)]
    human = to_local(fut, pose0)
    past_steps = t0 - FRAME_STEPS * np.arange(3, -1, -1)
    ego_state = _states(world, np.array([t0]))[0]
    ego_state[9] = 0.0  # NAVSIM's initial state carries no yaw rate (navsim_scenario_utils)
    return ScoringScene.from_boxes(
        token=frame["token"],
        log_name=world.name,
        timepoint_us=int(frame["timestamp"]),
        version="v2",
        scene_type=SCENE_TYPES["ORIGINAL"],
        ego_state=ego_state,
        pdm_states=_states(world, np.arange(t0, t0 + pdm_steps)),
        pdm_times_us=frame["timestamp"] + STEP_US * np.arange(pdm_steps, dtype=np.int64),
        track_tokens=tokens,
        track_types=np.array(types, np.int8),
        box_step=cat(box_step, (0,)),
        box_track=cat(box_track, (0,)),
        box_pose=cat(box_pose, (0, 3)),
        box_size=cat(box_size, (0, 2)),
        box_velocity=cat(box_vel, (0, 2)),
        num_steps=num_steps,
        map_polygons=PolygonSet.from_list(polys),
        map_layers=np.array(layers, np.int8),
        map_ids=ids,
        route_lane_ids=route_lanes,
        centerline=cl,
        red_light_step=np.array(red_step, np.int32),
        red_light_ids=red_ids,
        red_light_polygons=PolygonSet.from_list(red_polys) if red_polys else PolygonSet.empty(),
        human_trajectory=human,
        past_states=_states(world, past_steps),
        past_times_us=frame["timestamp"] - FRAME_US * np.arange(3, -1, -1, dtype=np.int64),
        map_name="synthetic",
    )
