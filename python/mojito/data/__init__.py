"""Driving data: the NAVSIM/OpenScene reader, model features and their cache, and a synthetic world.

Names are imported on first use, so `mojito data synth` does not pay for torch (only the Dataset needs it).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "FeatureCache": "cache", "StaleEntry": "cache",
    "BevConfig": "bev", "BEV_CHANNELS": "bev", "bev_target": "bev", "bev_targets": "bev",
    "FeatureDataset": "dataset", "WithBev": "dataset", "collate": "dataset", "to_item": "dataset",
    "FeatureConfig": "features", "build_features": "features", "camera_feature": "features",
    "resize_bilinear": "features", "stitch_cameras": "features",
    "EgoStatus": "navsim", "Scene": "navsim", "SceneFilter": "navsim", "SceneLoader": "navsim", "load_log": "navsim",
    "SynthConfig": "synth", "synthesize": "synth",
    "WorldConfig": "world", "make_world": "world",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'mojito.data' has no attribute {name!r}")
    return getattr(importlib.import_module(f"mojito.data.{_EXPORTS[name]}"), name)
