"""Figures of the demo report: bird's-eye views of scenes with plans, a camera strip with the plan projected, curves.

Everything is drawn in the ego rear-axle frame of the scene's current time (x forward, y left, metres); BEV
plots put x up, as a driver looks at the road.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon as PolygonPatch

from mojito.data.features import crop_rows_cols
from mojito.geometry import to_local

# Plan styles: ground truth green, MOJITO red, baselines dashed.
STYLES: dict[str, dict[str, Any]] = {
    "Ground truth": dict(color="#2ca02c", lw=2.5, ls="-", marker="o", ms=3),
    "MOJITO": dict(color="#d62728", lw=2.0, ls="-", marker="o", ms=3),
    "Constant velocity": dict(color="#1f77b4", lw=1.6, ls="--", marker=None),
    "Ego-status MLP": dict(color="#ff7f0e", lw=1.6, ls="--", marker=None),
}
_LAYER_COLORS = {0: "#d9d9d9", 11: "#d9d9d9", 17: "#ececec", 1: "#e4e4f0", 15: "#ececec", 5: "#ececec"}
_LANE_LAYERS = (0, 11)  # LANE, LANE_CONNECTOR (mojito.scoring.MAP_LAYERS)
_TYPE_COLORS = {0: "#4c72b0", 1: "#c44e52", 2: "#8172b2"}  # vehicle, pedestrian, bicycle; static objects grey


def _bev(points: np.ndarray) -> np.ndarray:
    """Ego (x, y) -> plot (u, v) = (−y, x): forward is up, left is left."""
    return np.stack([-points[:, 1], points[:, 0]], axis=1)


def plot_bev(ax: plt.Axes, scene: Any, plans: Mapping[str, np.ndarray], *, pillars: np.ndarray | None = None,
             title: str = "", extent: tuple[float, float, float, float] = (-20.0, 20.0, -8.0, 48.0)) -> None:
    """A scene from above: drivable area, lanes, agents at t0, LiDAR pillars and every plan ((T, 3), ego frame).

    `pillars` are (K, 2|3) pillar centres (ego frame) of the real pillars; `extent` = (y_min, y_max, x_min, x_max)
    of the ego frame to show.
    """
    ego = scene.ego_state[:3]
    polys = scene.map_polygons
    order = sorted(range(len(polys)), key=lambda p: scene.map_layers[p] in _LANE_LAYERS)
    for p in order:
        layer = int(scene.map_layers[p])
        ring = _bev(to_local(polys.exterior(p), ego))
        lane = layer in _LANE_LAYERS
        ax.add_patch(PolygonPatch(ring, closed=True, fc="none" if lane else _LAYER_COLORS.get(layer, "#ececec"),
                                  ec="#b0b0b0" if lane else "none", lw=0.6, zorder=1))
    center = _bev(to_local(scene.centerline[:, :2], ego))
    ax.plot(center[:, 0], center[:, 1], color="#999999", lw=0.8, ls=":", zorder=2)
    if len(scene.red_light_polygons):
        first = np.flatnonzero(scene.red_light_step == scene.red_light_step.min())
        for p in first:
            ring = _bev(to_local(scene.red_light_polygons.exterior(int(p)), ego))
            ax.add_patch(PolygonPatch(ring, closed=True, fc="#ff9896", ec="#d62728", lw=0.8, zorder=3))
    if pillars is not None and len(pillars):
        uv = _bev(np.asarray(pillars)[:, :2])
        ax.scatter(uv[:, 0], uv[:, 1], s=4, marker="s", c="#9edae5", lw=0, zorder=2.5, label="LiDAR pillars")
    at_t0 = np.flatnonzero(scene.box_step == 0)
    for i in at_t0:
        kind = int(scene.track_types[scene.box_track[i]])
        corners = _bev(to_local(scene.box_corners[i], ego))
        ax.add_patch(PolygonPatch(corners, closed=True, fc=_TYPE_COLORS.get(kind, "#7f7f7f"), ec="k", lw=0.5,
                                  alpha=0.85, zorder=4))
    ego_box = np.array([[4.049, 1.1485], [-1.127, 1.1485], [-1.127, -1.1485], [4.049, -1.1485]])  # Pacifica
    ax.add_patch(PolygonPatch(_bev(ego_box), closed=True, fc="#333333", ec="k", lw=0.5, zorder=4))
    for name, traj in plans.items():
        pts = _bev(np.vstack([[0.0, 0.0], np.asarray(traj)[:, :2]]))
        ax.plot(pts[:, 0], pts[:, 1], label=name, zorder=5, **STYLES.get(name, dict(lw=1.5)))
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)


def bev_grid(items: Sequence[dict[str, Any]], path: str | Path, cols: int = 3) -> Path:
    """A grid of BEV panels, one per item (keys: scene, plans, pillars, title), with one shared legend."""
    return _save(bev_figure(items, cols), path)


def bev_figure(items: Sequence[dict[str, Any]], cols: int = 3) -> plt.Figure:
    """`bev_grid`'s figure, not yet saved (for TensorBoard)."""
    cols = max(1, min(cols, len(items)))
    rows = (len(items) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 4.4 * rows), squeeze=False)
    for ax, item in zip(axes.ravel(), items):
        plot_bev(ax, item["scene"], item["plans"], pillars=item.get("pillars"), title=item.get("title", ""))
    for ax in axes.ravel()[len(items):]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


# --- camera strip --------------------------------------------------------------------------------------------

_STRIP_CAMERAS = ("cam_l0", "cam_f0", "cam_r0")  # left to right in the stitched strip


def project_to_strip(points_ego: np.ndarray, cameras: Mapping[str, Mapping[str, np.ndarray]],
                     lidar2ego: np.ndarray | None, size: tuple[int, int],
                     camera_size: tuple[int, int] = (1080, 1920)) -> list[np.ndarray]:
    """Project ego-frame 3-D points into the stitched [l0 | f0 | r0] strip resized to `size` = (H, W).

    `cameras[name]` holds NAVSIM's `sensor2lidar_rotation` (3, 3), `sensor2lidar_translation` (3) and
    `cam_intrinsic` (3, 3) of images of `camera_size` = (H, W). Returns, per camera, the (M, 2) pixel positions
    of the points visible in its crop.
    """
    pts = np.asarray(points_ego, dtype=np.float64)
    if lidar2ego is not None:  # ego -> lidar frame
        t = np.asarray(lidar2ego, dtype=np.float64)
        pts = (pts - t[:3, 3]) @ t[:3, :3]
    cam_h, cam_w = camera_size
    rows, cols = crop_rows_cols(cam_h, cam_w)
    strip_w, strip_h = 3 * cam_w - 4 * cols, cam_h - 2 * rows
    h_out, w_out = size
    out, offset = [], 0
    for name in _STRIP_CAMERAS:
        cam = cameras[name]
        u0, width = (0, cam_w) if name == "cam_f0" else (cols, cam_w - 2 * cols)
        rot = np.asarray(cam["sensor2lidar_rotation"], dtype=np.float64)
        trans = np.asarray(cam["sensor2lidar_translation"], dtype=np.float64)
        p_cam = (pts - trans) @ rot  # lidar -> camera: R^T (p − t)
        front = p_cam[:, 2] > 0.5
        uvw = p_cam[front] @ np.asarray(cam["cam_intrinsic"], dtype=np.float64).T
        uv = uvw[:, :2] / uvw[:, 2:3]
        u, v = uv[:, 0] - u0, uv[:, 1] - rows
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < strip_h)
        out.append(np.stack([(u[inside] + offset) * w_out / strip_w, v[inside] * h_out / strip_h], axis=1))
        offset += width
    return out


def camera_strip(image: np.ndarray, plans: Mapping[str, np.ndarray], cameras: Mapping[str, Any],
                 lidar2ego: np.ndarray | None, path: str | Path, title: str = "",
                 camera_size: tuple[int, int] = (1080, 1920)) -> Path:
    """The model's camera input (3, H, W in [0, 1], or H, W, 3) with each plan drawn on the ground (z = 0);
    `camera_size` (H, W) is the size of the recorded images the calibration refers to."""
    img = np.asarray(image, dtype=np.float32)
    if img.shape[0] == 3 and img.ndim == 3:
        img = img.transpose(1, 2, 0)
    h, w = img.shape[:2]
    fig, ax = plt.subplots(figsize=(12, 12 * h / w + 0.6))
    ax.imshow(np.clip(img, 0, 1), extent=(0, w, h, 0))
    for name, traj in plans.items():
        xy = np.asarray(traj)[:, :2]
        knots = np.vstack([[2.0, 0.0], xy])  # from just ahead of the ego (the camera cannot see below it)
        dense = np.concatenate([np.linspace(a, b, 6, endpoint=False) for a, b in zip(knots[:-1], knots[1:])]
                               + [xy[-1:]])
        pts = np.concatenate([dense, np.zeros((len(dense), 1))], axis=1)
        style = {k: v for k, v in STYLES.get(name, {}).items() if k not in ("marker", "ms")}
        label = name  # one legend entry per plan, on its first visible piece
        for uv in project_to_strip(pts, cameras, lidar2ego, (h, w), camera_size):
            if len(uv):
                ax.plot(uv[:, 0], uv[:, 1], label=label, **style)
                label = None
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.axis("off")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


# --- curves --------------------------------------------------------------------------------------------------

def read_csv(path: str | Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items() if v not in ("", None)} for row in csv.DictReader(f)]


def loss_curve(runs: Mapping[str, str | Path], path: str | Path) -> Path:
    """Training loss (and validation loss where logged) against the step, one colour per run folder."""
    fig, axes = plt.subplots(1, len(runs), figsize=(5.2 * len(runs), 3.6), squeeze=False)
    for ax, (name, folder) in zip(axes[0], runs.items()):
        train = read_csv(Path(folder) / "train_log.csv")
        ax.plot([r["step"] for r in train], [r["loss"] for r in train], lw=1.0, label="train loss")
        val_path = Path(folder) / "val_log.csv"
        val = [r for r in read_csv(val_path) if "val_loss" in r] if val_path.exists() else []
        if val:
            ax.plot([r["step"] for r in val], [r["val_loss"] for r in val], "o-", ms=4, label="validation loss")
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(name)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
