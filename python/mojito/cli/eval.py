"""`mojito eval`: plan every scene of a split with an agent, score the plans with the PDM scorer, tabulate.

An agent is a trained checkpoint (MOJITO or the ego-status MLP) or the constant-velocity baseline. Output: one
CSV row per scene and the paper-style tables (NAVSIM v1.1 PDMS and v2 EPDMS).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from mojito.agents import DISPLAY_NAMES, ConstantVelocityAgent, Planner, agent_kind, load_checkpoint_model
from mojito.data.openscene import scene_filter
from mojito.data.split import Split
from mojito.eval.evaluate import evaluate, plan_scenes, score_plans, write_csv
from mojito.eval.scenes import EvalScene, eval_scenes
from mojito.report.tables import agent_table
from mojito.scoring.submission import FORMATS, write_submission


def load_planner(agent: str, checkpoint: str | None, device: str = "cpu") -> tuple[Planner, str]:
    """(planner, display name) for `--agent` / `--checkpoint`."""
    if agent == "constant_velocity":
        return ConstantVelocityAgent(), "Constant velocity"
    if not checkpoint:
        raise ValueError(f"--agent {agent} needs --checkpoint (a `mojito train` checkpoint)")
    model = load_checkpoint_model(checkpoint, map_location=device).to(device)
    return model, DISPLAY_NAMES[agent_kind(model)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="data root: a synthetic world or an OpenScene/NAVSIM root")
    parser.add_argument("--split", default="test", help="split (log folder) to evaluate")
    parser.add_argument("--metric-cache", help="NAVSIM metric-cache folder (real NAVSIM); default: the "
                        "scoring scenes stored with the synthetic world")
    parser.add_argument("--agent", default="checkpoint", choices=["checkpoint", "constant_velocity", "ego_mlp"],
                        help="what plans: a checkpoint (MOJITO or ego MLP) or the constant-velocity baseline")
    parser.add_argument("--checkpoint", help="a `mojito train` checkpoint.pt")
    parser.add_argument("--out", default="runs/eval", help="folder for scenes.csv and table.md")
    parser.add_argument("--num-samples", type=int, default=1, help="diffusion samples per scene (first is scored)")
    parser.add_argument("--steps", type=int, default=2, help="DPM-Solver++ steps")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--limit", type=int, default=0, help="evaluate only the first N scenes (0 = all)")
    parser.add_argument("--scene-filter", type=Path, default=None,
                        help="a NAVSIM split file (train_test_split/*.yaml or scene_filter/*.yaml) picking the scenes")
    parser.add_argument("--max-scenes", type=int, default=None, help="at most this many scenes of the filter")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    sub = parser.add_argument_group("NAVSIM submission (for splits without ground truth: private test, warmup)")
    sub.add_argument("--submission", type=Path, default=None,
                     help="also write NAVSIM's submission pickle of every scene's plan here (never overwritten)")
    sub.add_argument("--submission-format", choices=FORMATS, default="v2",
                     help="v2: first / second stage (NAVSIM v2.1+); v1: one predictions list (v1.1, v2.0)")
    sub.add_argument("--team-name", default="", help="submission metadata")
    sub.add_argument("--authors", action="append", default=None, help="submission metadata (repeatable)")
    sub.add_argument("--email", default="", help="submission metadata")
    sub.add_argument("--institution", default="", help="submission metadata")
    sub.add_argument("--country", default="", help="submission metadata (\"country / region\")")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    planner, name = load_planner(args.agent, args.checkpoint, args.device)
    split = Split(args.data, args.split, metric_cache=args.metric_cache,
                  scene_filter=scene_filter(args.scene_filter, max_scenes=args.max_scenes))
    model_config = getattr(planner, "config", None)
    plan_kwargs = dict(batch_size=args.batch_size, num_samples=args.num_samples, steps=args.steps, seed=args.seed,
                       device=args.device)
    if args.submission is None:
        scenes = eval_scenes(split, model_config, limit=args.limit)
        result = evaluate(planner, scenes, name, **plan_kwargs)
    else:  # every scene of the split is planned once; those with a scoring scene are also scored
        if args.submission.exists():
            raise ValueError(f"{args.submission} exists; choose another path (a submission is never overwritten)")
        tokens = split.tokens[: args.limit] if args.limit else split.tokens
        feats = split.features(model_config, tokens)
        planned = [EvalScene(t, {k: v for k, v in feats[i].items() if k != "token"}, None)
                   for i, t in enumerate(feats.tokens)]
        plans = plan_scenes(planner, planned, **plan_kwargs)
        write_submission(args.submission, plans, team_name=args.team_name, authors=args.authors or [],
                         email=args.email, institution=args.institution, country=args.country,
                         format=args.submission_format)
        print(f"submission: {args.submission} ({len(plans)} scenes, format {args.submission_format})")
        scored = [EvalScene(s.token, s.features, split.scoring_scene(s.token)) for s in planned
                  if split.has_scoring_scene(s.token)]
        if not scored:
            print(f"no scoring scenes in {split.scoring_source}: nothing to score")
            return 0
        result = score_plans(scored, plans, name)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(result, out / "scenes.csv")
    v1, v2 = agent_table([result], "v1"), agent_table([result], "v2")
    (out / "table.md").write_text(f"## NAVSIM v1.1 (PDMS)\n\n{v1}\n\n## NAVSIM v2 (EPDMS)\n\n{v2}\n")
    print(agent_table([result], "v1", markdown=False))
    print()
    print(agent_table([result], "v2", markdown=False))
    print(f"\n{len(result.rows)} scenes; per-scene CSV: {out / 'scenes.csv'}")
    return 0
