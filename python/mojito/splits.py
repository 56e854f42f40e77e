"""The splits of a data root as training and evaluation use them: feature datasets, and scenes to score.

A data root is a synthetic world (`mojito data synth`: `navsim_logs/`, `sensor_blobs/`, `scoring_scenes/`) or
a NAVSIM/OpenScene root (`navsim_logs/`, `sensor_blobs/`) whose scoring scenes come from a NAVSIM metric-cache
folder. Features are computed once into `<root>/feature_cache/` (verified, rebuilt when stale) with the
settings that the model config implies (image size, pillars, camera-only or not).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from mojito.evaluate import EvalScene, evaluate

FEATURE_CACHE = "feature_cache"
SCORING_SCENES = "scoring_scenes"
SPLIT_SEED_OFFSET = {"train": 0, "val": 1_000, "test": 2_000}  # disjoint worlds per split


def synthesize(root: str | Path, *, train_logs: int, val_logs: int, test_logs: int, seed: int = 0,
               width: int = 1920, height: int = 1080, world: Any = None, progress: bool = True) -> Path:
    """Write a synthetic world with train / val / test splits of independent logs; returns the root.
    `world` is a `mojito.data.WorldConfig` (default: the data module's)."""
    from mojito.data import SynthConfig, WorldConfig
    from mojito.data import synthesize as write_split

    root = Path(root)
    for split, logs in (("train", train_logs), ("val", val_logs), ("test", test_logs)):
        if logs > 0:
            write_split(root, SynthConfig(logs=logs, seed=seed + SPLIT_SEED_OFFSET[split], split=split,
                                          width=width, height=height, world=world or WorldConfig()),
                        progress=progress)
    return root


def feature_config(model_config: Any) -> Any:
    """The feature settings a model config needs (EgoMLPConfig: the tiny features; only status is read)."""
    from mojito.data import FeatureConfig

    if not hasattr(model_config, "image_size"):
        return FeatureConfig.preset("tiny")
    return replace(FeatureConfig(), image_size=tuple(model_config.image_size), lidar=model_config.use_lidar,
                   num_pillars=model_config.num_pillars, points_per_pillar=model_config.points_per_pillar)


def _loader(root: str | Path, split: str):
    from mojito.data import SceneFilter, SceneLoader

    return SceneLoader(root, split, SceneFilter(frame_interval=1))


def _cached_dataset(root: str | Path, split: str, cfg: Any, progress: bool = True):
    from mojito.data import FeatureCache, FeatureDataset

    loader = _loader(root, split)
    cache = FeatureCache(Path(root) / FEATURE_CACHE, cfg)
    cache.build(loader, progress=progress)
    return FeatureDataset(cache, loader.tokens), loader


def feature_datasets(root: str | Path, train_split: str, val_split: str, model_config: Any,
                     metric_cache: str | Path | None = None):
    """(train dataset, val dataset or None, collate) over the feature cache of `root`. A model with an
    auxiliary BEV loss (`bev_weight` > 0) also gets each scene's BEV raster, drawn from its scoring scene
    (`scoring_scenes/<split>/`, or the NAVSIM `metric_cache` folder for a NAVSIM root)."""
    from mojito.data import collate

    cfg = feature_config(model_config)
    train_set, _ = _cached_dataset(root, train_split, cfg)
    val_set = None
    if val_split and (Path(root) / "navsim_logs" / val_split).is_dir():
        val_set, _ = _cached_dataset(root, val_split, cfg)
    if getattr(model_config, "bev_weight", 0) > 0:
        train_set = with_bev(train_set, root, train_split, model_config, metric_cache)
        if val_set is not None:
            val_set = with_bev(val_set, root, val_split, model_config, metric_cache, required=False)
    return train_set, val_set, collate


def with_bev(dataset: Any, root: str | Path, split: str, model_config: Any,
             metric_cache: str | Path | None = None, required: bool = True) -> Any:
    """`dataset` with the BEV rasters of its scenes (`mojito.data.WithBev`); a scene without a scoring scene
    gets an all-IGNORE raster. Raises ValueError when the split has no scoring scenes at all (`required`)."""
    from mojito.data import BEV_CHANNELS, BevConfig, WithBev, bev_targets

    if model_config.bev_channels != len(BEV_CHANNELS):
        raise ValueError(f"bev_channels is {model_config.bev_channels}, the rasters have {len(BEV_CHANNELS)}")
    files, read = scoring_scenes(root, split, metric_cache)
    if required and not any(t in files for t in dataset.tokens):
        raise ValueError(f"bev_weight > 0 needs scoring scenes for split {split!r}: none in "
                         f"{metric_cache or Path(root) / SCORING_SCENES / split} (pass a NAVSIM metric cache)")
    bev_cfg = BevConfig(grid=model_config.bev_grid)
    return WithBev(dataset, bev_targets(dataset.tokens, lambda t: read(t) if t in files else None, bev_cfg))


def scoring_scenes(root: str | Path, split: str, metric_cache: str | Path | None = None):
    """(token -> file, read(token) -> ScoringScene) of a split's scoring scenes: `<root>/scoring_scenes/<split>/`
    (synthetic worlds) or, with `metric_cache`, a NAVSIM metric-cache folder. Empty when there are none."""
    from mojito.scoring import iter_metric_cache_folder, load_metric_cache, load_scene

    if metric_cache is not None:
        files = dict(iter_metric_cache_folder(metric_cache))
        return files, lambda t: load_metric_cache(files[t])
    folder = Path(root) / SCORING_SCENES / split
    files = {p.stem: p for p in folder.glob("*.npz")} if folder.is_dir() else {}
    return files, lambda t: load_scene(files[t])


class StatusOnly(Dataset):
    """A view of a feature dataset with only `status` and `target` (what the ego-status MLP reads), kept in
    memory after the first read: the MLP would otherwise decode a whole cache entry (image, LiDAR) per sample."""

    def __init__(self, base: Dataset):
        self.base = base
        self._items: dict[int, dict[str, Any]] = {}

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if i not in self._items:
            item = self.base[i]
            self._items[i] = {"token": item["token"], "status": item["status"], "target": item["target"]}
        return self._items[i]


def status_only(dataset: Dataset | None) -> Dataset | None:
    return None if dataset is None else StatusOnly(dataset)


def eval_scenes(root: str | Path, split: str, model_config: Any = None, *, metric_cache: str | Path | None = None,
                limit: int = 0, progress: bool = True) -> list[EvalScene]:
    """Every scene of `split` with its features and its scoring scene.

    Scoring scenes come from `<root>/scoring_scenes/<split>/` (synthetic worlds) or, with `metric_cache`, from a
    NAVSIM metric-cache folder (scenes without a cache entry are skipped, as NAVSIM skips them)."""
    cfg = feature_config(model_config) if model_config is not None else _default_feature_config()
    files, read = scoring_scenes(root, split, metric_cache)
    loader = _loader(root, split)
    tokens = [t for t in loader.tokens if t in files]
    if not tokens:
        where = metric_cache if metric_cache is not None else Path(root) / SCORING_SCENES / split
        raise ValueError(f"no scene of split {split!r} has a scoring scene in {where}"
                         + ("" if metric_cache is not None else "; pass --metric-cache for a NAVSIM root"))
    if limit:
        tokens = tokens[:limit]
    from mojito.data import FeatureCache, FeatureDataset

    cache = FeatureCache(Path(root) / FEATURE_CACHE, cfg)
    cache.build([loader[t] for t in tokens], progress=progress)
    dataset = FeatureDataset(cache, tokens)
    return [EvalScene(token=t, features=_features(dataset[i]), scene=read(t)) for i, t in enumerate(tokens)]


def _default_feature_config() -> Any:
    from mojito.data import FeatureConfig

    return FeatureConfig.preset("tiny")


def _features(item: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in item.items() if k != "token"}


def ground_truth(scene: EvalScene) -> np.ndarray:
    """The logged future (8, 3) of an evaluation scene (its `target` feature)."""
    return scene.features["target"].double().numpy()


def camera_info(root: str | Path, scene: EvalScene, split: str = "test") -> dict[str, Any]:
    """Camera calibration of a scene's current frame: {"cameras": {cam_l0: {...}, ...}, "lidar2ego": (4, 4),
    "camera_size": (H, W) of its recorded images}."""
    recorded = _loader(root, split)[scene.token]
    frame = recorded.current
    cams = {name.lower(): cam for name, cam in frame["cams"].items()}
    return {"cameras": cams, "lidar2ego": np.asarray(frame.get("lidar2ego", np.eye(4))),
            "camera_size": recorded.camera("CAM_F0").shape[:2]}


def evaluator_for_split(root: str | Path, split: str, model_config: Any = None, limit: int = 48, seed: int = 0):
    """A training-time evaluator: held-out PDMS / EPDMS of the model on the first `limit` scenes of `split`
    (None when the split does not exist)."""
    if not (Path(root) / SCORING_SCENES / split).is_dir():
        return None
    scenes = eval_scenes(root, split, model_config, limit=limit, progress=False)

    def evaluator(model: torch.nn.Module) -> dict[str, float]:
        device = next(model.parameters()).device
        result = evaluate(model, scenes, "model", seed=seed, device=device)
        return {"pdms": result.pdms, "epdms": result.epdms, "scenes": len(scenes)}

    return evaluator


def agent_features(images: dict[str, np.ndarray], points: np.ndarray, status: np.ndarray,
                   model_config: Any) -> dict[str, torch.Tensor]:
    """A model input from raw sensors (NAVSIM's AgentInput): the cam_l0 | cam_f0 | cam_r0 strip, LiDAR pillars
    of the (M, 3) cloud, the 8-d status; the same computation as the feature cache (no batch dim)."""
    from mojito.data.features import camera_feature, crop_cloud, lidar_tokens

    cfg = feature_config(model_config)
    image = camera_feature(images["cam_l0"], images["cam_f0"], images["cam_r0"], cfg.image_size)
    out = {"image": torch.from_numpy(image.astype(np.float32) / 255.0),
           "status": torch.as_tensor(np.asarray(status, dtype=np.float32).reshape(8))}
    if cfg.lidar:
        tokens = lidar_tokens(crop_cloud(np.asarray(points, dtype=np.float32), cfg), cfg, cfg.seed)
        out.update({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in tokens.items()})
    return out
