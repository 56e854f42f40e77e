"""Diversity of sampled trajectories: how different are the S plans a diffusion planner draws for one scene?

Two measures, both on (S, T, 2+) trajectories in metres:
- `mean_pairwise_fde`: the mean final-waypoint distance over all pairs of samples.
- `mode_diversity`: DiffusionDrive's mode diversity score, D = 1 - mean_i IoU(τ_i, ∪_j τ_j), where each
  trajectory is its swept BEV footprint (the polyline from the ego origin through its waypoints, widened
  by `half_width`) rasterised on a `resolution` grid. D = 0 when every sample covers the same area; it
  grows towards 1 as the samples spread into different areas.
"""

from __future__ import annotations

import numpy as np


def _as_samples(trajectories) -> np.ndarray:
    t = np.asarray(trajectories, dtype=np.float64)
    if t.ndim != 3 or t.shape[-1] < 2 or t.shape[0] < 1 or t.shape[1] < 1:
        raise ValueError(f"trajectories must be (S, T, >=2), got shape {t.shape}")
    if not np.isfinite(t[..., :2]).all():
        raise ValueError("trajectories contain NaN or inf")
    return t[..., :2]


def mean_pairwise_fde(trajectories) -> float:
    """Mean distance between the final waypoints of every pair of samples (0 for a single sample)."""
    end = _as_samples(trajectories)[:, -1]
    s = len(end)
    if s < 2:
        return 0.0
    d = np.linalg.norm(end[:, None] - end[None], axis=-1)
    return float(d[np.triu_indices(s, 1)].mean())


def footprints(trajectories, *, half_width: float = 1.0, resolution: float = 0.25) -> np.ndarray:
    """Boolean BEV masks (S, H, W): cells within `half_width` of each trajectory's polyline from the origin."""
    xy = _as_samples(trajectories)
    if half_width <= 0 or resolution <= 0:
        raise ValueError("half_width and resolution must be positive")
    pts = np.concatenate([np.zeros((len(xy), 1, 2)), xy], axis=1)  # polylines start at the ego origin
    lo = pts.reshape(-1, 2).min(0) - half_width - resolution
    hi = pts.reshape(-1, 2).max(0) + half_width + resolution
    gx = np.arange(lo[0], hi[0], resolution) + resolution / 2
    gy = np.arange(lo[1], hi[1], resolution) + resolution / 2
    cells = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)  # (H*W, 2)
    masks = np.zeros((len(xy), len(cells)), dtype=bool)
    for i, poly in enumerate(pts):
        a, b = poly[:-1], poly[1:]  # segments (T, 2)
        ab = b - a
        denom = np.maximum((ab**2).sum(-1), 1e-12)
        u = np.clip(((cells[:, None] - a[None]) * ab[None]).sum(-1) / denom[None], 0.0, 1.0)  # (C, T)
        dist2 = ((cells[:, None] - (a[None] + u[..., None] * ab[None])) ** 2).sum(-1)
        masks[i] = dist2.min(1) <= half_width**2
    return masks.reshape(len(xy), len(gx), len(gy))


def mode_diversity(trajectories, *, half_width: float = 1.0, resolution: float = 0.25) -> float:
    """DiffusionDrive's mode diversity score 1 - mean_i IoU(footprint_i, union of footprints), in [0, 1)."""
    masks = footprints(trajectories, half_width=half_width, resolution=resolution)
    union = masks.any(0).sum()
    iou = masks.reshape(len(masks), -1).sum(1) / union  # footprint_i ⊆ union, so IoU = |f_i| / |union|
    return float(1.0 - iou.mean())
