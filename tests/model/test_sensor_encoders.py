"""MOJITO's own pretrained sensor encoders: which tensors they are, the file round trip, and every refusal."""

from __future__ import annotations

import os

import pytest
import torch

from mojito.model import Mojito, MojitoConfig
from mojito.model.weights import (SENSOR_ENCODERS_FORMAT, load_sensor_encoders, read_sensor_encoders,
                                  save_sensor_encoders, sensor_tensor_names)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(**kw) -> Mojito:
    return Mojito(MojitoConfig.preset("tiny", **{"depth": 2, **kw}))


def tensors(model: Mojito) -> dict[str, torch.Tensor]:
    return dict(model.named_parameters()) | dict(model.named_buffers())


def test_sensor_tensors_are_the_image_and_lidar_streams_only():
    names = sensor_tensor_names(tiny(bev_weight=1.0))
    assert any(n.startswith("patch_embed.") for n in names) and any(n.startswith("lidar_embed.") for n in names)
    assert any(".image." in n for n in names) and any(".lidar." in n for n in names)
    assert any(n.startswith("bev_head.") for n in names)
    joint = {n.split(".")[4] for n in names if ".joint." in n}
    assert joint == {"0", "1"}  # the image and LiDAR projections; the action stream's (2) is the planner's own
    planner = ("traj_proj", "traj_pos_embed", "t_embed", "status_embed", "final")
    assert not [n for n in names if ".action." in n or n.split(".")[0] in planner]
    camera_only = sensor_tensor_names(tiny(modalities=("camera",)))
    assert {n.split(".")[4] for n in camera_only if ".joint." in n} == {"0"}
    assert not [n for n in camera_only if "lidar" in n]


def test_round_trip_copies_the_encoders_and_nothing_else(tmp_path):
    torch.manual_seed(0)
    source = tiny(bev_weight=1.0)
    with torch.no_grad():  # the action stream's zero-initialised gates would hide a wrong copy
        for p in source.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    path = save_sensor_encoders(source, tmp_path / "s.pt", {"seed": 5})
    torch.manual_seed(1)
    target = tiny()  # no BEV head
    before = {k: v.clone() for k, v in tensors(target).items()}
    report = load_sensor_encoders(target, path)
    src, dst = tensors(source), tensors(target)
    names = set(sensor_tensor_names(target))
    for name, value in dst.items():
        if name in names:
            expected = src[name].half().float() if src[name].is_floating_point() else src[name]
            torch.testing.assert_close(value, expected, rtol=0, atol=0)
        else:
            assert torch.equal(value, before[name]), name
    assert set(report.loaded) == names and all(k.startswith("bev_head.") for k in report.skipped)
    obj = read_sensor_encoders(path)
    assert obj["about"] == {"seed": 5} and obj["config"]["depth"] == 2 and obj["format"] == SENSOR_ENCODERS_FORMAT
    assert all(t.dtype == (torch.float16 if t.is_floating_point() else src[k].dtype) for k, t in obj["tensors"].items())


def test_refusals(tmp_path):
    model = tiny()
    path = save_sensor_encoders(model, tmp_path / "s.pt", {})
    with pytest.raises(ValueError, match="never overwritten"):
        save_sensor_encoders(model, path, {})
    with pytest.raises(ValueError, match="width"):
        load_sensor_encoders(Mojito(MojitoConfig.preset("tiny", depth=2, width=64, heads=2, joint_heads=4,
                                                        action_heads=4)), path)
    with pytest.raises(ValueError, match="not a sensor-encoder tensor"):
        load_sensor_encoders(tiny(modalities=("camera",)), path)
    deeper = tiny(depth=3)
    with pytest.raises(ValueError, match="lacks"):
        load_sensor_encoders(deeper, path)
    with pytest.raises(ValueError, match="not found"):
        load_sensor_encoders(model, tmp_path / "missing.pt")
    other = tmp_path / "other.pt"
    torch.save({"model": {}}, other)
    with pytest.raises(ValueError, match="not a MOJITO sensor-encoder file"):
        load_sensor_encoders(model, other)
    obj = read_sensor_encoders(path)
    name = next(iter(obj["tensors"]))
    obj["tensors"][name] = torch.full_like(obj["tensors"][name], float("nan"))
    torch.save(obj, tmp_path / "nan.pt")
    with pytest.raises(ValueError, match="NaN"):
        load_sensor_encoders(model, tmp_path / "nan.pt")


class _RunsCode:
    def __reduce__(self):
        return (os.system, ("touch ran",))


def test_a_file_that_would_run_code_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    torch.save({"format": SENSOR_ENCODERS_FORMAT, "payload": _RunsCode()}, tmp_path / "evil.pt")
    with pytest.raises(ValueError, match="cannot be read"):
        read_sensor_encoders(tmp_path / "evil.pt")
    assert not (tmp_path / "ran").exists()
