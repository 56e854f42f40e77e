"""Kill a training process at a random step, `resume`, and get the uninterrupted run's final weights exactly.

Run as a script (`python tests/test_train_resume.py OUT AGENT [--resume]`) this file is the training process.
"""

from __future__ import annotations

import csv
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

TESTS = Path(__file__).resolve().parents[1]  # tests/ (support.py)
sys.path.insert(0, str(TESTS))

from support import ListDataset, run_config, synthetic_status_dataset, tiny_mojito_dataset  # noqa: E402

STEPS = 10


class SlowDataset(ListDataset):
    """Slow reads (10 ms a sample) so that a kill lands in the middle of the run, not after it."""

    def __getitem__(self, i: int):
        time.sleep(0.01)
        return super().__getitem__(i)


def _data(agent: str) -> ListDataset:
    base = synthetic_status_dataset(32) if agent == "ego_mlp" else tiny_mojito_dataset(12)
    return SlowDataset(base.samples)


def _config(out: str, agent: str, resume: bool = False):
    # MOJITO keeps a weight average (EMA), so its resumption must restore the average as well
    return run_config(out, agent, max_steps=STEPS, warmup_steps=3, checkpoint_every=1, resume=resume,
                      batch_size=4, micro_batch_size=2, ema_decay=0.9 if agent == "mojito" else 0.0)


def _weights(out: Path) -> dict[str, torch.Tensor]:
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    return {**ckpt["model"], **{f"trained.{k}": v for k, v in ckpt.get("trained", {}).items()}}


def _logged_step(out: Path) -> int:
    try:
        with open(out / "train_log.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError:
        return 0
    return int(rows[-1]["step"]) if rows else 0


@pytest.mark.parametrize("agent", ["ego_mlp", "mojito"])
def test_kill_at_random_step_then_resume_matches_uninterrupted(tmp_path, agent):
    if agent == "mojito":
        pytest.importorskip("mojito.model")
    kill_after = random.Random().randint(1, STEPS - 3)  # a different step each run; reported on failure
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = tmp_path / "interrupted"
    proc = subprocess.Popen([sys.executable, __file__, str(out), agent], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 240
    # The log row of a step is written before its checkpoint: wait for both, so the kill leaves a checkpoint.
    while ((_logged_step(out) < kill_after or not (out / "checkpoint.pt").exists())
           and proc.poll() is None and time.monotonic() < deadline):
        time.sleep(0.005)
    assert proc.poll() is None, "training ended before the kill: " + proc.stdout.read().decode()[-2000:]
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    stopped_at = torch.load(out / "checkpoint.pt", weights_only=False)["step"]
    assert stopped_at < STEPS, f"the kill after step {kill_after} came too late to test anything"

    resumed = subprocess.run([sys.executable, __file__, str(out), agent, "--resume"], env=env,
                             capture_output=True, text=True, timeout=240)
    assert resumed.returncode == 0, resumed.stdout[-2000:] + resumed.stderr[-2000:]

    torch.set_num_threads(1)
    from mojito.training import train

    reference = tmp_path / "uninterrupted"
    train(_config(str(reference), agent), _data(agent), progress=False)
    a, b = _weights(out), _weights(reference)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"{k} differs after a kill at step {stopped_at} and --resume"
    with open(out / "train_log.csv", newline="") as f:  # the log of the resumed run has each step once
        assert [int(r["step"]) for r in csv.DictReader(f)] == list(range(1, STEPS + 1))


def test_resume_refuses_a_changed_configuration(tmp_path):
    from mojito.training import train

    data = synthetic_status_dataset(16)
    train(run_config(str(tmp_path), "ego_mlp", max_steps=2, warmup_steps=1), data, progress=False)
    with pytest.raises(ValueError, match="lr"):
        train(run_config(str(tmp_path), "ego_mlp", max_steps=2, warmup_steps=1, lr=5e-3, resume=True), data, progress=False)
    with pytest.raises(ValueError, match="already holds a run"):
        train(run_config(str(tmp_path), "ego_mlp", max_steps=2, warmup_steps=1), data, progress=False)


if __name__ == "__main__":
    torch.set_num_threads(1)
    from mojito.training import train

    out_dir, kind = sys.argv[1], sys.argv[2]
    train(_config(out_dir, kind, resume="--resume" in sys.argv), _data(kind), progress=False)
