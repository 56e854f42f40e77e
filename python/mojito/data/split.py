"""One split of a data root, as training, evaluation and the figures read it: scenes, model features, scoring scenes.

A data root is a synthetic world (`mojito data synth`: `navsim_logs/`, `sensor_blobs/`, `scoring_scenes/`) or a
NAVSIM/OpenScene root (`navsim_logs/`, `sensor_blobs/`) whose scoring scenes come from a NAVSIM metric-cache
folder. Features are computed once into `<root>/feature_cache/` (verified, rebuilt when stale) with the
settings that the model config implies: image size, pillars, camera-only or not, and the LiDAR tokeniser
(`pillar` uses the cache's PillarGroup tokens; `fps_knn` regroups the cached cloud with Uni3D's FPS + KNN, so
both ablation rows see the same points).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np

from mojito.data.cache import FeatureCache
from mojito.data.dataset import FeatureDataset, StatusOnly, WithBev
from mojito.data.features import FeatureConfig
from mojito.data.openscene import Scene, SceneFilter, SceneLoader
from mojito.geometry import to_local

log = logging.getLogger("mojito.data")

FEATURE_CACHE = "feature_cache"
SCORING_SCENES = "scoring_scenes"


def feature_config(model_config: Any = None) -> FeatureConfig:
    """The feature settings a model config needs: the tiny features when there is none or it reads only the
    status (the ego-status MLP); for `fps_knn` the cropped cloud is kept for regrouping."""
    if model_config is None or not hasattr(model_config, "image_size"):
        return FeatureConfig.preset("tiny")
    cfg = dataclasses.replace(FeatureConfig(), image_size=tuple(model_config.image_size), lidar=model_config.use_lidar,
                              num_pillars=model_config.num_pillars, points_per_pillar=model_config.points_per_pillar)
    if fps_knn_groups(model_config) is not None:
        cfg = dataclasses.replace(cfg, keep_points=True)
    return cfg


def fps_knn_groups(model_config: Any = None) -> tuple[int, int] | None:
    """(groups, group size) when the model reads Uni3D's FPS + KNN groups of the cloud, else None (pillars)."""
    if getattr(model_config, "use_lidar", False) and model_config.lidar_tokenizer == "fps_knn":
        return model_config.num_pillars, model_config.points_per_pillar
    return None


class Split:
    """One split of a data root (ours or a NAVSIM/OpenScene one): its scenes, their features and scoring scenes.

    Every frame with enough history and future is a scene (`frame_interval=1`, as the synthetic world scores
    each of them) unless `scene_filter` says otherwise. Scoring scenes come from `<root>/scoring_scenes/<split>/`
    or, with `metric_cache`, from a NAVSIM metric-cache folder indexed by token.
    """

    def __init__(self, root: str | Path, split: str, *, metric_cache: str | Path | None = None,
                 cache_root: str | Path | None = None, scene_filter: SceneFilter | None = None) -> None:
        from mojito.scoring import iter_metric_cache_folder

        self.root, self.split = Path(root), split
        self.loader = SceneLoader(self.root, split, scene_filter or SceneFilter(frame_interval=1))
        if not len(self.loader):
            raise ValueError(f"{self.root}: split {split!r} has no scenes")
        self.cache_root = Path(cache_root) if cache_root else self.root / FEATURE_CACHE
        self.metric_cache = Path(metric_cache) if metric_cache else None
        if self.metric_cache is not None:
            self._scoring = dict(iter_metric_cache_folder(self.metric_cache))
        else:
            folder = self.root / SCORING_SCENES / split
            self._scoring = {p.stem: p for p in folder.glob("*.npz")} if folder.is_dir() else {}

    @property
    def tokens(self) -> list[str]:
        return self.loader.tokens

    def scene(self, token: str) -> Scene:
        return self.loader[token]

    # --- features -----------------------------------------------------------------------------------------

    def features(self, model_config: Any = None, tokens: list[str] | None = None, *,
                 progress: bool = True) -> FeatureDataset:
        """Model inputs of the split's scenes (all, or `tokens`), computed into the feature cache once."""
        tokens = self.tokens if tokens is None else list(tokens)
        unknown = [t for t in tokens if t not in self.loader]
        if unknown:
            raise ValueError(f"scene(s) {unknown[:3]} not in split {self.split!r} of {self.root}")
        cache = FeatureCache(self.cache_root, feature_config(model_config))
        counts = cache.build([self.loader[t] for t in tokens], progress=progress)
        if counts["skipped"]:
            log.warning("%d of %d scenes of %s skipped (their sensor files are missing or unreadable): %s",
                        counts["skipped"], len(tokens), self.split, cache.skipped_path())
            tokens = [t for t in tokens if cache.path(t).exists()]
        return FeatureDataset(cache, tokens, regroup=fps_knn_groups(model_config))

    # --- scoring scenes ---------------------------------------------------------------------------------------

    @property
    def scoring_source(self) -> Path:
        """Where the split's scoring scenes come from (for messages)."""
        return self.metric_cache or self.root / SCORING_SCENES / self.split

    def has_scoring_scene(self, token: str) -> bool:
        return token in self._scoring

    def scored_tokens(self) -> list[str]:
        """The scenes that have a scoring scene (all of a synthetic split; those in the metric cache for NAVSIM)."""
        return [t for t in self.tokens if t in self._scoring]

    def scoring_scene(self, token: str):
        """The `mojito.scoring.ScoringScene` of a scene; ValueError when it has none."""
        from mojito.scoring import load_metric_cache, load_scene

        if token not in self._scoring:
            raise ValueError(f"no scoring scene for {token} in {self.scoring_source}")
        path = self._scoring[token]
        return load_metric_cache(path) if self.metric_cache is not None else load_scene(path)

    def junction_tokens(self, ahead: float = 35.0) -> list[str]:
        """Scenes with a junction just ahead: an INTERSECTION polygon of the scoring map reaches into the box
        0 < x < `ahead`, |y| < 20 m of the ego frame (where left and right are choices the map can offer)."""
        from mojito.scoring import MAP_LAYERS

        out = []
        for t in self.scored_tokens():
            scene = self.scoring_scene(t)
            for p in np.flatnonzero(scene.map_layers == MAP_LAYERS["INTERSECTION"]):
                xy = to_local(scene.map_polygons.exterior(int(p)), scene.ego_state[:3])
                if np.any((xy[:, 0] > 0) & (xy[:, 0] < ahead) & (np.abs(xy[:, 1]) < 20.0)):
                    out.append(t)
                    break
        return out

    def with_bev(self, dataset: FeatureDataset, model_config: Any, *, required: bool = True) -> WithBev:
        """`dataset` with the BEV rasters of its scenes (`mojito.data.bev`); a scene without a scoring scene gets
        an all-IGNORE raster. ValueError when the split has no scoring scenes at all and they are `required`."""
        from mojito.data.bev import BEV_CHANNELS, BevConfig, bev_targets

        if model_config.bev_channels != len(BEV_CHANNELS):
            raise ValueError(f"bev_channels is {model_config.bev_channels}, the rasters have {len(BEV_CHANNELS)}")
        if required and not any(self.has_scoring_scene(t) for t in dataset.tokens):
            raise ValueError(f"bev_weight > 0 needs scoring scenes for split {self.split!r}: none in "
                             f"{self.scoring_source} (pass a NAVSIM metric cache)")
        rasters = bev_targets(dataset.tokens, lambda t: self.scoring_scene(t) if self.has_scoring_scene(t) else None,
                              BevConfig(grid=model_config.bev_grid))
        return WithBev(dataset, rasters)

    # --- cameras ----------------------------------------------------------------------------------------------

    def camera_info(self, token: str) -> dict[str, Any]:
        """Camera calibration of a scene's current frame: {"cameras": {cam_l0: {...}, ...}, "lidar2ego": (4, 4),
        "camera_size": (H, W) of its recorded images}."""
        recorded = self.loader[token]
        frame = recorded.current
        cams = {name.lower(): cam for name, cam in frame["cams"].items()}
        return {"cameras": cams, "lidar2ego": np.asarray(frame.get("lidar2ego", np.eye(4))),
                "camera_size": recorded.camera("CAM_F0").shape[:2]}


def training_datasets(root: str | Path, train_split: str, val_split: str, model_config: Any,
                      metric_cache: str | Path | None = None, *, status_only: bool = False,
                      scene_filter: SceneFilter | None = None):
    """(train dataset, val dataset or None) over the feature cache of `root`; `scene_filter` picks the training
    scenes (e.g. NAVSIM's navtrain), the validation split keeps all of its own.

    A model with an auxiliary BEV loss (`bev_weight` > 0) also gets each scene's BEV raster; `status_only` keeps
    just `status` and `target` in memory (what the ego-status MLP reads)."""
    train = Split(root, train_split, metric_cache=metric_cache, scene_filter=scene_filter)
    train_set = train.features(model_config)
    val = val_set = None
    if val_split and (Path(root) / "navsim_logs" / val_split).is_dir():
        val = Split(root, val_split, metric_cache=metric_cache)
        val_set = val.features(model_config)
    if getattr(model_config, "bev_weight", 0) > 0:
        train_set = train.with_bev(train_set, model_config)
        if val is not None:
            val_set = val.with_bev(val_set, model_config, required=False)
    if status_only:
        train_set = StatusOnly(train_set)
        val_set = StatusOnly(val_set) if val_set is not None else None
    return train_set, val_set
