"""`mojito data synth` (write a synthetic world), `mojito data cache` (build a feature cache), `mojito data show`
(draw one scene)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="data_command", required=True, metavar="ACTION")
    p = sub.add_parser("synth", help="write a procedural world in the OpenScene layout, with scoring scenes")
    p.add_argument("--out", required=True, help="output folder (navsim_logs/, sensor_blobs/, scoring_scenes/)")
    p.add_argument("--logs", type=int, default=8, help="number of logs (11 scenes each with the default length)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", default="synthetic")
    p.add_argument("--frames", type=int, default=24, help="2 Hz frames per log")
    p.add_argument("--world-version", default="v2", choices=("v2", "v1"),
                   help="v2: as hard to predict from the ego status as real roads; v1: the earlier world")
    p.add_argument("--width", type=int, default=1920)
    p.add_argument("--height", type=int, default=1080)
    p.add_argument("--workers", type=int, default=0, help="worker processes (0: one per CPU)")
    p.add_argument("--no-lidar", action="store_true")
    p.add_argument("--sensor-frames", default="scenes", choices=["scenes", "current", "all"],
                   help="frames that get camera and LiDAR files: every history frame of a scene (default), only "
                        "the scenes' current frames, or all; the others list their sensors with no file")  # fmt: skip
    c = sub.add_parser("cache", help="compute the features of every scene of a split into a feature cache")
    c.add_argument("--data", required=True, help="dataset root (navsim_logs/, sensor_blobs/)")
    c.add_argument("--split", default="synthetic")
    c.add_argument("--out", required=True, help="cache root")
    c.add_argument("--preset", default="paper", choices=["paper", "tiny"])
    c.add_argument("--frame-interval", type=int, default=None,
                   help="stride between scene windows (default: the scene filter's, else 1)")
    c.add_argument("--scene-filter", type=Path, default=None,
                   help="a NAVSIM split file (train_test_split/*.yaml or scene_filter/*.yaml) that picks the scenes")
    c.add_argument("--max-scenes", type=int, default=None, help="at most this many scenes (after the filter)")
    c.add_argument("--shard", type=shard_arg, default=None, metavar="K/N",
                   help="build shard K of N (K = 0 .. N-1, e.g. $SLURM_ARRAY_TASK_ID/N): the shards' outputs "
                        "form one cache in --out")
    c.add_argument("--keep-points", action="store_true", help="also cache the cloud (per-epoch pillar resampling)")
    c.add_argument("--workers", type=int, default=0)
    v = sub.add_parser("show", help="draw one scene (cameras, map and objects, LiDAR) to a PNG")
    v.add_argument("--data", required=True, help="dataset root")
    v.add_argument("--split", default="synthetic")
    v.add_argument("--token", default=None, help="scene token (default: the first scene)")
    v.add_argument("--out", required=True, help="PNG path")


def run(args: argparse.Namespace) -> int:
    if args.data_command == "synth":
        from mojito.synth import SynthConfig, WorldConfig, synthesize

        cfg = SynthConfig(
            logs=args.logs,
            seed=args.seed,
            split=args.split,
            width=args.width,
            height=args.height,
            lidar=not args.no_lidar,
            sensor_frames=args.sensor_frames,
            workers=args.workers,
            world=WorldConfig.version(args.world_version, num_frames=args.frames),
        )
        summary = synthesize(args.out, cfg)
        print(f"wrote {len(summary['logs'])} logs, {summary['scenes']} scenes to {args.out}")
        return 0
    from mojito.data.openscene import SceneFilter, SceneLoader, scene_filter

    if args.data_command == "show":
        from mojito.report.scene import plot_scene

        loader = SceneLoader(args.data, args.split, SceneFilter(frame_interval=1))
        token = args.token or loader.tokens[0]
        scoring_path = Path(args.data) / "scoring_scenes" / args.split / f"{token}.npz"
        scoring = None
        if scoring_path.is_file():
            from mojito.scoring import load_scene

            scoring = load_scene(scoring_path)
        plot_scene(loader[token], args.out, scoring)
        print(f"wrote {args.out}")
        return 0
    from mojito.data.cache import FeatureCache
    from mojito.data.features import FeatureConfig

    cfg = replace(FeatureConfig.preset(args.preset), keep_points=args.keep_points)
    loader = SceneLoader(args.data, args.split, scene_filter(args.scene_filter, max_scenes=args.max_scenes,
                                                             frame_interval=args.frame_interval))
    cache = FeatureCache(args.out, cfg)
    counts = cache.build(loader, workers=args.workers, shard=args.shard)
    part = f" (shard {args.shard[0]} of {args.shard[1]})" if args.shard else ""
    print(f"cache {cfg.key()}{part}: {counts['built']} built, {counts['reused']} reused, {counts['skipped']} skipped "
          f"of {len(loader)} scenes")
    if counts["skipped"]:
        print(f"skipped scenes and why: {cache.skipped_path(args.shard)}")
    return 0


def shard_arg(text: str) -> tuple[int, int]:
    """`K/N` -> (K, N) with 0 <= K < N."""
    k, sep, n = text.partition("/")
    try:
        shard = int(k), int(n)
    except ValueError:
        shard = (-1, 0)
    if not sep or not 0 <= shard[0] < shard[1]:
        raise argparse.ArgumentTypeError(f"expected K/N with 0 <= K < N, got {text!r}")
    return shard

