"""The NAVSIM adapter against a minimal stand-in of NAVSIM's agent interface (NAVSIM is not installed here).

The stand-in mirrors `navsim/agents/abstract_agent.py`, `navsim/common/dataclasses.py` (the fields the agent
reads), `abstract_feature_target_builder.py` and nuPlan's `TrajectorySampling` (docs/navsim_scoring.md §10),
including NAVSIM's default `compute_trajectory` template method.
"""

from __future__ import annotations

import abc
import importlib
import sys
import types
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("mojito.model")
TESTS = Path(__file__).resolve().parents[1]  # tests/ (support.py)
sys.path.insert(0, str(TESTS))


# --- the stand-in --------------------------------------------------------------------------------------------

@dataclass
class TrajectorySampling:
    num_poses: int | None = None
    time_horizon: float | None = None
    interval_length: float | None = None

    def __post_init__(self):
        if self.num_poses is None:
            self.num_poses = int(self.time_horizon / self.interval_length)


@dataclass
class Trajectory:
    poses: np.ndarray
    trajectory_sampling: TrajectorySampling = field(default_factory=lambda: TrajectorySampling(8, 4, 0.5))

    def __post_init__(self):
        assert self.poses.ndim == 2 and self.poses.shape == (self.trajectory_sampling.num_poses, 3)


@dataclass
class EgoStatus:
    ego_pose: np.ndarray
    ego_velocity: np.ndarray
    ego_acceleration: np.ndarray
    driving_command: np.ndarray


@dataclass
class Camera:
    image: np.ndarray | None = None
    sensor2lidar_rotation: np.ndarray | None = None
    sensor2lidar_translation: np.ndarray | None = None
    intrinsics: np.ndarray | None = None
    distortion: np.ndarray | None = None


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
    lidar_pc: np.ndarray | None = None


@dataclass
class AgentInput:
    ego_statuses: list
    cameras: list
    lidars: list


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


class Scene:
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


class AbstractAgent(torch.nn.Module, abc.ABC):
    def __init__(self, trajectory_sampling: TrajectorySampling, requires_scene: bool = False):
        super().__init__()
        self.requires_scene = requires_scene
        self._trajectory_sampling = trajectory_sampling

    @abc.abstractmethod
    def name(self) -> str: ...

    @abc.abstractmethod
    def get_sensor_config(self) -> SensorConfig: ...

    @abc.abstractmethod
    def initialize(self) -> None: ...

    def forward(self, features):
        raise NotImplementedError

    def get_feature_builders(self):
        raise NotImplementedError

    def get_target_builders(self):
        raise NotImplementedError

    def compute_trajectory(self, agent_input) -> Trajectory:
        self.eval()
        features = {}
        for builder in self.get_feature_builders():
            features.update(builder.compute_features(agent_input))
        features = {k: v.unsqueeze(0) for k, v in features.items()}
        with torch.no_grad():
            poses = self.forward(features)["trajectory"].squeeze(0).numpy()
        return Trajectory(poses, self._trajectory_sampling)

    def compute_loss(self, features, targets, predictions):
        raise NotImplementedError

    def get_optimizers(self):
        raise NotImplementedError

    def get_training_callbacks(self):
        return []


def _module(name: str, **attrs) -> types.ModuleType:
    m = types.ModuleType(name)
    m.__dict__.update(attrs)
    return m


@pytest.fixture
def navsim_agent(monkeypatch):
    """mojito.agents.navsim imported against the stand-in (then forgotten, so other tests see no NAVSIM)."""
    mods = {
        "navsim": _module("navsim"), "navsim.agents": _module("navsim.agents"),
        "navsim.agents.abstract_agent": _module("navsim.agents.abstract_agent", AbstractAgent=AbstractAgent),
        "navsim.common": _module("navsim.common"),
        "navsim.common.dataclasses": _module("navsim.common.dataclasses", AgentInput=AgentInput, Scene=Scene,
                                             SensorConfig=SensorConfig, Trajectory=Trajectory),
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
    monkeypatch.delitem(sys.modules, "mojito.agents.navsim", raising=False)
    module = importlib.import_module("mojito.agents.navsim")
    yield module
    sys.modules.pop("mojito.agents.navsim", None)


def _agent_input(seed: int = 0) -> AgentInput:
    rng = np.random.default_rng(seed)
    cam = lambda: Camera(image=rng.integers(0, 255, (1080, 1920, 3), dtype=np.uint8))  # noqa: E731
    cams = Cameras(*(cam() for _ in range(8)))
    xyz = np.concatenate([rng.uniform([0, -16, -2], [32, 16, 3], (3000, 3)), np.zeros((3000, 3))], axis=1)
    status = EgoStatus(np.zeros(3), np.array([6.0, 0.1]), np.array([0.3, 0.0]), np.array([0, 1, 0, 0]))
    return AgentInput(ego_statuses=[status] * 4, cameras=[cams] * 4, lidars=[Lidar(xyz.T.astype(np.float32))] * 4)


TINY = {"depth": 1}


def test_agent_plans_through_navsims_template_method(navsim_agent):
    agent = navsim_agent.MojitoAgent(preset="tiny", model_overrides=TINY)
    assert isinstance(agent, AbstractAgent) and agent.name() == "mojito" and not agent.requires_scene
    agent.initialize()
    sensors = agent.get_sensor_config()
    assert sensors.cam_f0 == [3] and sensors.lidar_pc == [3] and sensors.cam_b0 is False
    features = agent.get_feature_builders()[0].compute_features(_agent_input())
    cfg = agent.model.config
    assert features["image"].shape == (3, *cfg.image_size)
    assert 0.0 <= float(features["image"].min()) and float(features["image"].max()) <= 1.0
    assert features["lidar_points"].shape == (cfg.num_pillars, cfg.points_per_pillar, cfg.point_features)
    assert features["lidar_centers"].shape == (cfg.num_pillars, 3) and features["lidar_mask"].dtype == torch.bool
    torch.testing.assert_close(features["status"], torch.tensor([0, 1, 0, 0, 6.0, 0.1, 0.3, 0.0]))
    traj = agent.compute_trajectory(_agent_input())
    assert isinstance(traj, Trajectory) and traj.poses.shape == (8, 3) and np.all(np.isfinite(traj.poses))


def test_agent_trains_through_navsims_loss_and_optimizers(navsim_agent):
    agent = navsim_agent.MojitoAgent(preset="tiny", model_overrides=TINY, batch_size=64, warmup_steps=2, max_steps=10)
    future = np.stack([np.arange(1, 9) * 3.0, np.zeros(8), np.zeros(8)], axis=1)
    targets = agent.get_target_builders()[0].compute_targets(Scene(future))
    torch.testing.assert_close(targets["trajectory"], torch.tensor(future, dtype=torch.float32))
    features = agent.get_feature_builders()[0].compute_features(_agent_input())
    batch_f = {k: torch.stack([v, v]) for k, v in features.items()}
    batch_t = {k: torch.stack([v, v]) for k, v in targets.items()}
    agent.train()
    predictions = agent.forward(batch_f)
    loss = agent.compute_loss(batch_f, batch_t, predictions)
    assert loss.ndim == 0 and torch.isfinite(loss)
    opt = agent.get_optimizers()
    before = [p.detach().clone() for p in agent.parameters() if p.requires_grad]
    loss.backward()
    opt["optimizer"].step()
    opt["lr_scheduler"]["scheduler"].step()
    assert opt["lr_scheduler"]["interval"] == "step"
    assert opt["optimizer"].param_groups[0]["lr"] == pytest.approx(6e-4 * 64 / 512)  # end of the 2-step warm-up
    after = [p for p in agent.parameters() if p.requires_grad]
    assert any(not torch.equal(a, b) for a, b in zip(before, after))


def test_agent_loads_a_mojito_train_checkpoint(navsim_agent, tmp_path):
    from support import run_config, tiny_mojito_dataset

    from mojito.training import train

    result = train(run_config(str(tmp_path), "mojito", max_steps=2, warmup_steps=1), tiny_mojito_dataset(4),
                   progress=False)
    agent = navsim_agent.MojitoAgent(checkpoint_path=str(result.checkpoint))
    agent.initialize()
    saved = torch.load(result.checkpoint, weights_only=False)["model"]
    for k, v in agent.model.state_dict().items():
        assert torch.equal(v, saved[k]), k
    assert agent.model.config.depth == TINY["depth"]


def test_import_without_navsim_names_what_is_missing(monkeypatch):
    monkeypatch.setitem(sys.modules, "navsim", None)
    monkeypatch.delitem(sys.modules, "mojito.agents.navsim", raising=False)
    with pytest.raises(ImportError, match="NAVSIM"):
        importlib.import_module("mojito.agents.navsim")
