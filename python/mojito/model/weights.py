"""Loaders for the official DINOv3 ViT-S+/16 and Uni3D-S checkpoint files, with exact key accounting.

Every tensor of the file is either loaded (listed with its destination) or skipped with the reason; a
missing tensor the model needs, an unknown key or a shape mismatch is an error -- except Uni3D's 6-channel
first PointNet conv, of which the xyz input channels are loaded into our 3-channel conv (the documented
mismatch, docs/model.md §11.3, §11.4). Key names and shapes: docs/model.md §11.1, §11.2.
Nothing is downloaded: pass the path of a file you have.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from torch import Tensor

from .mojito import Mojito
from .layers import rope_periods


@dataclass
class LoadReport:
    """What a loader did: file key -> model parameter name(s) loaded, and file key -> reason skipped."""

    loaded: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)

    def __str__(self) -> str:
        lines = [f"loaded {len(self.loaded)} tensors, skipped {len(self.skipped)}"]
        lines += [f"  skipped {k}: {why}" for k, why in sorted(self.skipped.items())]
        return "\n".join(lines)


def _read_state_dict(path: str | Path, wrappers: tuple[str, ...]) -> dict[str, Tensor]:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint file not found: {path}")
    try:
        # DeepSpeed files (Uni3D) may also pickle their argparse Namespace: allow exactly that, nothing else
        with torch.serialization.safe_globals([argparse.Namespace]):
            obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise ValueError(f"{path}: cannot be read as a torch checkpoint of tensors ({type(e).__name__}: "
                         f"{str(e).splitlines()[0][:200]})") from e
    for key in wrappers:
        if isinstance(obj, dict) and key in obj and isinstance(obj[key], dict):
            obj = obj[key]
            break
    if not isinstance(obj, dict) or not all(isinstance(v, Tensor) for v in obj.values()):
        raise ValueError(f"{path}: not a state dict of tensors (wrappers tried: {wrappers})")
    return {k.removeprefix("module."): v for k, v in obj.items()}


class _Loader:
    """Copies tensors into a model's parameters and buffers, checking shapes, and records every key."""

    def __init__(self, model: Mojito, source: str) -> None:
        self.params = dict(model.named_parameters()) | dict(model.named_buffers())
        self.report = LoadReport()
        self.source = source

    def copy(self, key: str, value: Tensor, dest: str) -> None:
        if dest not in self.params:
            raise ValueError(f"{self.source}: model has no tensor {dest!r} for checkpoint key {key!r}")
        target = self.params[dest]
        if tuple(value.shape) != tuple(target.shape):
            raise ValueError(f"{self.source}: {key} has shape {tuple(value.shape)} but {dest} expects "
                             f"{tuple(target.shape)}")
        with torch.no_grad():
            target.copy_(value.to(target.dtype))
        prev = self.report.loaded.get(key)
        self.report.loaded[key] = dest if prev is None else f"{prev}, {dest}"

    def skip(self, key: str, reason: str) -> None:
        self.report.skipped[key] = reason

    def check_complete(self, expected: list[str]) -> None:
        loaded = {d for v in self.report.loaded.values() for d in v.split(", ")}
        missing = [n for n in expected if n not in loaded]
        if missing:
            raise ValueError(f"{self.source}: checkpoint lacks {len(missing)} tensor(s) the model needs, "
                             f"e.g. {missing[:5]}")


# -------------------------------------------------------------------------------------------------- DINOv3

_DINO_BLOCK = {
    "norm1.weight": "norm1.weight", "norm1.bias": "norm1.bias",
    "attn.qkv.weight": "attn.qkv.weight", "attn.proj.weight": "attn.proj.weight", "attn.proj.bias": "attn.proj.bias",
    "ls1.gamma": "ls1.gamma", "norm2.weight": "norm2.weight", "norm2.bias": "norm2.bias",
    "mlp.w1.weight": "mlp.w1.weight", "mlp.w1.bias": "mlp.w1.bias", "mlp.w2.weight": "mlp.w2.weight",
    "mlp.w2.bias": "mlp.w2.bias", "mlp.w3.weight": "mlp.w3.weight", "mlp.w3.bias": "mlp.w3.bias",
    "ls2.gamma": "ls2.gamma",
}


def load_dinov3(model: Mojito, path: str | Path) -> LoadReport:
    """Load `dinov3_vits16plus_pretrain_lvd1689m-*.pth` into the image branch (patch embed + blocks).

    Blocks beyond the model's depth are skipped (a 3-layer model takes blocks 0..2). The qkv bias is split
    into our q and v biases; its k third is zeroed by the checkpoint's `bias_mask`, which is checked.
    """
    sd = _read_state_dict(path, ("model", "teacher"))
    cfg = model.config
    ld = _Loader(model, f"DINOv3 {Path(path).name}")
    d = cfg.width
    for key, value in sd.items():
        m = re.fullmatch(r"blocks\.(\d+)\.(.+)", key)
        if key.startswith("patch_embed.proj."):
            ld.copy(key, value, key)
        elif key == "rope_embed.periods":
            if value.shape != (d // cfg.heads // 4,) or not torch.allclose(value.float(), rope_periods(d // cfg.heads)):
                raise ValueError(f"DINOv3: rope_embed.periods {value.tolist()} differs from base-100 periods")
            ld.skip(key, "RoPE periods buffer: checked equal to the built-in base-100 periods")
        elif key in ("cls_token", "storage_tokens", "mask_token"):
            ld.skip(key, "MOJITO uses patch tokens only (no CLS / register tokens; mask token is for iBOT)")
        elif key in ("norm.weight", "norm.bias"):
            ld.skip(key, "final norm: MOJITO feeds the raw residual stream of every block onward")
        elif m is None:
            raise ValueError(f"DINOv3: unexpected key {key!r} in the checkpoint")
        else:
            i, rest = int(m.group(1)), m.group(2)
            if i >= cfg.depth:
                ld.skip(key, f"block {i} beyond the model's depth {cfg.depth}")
                continue
            dest = f"layers.{i}.image."
            if rest in _DINO_BLOCK:
                ld.copy(key, value, dest + _DINO_BLOCK[rest])
            elif rest == "attn.qkv.bias":
                if value.shape != (3 * d,):
                    raise ValueError(f"DINOv3: {key} has shape {tuple(value.shape)}, expected ({3 * d},)")
                ld.copy(key, value[:d], dest + "attn.q_bias")
                ld.copy(key, value[2 * d:], dest + "attn.v_bias")
            elif rest == "attn.qkv.bias_mask":
                want = torch.cat([torch.ones(d), torch.zeros(d), torch.ones(d)])
                if value.shape != want.shape or not torch.equal(value.float(), want):
                    raise ValueError(f"DINOv3: {key} is not the [1 | 0 | 1] k-bias mask")
                ld.skip(key, "k-bias mask buffer: checked [1 | 0 | 1]; the model has no k bias")
            else:
                raise ValueError(f"DINOv3: unexpected key {key!r} in the checkpoint")
    names = ["patch_embed.proj.weight", "patch_embed.proj.bias"]
    names += [f"layers.{i}.image.{n}" for i in range(cfg.depth)
              for n in list(_DINO_BLOCK.values()) + ["attn.q_bias", "attn.v_bias"]]
    ld.check_complete(names)
    return ld.report


# -------------------------------------------------------------------------------------------------- Uni3D

_EVA_BLOCK = ("norm1.weight", "norm1.bias", "attn.q_bias", "attn.v_bias", "attn.qkv.weight", "attn.proj.weight",
              "attn.proj.bias", "norm2.weight", "norm2.bias", "mlp.fc1.weight", "mlp.fc1.bias", "mlp.fc2.weight",
              "mlp.fc2.bias")
_UNI3D_UNUSED = {
    "logit_scale": "CLIP logit scale (contrastive pretraining only)",
    "cls_token": "MOJITO has no LiDAR CLS token",
    "cls_pos": "MOJITO has no LiDAR CLS token",
    "trans2embed.weight": "projection into the CLIP embedding space (pretraining only)",
    "trans2embed.bias": "projection into the CLIP embedding space (pretraining only)",
    "visual.cls_token": "EVA image CLS token, unused by Uni3D",
    "visual.pos_embed": "EVA image position table, unused by Uni3D",
    "visual.patch_embed.proj.weight": "EVA image patch embed, unused by Uni3D",
    "visual.patch_embed.proj.bias": "EVA image patch embed, unused by Uni3D",
    "visual.fc_norm.weight": "EVA head norm on the CLS token, unused by MOJITO",
    "visual.fc_norm.bias": "EVA head norm on the CLS token, unused by MOJITO",
    "visual.norm.weight": "EVA final norm, unused by MOJITO",
    "visual.norm.bias": "EVA final norm, unused by MOJITO",
}


def load_uni3d(model: Mojito, path: str | Path) -> LoadReport:
    """Load a Uni3D-S checkpoint (`modelzoo/uni3d-s/model.pt`, DeepSpeed dict with `module`) into the LiDAR
    branch: mini-PointNet, encoder2trans, centre MLP and the EVA02-S blocks.

    The first PointNet conv is (128, 6, 1) in the file (xyz + rgb); with 3 point features its xyz input
    channels are loaded and rgb dropped (our features are (dx, dy, z): offsets as in Uni3D, but absolute z).
    """
    cfg = model.config
    if not cfg.use_lidar:
        raise ValueError("load_uni3d: this model is camera-only (modalities=('camera',)); it has no LiDAR branch")
    sd = _read_state_dict(path, ("module", "model", "state_dict"))
    ld = _Loader(model, f"Uni3D {Path(path).name}")
    for key, value in sd.items():
        k = key.removeprefix("point_encoder.")
        m = re.fullmatch(r"visual\.blocks\.(\d+)\.(.+)", k)
        if k in _UNI3D_UNUSED:
            ld.skip(key, _UNI3D_UNUSED[k])
        elif k == "encoder.first_conv.0.weight" and value.dim() == 3 and value.shape[1] != cfg.point_features:
            if cfg.point_features != 3 or value.shape[1] != 6:
                raise ValueError(f"Uni3D: {key} has {value.shape[1]} input channels; only the documented "
                                 f"6 -> 3 (xyz) case is supported, model has {cfg.point_features} features")
            ld.copy(key, value[:, :3], "lidar_embed." + k)
            ld.report.skipped[key + "[:, 3:6]"] = "rgb input channels of the first PointNet conv (no colour)"
        elif k.startswith(("encoder.", "encoder2trans.", "pos_embed.")):
            ld.copy(key, value, "lidar_embed." + k)
        elif m is not None:
            i, rest = int(m.group(1)), m.group(2)
            if rest not in _EVA_BLOCK:
                raise ValueError(f"Uni3D: unexpected key {key!r} (not an EVA02-S block tensor)")
            if i >= cfg.depth:
                ld.skip(key, f"block {i} beyond the model's depth {cfg.depth}")
            else:
                ld.copy(key, value, f"layers.{i}.lidar.{rest}")
        else:
            raise ValueError(f"Uni3D: unexpected key {key!r} in the checkpoint")
    embed = [n for n, _ in model.lidar_embed.named_parameters()] + \
            [n for n, _ in model.lidar_embed.named_buffers()]
    names = [f"lidar_embed.{n}" for n in embed]
    names += [f"layers.{i}.lidar.{n}" for i in range(cfg.depth) for n in _EVA_BLOCK]
    ld.check_complete(names)
    return ld.report


# ------------------------------------------------------------------------------ MOJITO's own sensor encoders

SENSOR_ENCODERS_FORMAT = "mojito-sensor-encoders/1"


def sensor_tensor_names(model: Mojito) -> list[str]:
    """The model's sensor-encoder tensors: the image and LiDAR streams (embeddings, branch blocks, their
    joint-attention projections) and the BEV head that reads them. The action stream, the status and time
    embeddings and the final layer are not among them: they are what a planner learns from its own data."""
    n_sensor_streams = len(model.config.modalities)
    names = []
    for name, _ in list(model.named_parameters()) + list(model.named_buffers()):
        parts = name.split(".")
        if parts[0] in ("patch_embed", "lidar_embed", "bev_head"):
            names.append(name)
        elif parts[0] == "layers" and parts[2] in ("image", "lidar", "lidar_norm"):
            names.append(name)
        elif parts[0] == "layers" and parts[2] == "joint" and int(parts[4]) < n_sensor_streams:
            names.append(name)
    return names


def _plain(config: object) -> dict[str, object]:
    """A config as plain data (tuples as lists, as a weights-only torch file holds them)."""
    def plain(v):
        return [plain(x) for x in v] if isinstance(v, (tuple, list)) else v
    return {k: plain(v) for k, v in asdict(config).items()}


def save_sensor_encoders(model: Mojito, path: str | Path, about: dict[str, object]) -> Path:
    """Write the model's sensor encoders (floating tensors as float16; `load_sensor_encoders` reads them back)
    with its config and `about` (how they were made: command, seed, data). Never replaces an existing file."""
    path = Path(path)
    if path.exists():
        raise ValueError(f"{path} exists; choose another file (sensor encoders are never overwritten)")
    state = dict(model.named_parameters()) | dict(model.named_buffers())
    tensors = {n: state[n].detach().to("cpu", torch.float16 if state[n].is_floating_point() else state[n].dtype).clone()
               for n in sensor_tensor_names(model)}
    torch.save({"format": SENSOR_ENCODERS_FORMAT, "config": _plain(model.config), "about": dict(about),
                "tensors": tensors}, path)
    return path


def read_sensor_encoders(path: str | Path) -> dict[str, object]:
    """The content of a sensor-encoder file (format, config, about, tensors), checked for its shape."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"sensor-encoder file not found: {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise ValueError(f"{path}: cannot be read as a torch file of tensors ({type(e).__name__}: "
                         f"{str(e).splitlines()[0][:200]})") from e
    if not isinstance(obj, dict) or obj.get("format") != SENSOR_ENCODERS_FORMAT:
        raise ValueError(f"{path}: not a MOJITO sensor-encoder file (format {SENSOR_ENCODERS_FORMAT!r})")
    tensors, config, about = obj.get("tensors"), obj.get("config"), obj.get("about")
    if not (isinstance(tensors, dict) and tensors and all(isinstance(k, str) and isinstance(v, Tensor)
                                                           for k, v in tensors.items())):
        raise ValueError(f"{path}: 'tensors' must be a non-empty dict of name -> tensor")
    if not isinstance(config, dict) or not isinstance(about, dict):
        raise ValueError(f"{path}: 'config' and 'about' must be dicts")
    bad = [k for k, v in tensors.items() if not torch.isfinite(v.float()).all()]
    if bad:
        raise ValueError(f"{path}: tensor(s) with NaN or inf, e.g. {bad[:3]}")
    return obj


def load_sensor_encoders(model: Mojito, path: str | Path) -> LoadReport:
    """Copy pretrained sensor encoders (`save_sensor_encoders`) into `model`, which must have the same sensor
    sizes; every sensor tensor of the model must be in the file, except the BEV head's (a model without one
    skips the file's). The rest of the model keeps its initialisation."""
    obj = read_sensor_encoders(path)
    tensors, saved = obj["tensors"], obj["config"]
    mine = _plain(model.config)
    ld = _Loader(model, str(path))
    wanted = set(sensor_tensor_names(model))
    for key, value in tensors.items():
        if key in wanted:
            if tuple(value.shape) != tuple(ld.params[key].shape):
                differ = sorted(k for k in ("width", "depth", "heads", "joint_heads", "image_size", "patch_size",
                                            "num_pillars", "points_per_pillar", "point_features", "pointnet_dims",
                                            "lidar_pos_hidden", "modalities", "bev_grid", "bev_patch")
                                if saved.get(k) != mine.get(k))
                raise ValueError(f"{path}: {key} has shape {tuple(value.shape)}, the model's "
                                 f"{tuple(ld.params[key].shape)} (config fields that differ: {differ or 'none'})")
            ld.copy(key, value, key)
        elif key.startswith("bev_head."):
            ld.skip(key, "the model has no BEV head (bev_weight 0)")
        else:
            raise ValueError(f"{path}: {key!r} is not a sensor-encoder tensor of this model "
                             f"(modalities {model.config.modalities}, file {saved.get('modalities')})")
    ld.check_complete(sorted(n for n in wanted if not n.startswith("bev_head.")))
    return ld.report
