"""`mojito train`: train MOJITO (or the ego-status MLP baseline) on cached features, one process or DDP.

The recipe is the paper's (reference_code.md §7) with the released recipe's mistakes fixed (§8 items 13-14):
AdamW with lr 6e-4 at a total batch of 512, scaled linearly with the batch, weight decay 1e-4; linear warm-up,
then a cosine to a floor that the lr never leaves (no rise past the end of the schedule); gradient clipping;
bf16 autocast on GPUs, float32 on CPUs. `torchrun` starts DDP (NCCL on GPUs, gloo on CPUs, any number of nodes).

Exact resumption and split-independence: the data order is a pure function of (seed, epoch), and the random
state of every micro-batch (diffusion noise, dropout) is re-seeded from (seed, step, global micro-batch index).
So a run stopped anywhere and `--resume`d reproduces the uninterrupted run bit for bit, and the same global
batch gives the same update whether it is split over processes or over accumulation steps.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import hashlib
import logging
import math
import os
import random
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, Dataset, default_collate

from mojito.agents import AGENT_KINDS, build_config, build_model, config_to_dict

log = logging.getLogger("mojito.train")

CHECKPOINT = "checkpoint.pt"  # the latest checkpoint inside a run folder
TRAIN_LOG = "train_log.csv"
VAL_LOG = "val_log.csv"


@dataclass
class TrainConfig:
    """Everything a training run depends on; saved in the run folder and in every checkpoint."""

    # what to train
    agent: str = "mojito"  # "mojito" or "ego_mlp" (NAVSIM's ego-status MLP baseline)
    preset: str = "tiny"  # model preset ("tiny" | "paper" for mojito)
    model: dict[str, Any] = field(default_factory=dict)  # model-config overrides, e.g. {"depth": 3}
    # data
    data: str = ""  # a feature cache / data root (see mojito.data); empty when datasets are passed in
    train_split: str = "train"
    val_split: str = "val"
    metric_cache: str = ""  # NAVSIM metric-cache folder of a NAVSIM root: BEV targets when bev_weight > 0
    num_workers: int = 0  # DataLoader workers per process
    # optimisation
    batch_size: int = 64  # global batch per optimiser step (all processes, all accumulation steps)
    micro_batch_size: int = 0  # per forward pass; 0 = batch_size / world size (no accumulation)
    lr: float = 0.0  # peak lr; 0 = 6e-4 · batch_size / 512 (the paper's rate, scaled linearly)
    min_lr: float = 1e-6  # the floor of the cosine (reference scheduler's min_lr)
    weight_decay: float = 1e-4  # on every parameter, as the reference
    warmup_steps: int = 100
    max_steps: int = 2000
    grad_clip: float = 1.0  # max global grad norm; 0 disables (the reference has none)
    ema_decay: float = 0.0  # exponential moving average of the weights, used for evaluation and plans; 0 = off
    precision: str = "auto"  # "auto" (bf16 autocast on GPU, fp32 on CPU) | "fp32" | "bf16"
    # bookkeeping
    out: str = "runs/train"
    seed: int = 0
    checkpoint_every: int = 500  # steps; a checkpoint is also written at the end
    eval_every: int = 500  # steps between validation loss (+ PDMS when an evaluator is given); 0 = only at end
    val_batches: int = 8  # micro-batches of the validation split per validation
    log_every: int = 10  # steps between CSV rows
    device: str = "auto"  # "auto" | "cpu" | "cuda"
    resume: bool = False

    def peak_lr(self) -> float:
        """The lr at the end of warm-up: the configured one, or the paper's 6e-4 at batch 512 scaled linearly."""
        return self.lr if self.lr > 0 else 6e-4 * self.batch_size / 512

    def validate(self) -> None:
        """Reject inconsistent settings with a message naming the field."""
        if self.agent not in AGENT_KINDS:
            raise ValueError(f"agent must be one of {AGENT_KINDS}, got {self.agent!r}")
        for name in ("batch_size", "max_steps", "checkpoint_every", "log_every"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("warmup_steps", "micro_batch_size", "eval_every", "val_batches", "num_workers"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.min_lr < 0 or self.lr < 0 or self.weight_decay < 0 or self.grad_clip < 0:
            raise ValueError("lr, min_lr, weight_decay and grad_clip must be >= 0")
        if self.warmup_steps >= self.max_steps:
            raise ValueError(f"warmup_steps ({self.warmup_steps}) must be below max_steps ({self.max_steps})")
        if self.min_lr > self.peak_lr():
            raise ValueError(f"min_lr {self.min_lr} exceeds the peak lr {self.peak_lr()}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise ValueError(f"precision must be auto, fp32 or bf16, got {self.precision!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# --- pure helpers ------------------------------------------------------------------------------------------------

def lr_at(step: int, cfg: TrainConfig) -> float:
    """The lr of optimiser step `step` (0-based): linear warm-up, cosine to min_lr, then min_lr for good."""
    peak, floor = cfg.peak_lr(), cfg.min_lr
    if step < cfg.warmup_steps:  # 1) warm-up from peak/warmup to peak
        return peak * (step + 1) / cfg.warmup_steps
    decay_steps = max(1, cfg.max_steps - cfg.warmup_steps)
    progress = min(1.0, (step - cfg.warmup_steps) / decay_steps)  # 2) clamped: never past π, never rising
    return floor + 0.5 * (peak - floor) * (1.0 + math.cos(math.pi * progress))  # 3) cosine to the floor


def derive_seed(*keys: int) -> int:
    """A 63-bit seed from integer keys (stable across processes, platforms and Python versions)."""
    digest = hashlib.blake2b(",".join(map(str, keys)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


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


@dataclass
class Distributed:
    """Where this process sits: rank, world size and device (torchrun's environment, or a single process)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: str) -> Distributed:
    """Join the torchrun process group when WORLD_SIZE > 1 (NCCL on GPUs, gloo on CPUs); pick the device."""
    use_cuda = torch.cuda.is_available() if device == "auto" else device == "cuda"
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but no CUDA device is available")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    dev = torch.device(f"cuda:{local}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo", init_method="env://")
    return Distributed(rank=rank, world_size=world, local_rank=local, device=dev)


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}


def _autocast(cfg: TrainConfig, device: torch.device) -> contextlib.AbstractContextManager:
    bf16 = cfg.precision == "bf16" or (cfg.precision == "auto" and device.type == "cuda")
    return torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()


def _rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def save_atomic(obj: Any, path: Path) -> None:
    """torch.save to a temporary file in the same folder, fsync, then rename over `path` (never half-written)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class _CsvLog:
    """Append-only CSV with a header; on resume, rows past the resumed step are dropped (they will be redone)."""

    def __init__(self, path: Path, columns: Sequence[str], keep_until_step: int | None):
        self.path, self.columns = path, list(columns)
        rows: list[dict[str, str]] = []
        if keep_until_step is not None and path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= keep_until_step]
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows(rows)

    def write(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.columns, extrasaction="ignore").writerow(row)


class WeightAverage:
    """The exponential moving average of a model's floating-point parameters and buffers (DiT keeps one too).

    Plans come from the average (the usual practice for diffusion models; its effect was not measured apart
    from the other changes of the demo's recipe). The decay warms up as min(decay, (1 + n) / (10 + n)) after n updates, so a short run is not
    dominated by its random initialisation. Every rank holds the same average (DDP keeps weights equal).
    """

    def __init__(self, model: nn.Module, decay: float):
        self.decay, self.updates = decay, 0
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for k, v in model.state_dict().items():
            if v.dtype.is_floating_point:
                self.shadow[k].lerp_(v.detach(), 1.0 - d)
            else:
                self.shadow[k].copy_(v)

    @contextlib.contextmanager
    def swapped_in(self, model: nn.Module) -> Iterator[None]:
        """Run the model with the averaged weights inside the block; the trained weights come back after."""
        current = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.shadow)
        try:
            yield
        finally:
            model.load_state_dict(current)

    def load(self, shadow: dict[str, torch.Tensor], updates: int) -> None:
        self.updates = int(updates)
        for k, v in shadow.items():
            self.shadow[k].copy_(v)


# --- the run -------------------------------------------------------------------------------------------------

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

    _seed_everything(derive_seed(cfg.seed, 0xC0FFEE))  # identical initial weights on every rank
    model_cfg = build_config(cfg.agent, cfg.preset, cfg.model)
    model = build_model(cfg.agent, model_cfg).to(env.device)
    params = [p for p in model.parameters() if p.requires_grad]
    # the fused kernel: one pass over all parameters instead of one small op per tensor (3.5x less optimiser
    # CPU time for MOJITO-tiny's 395 tensors; CPU and CUDA both have it)
    optimizer = torch.optim.AdamW(params, lr=cfg.peak_lr(), weight_decay=cfg.weight_decay,
                                  fused=env.device.type in ("cpu", "cuda"))
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_at(s, cfg) / cfg.peak_lr())

    ema = WeightAverage(model, cfg.ema_decay) if cfg.ema_decay > 0 else None
    start_step = 0
    if cfg.resume:
        start_step = _load_for_resume(ckpt_path, cfg, model, optimizer, scheduler, env, ema)
    elif env.is_main:
        if ckpt_path.exists():
            raise ValueError(f"{out} already holds a run ({CHECKPOINT}); pass --resume or choose another --out")
        out.mkdir(parents=True, exist_ok=True)
    _barrier(env)

    wrapped: nn.Module = _LossModule(model)
    if env.world_size > 1:
        wrapped = nn.parallel.DistributedDataParallel(
            wrapped, device_ids=[env.device.index] if env.device.type == "cuda" else None)

    order = GlobalBatchOrder(len(train_set), cfg.batch_size, micro, cfg.seed)
    loader = DataLoader(train_set, batch_sampler=_MicroBatchSampler(order, start_step, cfg.max_steps, env.rank, accum),
                        num_workers=cfg.num_workers, collate_fn=collate, pin_memory=env.device.type == "cuda",
                        persistent_workers=False)
    train_log = val_log = None
    if env.is_main:
        _write_yaml(out / "config.yaml", {"train": cfg.to_dict(), "model": config_to_dict(model_cfg)})
        keep = start_step if cfg.resume else None
        train_log = _CsvLog(out / TRAIN_LOG, ["step", "loss", "lr", "grad_norm", "samples_per_s"], keep)
        val_log = _CsvLog(out / VAL_LOG, ["step", "val_loss", *_EVAL_COLUMNS], keep)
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
        loss_value = _mean_over_ranks(loss_sum, env)
        steps_since += 1
        done = step + 1
        if env.is_main and (done % cfg.log_every == 0 or done == cfg.max_steps):
            dt = time.perf_counter() - t_last
            rate = steps_since * cfg.batch_size / max(dt, 1e-9)
            train_log.write({"step": done, "loss": f"{loss_value:.6g}", "lr": f"{scheduler.get_last_lr()[0]:.6g}",
                             "grad_norm": f"{grad_norm:.6g}", "samples_per_s": f"{rate:.4g}"})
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
                model.train()
        if done % cfg.checkpoint_every == 0 or done == cfg.max_steps:
            _save(ckpt_path, cfg, model_cfg, model, optimizer, scheduler, done, env, ema)
    if hasattr(bar, "close"):
        bar.close()
    _barrier(env)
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


def _mean_over_ranks(value: torch.Tensor, env: Distributed) -> float:
    if env.world_size > 1:
        value = value.clone()
        dist.all_reduce(value)
        value /= env.world_size
    return float(value)


def _barrier(env: Distributed) -> None:
    if env.world_size > 1:
        dist.barrier()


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
    _barrier(env)
    return row if env.is_main else None


def _save(path: Path, cfg: TrainConfig, model_cfg: Any, model: nn.Module, optimizer: torch.optim.Optimizer,
          scheduler: Any, step: int, env: Distributed, ema: WeightAverage | None = None) -> None:
    """Write the checkpoint atomically on the main process; every rank contributes its RNG state.
    With an EMA, the checkpoint's `model` is the average (what plans use) and `trained` the optimiser's iterate."""
    rng = [_rng_state()]
    if env.world_size > 1:
        gathered: list[Any] = [None] * env.world_size
        dist.all_gather_object(gathered, rng[0])
        rng = gathered
    if env.is_main:
        weights = {"model": model.state_dict()}
        if ema is not None:
            weights = {"model": ema.shadow, "trained": model.state_dict(), "ema_updates": ema.updates}
        save_atomic({
            "kind": cfg.agent, "model_config": config_to_dict(model_cfg), "train_config": cfg.to_dict(),
            "step": step, **weights, "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(), "rng": rng, "world_size": env.world_size,
        }, path)
    _barrier(env)


_RESUME_FREE = {"resume", "num_workers", "device", "eval_every", "log_every", "checkpoint_every", "val_batches"}


def _load_for_resume(path: Path, cfg: TrainConfig, model: nn.Module, optimizer: torch.optim.Optimizer,
                     scheduler: Any, env: Distributed, ema: WeightAverage | None = None) -> int:
    """Restore model, optimiser, scheduler and RNG from the run's checkpoint; returns the step to continue at."""
    if not path.exists():
        raise ValueError(f"--resume: no checkpoint at {path}")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)  # RNG states must stay CPU tensors
    saved = ckpt["train_config"]
    diff = {k: (saved.get(k), v) for k, v in cfg.to_dict().items() if k not in _RESUME_FREE and saved.get(k) != v}
    if diff:
        raise ValueError(f"--resume with a different configuration (field: saved vs now): {diff}")
    model.load_state_dict(ckpt["trained"] if ema is not None else ckpt["model"])
    if ema is not None:
        ema.load(ckpt["model"], ckpt["ema_updates"])
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    if ckpt.get("world_size") == env.world_size:
        _set_rng_state(ckpt["rng"][env.rank])
    if env.is_main:
        log.info("resuming %s at step %d", path, ckpt["step"])
    return int(ckpt["step"])


def _write_yaml(path: Path, data: dict[str, Any]) -> None:
    import yaml

    with open(path, "w") as f:
        yaml.safe_dump(data, f, sort_keys=False)


# --- command line ----------------------------------------------------------------------------------------------

def field_help(cls: type) -> dict[str, str]:
    """Each dataclass field's trailing comment in the source (the config's documentation) plus its default."""
    import inspect
    import re

    helps = {}
    for line in inspect.getsource(cls).splitlines():
        m = re.match(r"\s+(\w+): [^=]+=\s*(.+?)\s+#\s*(.+)$", line)
        if m:
            helps[m.group(1)] = f"{m.group(3)} (default {m.group(2)})"
    return helps


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig field (same names), a YAML file of them, and `--set key=value` model overrides."""
    parser.add_argument("--config", help="YAML file with TrainConfig fields (flags given here override it)")
    helps = field_help(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        if f.name == "model":
            parser.add_argument("--set", dest="model", action="append", metavar="KEY=VALUE",
                                help="model-config override, e.g. --set depth=3 (repeatable; YAML values)")
        elif f.type in ("bool", bool):
            parser.add_argument(flag, dest=f.name, action="store_true", default=None, help=helps.get(f.name))
        else:
            kind = {"int": int, "float": float}.get(str(f.type), str)
            choices = AGENT_KINDS if f.name == "agent" else None
            parser.add_argument(flag, dest=f.name, type=kind, default=None, choices=choices, help=helps.get(f.name))


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """`--set KEY=VALUE` items -> {KEY: VALUE}, each value read as YAML (numbers, lists, booleans)."""
    import yaml

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        out[key] = yaml.safe_load(text)
    return out


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """Defaults, then the YAML file, then flags."""
    import yaml

    values: dict[str, Any] = {}
    if args.config:
        with open(args.config) as f:
            values = yaml.safe_load(f) or {}
        values = values.get("train", values)
        unknown = set(values) - {f.name for f in dataclasses.fields(TrainConfig)}
        if unknown:
            raise ValueError(f"{args.config}: unknown TrainConfig fields {sorted(unknown)}")
    for f in dataclasses.fields(TrainConfig):
        v = getattr(args, f.name, None)
        if v is None:
            continue
        if f.name == "model":
            v = {**values.get("model", {}), **parse_overrides(v)}
        values[f.name] = v
    return TrainConfig(**values)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = config_from_args(args)
    if not cfg.data:
        raise ValueError("--data is required: a feature cache or data root (see `mojito data`)")
    from mojito import splits

    model_cfg = build_config(cfg.agent, cfg.preset, cfg.model)
    train_set, val_set, collate = splits.feature_datasets(cfg.data, cfg.train_split, cfg.val_split, model_cfg,
                                                          cfg.metric_cache or None)
    if cfg.agent == "ego_mlp":  # the baseline reads the status only
        train_set, val_set = splits.status_only(train_set), splits.status_only(val_set)
    evaluator = splits.evaluator_for_split(cfg.data, cfg.val_split, model_cfg)
    result = train(cfg, train_set, val_set, evaluator=evaluator, collate_fn=collate)
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"checkpoint: {result.checkpoint}")
    if dist.is_initialized():
        dist.destroy_process_group()
    return 0
