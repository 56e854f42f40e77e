"""A picture of one scene: the stitched cameras, the LiDAR from above, and (with its scoring scene) the map,
the objects at t0, the red lights and the logged future in the ego frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mojito.data.features import stitch_cameras
from mojito.data.openscene import Scene, frame_pose
from mojito.geometry import to_local

LAYER_COLORS = {0: "#9a9a9a", 11: "#b4b4b4", 17: "#8c8c8c", 1: "#a0a0a0", 15: "#c8c0a0"}  # by MAP_LAYERS value


def plot_scene(scene: Scene, path: str | Path, scoring=None, trajectories: dict[str, np.ndarray] | None = None) -> None:
    """Writes a PNG of `scene`; `scoring` is its `ScoringScene`; `trajectories` maps labels to (8, 3) plans."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(14, 8.5))
    top = fig.add_axes([0.02, 0.70, 0.96, 0.28])
    top.imshow(stitch_cameras(*(scene.camera(c) for c in ("CAM_L0", "CAM_F0", "CAM_R0"))))
    top.set_title(f"scene {scene.token} ({scene.log_name}): CAM_L0 | CAM_F0 | CAM_R0, cropped as TransFuser")
    top.axis("off")

    bev = fig.add_axes([0.05, 0.05, 0.42, 0.6])
    origin = frame_pose(scene.current)
    if scoring is not None:
        polys = scoring.map_polygons
        for p in range(len(polys)):
            ring = to_local(polys.exterior(p), origin)
            bev.fill(
                ring[:, 0], ring[:, 1], color=LAYER_COLORS.get(int(scoring.map_layers[p]), "#aaaaaa"), alpha=0.35, lw=0
            )
        now = scoring.box_step == 0
        for corners in scoring.box_corners[now]:
            c = to_local(corners, origin)
            bev.fill(c[:, 0], c[:, 1], color="tab:blue", alpha=0.8)
        for k in np.flatnonzero(scoring.red_light_step == 0):
            ring = scoring.red_light_polygons.exterior(k)
            c = to_local(ring, origin)
            bev.fill(c[:, 0], c[:, 1], color="red", alpha=0.5)
    future = scene.future_trajectory(min(8, scene.num_future))
    bev.plot(future[:, 0], future[:, 1], "g.-", lw=2, label="logged future")
    for label, traj in (trajectories or {}).items():
        bev.plot(traj[:, 0], traj[:, 1], ".-", label=label)
    bev.add_patch(plt.Rectangle((-1.127, -1.15), 5.176, 2.297, color="k"))
    command = ("left", "straight", "right", "unknown")[int(np.argmax(scene.current["driving_command"]))]
    bev.set_title(f"map, objects and red lights at t0 (ego frame); command: {command}")
    bev.set_xlim(-20, 60), bev.set_ylim(-40, 40), bev.set_aspect("equal"), bev.legend(loc="upper left")

    lidar = fig.add_axes([0.53, 0.05, 0.42, 0.6])
    pts = scene.lidar()
    keep = (np.abs(pts[:, 0]) < 60) & (np.abs(pts[:, 1]) < 60)
    sc = lidar.scatter(pts[keep, 0], pts[keep, 1], s=0.3, c=pts[keep, 2], cmap="viridis", vmin=-0.2, vmax=4.0)
    fig.colorbar(sc, ax=lidar, label="z (m)", shrink=0.8)
    lidar.set_title(f"merged LiDAR, {len(pts)} points (ego frame)")
    lidar.set_xlim(-60, 60), lidar.set_ylim(-60, 60), lidar.set_aspect("equal")
    fig.savefig(path, dpi=90)
    plt.close(fig)
