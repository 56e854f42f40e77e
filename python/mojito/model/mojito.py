"""The MOJITO planner: image, LiDAR and action streams fused by Modal Joint Attention in every layer, with
an anchor-free diffusion head (VP-SDE, x0 prediction, DPM-Solver++).

Per layer l, as the authors' code runs it (docs/model.md §3, §7):
  image  <- DINOv3 block l            (RoPE on the patch grid)
  lidar  <- LN_l(EVA02 block l)       (padded pillars masked as keys)
  action <- adaLN-gated self-attention + gated MLP, conditioned on time + status
  [image | lidar | action] <- Modal Joint Attention (one SDPA call over the concatenation)
  action <- plain pre-LN MLP
then a DiT final layer maps the 8 action tokens to normalised (x, y, heading) x0 predictions. In training,
an optional BEV head (config.bev_weight, not in the paper) decodes the last layer's sensor tokens into a BEV
semantic raster as an auxiliary loss.

What is computed once per plan (`encode`), not once per solver step: the image normalisation, patch
embedding and DINOv3 block 0, the pillar PointNet, centre MLP, EVA02 block 0 and its LayerNorm, and the
status embedding -- everything before the first joint attention. With `joint_attention="self"` the sensor
streams read the action tokens in every joint attention, so from layer 0's joint attention on they depend on
x_t and must be recomputed at every evaluation; that is the price of the authors' design. With "cross"
(sensor queries never see action keys) the whole sensor trunk is independent of x_t: `encode` runs it once
and stores every layer's sensor keys/values, and each solver evaluation runs only the 8 action tokens.

The file (about 460 lines) is the one planner class and its layer wiring: initialisation, freezing, encoding,
denoising, the losses and the sampler read best side by side.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Iterator

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .config import MojitoConfig
from .diffusion import VPSDE, dpm_solver_pp
from .batch import mirror_scenes, validate_batch, withhold_commands
from .layers import (ActionBlock, BevHead, DinoBlock, EvaBlock, FinalLayer, JointAttention, PatchEmbed,
                     PillarEmbed, TimestepEmbedder, rope_cos_sin, rope_periods)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
IGNORE = 255  # a `bev` raster of this value: no target for the scene (mojito.data.bev.IGNORE)


@dataclass
class Context:
    """What one plan computes once: sensor streams after layer 0's branch blocks (self) or every layer's
    sensor keys/values (cross), the attention masks and the status embedding. Batch = scenes x samples."""

    image: Tensor | None  # (B, T_img, C) after DINOv3 block 0 (self mode)
    lidar: Tensor | None  # (B, K, C) after EVA02 block 0 + LN (self mode; None when camera-only)
    status: Tensor  # (B, C) status embedding
    key_valid: Tensor | None  # (B, T_total) bool, None when nothing is masked
    sensor_kv: list[tuple[Tensor, Tensor]] | None = None  # cross mode: per layer (k, v), (B, h, T_sens, D)
    rope: tuple[Tensor, Tensor] | None = None  # RoPE cos/sin tables of the patch grid

    def repeat(self, n: int) -> "Context":
        """Each scene repeated n times (samples of one scene are adjacent)."""
        def rep(x):
            return None if x is None else x.repeat_interleave(n, dim=0)
        kv = None if self.sensor_kv is None else [(rep(k), rep(v)) for k, v in self.sensor_kv]
        return Context(rep(self.image), rep(self.lidar), rep(self.status), rep(self.key_valid), kv, self.rope)


class MojitoLayer(nn.Module):
    """One aligned layer: the image, LiDAR and action blocks and the joint attention binding them."""

    def __init__(self, cfg: MojitoConfig, index: int) -> None:
        super().__init__()
        last = index == cfg.depth - 1
        d = cfg.width
        lidar_dp = cfg.drop_path * index / max(cfg.depth - 1, 1)
        self.image = DinoBlock(d, cfg.heads, cfg.image_ffn_hidden, cfg.layerscale_init, cfg.drop_path)
        if cfg.use_lidar:
            self.lidar = EvaBlock(d, cfg.heads, cfg.lidar_mlp_hidden, lidar_dp)
            self.lidar_norm = nn.LayerNorm(d)
        self.action = ActionBlock(d, cfg.action_heads, cfg.action_mlp_hidden, cfg.action_attn_dropout)
        lengths = [cfg.num_image_tokens] + ([cfg.num_pillars] if cfg.use_lidar else []) + [cfg.num_waypoints]
        # In the last layer only the action stream's output is read: sensor queries/outputs exist only for
        # parameter parity with the paper (config.parity_params), frozen and never computed.
        sensor_q = not last or cfg.parity_params
        self.joint = JointAttention(d, cfg.joint_heads, lengths, [sensor_q] * (len(lengths) - 1) + [True])
        self.last = last

    def sensors(self, image: Tensor, lidar: Tensor | None, rope, lidar_mask: Tensor | None):
        """The image and LiDAR branch blocks of this layer."""
        image = self.image(image, rope)
        if lidar is not None:
            lidar = self.lidar_norm(self.lidar(lidar, lidar_mask))
        return image, lidar


class Mojito(nn.Module):
    """MOJITO planner. `loss(batch)` for training, `plan(batch, ...)` for (B, S, 8, 3) trajectories."""

    def __init__(self, config: MojitoConfig) -> None:
        super().__init__()
        if not isinstance(config, MojitoConfig):
            raise TypeError(f"Mojito expects a MojitoConfig, got {type(config).__name__}")
        self.config = cfg = config
        d = cfg.width
        self.sde = VPSDE(cfg.beta_min, cfg.beta_max)
        self.register_buffer("pixel_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        # RoPE periods and trajectory bounds are rebuilt in float32 on use, so a bf16 cast cannot coarsen them

        self.patch_embed = PatchEmbed(cfg.patch_size, d)
        if cfg.use_lidar:
            self.lidar_embed = PillarEmbed(cfg.point_features, cfg.pointnet_dims, cfg.lidar_pos_hidden, d)
        self.traj_proj = nn.Linear(3, d)
        if cfg.waypoint_pos_embed:
            self.traj_pos_embed = nn.Parameter(torch.zeros(1, cfg.num_waypoints, d))
        self.t_embed = TimestepEmbedder(d, cfg.time_scale)
        self.status_embed = (nn.Sequential(nn.Linear(cfg.status_dim, d), nn.SiLU(), nn.Linear(d, d)) if cfg.status_mlp
                             else nn.Linear(cfg.status_dim, d))
        self.layers = nn.ModuleList(MojitoLayer(cfg, i) for i in range(cfg.depth))
        self.final = FinalLayer(d)
        if cfg.bev_weight > 0:
            self.bev_head = BevHead(d, cfg.heads, self._num_sensor_tokens(), cfg.bev_grid, cfg.bev_patch,
                                    cfg.bev_channels)
        self.initialize_weights()
        self.set_freezing(cfg.freeze)

    # ---------------------------------------------------------------- initialisation and freezing
    def initialize_weights(self) -> None:
        """All init in one place (DiT style); pretrained weights, when loaded, overwrite the branches."""
        def linear_init(m: nn.Module) -> None:
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=0.02)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        # image and LiDAR branch blocks: timm/DINOv3 init (trunc-normal 0.02, zero bias); LayerScale set above
        for layer in self.layers:
            layer.image.apply(linear_init)
            if self.config.use_lidar:
                layer.lidar.apply(linear_init)
        # action branch: xavier-uniform Linear with zero bias, as DiT
        for m in [self.traj_proj, self.status_embed, self.final] + [layer.action for layer in self.layers]:
            for sub in m.modules():
                if isinstance(sub, nn.Linear):
                    nn.init.xavier_uniform_(sub.weight)
                    nn.init.zeros_(sub.bias)
        if self.config.bev_weight > 0:
            self.bev_head.apply(linear_init)
            nn.init.trunc_normal_(self.bev_head.queries, std=0.02)
            nn.init.trunc_normal_(self.bev_head.key_pos, std=0.02)
        if self.config.waypoint_pos_embed:  # unit scale, comparable to traj_proj(x_t) (0.02 is too weak to learn)
            nn.init.normal_(self.traj_pos_embed, std=1.0)
        # timestep MLP: normal(0.02), as DiT
        for sub in self.t_embed.mlp:
            if isinstance(sub, nn.Linear):
                nn.init.normal_(sub.weight, std=0.02)
                nn.init.zeros_(sub.bias)
        # joint attention: position tables trunc-normal 0.02; q/k/v xavier-normal, zero bias; outputs zero, so
        # at init every joint attention is the identity and pretrained branches see their usual inputs
        for layer in self.layers:
            for mod in layer.joint.mods:
                nn.init.trunc_normal_(mod.pos, std=0.02)
                for lin in (mod.q, mod.k, mod.v):
                    if lin is not None:
                        nn.init.xavier_normal_(lin.weight)
                        nn.init.zeros_(lin.bias)
                if mod.o is not None:
                    nn.init.zeros_(mod.o.weight)
                    nn.init.zeros_(mod.o.bias)
        if self.config.adaln_zero:
            # adaLN-Zero: every action block starts as identity, and the final layer predicts x0 = 0
            for layer in self.layers:
                nn.init.zeros_(layer.action.adaLN_modulation.weight)
                nn.init.zeros_(layer.action.adaLN_modulation.bias)
            nn.init.zeros_(self.final.adaLN_modulation.weight)
            nn.init.zeros_(self.final.adaLN_modulation.bias)
            nn.init.zeros_(self.final.head[-1].weight)
            nn.init.zeros_(self.final.head[-1].bias)

    def set_freezing(self, policy: str) -> None:
        """Set requires_grad by policy: "none"; "reference" (the authors: DINOv3 patch embed, norm1, attention
        and ls1; EVA02 qkv and q/v biases; the pillar centre MLP and encoder2trans); "backbones" (every
        parameter that a pretrained checkpoint provides, except the 3-channel first PointNet conv)."""
        for p in self.parameters():
            p.requires_grad_(True)
        unused = [m for mod in self.layers[-1].joint.mods[:-1] for m in (mod.q, mod.q_norm, mod.o) if m is not None]
        frozen: list[nn.Module | nn.Parameter] = list(unused)  # parity parameters: always frozen
        if policy != "none":
            frozen += self._pretrained_frozen(policy)
        for item in frozen:
            for p in ([item] if isinstance(item, nn.Parameter) else item.parameters()):
                p.requires_grad_(False)

    def _pretrained_frozen(self, policy: str) -> list[nn.Module | nn.Parameter]:
        frozen: list[nn.Module | nn.Parameter] = [self.patch_embed]
        for layer in self.layers:
            img = layer.image
            frozen += [img] if policy == "backbones" else [img.norm1, img.attn, img.ls1]
            if self.config.use_lidar:
                att = layer.lidar.attn
                frozen += [layer.lidar] if policy == "backbones" else [att.qkv, att.q_bias, att.v_bias]
        if self.config.use_lidar:
            frozen += [self.lidar_embed.pos_embed, self.lidar_embed.encoder2trans]
            if policy == "backbones":
                enc = self.lidar_embed.encoder
                frozen += [enc.first_conv[1], enc.first_conv[3], enc.second_conv]
        return frozen

    # ---------------------------------------------------------------- normalisation
    def _traj_bounds(self, like: Tensor) -> tuple[Tensor, Tensor]:
        lo, hi = torch.tensor(self.config.traj_range, dtype=torch.float32, device=like.device).unbind(-1)
        return lo, hi

    def normalize_traj(self, traj: Tensor) -> Tensor:
        """Metres/radians -> [-1, 1] per channel (linear; the same map in training and sampling)."""
        lo, hi = self._traj_bounds(traj)
        return (2 * (traj.float() - lo) / (hi - lo) - 1).to(traj.dtype)

    def denormalize_traj(self, traj: Tensor) -> Tensor:
        lo, hi = self._traj_bounds(traj)
        return ((traj.float() + 1) / 2 * (hi - lo) + lo).to(traj.dtype)

    # ---------------------------------------------------------------- network
    def encode(self, batch: dict[str, Tensor], drop_sensors: Tensor | None = None) -> Context:
        """Everything before the first joint attention; none of it depends on the noisy trajectory.
        `drop_sensors` (B,) bool masks every sensor key of those scenes out of the joint attention (their
        sensor streams still run but cannot reach the action tokens: config.sensor_dropout)."""
        cfg = self.config
        image = (batch["image"] - self.pixel_mean) / self.pixel_std
        img = self.patch_embed(image)  # (B, T_img, C)
        B = img.shape[0]
        lid = pillars = key_valid = None
        if cfg.use_lidar:
            pillars = batch["lidar_mask"] if cfg.padding_mask else None
            lid = self.lidar_embed(batch["lidar_points"], batch["lidar_centers"], pillars)  # (B, K, C)
            if pillars is not None:
                ones = pillars.new_ones
                key_valid = torch.cat([ones(B, cfg.num_image_tokens), pillars, ones(B, cfg.num_waypoints)], dim=1)
        if drop_sensors is not None:
            n_sens = self._num_sensor_tokens()
            if key_valid is None:
                key_valid = torch.ones(B, n_sens + cfg.num_waypoints, dtype=torch.bool, device=img.device)
            key_valid = key_valid.clone()
            key_valid[:, :n_sens] &= ~drop_sensors[:, None]
        ctx = Context(img, lid, self.status_embed(batch["status"]), key_valid, rope=self._rope())
        ctx.image, ctx.lidar = self.layers[0].sensors(img, lid, ctx.rope, self._lidar_mask(ctx))
        return ctx

    def cache_sensors(self, ctx: Context) -> Context:
        """Cross mode only: run the whole sensor trunk once (sensor queries see sensor keys only, exactly as
        under the cross mask) and keep every layer's sensor keys/values for the action queries."""
        if self.config.joint_attention != "cross":
            raise ValueError("sensor caching is exact only for joint_attention='cross'")
        img, lid = ctx.image, ctx.lidar
        n_sens = self._num_sensor_tokens()
        sens_mask = None if ctx.key_valid is None else ctx.key_valid[:, None, None, :n_sens]  # (B, 1, 1, T_sens)
        rope, lidar_mask = ctx.rope, self._lidar_mask(ctx)
        kv = []
        for i, layer in enumerate(self.layers):
            if i > 0:
                img, lid = layer.sensors(img, lid, rope, lidar_mask)
            streams = [img] + ([lid] if lid is not None else [])
            kv.append(layer.joint.kv(streams))
            if not layer.last:
                streams = layer.joint(streams, sens_mask, [True] * len(streams))
                img, lid = streams[0], (streams[1] if lid is not None else None)
        return Context(None, None, ctx.status, ctx.key_valid, kv, ctx.rope)

    def denoise(self, ctx: Context, x_t: Tensor, t: Tensor, sensors_out: list[Tensor] | None = None) -> Tensor:
        """Predict the normalised x0 (B, 8, 3) from x_t (B, 8, 3) at times t (B,), given `encode`'s context.
        With a `sensors_out` list (full pass only), the last layer's sensor tokens (B, T_sens, C) are appended
        to it (the auxiliary BEV head reads them)."""
        pre = self.preconditioning(t)
        cond = ctx.status + self.t_embed(t)  # (B, C)
        act = self.traj_proj((x_t if pre is None else pre[2] * x_t).to(self.traj_proj.weight.dtype))  # (B, 8, C)
        if self.config.waypoint_pos_embed:
            act = act + self.traj_pos_embed
        action_mask = None if ctx.key_valid is None else ctx.key_valid[:, None, None, :]  # (B, 1, 1, T)
        if ctx.sensor_kv is not None:  # cross mode with cached sensors: 8 action tokens per layer
            for layer, (k, v) in zip(self.layers, ctx.sensor_kv):
                act = layer.action(act, cond)
                act = layer.joint.forward_action(act, k, v, action_mask)
                act = layer.action.ffn(act)
            out = self.final(act, cond)
            return out if pre is None else pre[0] * x_t + pre[1] * out
        full_mask = self._joint_mask(ctx.key_valid, x_t.device)
        rope, lidar_mask = ctx.rope, self._lidar_mask(ctx)
        img, lid = ctx.image, ctx.lidar
        for i, layer in enumerate(self.layers):
            if i > 0:
                img, lid = layer.sensors(img, lid, rope, lidar_mask)
            act = layer.action(act, cond)
            streams = [img] + ([lid] if lid is not None else []) + [act]
            if layer.last:  # only the action tokens are read after the last layer
                streams = layer.joint(streams, action_mask, [False] * (len(streams) - 1) + [True])
            else:
                streams = layer.joint(streams, full_mask, [True] * len(streams))
            img, lid, act = streams[0], (streams[1] if lid is not None else None), streams[-1]
            act = layer.action.ffn(act)
        if sensors_out is not None:
            sensors_out.append(img if lid is None else torch.cat([img, lid], dim=1))
        out = self.final(act, cond)
        return out if pre is None else pre[0] * x_t + pre[1] * out

    def preconditioning(self, t: Tensor) -> tuple[Tensor, Tensor, Tensor] | None:
        """(c_skip, c_out, c_in), each (B, 1, 1), of x0 = c_skip x_t + c_out F(c_in x_t, t) with
        `config.sigma_data` > 0: Karras et al.'s (EDM) choice carried over to x_t = alpha x0 + sigma eps (the
        least-squares linear estimate of x0 from x_t as the skip, unit-variance input and target for F).
        None with sigma_data 0: the network's output is the x0 prediction itself."""
        sd = self.config.sigma_data
        if sd == 0:
            return None
        a, s = self.sde.alpha(t.float())[:, None, None], self.sde.sigma(t.float())[:, None, None]
        var = (a * sd) ** 2 + s**2  # of x_t
        return a * sd**2 / var, s * sd / var.sqrt(), 1 / var.sqrt()

    def forward(self, batch: dict[str, Tensor], x_t: Tensor, t: Tensor) -> Tensor:
        """x0 prediction for a noisy normalised trajectory x_t (B, 8, 3) at times t (B,): (B, 8, 3).
        Always the full joint pass (one SDPA call per layer, with the cross mask in cross mode)."""
        return self.denoise(self.encode(batch), x_t, t)

    # ---------------------------------------------------------------- helpers
    def _num_sensor_tokens(self) -> int:
        return self.config.num_image_tokens + (self.config.num_pillars if self.config.use_lidar else 0)

    def _rope(self) -> tuple[Tensor, Tensor]:
        """RoPE tables of the patch grid; in training with rope_rescale > 1, coordinates are rescaled by one
        log-uniform factor in [1/r, r] per forward (DINOv3's augmentation)."""
        rows, cols = self.config.grid
        r = self.config.rope_rescale
        scale = 1.0
        if self.training and r > 1.0:
            scale = r ** (2 * float(torch.rand(())) - 1)
        periods = rope_periods(self.config.width // self.config.heads).to(self.patch_embed.proj.weight.device)
        return rope_cos_sin(periods, rows, cols, scale)

    def _lidar_mask(self, ctx: Context) -> Tensor | None:
        """Key mask (B, 1, 1, K) of the LiDAR self-attention; a scene with no real pillar attends to all of
        them (its LiDAR tokens are then meaningless but finite, and they are masked in the joint attention)."""
        if ctx.key_valid is None:
            return None
        cfg = self.config
        m = ctx.key_valid[:, cfg.num_image_tokens: cfg.num_image_tokens + cfg.num_pillars]
        return (m | ~m.any(dim=1, keepdim=True))[:, None, None, :]

    def _joint_mask(self, key_valid: Tensor | None, device) -> Tensor | None:
        """Boolean SDPA mask (True = attend) of the full joint attention: padded pillars masked as keys,
        and in cross mode sensor queries do not see action keys."""
        full = None if key_valid is None else key_valid[:, None, None, :]  # (B, 1, 1, T)
        if self.config.joint_attention == "cross":
            n_sens, n = self._num_sensor_tokens(), self._num_sensor_tokens() + self.config.num_waypoints
            allowed = torch.ones(n, n, dtype=torch.bool, device=device)
            allowed[:n_sens, n_sens:] = False
            full = allowed[None, None] if full is None else full & allowed[None, None]  # (B, 1, T, T)
        return full

    # ---------------------------------------------------------------- training and planning
    def loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """Diffusion training loss of one batch (the reference recipe).

        t in [t_min, 1] per scene (`training_times`), x_t = clamp(alpha x0 + sigma eps, -1, 1) on the normalised
        target, the network predicts x0 (in training mode without the sensors for a `sensor_dropout` fraction of scenes,
        under the "unknown" command for a `command_dropout` fraction: `withhold_commands`, and with a
        `mirror_augment` fraction of scenes mirrored left-right: `mirror_scenes`);
        the loss compares the (linearly) de-normalised prediction with the target in metres/radians: L1 (or
        L2) per element, weight `last_waypoint_weight` on the last waypoint, mean, times `loss_scale`.
        With `bev_weight` > 0 and a `bev` raster in the batch, the BEV head's mean BCE over the scenes that
        have one (not IGNORE) times `bev_weight` is added ("bev" in the result).
        Returns "loss" plus unweighted per-channel L1 for logging ("l1", "l1_x", ...).
        """
        batch = validate_batch(self.config, batch, need_target=True)
        target = batch["target"]
        B, dev = target.shape[0], target.device
        t = self.training_times(_rand((B,), generator, dev, target.dtype))
        eps = _randn(target.shape, generator, dev, target.dtype)
        drop = None
        if self.training and self.config.sensor_dropout > 0:
            drop = _rand((B,), generator, dev, target.dtype) < self.config.sensor_dropout
        if self.training and self.config.command_dropout > 0:
            batch = withhold_commands(batch, _rand((B,), generator, dev, target.dtype) < self.config.command_dropout)
        if self.training and self.config.mirror_augment > 0:
            batch = mirror_scenes(batch, _rand((B,), generator, dev, target.dtype) < self.config.mirror_augment)
            target = batch["target"]
        a, s = self.sde.alpha(t)[:, None, None], self.sde.sigma(t)[:, None, None]
        x_t = (a * self.normalize_traj(target) + s * eps).clamp(-1, 1)
        sensors: list[Tensor] | None = [] if self.config.bev_weight > 0 and "bev" in batch else None
        pred = self.denormalize_traj(self.denoise(self.encode(batch, drop), x_t, t, sensors))
        err = pred - target  # (B, 8, 3)
        w = torch.ones(self.config.num_waypoints, 1, device=dev, dtype=err.dtype)
        w[-1] = self.config.last_waypoint_weight
        per = err.abs() if self.config.loss_type == "l1" else err.square()
        l1 = err.detach().abs().mean(dim=(0, 1))
        out = {"loss": self.config.loss_scale * (per * w).mean(), "l1": l1.mean(),
               "l1_x": l1[0], "l1_y": l1[1], "l1_heading": l1[2]}
        if sensors is not None:
            bev = self.bev_loss(sensors[0], batch)
            out["loss"] = out["loss"] + self.config.bev_weight * bev
            out["bev"] = bev.detach()
        return out

    def training_times(self, u: Tensor) -> Tensor:
        """Training times in [t_min, 1] from uniform draws u in [0, 1) (`config.time_sampling`)."""
        t_min = self.config.t_min
        if self.config.time_sampling == "uniform":
            return t_min + (1 - t_min) * u
        ends = self.sde.lam(torch.tensor([1.0, t_min], dtype=torch.float64))
        lam = ends[0] + (ends[1] - ends[0]) * u.double()
        return self.sde.t_of_lam(lam).clamp(t_min, 1.0).to(u.dtype)

    def bev_loss(self, sensor_tokens: Tensor, batch: dict[str, Tensor]) -> Tensor:
        """Mean BCE of the BEV head's logits against batch["bev"] over the scenes with a raster (0 if none).
        The head sees every real sensor token, also in scenes whose plan ran with sensor dropout."""
        cfg = self.config
        valid = None
        if cfg.use_lidar and cfg.padding_mask:
            img_ok = batch["lidar_mask"].new_ones(batch["lidar_mask"].shape[0], cfg.num_image_tokens)
            valid = torch.cat([img_ok, batch["lidar_mask"] | ~batch["lidar_mask"].any(1, keepdim=True)], dim=1)
        logits = self.bev_head(sensor_tokens, valid).float()
        target = batch["bev"]
        has = (target != IGNORE).flatten(1).all(dim=1)  # (B,)
        if not bool(has.any()):
            return logits.sum() * 0.0
        return F.binary_cross_entropy_with_logits(logits[has], target[has].float())

    @torch.no_grad()
    def plan(self, batch: dict[str, Tensor], num_samples: int = 1, steps: int = 2,
             generator: torch.Generator | None = None, *, cache_sensors: bool = True,
             drop_sensors: Tensor | None = None) -> Tensor:
        """Sample trajectories: (B, num_samples, 8, 3) in metres/radians, ego rear-axle frame.

        DPM-Solver++ with `steps` steps (steps + 1 network evaluations) from x_T = clamp(N(0, I), -1, 1),
        drawn from `generator` when given (then the result is reproducible). The network runs in eval mode
        (the module's mode is restored afterwards). The sensor context is computed once per scene and shared
        by its samples and all solver steps (see the module docstring for what that covers); in cross mode the
        sensor queries' outputs are cached too, unless `cache_sensors` is False (the same plan, through the
        uncached joint pass that `record_attention` observes). `drop_sensors` (B,) bool plans those scenes with
        every sensor key masked, as `sensor_dropout` trains (for a scene whose sensors are missing).
        """
        if not isinstance(num_samples, int) or num_samples < 1:
            raise ValueError(f"num_samples must be a positive int, got {num_samples!r}")
        if not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive int, got {steps!r}")
        batch = validate_batch(self.config, batch, need_target=False)
        was_training = self.training
        self.eval()
        try:
            ctx = self.encode(batch, drop_sensors)
            if cache_sensors and self.config.joint_attention == "cross":
                ctx = self.cache_sensors(ctx)
            B, dev = ctx.status.shape[0], ctx.status.device
            ctx = ctx.repeat(num_samples) if num_samples > 1 else ctx
            # the solver state and time stay float32 whatever the network's dtype
            x_T = _randn((B * num_samples, self.config.num_waypoints, 3), generator, dev, torch.float32).clamp(-1, 1)
            x0 = dpm_solver_pp(lambda x, t: self.denoise(ctx, x, t).float(), x_T, self.sde, steps=steps,
                               t_end=self.config.t_min)
            return self.denormalize_traj(x0).view(B, num_samples, self.config.num_waypoints, 3)
        finally:
            self.train(was_training)

    @contextlib.contextmanager
    def record_attention(self) -> Iterator[list[Tensor]]:
        """Capture the action-to-image attention of every layer while the block runs.

        Yields a list that receives, per network evaluation, a tensor (B, depth, rows, cols): the softmax
        weight of image keys, averaged over heads and the 8 waypoint queries, on the patch grid. Off (the
        default) it costs nothing.
        """
        records: list[list[Tensor]] = [[] for _ in self.layers]
        out: list[Tensor] = []
        for layer, rec in zip(self.layers, records):
            layer.joint.record = rec
        try:
            yield out
        finally:
            for layer in self.layers:
                layer.joint.record = None
            rows, cols = self.config.grid
            for per_eval in zip(*records):  # one tuple of depth tensors (B, T_image) per evaluation
                out.append(torch.stack(per_eval, dim=1).view(-1, len(self.layers), rows, cols))

    def num_parameters(self, trainable_only: bool = False) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)


def _rand(shape, generator, device, dtype) -> Tensor:
    g_dev = generator.device if generator is not None else device
    return torch.rand(shape, generator=generator, device=g_dev, dtype=dtype).to(device)


def _randn(shape, generator, device, dtype) -> Tensor:
    g_dev = generator.device if generator is not None else device
    return torch.randn(shape, generator=generator, device=g_dev, dtype=dtype).to(device)
