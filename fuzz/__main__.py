"""python -m fuzz: list targets, fuzz one, replay inputs, or write a target's seed corpus.

    python -m fuzz list
    python -m fuzz run TARGET [-n 50000] [--jobs 2] [--seed 0] [--timeout 10] [--out build/fuzz/findings]
    python -m fuzz replay TARGET [FILES...]      (default: the target's corpus)
    python -m fuzz seeds TARGET                  (rewrite fuzz/corpus/TARGET/ from the target's seeds)

`run` and `replay` exit with status 1 when anything crashed, hung or escaped.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

from fuzz.runner import REPO, Limits, fuzz, replay
from fuzz.targets import load_targets, resolve


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} CPUs, Python {platform.python_version()}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fuzz", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="the known targets")
    for name in ("run", "replay"):
        p = sub.add_parser(name)
        p.add_argument("target")
        p.add_argument("--jobs", type=int, default=1, help="worker processes at a time")
        p.add_argument("--timeout", type=float, default=10.0, help="seconds one input may take (a hang beyond)")
        p.add_argument("--rlimit-as", type=int, default=3 << 30, help="worker address-space limit, bytes (0: none)")
        p.add_argument("--out", type=Path, default=REPO / "build/fuzz/findings", help="where findings are saved")
    run, rep = sub.choices["run"], sub.choices["replay"]
    run.add_argument("-n", type=int, default=50_000, help="mutated inputs")
    run.add_argument("--seed", type=int, default=0, help="the mutation seed (runs are deterministic)")
    run.add_argument("--batch", type=int, default=500, help="inputs per worker process")
    rep.add_argument("files", nargs="*", type=Path, help="inputs (default: the target's corpus)")
    sub.add_parser("seeds").add_argument("target")
    args = ap.parse_args(argv)

    if args.command == "list":
        for name, t in sorted(load_targets().items()):
            print(f"{name:16s} {len(t.corpus())} seeds")
        return 0
    if args.command == "seeds":
        target = resolve(args.target)
        target.corpus_dir.mkdir(parents=True, exist_ok=True)
        for old in target.corpus_dir.glob("*"):
            old.unlink()
        seeds = target.seeds()
        for name, data in sorted(seeds.items()):
            (target.corpus_dir / name).write_bytes(data)
        print(f"wrote {len(seeds)} seeds to {target.corpus_dir}")
        return 0
    limits = Limits(timeout=args.timeout, rlimit_as=args.rlimit_as)
    print(f"# fuzz {args.command} {args.target} on {_machine()}", flush=True)
    if args.command == "run":
        report = fuzz(args.target, args.n, seed=args.seed, jobs=args.jobs, batch=args.batch, limits=limits,
                      out_dir=args.out)
    else:
        inputs = [p.read_bytes() for p in args.files] if args.files else None
        report = replay(args.target, inputs, jobs=args.jobs, limits=limits, out_dir=args.out)
    print(report.summary())
    for f in report.findings:
        print(f"  {f.kind}: {f.path}\n    {f.detail.strip().splitlines()[-1] if f.detail.strip() else ''}")
    return 1 if report.findings else 0


if __name__ == "__main__":
    sys.exit(main())
