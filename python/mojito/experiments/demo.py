"""`mojito demo`, the README's main job: a synthetic world, MOJITO-tiny trained on a CPU, scored against baselines.

Steps: synthesise a small world (camera JPEGs, LiDAR PCDs and scoring scenes in the OpenScene layout), build
the feature cache, train MOJITO-tiny and the ego-status MLP on the training logs, evaluate both and constant
velocity on held-out logs with the PDM scorer (v1 PDMS and v2 EPDMS), and write `report.md` with the tables
and figures (BEV views with every plan, the camera strip with MOJITO's plan projected, the loss curves).
Sized to finish well within 15 minutes on 2 CPU cores (measured times: benchmarks/RESULTS.md).
"""

from __future__ import annotations

import json
import logging
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from mojito._config import option
from mojito.agents import ConstantVelocityAgent, SensorsMasked, load_checkpoint_model
from mojito.data.dataset import StatusOnly, collate
from mojito.data.split import Split, training_datasets
from mojito.eval.evaluate import evaluate, hard_subset, held_out_evaluator, score_plans, subset, write_csv
from mojito.eval.scenes import eval_scenes
from mojito.experiments.pretrain import demo_seed_overlaps
from mojito.model import MojitoConfig
from mojito.model.weights import read_sensor_encoders
from mojito.pretrained import TINY_SENSORS, shipped
from mojito.report.figures import bev_grid, camera_strip, loss_curve
from mojito.report.qualitative import capabilities_report
from mojito.report.tables import agent_table
from mojito.synth.splits import WorldSpec, synthesize_world
from mojito.synth.world import WORLD_VERSIONS, WorldConfig
from mojito.training import TrainConfig, train

log = logging.getLogger("mojito.demo")

# The demo's world before world v2: v1 made busier than the data module's default (more leads, stalled cars,
# crossings and curves), so that a held-out set of a few logs holds enough scenes where planning matters (those
# constant velocity fails). `--world-version v1` reproduces the runs of benchmarks/RESULTS.md made on it.
BUSY_WORLD_KNOBS = dict(p_lead=0.8, p_stalled=0.5, p_crossing=0.7, curvy=0.9)
NAVTEST_PDMS = {"Constant velocity": 20.6, "Ego-status MLP": 65.6, "Expert (logged future)": 94.8}  # NAVSIM's ladder


@dataclass
class DemoConfig:
    """The demo's knobs; the defaults are what `mojito demo` runs (tuned to the 15-minute bar on 2 cores)."""

    out: str = option("runs/demo", "run folder (report.md, checkpoints, the world)")
    overwrite: bool = option(False, "replace a non-empty --out folder (never done silently)")
    seed: int = option(0, "seed of the world, the weights and the plans")
    train_logs: int = option(48, "synthetic logs for training (11 scenes each)")
    val_logs: int = option(1, "synthetic logs for validation loss and PDMS during training")
    # held out for the report; benchmarks/RESULTS.md says why so many (a smaller set let one log decide the gap)
    test_logs: int = option(48, "held-out synthetic logs for the report (528 scenes, 224 navtest-style)")
    camera_width: int = option(160, "rendered camera width: the stitched crop (340 x 86) still exceeds the 256 x 64 input")
    camera_height: int = option(90, "rendered camera height")
    steps: int = option(700, "MOJITO-tiny optimiser steps")
    batch_size: int = option(16, "batch of both trainings")
    lr: float = option(1e-3, "peak lr (the paper's 6e-4 @ 512 would be 3.75e-5 at this batch: far too slow from scratch)")
    ema_decay: float = option(0.995, "MOJITO plans with the EMA of its weights (the MLP baseline is NAVSIM's: no EMA)")
    mlp_steps: int = option(1500, "ego-status MLP optimiser steps")
    model: dict[str, Any] = option(factory=dict, help="MOJITO-tiny config overrides")
    init_sensors: str = option("shipped", "MOJITO-tiny's camera and LiDAR encoders at the start: 'shipped' (pretrained "
                               "on synthetic logs that are none of the demo's: mojito.pretrained), a file of "
                               "`mojito pretrain`, or '' to learn them from the demo's logs alone")
    figures: int = option(6, "held-out scenes drawn in BEV")
    threads: int = option(0, "torch threads; 0 = all cores, or 1 on a machine already busy (OpenMP spins when oversubscribed)")
    world: str = option("", "reuse this synthesised world (train/val/test splits) instead of writing one into --out")
    world_version: str = option("v2", "the synthetic world written: v2 (as hard to predict from the ego status as "
                                "real roads) or v1 (the earlier, more predictable one)", choices=WORLD_VERSIONS)


def _auto_threads() -> int:
    """All cores, unless other work already keeps them busy: then 1 (OpenMP threads that spin-wait for
    descheduled peers make a training step several times slower in wall time on a shared machine)."""
    import os

    cores = os.cpu_count() or 1
    busy = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return 1 if busy > cores else cores


def prepare_out(path: Path, overwrite: bool) -> None:
    """Create the run folder; refuse to reuse a non-empty one unless asked to."""
    if path.exists() and any(path.iterdir()):
        if not overwrite:
            raise ValueError(f"{path} already holds a run; pass --overwrite to replace it, or choose another --out")
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)


def sensor_encoders(cfg: DemoConfig) -> tuple[str, dict[str, Any]]:
    """The sensor-encoder file the demo starts from ('' for none) and its `about`; ValueError when the file was
    pretrained on logs this demo would test on, or on cameras of another size (a reused world is checked
    through its `world.json`)."""
    if not cfg.init_sensors:
        return "", {}
    path = str(shipped(TINY_SENSORS)) if cfg.init_sensors == "shipped" else cfg.init_sensors
    about = read_sensor_encoders(path)["about"]
    world = {"seed": cfg.seed, "width": cfg.camera_width, "height": cfg.camera_height}
    if cfg.world:
        marker = Path(cfg.world) / "world.json"
        world = json.loads(marker.read_text()) if marker.is_file() else {}
    if "seed" in about and "seed" in world and demo_seed_overlaps(int(world["seed"]), int(about["seed"])):
        raise ValueError(f"{path} was pretrained on the world of seed {about['seed']}, which shares logs with this "
                         f"demo's world (seed {world['seed']}); choose another --seed or pass --init-sensors ''")
    size, mine = (about.get("camera_width"), about.get("camera_height")), (world.get("width"), world.get("height"))
    if "width" in world and size != mine:
        raise ValueError(f"{path} was pretrained on {size[0]} x {size[1]} cameras, this demo's world has "
                         f"{mine[0]} x {mine[1]}; pass --init-sensors '' to learn the encoders here")
    return path, about


def demo_world(version: str) -> WorldConfig:
    """The world the demo writes: `WorldConfig.version`, with v1 made busy (BUSY_WORLD_KNOBS) as it was."""
    return WorldConfig.version(version, **(BUSY_WORLD_KNOBS if version == "v1" else {}))


def run_demo(cfg: DemoConfig) -> Path:
    """Run every step; returns the path of report.md."""
    out = Path(cfg.out)
    init_sensors, pretrained = sensor_encoders(cfg)
    prepare_out(out, cfg.overwrite)
    torch.set_num_threads(cfg.threads or _auto_threads())
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    if cfg.world:
        world = Path(cfg.world)
        log.info("1/5 reusing the world in %s", world)
    else:
        log.info("1/5 synthesising the world into %s", out / "world")
        spec = WorldSpec(train_logs=cfg.train_logs, val_logs=cfg.val_logs, test_logs=cfg.test_logs, seed=cfg.seed,
                         width=cfg.camera_width, height=cfg.camera_height, world=demo_world(cfg.world_version))
        world = synthesize_world(out / "world", spec)
    timings["synthesise world"] = time.perf_counter() - t0

    t = time.perf_counter()
    log.info("2/5 building the feature cache")
    model_cfg = MojitoConfig.preset("tiny", **cfg.model)
    train_set, val_set = training_datasets(world, "train", "val", model_cfg)
    test_split = Split(world, "test")
    test_scenes = eval_scenes(test_split, model_cfg)
    timings["build features"] = time.perf_counter() - t

    t = time.perf_counter()
    log.info("3/5 training MOJITO-tiny (%d steps, batch %d) on %d samples", cfg.steps, cfg.batch_size, len(train_set))
    common = dict(preset="tiny", batch_size=cfg.batch_size, lr=cfg.lr, min_lr=cfg.lr / 50, seed=cfg.seed,
                  device="cpu", log_every=10)
    mojito_cfg = TrainConfig(agent="mojito", model=dict(cfg.model), init_sensors=init_sensors, max_steps=cfg.steps,
                             ema_decay=cfg.ema_decay, warmup_steps=max(1, cfg.steps // 20),
                             checkpoint_every=max(1, cfg.steps // 4), eval_every=max(1, cfg.steps // 4),
                             out=str(out / "mojito"), **common)
    evaluator = held_out_evaluator(Split(world, "val") if cfg.val_logs else None, model_cfg, limit=48)
    mojito_run = train(mojito_cfg, train_set, val_set, evaluator=evaluator, collate_fn=collate)
    timings["train MOJITO-tiny"] = time.perf_counter() - t

    t = time.perf_counter()
    log.info("4/5 training the ego-status MLP baseline (%d steps)", cfg.mlp_steps)
    mlp_cfg = TrainConfig(agent="ego_mlp", max_steps=cfg.mlp_steps, warmup_steps=max(1, cfg.mlp_steps // 20),
                          checkpoint_every=cfg.mlp_steps, eval_every=0, out=str(out / "ego_mlp"), **common)
    mlp_run = train(mlp_cfg, StatusOnly(train_set), StatusOnly(val_set) if val_set is not None else None,
                    collate_fn=collate, progress=False)
    timings["train ego-status MLP"] = time.perf_counter() - t

    t = time.perf_counter()
    log.info("5/5 evaluating on %d held-out scenes", len(test_scenes))
    mojito = load_checkpoint_model(str(mojito_run.checkpoint))
    agents = {"MOJITO": mojito, "MOJITO, sensors masked": SensorsMasked(mojito),
              "Ego-status MLP": load_checkpoint_model(str(mlp_run.checkpoint)),
              "Constant velocity": ConstantVelocityAgent()}
    results = {name: evaluate(agent, test_scenes, name, seed=cfg.seed)
               for name, agent in agents.items()}
    for name, result in results.items():
        write_csv(result, out / f"scenes_{re.sub(r'[^a-z0-9]+', '_', name.lower())}.csv")
    expert = score_plans(test_scenes, {s.token: s.ground_truth() for s in test_scenes}, "Expert (logged future)")
    timings["evaluate"] = time.perf_counter() - t

    hard = hard_subset(test_scenes, results["Constant velocity"])
    names = ["MOJITO", "Ego-status MLP", "Constant velocity", "MOJITO, sensors masked"]
    on_all = [results[n] for n in names]
    on_hard = [subset(results[n], hard) for n in names]
    ladder = [subset(r, hard) for r in (results["Constant velocity"], results["Ego-status MLP"], expert)]

    t = time.perf_counter()
    shown = {name: r for name, r in results.items() if name != "MOJITO, sensors masked"}
    figures = _figures(out, test_split, test_scenes, shown, hard, cfg)
    timings["figures"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0

    report = _report(cfg, on_hard, on_all, figures, timings, len(train_set), ladder, pretrained)
    report += "\n" + capabilities_report(out, world, mojito_run.checkpoint, seed=cfg.seed)
    path = out / "report.md"
    path.write_text(report)
    print(agent_table(on_hard, "v1", markdown=False))
    print(f"\nreport: {path}  ({timings['total'] / 60:.1f} min)")
    return path


def _figures(out: Path, split: Split, scenes: list, results: dict, hard: list[int], cfg: DemoConfig) -> dict[str, str]:
    """BEV grid of held-out scenes, the camera strip of one, and the loss curves; returns name -> file."""
    mojito, cv = results["MOJITO"], results["Constant velocity"]
    gain = {i: mojito.rows[i]["v1_score"] - cv.rows[i]["v1_score"] for i in range(len(scenes))}
    # hard scenes (where constant velocity fails) first, those where MOJITO gains most leading, then others
    rest = [i for i in range(len(scenes)) if i not in set(hard)]
    order = sorted(hard, key=lambda i: -gain[i]) + rest[:: max(1, len(rest) // max(1, cfg.figures))]
    picks = order[: cfg.figures]
    items = []
    for i in picks:
        s = scenes[i]
        plans = {"Ground truth": s.ground_truth()}
        plans.update({name: r.trajectories[s.token] for name, r in results.items()})
        centers = s.features["lidar_centers"].numpy()[s.features["lidar_mask"].numpy().astype(bool)] \
            if "lidar_centers" in s.features else None
        scores = " / ".join(f"{n.split()[0]} {100 * r.rows[i]['v1_score']:.0f}" for n, r in results.items())
        items.append({"scene": s.scene, "plans": plans, "pillars": centers, "title": f"{s.token[:8]}: {scores}"})
    files = {"bev": bev_grid(items, out / "bev_scenes.png").name}
    best = scenes[picks[0]]
    cams = split.camera_info(best.token)
    plans = {"Ground truth": best.ground_truth(), "MOJITO": mojito.trajectories[best.token],
             "Constant velocity": cv.trajectories[best.token]}
    files["camera"] = camera_strip(best.features["image"].numpy(), plans, cams["cameras"], cams["lidar2ego"],
                                         out / "camera_strip.png", title=f"scene {best.token}",
                                         camera_size=cams["camera_size"]).name
    files["loss"] = loss_curve({"MOJITO-tiny": out / "mojito", "Ego-status MLP": out / "ego_mlp"},
                                     out / "loss_curve.png").name
    return files


def _world_ladder(cfg: DemoConfig, ladder: list) -> list[str]:
    """The world's ladder on the navtest-style scenes beside NAVSIM's: how predictable the world is from the
    ego status (a world as hard as real roads puts the MLP near 65)."""
    rows = [f"| {r.agent} | {100 * r.pdms:.1f} | {NAVTEST_PDMS[r.agent]} |" for r in ladder]
    world = f"the world in {cfg.world}" if cfg.world else f"world {cfg.world_version}"
    return [f"## World ladder ({world})", "",
            "PDMS (%) on the navtest-style held-out scenes, beside NAVSIM's navtest (where TransFuser scores 84.0). "
            "The privileged oracle's rung (the MLP given the true route, objects and lights) is measured by "
            "`benchmarks/calibrate_world.py`.", "",
            "| agent | this world | navtest |", "|---|---|---|", *rows, ""]


def _report(cfg: DemoConfig, on_hard: list, on_all: list, figures: dict[str, str], timings: dict[str, float],
            n_train: int, ladder: list, pretrained: dict[str, Any]) -> str:
    mojito, mlp, cv, masked = on_hard
    start = ("Its camera and LiDAR encoders start from weights pretrained on "
             f"{pretrained.get('logs', '?')} synthetic logs of their own (world seed {pretrained.get('seed', '?')}, "
             f"{pretrained.get('steps', '?')} steps: `mojito pretrain`), none of them a log of this demo; the rest "
             "of the planner starts from scratch." if pretrained else
             "Every weight starts from scratch (no pretrained encoders).")
    n_hard, n_all = len(mojito.rows), len(on_all[0].rows)
    lines = [
        "# mojito demo report", "",
        f"MOJITO-tiny trained on {n_train} synthetic scenes ({cfg.train_logs} logs) for {cfg.steps} steps at batch "
        f"{cfg.batch_size} on a CPU; evaluated with the NAVSIM-exact PDM scorer on {cfg.test_logs} held-out logs, "
        "against NAVSIM's two baselines (constant velocity; the ego-status MLP trained on the same scenes). "
        + start, "",
        f"## Held-out scenes, navtest-style ({n_hard} of {n_all} scenes)", "",
        "NAVSIM builds navtrain / navtest without the scenes that constant velocity already drives with "
        "PDMS ≥ 0.8 (the NAVSIM paper; that is why it scores 20.6 on navtest). The same filter on our held-out "
        "scenes:", "",
        "NAVSIM v1.1 (PDMS, %):", "", agent_table(on_hard, "v1"), "",
        "NAVSIM v2 (EPDMS, %):", "", agent_table(on_hard, "v2"), "",
        f"MOJITO − constant velocity: **{100 * (mojito.pdms - cv.pdms):+.1f}** PDMS points (bar: +40); "
        f"MOJITO − ego-status MLP: **{100 * (mojito.pdms - mlp.pdms):+.1f}** points (bar: +10); "
        f"MOJITO − MOJITO with every sensor masked at planning time: **{100 * (mojito.pdms - masked.pdms):+.1f}** "
        "points (what its perception is worth; bar: +5).", "",
        *_world_ladder(cfg, ladder),
        f"## All {n_all} held-out scenes", "", "NAVSIM v1.1 (PDMS, %):", "", agent_table(on_all, "v1"), "",
        "NAVSIM v2 (EPDMS, %):", "", agent_table(on_all, "v2"), "",
        "## Held-out scenes (BEV)", "",
        "Drivable area grey, lanes outlined, agents at t0 (vehicles blue, pedestrians red), red lights red, "
        "LiDAR pillars cyan; ground truth green, MOJITO red, baselines dashed (constant velocity blue, "
        "ego-status MLP orange). Titles: PDMS of MOJITO / MLP / constant velocity.", "",
        f"![BEV views]({figures['bev']})", "",
        "## Camera strip with the plans projected", "", f"![camera strip]({figures['camera']})", "",
        "## Training curves", "", f"![loss curves]({figures['loss']})", "",
        "## Run", "", "| step | seconds |", "|---|---|",
        *(f"| {k} | {v:.0f} |" for k, v in timings.items()), "",
        f"Command: `{' '.join(['mojito', *sys.argv[1:]])}`; torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread(s). Per-scene CSVs and checkpoints sit beside this file.", "",
    ]
    return "\n".join(lines)
