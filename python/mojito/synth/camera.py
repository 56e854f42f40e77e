"""The camera renderer: a yaw-only pinhole camera's image of the scene by ray casting, in numpy.

The cameras have yaw only, so a camera's rays separate into per-column and per-row parts: the ground is one
texture gather from outer products, and each box (intersected exactly with the slab method in its own frame)
is cast over its projected footprint from per-column and per-row slab distances. Sky and fog depend on the
image size and the camera height only, and are computed once per worker.

Frames: cameras use OpenCV axes (x right, y down, z forward); see `mojito.synth.render` for the rig.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mojito.synth.render import Boxes, GroundTexture, camera_pose, intrinsics

SUN = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])
HAZE = np.array([170.0, 180.0, 195.0])
_SKY, _SKY_GRADIENT = np.array([150.0, 185.0, 225.0], np.float32), np.array([-60.0, -50.0, -20.0], np.float32)


@dataclass(frozen=True)
class _CameraGrid:
    """What a yaw-only pinhole camera at height z sees independently of its pose.

    A pixel's unnormalised ray is (x_u, y_v, 1) in camera axes: its world direction is fwd + x_u * right
    horizontally (a function of the column) and -y_v vertically (of the row). So the ground is hit at ray
    parameter z / y_v (a function of the row), the distance is that times |ray| = sqrt(1 + x_u² + y_v²), and
    the sky and the ground's fog depend on the image size and the height only.
    """

    x: np.ndarray  # (W,) float64 image-x slope of each pixel column, (u + 0.5 - cx) / f
    y: np.ndarray  # (H,) float64 image-y slope of each row (down positive)
    ground_row: int  # the first row below the horizon; rows above it are sky
    sky: np.ndarray  # (ground_row, W, 3) uint8
    norm: np.ndarray  # (H, W) float32 |ray|, the distance per unit of ray parameter
    reach: np.ndarray  # (H - ground_row,) ray parameter at which each ground row meets z = 0
    keep: np.ndarray  # (H - ground_row, W * 3) float32 weight of the ground colour, 1 - fog, per RGB byte
    haze: np.ndarray  # (H - ground_row, W * 3) float32 haze colour times fog


@lru_cache(maxsize=8)
def _camera_grid(width: int, height: int, z: float) -> _CameraGrid:
    """The pose-independent part of a width x height camera at height z (computed once per worker)."""
    K = intrinsics(width, height)
    x = (np.arange(width) + 0.5 - K[0, 2]) / K[0, 0]
    y = (np.arange(height) + 0.5 - K[1, 2]) / K[1, 1]
    g = int(np.searchsorted(y, 0.0, side="right"))  # y > 0: the ray points down
    norm = np.sqrt(1.0 + x[None, :] ** 2 + y[:, None] ** 2)
    elev = np.clip((-y[:g, None] / norm[:g]).astype(np.float32), 0.0, 1.0)[..., None]
    sky = (_SKY + elev * _SKY_GRADIENT).astype(np.uint8)
    reach = z / y[g:]
    fog = np.clip((reach[:, None] * norm[g:]).astype(np.float32) / np.float32(250.0), 0.0, 0.8)[..., None]
    keep, haze = np.repeat(1 - fog, 3, axis=-1), HAZE.astype(np.float32) * fog
    grid = _CameraGrid(x, y, g, sky, norm.astype(np.float32), reach, keep.reshape(len(reach), -1),
                       haze.reshape(len(reach), -1))  # fmt: skip
    for a in (grid.x, grid.y, grid.sky, grid.norm, grid.reach, grid.keep, grid.haze):
        a.flags.writeable = False
    return grid


NEAR_PLANE = 0.05  # near plane (m)
_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if (i ^ j) in (1, 2, 4)])
BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


def clipped_footprint(pc: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates bounding a box (8 corners in camera axes) clipped by the near plane: its corners in
    front and the points where its edges cross the plane."""
    za, zb = pc[_EDGES[:, 0], 2], pc[_EDGES[:, 1], 2]
    cross = (za - NEAR_PLANE) * (zb - NEAR_PLANE) < 0
    a, b = pc[_EDGES[cross, 0]], pc[_EDGES[cross, 1]]
    t = ((NEAR_PLANE - a[:, 2]) / (b[:, 2] - a[:, 2]))[:, None]
    pts = np.concatenate([pc[pc[:, 2] >= NEAR_PLANE], a + t * (b - a)])
    return K[0, 0] * pts[:, 0] / pts[:, 2] + K[0, 2], K[1, 1] * pts[:, 1] / pts[:, 2] + K[1, 2]


def render_camera(
    texture: GroundTexture, boxes: Boxes, ego_pose: np.ndarray, mount: tuple, width: int, height: int
) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of a camera mounted at `mount` (x, y, z, yaw in the ego frame).

    The cameras have yaw only, so every ray quantity is an outer product of a per-column and a per-row
    vector (`_CameraGrid`): the ground is one texture gather, and each box is ray cast over its footprint
    from per-column and per-row slab distances.
    """
    K = intrinsics(width, height)
    origin, R = camera_pose(ego_pose, mount)
    fwd, right = R[:2, 2], R[:2, 0]  # world xy of the optical axis and of the image x axis
    grid = _camera_grid(width, height, float(mount[2]))
    img = np.empty((height, width * 3), np.uint8)  # RGB bytes of a row side by side: no 3-long inner loops
    img[: grid.ground_row] = grid.sky.reshape(grid.ground_row, -1)
    img[grid.ground_row :] = _ground(texture, grid, origin, fwd, right)

    # Boxes: project all corners at once; each box is tested against the pixels of its footprint only.
    near = boxes.near(origin[:2], 150.0)
    if len(near) == 0:
        return img.reshape(height, width, 3)
    depth = np.full((height, width), np.inf, np.float32)  # ray parameter of the nearest box so far
    cb, sb = np.cos(near.yaw)[:, None], np.sin(near.yaw)[:, None]
    local = BOX_CORNERS[None] * near.half[:, None, :]  # (B, 8, 3)
    world = np.stack(
        [cb * local[..., 0] - sb * local[..., 1], sb * local[..., 0] + cb * local[..., 1], local[..., 2]], -1
    )
    pc = (world + near.center[:, None, :] - origin) @ R  # (B, 8, 3) camera axes
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uu = K[0, 0] * pc[..., 0] / z + K[0, 2]
        vv = K[1, 1] * pc[..., 1] / z + K[1, 2]
    for b in np.flatnonzero(np.any(z >= NEAR_PLANE, axis=1)):
        if np.any(z[b] < NEAR_PLANE):  # straddles the near plane: the footprint of the clipped box
            us, vs = clipped_footprint(pc[b], K)
        else:
            us, vs = uu[b], vv[b]
        u0, u1 = int(max(0, np.floor(us.min()))), int(min(width, np.ceil(us.max()) + 1))
        v0, v1 = int(max(0, np.floor(vs.min()))), int(min(height, np.ceil(vs.max()) + 1))
        if u0 < u1 and v0 < v1:
            window = np.s_[v0:v1, u0:u1]
            _cast_box(img[v0:v1, 3 * u0 : 3 * u1], depth[window], grid.x[u0:u1], grid.y[v0:v1], grid.norm[window],
                      origin, fwd, right, near, b)  # fmt: skip
    return img.reshape(height, width, 3)


def _ground(
    texture: GroundTexture, grid: _CameraGrid, origin: np.ndarray, fwd: np.ndarray, right: np.ndarray
) -> np.ndarray:
    """(H - ground_row, W * 3) float32 RGB values of the ground rows (the caller truncates them to bytes): a pixel
    sees the texel at origin + reach_v * (fwd + x_u * right), blended with the haze by its fog."""
    h, w = texture.material.shape
    r = grid.reach / texture.res
    x32 = grid.x.astype(np.float32)
    index = []
    for k, n in ((0, w), (1, h)):  # texel column, then row, clipped to the texture (floor = trunc once >= 0)
        t = np.multiply.outer((r * right[k]).astype(np.float32), x32)
        t += ((origin[k] - texture.origin[k]) / texture.res + r * fwd[k]).astype(np.float32)[:, None]
        index.append(np.clip(t, 0, n - 1, out=t).astype(np.int64 if h * w >= 2**31 else np.int32))
    col, row = index
    row *= w
    row += col
    rgb = np.take(texture.color.reshape(-1, 3), row, axis=0).reshape(len(row), -1)
    out = np.multiply(rgb, grid.keep, dtype=np.float32)
    out += grid.haze
    return out


def _slab(o: float, d: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit ray parameters of rays o + t d (1-D, per column or per row) through the slab |x| <= half."""
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)  # axis-parallel rays: no 0/0
    t1, t2 = (-half - o) / d, (half - o) / d
    return np.minimum(t1, t2), np.maximum(t1, t2)


def _cast_box(
    img: np.ndarray,
    depth: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    norm: np.ndarray,
    origin: np.ndarray,
    fwd: np.ndarray,
    right: np.ndarray,
    boxes: Boxes,
    b: int,
) -> None:
    """Ray casts box b over an image window (`img`, `depth`: views, so writes land in the image) whose columns
    have image-x slopes x and rows image-y slopes y: the slab method in the box frame, separable into per-column
    (sides) and per-row (top and bottom) entry and exit parameters. Hits nearer than 1 mm count as misses, so a
    ray that starts inside the box does not see it."""
    c, s = np.cos(boxes.yaw[b]), np.sin(boxes.yaw[b])
    o = origin - boxes.center[b]
    half = boxes.half[b]
    # Ray directions in the box frame: horizontal per column (linear in x), vertical per row.
    dx = (c * fwd[0] + s * fwd[1]) + x * (c * right[0] + s * right[1])
    dy = (-s * fwd[0] + c * fwd[1]) + x * (-s * right[0] + c * right[1])
    dz = -y
    x_in, x_out = _slab(c * o[0] + s * o[1], dx, half[0])
    y_in, y_out = _slab(-s * o[0] + c * o[1], dy, half[1])
    z_in, z_out = _slab(o[2], dz, half[2])
    side_in, side_out = np.maximum(x_in, y_in), np.minimum(x_out, y_out)
    # Dense over the window in float32 (a box's footprint is mostly box): entry parameter, hit, depth test.
    f32 = np.float32
    t_in = np.maximum(side_in.astype(f32)[None, :], z_in.astype(f32)[:, None])
    hit = np.minimum(side_out.astype(f32)[None, :], z_out.astype(f32)[:, None]) >= t_in
    hit &= t_in > 1e-3
    hit &= t_in < depth
    if not hit.any():
        return
    np.copyto(depth, t_in, where=hit)
    hit3 = np.repeat(hit, 3, axis=1)  # per RGB byte of `img`
    rgb = np.empty((*hit.shape, 3), f32)
    if boxes.emissive[b]:
        rgb[:] = boxes.color[b]
    else:  # shading by the entry face's normal facing the ray: a side face (per column) or top/bottom (per row)
        sun_x, sun_y = c * SUN[0] + s * SUN[1], -s * SUN[0] + c * SUN[1]
        side_sun = np.where(y_in > x_in, np.where(dy > 0, -sun_y, sun_y), np.where(dx > 0, -sun_x, sun_x))
        side_shade = (0.55 + 0.45 * np.clip(side_sun, 0, 1)).astype(f32)
        cap_shade = (0.55 + 0.45 * np.clip(np.where(dz > 0, -SUN[2], SUN[2]), 0, 1)).astype(f32)
        shade = np.where(z_in[:, None] > side_in[None, :], cap_shade[:, None], side_shade[None, :])
        fog = np.multiply(t_in, norm)  # distance
        fog *= f32(1 / 250.0)
        np.clip(fog, 0.0, 0.8, out=fog)
        shade *= 1 - fog
        for k in range(3):
            np.multiply(shade, f32(boxes.color[b, k]), out=rgb[..., k])
            rgb[..., k] += fog * f32(HAZE[k])
    np.copyto(img, rgb.reshape(img.shape), where=hit3, casting="unsafe")
