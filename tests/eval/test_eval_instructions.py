"""`mojito plan`: commands injected into the status, the same noise per command, and command following of a
model trained on the synthetic world; the CLI end to end; the demo report's section."""

import re

import numpy as np
import pytest
import torch
from mojito.agents import load_checkpoint_model
from mojito.cli.main import main
from mojito.data.dataset import collate
from mojito.instruct import command_vector
from mojito.model import Mojito, MojitoConfig, example_batch
from mojito.eval.instructions import command_following, plan_commands, with_commands
from mojito.training import TrainConfig, train
from mojito.data.split import Split
from mojito.synth import WorldConfig, WorldSpec, synthesize_world

MICRO = dict(depth=2, width=32, heads=2, joint_heads=2, action_heads=2, image_size=(32, 128), num_pillars=32,
             points_per_pillar=8, pointnet_dims=(16, 16, 32), lidar_pos_hidden=16)
WORLD = WorldSpec(train_logs=3, val_logs=1, test_logs=1, seed=0, world=WorldConfig(num_frames=34))  # as in experiments/test_experiments_studies.py


def _item(cfg, seed=0):
    batch = example_batch(cfg, 1, generator=torch.Generator().manual_seed(seed))
    return {k: v[0] for k, v in batch.items() if k != "target"}


def test_with_commands_replaces_only_the_command():
    cfg = MojitoConfig.preset("tiny", **MICRO)
    item = _item(cfg)
    cmds = np.stack([command_vector("left"), command_vector("slight_right")])
    batch = with_commands(item, cmds)
    assert batch["status"].shape == (2, 8) and batch["image"].shape == (2, 3, 32, 128)
    assert torch.equal(batch["status"][:, :4], torch.tensor(cmds))
    assert torch.equal(batch["status"][:, 4:], item["status"][4:].expand(2, 4))  # velocity, acceleration kept
    assert torch.equal(item["status"], _item(cfg)["status"])  # the input is not modified
    with pytest.raises(ValueError, match=r"\(C, 4\)"):
        with_commands(item, np.ones((2, 3)))


def test_commands_share_the_noise_and_change_the_plan():
    torch.manual_seed(0)
    model = Mojito(MojitoConfig.preset("tiny", **MICRO, adaln_zero=False))  # non-zero init: commands matter
    item = _item(model.config)
    left, right = command_vector("left"), command_vector("right")
    plans = plan_commands(model, item, np.stack([left, left, right]), num_samples=2, seed=3)
    assert plans.shape == (3, 2, 8, 3)
    np.testing.assert_array_equal(plans[0], plans[1])  # same command, same noise: the same plans
    assert not np.allclose(plans[0], plans[2])
    assert not np.allclose(plans[0, 0], plans[0, 1])  # the samples of one command differ
    np.testing.assert_array_equal(plans, plan_commands(model, item, np.stack([left, left, right]), num_samples=2,
                                                       seed=3))  # reproducible


class HindsightCommands(torch.utils.data.Dataset):
    """Training items whose command is the expert's own turn (endpoint > 2 m left / right, else straight).

    The synthetic logs carry few recorded turn commands, too few for a 30-second training to learn the command
    input; labelling each scene by where the expert went teaches it quickly, and the test then checks the whole
    path from instruction to plan on held-out junction scenes."""

    def __init__(self, base) -> None:
        self.base = base

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict:
        item = dict(self.base[i])
        y = float(item["target"][-1, 1])
        name = "left" if y > 2.0 else "right" if y < -2.0 else "straight"
        item["status"] = item["status"].clone()
        item["status"][:4] = torch.from_numpy(command_vector(name))
        return item


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(world root, checkpoint) of a micro MOJITO trained on the test world's train split."""
    world = synthesize_world(tmp_path_factory.getbasetemp() / "capabilities_world", WORLD, progress=False)
    cfg = MojitoConfig.preset("tiny", **MICRO)
    data = HindsightCommands(Split(world, "train").features(cfg, progress=False))
    out = tmp_path_factory.mktemp("plan_model")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run = train(TrainConfig(agent="mojito", preset="tiny", model={k: list(v) if isinstance(v, tuple) else v
                                                                      for k, v in MICRO.items()},
                                batch_size=16, lr=2e-3, min_lr=1e-4, warmup_steps=10, max_steps=300,
                                checkpoint_every=300, eval_every=0, out=str(out), device="cpu"),
                    data, None, collate_fn=collate, progress=False)
    finally:
        torch.set_num_threads(threads)
    return world, run.checkpoint


def test_left_and_right_move_the_endpoint_at_junctions(trained):
    world, ckpt = trained
    model = load_checkpoint_model(str(ckpt))
    test = Split(world, "test")
    junctions = test.junction_tokens()
    assert len(junctions) >= 3
    result = command_following(model, test.features(model.config, junctions, progress=False), num_samples=2)
    assert result.tokens == junctions
    assert result.ordered >= 0.8, result.summary()
    assert np.mean(result.y_left) > np.mean(result.y_right) + 1.0


def test_plan_cli_prints_and_plots(trained, tmp_path, capsys):
    world, ckpt = trained
    fig = tmp_path / "plan.png"
    assert main(["plan", "--checkpoint", str(ckpt), "--data", str(world), "--instruction", "don't turn left, turn right",
                 "--instruction", "hang a left", "--samples", "2", "--method", "keyword", "--out", str(fig)]) == 0
    out = capsys.readouterr().out
    assert "-> right [0.0, 0.0, 1.0, 0.0] (keyword" in out and "ruled out left" in out
    assert "-> left [1.0, 0.0, 0.0, 0.0]" in out and out.count("PDMS of the samples:") == 2
    assert fig.stat().st_size > 10_000


def test_demo_report_section(trained, tmp_path):
    from mojito.report.qualitative import REPORT_MARKER, capabilities_report

    world, ckpt = trained
    (tmp_path / "study" / "ablation").mkdir(parents=True)
    (tmp_path / "study" / "ablation" / "table.md").write_text("### Ablation (paper Table 5)\n| ID |\n")
    # the val split: the expert of the test split's one log does not reach its junction within 4 s
    text = capabilities_report(tmp_path, world, ckpt, split="val", num_samples=3, scenes=2, exit_scenes=4)
    assert text.startswith(REPORT_MARKER) and "### Ablation (paper Table 5)" in text
    for name in ("instructions.png", "samples.png", "samples_unknown.png", "instruction_fan.png", "attention.png"):
        assert f"]({name})" in text and (tmp_path / name).stat().st_size > 10_000
    assert "junction scenes of the `val` split" in text
    # the exits: both figures of the same scenes, the two measures and their bars, the scenes capped
    assert text.index("](samples.png)") < text.index("](samples_unknown.png)")
    assert re.search(r"Over 4 junction scenes of the `val` split \(at most 4 are measured", text)
    assert re.search(r"Command withheld: the samples reach at least two distinct legal exits in \*\*\d+ %\*\* of "
                     r"the scenes \(the bar: ≥ 2 distinct legal exits in ≥ 50 % of the scenes\)", text)
    assert re.search(r"Recorded command: \*\*\d+ %\*\* of the 12 samples under a left, straight or right command "
                     r"take that exit legally \(the bar: ≥ 90 %; the expert's own future does in \d+ %", text)


def test_the_report_says_when_no_scene_reaches_a_junction(tmp_path):
    from mojito.report.qualitative import exits_section

    lines = exits_section(None, None, [], tmp_path, None, "test", 8, 0, 48)
    assert "no scene" in lines[0].lower() and "`test` split" in lines[0] and "not measured" in lines[0]
    assert not list(tmp_path.iterdir())  # no figure drawn


def test_viz_report_adds_the_section_once(trained, tmp_path):
    import shutil

    from mojito.report.qualitative import REPORT_MARKER

    world, ckpt = trained
    run = tmp_path / "demo"
    (run / "mojito").mkdir(parents=True)
    shutil.copy(ckpt, run / "mojito" / "checkpoint.pt")
    (run / "world").symlink_to(world)
    (run / "report.md").write_text("# mojito demo report\n\nthe demo's tables\n")
    for _ in range(2):  # a second run replaces the section instead of appending another
        assert main(["viz", "report", "--run", str(run)]) == 0
    text = (run / "report.md").read_text()
    assert text.startswith("# mojito demo report\n\nthe demo's tables\n\n") and text.count(REPORT_MARKER) == 1
    with pytest.raises(ValueError, match="run `mojito demo"):
        main(["viz", "report", "--run", str(tmp_path / "nothing")])
