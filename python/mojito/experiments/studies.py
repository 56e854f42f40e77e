"""`mojito study ablation` and `mojito study scaling`: the paper's Tables 5 and 6, trained and evaluated here.

Each row is a MojitoConfig variant of one preset (`--size`), trained with `mojito.training.train` on the same
data, seed and schedule, then planned and scored with `mojito.eval.evaluate` (NAVSIM v1.1 PDMS
and v2 EPDMS) on the same held-out scenes. Data: a synthetic world written under the run folder (the default),
or a NAVSIM/OpenScene root with an official metric cache. Under `torchrun` every rank trains (DDP); rank 0
prepares the data and evaluates.

    ablation (Table 5): 1 camera only · 2 camera + LiDAR, FPS+KNN groups · 3 pillars, cross joint attention ·
                        4 pillars, self joint attention (the full model)
    scaling  (Table 6): 3 / 6 / 9 / 12 aligned blocks

Output under `--out`/<study>: one training run per row (`row<ID>/`), per-scene CSVs, `results.json` and
`table.md` (the paper's columns, plus a v2 table). A row whose results exist is not run again.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from mojito._config import option
from mojito.agents import build_config, load_checkpoint_model
from mojito.data.dataset import collate
from mojito.data.split import Split
from mojito.eval.evaluate import evaluate, write_csv
from mojito.eval.scenes import eval_scenes
from mojito.report.tables import bold_best, pct, render
from mojito.scoring.metrics import paper_columns
from mojito.synth.splits import WorldSpec, synthesize_world
from mojito.synth.world import WORLD_VERSIONS, WorldConfig
from mojito.training import TrainConfig, setup_distributed, train

log = logging.getLogger("mojito.study")

STUDIES = ("ablation", "scaling")
# longer logs than the world's default (24 frames), so that more scenes reach and pass the junction
STUDY_FRAMES = 34  # 2 Hz frames per synthetic log
YES, NO = "✓", "✗"


@dataclass(frozen=True)
class Variant:
    """One row of a study table: its ID, a name, the MojitoConfig overrides, and the paper's leading cells."""

    id: int
    name: str
    overrides: dict[str, Any]
    cells: tuple[str, ...] = ()


ABLATION = (
    Variant(1, "camera only", {"modalities": ("camera",)}, (YES, NO, NO, "Self-Attn.")),
    Variant(2, "camera + LiDAR, FPS+KNN", {"lidar_tokenizer": "fps_knn"}, (YES, YES, "FPS+KNN", "Self-Attn.")),
    Variant(3, "pillars, cross attention", {"joint_attention": "cross"}, (YES, YES, "Pillar", "Cross-Attn.")),
    Variant(4, "pillars, self attention", {}, (YES, YES, "Pillar", "Self-Attn.")),
)
SCALING = tuple(Variant(i + 1, f"{d} blocks", {"depth": d}, (str(d),)) for i, d in enumerate((3, 6, 9, 12)))
HEADERS = {"ablation": ("ID", "Image", "LiDAR", "Sample", "Attn."), "scaling": ("ID", "Blocks", "Model Size")}
V1 = (("NC", "v1_no_at_fault_collisions"), ("DAC", "v1_drivable_area_compliance"),
      ("TTC", "v1_time_to_collision_within_bound"), ("Comf.", "v1_comfort"), ("EP", "v1_ego_progress"),
      ("PDMS", "v1_score"))

@dataclass
class StudyConfig:
    """What a study run trains and evaluates; the defaults are sized for `--size tiny` on 2 CPU cores."""

    study: str = option("ablation", "ablation (Table 5) or scaling (Table 6)", choices=STUDIES)
    size: str = option("tiny", "MojitoConfig preset of every row: tiny (CPU) or paper")
    out: str = option("runs/study", "run folder (the study writes <out>/<study>/)")
    rows: tuple[int, ...] = option((), "row IDs to run (default: all four)")
    model: dict[str, Any] = option(factory=dict, help="overrides applied to every row (before the row's own)")
    # optimisation (the same for every row)
    steps: int = option(250, "optimiser steps of every row")
    batch_size: int = option(16, "batch of every row")
    lr: float = option(1e-3, "peak lr of every row")
    seed: int = option(0, "seed of the world, weights and plans")
    device: str = option("auto", "where to train and evaluate", choices=("auto", "cpu", "cuda"))
    # 1 by default: on a shared 2-core machine two threads per row ran several times slower than one
    threads: int = option(1, "torch CPU threads per row; 0 = torch's default")
    jobs: int = option(0, "rows trained at once in separate processes on a CPU (0: one per core; 1: in this process)")
    # data: a synthetic world (default) or a NAVSIM root + metric cache
    data: str = option("", "NAVSIM/OpenScene root (default: a synthetic world under --out)")
    train_split: str = option("train", "training split of --data")
    test_split: str = option("test", "held-out split of --data")
    metric_cache: str = option("", "NAVSIM metric-cache folder of the test split")
    train_logs: int = option(12, "synthetic training logs")
    test_logs: int = option(3, "synthetic held-out logs")
    world_version: str = option("v2", "the synthetic world: v2 (as hard to predict from the ego status as real "
                                "roads) or v1 (the earlier one)", choices=WORLD_VERSIONS)
    eval_limit: int = option(0, "evaluate only the first N test scenes (0 = all)")

    def variants(self) -> tuple[Variant, ...]:
        if self.study not in STUDIES:
            raise ValueError(f"study must be one of {STUDIES}, got {self.study!r}")
        table = ABLATION if self.study == "ablation" else SCALING
        unknown = sorted(set(self.rows) - {v.id for v in table})
        if unknown:
            raise ValueError(f"no row(s) {unknown} in the {self.study} study (rows {[v.id for v in table]})")
        return tuple(v for v in table if not self.rows or v.id in self.rows)

    def validate(self) -> None:
        self.variants()
        for name in ("steps", "batch_size", "train_logs", "test_logs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.eval_limit < 0 or self.jobs < 0 or self.threads < 0:
            raise ValueError(f"eval_limit, jobs and threads must be >= 0, got {self.eval_limit}, {self.jobs}, {self.threads}")
        if self.metric_cache and not self.data:
            raise ValueError("metric_cache needs data (the NAVSIM/OpenScene root it scores)")


def row_config(cfg: StudyConfig, variant: Variant):
    """The MojitoConfig of a row: the preset, the study-wide overrides, then the row's own."""
    return build_config("mojito", cfg.size, {**cfg.model, **variant.overrides})


def _prepare_data(cfg: StudyConfig, root: Path, is_main: bool) -> tuple[Any, Any]:
    """(train split, test split); rank 0 synthesises the world when none is given."""
    if cfg.data:
        data = Path(cfg.data)
        train_split, test_split = cfg.train_split, cfg.test_split
    else:
        data = root / "world"
        if is_main:
            # 240 x 135 cameras stitch to 128 x 512 (enough for tiny's 64 x 256); 480 x 270 to the paper's 256 x 1024
            size = (240, 135) if row_config(cfg, cfg.variants()[0]).image_size[1] <= 512 else (480, 270)
            world = WorldConfig.version(cfg.world_version, num_frames=STUDY_FRAMES)
            synthesize_world(data, WorldSpec(train_logs=cfg.train_logs, val_logs=1, test_logs=cfg.test_logs,
                                             seed=cfg.seed, width=size[0], height=size[1], world=world))
        train_split, test_split = "train", "test"
    _barrier()
    cache = root / "feature_cache"
    return (Split(data, train_split, cache_root=cache),
            Split(data, test_split, cache_root=cache, metric_cache=cfg.metric_cache or None))


def _barrier() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def run_study(cfg: StudyConfig, progress: bool = True) -> list[dict[str, Any]]:
    """Train and evaluate every row; returns one result dict per row (also saved as results.json)."""
    cfg.validate()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    env = setup_distributed(cfg.device)
    root = Path(cfg.out) / cfg.study
    root.mkdir(parents=True, exist_ok=True)
    train_split, test_split = _prepare_data(cfg, root, env.is_main)
    test_tokens = test_split.scored_tokens()
    if cfg.eval_limit:
        test_tokens = test_tokens[: cfg.eval_limit]
    if not test_tokens:
        raise ValueError(f"split {test_split.split!r} has no scored scenes to evaluate")
    results_path = root / "results.json"
    done = {r["id"]: r for r in json.loads(results_path.read_text())} if results_path.exists() else {}
    results: dict[int, dict[str, Any]] = {}
    todo = []
    for variant in cfg.variants():
        key = _row_key(cfg, variant, len(test_tokens))
        if variant.id in done and done[variant.id].get("key") == key:
            log.info("row %d (%s): results exist, not run again", variant.id, variant.name)
            results[variant.id] = done[variant.id]
        else:
            todo.append(variant)
    if env.is_main:  # rank 0 fills the feature caches; other ranks and row processes then only read them
        for variant in todo:
            train_split.features(row_config(cfg, variant), progress=progress)
            test_split.features(row_config(cfg, variant), test_tokens, progress=False)
    _barrier()

    def save(result: dict[str, Any]) -> None:
        results[result["id"]] = result
        results_path.write_text(json.dumps(sorted({**done, **results}.values(), key=lambda r: r["id"]), indent=1))

    jobs = min(len(todo), cfg.jobs or (os.cpu_count() or 1)) if env.world_size == 1 and env.device.type == "cpu" else 1
    if jobs > 1:  # independent rows in parallel processes, `threads` each (the 2-core default: 2 x 1 thread)
        log.info("running %d rows in %d processes", len(todo), jobs)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(jobs, mp_context=ctx) as pool:
            futures = [pool.submit(_run_row, cfg, v, test_tokens, False) for v in todo]
            for future in as_completed(futures):
                save(future.result())
    else:
        for variant in todo:
            result = _run_row(cfg, variant, test_tokens, progress)
            if env.is_main:
                save(result)
            _barrier()
    if not env.is_main:  # only rank 0 evaluates and keeps results
        return []
    ordered = [results[v.id] for v in cfg.variants()]
    text = report_tables(cfg.study, ordered, cfg)
    (root / "table.md").write_text(text)
    print(text)
    return ordered


def _row_key(cfg: StudyConfig, variant: Variant, test_scenes: int) -> dict[str, Any]:
    """Everything a row's result depends on (a saved result with another key is run again)."""
    key = {"size": cfg.size, "model": dataclasses.asdict(row_config(cfg, variant)), "steps": cfg.steps,
           "batch_size": cfg.batch_size, "lr": cfg.lr, "seed": cfg.seed, "data": cfg.data or "synthetic",
           "test_scenes": test_scenes}
    return json.loads(json.dumps(key))


def _run_row(cfg: StudyConfig, variant: Variant, test_tokens: list[str], progress: bool) -> dict[str, Any]:
    """Train one row (resuming its checkpoint if one exists) and, on rank 0, evaluate it."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    root = Path(cfg.out) / cfg.study
    train_split, test_split = _prepare_data(cfg, root, is_main=False)
    model_cfg = row_config(cfg, variant)
    run_dir = root / f"row{variant.id}"
    log.info("row %d (%s): training %d steps", variant.id, variant.name, cfg.steps)
    t0 = time.perf_counter()
    overrides = {k: list(v) if isinstance(v, tuple) else v for k, v in {**cfg.model, **variant.overrides}.items()}
    tcfg = TrainConfig(agent="mojito", preset=cfg.size, model=overrides, batch_size=cfg.batch_size, lr=cfg.lr,
                       min_lr=cfg.lr / 50, warmup_steps=max(1, cfg.steps // 20), max_steps=cfg.steps,
                       checkpoint_every=max(1, cfg.steps // 2), eval_every=0, log_every=10, seed=cfg.seed,
                       device=cfg.device, out=str(run_dir), resume=(run_dir / "checkpoint.pt").exists())
    run = train(tcfg, train_split.features(model_cfg, progress=False), None, collate_fn=collate, progress=progress)
    train_s = time.perf_counter() - t0
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized() and dist.get_rank() != 0:
        return {}
    t0 = time.perf_counter()
    use_cuda = cfg.device != "cpu" and torch.cuda.is_available()
    device = torch.device("cuda", torch.cuda.current_device()) if use_cuda else torch.device("cpu")
    model = load_checkpoint_model(str(run.checkpoint), map_location=device).to(device)
    scenes = eval_scenes(test_split, model_cfg, test_tokens, progress=False)
    result = evaluate(model, scenes, f"row {variant.id}", seed=cfg.seed, device=device)
    write_csv(result, run.out / "scenes.csv")
    summary = {k: v for k, v in result.summary().items() if k != "scenes"}
    log.info("row %d (%s): PDMS %.3f after %.0f s", variant.id, variant.name, result.pdms, train_s)
    return {"id": variant.id, "name": variant.name,
            "overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in variant.overrides.items()},
            "parameters": model.num_parameters(), "final_train_loss": run.final_train_loss,
            "train_seconds": train_s, "eval_seconds": time.perf_counter() - t0, "scenes": len(scenes),
            "metrics": {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in summary.items()},
            "key": _row_key(cfg, variant, len(test_tokens))}



def _size(n: int) -> str:
    return f"{n / 1e6:.1f}M" if n >= 1e5 else f"{n / 1e3:.0f}k"


def format_table(study: str, results: list[dict[str, Any]], version: str = "v1", markdown: bool = True) -> str:
    """The paper's table (Table 5 for the ablation, Table 6 for scaling) of the rows run, percent, one decimal;
    the best value of each metric column in bold (markdown)."""
    variants = {v.id: v for v in (ABLATION if study == "ablation" else SCALING)}
    metrics = [(title, f"{version}_{key}") for title, key in paper_columns(version)]
    header = [*HEADERS[study], *(name for name, _ in metrics)]
    rows = []
    for r in sorted(results, key=lambda r: r["id"]):
        lead = list(variants[r["id"]].cells) + ([_size(r["parameters"])] if study == "scaling" else [])
        rows.append([str(r["id"]), *lead, *(pct(r["metrics"].get(k)) for _, k in metrics)])
    if markdown and len(rows) > 1:
        bold_best(rows, len(HEADERS[study]))
    return render(header, rows, markdown)


def report_tables(study: str, results: list[dict[str, Any]], cfg: StudyConfig | None = None) -> str:
    """Markdown: the paper-format v1 table, the v2 table, and what each row cost."""
    title = {"ablation": "Ablation (paper Table 5)", "scaling": "Scaling (paper Table 6)"}[study]
    where = ""
    if cfg is not None:
        data = cfg.data or f"the synthetic world ({cfg.train_logs} training logs, {cfg.test_logs} test logs)"
        where = (f"MOJITO-{cfg.size} variants trained {cfg.steps} steps at batch {cfg.batch_size} (lr {cfg.lr:g}, "
                 f"seed {cfg.seed}) on {data}, scored on {results[0]['scenes'] if results else 0} held-out scenes.")
    lines = [f"### {title}: NAVSIM v1.1 metrics (%)", "", where, "", format_table(study, results, "v1"), "",
             "NAVSIM v2 (EPDMS, %):", "", format_table(study, results, "v2"), "",
             "| ID | variant | parameters | final train loss | train s | eval s |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['id']} | {r['name']} | {_size(r['parameters'])} | {r['final_train_loss']:.3f} | "
              f"{r['train_seconds']:.0f} | {r['eval_seconds']:.0f} |" for r in sorted(results, key=lambda r: r["id"])]
    return "\n".join(lines) + "\n"







