"""A torch Dataset over the feature cache, and the collate that makes the model's batch dict."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from mojito.data.cache import FeatureCache
from mojito.data.features import cloud_seed, fps_knn_tokens, lidar_tokens, scene_seed

BATCH_KEYS = ("image", "lidar_points", "lidar_centers", "lidar_mask", "status", "target", "bev")


class FeatureDataset(Dataset):
    """Cached scenes as model inputs: `image` (3, H, W) float in [0, 1], `lidar_points` (K, N, F),
    `lidar_centers` (K, 3), `lidar_mask` (K,) bool, `status` (8,), `target` (8, 3), and `token`.

    With `resample_pillars`, every epoch (`set_epoch`) draws new pillar points from the cached cloud
    (needs a cache built with `keep_points=True`); otherwise the cache-time draw is used, as the reference.
    With `regroup` = (groups, group size), the LiDAR tokens are Uni3D's FPS + KNN groups of the cached cloud
    instead (computed once, up front: a few ms per scene in C++).
    """

    def __init__(self, cache: FeatureCache, tokens: Sequence[str], resample_pillars: bool = False,
                 regroup: tuple[int, int] | None = None) -> None:
        needs_cloud = resample_pillars or regroup is not None
        if needs_cloud and not (cache.cfg.lidar and cache.cfg.keep_points):
            raise ValueError("resampling or regrouping LiDAR points needs a LiDAR feature cache built with "
                             "keep_points=True")
        self.cache = cache
        self.tokens = list(tokens)
        self.resample = resample_pillars
        self.epoch = 0
        self._groups: dict[str, dict[str, np.ndarray]] = {}
        if regroup is not None:
            for t in self.tokens:
                cloud = cache.load(t)["lidar_cloud"]
                self._groups[t] = fps_knn_tokens(cloud, *regroup, cloud_seed(cloud, cache.cfg.seed) % (1 << 31))

    def set_epoch(self, epoch: int) -> None:
        """Selects the pillar draw of this epoch (epoch 0 is the cached one)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.tokens)

    def __getitem__(self, i: int) -> dict:
        token = self.tokens[i]
        arr = self.cache.load(token)
        if self.resample and self.epoch > 0:
            cfg = self.cache.cfg
            arr.update(lidar_tokens(arr["lidar_cloud"], cfg, scene_seed(token, cfg.seed, self.epoch)))
        arr.update(self._groups.get(token, {}))
        return to_item(arr)


class StatusOnly(Dataset):
    """A view of a feature dataset with only `status` and `target` (what the ego-status MLP reads), kept in
    memory after the first read: the MLP would otherwise decode a whole cache entry (image, LiDAR) per sample."""

    def __init__(self, base: Dataset):
        self.base = base
        self._items: dict[int, dict] = {}

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict:
        if i not in self._items:
            item = self.base[i]
            self._items[i] = {"token": item["token"], "status": item["status"], "target": item["target"]}
        return self._items[i]


class WithBev(Dataset):
    """A feature dataset whose items also carry `bev`, the scene's (C, H, W) uint8 BEV raster
    (`mojito.data.bev.bev_targets`), for the planner's auxiliary BEV loss."""

    def __init__(self, base: Dataset, rasters: dict[str, np.ndarray]) -> None:
        missing = [t for t in base.tokens if t not in rasters]
        if missing:
            raise ValueError(f"no BEV raster for {len(missing)} token(s), e.g. {missing[0]}")
        self.base, self.rasters = base, rasters

    @property
    def tokens(self) -> list[str]:
        return self.base.tokens

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict:
        item = self.base[i]
        item["bev"] = torch.from_numpy(self.rasters[item["token"]])
        return item


def to_item(features: dict) -> dict:
    """Feature arrays (from `build_features` or the cache) as one item of torch tensors (image to [0, 1])."""
    item = {"token": str(features["token"]), "image": torch.from_numpy(features["image"].astype(np.float32) / 255.0)}
    for k in BATCH_KEYS[1:]:
        if k in features:
            item[k] = torch.from_numpy(np.ascontiguousarray(features[k]))
    return item


def collate(items: list[dict]) -> dict:
    """Stacks the tensors of a list of items; `token` becomes a list of strings."""
    if not items:
        raise ValueError("cannot collate an empty batch")
    batch = {"token": [it["token"] for it in items]}
    for k in BATCH_KEYS:
        if k in items[0]:
            batch[k] = torch.stack([it[k] for it in items])
    return batch
