"""The LiDAR caster: the merged point cloud of five LiDARs on the ego, by ray casting the scene in numpy.

Each beam meets the flat ground analytically (its reflectivity from the texture's material) and each box with
the slab method, against only the beams that pass near the box. The ego's own body blocks the beams pointing
into it; returns thin out with range and carry range and intensity noise.

Frames: the LiDAR frame is the ego frame (lidar2ego = identity): rear axle on the ground, x forward, y left.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mojito.synth.render import LIDARS, MATERIALS, Boxes, GroundTexture
from mojito.synth.traffic import EGO_HEIGHT, EGO_LENGTH, EGO_REAR_TO_CENTER, EGO_WIDTH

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


def ray_box(
    origins: np.ndarray, dirs: np.ndarray, center: np.ndarray, yaw: float, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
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
