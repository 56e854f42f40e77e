"""BEV semantic targets of a scene, for the planner's auxiliary perception loss (TransFuser's BEV head).

A (C, H, W) uint8 raster in the ego's rear-axle frame of the scene's first frame, rows along +x (forward),
columns along +y (left), 1 where a cell centre lies in the class, 0 elsewhere. It is drawn from the scene's
scoring scene (a synthetic world's `scoring_scenes/`, or a NAVSIM metric-cache entry), which holds the map,
the route centreline, every box at t0 and the red lights: exactly what the planner must perceive to drive.
The grid is symmetric in y, so mirroring a scene left-right flips the raster's columns (`mirror_scenes`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np
from tqdm import tqdm

from mojito.geometry import to_local
from mojito.scoring.kernels import points_in_polygon_set, polyline_project
from mojito.scoring.scene import OBJECT_TYPES

BEV_CHANNELS = ("drivable", "route", "vehicle", "vulnerable", "static", "red_light")
BOX_CHANNELS = {  # channel -> the nuPlan object types drawn in it
    "vehicle": ("VEHICLE",),
    "vulnerable": ("PEDESTRIAN", "BICYCLE"),
    "static": ("TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT"),
}
IGNORE = 255  # a raster of IGNORE: no scoring scene for this token, the loss skips it


@dataclass(frozen=True)
class BevConfig:
    """Where the raster lies: x_range forward and y_range (symmetric) left of the rear axle, in metres."""

    x_range: tuple[float, float] = (-8.0, 56.0)
    y_range: tuple[float, float] = (-32.0, 32.0)
    grid: tuple[int, int] = (32, 32)  # (rows along x, columns along y): 2 m cells by default
    route_halfwidth: float = 1.5  # cells whose centre is this close to the route centreline are "route"

    def __post_init__(self) -> None:
        (x0, x1), (y0, y1), (h, w) = self.x_range, self.y_range, self.grid
        if not (x0 < x1 and y0 < y1 and h >= 1 and w >= 1):
            raise ValueError(f"BevConfig: empty grid {self.grid} over x {self.x_range}, y {self.y_range}")
        if abs(y0 + y1) > 1e-9:
            raise ValueError(f"BevConfig: y_range must be symmetric (mirroring flips columns), got {self.y_range}")

    def cell_centres(self) -> np.ndarray:
        """(H * W, 2) ego-frame x, y of the cell centres, row-major."""
        (x0, x1), (y0, y1), (h, w) = self.x_range, self.y_range, self.grid
        xs = x0 + (np.arange(h) + 0.5) * (x1 - x0) / h
        ys = y0 + (np.arange(w) + 0.5) * (y1 - y0) / w
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index of ego-frame points (N, 2), -1 outside the grid."""
        (x0, x1), (y0, y1), (h, w) = self.x_range, self.y_range, self.grid
        r = np.floor((xy[:, 0] - x0) / (x1 - x0) * h).astype(np.int64)
        c = np.floor((xy[:, 1] - y0) / (y1 - y0) * w).astype(np.int64)
        return np.where((r >= 0) & (r < h) & (c >= 0) & (c < w), r * w + c, -1)


def bev_target(scene, cfg: BevConfig = BevConfig()) -> np.ndarray:
    """The (len(BEV_CHANNELS), H, W) uint8 raster of a `mojito.scoring.ScoringScene` at its first frame."""
    x, y, yaw = (float(v) for v in scene.ego_state[:3])
    c, s = np.cos(yaw), np.sin(yaw)
    local = cfg.cell_centres()
    world = local @ np.array([[c, s], [-s, c]]) + (x, y)  # rows: R(yaw) @ p + t
    out = np.zeros((len(BEV_CHANNELS), local.shape[0]), np.uint8)
    lo, hi = world.min(axis=0), world.max(axis=0)

    def fill(channel: str, polys, which: Iterable[int]) -> None:
        for p in which:
            ring = polys.exterior(int(p))
            if (ring.max(axis=0) < lo).any() or (ring.min(axis=0) > hi).any():
                continue
            inside = points_in_polygon_set(world, polys, int(p))
            out[BEV_CHANNELS.index(channel), inside >= 0] = 1

    fill("drivable", scene.map_polygons, range(len(scene.map_polygons)))
    fill("red_light", scene.red_light_polygons, np.flatnonzero(scene.red_light_step == 0))
    if len(scene.centerline) >= 2:
        _, dist = polyline_project(scene.centerline[:, :2], world)
        out[BEV_CHANNELS.index("route"), dist <= cfg.route_halfwidth] = 1
    now = scene.box_step == 0
    pose, size = scene.box_pose[now], scene.box_size[now]
    kinds = scene.track_types[scene.box_track[now]]
    for channel, types in BOX_CHANNELS.items():
        sel = np.isin(kinds, [OBJECT_TYPES[k] for k in types])
        row = out[BEV_CHANNELS.index(channel)]
        row |= _boxes_mask(world, pose[sel], size[sel])
        cells = cfg.cell_of(to_local(pose[sel, :2], scene.ego_state[:3]))  # centres, ego frame
        row[cells[cells >= 0]] = 1  # objects smaller than a cell still mark the cell they stand in
    return out.reshape(len(BEV_CHANNELS), *cfg.grid)


def bev_targets(tokens: Iterable[str], read_scene: Callable[[str], object | None], cfg: BevConfig = BevConfig(),
                progress: bool = True) -> dict[str, np.ndarray]:
    """token -> raster for every token; `read_scene(token)` gives its scoring scene, or None when it has none
    (that token's raster is all IGNORE, so the loss skips it)."""
    tokens = list(tokens)
    ignore = np.full((len(BEV_CHANNELS), *cfg.grid), IGNORE, np.uint8)
    out = {}
    for token in tqdm(tokens, desc="BEV targets", unit="scene", disable=not progress, leave=False):
        scene = read_scene(token)
        out[token] = ignore if scene is None else bev_target(scene, cfg)
    return out


def _boxes_mask(points: np.ndarray, pose: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(N,) uint8: 1 where a point lies in any of the oriented boxes (centre pose (M, 3), length-width (M, 2))."""
    if len(pose) == 0:
        return np.zeros(len(points), np.uint8)
    d = points[None, :, :] - pose[:, None, :2]  # (M, N, 2)
    c, s = np.cos(pose[:, 2])[:, None], np.sin(pose[:, 2])[:, None]
    along, across = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
    inside = (np.abs(along) <= size[:, 0:1] / 2) & (np.abs(across) <= size[:, 1:2] / 2)
    return inside.any(axis=0).astype(np.uint8)
