"""NAVSIM / OpenScene reader: log pickles, scenes of history + future frames, ego status, targets, sensors.

Layout (docs/navsim_scoring.md): `<root>/navsim_logs/<split>/<log>.pkl` is a pickled list of 2 Hz frame
dicts; sensor files live under `<root>/sensor_blobs/<split>/` at each frame's relative `cams[*].data_path` and
`lidar_path`. A scene is a window of `num_history` + `num_future` frames, named by its current frame (index
num_history - 1), as NAVSIM's SceneLoader builds them. Real logs and `mojito data synth` output read alike.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from PIL import Image

from mojito.safe_pickle import read_pickle_file
from mojito.geometry import to_local

LIDAR_FIELDS = ("x", "y", "z", "intensity", "ring", "lidar_info")  # NAVSIM LidarIndex order
COMMANDS = ("left", "straight", "right", "unknown")

LOG_MAX_BYTES = 256 << 20  # an OpenScene log of a few hundred frames is a few MB
# What a log pickle may construct besides builtins and numpy arrays (a pickle is code).
_LOG_GLOBALS = {("collections", "OrderedDict"): collections.OrderedDict}


def load_log(path: str | Path) -> list[dict]:
    """The frames of one log pickle; ValueError naming the file if it is missing, unreadable or malformed."""
    path = Path(path)
    try:  # OpenScene writes pickle.HIGHEST_PROTOCOL (5); any protocol from 2 and numpy 1 or 2 paths read
        frames = read_pickle_file(path, allowed=_LOG_GLOBALS, what="NAVSIM log", max_bytes=LOG_MAX_BYTES)
    except OSError as err:
        raise ValueError(f"{path}: cannot read log ({err.strerror or err})") from err
    if not isinstance(frames, list) or not all(isinstance(f, dict) for f in frames):
        raise ValueError(f"{path}: a NAVSIM log is a list of frame dicts, got {type(frames).__name__}")
    for k, f in enumerate(frames):
        missing = {"token", "timestamp", "ego2global_translation", "ego2global_rotation", "ego_dynamic_state",
                   "driving_command", "roadblock_ids"} - f.keys()  # fmt: skip
        if missing:
            raise ValueError(f"{path}: frame {k} lacks keys {sorted(missing)}")
    return frames


def quaternion_yaw(q: Sequence[float]) -> float:
    """Yaw of a (w, x, y, z) quaternion exactly as NAVSIM reads it: pyquaternion's
    `Quaternion(*q).yaw_pitch_roll[0]`, which normalises q (unless it is a unit quaternion to 1e-14) and takes
    atan2(2(wz - xy), 1 - 2(y² + z²)) (docs/navsim_scoring.md §9.1; not the textbook ZYX yaw's + xy)."""
    w, x, y, z = (float(v) for v in q)
    norm_sq = w * w + x * x + y * y + z * z
    if abs(1.0 - norm_sq) >= 1e-14:
        if norm_sq == 0.0 or not math.isfinite(norm_sq):
            raise ValueError(f"ego2global_rotation {tuple(q)} is not a rotation quaternion")
        n = math.sqrt(norm_sq)
        w, x, y, z = w / n, x / n, y / n, z / n
    return float(np.arctan2(2.0 * (w * z - x * y), 1.0 - 2.0 * (y * y + z * z)))


def frame_pose(frame: dict) -> np.ndarray:
    """Global rear-axle pose (x, y, yaw) of a frame, as NAVSIM reads it."""
    t = frame["ego2global_translation"]
    return np.array([float(t[0]), float(t[1]), quaternion_yaw(frame["ego2global_rotation"])])


# NAVSIM's SceneFilter field -> ours (the YAML files of navsim/planning/script/config/common/train_test_split)
_YAML_FIELDS = {"num_history_frames": "num_history", "num_future_frames": "num_future",
                "frame_interval": "frame_interval", "has_route": "has_route", "max_scenes": "max_scenes",
                "log_names": "log_names", "tokens": "tokens", "include_synthetic_scenes": "include_synthetic_scenes"}
# fields of the two-stage (synthetic scene) protocol: read, but only the original scenes are loaded here
_YAML_SYNTHETIC = {"all_mapping", "synthetic_scene_tokens", "reactive_synthetic_initial_tokens",
                   "non_reactive_synthetic_initial_tokens"}


@dataclass(frozen=True)
class SceneFilter:
    """Which scenes to make (NAVSIM's SceneFilter): window sizes, stride, logs and tokens to keep, at most
    `max_scenes` of them. Log names a split does not hold are ignored, as NAVSIM ignores them."""

    num_history: int = 4
    num_future: int = 10
    frame_interval: int | None = None  # None: windows do not overlap (stride = window length), as NAVSIM
    has_route: bool = True
    log_names: tuple[str, ...] | None = None
    tokens: tuple[str, ...] | None = None
    max_scenes: int | None = None
    include_synthetic_scenes: bool = False  # the two-stage protocol's synthetic scenes (not loaded here)

    def __post_init__(self) -> None:
        if self.num_history < 1 or self.num_future < 0:
            raise ValueError("num_history must be >= 1 and num_future >= 0")
        if self.frame_interval is not None and self.frame_interval < 1:
            raise ValueError("frame_interval must be >= 1")
        if self.max_scenes is not None and self.max_scenes < 1:
            raise ValueError(f"max_scenes must be >= 1 (or None for all), got {self.max_scenes}")

    @property
    def num_frames(self) -> int:
        return self.num_history + self.num_future

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides) -> "SceneFilter":
        """A NAVSIM split file as it is: a `scene_filter/<name>.yaml` (fields of NAVSIM's SceneFilter; Hydra's
        `_target_` and `_convert_` are ignored), or a `train_test_split/<name>.yaml` whose `defaults` name the
        scene filter beside it. `overrides` (our field names, e.g. max_scenes) win over the file."""
        import yaml

        path = Path(path)
        try:
            values = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as err:
            raise ValueError(f"{path}: not a readable scene-filter YAML ({err})") from err
        if not isinstance(values, dict):
            raise ValueError(f"{path}: a scene filter is a YAML mapping, got {type(values).__name__}")
        for entry in values.get("defaults") or []:
            if isinstance(entry, dict) and "scene_filter" in entry:
                return cls.from_yaml(path.parent / "scene_filter" / f"{entry['scene_filter']}.yaml", **overrides)
        unknown = set(values) - set(_YAML_FIELDS) - _YAML_SYNTHETIC - {"_target_", "_convert_", "defaults",
                                                                      "data_split"}
        if unknown:
            raise ValueError(f"{path}: unknown SceneFilter fields {sorted(unknown)}")
        kwargs = {ours: values[theirs] for theirs, ours in _YAML_FIELDS.items() if theirs in values}
        for name in ("log_names", "tokens"):
            if kwargs.get(name) is not None:
                kwargs[name] = tuple(str(v) for v in kwargs[name])
        return cls(**{**kwargs, **overrides})


def scene_filter(path: str | Path | None = None, *, max_scenes: int | None = None,
                 frame_interval: int | None = None) -> SceneFilter:
    """The scenes a command reads: a NAVSIM split file's filter (`SceneFilter.from_yaml`), or every window at
    stride 1 (as the synthetic world scores them) without one; `max_scenes` / `frame_interval` when given win."""
    overrides = {k: v for k, v in (("max_scenes", max_scenes), ("frame_interval", frame_interval)) if v}
    if path:
        return SceneFilter.from_yaml(path, **overrides)
    return SceneFilter(**{"frame_interval": 1, **overrides})


@dataclass(frozen=True)
class EgoStatus:
    """The ego at one history frame, in the current frame's rear-axle coordinates (what the agent sees)."""

    pose: np.ndarray  # (3,) x, y, heading relative to the current frame
    velocity: np.ndarray  # (2,) body vx, vy (m/s)
    acceleration: np.ndarray  # (2,) body ax, ay (m/s²)
    command: np.ndarray  # (4,) one-hot left, straight, right, unknown


@dataclass
class Scene:
    """One scene: its frames (raw OpenScene dicts), split into history and future; sensors load lazily."""

    token: str
    log_name: str
    frames: list[dict]
    num_history: int
    sensor_root: Path

    @property
    def current(self) -> dict:
        return self.frames[self.num_history - 1]

    @property
    def num_future(self) -> int:
        return len(self.frames) - self.num_history

    def ego_status(self, index: int = -1) -> EgoStatus:
        """Ego status of history frame `index` (-1: the current frame)."""
        frame = self.frames[: self.num_history][index]
        dyn = np.asarray(frame["ego_dynamic_state"], dtype=np.float64)
        pose = to_local(frame_pose(frame)[None], frame_pose(self.current))[0]
        return EgoStatus(pose, dyn[:2].copy(), dyn[2:4].copy(), np.asarray(frame["driving_command"], dtype=np.float64))

    def status_vector(self) -> np.ndarray:
        """(8,) float32: command one-hot (4), velocity (2), acceleration (2) of the current frame."""
        st = self.ego_status()
        return np.concatenate([st.command, st.velocity, st.acceleration]).astype(np.float32)

    def future_trajectory(self, num_poses: int = 8) -> np.ndarray:
        """(num_poses, 3) future rear-axle poses at 0.5 s in the current rear-axle frame, heading wrapped."""
        if num_poses > self.num_future:
            raise ValueError(f"scene {self.token} has {self.num_future} future frames, {num_poses} poses asked")
        fut = np.stack([frame_pose(f) for f in self.frames[self.num_history : self.num_history + num_poses]])
        return to_local(fut, frame_pose(self.current))

    def history_trajectory(self) -> np.ndarray:
        """(num_history, 3) past poses (the last is the origin) in the current rear-axle frame."""
        return to_local(np.stack([frame_pose(f) for f in self.frames[: self.num_history]]), frame_pose(self.current))

    def sensor_paths(self, cameras: Iterable[str] = (), lidar: bool = False, index: int = -1) -> list[Path]:
        """Files a feature builder reads for history frame `index`."""
        frame = self.frames[: self.num_history][index]
        paths = [self._camera_path(frame, cam) for cam in cameras]
        if lidar:
            paths.append(self._lidar_path(frame))
        return paths

    def camera(self, name: str, index: int = -1) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of camera `name` at history frame `index`."""
        path = self._camera_path(self.frames[: self.num_history][index], name)
        try:
            with Image.open(path) as im:
                return np.asarray(im.convert("RGB"))
        except (OSError, SyntaxError) as err:
            raise ValueError(f"{path}: unreadable camera image ({err})") from err

    def lidar(self, index: int = -1) -> np.ndarray:
        """(M, 6) float32 merged point cloud (x, y, z, intensity, ring, lidar_id) at history frame `index`."""
        from mojito.lidar import read_pcd

        path = self._lidar_path(self.frames[: self.num_history][index])
        values, names = read_pcd(path)  # ValueError naming the file when missing or corrupt
        missing = [f for f in LIDAR_FIELDS[:3] if f not in names]
        if missing:
            raise ValueError(f"{path}: point cloud lacks fields {missing} (has {names})")
        cols = [names.index(f) if f in names else -1 for f in LIDAR_FIELDS]
        out = np.zeros((len(values), len(LIDAR_FIELDS)), dtype=np.float32)
        for j, c in enumerate(cols):
            if c >= 0:
                out[:, j] = values[:, c]
        return out

    def _camera_path(self, frame: dict, name: str) -> Path:
        cams = frame.get("cams") or {}
        if name not in cams:
            raise ValueError(f"frame {frame['token']} of log {self.log_name} has no camera {name}")
        rel = cams[name].get("data_path")
        if not rel:
            raise ValueError(f"camera {name} was not recorded in {self._frame_name(frame)}")
        return self.sensor_root / rel

    def _lidar_path(self, frame: dict) -> Path:
        rel = frame.get("lidar_path")
        if not rel:
            raise ValueError(f"the LiDAR was not recorded in {self._frame_name(frame)}")
        return self.sensor_root / rel

    def _frame_name(self, frame: dict) -> str:
        index = f" (frame_idx {frame['frame_idx']})" if "frame_idx" in frame else ""
        return f"frame {frame['token']}{index} of log {self.log_name}"


class SceneLoader:
    """All scenes of a split that pass a `SceneFilter`, in log then time order; sensors stay on disk."""

    def __init__(self, data_root: str | Path, split: str, scene_filter: SceneFilter | None = None) -> None:
        self.data_root = Path(data_root)
        self.split = split
        self.filter = scene_filter or SceneFilter()
        log_dir = self.data_root / "navsim_logs" / split
        if not log_dir.is_dir():
            raise ValueError(f"{log_dir}: no such log folder (expected <root>/navsim_logs/<split>/<log>.pkl)")
        self.sensor_root = self.data_root / "sensor_blobs" / split
        log_paths = sorted(log_dir.glob("*.pkl"))  # NAVSIM lists the folder unsorted; sorted is reproducible
        if self.filter.log_names is not None:
            wanted = set(self.filter.log_names)
            log_paths = [p for p in log_paths if p.stem in wanted]
        tokens = set(self.filter.tokens) if self.filter.tokens is not None else None
        self._scenes: dict[str, tuple[str, list[dict]]] = {}
        f = self.filter
        stride = f.frame_interval or f.num_frames
        for path in log_paths:
            frames = load_log(path)
            for start in range(0, len(frames) - f.num_frames + 1, stride):
                window = frames[start : start + f.num_frames]
                current = window[f.num_history - 1]
                if f.has_route and len(current["roadblock_ids"]) == 0:
                    continue
                if tokens is not None and current["token"] not in tokens:
                    continue
                self._scenes[str(current["token"])] = (path.stem, window)
                if f.max_scenes is not None and len(self._scenes) >= f.max_scenes:
                    return

    @property
    def tokens(self) -> list[str]:
        return list(self._scenes)

    def __len__(self) -> int:
        return len(self._scenes)

    def __contains__(self, token: str) -> bool:
        return token in self._scenes

    def __getitem__(self, token: str) -> Scene:
        if token not in self._scenes:
            raise KeyError(f"no scene {token} in split {self.split}")
        log_name, frames = self._scenes[token]
        return Scene(token, log_name, frames, self.filter.num_history, self.sensor_root)

    def __iter__(self):
        return (self[t] for t in self._scenes)
