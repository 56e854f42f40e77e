"""The MOJITO model: configs and sizes, masking, cross vs self joint attention, camera-only, the diffusion
sampler, planning determinism, bad batches, attention capture and a short overfit run (all CPU, small)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mojito.model import Mojito, MojitoConfig, example_batch
from mojito.model.batch import UNKNOWN_COMMAND, mirror_scenes, withhold_commands
from mojito.model.diffusion import VPSDE, dpm_solver_pp

# a very small config for properties that do not need `tiny`'s size
MICRO = dict(depth=2, width=64, heads=1, joint_heads=2, action_heads=2, image_size=(32, 64), num_pillars=16,
             points_per_pillar=8, pointnet_dims=(16, 16, 32), lidar_pos_hidden=16, freeze="none", drop_path=0.0,
             action_attn_dropout=0.0, rope_rescale=1.0, layerscale_init=0.5)


# These ops are small: one intra-op thread avoids OpenMP spin-waits on a shared 2-core machine.
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def randomized(cfg: MojitoConfig, seed: int = 0) -> Mojito:
    """A model in eval mode whose zero-initialised parts (joint outputs, adaLN, final layer) are random, so
    every path carries signal."""
    torch.manual_seed(seed)
    model = Mojito(cfg).eval()
    with torch.no_grad():
        for name, p in model.named_parameters():
            if p.dim() >= 1 and (p == 0).all():
                p.normal_(0, 0.05)
    return model


def noisy(B: int, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = gen(seed)
    return torch.randn(B, 8, 3, generator=g).clamp(-1, 1), 0.05 + 0.9 * torch.rand(B, generator=g)


# ------------------------------------------------------------------------------------------ config and sizes

def test_presets_and_overrides():
    tiny = MojitoConfig.preset("tiny")
    assert (tiny.image_size, tiny.num_pillars, tiny.points_per_pillar, tiny.point_features) == ((64, 256), 64, 32, 3)
    paper = MojitoConfig.preset("paper")
    assert (paper.depth, paper.width, paper.image_size, paper.num_pillars, paper.points_per_pillar) == \
        (12, 384, (256, 1024), 512, 64)
    assert MojitoConfig.preset("paper", depth=3).depth == 3
    with pytest.raises(ValueError, match="unknown preset"):
        MojitoConfig.preset("huge")
    with pytest.raises(ValueError, match="unknown MojitoConfig field"):
        MojitoConfig.preset("tiny", dpeth=3)
    with pytest.raises(ValueError, match="joint_attention"):
        MojitoConfig.preset("tiny", joint_attention="causal")
    with pytest.raises(ValueError, match="modalities"):
        MojitoConfig.preset("tiny", modalities=("lidar",))
    with pytest.raises(ValueError, match="patch_size"):
        MojitoConfig.preset("tiny", image_size=(60, 256))


def analytic_param_count(depth: int, parity: bool = True) -> int:
    """The paper structure counted from the layer shapes (docs/model.md §12, without the dead modules)."""
    d = 384
    lin = lambda i, o: i * o + o  # noqa: E731
    ln = 2 * d
    dino = ln + 3 * d * d + 2 * d + lin(d, d) + d + ln + 2 * lin(d, 1536) + lin(1536, d) + d
    eva = ln + 3 * d * d + 2 * d + lin(d, d) + ln + lin(d, 2048) + lin(1024, d) + ln  # + LayerNorm after the block
    action = ln + lin(d, 3 * d) + lin(d, d) + ln + lin(d, 4 * d) + lin(4 * d, d) + lin(d, 6 * d)  # DiT part
    action += ln + lin(d, 4 * d) + lin(4 * d, d)  # the plain MLP after the joint attention

    def joint_mod(n: int, with_query: bool) -> int:  # table, LN, k, v, k-RMSNorm (+ q, q-RMSNorm, o)
        return n * d + ln + 2 * lin(d, d) + d + ((2 * lin(d, d) + d) if with_query else 0)

    joint = joint_mod(1024, True) + joint_mod(512, True) + joint_mod(8, True)
    joint_last = joint_mod(1024, parity) + joint_mod(512, parity) + joint_mod(8, True)
    fixed = (3 * 16 * 16 * d + d)  # patch embed
    fixed += lin(3, 128) + 2 * 128 + lin(128, 256) + lin(512, 512) + 2 * 512 + lin(512, 512)  # PointNet
    fixed += lin(512, d) + lin(3, 128) + lin(128, d)  # encoder2trans, centre MLP
    fixed += lin(3, d) + 8 * d + lin(256, d) + lin(d, d) + lin(8, d)  # traj_proj + waypoint table, t-embedder, status
    fixed += ln + lin(d, 2 * d) + ln + lin(d, 2 * d) + 2 * ln + lin(2 * d, 3)  # final layer
    return fixed + depth * (dino + eva + action) + (depth - 1) * joint + joint_last


@pytest.mark.parametrize("depth, paper_m", [(3, 33.4), (6, 64.4), (9, 95.5), (12, 127.0)])
def test_parameter_counts_match_the_paper(depth, paper_m):
    with torch.device("meta"):  # no memory allocated
        model = Mojito(MojitoConfig.preset("paper", depth=depth))
    n = model.num_parameters()
    assert n == analytic_param_count(depth)
    assert abs(n / (paper_m * 1e6) - 1) < 0.015
    if depth == 12:
        assert 126e6 <= n <= 129e6
        with torch.device("meta"):
            lean = Mojito(MojitoConfig.preset("paper", parity_params=False))
        assert n - lean.num_parameters() == analytic_param_count(12) - analytic_param_count(12, parity=False)


def test_freezing_policies():
    with torch.device("meta"):
        ref = Mojito(MojitoConfig.preset("paper"))
        none = Mojito(MojitoConfig.preset("paper", freeze="none"))
    frozen = {n for n, p in ref.named_parameters() if not p.requires_grad}
    assert "layers.0.image.attn.qkv.weight" in frozen and "layers.0.image.mlp.w1.weight" not in frozen
    assert "layers.3.lidar.attn.q_bias" in frozen and "layers.3.lidar.attn.proj.weight" not in frozen
    assert "lidar_embed.pos_embed.0.weight" in frozen and "lidar_embed.encoder.first_conv.0.weight" not in frozen
    assert "layers.11.joint.mods.0.q.weight" in frozen  # parity parameters, never computed
    assert 112e6 < ref.num_parameters(trainable_only=True) < 114e6  # reference: about 113 M trainable
    assert none.num_parameters(trainable_only=True) == none.num_parameters() - 591_360 - 2 * 384


# ------------------------------------------------------------------------------------------ masking

@pytest.mark.parametrize("joint", ["self", "cross"])
def test_padded_pillars_have_no_effect_when_masked(joint):
    cfg = MojitoConfig.preset("tiny", **MICRO, joint_attention=joint)
    model = randomized(cfg)
    batch = example_batch(cfg, 3, gen(0))
    x, t = noisy(3)
    other = dict(batch)
    pad = ~batch["lidar_mask"]
    assert pad.any()
    g = gen(7)
    other["lidar_points"] = torch.where(pad[..., None, None], torch.randn(batch["lidar_points"].shape, generator=g) * 5,
                                        batch["lidar_points"])
    other["lidar_centers"] = torch.where(pad[..., None], torch.randn(batch["lidar_centers"].shape, generator=g) * 9,
                                         batch["lidar_centers"])
    a, b = model(batch, x, t), model(other, x, t)
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    # in training mode too (BatchNorm statistics come from real pillars only)
    model.train()
    torch.manual_seed(3)
    a = model(batch, x, t)
    torch.manual_seed(3)
    b = model(other, x, t)
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    # ... and without the mask the padding does change the output (the test can fail)
    model = randomized(cfg.replace(padding_mask=False))
    assert (model(batch, x, t) - model(other, x, t)).abs().max() > 1e-4


def test_scene_without_any_real_pillar_is_finite():
    cfg = MojitoConfig.preset("tiny", **MICRO)
    model = randomized(cfg)
    batch = example_batch(cfg, 2, gen(0))
    batch["lidar_mask"][0] = False
    batch["lidar_points"][0] = 0
    x, t = noisy(2)
    assert torch.isfinite(model(batch, x, t)).all()


def uni3d_pointnet(enc, points: torch.Tensor) -> torch.Tensor:
    """Uni3D's group encoder as its authors write it: channel-major 1x1 convolutions, max-pooling, the global
    feature concatenated in front of every point's: what MiniPointNet's point-major forward must equal."""
    f = enc.first_conv(points.transpose(1, 2))
    g = f.max(dim=2, keepdim=True).values.expand_as(f)
    return enc.second_conv(torch.cat([g, f], dim=1)).max(dim=2).values


@pytest.mark.parametrize("mode", ["train", "eval"])
def test_point_major_pointnet_equals_uni3d_convolutions(mode):
    from mojito.model.layers import MiniPointNet

    torch.manual_seed(0)
    enc = MiniPointNet(3, 16, 24, 40)
    with torch.no_grad():  # non-trivial BatchNorm affine and running statistics
        for bn in (enc.first_conv[1], enc.second_conv[1]):
            bn.weight.uniform_(0.5, 1.5), bn.bias.normal_(0, 0.3)
            bn.running_mean.normal_(0, 0.3), bn.running_var.uniform_(0.5, 2.0)
    twin = MiniPointNet(3, 16, 24, 40)
    twin.load_state_dict(enc.state_dict())
    getattr(enc, mode)(), getattr(twin, mode)()
    points = torch.randn(37, 9, 3)
    points[3, 5:] = points[3, :1]  # a padded pillar: repeated points tie in the max-pool
    a_in, b_in = points.clone().requires_grad_(), points.clone().requires_grad_()
    a, b = enc(a_in), uni3d_pointnet(twin, b_in)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    weight = torch.randn_like(a)
    (a * weight).sum().backward(), (b * weight).sum().backward()
    torch.testing.assert_close(a_in.grad.sum(1), b_in.grad.sum(1), atol=1e-5, rtol=1e-5)
    for (name, pa), pb in zip(enc.named_parameters(), twin.parameters()):
        torch.testing.assert_close(pa.grad, pb.grad, atol=1e-4, rtol=1e-4, msg=name)
    for (name, sa), sb in zip(enc.named_buffers(), twin.buffers()):
        torch.testing.assert_close(sa, sb, msg=name)  # the same running statistics in training


def sensor_outputs(model: Mojito, batch, x, t) -> list[torch.Tensor]:
    """Image and LiDAR streams after every non-final joint attention, captured with forward hooks."""
    seen = []
    hooks = [layer.joint.register_forward_hook(lambda mod, inp, out: seen.append(torch.cat(out[:-1], dim=1)))
             for layer in model.layers[:-1]]
    try:
        model(batch, x, t)
    finally:
        for h in hooks:
            h.remove()
    return seen


@pytest.mark.parametrize("joint, changes", [("cross", False), ("self", True)])
def test_cross_mask_keeps_sensor_streams_independent_of_actions(joint, changes):
    cfg = MojitoConfig.preset("tiny", **(MICRO | dict(depth=3)), joint_attention=joint)
    model = randomized(cfg)
    batch = example_batch(cfg, 2, gen(0))
    x1, t = noisy(2, seed=1)
    x2, _ = noisy(2, seed=2)
    s1, s2 = sensor_outputs(model, batch, x1, t), sensor_outputs(model, batch, x2, t)
    diff = max((a - b).abs().max().item() for a, b in zip(s1, s2))
    assert (diff > 1e-4) if changes else (diff == 0.0)
    # the plan output depends on x_t in both modes
    assert (model(batch, x1, t) - model(batch, x2, t)).abs().max() > 1e-4


def test_cross_mode_cached_sensors_equal_the_full_joint_pass():
    cfg = MojitoConfig.preset("tiny", **(MICRO | dict(depth=3)), joint_attention="cross")
    model = randomized(cfg)
    batch = example_batch(cfg, 3, gen(0))
    x, t = noisy(3)
    full = model(batch, x, t)  # one SDPA per layer with the cross mask
    cached = model.denoise(model.cache_sensors(model.encode(batch)), x, t)  # sensors once, 8 tokens per eval
    torch.testing.assert_close(full, cached, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("modalities, padding", [(("camera", "lidar"), True), (("camera", "lidar"), False),
                                                  (("camera",), True)])
def test_dropped_scenes_plan_from_status_alone(modalities, padding):
    cfg = MojitoConfig.preset("tiny", **MICRO, modalities=modalities, padding_mask=padding)
    model = randomized(cfg)
    batch = example_batch(cfg, 4, gen(0))
    other = dict(batch, image=torch.rand(batch["image"].shape, generator=gen(5)))
    if cfg.use_lidar:
        other["lidar_points"] = torch.randn(batch["lidar_points"].shape, generator=gen(6))
    x, t = noisy(4)
    drop = torch.tensor([True, False, True, False])
    a = model.denoise(model.encode(batch, drop), x, t)
    b = model.denoise(model.encode(other, drop), x, t)
    torch.testing.assert_close(a[drop], b[drop], atol=1e-6, rtol=0)  # sensors cannot reach dropped scenes
    assert (a[~drop] - b[~drop]).abs().amin(dim=(1, 2)).gt(0).all()  # ... and do reach the others
    torch.testing.assert_close(a[~drop], model(batch, x, t)[~drop], atol=1e-6, rtol=0)
    # the status still conditions a dropped scene's plan
    moved = dict(batch, status=batch["status"] + 1.0)
    assert (model.denoise(model.encode(moved, drop), x, t)[drop] - a[drop]).abs().max() > 1e-4


def test_status_mlp_encoder_conditions_the_plan():
    base = randomized(MojitoConfig.preset("tiny", **MICRO))
    model = randomized(base.config.replace(status_mlp=True))
    d = base.config.width
    assert model.num_parameters() - base.num_parameters() == d * d + d  # the added Linear(width, width)
    batch = example_batch(model.config, 2, gen(0))
    x, t = noisy(2)
    moved = dict(batch, status=batch["status"] * 1.5)
    assert (model(moved, x, t) - model(batch, x, t)).abs().max() > 1e-4


def test_sensor_dropout_acts_in_training_only():
    cfg = MojitoConfig.preset("tiny", **MICRO, sensor_dropout=0.5)
    model = randomized(cfg)
    batch = example_batch(cfg, 8, gen(0))
    eval_loss = [model.loss(batch, gen(1))["loss"] for _ in range(2)]
    assert eval_loss[0] == eval_loss[1] == randomized(cfg.replace(sensor_dropout=0.0)).loss(batch, gen(1))["loss"]
    model.train()
    train_loss = model.loss(batch, gen(1))["loss"]
    model.config = cfg.replace(sensor_dropout=0.0)  # same weights, same draws, no dropout
    assert model.loss(batch, gen(1))["loss"] != train_loss
    with pytest.raises(ValueError, match="sensor_dropout"):
        cfg.replace(sensor_dropout=1.0)


def test_mirror_scenes_mirrors_the_chosen_scenes_and_is_an_involution():
    cfg = MojitoConfig.preset("tiny", **MICRO)
    batch = example_batch(cfg, 4, gen(0))
    batch["status"][:, 5] = 0.3  # some lateral velocity to flip
    which = torch.tensor([True, False, True, False])
    m = mirror_scenes(batch, which)
    for key in batch:
        assert torch.equal(m[key][~which], batch[key][~which]), key
        assert torch.equal(mirror_scenes(m, which)[key], batch[key]), key
    assert torch.equal(m["image"][0], batch["image"][0].flip(-1))
    assert torch.equal(m["status"][0, [0, 1, 2, 3]], batch["status"][0, [2, 1, 0, 3]])  # left <-> right
    assert torch.equal(m["status"][0, 4:], batch["status"][0, 4:] * torch.tensor([1.0, -1, 1, -1]))
    assert torch.equal(m["target"][0], batch["target"][0] * torch.tensor([1.0, -1, -1]))
    assert torch.equal(m["lidar_points"][0][..., [0, 2]], batch["lidar_points"][0][..., [0, 2]])
    assert torch.equal(m["lidar_points"][0][..., 1], -batch["lidar_points"][0][..., 1])
    assert torch.equal(m["lidar_mask"], batch["lidar_mask"])


def test_mirrored_tokens_are_the_tokens_of_the_mirrored_cloud():
    """Negating centre y and point dy of PillarGroup's tokens gives the tokens of the cloud with y negated (as
    sets: the token order is by density and cell index). Clouds sparse enough that every point is kept."""
    from mojito.lidar import pillar_group

    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(0.1, 31.9, 300), rng.uniform(-15.9, 15.9, 300), rng.uniform(-2, 3, 300)])
    kw = dict(num_pillars=512, points_per_pillar=64, seed=0)
    a, b = pillar_group(cloud, **kw), pillar_group(cloud * [1.0, -1.0, 1.0], **kw)
    which = torch.ones(1, dtype=torch.bool)
    fake = {"image": torch.zeros(1, 3, 2, 2), "status": torch.zeros(1, 8),
            "lidar_points": torch.as_tensor(a.points[None]), "lidar_centers": torch.as_tensor(a.centers[None])}
    m = mirror_scenes(fake, which)

    def token_set(points, centers, mask):
        return sorted((tuple(np.round(c, 5)), tuple(sorted(map(tuple, np.round(p, 5)))))
                      for p, c, ok in zip(points, centers, mask) if ok)

    assert token_set(m["lidar_points"][0].numpy(), m["lidar_centers"][0].numpy(), a.mask) == \
        token_set(b.points, b.centers, b.mask)


def test_command_dropout_is_validated_and_the_tiny_preset_uses_it():
    assert MojitoConfig.preset("tiny").command_dropout == 0.25 and MojitoConfig.preset("paper").command_dropout == 0.0
    for bad in (1.0, -0.1, 2):
        with pytest.raises(ValueError, match=r"command_dropout must be in \[0, 1\)"):
            MojitoConfig.preset("tiny", command_dropout=bad)
    for bad in ("0.25", True, None):
        with pytest.raises(TypeError, match="command_dropout must be a number"):
            MojitoConfig.preset("tiny", command_dropout=bad)


def _statuses_encoded(model: Mojito, batch: dict, monkeypatch) -> torch.Tensor:
    """The status that `loss` hands to `encode` (one loss call, generator seed 1)."""
    seen = []
    encode = model.encode

    def spy(b, drop_sensors=None):
        seen.append(b["status"].clone())
        return encode(b, drop_sensors)

    monkeypatch.setattr(model, "encode", spy)
    model.loss(batch, gen(1))
    monkeypatch.undo()
    assert len(seen) == 1
    return seen[0]


def test_command_dropout_withholds_the_command_in_training_only(monkeypatch):
    cfg = MojitoConfig.preset("tiny", **MICRO, command_dropout=0.999)
    batch = example_batch(cfg, 16, gen(0))
    batch["status"][:, :4] = torch.eye(4)[torch.arange(16) % 3]  # recorded left / straight / right
    unknown = torch.tensor(UNKNOWN_COMMAND).expand(16, 4)
    model = randomized(cfg).train()
    seen = _statuses_encoded(model, batch, monkeypatch)
    assert torch.equal(seen[:, :4], unknown)  # every command withheld ...
    assert torch.equal(seen[:, 4:], batch["status"][:, 4:])  # ... and nothing else of the status touched
    assert torch.equal(_statuses_encoded(model.eval(), batch, monkeypatch), batch["status"])  # eval: recorded
    plain = randomized(cfg.replace(command_dropout=0.0)).train()
    assert torch.equal(_statuses_encoded(plain, batch, monkeypatch), batch["status"])  # 0: recorded
    # with every scene mirrored as well, the withheld command stays unknown and the lateral terms flip
    both = randomized(cfg.replace(mirror_augment=1.0)).train()
    seen = _statuses_encoded(both, batch, monkeypatch)
    assert torch.equal(seen[:, :4], unknown)
    assert torch.equal(seen[:, 4:], batch["status"][:, 4:] * torch.tensor([1.0, -1, 1, -1]))


def test_command_dropout_withholds_about_its_fraction(monkeypatch):
    cfg = MojitoConfig.preset("tiny", **MICRO, command_dropout=0.25, sensor_dropout=0.0)
    batch = example_batch(cfg, 64, gen(0))
    batch["status"][:, :4] = torch.eye(4)[torch.arange(64) % 3]
    seen = _statuses_encoded(randomized(cfg).train(), batch, monkeypatch)
    withheld = (seen[:, :4] == torch.tensor(UNKNOWN_COMMAND)).all(1)
    assert 6 <= int(withheld.sum()) <= 26  # 16 expected of 64
    assert torch.equal(seen[~withheld], batch["status"][~withheld])


def test_withheld_commands_stay_unknown_under_mirroring():
    cfg = MojitoConfig.preset("tiny", **MICRO)
    batch = example_batch(cfg, 6, gen(0))
    batch["status"][:, :4] = torch.eye(4)[[0, 2, 1, 0, 2, 3]]
    withheld = torch.tensor([True, True, False, False, False, True])
    mirrored = torch.tensor([True, False, True, True, False, True])
    a = mirror_scenes(withhold_commands(batch, withheld), mirrored)
    b = withhold_commands(mirror_scenes(batch, mirrored), withheld)
    for key in batch:
        assert torch.equal(a[key], b[key]), key
    assert torch.equal(a["status"][withheld, :4], torch.tensor(UNKNOWN_COMMAND).expand(3, 4))
    # the others: straight kept, left mirrored to right, right kept
    assert torch.equal(a["status"][~withheld, :4], torch.eye(4)[[1, 2, 2]])
    assert torch.equal(withhold_commands(batch, torch.zeros(6, dtype=torch.bool))["status"], batch["status"])


def test_mirror_augment_mirrors_in_training_only():
    cfg = MojitoConfig.preset("tiny", **MICRO, mirror_augment=1.0)
    model = randomized(cfg)
    batch = example_batch(cfg, 4, gen(0))
    plain = randomized(cfg.replace(mirror_augment=0.0))
    assert model.loss(batch, gen(1))["loss"] == plain.loss(batch, gen(1))["loss"]  # eval: never mirrored
    model.train(), plain.train()
    mirrored = mirror_scenes(batch, torch.ones(4, dtype=torch.bool))
    # the mirror draw comes after every other draw, so the same generator gives the same t and noise
    torch.testing.assert_close(model.loss(batch, gen(1))["loss"], plain.loss(mirrored, gen(1))["loss"])
    assert model.loss(batch, gen(1))["loss"] != plain.loss(batch, gen(1))["loss"]
    with pytest.raises(ValueError, match="mirror_augment"):
        cfg.replace(mirror_augment=1.5)
    with pytest.raises(ValueError, match="point_features"):
        cfg.replace(point_features=4)


def test_camera_only_runs_without_lidar_keys():
    cfg = MojitoConfig.preset("tiny", **MICRO, modalities=("camera",))
    model = randomized(cfg)
    batch = {k: v for k, v in example_batch(cfg, 2, gen(0)).items() if not k.startswith("lidar")}
    assert model.plan(batch, generator=gen(1)).shape == (2, 1, 8, 3)
    assert torch.isfinite(model.loss(batch)["loss"])
    assert not any(n.startswith("lidar_embed") or ".lidar." in n for n, _ in model.named_parameters())


# ------------------------------------------------------------------------------------------ diffusion

def test_vpsde_schedule_and_reference_time_grid():
    sde = VPSDE(0.1, 20.0)
    t = torch.linspace(1e-3, 1, 50, dtype=torch.float64)
    torch.testing.assert_close(sde.alpha(t) ** 2 + sde.sigma(t) ** 2, torch.ones_like(t))
    torch.testing.assert_close(sde.t_of_lam(sde.lam(t)), t)
    grid = sde.time_grid(2, 1.0, 1e-3)  # the authors' 2-step grid: 1.0 -> 0.3046 -> 0.001
    assert grid[0].item() == pytest.approx(1.0) and grid[2].item() == pytest.approx(1e-3)
    assert grid[1].item() == pytest.approx(0.3046, abs=5e-4)
    assert sde.lam(grid).tolist() == pytest.approx([-5.025, -0.234, 4.558], abs=2e-3)


def test_training_times_uniform_in_t_or_in_log_snr():
    cfg = MojitoConfig(**MICRO)
    u = torch.linspace(0, 1, 10001)[:-1]
    torch.testing.assert_close(Mojito(cfg).training_times(u), cfg.t_min + (1 - cfg.t_min) * u)
    model = Mojito(cfg.replace(time_sampling="log_snr"))
    t = model.training_times(u).double()
    assert t.min() >= cfg.t_min and t.max() <= 1 and bool((t.diff() < 0).all())  # lambda falls as t rises
    lam = model.sde.lam(t).numpy()
    lo, hi = (float(model.sde.lam(torch.tensor(v, dtype=torch.float64))) for v in (1.0, cfg.t_min))
    np.testing.assert_allclose(lam, lo + (hi - lo) * u.double().numpy(), atol=1e-4)  # uniform in lambda
    # a quarter of the draws where x_t is informative (t < 0.03), against 3 % of uniform ones
    assert 0.2 < float((t < 0.03).double().mean()) < 0.3
    with pytest.raises(ValueError, match="time_sampling"):
        MojitoConfig(**MICRO, time_sampling="cosine")


def test_preconditioning_is_the_posterior_of_a_gaussian_and_copies_x_t_at_small_t():
    """With sigma_data, c_skip x_t is E[x0 | x_t] and c_out the posterior std for x0 ~ N(0, sigma_data^2):
    checked by least squares on samples (numpy), and an untrained network (zero final layer) returns x_t
    itself at small t; with sigma_data 0 the output is the network's alone."""
    sd = 0.5
    model = Mojito(MojitoConfig(**MICRO, sigma_data=sd))
    rng = np.random.default_rng(0)
    x0 = rng.normal(0, sd, 200_000)
    eps = rng.normal(size=x0.size)
    for t in (0.01, 0.1, 0.3, 0.6, 1.0):
        tt = torch.tensor([t])
        a, s = float(model.sde.alpha(tt)), float(model.sde.sigma(tt))
        xt = a * x0 + s * eps
        slope = float(xt @ x0 / (xt @ xt))  # least-squares fit x0 ~ slope * x_t
        skip, out, scale_in = (float(c) for c in model.preconditioning(tt))
        assert skip == pytest.approx(slope, rel=0.02, abs=5e-3)  # (standard error 1e-3)
        assert out == pytest.approx(float(np.std(x0 - slope * xt)), rel=0.02)
        assert scale_in == pytest.approx(1 / float(np.std(xt)), rel=0.02)
    ctx = model.encode(example_batch(model.config, 2, gen(0)))
    x_t, _ = noisy(2)
    small = torch.full((2,), model.config.t_min)
    with torch.no_grad():
        torch.testing.assert_close(model.denoise(ctx, x_t, small), x_t, atol=2e-3, rtol=0)
        plain = Mojito(MojitoConfig(**MICRO))
        assert plain.preconditioning(small) is None
        assert bool((plain.denoise(plain.encode(example_batch(plain.config, 2, gen(0))), x_t, small) == 0).all())
    with pytest.raises(ValueError, match="sigma_data"):
        MojitoConfig(**MICRO, sigma_data=-1.0)


def test_dpm_solver_counts_evaluations_and_recovers_a_known_x0():
    sde = VPSDE()
    target = torch.tensor([[0.3, -0.2, 0.1]]).expand(2, 8, 3)
    calls = []

    def oracle(x, t):  # a perfect x0 model
        calls.append(float(t[0]))
        return target

    for steps in (1, 2, 3, 5):
        calls.clear()
        out = dpm_solver_pp(oracle, torch.randn(2, 8, 3, generator=gen(0)), sde, steps=steps)
        assert len(calls) == steps + 1 and calls[-1] == pytest.approx(1e-3)
        torch.testing.assert_close(out, target)

    # a model whose x0 guess is affine in x_t: the solver's x_t must follow the DDIM (first-order) update
    def affine(x, t):
        return 0.5 * x

    x_T = torch.randn(1, 8, 3, generator=gen(1))
    ts = sde.time_grid(2)
    a, s, lam = sde.alpha(ts), sde.sigma(ts), sde.lam(ts)
    x = x_T.double()
    for i in (1, 2):  # both steps are first order with 2 steps (lower_order_final)
        x = s[i] / s[i - 1] * x - a[i] * torch.expm1(-(lam[i] - lam[i - 1])) * affine(x, None)
    expected = affine(x, None).float()
    torch.testing.assert_close(dpm_solver_pp(affine, x_T, sde, steps=2), expected, atol=1e-5, rtol=1e-5)


def test_plan_is_deterministic_finite_and_shaped():
    cfg = MojitoConfig.preset("tiny", **MICRO)
    model = randomized(cfg)
    model.train()  # plan switches to eval itself and restores the mode
    batch = example_batch(cfg, 2, gen(0))
    p1 = model.plan(batch, num_samples=4, steps=2, generator=gen(5))
    p2 = model.plan(batch, num_samples=4, steps=2, generator=gen(5))
    p3 = model.plan(batch, num_samples=4, steps=2, generator=gen(6))
    assert model.training
    assert p1.shape == (2, 4, 8, 3) and torch.isfinite(p1).all()
    assert torch.equal(p1, p2) and not torch.equal(p1, p3)
    assert (p1[:, 0] - p1[:, 1]).abs().max() > 1e-4  # samples of one scene differ
    p5 = model.plan(batch, steps=5, generator=gen(5))
    assert p5.shape == (2, 1, 8, 3) and torch.isfinite(p5).all()


def test_heading_uses_one_space_in_training_and_sampling():
    """The fix of the reference's inconsistency: the network's heading channel is the normalised x0 in both
    the loss and the sampler, and de-normalisation is the exact inverse of normalisation."""
    cfg = MojitoConfig.preset("tiny", **MICRO)
    model = Mojito(cfg)
    traj = example_batch(cfg, 3, gen(0))["target"]
    torch.testing.assert_close(model.denormalize_traj(model.normalize_traj(traj)), traj)
    lo, hi = zip(*cfg.traj_range)
    torch.testing.assert_close(model.normalize_traj(torch.tensor([lo, hi])), torch.tensor([[-1.0] * 3, [1.0] * 3]))
    # a model that always predicts x0 = n gives exactly denormalize(n) from plan (no tanh on the heading)
    with torch.no_grad():
        model.final.head[-1].weight.zero_()
        model.final.head[-1].bias.copy_(torch.tensor([0.1, -0.3, 0.7]))
    plan = model.plan(example_batch(cfg, 1, gen(1)), generator=gen(2))
    expected = model.denormalize_traj(torch.tensor([0.1, -0.3, 0.7]))
    torch.testing.assert_close(plan[0, 0], expected.expand(8, 3))


# ------------------------------------------------------------------------------------------ API and errors

def test_bad_batches_raise_clear_errors():
    cfg = MojitoConfig.preset("tiny", **MICRO)
    model = Mojito(cfg)
    good = example_batch(cfg, 2, gen(0))

    def broken(**change):
        b = dict(good)
        for k, v in change.items():
            if v is None:
                b.pop(k)
            else:
                b[k] = v
        return b

    with pytest.raises(ValueError, match="missing key.*lidar_mask"):
        model.plan(broken(lidar_mask=None))
    with pytest.raises(ValueError, match="missing key.*target"):
        model.loss(broken(target=None))
    with pytest.raises(ValueError, match=r"image.*shape"):
        model.plan(broken(image=torch.rand(2, 3, 32, 32)))
    with pytest.raises(ValueError, match="batch size"):
        model.plan(broken(status=torch.zeros(3, 8)))
    with pytest.raises(TypeError, match="bool"):
        model.plan(broken(lidar_mask=good["lidar_mask"].float()))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        model.plan(broken(image=good["image"] * 255))
    with pytest.raises(ValueError, match="NaN"):
        model.plan(broken(status=torch.full((2, 8), float("nan"))))
    with pytest.raises(TypeError, match="dict"):
        model.plan([good])
    with pytest.raises(ValueError, match="num_samples"):
        model.plan(good, num_samples=0)
    with pytest.raises(ValueError, match="steps"):
        model.plan(good, steps=0)
    with pytest.raises(TypeError, match="MojitoConfig"):
        Mojito({"depth": 2})


def test_attention_capture_is_off_by_default_and_shaped_when_on():
    cfg = MojitoConfig.preset("tiny", **MICRO)
    model = randomized(cfg)
    batch = example_batch(cfg, 2, gen(0))
    assert all(layer.joint.record is None for layer in model.layers)
    with model.record_attention() as maps:
        model.plan(batch, num_samples=1, steps=2, generator=gen(1))
    assert all(layer.joint.record is None for layer in model.layers)
    rows, cols = cfg.grid
    assert len(maps) == 3  # one per network evaluation
    for m in maps:
        assert m.shape == (2, cfg.depth, rows, cols)
        s = m.sum(dim=(2, 3))  # part of the softmax mass, on image keys only
        assert ((s > 0) & (s < 1)).all()
    # cross mode (cached sensor keys) captures the same way
    model = randomized(cfg.replace(joint_attention="cross"))
    with model.record_attention() as maps:
        model.plan(batch, generator=gen(1))
    assert len(maps) == 3 and maps[0].shape == (2, cfg.depth, rows, cols)


def test_cross_mode_cached_sensors_record_the_same_attention():
    """The cached sensor pass runs joint attention without action queries: it must record nothing."""
    cfg = MojitoConfig.preset("tiny", **MICRO).replace(joint_attention="cross")
    model = randomized(cfg).eval()
    batch = example_batch(cfg, 2, gen(0))
    x = torch.randn(2, cfg.num_waypoints, 3, generator=gen(2))
    t = torch.full((2,), 0.5)
    with torch.no_grad():
        ctx = model.encode(batch)
        with model.record_attention() as full:
            model.denoise(ctx, x, t)
        with model.record_attention() as cached:
            model.denoise(model.cache_sensors(ctx), x, t)
    assert len(full) == len(cached) == 1
    torch.testing.assert_close(cached[0], full[0], atol=1e-5, rtol=1e-4)


def test_tiny_overfits_a_fixed_batch():
    cfg = MojitoConfig.preset("tiny")
    torch.manual_seed(0)
    model = Mojito(cfg)
    batch = example_batch(cfg, 2, gen(0))

    def eval_loss() -> float:
        model.eval()
        with torch.no_grad():
            v = sum(model.loss(batch, generator=gen(s))["loss"].item() for s in range(4)) / 4
        model.train()
        return v

    start = eval_loss()
    steps = 200
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        loss = model.loss(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    assert eval_loss() < start / 10


def test_bfloat16_model_plans_in_float32():
    """A bf16-cast model (the GPU benchmark's setting) keeps RoPE, the trajectory scale and the solver state in
    float32: plans are float32, finite, and close to the float32 model's."""
    cfg = MojitoConfig.preset("tiny", **MICRO)
    model = randomized(cfg)
    batch = example_batch(cfg, 2, gen(0))
    ref = model.plan(batch, generator=gen(1))
    model = model.to(torch.bfloat16)
    half = {k: (v.to(torch.bfloat16) if v.is_floating_point() else v) for k, v in batch.items()}
    out = model.plan(half, generator=gen(1))
    assert out.dtype == torch.float32 and torch.isfinite(out).all()
    span = torch.tensor([hi - lo for lo, hi in cfg.traj_range])
    assert ((out - ref).abs() / span).max() < 0.05
