"""What the synthetic sensors see, and from where: the sensor rig and the scene.

The rig is nuPlan's, roughly: eight yaw-only pinhole cameras and five LiDARs on the ego. The scene is the flat
ground (z = 0), painted once per log into a top-down texture (asphalt, lane markings, sidewalks, grass; PIL
draws the polygons and lines), and upright boxes (vehicles, pedestrians, static objects, buildings, signal
heads) at each simulation step. The casters are `mojito.synth.camera` and `mojito.synth.lidar_scan`.

Frames: the ego frame is NAVSIM's (rear axle on the ground, x forward, y left, z up); the LiDAR frame equals it
(lidar2ego = identity). Cameras use OpenCV axes (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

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
