"""The `mojito` command line: one sub-command per job, one module per command in `mojito.cli`.

Command modules are imported only when their command runs, so `mojito --help` stays fast (torch alone takes
about a second to import). Each exposes `add_arguments(parser)` and `run(args) -> int`. Figures are drawn
headless (matplotlib's Agg backend), chosen here, once, before any command runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("mojito.cli.demo", "the main job: synthesise a world, train MOJITO-tiny, evaluate, write a report"),
    "score": ("mojito.cli.score", "NAVSIM PDM scores (v1 PDMS / v2 EPDMS) of trajectories over a metric-cache folder"),
    "tokenize": ("mojito.cli.tokenize", "tokenise a generated driving-like LiDAR scan and any cloud files; timings"),
    "data": ("mojito.cli.data", "synthetic NAVSIM-layout worlds (synth), feature caches (cache), scene pictures (show)"),
    "plan": ("mojito.cli.plan", "plan a scene under a language instruction (e.g. \"turn left at the next junction\")"),
    "viz": ("mojito.cli.viz", "figures: attention over the camera strip, trajectory samples, the instruction fan"),
    "study": ("mojito.cli.study", "the paper's ablation (Table 5) and scaling (Table 6) studies, trained and scored"),
    "pretrain": ("mojito.cli.pretrain", "pretrain MOJITO-tiny's camera and LiDAR encoders on synthetic logs (the demo's start)"),
    "train": ("mojito.cli.train", "train MOJITO or the ego-status MLP baseline (one process or torchrun DDP)"),
    "eval": ("mojito.cli.eval", "plan a split with a checkpoint or a baseline, score PDMS/EPDMS, write tables"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser_for(argv)
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    return int(importlib.import_module(args._module).run(args) or 0)


def build_parser_for(argv: list[str]) -> argparse.ArgumentParser:
    """The parser, with full arguments for the command named in argv (others only listed)."""
    parser = argparse.ArgumentParser(prog="mojito", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if argv and argv[0] == name:
            importlib.import_module(module).add_arguments(p)
    return parser


def console_main() -> int:
    """The `mojito` executable: `main`, with a user's mistake (bad input, a missing file, a run that would be
    overwritten) reported as one line on stderr and exit status 2 instead of a traceback."""
    try:
        return main()
    except (ValueError, TypeError, OSError) as e:  # OSError: a missing file, a folder where a file goes, ...
        command = sys.argv[1] if len(sys.argv) > 1 else ""
        print(f"mojito {command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(console_main())
