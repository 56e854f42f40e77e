"""`mojito plan`: plan one scene under free-language instructions ("turn left at the next junction"), print
the plans with their PDM scores and draw them."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mojito.agents import load_checkpoint_model
from mojito.data.split import Split
from mojito.eval.instructions import plan_commands
from mojito.instruct import instruct
from mojito.report.qualitative import plot_instructions
from mojito.scoring import pdm_score


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="a `mojito train` checkpoint (e.g. runs/demo/mojito/checkpoint.pt)")
    parser.add_argument("--data", required=True, help="data root with navsim_logs/ and sensor_blobs/ (e.g. runs/demo/world)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--scene", default=None, help="scene token (default: the split's first junction scene)")
    parser.add_argument("--instruction", action="append", required=True,
                        help="free-language instruction (repeat to compare several in one figure)")
    parser.add_argument("--method", default="auto", choices=["auto", "embedding", "keyword"])
    parser.add_argument("--samples", type=int, default=1, help="trajectories sampled per instruction")
    parser.add_argument("--steps", type=int, default=2, help="DPM-Solver++ steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="plan.png", help="BEV figure of the plans ('' for none)")


def run(args: argparse.Namespace) -> int:
    model = load_checkpoint_model(args.checkpoint)
    split = Split(args.data, args.split)
    token = args.scene or (split.junction_tokens() or split.tokens)[0]
    item = split.features(model.config, [token], progress=False)[0]
    parsed = [instruct(text, method=args.method) for text in args.instruction]
    plans = plan_commands(model, item, np.stack([p.vector for p in parsed]), num_samples=args.samples,
                          steps=args.steps, seed=args.seed)
    scene = None
    try:
        scene = split.scoring_scene(token)
    except ValueError:
        pass
    print(f"scene {token} ({args.split}), recorded command {item['status'][:4].tolist()}")
    for p, traj in zip(parsed, plans):
        print(f'\n"{p.text}" -> {p.command.name} {list(p.command.vector)} ({p.method}, similarity {p.similarity:.2f}'
              + (f", ruled out {', '.join(p.ruled_out)})" if p.ruled_out else ")"))
        print("  t[s]    x[m]    y[m]  heading[rad]   (sample 1 of %d)" % args.samples)
        for k, (x, y, h) in enumerate(traj[0]):
            print(f"  {0.5 * (k + 1):4.1f} {x:7.2f} {y:7.2f} {h:9.3f}")
        if scene is not None:
            scores = [pdm_score(scene, s, version="v1")["score"] for s in traj]
            print(f"  PDMS of the samples: {', '.join(f'{100 * s:.1f}' for s in scores)}")
    if args.out and scene is not None:
        path = plot_instructions(scene, {f'"{p.text}" ({p.command.name})': t for p, t in zip(parsed, plans)},
                                 Path(args.out), title=f"scene {token}")
        print(f"\nfigure: {path}")
    return 0
