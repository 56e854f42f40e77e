"""A stand-in for the parts of NAVSIM and nuPlan that mojito meets (neither is on PyPI), in both interface
generations, so the NAVSIM adapter and the submission files are tested against the real classes' shapes.

Mirrors, field for field and method for method where mojito touches them (docs/navsim_scoring.md §10):
- `navsim/agents/abstract_agent.py`: `AbstractAgent.__init__(requires_scene)` at tag v1.1 (0811876), whose
  `compute_trajectory` builds `Trajectory(poses)` with the default sampling; `__init__(trajectory_sampling,
  requires_scene)` from v2.0 on (main 0a380a9), passing `self._trajectory_sampling` to `Trajectory`.
- `navsim/common/dataclasses.py`: `Camera`, `Cameras`, `Lidar`, `EgoStatus`, `AgentInput` (and its
  `from_scene_dict_list`: poses relative to the current frame, velocity and acceleration as float32, sensors only
  where `SensorConfig.get_sensors_at_iteration` lists them, an empty `Camera()` / `Lidar()` elsewhere),
  `SensorConfig`, `Trajectory` (asserts (num_poses, 3)), `Scene.get_future_trajectory`.
- `navsim/planning/training/abstract_feature_target_builder.py`, nuPlan's `TrajectorySampling`.

`install(monkeypatch, version)` puts the modules into `sys.modules` for one test.
"""

from __future__ import annotations

import abc
import sys
import types
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from PIL import Image


@dataclass
class TrajectorySampling:
    """nuPlan's: two of the three given, the third derived."""

    num_poses: int | None = None
    time_horizon: float | None = None
    interval_length: float | None = None

    def __post_init__(self):
        if self.num_poses is None:
            self.num_poses = int(self.time_horizon / self.interval_length)
        elif self.time_horizon is None:
            self.time_horizon = self.num_poses * self.interval_length
        elif self.interval_length is None:
            self.interval_length = self.time_horizon / self.num_poses


@dataclass
class Trajectory:
    poses: np.ndarray
    trajectory_sampling: TrajectorySampling = field(default_factory=lambda: TrajectorySampling(time_horizon=4,
                                                                                             interval_length=0.5))

    def __post_init__(self):
        assert self.poses.ndim == 2, "Trajectory poses should have two dimensions for samples and poses."
        assert self.poses.shape[0] == self.trajectory_sampling.num_poses, "unequal number of poses"
        assert self.poses.shape[1] == 3, "Trajectory requires (x, y, heading) at last dim."


@dataclass
class EgoStatus:
    ego_pose: np.ndarray
    ego_velocity: np.ndarray
    ego_acceleration: np.ndarray
    driving_command: np.ndarray
    in_global_frame: bool = False


@dataclass
class Camera:
    image: np.ndarray | None = None
    sensor2lidar_rotation: np.ndarray | None = None
    sensor2lidar_translation: np.ndarray | None = None
    intrinsics: np.ndarray | None = None
    distortion: np.ndarray | None = None
    camera_path: Path | None = None


@dataclass
class Cameras:
    cam_f0: Camera
    cam_l0: Camera
    cam_l1: Camera
    cam_l2: Camera
    cam_r0: Camera
    cam_r1: Camera
    cam_r2: Camera
    cam_b0: Camera


@dataclass
class Lidar:
    lidar_pc: np.ndarray | None = None  # (6, N) float32: x, y, z, intensity, ring, lidar id
    lidar_path: Path | None = None


@dataclass
class SensorConfig:
    cam_f0: bool | list
    cam_l0: bool | list
    cam_l1: bool | list
    cam_l2: bool | list
    cam_r0: bool | list
    cam_r1: bool | list
    cam_r2: bool | list
    cam_b0: bool | list
    lidar_pc: bool | list

    def get_sensors_at_iteration(self, iteration: int) -> list[str]:
        out = []
        for name, include in asdict(self).items():
            if (isinstance(include, bool) and include) or (isinstance(include, list) and iteration in include):
                out.append(name)
        return out


@dataclass
class AgentInput:
    ego_statuses: list
    cameras: list
    lidars: list


class Scene:
    """Only what target builders read: the logged future in the current frame."""

    def __init__(self, future: np.ndarray):
        self._future = future

    def get_future_trajectory(self, num_trajectory_frames: int = 8) -> Trajectory:
        return Trajectory(self._future[:num_trajectory_frames])


class AbstractFeatureBuilder(abc.ABC):
    @abc.abstractmethod
    def get_unique_name(self) -> str: ...

    @abc.abstractmethod
    def compute_features(self, agent_input): ...


class AbstractTargetBuilder(abc.ABC):
    @abc.abstractmethod
    def get_unique_name(self) -> str: ...

    @abc.abstractmethod
    def compute_targets(self, scene): ...


class _AgentBase(torch.nn.Module, abc.ABC):
    @abc.abstractmethod
    def name(self) -> str: ...

    @abc.abstractmethod
    def get_sensor_config(self) -> SensorConfig: ...

    @abc.abstractmethod
    def initialize(self) -> None: ...

    def forward(self, features):
        raise NotImplementedError

    def get_feature_builders(self):
        raise NotImplementedError("No feature builders. Agent does not support training.")

    def get_target_builders(self):
        raise NotImplementedError("No target builders. Agent does not support training.")

    def _predict(self, agent_input) -> np.ndarray:
        self.eval()
        features = {}
        for builder in self.get_feature_builders():
            features.update(builder.compute_features(agent_input))
        features = {k: v.unsqueeze(0) for k, v in features.items()}
        with torch.no_grad():
            return self.forward(features)["trajectory"].squeeze(0).numpy()

    def compute_loss(self, features, targets, predictions):
        raise NotImplementedError("No loss. Agent does not support training.")

    def get_optimizers(self):
        raise NotImplementedError("No optimizers. Agent does not support training.")

    def get_training_callbacks(self):
        return []


class AbstractAgentV11(_AgentBase):
    """Tag v1.1: no trajectory sampling in the interface; Trajectory(poses) uses its default."""

    def __init__(self, requires_scene: bool = False):
        super().__init__()
        self.requires_scene = requires_scene

    def compute_trajectory(self, agent_input) -> Trajectory:
        return Trajectory(self._predict(agent_input))


class AbstractAgentV2(_AgentBase):
    """v2.0 and later (main)."""

    def __init__(self, trajectory_sampling: TrajectorySampling, requires_scene: bool = False):
        super().__init__()
        self.requires_scene = requires_scene
        self._trajectory_sampling = trajectory_sampling

    def compute_trajectory(self, agent_input) -> Trajectory:
        return Trajectory(self._predict(agent_input), self._trajectory_sampling)


# pickles of these name the real modules (a submission pickle holds Trajectory and TrajectorySampling objects)
for _cls in (Trajectory, Camera, Cameras, Lidar, EgoStatus, AgentInput, SensorConfig):
    _cls.__module__ = "navsim.common.dataclasses"
TrajectorySampling.__module__ = "nuplan.planning.simulation.trajectory.trajectory_sampling"


def agent_input_from_frames(frames: list[dict], sensor_blobs: Path, sensor_config: SensorConfig,
                            num_history: int = 4) -> AgentInput:
    """NAVSIM's `AgentInput.from_scene_dict_list` over OpenScene frame dicts (history first): images with
    PIL as NAVSIM reads them, the merged cloud as a (6, N) float32 array, statuses as NAVSIM types them."""
    from mojito.data.openscene import frame_pose
    from mojito.geometry import to_local
    from mojito.lidar import read_pcd

    poses = to_local(np.stack([frame_pose(f) for f in frames[:num_history]]), frame_pose(frames[num_history - 1]))
    statuses, cameras, lidars = [], [], []
    for i, frame in enumerate(frames[:num_history]):
        dyn = frame["ego_dynamic_state"]
        statuses.append(EgoStatus(np.array(poses[i], dtype=np.float32), np.array(dyn[:2], dtype=np.float32),
                                  np.array(dyn[2:], dtype=np.float32), frame["driving_command"]))
        names = sensor_config.get_sensors_at_iteration(i)
        cams = {}
        for cam_name, cam in frame["cams"].items():
            key = cam_name.lower()
            cams[key] = Camera(image=np.array(Image.open(sensor_blobs / cam["data_path"]))) if key in names \
                else Camera()
        cameras.append(Cameras(**{k: cams.get(k, Camera()) for k in Cameras.__dataclass_fields__}))
        if "lidar_pc" in names and frame.get("lidar_path"):
            values, fields = read_pcd(sensor_blobs / frame["lidar_path"])
            pc = np.zeros((6, len(values)), np.float32)
            for row, name in enumerate(("x", "y", "z", "intensity", "ring", "lidar_info")):
                if name in fields:
                    pc[row] = values[:, fields.index(name)]
            lidars.append(Lidar(pc, Path(frame["lidar_path"])))
        else:
            lidars.append(Lidar())
    return AgentInput(statuses, cameras, lidars)


def _module(name: str, **attrs) -> types.ModuleType:
    m = types.ModuleType(name)
    m.__dict__.update(attrs)
    return m


def install(monkeypatch, version: str = "v2") -> None:
    """Make `navsim` and `nuplan` importable for one test, as the given NAVSIM generation ("v1.1" or "v2")."""
    agent_cls = {"v1.1": AbstractAgentV11, "v2": AbstractAgentV2}[version]
    mods = {
        "navsim": _module("navsim"), "navsim.agents": _module("navsim.agents"),
        "navsim.agents.abstract_agent": _module("navsim.agents.abstract_agent", AbstractAgent=agent_cls),
        "navsim.common": _module("navsim.common"),
        "navsim.common.dataclasses": _module("navsim.common.dataclasses", AgentInput=AgentInput, Scene=Scene,
                                             SensorConfig=SensorConfig, Trajectory=Trajectory, Camera=Camera,
                                             Cameras=Cameras, Lidar=Lidar, EgoStatus=EgoStatus),
        "navsim.planning": _module("navsim.planning"), "navsim.planning.training": _module("navsim.planning.training"),
        "navsim.planning.training.abstract_feature_target_builder": _module(
            "navsim.planning.training.abstract_feature_target_builder",
            AbstractFeatureBuilder=AbstractFeatureBuilder, AbstractTargetBuilder=AbstractTargetBuilder),
        "nuplan": _module("nuplan"), "nuplan.planning": _module("nuplan.planning"),
        "nuplan.planning.simulation": _module("nuplan.planning.simulation"),
        "nuplan.planning.simulation.trajectory": _module("nuplan.planning.simulation.trajectory"),
        "nuplan.planning.simulation.trajectory.trajectory_sampling": _module(
            "nuplan.planning.simulation.trajectory.trajectory_sampling", TrajectorySampling=TrajectorySampling),
    }
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
