"""MOJITO as a NAVSIM agent: `MojitoAgent` implements navsim's `AbstractAgent`, so NAVSIM's own scripts run it.

Use it from NAVSIM's Hydra configs with `_target_: mojito.agents.navsim.MojitoAgent` (arguments below) for
`run_pdm_score.py`, `run_training.py` and `run_dataset_caching.py`. The feature builder turns an `AgentInput`
(no ground truth) into MOJITO's batch (stitched l0|f0|r0 camera strip, LiDAR pillars, 8-d status); the target
builder turns a `Scene` into the logged (8, 3) future. Importing this module requires NAVSIM (and nuPlan's
`TrajectorySampling`); it raises ImportError naming them otherwise.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np
import torch

try:
    from navsim.agents.abstract_agent import AbstractAgent
    from navsim.common.dataclasses import AgentInput, Scene, SensorConfig
    from navsim.planning.training.abstract_feature_target_builder import AbstractFeatureBuilder, AbstractTargetBuilder
    from nuplan.planning.simulation.trajectory.trajectory_sampling import TrajectorySampling
except ImportError as err:  # pragma: no cover - depends on the environment
    raise ImportError(f"mojito.agents.navsim needs NAVSIM and the nuPlan devkit installed ({err})") from err

from mojito.agents.registry import (build_config, build_model, config_from_dict, config_to_dict, load_weights_only,
                                    read_checkpoint)
from mojito.data.features import features_from_sensors
from mojito.data.split import feature_config, fps_knn_groups
from mojito.model.batch import batch_spec
from mojito.training.config import TrainConfig, lr_at

HISTORY_INDEX = 3  # the current frame among NAVSIM's 4 history frames (t−1.5 … 0 s)
TRAJECTORY_KEY = "trajectory"  # NAVSIM's key of the planned / target poses
MISSING_KEY = "sensors_missing"  # (B,) bool: scenes planned with every sensor key masked
CAMERAS = ("cam_l0", "cam_f0", "cam_r0")  # the stitched strip, left to right
NUM_POSES, INTERVAL = 8, 0.5  # the plans MOJITO makes: 8 poses at 0.5 s (4 s)


class MojitoFeatureBuilder(AbstractFeatureBuilder):
    """AgentInput -> {"image", "lidar_points", "lidar_centers", "lidar_mask", "status"} (no batch dim): the
    same arrays, bit for bit, as the feature cache computes from the scene's files (`mojito.data.features`).

    A camera or the LiDAR missing from the input (not recorded, or not loaded) is a ValueError naming it; a
    model trained with sensor dropout plans such a scene with its sensors masked instead (`sensors_missing`)."""

    def __init__(self, model_config: Any):
        self._model_config = model_config
        self._cfg = feature_config(model_config)
        self._regroup = fps_knn_groups(model_config)

    def get_unique_name(self) -> str:
        """Inherited, see superclass."""
        return "mojito_features"

    def compute_features(self, agent_input: AgentInput) -> dict[str, torch.Tensor]:
        """Inherited, see superclass."""
        cams = agent_input.cameras[-1]
        images = {name: getattr(cams, name).image for name in CAMERAS}
        cloud = agent_input.lidars[-1].lidar_pc if self._cfg.lidar else None  # (6, N): x, y, z, intensity, ...
        missing = [name for name, image in images.items() if image is None]
        if self._cfg.lidar and cloud is None:
            missing.append("lidar_pc")
        ego = agent_input.ego_statuses[-1]
        status = np.concatenate([np.asarray(ego.driving_command, dtype=np.float32).reshape(4),
                                 np.asarray(ego.ego_velocity, dtype=np.float32).reshape(2),
                                 np.asarray(ego.ego_acceleration, dtype=np.float32).reshape(2)])
        if missing:
            if self._model_config.sensor_dropout <= 0:
                raise ValueError(f"the agent input has no {', '.join(missing)} at the current frame (not recorded "
                                 "in this split, or not loaded); this model was trained without sensor dropout, "
                                 "so it cannot plan without them")
            return self._masked(status)
        points = np.asarray(cloud)[:3].T if cloud is not None else None
        arrays = features_from_sensors(images, points, status, self._cfg, self._regroup)
        out = {"image": torch.from_numpy(arrays.pop("image").astype(np.float32) / 255.0)}
        out.update({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()})
        out[MISSING_KEY] = torch.tensor(False)
        return out

    def _masked(self, status: np.ndarray) -> dict[str, torch.Tensor]:
        """Placeholder sensor arrays of the right shapes, flagged to be masked in the joint attention."""
        spec = batch_spec(self._model_config)
        out = {k: torch.zeros(shape, dtype=torch.bool if kind == "bool" else torch.float32)
               for k, (shape, kind) in spec.items() if k != "status"}
        out["status"] = torch.from_numpy(status)
        out[MISSING_KEY] = torch.tensor(True)
        return out


class MojitoTargetBuilder(AbstractTargetBuilder):
    """Scene -> {"trajectory": (8, 3)}: the logged future poses in the current rear-axle frame."""

    def __init__(self, trajectory_sampling: TrajectorySampling):
        self._trajectory_sampling = trajectory_sampling

    def get_unique_name(self) -> str:
        """Inherited, see superclass."""
        return "mojito_targets"

    def compute_targets(self, scene: Scene) -> dict[str, torch.Tensor]:
        """Inherited, see superclass."""
        future = scene.get_future_trajectory(num_trajectory_frames=self._trajectory_sampling.num_poses)
        return {TRAJECTORY_KEY: torch.tensor(np.asarray(future.poses), dtype=torch.float32)}


class MojitoAgent(AbstractAgent):
    """MOJITO behind NAVSIM's agent interface (camera + LiDAR + ego status -> 8 poses at 0.5 s).

    `compute_trajectory` is NAVSIM's template method (feature builders, batch dim, `forward`, `Trajectory`).
    Works with NAVSIM v1.1 (`AbstractAgent(requires_scene)`, 8 poses at 0.5 s implied) and v2.x
    (`AbstractAgent(trajectory_sampling, requires_scene)`); any other sampling is refused at construction."""

    def __init__(self, trajectory_sampling: TrajectorySampling | None = None, checkpoint_path: str | None = None,
                 preset: str = "paper", model_overrides: dict[str, Any] | None = None, lr: float = 0.0,
                 batch_size: int = 512, warmup_steps: int = 1000, max_steps: int = 100_000,
                 num_samples: int = 1, steps: int = 2):
        sampling = trajectory_sampling or TrajectorySampling(time_horizon=4, interval_length=0.5)
        if sampling.num_poses != NUM_POSES or not math.isclose(sampling.interval_length, INTERVAL):
            raise ValueError(f"MOJITO plans {NUM_POSES} poses at {INTERVAL} s; trajectory_sampling asks for "
                             f"{sampling.num_poses} at {sampling.interval_length} s")
        if "trajectory_sampling" in inspect.signature(AbstractAgent.__init__).parameters:  # NAVSIM v2.x
            super().__init__(trajectory_sampling=sampling, requires_scene=False)
        else:  # NAVSIM v1.1: the base class knows no sampling (its Trajectory defaults to 8 at 0.5 s)
            super().__init__(requires_scene=False)
            self._trajectory_sampling = sampling
        self._checkpoint_path = checkpoint_path
        self._num_samples, self._steps = num_samples, steps
        self._train_cfg = TrainConfig(batch_size=batch_size, lr=lr, warmup_steps=warmup_steps, max_steps=max_steps)
        config = build_config("mojito", preset, model_overrides or {})
        if checkpoint_path:  # the architecture comes with the weights
            config = config_from_dict("mojito", read_checkpoint(checkpoint_path)["model_config"])
        self.model = build_model("mojito", config)

    def name(self) -> str:
        """Inherited, see superclass."""
        return "mojito"

    def initialize(self) -> None:
        """Load the checkpoint's weights (a `mojito train` checkpoint, or a Lightning one of this agent)."""
        if not self._checkpoint_path:
            return
        ckpt = load_weights_only(self._checkpoint_path)
        if not isinstance(ckpt, dict) or not ({"state_dict", "model"} & ckpt.keys()):
            raise ValueError(f"{self._checkpoint_path}: neither a mojito nor a Lightning checkpoint of this agent")
        if "state_dict" in ckpt:  # NAVSIM's Lightning checkpoint: keys "agent.model.*"
            state = {k.removeprefix("agent.model."): v for k, v in ckpt["state_dict"].items()}
        else:
            state = ckpt["model"]
        self.model.load_state_dict(state)

    def get_sensor_config(self) -> SensorConfig:
        """The current frame of the three front cameras, and of the merged LiDAR when the model reads it."""
        now = [HISTORY_INDEX]
        return SensorConfig(cam_f0=now, cam_l0=now, cam_l1=False, cam_l2=False, cam_r0=now, cam_r1=False,
                            cam_r2=False, cam_b0=False, lidar_pc=now if self.model.config.use_lidar else False)

    def get_feature_builders(self) -> list[AbstractFeatureBuilder]:
        """Inherited, see superclass."""
        return [MojitoFeatureBuilder(self.model.config)]

    def get_target_builders(self) -> list[AbstractTargetBuilder]:
        """Inherited, see superclass."""
        return [MojitoTargetBuilder(self._trajectory_sampling)]

    def forward(self, features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """In eval mode the sampled plan {"trajectory": (B, 8, 3)}; in training mode nothing (the diffusion loss
        needs the target, so `compute_loss` runs the model)."""
        if self.training:
            return {}
        plan = self.model.plan(features, num_samples=self._num_samples, steps=self._steps,
                               drop_sensors=features.get(MISSING_KEY))
        return {TRAJECTORY_KEY: plan[:, 0]}

    def compute_loss(self, features: dict[str, torch.Tensor], targets: dict[str, torch.Tensor],
                     predictions: dict[str, torch.Tensor]) -> torch.Tensor:
        """MOJITO's diffusion loss (x0 prediction, L1 with the final-waypoint weight) on this batch."""
        del predictions
        return self.model.loss({**features, "target": targets[TRAJECTORY_KEY]})["loss"]

    def get_optimizers(self) -> dict[str, Any]:
        """AdamW (lr 6e-4 at batch 512 scaled linearly, wd 1e-4) with warm-up + cosine to a floor, per step."""
        cfg = self._train_cfg
        params = [p for p in self.model.parameters() if p.requires_grad]
        optimizer = torch.optim.AdamW(params, lr=cfg.peak_lr(), weight_decay=cfg.weight_decay)
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_at(s, cfg) / cfg.peak_lr())
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def get_training_callbacks(self) -> list:
        """Inherited, see superclass."""
        return []

    def export_config(self) -> dict[str, Any]:
        """The model config, as saved in checkpoints (for NAVSIM experiment logs)."""
        return config_to_dict(self.model.config)
