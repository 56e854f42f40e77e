"""The lr schedule, the data order, atomic checkpoints and the configuration surface of `mojito train`."""

from __future__ import annotations

import argparse

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mojito.cli.train import add_arguments, train_config
from mojito.training import GlobalBatchOrder, TrainConfig, lr_at, save_atomic


def test_peak_lr_is_the_papers_scaled_linearly_with_the_batch():
    assert TrainConfig(batch_size=512).peak_lr() == pytest.approx(6e-4)
    assert TrainConfig(batch_size=64).peak_lr() == pytest.approx(6e-4 / 8)
    assert TrainConfig(batch_size=64, lr=1e-3).peak_lr() == 1e-3


@settings(max_examples=60, deadline=None)
@given(warmup=st.integers(0, 50), decay=st.integers(1, 400), extra=st.integers(1, 300))
def test_lr_warms_up_then_decays_to_the_floor_and_never_rises(warmup, decay, extra):
    total = warmup + decay
    cfg = TrainConfig(batch_size=512, warmup_steps=warmup, max_steps=total, min_lr=1e-6)
    lrs = [lr_at(s, cfg) for s in range(total + extra)]
    peak = cfg.peak_lr()
    assert max(lrs) <= peak * (1 + 1e-12)
    w = min(warmup, len(lrs))
    assert all(b > a for a, b in zip(lrs[:w], lrs[1:w]))  # strictly rising warm-up
    tail = lrs[warmup:]
    assert all(b <= a + 1e-18 for a, b in zip(tail, tail[1:]))  # then non-increasing, past max_steps too
    assert all(lr >= cfg.min_lr - 1e-18 for lr in lrs)
    assert lrs[total:] == [pytest.approx(cfg.min_lr)] * extra  # floor reached at max_steps and kept


def test_lr_hand_values():
    cfg = TrainConfig(batch_size=512, warmup_steps=10, max_steps=110, min_lr=0.0)
    assert lr_at(0, cfg) == pytest.approx(6e-5)
    assert lr_at(9, cfg) == pytest.approx(6e-4)
    assert lr_at(60, cfg) == pytest.approx(3e-4)  # half way through the cosine
    assert lr_at(110, cfg) == pytest.approx(0.0, abs=1e-15)
    assert lr_at(500, cfg) == pytest.approx(0.0, abs=1e-15)  # the reference's cosine would rise again here


def test_data_order_is_a_permutation_per_epoch_and_deterministic():
    order = GlobalBatchOrder(num_samples=10, batch_size=4, micro_batch_size=2, seed=7)
    assert order.batches_per_epoch == 2
    epoch0 = [i for s in range(2) for m in range(2) for i in order.micro_batch(s, m)]
    assert len(set(epoch0)) == 8 and set(epoch0) <= set(range(10))
    epoch1 = [i for s in range(2, 4) for m in range(2) for i in order.micro_batch(s, m)]
    assert epoch1 != epoch0  # reshuffled
    again = GlobalBatchOrder(10, 4, 2, seed=7)
    assert again.micro_batch(3, 1) == order.micro_batch(3, 1)  # a pure function of (seed, step)
    assert GlobalBatchOrder(10, 4, 2, seed=8).micro_batch(0, 0) != order.micro_batch(0, 0) or \
        GlobalBatchOrder(10, 4, 2, seed=8).micro_batch(0, 1) != order.micro_batch(0, 1)


def test_data_order_rejects_impossible_batches():
    with pytest.raises(ValueError, match="fewer than one batch"):
        GlobalBatchOrder(3, 4, 2, seed=0)
    with pytest.raises(ValueError, match="multiple"):
        GlobalBatchOrder(30, 4, 3, seed=0)


@pytest.mark.parametrize("field, value, message", [
    ("agent", "transfuser", "agent"), ("batch_size", 0, "batch_size"), ("warmup_steps", -1, "warmup_steps"),
    ("precision", "fp16", "precision"), ("min_lr", 1.0, "min_lr"), ("warmup_steps", 5000, "warmup_steps"),
    ("ema_decay", 1.0, "ema_decay"),
])
def test_bad_config_is_a_value_error_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig(**{field: value}).validate()


def test_cli_flags_yaml_and_model_overrides(tmp_path):
    yaml_file = tmp_path / "run.yaml"
    yaml_file.write_text("batch_size: 32\nmax_steps: 50\nmodel: {depth: 3}\n")
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--config", str(yaml_file), "--max-steps", "70", "--set", "modalities=[camera]",
                              "--agent", "ego_mlp", "--resume"])
    cfg = train_config(args)
    assert (cfg.batch_size, cfg.max_steps, cfg.agent, cfg.resume) == (32, 70, "ego_mlp", True)
    assert cfg.model == {"depth": 3, "modalities": ["camera"]}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        train_config(parser.parse_args(["--set", "depth"]))
    yaml_file.write_text("batch_sise: 32\n")
    with pytest.raises(ValueError, match="batch_sise"):
        train_config(parser.parse_args(["--config", str(yaml_file)]))


def test_save_atomic_never_leaves_a_partial_file(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    save_atomic({"step": 1}, path)

    def failing_save(obj, f):
        f.write(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OSError):
        save_atomic({"step": 2}, path)
    monkeypatch.undo()
    assert torch.load(path)["step"] == 1  # the previous checkpoint survives intact


def test_weight_average_follows_the_warmed_up_decay_and_swaps_back():
    from mojito.training import WeightAverage

    model = torch.nn.Linear(3, 2)
    with torch.no_grad():
        model.weight.fill_(0.0)
    ema = WeightAverage(model, decay=0.5)
    expected = torch.zeros_like(model.weight)
    for n, value in enumerate([1.0, 2.0, 4.0], start=1):
        with torch.no_grad():
            model.weight.fill_(value)
        ema.update(model)
        d = min(0.5, (1 + n) / (10 + n))
        expected = d * expected + (1 - d) * value
    assert torch.allclose(ema.shadow["weight"], expected)
    with ema.swapped_in(model):
        assert torch.allclose(model.weight, expected)
    assert torch.all(model.weight == 4.0)  # the trained weights are back


def test_checkpoint_with_ema_plans_with_the_average(tmp_path):
    from support import run_config, synthetic_status_dataset

    from mojito.agents import load_checkpoint_model
    from mojito.training import train

    result = train(run_config(str(tmp_path), "ego_mlp", ema_decay=0.9), synthetic_status_dataset(16), progress=False)
    ckpt = torch.load(result.checkpoint, weights_only=False)
    assert ckpt["ema_updates"] == 6
    loaded = load_checkpoint_model(str(result.checkpoint)).state_dict()
    assert all(torch.equal(loaded[k], ckpt["model"][k]) for k in loaded)
    assert any(not torch.equal(ckpt["model"][k], ckpt["trained"][k]) for k in loaded)
