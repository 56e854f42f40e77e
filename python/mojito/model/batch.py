"""The model's batch contract: what a batch holds under a config (`batch_spec`), its checks (`validate_batch`),
the training augmentations on a batch (`withhold_commands`, `mirror_scenes`) and random valid batches for
tests and benchmarks."""

from __future__ import annotations

import torch
from torch import Tensor

from .config import MojitoConfig


def batch_spec(config: MojitoConfig) -> dict[str, tuple[tuple[int, ...], str]]:
    """Batch key -> (shape after the batch dim, kind) that the model reads under this config."""
    cfg = config
    spec = {"image": ((3, *cfg.image_size), "float"), "status": ((cfg.status_dim,), "float")}
    if cfg.use_lidar:
        spec["lidar_points"] = ((cfg.num_pillars, cfg.points_per_pillar, cfg.point_features), "float")
        spec["lidar_centers"] = ((cfg.num_pillars, 3), "float")
        spec["lidar_mask"] = ((cfg.num_pillars,), "bool")
    return spec


def validate_batch(config: MojitoConfig, batch: dict[str, Tensor], need_target: bool) -> dict[str, Tensor]:
    """Check a batch against the config; raise ValueError/TypeError saying what is wrong. Returns the batch."""
    if not isinstance(batch, dict):
        raise TypeError(f"batch must be a dict of tensors, got {type(batch).__name__}")
    spec = batch_spec(config)
    if need_target:
        spec["target"] = ((config.num_waypoints, 3), "float")
    missing = [k for k in spec if k not in batch]
    if missing:
        raise ValueError(f"batch is missing key(s) {missing}; this config reads {sorted(spec)}")
    B = None
    for key, (shape, kind) in spec.items():
        x = batch[key]
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"batch[{key!r}] must be a torch.Tensor, got {type(x).__name__}")
        if x.dim() != len(shape) + 1 or tuple(x.shape[1:]) != shape:
            raise ValueError(f"batch[{key!r}] has shape {tuple(x.shape)}, expected (B, {', '.join(map(str, shape))})")
        if B is None:
            B = x.shape[0]
        elif x.shape[0] != B:
            raise ValueError(f"batch[{key!r}] has batch size {x.shape[0]}, but batch['image'] has {B}")
        if kind == "bool" and x.dtype != torch.bool:
            raise TypeError(f"batch[{key!r}] must be a bool tensor, got {x.dtype}")
        if kind == "float" and not x.is_floating_point():
            raise TypeError(f"batch[{key!r}] must be a floating-point tensor, got {x.dtype}")
    if B == 0:
        raise ValueError("batch is empty (batch size 0)")
    if need_target and config.bev_weight > 0 and "bev" in batch:
        bev, shape = batch["bev"], (config.bev_channels, *config.bev_grid)
        if not isinstance(bev, torch.Tensor) or bev.dtype != torch.uint8:
            raise TypeError(f"batch['bev'] must be a uint8 tensor, got {getattr(bev, 'dtype', type(bev).__name__)}")
        if tuple(bev.shape) != (B, *shape):
            raise ValueError(f"batch['bev'] has shape {tuple(bev.shape)}, expected ({B}, {', '.join(map(str, shape))})")
    img = batch["image"]
    lo, hi = float(img.min()), float(img.max())
    if not (lo >= -1e-3 and hi <= 1 + 1e-3):
        raise ValueError(f"batch['image'] must be in [0, 1] (got values in [{lo:.3g}, {hi:.3g}]); divide by 255?")
    for key in [k for k in spec if k != "image" and spec[k][1] == "float"]:
        if not torch.isfinite(batch[key]).all():
            raise ValueError(f"batch[{key!r}] contains NaN or inf")
    return batch


# NAVSIM's "unknown" driving command: the status's one-hot over (left, straight, right, unknown).
UNKNOWN_COMMAND = (0.0, 0.0, 0.0, 1.0)


def withhold_commands(batch: dict[str, Tensor], which: Tensor) -> dict[str, Tensor]:
    """The batch with the command (status columns 0-3) of the scenes where `which` (B,) is True replaced by the
    one-hot "unknown"; other keys are passed through. `mirror_scenes` keeps an unknown command unknown, so the
    two compose in either order."""
    status = batch["status"]
    unknown = torch.tensor(UNKNOWN_COMMAND, dtype=status.dtype, device=status.device)
    withheld = torch.cat([unknown.expand(status.shape[0], 4), status[:, 4:]], dim=1)
    return dict(batch, status=torch.where(which.view(-1, 1), withheld, status))


def mirror_scenes(batch: dict[str, Tensor], which: Tensor) -> dict[str, Tensor]:
    """The batch with the scenes where `which` (B,) is True mirrored left-right (y -> -y), as if the world were.

    Image columns reversed (the [L0 | F0 | R0] panorama is symmetric, so left and right views swap); LiDAR
    centre y and point dy (the reference features dx, dy, z) negated; command left <-> right (one-hot columns
    0 and 2), lateral velocity and acceleration (status columns 5 and 7) negated; target y and heading
    negated. Mirroring twice gives the batch back; other keys are passed through.
    """
    out = dict(batch)

    def pick(key: str, mirrored: Tensor) -> None:
        x = batch[key]
        out[key] = torch.where(which.view(-1, *([1] * (x.dim() - 1))), mirrored, x)

    def negate(x: Tensor, *cols: int) -> Tensor:
        sign = torch.ones(x.shape[-1], dtype=x.dtype, device=x.device)
        sign[list(cols)] = -1
        return x * sign

    pick("image", batch["image"].flip(-1))
    status = negate(batch["status"], 5, 7)
    pick("status", status[:, [2, 1, 0, *range(3, status.shape[1])]])
    if "lidar_points" in batch:
        pick("lidar_points", negate(batch["lidar_points"], 1))
        pick("lidar_centers", negate(batch["lidar_centers"], 1))
    if "target" in batch:
        pick("target", negate(batch["target"], 1, 2))
    if "bev" in batch:  # the raster's columns run along y over a symmetric range
        pick("bev", batch["bev"].flip(-1))
    return out


def example_batch(config: MojitoConfig, batch_size: int, generator: torch.Generator | None = None,
                  device: torch.device | str = "cpu") -> dict[str, Tensor]:
    """A valid random batch for `config` (all keys, LiDAR included, and a plausible target).

    Pillars: a random number of real pillars per scene (at least one), first in the token order, with
    points (dx, dy) in [-0.5, 0.5) m and z in [-2, 3) m; the rest is padding (zero points, mask False).
    Targets: smooth arcs from the current speed, inside the normalisation ranges.
    """
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
    cfg, B, g = config, batch_size, generator

    def rand(*shape):
        return torch.rand(shape, generator=g)

    K, N, Fd = cfg.num_pillars, cfg.points_per_pillar, cfg.point_features
    n_valid = 1 + (rand(B) * K).long().clamp(max=K - 1)
    mask = torch.arange(K)[None] < n_valid[:, None]  # (B, K)
    points = torch.cat([rand(B, K, N, 2) - 0.5, rand(B, K, N, 1) * 5 - 2, rand(B, K, N, max(Fd - 3, 0))], -1)
    points = points[..., :Fd] * mask[..., None, None]
    cells = torch.stack([torch.randperm(1024, generator=g)[:K] for _ in range(B)])  # 32 x 32 grid, 1 m cells
    centers = torch.stack([cells % 32 + 0.5, cells // 32 - 16 + 0.5, torch.zeros_like(cells)], -1).float()
    command = torch.nn.functional.one_hot((rand(B) * 4).long().clamp(max=3), 4).float()
    speed = rand(B) * 12
    status = torch.cat([command, speed[:, None], torch.zeros(B, 1), rand(B, 2) - 0.5], dim=1)
    tt = torch.arange(1, cfg.num_waypoints + 1) * 0.5  # (8,) seconds
    yaw_rate = (rand(B) - 0.5) * 0.4
    heading = yaw_rate[:, None] * tt  # (B, 8)
    x = speed[:, None] * tt * torch.cos(heading / 2)
    y = speed[:, None] * tt * torch.sin(heading / 2)
    batch = {"image": rand(B, 3, *cfg.image_size), "lidar_points": points, "lidar_centers": centers,
             "lidar_mask": mask, "status": status, "target": torch.stack([x, y, heading], -1)}
    return {k: v.to(device) for k, v in batch.items()}
