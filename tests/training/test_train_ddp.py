"""DDP on CPU (gloo, 2 processes under torchrun): ranks stay identical and equal one process with the whole batch.

Run as a script (`python tests/test_train_ddp.py OUT AGENT MICRO`) this file is also the torchrun worker.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

TESTS = Path(__file__).resolve().parents[1]  # tests/ (support.py)
sys.path.insert(0, str(TESTS))

from support import run_config, synthetic_status_dataset, tiny_mojito_dataset  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(out: str, agent: str, micro: int) -> None:
    """One torchrun rank: train, then save this rank's parameters for the test to compare."""
    from mojito.training import train

    cfg = run_config(out, agent, micro_batch_size=micro)
    data = synthetic_status_dataset(64) if agent == "ego_mlp" else tiny_mojito_dataset(16)
    train(cfg, data, progress=False)
    rank = int(os.environ.get("RANK", "0"))
    params = {k: v.detach().clone() for k, v in _last_model(out).items()}
    torch.save(params, Path(out) / f"rank{rank}.pt")


def _last_model(out: str) -> dict[str, torch.Tensor]:
    return torch.load(Path(out) / "checkpoint.pt", weights_only=False)["model"]


def _torchrun(out: Path, agent: str, micro: int) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port",
           str(_free_port()), __file__, str(out), agent, str(micro)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


@pytest.mark.parametrize("agent, micro, single_micro", [
    ("ego_mlp", 4, 8),  # literally one process with the doubled batch (8 = 2 × 4)
    ("mojito", 2, 2),  # the diffusion model: the same global batch of 4, accumulated over 2 micro-batches
])
def test_ddp_two_ranks_equal_single_process_with_double_batch(tmp_path, agent, micro, single_micro):
    ddp_out = tmp_path / "ddp"
    _torchrun(ddp_out, agent, micro)
    rank0 = torch.load(ddp_out / "rank0.pt")
    rank1 = torch.load(ddp_out / "rank1.pt")
    for k in rank0:  # bit-identical across ranks: DDP averaged the same gradients into the same optimiser
        assert torch.equal(rank0[k], rank1[k]), k

    from mojito.training import train

    single_out = tmp_path / "single"
    data = synthetic_status_dataset(64) if agent == "ego_mlp" else tiny_mojito_dataset(16)
    torch.set_num_threads(1)
    train(run_config(str(single_out), agent, micro_batch_size=single_micro), data, progress=False)
    single = _last_model(str(single_out))
    initial, names = _initial_model(agent)
    moved = 0.0
    for k in names:  # parameters; BatchNorm running statistics are per process (DDP broadcasts rank 0's)
        v = single[k]
        torch.testing.assert_close(rank0[k], v, rtol=1e-4, atol=1e-5, msg=k)
        moved = max(moved, float((v - initial[k]).abs().max()))
    assert moved > 1e-4, "training did not change the parameters, the comparison would be vacuous"


def _initial_model(agent: str) -> tuple[dict[str, torch.Tensor], list[str]]:
    """The weights before any step (the trainer seeds them identically on every rank), and the parameter names."""
    from mojito.agents import build_config, build_model
    from mojito.training import derive_seed, seed_everything

    cfg = run_config("unused", agent)
    seed_everything(derive_seed(cfg.seed, 0xC0FFEE))
    model = build_model(agent, build_config(agent, cfg.preset, cfg.model))
    return model.state_dict(), [k for k, _ in model.named_parameters()]


if __name__ == "__main__":
    torch.set_num_threads(1)
    _worker(sys.argv[1], sys.argv[2], int(sys.argv[3]))
