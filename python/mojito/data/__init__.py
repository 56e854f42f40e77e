"""Driving data: the NAVSIM/OpenScene reader, model features and their cache, datasets, BEV targets, splits.

Names are imported on first use, so reading logs does not pay for torch (only the datasets need it).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "FeatureCache": "cache", "StaleEntry": "cache",
    "BevConfig": "bev", "BEV_CHANNELS": "bev", "bev_target": "bev", "bev_targets": "bev",
    "FeatureDataset": "dataset", "StatusOnly": "dataset", "WithBev": "dataset", "collate": "dataset",
    "to_item": "dataset",
    "FeatureConfig": "features", "build_features": "features", "camera_feature": "features",
    "features_from_sensors": "features", "resize_bilinear": "features", "stitch_cameras": "features",
    "EgoStatus": "openscene", "Scene": "openscene", "SceneFilter": "openscene", "SceneLoader": "openscene",
    "load_log": "openscene", "scene_filter": "openscene",
    "Split": "split", "feature_config": "split", "training_datasets": "split",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'mojito.data' has no attribute {name!r}")
    return getattr(importlib.import_module(f"mojito.data.{_EXPORTS[name]}"), name)
