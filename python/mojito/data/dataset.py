"""A torch Dataset over the feature cache, and the collate that makes the model's batch dict."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from mojito.data.cache import FeatureCache
from mojito.data.features import lidar_tokens, scene_seed

BATCH_KEYS = ("image", "lidar_points", "lidar_centers", "lidar_mask", "status", "target", "bev")


class FeatureDataset(Dataset):
    """Cached scenes as model inputs: `image` (3, H, W) float in [0, 1], `lidar_points` (K, N, F),
    `lidar_centers` (K, 3), `lidar_mask` (K,) bool, `status` (8,), `target` (8, 3), and `token`.

    With `resample_pillars`, every epoch (`set_epoch`) draws new pillar points from the cached cloud
    (needs a cache built with `keep_points=True`); otherwise the cache-time draw is used, as the reference.
    """

    def __init__(self, cache: FeatureCache, tokens: Sequence[str], resample_pillars: bool = False) -> None:
        if resample_pillars and not (cache.cfg.lidar and cache.cfg.keep_points):
            raise ValueError("resample_pillars needs a LiDAR feature cache built with keep_points=True")
        self.cache = cache
        self.tokens = list(tokens)
        self.resample = resample_pillars
        self.epoch = 0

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
        return to_item(arr)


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
