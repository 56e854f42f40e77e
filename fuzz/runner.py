"""The fuzz runner: feeds batches of inputs to worker subprocesses (fuzz/worker.py) and records what went
wrong. A worker that dies on a signal (or exits) during an input is a crash, one that reports nothing for
`timeout` seconds a hang (it is killed), an exception outside the target's expected types an escape; the
input is saved under `out_dir` with what happened, and the batch goes on in a fresh worker."""

from __future__ import annotations

import hashlib
import os
import random
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from fuzz.engine import Mutator
from fuzz.targets import resolve

REPO = Path(__file__).resolve().parents[1]
KINDS = ("crash", "hang", "escape")


@dataclass
class Finding:
    kind: str  # "crash", "hang" or "escape"
    path: Path  # the saved input; `detail` is saved beside it as <path>.txt
    detail: str


@dataclass
class Report:
    target: str
    inputs: int = 0
    returned: int = 0  # inputs the target accepted (the rest were refused or are findings)
    seconds: float = 0.0
    findings: list[Finding] = field(default_factory=list)

    def count(self, kind: str) -> int:
        return sum(f.kind == kind for f in self.findings)

    def summary(self) -> str:
        rate = self.inputs / self.seconds if self.seconds else 0.0
        counts = ", ".join(f"{self.count(k)} {k}{'es' if k == 'crash' else 's'}" for k in KINDS)
        return (f"{self.target}: {self.inputs} inputs in {self.seconds:.1f} s ({rate:.0f}/s, {self.returned} "
                f"accepted, the rest refused): {counts}")


@dataclass
class Limits:
    timeout: float = 10.0  # seconds one input may take
    rlimit_as: int = 3 << 30  # the worker's address-space limit in bytes (0: none)
    startup: float = 120.0  # seconds a worker may take to import the target


def _worker_env(scratch: Path, limits: Limits) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    env["MOJITO_FUZZ_SCRATCH"] = str(scratch)
    env["MOJITO_FUZZ_RLIMIT_AS"] = str(limits.rlimit_as)
    return env


def _stop(proc: subprocess.Popen) -> None:
    """Kills the worker's process group (its own session) and reaps it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def _tail(path: Path, n: int = 6000) -> str:
    data = path.read_bytes() if path.exists() else b""
    return data[-n:].decode("utf-8", "replace")


def run_batch(target: str, inputs: Sequence[bytes], work: Path,
              limits: Limits) -> tuple[int, list[tuple[int, str, str]]]:
    """Runs every input through `target` in worker subprocesses (restarted after each crash or hang).
    Returns how many inputs the target accepted, and the (input index, kind, detail) of each finding."""
    work.mkdir(parents=True, exist_ok=True)
    paths = [work / f"{i:06d}" for i in range(len(inputs))]
    for p, data in zip(paths, inputs):
        p.write_bytes(data)
    listing = work / "listing"
    listing.write_text("\n".join(str(p) for p in paths) + "\n")
    env = _worker_env(work / "scratch", limits)
    findings: list[tuple[int, str, str]] = []
    start = accepted = 0
    while start < len(inputs):
        stderr_path = work / f"stderr-{start}"
        r, w = os.pipe()
        with open(stderr_path, "wb") as stderr:
            proc = subprocess.Popen([sys.executable, "-m", "fuzz.worker", target, str(w), str(listing), str(start)],
                                    pass_fds=(w,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=stderr, env=env, cwd=REPO, start_new_session=True)
        os.close(w)
        current, last, pending = None, None, b""
        deadline = time.monotonic() + limits.startup
        with selectors.DefaultSelector() as sel, os.fdopen(r, "rb", buffering=0) as pipe:
            sel.register(pipe, selectors.EVENT_READ)
            while True:
                if not sel.select(max(0.0, deadline - time.monotonic())):
                    _stop(proc)
                    if current is None:
                        raise RuntimeError(f"the fuzz worker for {target} did not start:\n{_tail(stderr_path)}")
                    findings.append((current, "hang", f"no result after {limits.timeout:g} s; killed"))
                    start = current + 1
                    break
                chunk = pipe.read(65536)
                if not chunk:  # the worker has gone
                    rc = proc.wait()
                    how = f"signal {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}"
                    if current is not None:
                        findings.append((current, "crash", f"worker died ({how})\n{_tail(stderr_path)}"))
                        start = current + 1
                    elif rc != 0 and last is not None:  # e.g. heap damage that glibc notices at a later free
                        findings.append((last, "crash", f"worker died ({how}) after this input returned\n"
                                                        f"{_tail(stderr_path)}"))
                        start = last + 1
                    elif rc != 0:
                        raise RuntimeError(f"the fuzz worker for {target} failed ({how}):\n{_tail(stderr_path)}")
                    else:
                        start = len(inputs)
                    break
                pending += chunk
                *lines, pending = pending.split(b"\n")
                for line in lines:
                    tag, index, *rest = line.decode().split()
                    i = int(index)
                    if tag == "S":
                        current, last, deadline = i, i, time.monotonic() + limits.timeout
                    else:
                        current, deadline = None, time.monotonic() + limits.timeout
                        accepted += tag == "D"
                        if tag == "X":
                            tb = Path(f"{paths[i]}.traceback")
                            findings.append((i, "escape", tb.read_text() if tb.exists() else rest[0]))
    return accepted, findings


def _save(out_dir: Path, kind: str, data: bytes, detail: str) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{kind}-{hashlib.sha1(data).hexdigest()[:16]}"
    path.write_bytes(data)
    Path(f"{path}.txt").write_text(detail)
    return path


def _execute(name: str, num_batches: int, make_batch: Callable[[int], list[bytes]], jobs: int, limits: Limits,
             out_dir: Path) -> Report:
    """Runs batches 0..num_batches-1 (each made when its turn comes, so that a long run holds only `jobs`
    batches in memory) on `jobs` workers at a time, and saves every finding."""
    report = Report(name)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=f"mojito-fuzz-{name}-") as tmp:
        def one(b: int) -> tuple[int, int, list[Finding]]:
            inputs = make_batch(b)
            work = Path(tmp) / f"batch-{b}"
            accepted, found = run_batch(name, inputs, work, limits)
            shutil.rmtree(work, ignore_errors=True)
            return len(inputs), accepted, [Finding(kind, _save(out_dir / name, kind, inputs[i], detail), detail)
                                           for i, kind, detail in found]

        with ThreadPoolExecutor(max(1, jobs)) as pool:
            for count, accepted, found in pool.map(one, range(num_batches)):
                report.inputs += count
                report.returned += accepted
                report.findings += found
    report.seconds = time.perf_counter() - t0
    return report


def fuzz(name: str, n: int, *, seed: int = 0, jobs: int = 1, batch: int = 500, limits: Limits = Limits(),
         out_dir: Path = REPO / "build/fuzz/findings") -> Report:
    """The target's corpus, then `n` mutated inputs, through target `name`. Deterministic for a seed."""
    target = resolve(name)
    corpus = target.corpus()
    if not corpus:
        raise ValueError(f"fuzz target {name!r} has no seeds: run `python -m fuzz seeds {name}` first")

    def make_batch(b: int) -> list[bytes]:
        if b == 0:
            return list(corpus)
        rng = random.Random(f"{seed}:{b}")  # str seeds are hashed deterministically
        mutator = Mutator(rng, target.dictionary, target.max_size)
        count = min(batch, n - (b - 1) * batch)
        return [mutator.mutate(rng.choice(corpus), corpus) for _ in range(count)]

    return _execute(name, 1 + -(-n // batch), make_batch, jobs, limits, out_dir)


def replay(name: str, inputs: Sequence[bytes] | None = None, *, jobs: int = 1, limits: Limits = Limits(),
           out_dir: Path = REPO / "build/fuzz/findings") -> Report:
    """The given inputs (default: the target's corpus) through target `name`, unmutated."""
    data = list(resolve(name).corpus() if inputs is None else inputs)
    per = max(1, -(-len(data) // max(1, jobs)))
    return _execute(name, -(-len(data) // per), lambda b: data[b * per:(b + 1) * per], jobs, limits, out_dir)
