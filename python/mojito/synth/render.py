"""Sensors of the synthetic world: pinhole cameras and a 5-LiDAR merged point cloud, both by ray casting.

The flat ground (z = 0) is painted once per log into a top-down texture (asphalt, lane markings, sidewalks,
grass; PIL draws the polygons and lines), and boxes (vehicles, pedestrians, static objects, buildings, signal
heads) are intersected exactly with the slab method in each box's frame. The cameras have yaw only, so a
camera's rays separate into per-column and per-row parts: the ground is one texture gather from outer products
and each box is cast over its projected footprint from per-column and per-row slab distances. The LiDAR casts
its beam pattern against the same scene, each box against the beams that pass near it. Both are numpy.

Frames: the ego frame is NAVSIM's (rear axle on the ground, x forward, y left, z up); the LiDAR frame equals it
(lidar2ego = identity). Cameras use OpenCV axes (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw

from mojito.synth.traffic import EGO_HEIGHT, EGO_LENGTH, EGO_REAR_TO_CENTER, EGO_WIDTH
from mojito.synth.world import World

# name: (x, y, z in the ego frame, yaw) — nuPlan's ring of eight cameras, roughly.
CAMERA_MOUNTS = {
    "CAM_F0": (1.75, 0.0, 1.6, 0.0),
    "CAM_L0": (1.65, 0.45, 1.6, np.deg2rad(55.0)),
    "CAM_R0": (1.65, -0.45, 1.6, np.deg2rad(-55.0)),
    "CAM_L1": (1.2, 0.9, 1.6, np.deg2rad(110.0)),
    "CAM_R1": (1.2, -0.9, 1.6, np.deg2rad(-110.0)),
    "CAM_L2": (-0.5, 0.9, 1.6, np.deg2rad(150.0)),
    "CAM_R2": (-0.5, -0.9, 1.6, np.deg2rad(-150.0)),
    "CAM_B0": (-1.0, 0.0, 1.6, np.pi),
}
NUPLAN_FOCAL = 1545.0  # px at 1920 × 1080 (horizontal field of view ≈ 64°)

# LiDARs (x, y, z, rings, azimuth steps, lowest and highest elevation in degrees, max range m).
LIDARS = [
    (1.46, 0.0, 2.3, 32, 1024, -25.0, 12.0, 100.0),  # roof (the car itself hides its steepest beams)
    (4.1, 0.0, 0.55, 16, 256, -15.0, 10.0, 30.0),  # front bumper
    (-1.2, 0.0, 0.55, 16, 256, -15.0, 10.0, 30.0),  # rear bumper
    (1.45, 1.2, 0.9, 16, 256, -15.0, 10.0, 30.0),  # left mirror
    (1.45, -1.2, 0.9, 16, 256, -15.0, 10.0, 30.0),  # right mirror
]

# Ground materials of the texture: id -> (base colour, LiDAR reflectivity).
GRASS, SIDEWALK, ASPHALT, WHITE, YELLOW = range(5)
MATERIALS = {
    GRASS: ((78, 112, 56), 0.25),
    SIDEWALK: ((168, 166, 160), 0.35),
    ASPHALT: ((72, 72, 76), 0.12),
    WHITE: ((232, 232, 228), 0.85),
    YELLOW: ((222, 182, 48), 0.65),
}
SUN = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])


def intrinsics(width: int, height: int) -> np.ndarray:
    """nuPlan-like pinhole intrinsics scaled to the image size."""
    f = NUPLAN_FOCAL * width / 1920.0
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def camera_pose(ego_pose: np.ndarray, mount: tuple) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) and rotation (3, 3), camera axes -> world, of a camera `mount` (x, y, z, yaw in the
    ego frame) on the ego at `ego_pose` (x, y, yaw)."""
    ex, ey, eyaw = ego_pose
    c, s = np.cos(eyaw), np.sin(eyaw)
    mx, my, mz, myaw = mount
    origin = np.array([ex + c * mx - s * my, ey + s * mx + c * my, mz])
    R = np.zeros((3, 3))
    R[:2, :2] = [[c, -s], [s, c]]
    R[2, 2] = 1.0
    return origin, R @ sensor2lidar_rotation(myaw)


def sensor2lidar_rotation(yaw: float) -> np.ndarray:
    """Rotation taking camera axes (x right, y down, z forward) into the LiDAR/ego frame."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[s, 0.0, c], [-c, 0.0, s], [0.0, -1.0, 0.0]])


# ---------------------------------------------------------------------------------------------------------
# Scene content


@dataclass
class GroundTexture:
    """The painted ground: material ids and colours on a regular grid over the log's extent."""

    origin: np.ndarray  # world xy of pixel (0, 0)'s corner
    res: float  # metres per pixel
    material: np.ndarray  # (H, W) uint8
    color: np.ndarray  # (H, W, 3) uint8

    def lookup(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((xy - self.origin) / self.res).astype(np.int64)
        h, w = self.material.shape
        col, row = np.clip(ij[:, 0], 0, w - 1), np.clip(ij[:, 1], 0, h - 1)
        return self.material[row, col], self.color[row, col]


def paint_ground(world: World, res: float = 0.12, seed: int = 0) -> GroundTexture:
    """Rasterises sidewalks, road polygons, lane markings, stop lines and crossings into a texture."""
    polys = [p for _, _, p in world.map_objects] + world.sidewalks
    allpts = np.concatenate(polys)
    lo, hi = allpts.min(0) - 30.0, allpts.max(0) + 30.0
    w, h = (np.ceil((hi - lo) / res)).astype(int)
    mat = Image.new("L", (int(w), int(h)), GRASS)
    draw = ImageDraw.Draw(mat)
    px = lambda pts: [tuple(p) for p in ((np.asarray(pts) - lo) / res)]  # noqa: E731
    for walk in world.sidewalks:
        draw.polygon(px(walk), fill=SIDEWALK)
    for _, layer, poly in world.map_objects:
        draw.polygon(px(poly), fill=ASPHALT)
    for line, color, width, dashed in world.markings:
        fill, wpx = (WHITE if color == "white" else YELLOW), max(1, int(round(width / res)))
        for seg in _dashes(line) if dashed else [line]:
            draw.line(px(seg), fill=fill, width=wpx, joint="curve")
    for a, b in world.crosswalks:  # zebra stripes across the road
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        for k in np.arange(0.0, np.linalg.norm(b - a), 1.2):
            p = a + k * d
            draw.polygon(px([p - 1.5 * n, p - 1.5 * n + 0.6 * d, p + 1.5 * n + 0.6 * d, p + 1.5 * n]), fill=WHITE)
    material = np.asarray(mat)
    base = np.array([MATERIALS[m][0] for m in range(len(MATERIALS))], dtype=np.float32)
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, material.shape).astype(np.float32)
    shade = 1.0 + 0.06 * noise
    planes = []
    for k in range(3):  # channel by channel: 2-D operations, no 3-long inner loops
        plane = np.take(base[:, k], material)
        plane *= shade
        planes.append(np.clip(plane, 0, 255, out=plane).astype(np.uint8))
    return GroundTexture(lo, res, material, np.stack(planes, axis=-1))


def _dashes(line: np.ndarray, on: float = 3.0, off: float = 6.0) -> list[np.ndarray]:
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    out = []
    for start in np.arange(0.0, s[-1], on + off):
        ss = np.linspace(start, min(start + on, s[-1]), 4)
        out.append(np.stack([np.interp(ss, s, line[:, 0]), np.interp(ss, s, line[:, 1])], axis=1))
    return out


@dataclass
class Boxes:
    """Upright boxes in the world: centre (x, y, z), yaw, half extents, colour, reflectivity, emissive."""

    center: np.ndarray  # (B, 3)
    yaw: np.ndarray  # (B,)
    half: np.ndarray  # (B, 3)
    color: np.ndarray  # (B, 3) float
    reflect: np.ndarray  # (B,)
    emissive: np.ndarray  # (B,) bool

    def __len__(self) -> int:
        return len(self.yaw)

    def near(self, xy: np.ndarray, radius: float) -> "Boxes":
        keep = np.linalg.norm(self.center[:, :2] - xy, axis=1) < radius + np.linalg.norm(self.half[:, :2], axis=1)
        return Boxes(*(a[keep] for a in (self.center, self.yaw, self.half, self.color, self.reflect, self.emissive)))


def scene_boxes(world: World, step: int) -> Boxes:
    """Every box visible at simulation step `step` (the ego's own body excluded)."""
    rows: list[tuple] = []  # (cx, cy, cz, yaw, hl, hw, hh, r, g, b, reflect, emissive)
    for tr in world.tracks:
        x, y, yaw = tr.pose[step]
        length, w, h = tr.size
        if tr.kind == "vehicle":  # body and a glassy cabin
            rows.append((x, y, 0.3 + 0.25 * h, yaw, length / 2, w / 2, 0.25 * h, *tr.color, 0.5, False))
            cx, cy = x - 0.08 * length * np.cos(yaw), y - 0.08 * length * np.sin(yaw)
            rows.append((cx, cy, 0.8 * h, yaw, 0.28 * length, 0.47 * w, 0.2 * h, 40, 50, 60, 0.3, False))
            rows.append((x, y, 0.15, yaw, 0.42 * length, 0.45 * w, 0.15, 20, 20, 20, 0.2, False))  # wheels/shadow
        else:
            rows.append(
                (x, y, h / 2, yaw, length / 2, w / 2, h / 2, *tr.color, 0.6 if tr.kind != "pedestrian" else 0.35, False)
            )
    for c, size, color in world.scenery:
        rows.append((c[0], c[1], c[2], c[3], size[0] / 2, size[1] / 2, size[2] / 2, *color, 0.4, False))
    for lt in world.lights:
        x, y = lt.head_xy
        rows.append((x, y, 2.6, lt.head_yaw, 0.1, 0.1, 2.6, 90, 90, 95, 0.4, False))  # pole
        fx, fy = np.cos(lt.head_yaw), np.sin(lt.head_yaw)
        rows.append((x + 0.2 * fx, y + 0.2 * fy, 5.0, lt.head_yaw, 0.15, 0.2, 0.55, 25, 25, 25, 0.4, False))
        red = bool(lt.red[step])
        lamp = (255, 30, 20) if red else (40, 255, 90)
        z = 5.3 if red else 4.7
        rows.append((x + 0.38 * fx, y + 0.38 * fy, z, lt.head_yaw, 0.04, 0.16, 0.16, *lamp, 0.9, True))
    a = np.array(rows, dtype=np.float64)
    return Boxes(a[:, 0:3], a[:, 3], a[:, 4:7], a[:, 7:10], a[:, 10], a[:, 11].astype(bool))


def face_normal(axis: np.ndarray, dirs: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World normal of the entry face (facing the ray)."""
    c, s = np.cos(yaw), np.sin(yaw)
    n = np.zeros_like(dirs)
    n[axis == 0] = np.stack([c, s, np.zeros_like(c)], axis=1)[axis == 0]
    n[axis == 1] = np.stack([-s, c, np.zeros_like(c)], axis=1)[axis == 1]
    n[axis == 2, 2] = 1.0
    flip = (n * dirs).sum(1) > 0
    n[flip] *= -1
    return n


# ---------------------------------------------------------------------------------------------------------
# Camera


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


_SKY, _SKY_GRADIENT = np.array([150.0, 185.0, 225.0], np.float32), np.array([-60.0, -50.0, -20.0], np.float32)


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


def clipped_footprint(pc: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates bounding a box (8 corners in camera axes) clipped by the near plane: its corners in
    front and the points where its edges cross the plane."""
    za, zb = pc[_EDGES[:, 0], 2], pc[_EDGES[:, 1], 2]
    cross = (za - NEAR_PLANE) * (zb - NEAR_PLANE) < 0
    a, b = pc[_EDGES[cross, 0]], pc[_EDGES[cross, 1]]
    t = ((NEAR_PLANE - a[:, 2]) / (b[:, 2] - a[:, 2]))[:, None]
    pts = np.concatenate([pc[pc[:, 2] >= NEAR_PLANE], a + t * (b - a)])
    return K[0, 0] * pts[:, 0] / pts[:, 2] + K[0, 2], K[1, 1] * pts[:, 1] / pts[:, 2] + K[1, 2]


BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
HAZE = np.array([170.0, 180.0, 195.0])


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


# ---------------------------------------------------------------------------------------------------------
# LiDAR


@lru_cache(maxsize=1)
def lidar_rays() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Beam pattern of the 5 LiDARs in the ego frame: origins, unit directions, ring, lidar id, max range."""
    origins, dirs, rings, ids, ranges = [], [], [], [], []
    for k, (x, y, z, n_ring, n_az, lo, hi, rmax) in enumerate(LIDARS):
        elev = np.deg2rad(np.linspace(lo, hi, n_ring))
        az = np.linspace(-np.pi, np.pi, n_az, endpoint=False)
        e, a = np.meshgrid(elev, az, indexing="ij")
        d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
        dirs.append(d)
        origins.append(np.broadcast_to([x, y, z], d.shape))
        rings.append(np.repeat(np.arange(n_ring), n_az))
        ids.append(np.full(len(d), k))
        ranges.append(np.full(len(d), rmax))
    out = (
        np.concatenate(origins),
        np.concatenate(dirs),
        np.concatenate(rings),
        np.concatenate(ids),
        np.concatenate(ranges),
    )
    for a in out:
        a.flags.writeable = False
    return out


def cast_lidar(
    texture: GroundTexture,
    boxes: Boxes,
    ego_pose: np.ndarray,
    rng: np.random.Generator,
    noise: float = 0.02,
    dropout: bool = True,
) -> np.ndarray:
    """(M, 6) float32 merged point cloud x, y, z, intensity, ring, lidar_id in the ego (= LiDAR) frame."""
    o_ego, d_ego, ring, lid, rmax = lidar_rays()
    ex, ey, eyaw = ego_pose
    c, s = np.cos(eyaw), np.sin(eyaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    origins = o_ego @ rot.T + np.array([ex, ey, 0.0])
    dirs = d_ego @ rot.T
    t = np.full(len(dirs), np.inf)
    refl = np.zeros(len(dirs))
    cosine = np.ones(len(dirs))
    down = dirs[:, 2] < -1e-6
    t[down] = -origins[down, 2] / dirs[down, 2]
    gxy = origins[down, :2] + t[down, None] * dirs[down, :2]
    gmat, _ = texture.lookup(gxy)
    refl[down] = np.array([MATERIALS[m][1] for m in range(len(MATERIALS))])[gmat]
    cosine[down] = -dirs[down, 2]
    near = boxes.near(np.array([ex, ey]), 100.0)
    sensors_xy = np.array([ex, ey]) + np.array([lidar[:2] for lidar in LIDARS]) @ rot[:2, :2].T
    radius = np.hypot(near.half[:, 0], near.half[:, 1]) + 0.05
    for b in range(len(near)):
        idx = _beams_near(near.center[b, :2], radius[b], sensors_xy, eyaw)
        if len(idx) == 0:
            continue
        tb, axis = ray_box(origins[idx], dirs[idx], near.center[b], near.yaw[b], near.half[b])
        closer = tb < t[idx]
        if closer.any():
            hit = idx[closer]
            t[hit] = tb[closer]
            refl[hit] = near.reflect[b]
            n = face_normal(axis[closer], dirs[hit], np.full(len(hit), near.yaw[b]))
            cosine[hit] = np.abs((n * dirs[hit]).sum(1))
    # The ego's own body blocks the beams that point into it.
    ego_center = np.array([ex + c * EGO_REAR_TO_CENTER, ey + s * EGO_REAR_TO_CENTER, EGO_HEIGHT / 2])
    t_self, _ = ray_box(origins, dirs, ego_center, eyaw, np.array([EGO_LENGTH, EGO_WIDTH, EGO_HEIGHT]) / 2)
    keep = np.isfinite(t) & (t <= rmax) & ~(t_self < t)
    if dropout:  # returns thin out with range (weak echoes), on top of the beams' angular spread
        keep &= rng.random(len(t)) > 0.05 + 0.5 * (np.minimum(t, 100.0) / 100.0) ** 2
    t = t + rng.normal(0.0, noise, len(t))
    pts_world = origins[keep] + t[keep, None] * dirs[keep]
    rel = pts_world - np.array([ex, ey, 0.0])
    xyz = rel @ rot  # world -> ego
    falloff = 1.0 - 0.4 * np.minimum(t[keep], 100.0) / 100.0
    intensity = np.clip(
        255.0 * refl[keep] * (0.3 + 0.7 * cosine[keep]) * falloff + rng.normal(0, 2.0, keep.sum()), 0, 255
    )
    return np.column_stack([xyz, np.round(intensity), ring[keep], lid[keep]]).astype(np.float32)


def _beams_near(center: np.ndarray, radius: float, sensors_xy: np.ndarray, yaw: float) -> np.ndarray:
    """Indices into `lidar_rays()` of the beams that can hit a box within `radius` of `center` (world xy): per
    LiDAR, every ring at the azimuths whose horizontal line passes within `radius` ahead (a window of
    ±asin(radius / distance) around the box's bearing, plus one step), none when the box is out of range."""
    out, offset = [], 0
    for (_, _, _, n_ring, n_az, _, _, rmax), xy in zip(LIDARS, sensors_xy):
        rel = center - xy
        dist = float(np.hypot(rel[0], rel[1]))
        if dist <= rmax + radius:
            if dist <= 1.5 * radius:  # close: every azimuth (the window test needs the box well ahead)
                az = np.arange(n_az)
            else:
                step = 2 * np.pi / n_az
                bearing = np.arctan2(rel[1], rel[0]) - yaw + np.pi  # in the azimuth grid, which starts at -pi
                half = np.arcsin(radius / dist) + step
                az = np.arange(int(np.ceil((bearing - half) / step)), int(np.floor((bearing + half) / step)) + 1) % n_az
            out.append((offset + n_az * np.arange(n_ring)[:, None] + az[None, :]).ravel())
        offset += n_ring * n_az
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def ray_box(origins: np.ndarray, dirs: np.ndarray, center: np.ndarray, yaw: float, half: np.ndarray):
    """Entry distance (inf on a miss) and entry face axis (0 x, 1 y, 2 z) of rays against one upright box.

    origins: (3,) or (P, 3); dirs: (P, 3). The slab method in the box frame; rays starting inside miss.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    o = np.broadcast_to(np.asarray(origins, np.float64) - center, dirs.shape)
    o3 = np.stack([c * o[:, 0] + s * o[:, 1], -s * o[:, 0] + c * o[:, 1], o[:, 2]], axis=1)
    d3 = np.stack([c * dirs[:, 0] + s * dirs[:, 1], -s * dirs[:, 0] + c * dirs[:, 1], dirs[:, 2]], axis=1)
    d3 = np.where(np.abs(d3) < 1e-12, 1e-12, d3)  # axis-parallel rays: no 0/0 in the slabs
    inv = 1.0 / d3
    t1 = (-half - o3) * inv
    t2 = (half - o3) * inv
    tmin3 = np.minimum(t1, t2)
    tmin, tmax = tmin3.max(axis=1), np.maximum(t1, t2).min(axis=1)
    hit = (tmax >= tmin) & (tmin > 1e-3)
    return np.where(hit, tmin, np.inf), tmin3.argmax(axis=1)
