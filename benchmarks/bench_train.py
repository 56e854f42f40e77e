"""Training throughput (samples/s) of a MOJITO preset through `mojito.training.train`, on CPU or GPU.

    python benchmarks/bench_train.py --preset tiny --batch-size 32 --steps 30 [--device cuda] [--set depth=4]

Random valid batches (`example_batch`) held in memory, so the figure is the model + optimiser step (forward,
backward, AdamW, clipping), not data loading. The first `--warmup` steps are excluded from the median. On a
shared machine the wall-clock rate depends on the other load; samples per CPU-second (whole run) does less.
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time
from pathlib import Path

import torch
import yaml

from mojito.model import MojitoConfig, example_batch
from mojito.training import TrainConfig, train


class _Batches(torch.utils.data.Dataset):
    def __init__(self, cfg: MojitoConfig, n: int):
        batch = example_batch(cfg, n, generator=torch.Generator().manual_seed(0))
        self.samples = [{k: v[i] for k, v in batch.items()} for i in range(n)]

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int):
        return self.samples[i]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="tiny")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--micro-batch-size", type=int, default=0)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--device", default="cpu")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args()
    overrides = {k: yaml.safe_load(v) for k, _, v in (s.partition("=") for s in args.set)}
    cfg = MojitoConfig.preset(args.preset, **overrides)
    data = _Batches(cfg, args.batch_size * 2)
    with tempfile.TemporaryDirectory() as tmp:
        tc = TrainConfig(agent="mojito", preset=args.preset, model=overrides, batch_size=args.batch_size,
                         micro_batch_size=args.micro_batch_size, max_steps=args.steps + args.warmup,
                         warmup_steps=1, checkpoint_every=10**9, eval_every=0, log_every=1, device=args.device,
                         out=tmp)
        start, cpu = time.perf_counter(), time.process_time()
        train(tc, data, progress=False)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
        with open(Path(tmp) / "train_log.csv", newline="") as f:
            rates = [float(r["samples_per_s"]) for r in csv.DictReader(f)][args.warmup:]
    params = sum(p.numel() for p in __import__("mojito.model", fromlist=["Mojito"]).Mojito(cfg).parameters())
    rates.sort()
    print(f"preset {args.preset} ({params / 1e6:.2f} M parameters), batch {args.batch_size}, device {args.device}, "
          f"{torch.get_num_threads()} threads: median {rates[len(rates) // 2]:.1f} samples/s "
          f"(min {rates[0]:.1f}, max {rates[-1]:.1f}) over {len(rates)} steps; wall {wall:.1f} s, "
          f"{tc.max_steps * args.batch_size / cpu:.1f} samples per CPU-second (load {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
