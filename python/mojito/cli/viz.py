"""`mojito viz`: figures of a trained checkpoint (attention over the camera strip, trajectory samples, the
instruction fan), and the qualitative section of a demo run's report."""

from __future__ import annotations

import argparse
from pathlib import Path

from mojito.agents import load_checkpoint_model
from mojito.data.dataset import collate
from mojito.data.split import Split
from mojito.report.qualitative import (REPORT_MARKER, attention_maps, capabilities_report, fan_figure, plot_attention,
                                       samples_figure, stitched_camera)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="viz_command", required=True, metavar="FIGURE")
    for name, help_text in (("attention", "action-to-image attention of chosen blocks over the camera strip"),
                            ("samples", "S sampled trajectories per scene, with their diversity"),
                            ("fan", "the continuous-instruction fan: command blended from left to straight")):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--checkpoint", required=True)
        p.add_argument("--data", required=True, help="data root (navsim_logs/, sensor_blobs/, scoring_scenes/)")
        p.add_argument("--split", default="test")
        p.add_argument("--scene", action="append", default=None, help="scene token (repeatable; default: junctions)")
        p.add_argument("--steps", type=int, default=2)
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--out", default=f"{name}.png")
        if name == "attention":
            p.add_argument("--blocks", default="", help="comma-separated 1-based blocks (default: all)")
        if name == "samples":
            p.add_argument("--samples", type=int, default=8)
            p.add_argument("--scenes", type=int, default=6, help="how many scenes when --scene is not given")
        if name == "fan":
            p.add_argument("--levels", type=int, default=7, help="commands from left to straight")
            p.add_argument("--samples", type=int, default=1)
    r = sub.add_parser("report", help="add the qualitative section (figures, command following, study tables) to a "
                       "demo run's report.md", description="rewrites RUN/report.md with the section at its end")
    r.add_argument("--run", default="runs/demo", help="a `mojito demo` run folder (report.md, world/, mojito/)")
    r.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    if args.viz_command == "report":
        run_dir = Path(args.run)
        report = run_dir / "report.md"
        if not report.exists():
            raise ValueError(f"{report} does not exist: run `mojito demo --out {run_dir}` first")
        text = report.read_text()
        text = text[: text.index(REPORT_MARKER)].rstrip() + "\n\n" if REPORT_MARKER in text else text
        report.write_text(text + capabilities_report(run_dir, run_dir / "world", run_dir / "mojito" / "checkpoint.pt",
                                                     seed=args.seed))
        print(f"report: {report}")
        return 0
    model = load_checkpoint_model(args.checkpoint)
    split = Split(args.data, args.split)
    default = split.junction_tokens() or split.tokens
    tokens = args.scene or default[: getattr(args, "scenes", 1)]
    feats = split.features(model.config, tokens, progress=False)
    if args.viz_command == "attention":
        blocks = [int(b) - 1 for b in args.blocks.split(",") if b.strip()] or None
        maps = attention_maps(model, collate([feats[0]]), steps=args.steps, seed=args.seed)[0]
        path = plot_attention(stitched_camera(split, tokens[0]), maps, args.out, blocks=blocks,
                              title=f"scene {tokens[0]}")
    elif args.viz_command == "samples":
        path = samples_figure(model, split, feats, args.out, num_samples=args.samples, steps=args.steps,
                              seed=args.seed)
    else:
        path = fan_figure(model, split, feats[0], args.out, levels=args.levels, num_samples=args.samples,
                          steps=args.steps, seed=args.seed)
    print(f"figure: {path}")
    return 0
