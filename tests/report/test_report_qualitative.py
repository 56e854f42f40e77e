"""Attention capture against an explicit-softmax reference, the hook's no-cost-when-off promise, and figures."""

import math

import numpy as np
import pytest
import torch
from mojito.model import Mojito, MojitoConfig, example_batch, layers
from mojito.report.qualitative import attention_maps, plot_attention, plot_fan, plot_instructions, plot_samples
from mojito.data.split import Split
from mojito.synth import WorldConfig, WorldSpec, synthesize_world

MICRO = dict(depth=3, width=32, heads=2, joint_heads=2, action_heads=2, image_size=(32, 128), num_pillars=16,
             points_per_pillar=8, pointnet_dims=(16, 16, 32), lidar_pos_hidden=16, adaln_zero=False)
WORLD = WorldSpec(train_logs=3, val_logs=1, test_logs=1, seed=0, world=WorldConfig(num_frames=34))  # as in eval/test_eval_instructions.py


def _model(**over):
    torch.manual_seed(0)
    model = Mojito(MojitoConfig.preset("tiny", **{**MICRO, **over})).eval()
    for p in model.parameters():  # zero-initialised output projections would hide the later blocks' inputs
        if p.dim() >= 2 and not p.abs().any():
            torch.nn.init.normal_(p, std=0.05)
    return model


def _batch(model, n=2):
    b = example_batch(model.config, n, generator=torch.Generator().manual_seed(1))
    b["lidar_mask"][:, -5:] = False  # some padded pillars: masked keys must get no weight
    return b


class ExplicitAttention:
    """Replaces SDPA inside the model with softmax(QK^T/sqrt(d)) V written out, keeping the weights of every
    call that carries the 8 action queries last: an independent reference for the hook's averages."""

    def __init__(self, num_image: int, num_actions: int = 8) -> None:
        self.num_image, self.num_actions, self.calls = num_image, num_actions, []

    def __call__(self, q, k, v, attn_mask=None, **kw):
        scores = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1])
        if attn_mask is not None:
            scores = scores.masked_fill(~attn_mask, float("-inf"))
        w = scores.softmax(-1)
        if k.shape[2] > self.num_image + self.num_actions:  # a joint attention call (not an image/LiDAR block)
            self.calls.append(w[:, :, -self.num_actions:, : self.num_image].mean(dim=(1, 2)))
        return w @ v


@pytest.mark.parametrize("mode", ["self", "cross"])
def test_attention_maps_match_an_explicit_softmax(monkeypatch, mode):
    model = _model(joint_attention=mode)
    batch = _batch(model)
    maps = attention_maps(model, batch, steps=2, seed=5)
    cfg = model.config
    assert maps.shape == (2, cfg.depth, *cfg.grid)
    ref = ExplicitAttention(cfg.num_image_tokens)
    monkeypatch.setattr(layers.F, "scaled_dot_product_attention", ref)
    again = attention_maps(model, batch, steps=2, seed=5)
    np.testing.assert_allclose(again, maps, rtol=1e-4, atol=1e-6)  # the reference changes nothing
    evals = len(ref.calls) // cfg.depth
    assert evals == 3  # DPM-Solver++ with 2 steps: 3 network evaluations
    expected = torch.stack(ref.calls).view(evals, cfg.depth, 2, -1).mean(0).transpose(0, 1)
    np.testing.assert_allclose(maps.reshape(2, cfg.depth, -1), expected.numpy(), rtol=1e-4, atol=1e-6)
    share = maps.reshape(2, cfg.depth, -1).sum(-1)
    assert np.all(maps >= 0) and np.all(share < 1.0) and np.all(share > 0.0)
    assert len({round(float(s), 4) for s in share.ravel()}) > 1  # blocks attend differently


def test_the_hook_is_off_and_costs_nothing_afterwards():
    model = _model()
    batch = _batch(model)
    before = model.plan(batch, num_samples=2, generator=torch.Generator().manual_seed(0))
    attention_maps(model, batch)
    assert all(layer.joint.record is None for layer in model.layers)
    after = model.plan(batch, num_samples=2, generator=torch.Generator().manual_seed(0))
    assert torch.equal(before, after)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return synthesize_world(tmp_path_factory.getbasetemp() / "capabilities_world", WORLD, progress=False)


def test_figures_are_drawn(world, tmp_path):
    split = Split(world, "test")
    token = split.junction_tokens()[0]
    scene = split.scoring_scene(token)
    rng = np.random.default_rng(0)
    fan = np.cumsum(rng.normal([2.0, 0.0, 0.0], 0.3, size=(5, 2, 8, 3)), axis=2)
    paths = [plot_instructions(scene, {"turn left": fan[0], "go straight": fan[1, 0]}, tmp_path / "i.png"),
             plot_samples([{"scene": scene, "samples": fan[:, 0], "title": token}] * 2, tmp_path / "s.png", cols=2),
             plot_fan(scene, np.linspace(0, 1, 5), fan, tmp_path / "f.png")]
    image = np.zeros((64, 256, 3), np.uint8)
    paths.append(plot_attention(image, rng.random((3, 2, 16)) / 32, tmp_path / "a.png", blocks=[0, 2]))
    assert all(p.stat().st_size > 5_000 for p in paths)
    with pytest.raises(ValueError, match="out of range"):
        plot_attention(image, rng.random((3, 2, 16)), tmp_path / "b.png", blocks=[3])
