"""The training loop: `train(cfg, train_set, val_set)` for MOJITO or the ego-status MLP, one process or DDP.

bf16 autocast on GPUs, float32 on CPUs. `torchrun` starts DDP (NCCL on GPUs, gloo on CPUs, any number of nodes).

Exact resumption and split-independence: the data order is a pure function of (seed, epoch), and the random
state of every micro-batch (diffusion noise, dropout) is re-seeded from (seed, step, global micro-batch index).
So a run stopped anywhere and `--resume`d reproduces the uninterrupted run bit for bit, and the same global
batch gives the same update whether it is split over processes or over accumulation steps.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, default_collate

from mojito.agents.registry import DISPLAY_NAMES, build_config, build_model, config_to_dict
from mojito.eval.evaluate import HeldOutEvaluator
from mojito.model.weights import load_sensor_encoders
from mojito.training.config import TrainConfig, derive_seed, lr_at
from mojito.training.ema import WeightAverage
from mojito.training.runtime import (CHECKPOINT, TRAIN_LOG, VAL_LOG, CsvLog, Distributed, TensorBoard, barrier,
                                     load_for_resume, log, mean_over_ranks, save_checkpoint, seed_everything,
                                     setup_distributed, write_yaml)

@dataclass
class TrainResult:
    """What a finished run leaves behind."""

    out: Path
    checkpoint: Path
    steps: int
    final_train_loss: float
    history: list[dict[str, float]]  # validation rows (step, val_loss, and the evaluator's metrics)


Evaluator = Callable[[nn.Module], dict[str, float]]


def train(cfg: TrainConfig, train_set: Dataset, val_set: Dataset | None = None, *,
          evaluator: Evaluator | None = None, collate_fn: Callable | None = None,
          progress: bool = True) -> TrainResult:
    """Train `cfg.agent` on `train_set` (map-style, samples = dicts of tensors); see the module docstring.

    `evaluator(model) -> metrics` (e.g. held-out PDMS) runs on the main process every `eval_every` steps.
    """
    cfg.validate()
    env = setup_distributed(cfg.device)
    out = Path(cfg.out)
    ckpt_path = out / CHECKPOINT
    micro = cfg.micro_batch_size or cfg.batch_size // env.world_size
    if cfg.batch_size % (micro * env.world_size):
        raise ValueError(f"batch_size {cfg.batch_size} must be a multiple of micro_batch_size {micro} × "
                         f"world size {env.world_size}")
    accum = cfg.batch_size // (micro * env.world_size)
    collate = collate_fn or default_collate

    seed_everything(derive_seed(cfg.seed, 0xC0FFEE))  # identical initial weights on every rank
    model_cfg = build_config(cfg.agent, cfg.preset, cfg.model)
    model = build_model(cfg.agent, model_cfg)
    if cfg.init_sensors and not cfg.resume:  # a resumed run's checkpoint holds the fine-tuned encoders
        report = load_sensor_encoders(model, cfg.init_sensors)
        if env.is_main:
            log.info("sensor encoders from %s: %d tensors", cfg.init_sensors, len(report.loaded))
    model = model.to(env.device)
    params = [p for p in model.parameters() if p.requires_grad]
    # the fused kernel: one pass over all parameters instead of one small op per tensor (CPU and CUDA have it)
    optimizer = torch.optim.AdamW(params, lr=cfg.peak_lr(), weight_decay=cfg.weight_decay,
                                  fused=env.device.type in ("cpu", "cuda"))
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_at(s, cfg) / cfg.peak_lr())

    ema = WeightAverage(model, cfg.ema_decay) if cfg.ema_decay > 0 else None
    start_step = 0
    if cfg.resume:
        start_step = load_for_resume(ckpt_path, cfg, model, optimizer, scheduler, env, ema)
    elif env.is_main:
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} is a file, not a run folder")
        if ckpt_path.exists():
            raise ValueError(f"{out} already holds a run ({CHECKPOINT}); pass --resume or choose another --out")
        out.mkdir(parents=True, exist_ok=True)
    barrier(env)

    wrapped: nn.Module = _LossModule(model)
    if env.world_size > 1:
        wrapped = nn.parallel.DistributedDataParallel(
            wrapped, device_ids=[env.device.index] if env.device.type == "cuda" else None)

    order = GlobalBatchOrder(len(train_set), cfg.batch_size, micro, cfg.seed)
    loader = DataLoader(train_set, batch_sampler=_MicroBatchSampler(order, start_step, cfg.max_steps, env.rank, accum),
                        num_workers=cfg.num_workers, collate_fn=collate, pin_memory=env.device.type == "cuda",
                        persistent_workers=False)
    train_log = val_log = tensorboard = None
    if env.is_main:
        tensorboard = TensorBoard(out / "tensorboard", purge_step=start_step if cfg.resume else None)
        write_yaml(out / "config.yaml", {"train": cfg.to_dict(), "model": config_to_dict(model_cfg)})
        keep = start_step if cfg.resume else None
        train_log = CsvLog(out / TRAIN_LOG, ["step", "loss", "lr", "grad_norm", "samples_per_s"], keep)
        val_log = CsvLog(out / VAL_LOG, ["step", "val_loss", *_EVAL_COLUMNS], keep)
        log.info("training %s (%s) for %d steps: batch %d = %d process(es) × %d micro-batch(es) × %d, peak lr %.3g",
                 cfg.agent, cfg.preset, cfg.max_steps, cfg.batch_size, env.world_size, accum, micro, cfg.peak_lr())

    bar = _progress(range(start_step, cfg.max_steps), progress and env.is_main)
    batches = iter(loader)
    history: list[dict[str, float]] = []
    loss_value = float("nan")
    t_last, steps_since = time.perf_counter(), 0
    model.train()
    for step in bar:
        optimizer.zero_grad(set_to_none=True)
        loss_sum = torch.zeros((), device=env.device)
        for a in range(accum):
            batch = _to_device(next(batches), env.device)
            torch.manual_seed(derive_seed(cfg.seed, step, env.rank * accum + a))  # split-independent randomness
            sync = a == accum - 1 or env.world_size == 1
            with (contextlib.nullcontext() if sync else wrapped.no_sync()), _autocast(cfg, env.device):
                loss = wrapped(batch)["loss"] / accum
            loss.backward()
            loss_sum += loss.detach()
        grad_norm = _clip(params, cfg.grad_clip)
        optimizer.step()
        scheduler.step()
        if ema is not None:
            ema.update(model)
        loss_value = mean_over_ranks(loss_sum, env)
        steps_since += 1
        done = step + 1
        if env.is_main and (done % cfg.log_every == 0 or done == cfg.max_steps):
            dt = time.perf_counter() - t_last
            rate = steps_since * cfg.batch_size / max(dt, 1e-9)
            train_log.write({"step": done, "loss": f"{loss_value:.6g}", "lr": f"{scheduler.get_last_lr()[0]:.6g}",
                             "grad_norm": f"{grad_norm:.6g}", "samples_per_s": f"{rate:.4g}"})
            tensorboard.scalars("train", done, {"loss": loss_value, "lr": scheduler.get_last_lr()[0],
                                                "grad_norm": grad_norm, "samples_per_s": rate})
            if hasattr(bar, "set_postfix"):
                bar.set_postfix(loss=f"{loss_value:.4f}", lr=f"{scheduler.get_last_lr()[0]:.2e}",
                                samples_s=f"{rate:.1f}")
            t_last, steps_since = time.perf_counter(), 0
        if (cfg.eval_every and done % cfg.eval_every == 0) or done == cfg.max_steps:
            with ema.swapped_in(model) if ema is not None else contextlib.nullcontext():
                row = _validate(model, val_set, evaluator, cfg, micro, collate, env, done)
            if row is not None:
                history.append(row)
                val_log.write(row)
                tensorboard.scalars("val", done, row)
                if tensorboard.enabled and isinstance(evaluator, HeldOutEvaluator):
                    tensorboard.figure("val/held_out_plans", done, held_out_figure(evaluator, DISPLAY_NAMES[cfg.agent]))
                model.train()
        if done % cfg.checkpoint_every == 0 or done == cfg.max_steps:
            save_checkpoint(ckpt_path, cfg, model_cfg, model, optimizer, scheduler, done, env, ema)
    if hasattr(bar, "close"):
        bar.close()
    if tensorboard is not None:
        tensorboard.close()
    barrier(env)
    return TrainResult(out=out, checkpoint=ckpt_path, steps=cfg.max_steps, final_train_loss=loss_value,
                       history=history)


_EVAL_COLUMNS = ["pdms", "epdms", "scenes"]


def _progress(steps: range, enabled: bool):
    if not enabled:
        return steps
    from tqdm.auto import tqdm

    return tqdm(steps, initial=steps.start, total=steps.stop, desc="train", unit="step", dynamic_ncols=True)


def _clip(params: list[nn.Parameter], max_norm: float) -> float:
    """Clip the global gradient norm (when max_norm > 0) and return the norm before clipping."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return 0.0
    if max_norm > 0:
        return float(torch.nn.utils.clip_grad_norm_(params, max_norm))
    return float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads])))


@torch.no_grad()
def _validate(model: nn.Module, val_set: Dataset | None, evaluator: Evaluator | None, cfg: TrainConfig,
              micro: int, collate: Callable, env: Distributed, step: int) -> dict[str, float] | None:
    """Validation loss (fixed noise, eval mode) and the evaluator's metrics, on the main process."""
    if val_set is None and evaluator is None:
        return None
    row: dict[str, float] = {"step": step}
    if env.is_main:
        model.eval()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(derive_seed(cfg.seed, 0x7A1))
            if val_set is not None and len(val_set) > 0:
                loader = DataLoader(val_set, batch_size=micro, shuffle=False, collate_fn=collate)
                losses = []
                for i, batch in enumerate(loader):
                    if i >= max(1, cfg.val_batches):
                        break
                    with _autocast(cfg, env.device):
                        losses.append(float(model.loss(_to_device(batch, env.device))["loss"]))
                row["val_loss"] = float(np.mean(losses))
            if evaluator is not None:
                row.update(evaluator(model))
        log.info("step %d: %s", step, ", ".join(f"{k} {v:.4g}" for k, v in row.items() if k != "step"))
    barrier(env)
    return row if env.is_main else None


class GlobalBatchOrder:
    """The data order: epoch e is a permutation of the dataset seeded by (seed, e), cut into global batches.

    Step s reads global batch s mod E of epoch s // E (E = len // batch_size, the incomplete tail is dropped);
    within a global batch, micro-batch m holds samples [m·micro, (m+1)·micro). A pure function of the step, so
    resuming needs nothing but the step.
    """

    def __init__(self, num_samples: int, batch_size: int, micro_batch_size: int, seed: int):
        if num_samples < batch_size:
            raise ValueError(f"the training split has {num_samples} samples, fewer than one batch ({batch_size})")
        if batch_size % micro_batch_size:
            raise ValueError(f"batch_size {batch_size} is not a multiple of the micro-batch {micro_batch_size}")
        self.num_samples, self.batch_size, self.micro, self.seed = num_samples, batch_size, micro_batch_size, seed
        self.batches_per_epoch = num_samples // batch_size
        self._perm_epoch, self._perm = -1, torch.empty(0, dtype=torch.long)

    def micro_batch(self, step: int, micro_index: int) -> list[int]:
        """Dataset indices of micro-batch `micro_index` of optimiser step `step`."""
        epoch, j = divmod(step, self.batches_per_epoch)
        if epoch != self._perm_epoch:
            g = torch.Generator().manual_seed(derive_seed(self.seed, epoch))
            self._perm, self._perm_epoch = torch.randperm(self.num_samples, generator=g), epoch
        start = j * self.batch_size + micro_index * self.micro
        return self._perm[start:start + self.micro].tolist()


class _MicroBatchSampler:
    """Yields this process's micro-batches from `start_step` on: rank r owns micro-batches [r·A, (r+1)·A)."""

    def __init__(self, order: GlobalBatchOrder, start_step: int, max_steps: int, rank: int, accum: int):
        self.order, self.start, self.stop, self.rank, self.accum = order, start_step, max_steps, rank, accum

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start, self.stop):
            for a in range(self.accum):
                yield self.order.micro_batch(step, self.rank * self.accum + a)

    def __len__(self) -> int:
        return (self.stop - self.start) * self.accum


class _LossModule(nn.Module):
    """Routes `forward` to `model.loss`, so DDP's gradient synchronisation sees the loss computation."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return self.model.loss(batch)


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}


def _autocast(cfg: TrainConfig, device: torch.device) -> contextlib.AbstractContextManager:
    bf16 = cfg.precision == "bf16" or (cfg.precision == "auto" and device.type == "cuda")
    return torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()


def held_out_figure(evaluator: HeldOutEvaluator, name: str, scenes: int = 3) -> Any:
    """BEV panels of the first held-out scenes with the model's last plans and the logged future."""
    from mojito.report.figures import bev_figure

    items = [{"scene": s.scene, "plans": {"Ground truth": s.ground_truth(), name: evaluator.last[s.token]},
              "title": s.token[:12]} for s in evaluator.scenes[:scenes] if s.token in evaluator.last]
    return bev_figure(items)
