"""The camera renderer against the per-pixel reference it replaced (one 3-vector ray per pixel, `ray_box` per
box footprint): the same images up to pixels on texel and box edges, where float rounding picks a neighbour."""

from __future__ import annotations

import numpy as np
import pytest

from mojito.synth.camera import BOX_CORNERS, HAZE, NEAR_PLANE, SUN, clipped_footprint, render_camera
from mojito.synth.lidar_scan import face_normal, ray_box
from mojito.synth.render import CAMERA_MOUNTS, Boxes, GroundTexture, camera_pose, intrinsics, paint_ground, scene_boxes
from mojito.synth.world import FRAME_STEPS, WorldConfig, make_world


def reference_render_camera(
    texture: GroundTexture, boxes: Boxes, ego_pose: np.ndarray, mount: tuple, width: int, height: int
) -> np.ndarray:
    """The renderer before the separable rewrite, verbatim but for names: unit rays of every pixel rotated to
    the world, sky everywhere then the ground where a ray points down, boxes by `ray_box` over their footprint."""
    K = intrinsics(width, height)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3)
    rays = (rays / np.linalg.norm(rays, axis=1, keepdims=True)).astype(np.float32)
    origin, R = camera_pose(ego_pose, mount)  # the pose maths of both renderers
    R32 = R.astype(np.float32)
    dirs = rays[:, :1] * R32[:, 0] + rays[:, 1:2] * R32[:, 1] + rays[:, 2:] * R32[:, 2]
    elev = np.clip(dirs[:, 2], 0.0, 1.0)[:, None]
    img = np.array([150.0, 185.0, 225.0], np.float32) + elev * np.array([-60.0, -50.0, -20.0], np.float32)
    depth = np.full(len(dirs), np.inf, np.float32)
    down = np.flatnonzero(dirs[:, 2] < -1e-6)
    t_g = np.float32(-origin[2]) / dirs[down, 2]
    _, gcol = texture.lookup(origin[:2].astype(np.float32) + t_g[:, None] * dirs[down, :2])
    fog = np.clip(t_g / 250.0, 0.0, 0.8)[:, None]
    img[down] = gcol * (1 - fog) + HAZE.astype(np.float32) * fog
    depth[down] = t_g
    near = boxes.near(origin[:2], 150.0)
    dirs2, depth2, img2 = dirs.reshape(height, width, 3), depth.reshape(height, width), img.reshape(height, width, 3)
    cb, sb = np.cos(near.yaw)[:, None], np.sin(near.yaw)[:, None]
    local = BOX_CORNERS[None] * near.half[:, None, :]
    world = np.stack(
        [cb * local[..., 0] - sb * local[..., 1], sb * local[..., 0] + cb * local[..., 1], local[..., 2]], -1
    )
    pc = (world + near.center[:, None, :] - origin) @ R
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uu, vv = K[0, 0] * pc[..., 0] / z + K[0, 2], K[1, 1] * pc[..., 1] / z + K[1, 2]
    for b in np.flatnonzero(np.any(z >= NEAR_PLANE, axis=1)):
        us, vs = clipped_footprint(pc[b], K) if np.any(z[b] < NEAR_PLANE) else (uu[b], vv[b])
        u0, u1 = int(max(0, np.floor(us.min()))), int(min(width, np.ceil(us.max()) + 1))
        v0, v1 = int(max(0, np.floor(vs.min()))), int(min(height, np.ceil(vs.max()) + 1))
        if u0 >= u1 or v0 >= v1:
            continue
        window = dirs2[v0:v1, u0:u1]
        t, axis = ray_box(origin, window.reshape(-1, 3), near.center[b], near.yaw[b], near.half[b])
        t, axis = t.reshape(window.shape[:2]), axis.reshape(window.shape[:2])
        depth_view, img_view = depth2[v0:v1, u0:u1], img2[v0:v1, u0:u1]
        closer = t < depth_view
        if not closer.any():
            continue
        t = t[closer]
        depth_view[closer] = t
        if near.emissive[b]:
            img_view[closer] = near.color[b]
        else:
            n = face_normal(axis[closer], window[closer], np.full(len(t), near.yaw[b]))
            shade = 0.55 + 0.45 * np.clip(n @ SUN, 0, 1)
            fog = np.clip(t / 250.0, 0.0, 0.8)[:, None]
            img_view[closer] = near.color[b] * shade[:, None] * (1 - fog) + HAZE * fog
    return np.clip(img, 0, 255).astype(np.uint8).reshape(height, width, 3)


@pytest.mark.parametrize("width, height", [(480, 270), (161, 91)])  # an odd height has a row on the horizon
def test_camera_matches_the_per_pixel_reference(width, height):
    world = make_world(0, 2, WorldConfig(num_frames=16))
    texture = paint_ground(world, seed=2)
    poses = world.ego_pose()
    diffs = []
    for frame in (3, 9, 15):  # approaching, nearer the junction, at it
        step = frame * FRAME_STEPS
        boxes = scene_boxes(world, step)
        for cam in ("CAM_F0", "CAM_L0", "CAM_R0", "CAM_B0"):
            args = (texture, boxes, poses[step], CAMERA_MOUNTS[cam], width, height)
            img, ref = render_camera(*args), reference_render_camera(*args)
            assert img.shape == ref.shape == (height, width, 3) and img.dtype == np.uint8
            diffs.append(np.abs(img.astype(int) - ref.astype(int)).max(axis=-1))
    d = np.stack(diffs)
    assert d.mean() < 0.05, "mean absolute difference per pixel (max over channels)"
    assert (d > 2).mean() < 1e-3, "only pixels on texel and box edges differ by more than rounding"
    assert (d == 0).mean() > 0.99
