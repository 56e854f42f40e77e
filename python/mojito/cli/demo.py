"""`mojito demo`, the README's main job (`mojito.experiments.demo`): one flag per `DemoConfig` field."""

from __future__ import annotations

import argparse
import logging

from mojito.cli.args import add_config_arguments, config_from_args
from mojito.experiments.demo import DemoConfig, run_demo


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser, DemoConfig)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    run_demo(config_from_args(DemoConfig, args))
    return 0
