"""`mojito study`: the paper's table format, row configurations, and a whole ablation run at a micro size."""

import json

import pytest
import torch
from mojito.cli.main import build_parser_for
from mojito.cli.study import study_config
from mojito.experiments.studies import ABLATION, SCALING, StudyConfig, format_table, row_config, run_study
from mojito.data.split import Split
from mojito.synth import WorldConfig, WorldSpec, synthesize_world

# A model small enough that a training step takes ~0.05 s on one core; same structure as tiny otherwise.
MICRO = dict(depth=2, width=32, heads=2, joint_heads=2, action_heads=2, image_size=(32, 128), num_pillars=32,
             points_per_pillar=8, pointnet_dims=(16, 16, 32), lidar_pos_hidden=16)
WORLD = WorldSpec(train_logs=3, val_logs=1, test_logs=1, seed=0, world=WorldConfig(num_frames=34))  # as in eval/test_eval_instructions.py


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return synthesize_world(tmp_path_factory.getbasetemp() / "capabilities_world", WORLD, progress=False)


def _result(i, pdms, params=1000):
    keys = ["v1_no_at_fault_collisions", "v1_drivable_area_compliance", "v1_time_to_collision_within_bound",
            "v1_comfort", "v1_ego_progress", "v1_score"]
    return {"id": i, "name": f"row {i}", "parameters": params, "final_train_loss": 1.0, "train_seconds": 1.0,
            "eval_seconds": 1.0, "scenes": 3, "metrics": {**{k: 0.5 for k in keys}, "v1_score": pdms}}


def test_ablation_table_has_the_papers_columns_and_marks_the_best():
    text = format_table("ablation", [_result(2, 0.861), _result(1, 0.868), _result(4, 0.889), _result(3, 0.857)])
    lines = text.splitlines()
    assert lines[0] == "| ID | Image | LiDAR | Sample | Attn. | NC | DAC | TTC | Comf. | EP | PDMS |"
    assert [ln.split("|")[1].strip() for ln in lines[2:]] == ["1", "2", "3", "4"]  # sorted by ID
    assert lines[2].split("|")[2:6] == [" ✓ ", " ✗ ", " ✗ ", " Self-Attn. "]
    assert lines[3].split("|")[4].strip() == "FPS+KNN" and lines[4].split("|")[5].strip() == "Cross-Attn."
    assert lines[5].rstrip(" |").endswith("**88.9**") and "**" not in lines[2].split("|")[-2]
    assert lines[2].count("**50.0**") == 5  # ties are all best


def test_scaling_table_reports_blocks_and_model_size():
    text = format_table("scaling", [_result(1, 0.8, 33_400_000), _result(4, 0.9, 127_000_000)], markdown=False)
    header, first, last = text.splitlines()
    assert header.split() == ["ID", "Blocks", "Model", "Size", "NC", "DAC", "TTC", "Comf.", "EP", "PDMS"]
    assert first.split()[:3] == ["1", "3", "33.4M"] and last.split()[:3] == ["4", "12", "127.0M"]
    assert last.split()[-1] == "90.0"


def test_rows_configure_the_papers_variants():
    cfgs = {v.id: row_config(StudyConfig(), v) for v in ABLATION}
    assert cfgs[1].modalities == ("camera",) and not cfgs[1].use_lidar
    assert cfgs[2].lidar_tokenizer == "fps_knn" and cfgs[2].joint_attention == "self"
    assert cfgs[3].joint_attention == "cross" and cfgs[3].lidar_tokenizer == "pillar"
    assert (cfgs[4].joint_attention, cfgs[4].lidar_tokenizer, cfgs[4].use_lidar) == ("self", "pillar", True)
    assert [row_config(StudyConfig(study="scaling"), v).depth for v in SCALING] == [3, 6, 9, 12]
    assert row_config(StudyConfig(model={"width": 64, "depth": 1}), SCALING[0]).depth == 3  # the row wins


@pytest.mark.parametrize("bad, match", [(dict(study="sweep"), "study must be"), (dict(rows=(5,)), "no row"),
                                        (dict(steps=0), "steps"), (dict(metric_cache="x"), "needs data")])
def test_bad_study_configs_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        StudyConfig(**bad).validate()


def test_cli_parses_into_a_study_config():
    argv = ["study", "scaling", "--size", "tiny", "--rows", "1,3", "--set", "width=64", "--steps", "7"]
    cfg = study_config(build_parser_for(argv).parse_args(argv))
    assert (cfg.study, cfg.rows, cfg.model, cfg.steps, cfg.size) == ("scaling", (1, 3), {"width": 64}, 7, "tiny")


def test_fps_knn_rows_regroup_the_same_cloud(world):
    split = Split(world, "train")
    token = split.tokens[0]
    pillars = split.features(row_config(StudyConfig(model=MICRO), ABLATION[3]), [token], progress=False)[0]
    groups = split.features(row_config(StudyConfig(model=MICRO), ABLATION[1]), [token], progress=False)[0]
    assert groups["lidar_points"].shape == pillars["lidar_points"].shape == (32, 8, 3)
    assert torch.equal(groups["image"], pillars["image"]) and torch.equal(groups["status"], pillars["status"])
    # FPS centres are cloud points (z of a real return); pillar centres sit on the grid at z = 0
    assert groups["lidar_centers"][:, 2].abs().max() > 0 and pillars["lidar_centers"][:, 2].abs().max() == 0
    # every group's first point is its centre itself (nearest first), so its offset is zero
    assert torch.allclose(groups["lidar_points"][groups["lidar_mask"], 0], torch.zeros(3), atol=1e-6)


def test_ablation_runs_end_to_end_and_resumes(world, tmp_path, capsys):
    cfg = StudyConfig(study="ablation", model=MICRO, out=str(tmp_path), steps=4, batch_size=4, data=str(world),
                      eval_limit=3, device="cpu")
    results = run_study(cfg, progress=False)
    assert [r["id"] for r in results] == [1, 2, 3, 4]
    for r in results:
        assert r["scenes"] == 3 and 0.0 <= r["metrics"]["v1_score"] <= 1.0
        assert (tmp_path / "ablation" / f"row{r['id']}" / "scenes.csv").exists()
    assert results[0]["parameters"] < results[3]["parameters"]  # camera-only has no LiDAR branch
    table = (tmp_path / "ablation" / "table.md").read_text()
    assert table.count("\n| 4 | ✓ | ✓ | Pillar | Self-Attn. |") == 2  # v1 and v2 tables
    assert "| ID | Image | LiDAR | Sample | Attn. | NC | DAC | TTC | Comf. | EP | PDMS |" in capsys.readouterr().out
    ckpt = tmp_path / "ablation" / "row1" / "checkpoint.pt"
    stamp = ckpt.stat().st_mtime_ns
    again = run_study(cfg, progress=False)  # same configuration: every row is reused, nothing retrained
    assert ckpt.stat().st_mtime_ns == stamp
    assert [r["metrics"] for r in again] == [r["metrics"] for r in json.loads(json.dumps(results))]


def test_a_study_trains_under_torchrun_ddp(world, tmp_path):
    import os
    import subprocess
    import sys

    sets = [a for k, v in MICRO.items() for a in ("--set", f"{k}={list(v) if isinstance(v, tuple) else v}")]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "-m", "mojito.cli.main", "study",
           "scaling", "--rows", "1", "--out", str(tmp_path), "--steps", "3", "--batch-size", "4", "--data", str(world),
           "--eval-limit", "2", "--device", "cpu", *sets]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    ckpt = torch.load(tmp_path / "scaling" / "row1" / "checkpoint.pt", map_location="cpu", weights_only=False)
    assert ckpt["world_size"] == 2 and ckpt["step"] == 3
    assert "| 1 | 3 |" in (tmp_path / "scaling" / "table.md").read_text()
