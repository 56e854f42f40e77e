"""A short training run on the synthetic world lowers the loss and beats constant velocity on held-out scenes."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ (support.py)

from support import small_world  # noqa: E402

from mojito.agents import ConstantVelocityAgent, load_checkpoint_model  # noqa: E402
from mojito.data import Split, collate, training_datasets  # noqa: E402
from mojito.eval.evaluate import evaluate, hard_subset, subset  # noqa: E402
from mojito.eval.scenes import eval_scenes  # noqa: E402
from mojito.model import MojitoConfig  # noqa: E402
from mojito.training import TrainConfig, train  # noqa: E402

MODEL = {"depth": 2, "num_pillars": 128, "points_per_pillar": 16}  # MOJITO-tiny, cut down to train in a minute


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return small_world(tmp_path_factory)


def test_short_run_lowers_the_loss_and_beats_constant_velocity(world, tmp_path):
    torch.set_num_threads(1)
    model_cfg = MojitoConfig.preset("tiny", **MODEL)
    train_set, val_set = training_datasets(world, "train", "val", model_cfg)
    cfg = TrainConfig(agent="mojito", preset="tiny", model=MODEL, batch_size=8, max_steps=160, warmup_steps=8,
                      lr=2e-3, min_lr=1e-4, checkpoint_every=160, eval_every=5, log_every=5, device="cpu",
                      out=str(tmp_path / "run"))
    result = train(cfg, train_set, val_set, collate_fn=collate, progress=False)
    with open(tmp_path / "run" / "train_log.csv", newline="") as f:
        losses = [float(r["loss"]) for r in csv.DictReader(f)]
    assert np.mean(losses[-3:]) < 0.8 * np.mean(losses[:2]), losses
    # the held-out loss falls well below its value after 5 warm-up steps (on 4 training logs it rises again as
    # the model overfits, and one validation log makes single checkpoints jump by a third either way)
    val = [r["val_loss"] for r in result.history]
    assert min(val[1:]) < 0.9 * val[0], val

    scenes = eval_scenes(Split(world, "test"), model_cfg, progress=False)
    cv = evaluate(ConstantVelocityAgent(), scenes, "Constant velocity")
    mojito = evaluate(load_checkpoint_model(str(result.checkpoint)), scenes, "MOJITO")
    hard = hard_subset(scenes, cv)
    assert len(hard) >= 5, "the held-out logs should hold scenes where constant velocity fails"
    print(f"held-out PDMS on {len(hard)} hard scenes: MOJITO {subset(mojito, hard).pdms:.3f}, "
          f"constant velocity {subset(cv, hard).pdms:.3f}; all {len(scenes)}: {mojito.pdms:.3f} vs {cv.pdms:.3f}")
    assert subset(mojito, hard).pdms > subset(cv, hard).pdms + 0.1


def test_cli_trains_and_evaluates_the_ego_status_mlp(world, tmp_path, capsys):
    from mojito.cli.main import main

    run = tmp_path / "mlp"
    assert main(["train", "--agent", "ego_mlp", "--data", str(world), "--out", str(run), "--max-steps", "20",
                 "--batch-size", "8", "--warmup-steps", "2", "--lr", "1e-3", "--eval-every", "10",
                 "--device", "cpu"]) == 0
    with open(run / "val_log.csv", newline="") as f:
        val = list(csv.DictReader(f))
    assert [int(r["step"]) for r in val] == [10, 20] and all(0 <= float(r["pdms"]) <= 1 for r in val)
    if importlib.util.find_spec("tensorboard") is not None:  # the optional extra: NAVSIM-style event files
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        events = EventAccumulator(str(run / "tensorboard"), size_guidance={"images": 0}).Reload()
        assert {"train/loss", "train/lr", "val/val_loss", "val/pdms", "val/epdms"} <= set(events.Tags()["scalars"])
        assert [e.step for e in events.Scalars("val/pdms")] == [10, 20]
        assert [float(r["pdms"]) for r in val] == pytest.approx([e.value for e in events.Scalars("val/pdms")])
        assert "val/held_out_plans" in events.Tags()["images"]
    out = tmp_path / "eval"
    assert main(["eval", "--data", str(world), "--split", "test", "--checkpoint", str(run / "checkpoint.pt"),
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Ego-status MLP" in printed and "EPDMS" in printed
    with open(out / "scenes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 33 and all(0 <= float(r["v1_score"]) <= 1 for r in rows)
    assert "| Ego-status MLP |" in (out / "table.md").read_text()


def test_bev_rasters_come_from_the_worlds_scoring_scenes_and_are_learnable(world, tmp_path):
    """With bev_weight > 0 every training item carries its scene's raster, and a few training steps lower the
    BEV loss (the head can read the road and the agents from the sensor tokens)."""
    from mojito.data import BEV_CHANNELS
    from mojito.model import Mojito

    torch.manual_seed(0)
    cfg = MojitoConfig.preset("tiny", bev_weight=1.0, **MODEL)
    train_set, val_set = training_datasets(world, "train", "val", cfg)
    assert val_set is not None and "bev" in val_set[0]
    items = [train_set[i] for i in range(8)]
    bev = torch.stack([it["bev"] for it in items])
    assert bev.shape == (8, len(BEV_CHANNELS), 32, 32) and bev.dtype == torch.uint8
    drivable, route = bev[:, BEV_CHANNELS.index("drivable")], bev[:, BEV_CHANNELS.index("route")]
    assert (drivable.flatten(1).float().mean(1) > 0.05).all() and route.flatten(1).any(1).all()
    model = Mojito(cfg)
    batch = collate(items)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    first = None
    for _ in range(25):
        out = model.loss(batch, torch.Generator().manual_seed(0))
        first = float(out["bev"]) if first is None else first
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    assert float(out["bev"]) < 0.5 * first, (first, float(out["bev"]))
    with pytest.raises(ValueError, match="needs scoring scenes"):
        Split(world, "train", metric_cache=tmp_path).with_bev(train_set.base, cfg)  # a cache folder without entries


def test_training_starts_from_pretrained_sensor_encoders(world, tmp_path):
    """`init_sensors`: the run's first weights hold the file's encoders; the planner's own parts do not."""
    from mojito.model import Mojito
    from mojito.model.weights import read_sensor_encoders, save_sensor_encoders

    torch.set_num_threads(1)
    model_cfg = MojitoConfig.preset("tiny", **MODEL)
    torch.manual_seed(123)
    source = Mojito(model_cfg)
    with torch.no_grad():
        for p in source.parameters():
            p.add_(torch.randn_like(p))
    path = save_sensor_encoders(source, tmp_path / "sensors.pt", {"seed": 1})
    train_set, _ = training_datasets(world, "train", "", model_cfg)
    common = dict(agent="mojito", preset="tiny", model=MODEL, batch_size=4, max_steps=2, warmup_steps=1, lr=1e-9,
                  min_lr=0.0, checkpoint_every=2, eval_every=0, device="cpu", weight_decay=0.0)
    runs = {}
    for name, init in (("pretrained", str(path)), ("scratch", "")):
        result = train(TrainConfig(**common, init_sensors=init, out=str(tmp_path / name)), train_set,
                       collate_fn=collate, progress=False)
        runs[name] = dict(load_checkpoint_model(str(result.checkpoint)).named_parameters())
    saved = read_sensor_encoders(path)["tensors"]
    qkv = "layers.0.image.attn.qkv.weight"
    torch.testing.assert_close(runs["pretrained"][qkv], saved[qkv].float(), atol=1e-6, rtol=0)
    assert not torch.allclose(runs["scratch"][qkv], saved[qkv].float(), atol=1e-3)
    own = "layers.0.action.attn.qkv.weight"  # the planner's own part starts as it would without the file
    torch.testing.assert_close(runs["pretrained"][own], runs["scratch"][own])
    with pytest.raises(ValueError, match="has none"):
        TrainConfig(agent="ego_mlp", init_sensors=str(path)).validate()
