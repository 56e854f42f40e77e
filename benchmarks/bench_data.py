"""Data pipeline figures: synthesising a world, building a feature cache, reading batches from it, and the
PDM scores of the expert and of constant velocity on the world's scoring scenes.

    python benchmarks/bench_data.py --logs 10 --workers 2 --synth-only  # 110 scenes at 1920x1080
    python benchmarks/bench_data.py --profile                           # where one log's CPU time goes
    python benchmarks/bench_data.py --logs 10 --width 384 --height 216 --preset tiny
    python benchmarks/bench_data.py --score-only --logs 60 --seed 0     # scores only (no sensors rendered)
"""

from __future__ import annotations

import argparse
import os
import pickle
import resource
import tempfile
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mojito.data import FeatureCache, FeatureConfig, FeatureDataset, SceneFilter, SceneLoader, collate
from mojito.synth import SynthConfig, synthesize
from mojito.synth.writer import log_frames, scoring_scenes
from mojito.synth.world import make_world


def cpu_seconds() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def scores(logs: int, seed: int) -> None:
    """Mean PDMS (v1) and EPDMS-without-EC (v2 `score`) of the expert and of constant velocity."""
    from mojito.scoring import pdm_score

    cfg = SynthConfig(seed=seed)
    out: dict[str, list[float]] = {}
    for i in range(logs):
        world = make_world(seed, i, cfg.world)
        for scene in scoring_scenes(world, log_frames(world, cfg), cfg):
            v = scene.ego_state[3]
            const = np.stack([np.arange(1, 9) * 0.5 * v, np.zeros(8), np.zeros(8)], axis=1)
            for name, traj in (("expert", scene.human_trajectory), ("constant velocity", const)):
                for version in ("v1", "v2"):
                    out.setdefault(f"{name} {version}", []).append(pdm_score(scene, traj, version=version)["score"])
    for key, vals in out.items():
        print(f"{key}: mean score {np.mean(vals):.3f} over {len(vals)} scenes ({logs} logs, seed {seed})")


def load() -> str:
    return "load " + " / ".join(f"{x:.1f}" for x in os.getloadavg())


def profile(cfg: SynthConfig, index: int = 0) -> None:
    """Process CPU seconds of each stage of writing one log (what `synth._write_log` does, stage by stage)."""
    from PIL import Image

    from mojito.synth import writer as synth
    from mojito.synth.camera import render_camera
    from mojito.synth.lidar_scan import cast_lidar
    from mojito.synth.render import CAMERA_MOUNTS, paint_ground, scene_boxes
    from mojito.synth.world import FRAME_STEPS
    from mojito.lidar import write_pcd
    from mojito.scoring.scene import save_scene

    stages: dict[str, float] = defaultdict(float)
    clock = [time.process_time()]

    def lap(stage: str) -> None:
        now = time.process_time()
        stages[stage] += now - clock[0]
        clock[0] = now

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        world = make_world(cfg.seed, index, cfg.world)
        lap("world simulation")
        frames = log_frames(world, cfg)
        lap("frame dicts")
        texture = paint_ground(world, res=cfg.ground_res, seed=cfg.seed * 1000 + index)
        lap("ground painting")
        recorded = synth.recorded_frames(cfg)
        poses = world.ego_pose()
        for f in recorded:
            step = f * FRAME_STEPS
            boxes = scene_boxes(world, step)
            lap("scene boxes")
            for cam in cfg.cameras:
                img = render_camera(texture, boxes, poses[step], CAMERA_MOUNTS[cam], cfg.width, cfg.height)
                lap("camera ray casting")
                Image.fromarray(img).save(out / f"{cam}-{f}.jpg", quality=cfg.jpeg_quality)
                lap("JPEG encoding")
            cloud = cast_lidar(texture, boxes, poses[step], np.random.default_rng(f))
            lap("LiDAR casting")
            write_pcd(out / f"{f}.pcd", cloud, synth.MERGED_FIELDS, types=synth.MERGED_TYPES)
            lap("PCD writing")
        (out / "log.pkl").write_bytes(pickle.dumps(frames, protocol=4))
        lap("log pickle")
        for scene in scoring_scenes(world, frames, cfg):
            save_scene(scene, out / f"{scene.token}.npz")
        lap("scoring scenes")
    total = sum(stages.values())
    print(f"profile: 1 log, {len(recorded)} of {len(frames)} frames rendered at {cfg.width}x{cfg.height}, "
          f"{total:.2f} CPU-s ({load()})")  # fmt: skip
    for stage, sec in stages.items():
        print(f"  {stage:20s} {sec:7.2f} s {100 * sec / total:5.1f} %")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--logs", type=int, default=10)
    p.add_argument("--width", type=int, default=SynthConfig.width)
    p.add_argument("--height", type=int, default=SynthConfig.height)
    p.add_argument("--sensor-frames", default=None, help="SynthConfig.sensor_frames (default: its default)")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--score-only", action="store_true")
    p.add_argument("--synth-only", action="store_true", help="time the synthesis only (no cache, no dataset)")
    p.add_argument("--profile", action="store_true", help="the CPU split of one log's synthesis, then stop")
    args = p.parse_args()
    if args.score_only:
        scores(args.logs, args.seed)
        return
    cfg = SynthConfig(logs=args.logs, seed=args.seed, width=args.width, height=args.height, workers=args.workers)
    if args.sensor_frames is not None:
        cfg = replace(cfg, sensor_frames=args.sensor_frames)
    if args.profile:
        profile(cfg)
        return
    with tempfile.TemporaryDirectory() as tmp:
        before = load()
        t, c = time.perf_counter(), cpu_seconds()
        summary = synthesize(f"{tmp}/world", cfg, progress=False)
        wall, cpu = time.perf_counter() - t, cpu_seconds() - c
        n = summary["scenes"]
        mode = getattr(cfg, "sensor_frames", "all")
        print(f"synth: {args.logs} logs, {n} scenes at {args.width}x{args.height}, sensor frames {mode}, "
              f"{cfg.workers or min(args.logs, os.cpu_count() or 1)} workers: {wall:.1f} s wall, {cpu:.1f} s CPU ({cpu / n:.2f} CPU-s per "
              f"scene); {before} before, {load()} after")  # fmt: skip
        if args.synth_only:
            return
        loader = SceneLoader(f"{tmp}/world", "synthetic", SceneFilter(frame_interval=1))
        cache = FeatureCache(f"{tmp}/cache", replace(FeatureConfig.preset(args.preset)))
        t, c = time.perf_counter(), cpu_seconds()
        cache.build(loader, workers=args.workers, progress=False)
        wall, cpu = time.perf_counter() - t, cpu_seconds() - c
        per = 1e3 * wall / len(loader)
        print(f"cache ({args.preset}): {len(loader)} scenes: {wall:.1f} s wall, {cpu:.1f} s CPU, {per:.1f} ms/scene")
        ds = FeatureDataset(cache, loader.tokens)
        dl = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=True, collate_fn=collate)
        t = time.perf_counter()
        items = sum(len(b["token"]) for b in dl)
        wall = time.perf_counter() - t
        print(f"dataset: {items} items in {wall:.2f} s ({items / wall:.0f} items/s, one process)")


if __name__ == "__main__":
    main()
