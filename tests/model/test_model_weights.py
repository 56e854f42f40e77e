"""Pretrained-weight loaders and the branch blocks against timm.

Checkpoints are written with the official key layouts (docs/model.md §11.1, §11.2) and loaded with
`load_dinov3` / `load_uni3d`; every tensor is checked. The timm tests build those files from timm's own
`vit_small_plus_patch16_dinov3_qkvb` and `eva02_small_patch14_224` (random weights, nothing downloaded) and
compare our blocks with timm's on the same weights.
"""

from __future__ import annotations

import argparse

import pytest
import torch

from mojito.model import Mojito, MojitoConfig, load_dinov3, load_uni3d
from mojito.model.layers import rope_cos_sin, rope_periods

D = 384


# These ops are small: one intra-op thread avoids OpenMP spin-waits on a shared 2-core machine.
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def small_paper(depth: int = 2, **kw) -> MojitoConfig:
    """Paper widths (checkpoint shapes) with a small input, so building and running it is cheap."""
    return MojitoConfig.preset("paper", depth=depth, image_size=(32, 64), num_pillars=8, points_per_pillar=4, **kw)


def official_dinov3(g: torch.Generator, blocks: int = 12) -> dict[str, torch.Tensor]:
    """A random state dict with exactly the keys and shapes of the official ViT-S+/16 file."""
    r = lambda *s: torch.randn(*s, generator=g) * 0.05  # noqa: E731
    sd = {"cls_token": r(1, 1, D), "storage_tokens": r(1, 4, D), "mask_token": torch.zeros(1, D),
          "patch_embed.proj.weight": r(D, 3, 16, 16), "patch_embed.proj.bias": r(D),
          "rope_embed.periods": 100.0 ** (torch.arange(16) / 16), "norm.weight": 1 + r(D), "norm.bias": r(D)}
    for i in range(blocks):
        p = f"blocks.{i}."
        sd |= {p + "norm1.weight": 1 + r(D), p + "norm1.bias": r(D), p + "attn.qkv.weight": r(3 * D, D),
               p + "attn.qkv.bias": r(3 * D), p + "attn.qkv.bias_mask": torch.cat([torch.ones(D), torch.zeros(D), torch.ones(D)]),
               p + "attn.proj.weight": r(D, D), p + "attn.proj.bias": r(D), p + "ls1.gamma": 0.5 + r(D),
               p + "norm2.weight": 1 + r(D), p + "norm2.bias": r(D), p + "mlp.w1.weight": r(1536, D),
               p + "mlp.w1.bias": r(1536), p + "mlp.w2.weight": r(1536, D), p + "mlp.w2.bias": r(1536),
               p + "mlp.w3.weight": r(D, 1536), p + "mlp.w3.bias": r(D), p + "ls2.gamma": 0.5 + r(D)}
    return sd


def official_uni3d(g: torch.Generator, blocks: int = 12) -> dict[str, torch.Tensor]:
    """A random DeepSpeed-style Uni3D-S checkpoint ({'module': state dict}) with the official keys (fp16)."""
    r = lambda *s: torch.randn(*s, generator=g) * 0.05  # noqa: E731
    p = "point_encoder."
    sd = {"logit_scale": torch.tensor(2.6), p + "cls_token": r(1, 1, D), p + "cls_pos": r(1, 1, D),
          p + "encoder2trans.weight": r(D, 512), p + "encoder2trans.bias": r(D),
          p + "trans2embed.weight": r(1024, D), p + "trans2embed.bias": r(1024),
          p + "pos_embed.0.weight": r(128, 3), p + "pos_embed.0.bias": r(128),
          p + "pos_embed.2.weight": r(D, 128), p + "pos_embed.2.bias": r(D),
          p + "visual.cls_token": r(1, 1, D), p + "visual.pos_embed": r(1, 257, D),
          p + "visual.patch_embed.proj.weight": r(D, 3, 14, 14), p + "visual.patch_embed.proj.bias": r(D),
          p + "visual.fc_norm.weight": 1 + r(D), p + "visual.fc_norm.bias": r(D)}
    for conv, (cin, hid, cout) in {"first_conv": (6, 128, 256), "second_conv": (512, 512, 512)}.items():
        q = p + f"encoder.{conv}."
        sd |= {q + "0.weight": r(hid, cin, 1), q + "0.bias": r(hid), q + "1.weight": 1 + r(hid),
               q + "1.bias": r(hid), q + "1.running_mean": r(hid), q + "1.running_var": 1 + r(hid).abs(),
               q + "1.num_batches_tracked": torch.tensor(1000), q + "3.weight": r(cout, hid, 1), q + "3.bias": r(cout)}
    for i in range(blocks):
        q = p + f"visual.blocks.{i}."
        sd |= {q + "norm1.weight": 1 + r(D), q + "norm1.bias": r(D), q + "attn.q_bias": r(D), q + "attn.v_bias": r(D),
               q + "attn.qkv.weight": r(3 * D, D), q + "attn.proj.weight": r(D, D), q + "attn.proj.bias": r(D),
               q + "norm2.weight": 1 + r(D), q + "norm2.bias": r(D), q + "mlp.fc1.weight": r(2048, D),
               q + "mlp.fc1.bias": r(2048), q + "mlp.fc2.weight": r(D, 1024), q + "mlp.fc2.bias": r(D)}
    return {"module": {k: (v.half() if v.is_floating_point() else v) for k, v in sd.items()}}


# ------------------------------------------------------------------------------------------ loaders

def test_dinov3_checkpoint_loads_every_tensor_into_the_right_parameter(tmp_path):
    sd = official_dinov3(torch.Generator().manual_seed(0))
    path = tmp_path / "dinov3_vits16plus_pretrain_lvd1689m-4057cbaa.pth"
    torch.save(sd, path)
    model = Mojito(small_paper(depth=2))
    report = load_dinov3(model, path)
    assert set(report.loaded) | set(report.skipped) == set(sd)  # exact accounting
    assert not set(report.loaded) & set(report.skipped)
    assert "blocks.5.mlp.w1.weight" in report.skipped and "cls_token" in report.skipped
    params = dict(model.named_parameters())
    for i in range(2):
        blk, src = f"layers.{i}.image.", f"blocks.{i}."
        assert torch.equal(params[blk + "attn.q_bias"], sd[src + "attn.qkv.bias"][:D])
        assert torch.equal(params[blk + "attn.v_bias"], sd[src + "attn.qkv.bias"][2 * D:])
        for ours, theirs in [("attn.qkv.weight", "attn.qkv.weight"), ("ls1.gamma", "ls1.gamma"),
                             ("mlp.w1.weight", "mlp.w1.weight"), ("mlp.w3.bias", "mlp.w3.bias"),
                             ("norm2.bias", "norm2.bias"), ("ls2.gamma", "ls2.gamma")]:
            assert torch.equal(params[blk + ours], sd[src + theirs])
    assert torch.equal(params["patch_embed.proj.weight"], sd["patch_embed.proj.weight"])
    # a wrapped file ({'teacher': ...} with 'module.' prefixes) loads the same
    torch.save({"teacher": {"module." + k: v for k, v in sd.items()}}, path)
    assert load_dinov3(Mojito(small_paper(depth=2)), path).loaded == report.loaded


def test_dinov3_loader_rejects_bad_files(tmp_path):
    g = torch.Generator().manual_seed(1)
    model = Mojito(small_paper(depth=1))
    cases = {
        "shape": ({"blocks.0.mlp.w1.weight": torch.zeros(1024, D)}, "shape"),
        "unexpected": ({"blocks.0.attn.extra": torch.zeros(3)}, "unexpected key"),
        "mask": ({"blocks.0.attn.qkv.bias_mask": torch.ones(3 * D)}, "k-bias mask"),
    }
    for name, (change, msg) in cases.items():
        sd = official_dinov3(g, blocks=1) | change
        torch.save(sd, tmp_path / f"{name}.pth")
        with pytest.raises(ValueError, match=msg):
            load_dinov3(model, tmp_path / f"{name}.pth")
    sd = official_dinov3(g, blocks=1)
    del sd["blocks.0.ls2.gamma"]
    torch.save(sd, tmp_path / "missing.pth")
    with pytest.raises(ValueError, match="lacks"):
        load_dinov3(model, tmp_path / "missing.pth")
    with pytest.raises(ValueError, match="not found"):
        load_dinov3(model, tmp_path / "nope.pth")
    (tmp_path / "corrupt.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot be read"):
        load_dinov3(model, tmp_path / "corrupt.pth")


def test_uni3d_checkpoint_loads_every_tensor_into_the_right_parameter(tmp_path):
    ckpt = official_uni3d(torch.Generator().manual_seed(2))
    path = tmp_path / "model.pt"
    torch.save(ckpt | {"args": argparse.Namespace(model="create_uni3d")}, path)  # as DeepSpeed saves it
    model = Mojito(small_paper(depth=2))
    report = load_uni3d(model, path)
    sd = ckpt["module"]
    assert set(report.loaded) | {k for k in report.skipped if not k.endswith("]")} == set(sd)
    assert "point_encoder.encoder.first_conv.0.weight[:, 3:6]" in report.skipped
    state = dict(model.named_parameters()) | dict(model.named_buffers())
    p = "point_encoder."
    assert torch.equal(state["lidar_embed.encoder.first_conv.0.weight"],
                       sd[p + "encoder.first_conv.0.weight"][:, :3].float())
    for k in ["encoder.second_conv.1.running_var", "encoder.first_conv.3.weight", "pos_embed.2.weight",
              "encoder2trans.bias", "encoder.second_conv.1.num_batches_tracked"]:
        assert torch.equal(state["lidar_embed." + k], sd[p + k].to(state["lidar_embed." + k].dtype))
    for i in range(2):
        for k in ["attn.q_bias", "attn.v_bias", "attn.qkv.weight", "mlp.fc1.weight", "norm2.weight"]:
            assert torch.equal(state[f"layers.{i}.lidar.{k}"], sd[f"{p}visual.blocks.{i}.{k}"].float())
    assert "point_encoder.visual.blocks.7.mlp.fc2.bias" in report.skipped
    # a wrong width anywhere else is an error
    ckpt["module"][p + "encoder2trans.weight"] = torch.zeros(D, 256)
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match="shape"):
        load_uni3d(model, path)
    with pytest.raises(ValueError, match="camera-only"):
        load_uni3d(Mojito(small_paper(modalities=("camera",))), path)


# ------------------------------------------------------------------------------------------ against timm

def import_timm():
    """timm, or skip (conftest.py makes PyPI's torchvision importable beside the CPU torch first)."""
    try:
        import timm
    except Exception as e:
        pytest.skip(f"timm is not importable: {e}")
    return timm


def randomize_(module: torch.nn.Module, g: torch.Generator) -> None:
    """Non-trivial weights: every tensor perturbed (biases, LayerScale and norms included)."""
    with torch.no_grad():
        for name, p in module.named_parameters():
            if "gamma" in name:
                p.copy_(0.5 + 0.2 * torch.randn(p.shape, generator=g))
            elif "norm" in name and name.endswith("weight"):
                p.copy_(1 + 0.1 * torch.randn(p.shape, generator=g))
            else:
                p.copy_(0.05 * torch.randn(p.shape, generator=g))


def test_image_blocks_match_timm_dinov3(tmp_path):
    timm = import_timm()
    g = torch.Generator().manual_seed(3)
    ref = timm.create_model("vit_small_plus_patch16_dinov3_qkvb", pretrained=False, dynamic_img_size=True).eval()
    randomize_(ref, g)
    # timm -> the official file layout (the inverse of timm's checkpoint filter), then our loader
    t = ref.state_dict()
    sd = {"cls_token": t["cls_token"], "storage_tokens": t["reg_token"], "mask_token": torch.zeros(1, D),
          "patch_embed.proj.weight": t["patch_embed.proj.weight"], "patch_embed.proj.bias": t["patch_embed.proj.bias"],
          "rope_embed.periods": 100.0 ** (torch.arange(16) / 16), "norm.weight": t["norm.weight"], "norm.bias": t["norm.bias"]}
    depth = 4
    for i in range(12):
        p = f"blocks.{i}."
        for a, b in [("norm1.weight", "norm1.weight"), ("norm1.bias", "norm1.bias"), ("attn.qkv.weight", "attn.qkv.weight"),
                     ("attn.proj.weight", "attn.proj.weight"), ("attn.proj.bias", "attn.proj.bias"), ("ls1.gamma", "gamma_1"),
                     ("norm2.weight", "norm2.weight"), ("norm2.bias", "norm2.bias"), ("mlp.w1.weight", "mlp.fc1_g.weight"),
                     ("mlp.w1.bias", "mlp.fc1_g.bias"), ("mlp.w2.weight", "mlp.fc1_x.weight"), ("mlp.w2.bias", "mlp.fc1_x.bias"),
                     ("mlp.w3.weight", "mlp.fc2.weight"), ("mlp.w3.bias", "mlp.fc2.bias"), ("ls2.gamma", "gamma_2")]:
            sd[p + a] = t[p + b]
        sd[p + "attn.qkv.bias"] = torch.cat([t[p + "attn.q_bias"], torch.randn(D, generator=g), t[p + "attn.v_bias"]])
        sd[p + "attn.qkv.bias_mask"] = torch.cat([torch.ones(D), torch.zeros(D), torch.ones(D)])
    torch.save(sd, tmp_path / "dinov3.pth")
    cfg = MojitoConfig.preset("paper", depth=depth, image_size=(64, 256), num_pillars=8, points_per_pillar=4)
    model = Mojito(cfg).eval()
    load_dinov3(model, tmp_path / "dinov3.pth")

    image = torch.randn(2, 3, 64, 256, generator=g)
    rows, cols = cfg.grid  # a non-square 4 x 16 grid
    with torch.no_grad():
        x_ref = ref.patch_embed(image).flatten(1, 2)  # (B, HW, C) from timm's (B, H, W, C)
        x = model.patch_embed(image)
        assert (x - x_ref).abs().max() <= 1e-5
        rope_ref = ref.rope.get_embed(shape=[rows, cols])
        rope = rope_cos_sin(rope_periods(64), rows, cols)
        for i in range(depth):
            blk = ref.blocks[i]
            blk.attn.num_prefix_tokens = 0  # standalone on patch tokens, as MOJITO runs them
            x_ref = blk(x_ref, rope=rope_ref)
            x = model.layers[i].image(x, rope)
            diff = (x - x_ref).abs().max().item()
            assert diff <= 1e-5, f"block {i}: max abs diff {diff}"
    assert x.abs().max() > 1.0  # the blocks did work (not an identity comparison)


def test_lidar_blocks_match_timm_eva02(tmp_path):
    timm = import_timm()
    g = torch.Generator().manual_seed(4)
    ref = timm.create_model("eva02_small_patch14_224", pretrained=False, num_classes=0).eval()
    randomize_(ref, g)
    ckpt = official_uni3d(g)
    for k, v in ref.state_dict().items():  # timm's EVA tensors under Uni3D's prefix, in fp32
        if k.startswith("blocks."):
            ckpt["module"]["point_encoder.visual." + k] = v.clone()
    torch.save(ckpt, tmp_path / "uni3d.pt")
    depth = 3
    model = Mojito(small_paper(depth=depth)).eval()
    load_uni3d(model, tmp_path / "uni3d.pt")
    x = torch.randn(2, 40, D, generator=g)
    valid = torch.rand(2, 40, generator=g) > 0.3
    with torch.no_grad():
        for mask in (None, valid[:, None, None, :]):
            a, b = x, x
            for i in range(depth):
                a = ref.blocks[i](a, attn_mask=mask)
                b = model.layers[i].lidar(b, mask)
                diff = (a - b).abs().max().item()
                assert diff <= 1e-5, f"block {i}, mask {mask is not None}: max abs diff {diff}"
            assert (b - x).abs().max() > 0.1
