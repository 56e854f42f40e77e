"""`mojito study ablation|scaling`: the paper's ablation (Table 5) and scaling (Table 6) studies, trained and
scored (`mojito.experiments.studies`)."""

from __future__ import annotations

import argparse
import logging

from mojito.cli.args import add_config_arguments, config_from_args
from mojito.experiments.studies import STUDIES, StudyConfig, run_study


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", choices=STUDIES, help="ablation (Table 5) or scaling (Table 6)")
    add_config_arguments(parser, StudyConfig, skip=("study",))


def study_config(args: argparse.Namespace) -> StudyConfig:
    return config_from_args(StudyConfig, args, study=args.study)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    run_study(study_config(args))
    return 0
