"""`mojito pretrain`: MOJITO-tiny's sensor encoders pretrained on a synthetic world of their own
(`mojito.experiments.pretrain`)."""

from __future__ import annotations

import argparse
import logging

from mojito.cli.args import add_config_arguments, config_from_args
from mojito.experiments.pretrain import PretrainConfig, run_pretrain


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser, PretrainConfig)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    print(run_pretrain(config_from_args(PretrainConfig, args)))
    return 0
