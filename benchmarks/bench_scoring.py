"""Benchmark of mojito's NAVSIM scorer on the official vectors (../shared/navsim_vectors).

Measures, per version, on every case (median over repeats, then median / p10 / p90 over cases):
- `first call`: pdm_score on a freshly loaded scene (builds the C++ scene: spatial index, PDM-Closed and
  human simulation, then scores) — the like-for-like comparison with one official `pdm_score` call;
- `proposal`: one more pdm_score call on a kept `prepare()` handle (the PDM-Closed reference already
  simulated);
- 4,096 proposals of one scene through pdm_score_many on a `prepare(dense_index=True)` handle (1 and 2
  threads);
- loading a metric-cache file (lzma + restricted unpickling into arrays).
Run: .venv/bin/python benchmarks/bench_scoring.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from mojito.scoring import load_metric_cache, pdm_score, pdm_score_many, prepare

REPO = Path(__file__).resolve().parents[1]


def _median_ms(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median milliseconds of fn() (wall clock, or a CPU clock: on a shared machine the CPU time of the
    calling thread is the figure that other jobs disturb least)."""
    times = []
    for _ in range(repeats):
        t = clock()
        fn()
        times.append(clock() - t)
    return statistics.median(times) * 1e3


def _summary(values: list[float]) -> str:
    a = np.asarray(values)
    return f"{np.median(a):.3f} ms ({np.percentile(a, 10):.3f}-{np.percentile(a, 90):.3f})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vectors", type=Path, default=REPO.parent / "shared" / "navsim_vectors")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--proposals", type=int, default=4096)
    args = ap.parse_args()
    cases = json.loads((args.vectors / "cases.json").read_text())
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()}")

    for clock_name, clock in (("wall", time.perf_counter), ("thread CPU", time.thread_time)):
        for version in ("v1", "v2"):
            first, proposal, load = [], [], []
            for c in cases:
                path = args.vectors / c["files"][version]
                poses = np.asarray(c["trajectory"]["poses"])
                load.append(_median_ms(lambda: load_metric_cache(path), args.repeats, clock))
                fresh = [load_metric_cache(path) for _ in range(args.repeats)]
                it = iter(fresh)
                first.append(_median_ms(lambda: pdm_score(next(it), poses), args.repeats, clock))
                handle = prepare(fresh[0])
                proposal.append(_median_ms(lambda: pdm_score(handle, poses), 3 * args.repeats, clock))
            print(f"[{clock_name}] {version}: first call {_summary(first)} | proposal {_summary(proposal)} | "
                  f"cache load {_summary(load)}")

    case = next(c for c in cases if c["id"] == "vis_020")
    rng = np.random.default_rng(0)
    base = np.asarray(case["trajectory"]["poses"])
    props = base[None] + rng.normal(scale=[0.5, 0.3, 0.03], size=(args.proposals, 8, 3)).cumsum(axis=1)
    for version in ("v1", "v2"):
        scene = prepare(load_metric_cache(args.vectors / case["files"][version]), dense_index=True)
        for threads in (1, 2):
            wall = _median_ms(lambda: pdm_score_many(scene, props, num_threads=threads), 3)
            cpu = _median_ms(lambda: pdm_score_many(scene, props, num_threads=threads), 3, time.process_time)
            print(f"{version}: {args.proposals} proposals of {case['id']}, {threads} thread(s): wall {wall / 1e3:.3f} s, "
                  f"process CPU {cpu / 1e3:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
