"""How predictable is the synthetic world from the ego status? Its ladder against NAVSIM's navtest ladder.

    python benchmarks/calibrate_world.py --world v2 --seeds 0 1 [--train-logs 48 --test-logs 72] [--threads 1]

Per world seed: synthesise train and test logs (no LiDAR and small cameras: nothing here reads the sensors),
train NAVSIM's ego-status MLP with `mojito.training.train` on the demo's schedule, train the oracle of
`perception_headroom.py` (the same MLP also given the true route, objects and red light), and score them,
constant velocity and the expert (the logged future) with `mojito.eval.evaluate`. Prints the ladder on all
held-out scenes and on the navtest-style ones (constant velocity PDMS < 0.8, the filter NAVSIM built navtest
with), next to NAVSIM's navtest figures, and writes each rung's per-scene scores beside the world. A world as
hard to predict as real roads puts constant velocity near 20, the MLP near 65, a planner that perceives the
scene well far above it, and the expert near the top.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from mojito.agents import ConstantVelocityAgent, load_checkpoint_model
from mojito.data.dataset import collate
from mojito.data.split import Split, training_datasets
from mojito.eval.evaluate import EvalResult, evaluate, hard_subset, score_plans, subset, write_csv
from mojito.eval.scenes import eval_scenes
from mojito.experiments.demo import NAVTEST_PDMS, WORLDS, DemoConfig
from mojito.model import MojitoConfig
from mojito.synth.splits import SPLIT_SEED_OFFSET
from mojito.synth.world import WorldConfig
from mojito.synth.writer import SynthConfig, synthesize
from mojito.training import TrainConfig, train
from perception_headroom import Schedule, train_oracle

ORACLE_FACTS = ("route", "lead", "light")
COLUMNS = ("NC", "v1_no_at_fault_collisions"), ("DAC", "v1_drivable_area_compliance"), \
    ("TTC", "v1_time_to_collision_within_bound"), ("C", "v1_comfort"), ("EP", "v1_ego_progress"), ("PDMS", "v1_score")
# status only: 16 x 64 images, no LiDAR (the features' image is built but never read)
FEATURES = MojitoConfig.preset("tiny", modalities=("camera",), image_size=(16, 64))


def synth_world(root: Path, world: WorldConfig, seed: int, train_logs: int, test_logs: int) -> None:
    """Train and test logs of one world seed (seeded apart as `mojito.synth.splits` seeds its splits)."""
    for split, logs in (("train", train_logs), ("test", test_logs)):
        if not (root / f"synth-{split}.json").exists():
            cfg = SynthConfig(logs=logs, seed=seed + SPLIT_SEED_OFFSET[split], split=split, width=64, height=36,
                              lidar=False, sensor_frames="current", ground_res=0.5, workers=1, world=world)
            synthesize(root, cfg, progress=False)


def train_mlp(root: Path, seed: int) -> torch.nn.Module:
    """NAVSIM's ego-status MLP trained on the world's train split with the demo's schedule."""
    demo = DemoConfig()
    train_set, _ = training_datasets(root, "train", "", FEATURES, status_only=True)
    cfg = TrainConfig(agent="ego_mlp", max_steps=demo.mlp_steps, warmup_steps=max(1, demo.mlp_steps // 20),
                      checkpoint_every=demo.mlp_steps, eval_every=0, out=str(root / "ego_mlp"), preset="tiny",
                      batch_size=demo.batch_size, lr=demo.lr, min_lr=demo.lr / 50, seed=seed, device="cpu",
                      log_every=100)
    return load_checkpoint_model(str(train(cfg, train_set, collate_fn=collate, progress=False).checkpoint))


def ladder(root: Path, seed: int) -> tuple[dict[str, EvalResult], list[int]]:
    """Every rung scored on the held-out scenes, and the indices of the navtest-style ones."""
    train_scenes = eval_scenes(Split(root, "train"), FEATURES, progress=False)
    test = eval_scenes(Split(root, "test"), FEATURES, progress=False)
    results = {"Constant velocity": evaluate(ConstantVelocityAgent(), test, "cv"),
               "Ego-status MLP": evaluate(train_mlp(root, seed), test, "mlp", seed=seed),
               "Oracle (route, objects, light)": train_oracle(train_scenes, test, ORACLE_FACTS, seed, Schedule()),
               "Expert (logged future)": score_plans(test, {s.token: s.ground_truth() for s in test}, "expert")}
    return results, hard_subset(test, results["Constant velocity"])


def print_ladder(name: str, results: dict[str, EvalResult], hard: list[int]) -> None:
    n = len(next(iter(results.values())).rows)
    print(f"\n{name}: {n} held-out scenes, {len(hard)} navtest-style (PDMS in %)\n")
    print("| agent | " + " | ".join(f"{c}, navtest-style" for c, _ in COLUMNS) + " | PDMS, all | navtest |")
    print("|---" * (len(COLUMNS) + 3) + "|")
    for agent, result in results.items():
        h = subset(result, hard)
        cells = " | ".join(f"{100 * h.mean(key):.1f}" for _, key in COLUMNS)
        print(f"| {agent} | {cells} | {100 * result.pdms:.1f} | {NAVTEST_PDMS.get(agent, '')} |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--world", choices=sorted(WORLDS), default="v2")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="world seeds (also the MLPs' seeds)")
    p.add_argument("--train-logs", type=int, default=DemoConfig().train_logs)
    p.add_argument("--test-logs", type=int, default=72, help="72 give a v2 world over 200 navtest-style scenes")
    p.add_argument("--out", default="runs/calibrate",
                   help="worlds are written (and reused) under OUT/<world>-s<seed>-<train logs>-<test logs>")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    for seed in a.seeds:
        root = Path(a.out) / f"{a.world}-s{seed}-{a.train_logs}-{a.test_logs}"
        t0 = time.perf_counter()
        synth_world(root, WORLDS[a.world](), seed, a.train_logs, a.test_logs)
        t1 = time.perf_counter()
        results, hard = ladder(root, seed)
        for agent, result in results.items():
            write_csv(result, root / f"scenes_{agent.split()[0].lower()}.csv")
        print_ladder(f"world {a.world}, seed {seed}", results, hard)
        print(f"\nsynthesis {t1 - t0:.0f} s, training and scoring {time.perf_counter() - t1:.0f} s")


if __name__ == "__main__":
    main()
