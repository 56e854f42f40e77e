"""`mojito score`: PDM scores of submitted trajectories over a NAVSIM metric-cache folder (or scene files).

Inputs:
- scenes: a NAVSIM metric-cache folder (`<log>/unknown/<token>/metric_cache.pkl`, optional `metadata/*.csv`),
  a folder of our scene files (`*.npz` from `save_scene`), or single files of either kind;
- trajectories: `.npz` with one (T, 3) array per token (key = token), or NAVSIM's submission pickle.

Output: a per-scene CSV with every sub-metric (failed scenes as rows with `valid` = False and the reason) and
the aggregate table (mean over valid scenes). v1 numbers are NAVSIM v1.1's (tag v1.1, 0811876); v2 numbers are
NAVSIM main's with the human-filter fix (359c7f7; tag v2.2 points at it since its re-tag), one-stage.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mojito.scoring.folder import aggregate, score_folder, write_csv
from mojito.scoring.submission import load_trajectories


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenes", type=Path, help="metric-cache folder, scene-file folder, or one cache / scene file")
    p.add_argument("trajectories", type=Path, help="trajectories: .npz (token -> (T, 3)) or a NAVSIM submission .pkl")
    p.add_argument("--version", choices=("v1", "v2"), default=None,
                   help="scoring version (default: from each cache): v1 = NAVSIM v1.1 (0811876), v2 = NAVSIM main "
                        "with the human-filter fix (359c7f7), one-stage")
    p.add_argument("--out", type=Path, default=Path("pdm_scores.csv"), help="per-scene CSV to write")
    p.add_argument("--interval", type=float, default=0.5,
                   help="seconds between trajectory poses (default 0.5; a submission's own sampling wins)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="processes scoring scenes at once (default: every core; the results do not depend on it)")
    p.add_argument("--first-stage-only", action="store_true",
                   help="for a two-stage (navhard) cache: score only its ORIGINAL scenes, leaving out the synthetic "
                        "second stage (reactive traffic and the two-stage aggregation are not implemented)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.out.is_dir():
        raise ValueError(f"--out {args.out} is a folder; give the path of the CSV file to write")
    try:
        intervals: dict[str, float] = {}
        trajectories = load_trajectories(args.trajectories, intervals)
        rows = score_folder(args.scenes, trajectories, version=args.version, interval=args.interval,
                            progress=not args.no_progress, intervals=intervals, jobs=args.jobs,
                            first_stage_only=args.first_stage_only)
    except ValueError as err:
        print(f"mojito score: {err}", file=sys.stderr)
        return 2
    cols = write_csv(rows, args.out)
    agg = aggregate(rows, cols)
    valid = sum(r.valid for r in rows)
    stage = " (first stage only: the ORIGINAL scenes of a two-stage cache)" if args.first_stage_only else ""
    print(f"scored {valid} of {len(rows)} scenes{stage} -> {args.out}")
    for r in rows:
        if not r.valid:
            print(f"  FAILED {r.token}: {r.reason}", file=sys.stderr)
    width = max(len(c) for c in cols)
    for c in cols:
        print(f"  {c:<{width}}  {agg[c]:.4f}")
    return 0 if valid == len(rows) else 1
