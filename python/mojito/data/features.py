"""Model inputs of one scene: the stitched camera image, PillarGroup LiDAR tokens, ego status and target.

Camera (TransFuser / MOJITO, `docs/model.md` §2.1): CAM_L0[28:-28, 416:-416] | CAM_F0[28:-28, :] |
CAM_R0[28:-28, 416:-416] of the current frame, stitched left to right, resized bilinearly (OpenCV's
INTER_LINEAR: half-pixel centres, no antialiasing, rounded back to uint8) and scaled to [0, 1]. Images that are
not 1920 x 1080 get the same crop in proportion. LiDAR (`docs/pillar_group.md` §1–§7): the current merged cloud's x, y, z through
`mojito.pillar_group`, seeded from the scene token so that a cache is reproducible.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace

import numpy as np

from mojito.data.openscene import Scene

FEATURE_FORMAT = 2  # bump when the meaning of a feature changes: every cache built before becomes stale


@dataclass(frozen=True)
class FeatureConfig:
    """How features are computed; its `key()` names the cache folder."""

    image_size: tuple[int, int] = (256, 1024)  # (H, W) of the stitched image
    cameras: tuple[str, str, str] = ("CAM_L0", "CAM_F0", "CAM_R0")
    lidar: bool = True
    num_pillars: int = 512
    points_per_pillar: int = 64
    pillar_features: tuple[str, ...] = ("dx", "dy", "z")
    x_range: tuple[float, float] = (0.0, 32.0)
    y_range: tuple[float, float] = (-16.0, 16.0)
    z_range: tuple[float, float] = (-3.0, 100.0)
    grid: tuple[int, int] = (32, 32)
    num_poses: int = 8  # target poses at 0.5 s
    seed: int = 0  # mixed with each scene token for the pillar sampling
    keep_points: bool = False  # also cache the cropped cloud, for per-epoch resampling of the pillar points

    def __post_init__(self) -> None:
        h, w = self.image_size
        if int(h) != h or int(w) != w or h < 1 or w < 1:
            raise ValueError(f"image_size must be two positive integers (H, W), got {self.image_size}")
        if len(self.cameras) != 3:
            raise ValueError(f"cameras must name the left, front and right cameras, got {self.cameras}")
        if self.num_pillars < 1 or self.points_per_pillar < 1 or self.num_poses < 1:
            raise ValueError("num_pillars, points_per_pillar and num_poses must be >= 1")

    @classmethod
    def preset(cls, name: str, **overrides) -> "FeatureConfig":
        """ "paper": 256 x 1024 image, 512 pillars x 64 points; "tiny": 64 x 256, 64 x 32 (the model presets' inputs)."""
        presets = {"paper": {}, "tiny": {"image_size": (64, 256), "num_pillars": 64, "points_per_pillar": 32}}
        if name not in presets:
            raise ValueError(f"unknown feature preset {name!r}; choose from {sorted(presets)}")
        return replace(cls(), **{**presets[name], **overrides})

    def key(self) -> str:
        """A short stable hash of everything that changes the features."""
        blob = json.dumps({"format": FEATURE_FORMAT, **asdict(self)}, sort_keys=True)
        return hashlib.blake2b(blob.encode(), digest_size=8).hexdigest()

    def pillar_kwargs(self) -> dict:
        return dict(x_range=self.x_range, y_range=self.y_range, z_range=self.z_range, grid=self.grid,
                    num_pillars=self.num_pillars, points_per_pillar=self.points_per_pillar,
                    features=self.pillar_features)  # fmt: skip


def scene_seed(token: str, seed: int, epoch: int = 0) -> int:
    """A 63-bit seed from (token, config seed, epoch): the pillar draw of a training epoch > 0."""
    digest = hashlib.blake2b(f"{token}/{seed}/{epoch}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


def cloud_seed(cloud: np.ndarray, seed: int) -> int:
    """A 63-bit seed from the cropped cloud itself and the config seed: the same scan always samples the same
    pillars, in the feature cache and at inference (where NAVSIM's AgentInput carries no scene token)."""
    h = hashlib.blake2b(digest_size=8, key=int(seed).to_bytes(8, "little", signed=True))
    h.update(np.ascontiguousarray(cloud, dtype=np.float32).tobytes())
    return int.from_bytes(h.digest(), "little") >> 1


# ---------------------------------------------------------------------------------------------------------
# Camera


def _linear_taps(src: int, dst: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """OpenCV INTER_LINEAR sampling along one axis: left index, right index, right weight."""
    scale = src / dst
    x = (np.arange(dst) + 0.5) * scale - 0.5
    i0 = np.floor(x).astype(np.int64)
    w = x - i0
    w = np.where(i0 < 0, 0.0, w)
    i0 = np.clip(i0, 0, src - 1)
    w = np.where(i0 >= src - 1, 0.0, w)
    return i0, np.minimum(i0 + 1, src - 1), w


def resize_bilinear(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W, C) uint8 -> (height, width, C) uint8 as cv2.resize(img, (width, height)) (INTER_LINEAR)."""
    y0, y1, wy = _linear_taps(img.shape[0], height)
    x0, x1, wx = _linear_taps(img.shape[1], width)
    f = img.astype(np.float32)
    rows = f[y0] * (1.0 - wy)[:, None, None].astype(np.float32) + f[y1] * wy[:, None, None].astype(np.float32)
    out = rows[:, x0] * (1.0 - wx)[None, :, None].astype(np.float32) + rows[:, x1] * wx[None, :, None].astype(
        np.float32
    )
    return np.floor(out + 0.5).clip(0, 255).astype(np.uint8)


def crop_rows_cols(height: int, width: int) -> tuple[int, int]:
    """TransFuser's crop (28 rows top and bottom, 416 columns each side of the side cameras) scaled to the image."""
    return int(round(28 * height / 1080)), int(round(416 * width / 1920))


def stitch_cameras(left: np.ndarray, front: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The cropped [L0 | F0 | R0] panorama, (H - 2r, 3W - 4c, 3) uint8."""
    for name, im in (("CAM_L0", left), ("CAM_R0", right)):
        if im.shape != front.shape:
            raise ValueError(f"{name} is {im.shape}, CAM_F0 is {front.shape}: the cameras must share one size")
    if front.ndim != 3 or front.shape[2] != 3 or front.dtype != np.uint8:
        raise ValueError(f"camera images must be (H, W, 3) uint8, got {front.shape} {front.dtype}")
    r, c = crop_rows_cols(*front.shape[:2])
    h = front.shape[0]
    return np.concatenate([left[r : h - r, c:-c], front[r : h - r], right[r : h - r, c:-c]], axis=1)


def camera_feature(left: np.ndarray, front: np.ndarray, right: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(3, H, W) uint8 stitched, resized image (divide by 255 for the model's [0, 1] input)."""
    return resize_bilinear(stitch_cameras(left, front, right), *size).transpose(2, 0, 1).copy()


# ---------------------------------------------------------------------------------------------------------
# One scene


def crop_cloud(points: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """x, y, z of the points inside the pillar grid's ranges (half-open), float32."""
    xyz = points[:, :3]
    (x0, x1), (y0, y1), (z0, z1) = cfg.x_range, cfg.y_range, cfg.z_range
    keep = (
        (xyz[:, 0] >= x0)
        & (xyz[:, 0] < x1)
        & (xyz[:, 1] >= y0)
        & (xyz[:, 1] < y1)
        & (xyz[:, 2] >= z0)
        & (xyz[:, 2] < z1)
    )
    return np.ascontiguousarray(xyz[keep], dtype=np.float32)


def lidar_tokens(cloud: np.ndarray, cfg: FeatureConfig, seed: int) -> dict[str, np.ndarray]:
    """PillarGroup tokens of a cropped cloud, as the model's three LiDAR arrays."""
    from mojito.lidar import pillar_group

    tok = pillar_group(cloud, seed=seed, **cfg.pillar_kwargs())
    return {"lidar_points": tok.points, "lidar_centers": tok.centers, "lidar_mask": tok.mask}


def fps_knn_tokens(cloud: np.ndarray, num_groups: int, group_size: int, seed: int) -> dict[str, np.ndarray]:
    """Uni3D's FPS + KNN grouping of a cropped cloud, as the model's three LiDAR arrays."""
    from mojito.lidar import fps_knn_group

    tok = fps_knn_group(cloud, num_groups=num_groups, group_size=group_size, seed=seed)
    return {"lidar_points": tok.points, "lidar_centers": tok.centers, "lidar_mask": tok.mask}


def build_features(scene: Scene, cfg: FeatureConfig) -> dict[str, np.ndarray | str]:
    """The model's inputs and target for one scene (image kept as uint8 (3, H, W); see `to_batch_item`)."""
    left, front, right = (scene.camera(c) for c in cfg.cameras)
    out: dict[str, np.ndarray | str] = {
        "token": scene.token,
        "image": camera_feature(left, front, right, cfg.image_size),
        "status": scene.status_vector(),
        "target": scene.future_trajectory(cfg.num_poses).astype(np.float32),
    }
    if cfg.lidar:
        cloud = crop_cloud(scene.lidar(), cfg)
        out.update(lidar_tokens(cloud, cfg, cloud_seed(cloud, cfg.seed)))
        if cfg.keep_points:
            out["lidar_cloud"] = cloud
    return out


def features_from_sensors(images: dict[str, np.ndarray], points: np.ndarray | None, status: np.ndarray,
                          cfg: FeatureConfig, regroup: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """A scene's model inputs from raw sensors (NAVSIM's AgentInput): the cam_l0 | cam_f0 | cam_r0 strip, LiDAR
    tokens of the (M, 3+) cloud, the 8-d status; the same computation as `build_features` and the feature
    cache, bit for bit (no batch dim, image as uint8 (3, H, W)). `regroup` = (groups, group size): Uni3D's
    FPS + KNN groups instead of pillars, as `FeatureDataset` regroups the cached cloud."""
    out: dict[str, np.ndarray] = {
        "image": camera_feature(images["cam_l0"], images["cam_f0"], images["cam_r0"], cfg.image_size),
        "status": np.asarray(status, dtype=np.float32).reshape(8),
    }
    if cfg.lidar:
        if points is None:
            raise ValueError("this feature configuration reads the LiDAR, and the input has no point cloud")
        cloud = crop_cloud(np.asarray(points, dtype=np.float32), cfg)
        seed = cloud_seed(cloud, cfg.seed)
        if regroup is None:
            out.update(lidar_tokens(cloud, cfg, seed))
        else:
            out.update(fps_knn_tokens(cloud, *regroup, seed % (1 << 31)))
    return out
