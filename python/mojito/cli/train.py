"""`mojito train`: train MOJITO (or the ego-status MLP baseline) on a data root's feature cache, one process or
`torchrun` DDP. One flag per `TrainConfig` field, a YAML file of them (`--config`), `--set key=value` model
overrides."""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

import torch.distributed as dist

from mojito.agents import build_config
from mojito.cli.args import add_config_arguments, config_from_args, load_yaml_config
from mojito.data.dataset import collate
from mojito.data.openscene import scene_filter
from mojito.data.split import Split, training_datasets
from mojito.eval.evaluate import held_out_evaluator
from mojito.training import TrainConfig, train


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="YAML file with TrainConfig fields (flags given here override it)")
    add_config_arguments(parser, TrainConfig)


def train_config(args: argparse.Namespace) -> TrainConfig:
    """Defaults, then the YAML file (`--config`), then the flags given."""
    return config_from_args(TrainConfig, args, load_yaml_config(args.config, TrainConfig, "train"))


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = train_config(args)
    if not cfg.data:
        raise ValueError("--data is required: a feature cache or data root (see `mojito data`)")

    model_cfg = build_config(cfg.agent, cfg.preset, cfg.model)
    train_set, val_set = training_datasets(cfg.data, cfg.train_split, cfg.val_split, model_cfg,
                                           cfg.metric_cache or None, status_only=cfg.agent == "ego_mlp",
                                           scene_filter=scene_filter(cfg.scene_filter, max_scenes=cfg.max_scenes))
    val_split = None
    if cfg.val_split and (Path(cfg.data) / "navsim_logs" / cfg.val_split).is_dir():
        val_split = Split(cfg.data, cfg.val_split)
    evaluator = held_out_evaluator(val_split, model_cfg)
    result = train(cfg, train_set, val_set, evaluator=evaluator, collate_fn=collate)
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"checkpoint: {result.checkpoint}")
    if dist.is_initialized():
        dist.destroy_process_group()
    return 0
