"""The NAVSIM adapter against stand-ins of NAVSIM v1.1 and v2 (`tests/navsim_standin.py`; NAVSIM itself is not
installable here), and against the real NAVSIM when it is importable."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

TESTS = Path(__file__).resolve().parents[1]  # tests/ (support.py, navsim_standin.py)
sys.path.insert(0, str(TESTS))

import navsim_standin as ns  # noqa: E402

TINY = {"depth": 1}


def _import_agent(monkeypatch, version: str):
    ns.install(monkeypatch, version)
    monkeypatch.delitem(sys.modules, "mojito.agents.navsim", raising=False)
    module = importlib.import_module("mojito.agents.navsim")
    monkeypatch.delitem(sys.modules, "mojito.agents.navsim")  # other tests see no NAVSIM
    return module


@pytest.fixture(params=["v1.1", "v2"])
def navsim_agent(request, monkeypatch):
    """mojito.agents.navsim imported against each NAVSIM generation's stand-in."""
    return _import_agent(monkeypatch, request.param)


def _agent_input(seed: int = 0, *, lidar: bool = True, missing: tuple[str, ...] = ()) -> ns.AgentInput:
    rng = np.random.default_rng(seed)
    cams = ns.Cameras(*(ns.Camera() if name in missing else
                        ns.Camera(image=rng.integers(0, 255, (1080, 1920, 3), dtype=np.uint8))
                        for name in ns.Cameras.__dataclass_fields__))
    xyz = np.concatenate([rng.uniform([0, -16, -2], [32, 16, 3], (3000, 3)), np.zeros((3000, 3))], axis=1)
    status = ns.EgoStatus(np.zeros(3), np.array([6.0, 0.1]), np.array([0.3, 0.0]), np.array([0, 1, 0, 0]))
    cloud = ns.Lidar(xyz.T.astype(np.float32)) if lidar else ns.Lidar()
    return ns.AgentInput(ego_statuses=[status] * 4, cameras=[cams] * 4, lidars=[cloud] * 4)


def test_agent_plans_through_navsims_template_method(navsim_agent):
    agent = navsim_agent.MojitoAgent(preset="tiny", model_overrides=TINY)
    assert isinstance(agent, sys.modules["navsim.agents.abstract_agent"].AbstractAgent)
    assert agent.name() == "mojito" and not agent.requires_scene
    agent.initialize()
    sensors = agent.get_sensor_config()
    assert sensors.get_sensors_at_iteration(3) == ["cam_f0", "cam_l0", "cam_r0", "lidar_pc"]
    assert sensors.get_sensors_at_iteration(0) == []
    features = agent.get_feature_builders()[0].compute_features(_agent_input())
    cfg = agent.model.config
    assert features["image"].shape == (3, *cfg.image_size)
    assert 0.0 <= float(features["image"].min()) and float(features["image"].max()) <= 1.0
    assert features["lidar_points"].shape == (cfg.num_pillars, cfg.points_per_pillar, cfg.point_features)
    assert features["lidar_centers"].shape == (cfg.num_pillars, 3) and features["lidar_mask"].dtype == torch.bool
    torch.testing.assert_close(features["status"], torch.tensor([0, 1, 0, 0, 6.0, 0.1, 0.3, 0.0]))
    traj = agent.compute_trajectory(_agent_input())
    assert isinstance(traj, ns.Trajectory) and traj.poses.shape == (8, 3) and np.all(np.isfinite(traj.poses))


def test_other_trajectory_samplings_are_refused(navsim_agent):
    for sampling in (ns.TrajectorySampling(time_horizon=4, interval_length=0.1), ns.TrajectorySampling(num_poses=10,
                                                                                                     interval_length=0.5)):
        with pytest.raises(ValueError, match="8 poses at 0.5 s"):
            navsim_agent.MojitoAgent(trajectory_sampling=sampling, preset="tiny", model_overrides=TINY)
    agent = navsim_agent.MojitoAgent(trajectory_sampling=ns.TrajectorySampling(num_poses=8, time_horizon=4),
                                     preset="tiny", model_overrides=TINY)
    assert agent._trajectory_sampling.interval_length == 0.5  # noqa: SLF001 - the base class's attribute


def test_a_camera_only_model_asks_for_no_lidar_and_runs_without_one(navsim_agent):
    agent = navsim_agent.MojitoAgent(preset="tiny", model_overrides={**TINY, "modalities": ["camera"]})
    assert agent.get_sensor_config().lidar_pc is False
    features = agent.get_feature_builders()[0].compute_features(_agent_input(lidar=False))
    assert not any(k.startswith("lidar") for k in features)
    assert agent.compute_trajectory(_agent_input(lidar=False)).poses.shape == (8, 3)


def test_a_missing_sensor_is_named_or_masked_when_trained_with_dropout(navsim_agent):
    strict = navsim_agent.MojitoAgent(preset="tiny", model_overrides={**TINY, "sensor_dropout": 0.0})
    with pytest.raises(ValueError, match="cam_l0"):
        strict.compute_trajectory(_agent_input(missing=("cam_l0",)))
    with pytest.raises(ValueError, match="lidar_pc"):
        strict.compute_trajectory(_agent_input(lidar=False))
    lenient = navsim_agent.MojitoAgent(preset="tiny", model_overrides={**TINY, "sensor_dropout": 0.5})
    features = lenient.get_feature_builders()[0].compute_features(_agent_input(missing=("cam_r0",)))
    assert bool(features["sensors_missing"]) and float(features["image"].abs().sum()) == 0.0
    with torch.no_grad():  # weights that make the plan depend on every input (adaLN-Zero starts it constant)
        for p in lenient.model.parameters():
            p.normal_(0.0, 0.05, generator=torch.Generator().manual_seed(p.numel()))

    def plan(agent_input):
        torch.manual_seed(0)  # the same diffusion noise for each call
        return lenient.compute_trajectory(agent_input).poses

    # masking every sensor key: the plan depends on the status alone, whatever the sensor arrays hold
    masked_a, masked_b = plan(_agent_input(missing=("cam_r0",))), plan(_agent_input(seed=3, lidar=False))
    np.testing.assert_allclose(masked_a, masked_b, rtol=0, atol=1e-5)
    seen_a, seen_b = plan(_agent_input(seed=1)), plan(_agent_input(seed=2))
    assert np.abs(seen_a - seen_b).max() > 1e-3 and np.abs(seen_a - masked_a).max() > 1e-3
    assert np.all(np.isfinite(masked_a))


def test_inference_features_equal_the_training_cache_bit_for_bit(monkeypatch, tmp_path):
    from mojito.data import FeatureCache, SceneFilter, SceneLoader, to_item
    from mojito.data.split import feature_config
    from mojito.synth import SynthConfig, synthesize

    synthesize(tmp_path, SynthConfig(logs=1, seed=0, split="mini", width=160, height=90, workers=1), progress=False)
    loader = SceneLoader(tmp_path, "mini", SceneFilter(frame_interval=1))
    for version in ("v1.1", "v2"):
        module = _import_agent(monkeypatch, version)
        for overrides in ({}, {"lidar_tokenizer": "fps_knn"}, {"modalities": ["camera"]}):
            agent = module.MojitoAgent(preset="tiny", model_overrides={**TINY, **overrides})
            cache = FeatureCache(tmp_path / "cache", feature_config(agent.model.config))
            for token in loader.tokens[:2]:
                scene = loader[token]
                cache.build([scene], progress=False)
                agent_input = ns.agent_input_from_frames(scene.frames, scene.sensor_root, agent.get_sensor_config())
                got = agent.get_feature_builders()[0].compute_features(agent_input)
                want = to_item(cache.load(token))
                if overrides.get("lidar_tokenizer") == "fps_knn":
                    from mojito.data import FeatureDataset

                    want = FeatureDataset(cache, [token], regroup=(agent.model.config.num_pillars,
                                                                   agent.model.config.points_per_pillar))[0]
                for key in ("image", "status", "lidar_points", "lidar_centers", "lidar_mask"):
                    if key in want:
                        assert torch.equal(got[key], want[key]), (version, overrides, token, key)
                    else:
                        assert key not in got


def test_agent_trains_through_navsims_loss_and_optimizers(navsim_agent):
    agent = navsim_agent.MojitoAgent(preset="tiny", model_overrides=TINY, batch_size=64, warmup_steps=2, max_steps=10)
    future = np.stack([np.arange(1, 9) * 3.0, np.zeros(8), np.zeros(8)], axis=1)
    targets = agent.get_target_builders()[0].compute_targets(ns.Scene(future))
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
    saved = torch.load(result.checkpoint, weights_only=True)["model"]
    for k, v in agent.model.state_dict().items():
        assert torch.equal(v, saved[k]), k
    assert agent.model.config.depth == TINY["depth"]


def test_import_without_navsim_names_what_is_missing(monkeypatch):
    monkeypatch.setitem(sys.modules, "navsim", None)
    monkeypatch.delitem(sys.modules, "mojito.agents.navsim", raising=False)
    with pytest.raises(ImportError, match="NAVSIM"):
        importlib.import_module("mojito.agents.navsim")


def test_against_the_real_navsim_when_installed():
    pytest.importorskip("navsim.agents.abstract_agent", reason="NAVSIM is not installed (it is not on PyPI)")
    from navsim.agents.abstract_agent import AbstractAgent

    from mojito.agents.navsim import MojitoAgent

    agent = MojitoAgent(preset="tiny", model_overrides=TINY)
    assert isinstance(agent, AbstractAgent) and agent.get_sensor_config().get_sensors_at_iteration(3)
