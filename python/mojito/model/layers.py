"""Building blocks of MOJITO: the DINOv3 and EVA02 branch blocks, the Uni3D pillar encoder, the DiT action
block, Modal Joint Attention and the DiT final layer.

Module and parameter names follow the official checkpoints where a pretrained counterpart exists (DINOv3
`blocks.i.*`, Uni3D `point_encoder.*`), so the loaders in `weights.py` are plain name maps.
References (read for facts, not copied): facebookresearch/dinov3, baaivision/Uni3D, timm `eva.py`,
facebookresearch/DiT `models.py`, and the authors' `Trimodal_SA.py` (see docs/model.md).

One file of about 460 lines, in four sections (image branch, LiDAR branch, action branch, joint attention),
because a block of MOJITO is read across all four at once, in the order the authors' code runs them.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    """adaLN modulation of (B, T, C) tokens by per-sample (B, C) shift and scale."""
    return x * (1 + scale[:, None]) + shift[:, None]


class DropPath(nn.Module):
    """Stochastic depth per sample (DINOv3 uses a batch-subset variant; same expectation)."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p

    def forward(self, x: Tensor) -> Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = x.new_empty(x.shape[0], *([1] * (x.dim() - 1))).bernoulli_(1 - self.p)
        return x * keep / (1 - self.p)


class RMSNorm(nn.Module):
    """RMSNorm over the last dim, statistics in float32 (Wan-style q/k norm of the joint attention)."""

    def __init__(self, dim: int, eps: float = 1e-6) -> None:
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(dim))

    def forward(self, x: Tensor) -> Tensor:
        xf = x.float()
        return (xf * torch.rsqrt(xf.pow(2).mean(-1, keepdim=True) + self.eps)).type_as(x) * self.weight


# --------------------------------------------------------------------------------------------------------
# Image branch: DINOv3 ViT-S+/16 (patch embed, 2-D RoPE, masked k-bias attention, SwiGLU, LayerScale)
# --------------------------------------------------------------------------------------------------------

class PatchEmbed(nn.Module):
    """Conv patch embedding: (B, 3, H, W) -> (B, H/p * W/p, C), row-major patches."""

    def __init__(self, patch: int, dim: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=patch, stride=patch)

    def forward(self, x: Tensor) -> Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


def rope_periods(head_dim: int, base: float = 100.0) -> Tensor:
    """DINOv3 RoPE periods base^(i / (head_dim/4)), i = 0 .. head_dim/4 - 1."""
    n = head_dim // 4
    return base ** (torch.arange(n, dtype=torch.float32) / n)


def rope_cos_sin(periods: Tensor, rows: int, cols: int, rescale: float = 1.0) -> tuple[Tensor, Tensor]:
    """cos and sin tables (rows*cols, head_dim) of DINOv3's axial RoPE on a patch grid.

    Coordinates are patch centres normalised per axis to [-1, 1] ("separate"), optionally multiplied by a
    rescale factor (train-time augmentation); angles 2*pi*coord/period, [row freqs | col freqs] tiled twice,
    for the rotate-half convention.
    """
    dev = periods.device
    ch = (torch.arange(rows, device=dev, dtype=torch.float32) + 0.5) / rows * 2 - 1
    cw = (torch.arange(cols, device=dev, dtype=torch.float32) + 0.5) / cols * 2 - 1
    coords = torch.stack(torch.meshgrid(ch, cw, indexing="ij"), dim=-1).flatten(0, 1) * rescale  # (HW, 2)
    angles = 2 * math.pi * coords[:, :, None] / periods[None, None, :]  # (HW, 2, D/4)
    angles = angles.flatten(1).tile(2)  # (HW, D)
    return angles.cos(), angles.sin()


def apply_rope(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate-half RoPE on (B, h, T, D) in float32, cast back to x's dtype."""
    xf = x.float()
    x1, x2 = xf.chunk(2, dim=-1)
    return (xf * cos + torch.cat([-x2, x1], dim=-1) * sin).type_as(x)


class BranchAttention(nn.Module):
    """Fused-qkv self-attention with q and v biases and no k bias (DINOv3's masked k-bias == EVA02's layout)."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=False)
        self.q_bias = nn.Parameter(torch.zeros(dim))
        self.v_bias = nn.Parameter(torch.zeros(dim))
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor, rope: tuple[Tensor, Tensor] | None = None, mask: Tensor | None = None) -> Tensor:
        B, T, C = x.shape
        bias = torch.cat([self.q_bias, torch.zeros_like(self.q_bias), self.v_bias])
        qkv = F.linear(x, self.qkv.weight, bias).view(B, T, 3, self.heads, C // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)  # each (B, h, T, D)
        if rope is not None:
            q, k = apply_rope(q, *rope), apply_rope(k, *rope)
        x = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)  # (B, h, T, D)
        return self.proj(x.transpose(1, 2).reshape(B, T, C))


class LayerScale(nn.Module):
    def __init__(self, dim: int, init: float) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), init))

    def forward(self, x: Tensor) -> Tensor:
        return x * self.gamma


class SwiGLU(nn.Module):
    """DINOv3 FFN: w3(silu(w1 x) * w2 x)."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.w1, self.w2, self.w3 = nn.Linear(dim, hidden), nn.Linear(dim, hidden), nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.w3(F.silu(self.w1(x)) * self.w2(x))


class DinoBlock(nn.Module):
    """DINOv3 ViT block: pre-LN (eps 1e-5) attention and SwiGLU, each with LayerScale."""

    def __init__(self, dim: int, heads: int, hidden: int, layerscale: float, drop_path: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-5)
        self.attn = BranchAttention(dim, heads)
        self.ls1 = LayerScale(dim, layerscale)
        self.norm2 = nn.LayerNorm(dim, eps=1e-5)
        self.mlp = SwiGLU(dim, hidden)
        self.ls2 = LayerScale(dim, layerscale)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: Tensor, rope: tuple[Tensor, Tensor]) -> Tensor:
        x = x + self.drop_path(self.ls1(self.attn(self.norm1(x), rope=rope)))
        return x + self.drop_path(self.ls2(self.mlp(self.norm2(x))))


# --------------------------------------------------------------------------------------------------------
# LiDAR branch: Uni3D mini-PointNet + centre MLP, EVA02-S blocks
# --------------------------------------------------------------------------------------------------------

class GluMlp(nn.Module):
    """EVA02 packed SwiGLU: fc1 -> [gate | value], fc2(silu(gate) * value)."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, 2 * hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        gate, value = self.fc1(x).chunk(2, dim=-1)
        return self.fc2(F.silu(gate) * value)


class EvaBlock(nn.Module):
    """EVA02-S block as Uni3D runs it: pre-LN (eps 1e-6), no RoPE, no LayerScale."""

    def __init__(self, dim: int, heads: int, hidden: int, drop_path: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = BranchAttention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = GluMlp(dim, hidden)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        x = x + self.drop_path(self.attn(self.norm1(x), mask=mask))
        return x + self.drop_path(self.mlp(self.norm2(x)))


class MiniPointNet(nn.Module):
    """Uni3D group encoder: shared point MLP, max-pool, concat global, MLP, max-pool: (V, N, F) -> (V, C).

    The parameters are Uni3D's (1x1 Conv1d + BatchNorm1d, so its checkpoints load as they are), but the
    forward runs point-major as matrix products: a 1x1 convolution is a Linear over channels, and BatchNorm1d
    over (V*N, C) normalises with the same per-channel statistics as over (V, C, N). The concatenated global
    feature is constant along a pillar, so its half of the second layer runs once per pillar instead of once
    per point. Max-pooling with `max` (as Uni3D), whose backward scatters to the arg-max, not `amax`, whose
    backward compares every point with the maximum. Together faster on a CPU than the channel-major
    convolutions (forward + backward; benchmarks/RESULTS.md), for the same function.
    """

    def __init__(self, in_dim: int, hidden: int, mid: int, out: int) -> None:
        super().__init__()
        self.first_conv = nn.Sequential(
            nn.Conv1d(in_dim, hidden, 1), nn.BatchNorm1d(hidden), nn.ReLU(inplace=True), nn.Conv1d(hidden, mid, 1))
        self.second_conv = nn.Sequential(
            nn.Conv1d(2 * mid, out, 1), nn.BatchNorm1d(out), nn.ReLU(inplace=True), nn.Conv1d(out, out, 1))

    @staticmethod
    def _norm_relu(bn: nn.Module, x: Tensor) -> Tensor:
        return F.relu(bn(x.reshape(-1, x.shape[-1])).view_as(x))

    def forward(self, points: Tensor) -> Tensor:
        c0, bn0, _, c1 = self.first_conv
        c2, bn2, _, c3 = self.second_conv
        f = F.linear(points, c0.weight[..., 0], c0.bias)  # (V, N, hidden)
        f = F.linear(self._norm_relu(bn0, f), c1.weight[..., 0], c1.bias)  # (V, N, mid)
        mid = f.shape[-1]
        w2 = c2.weight[..., 0]  # (out, 2 mid): [global | point] columns, the order of Uni3D's concat
        g = F.linear(f.max(dim=1).values, w2[:, :mid], c2.bias)  # (V, out), once per pillar
        f = F.linear(f, w2[:, mid:]) + g[:, None, :]  # (V, N, out)
        f = F.linear(self._norm_relu(bn2, f), c3.weight[..., 0], c3.bias)
        return f.max(dim=1).values  # (V, out)


class PillarEmbed(nn.Module):
    """LiDAR tokens: PointNet over each pillar's points -> Linear to width, + centre position MLP."""

    def __init__(self, in_dim: int, dims: tuple[int, int, int], pos_hidden: int, width: int) -> None:
        super().__init__()
        self.encoder = MiniPointNet(in_dim, *dims)
        self.encoder2trans = nn.Linear(dims[2], width)
        self.pos_embed = nn.Sequential(nn.Linear(3, pos_hidden), nn.GELU(), nn.Linear(pos_hidden, width))

    def forward(self, points: Tensor, centers: Tensor, mask: Tensor | None) -> Tensor:
        """points (B, K, N, F), centers (B, K, 3), mask (B, K) or None -> tokens (B, K, C).

        With a mask the PointNet sees only real pillars (so BatchNorm statistics ignore padding); padded
        tokens are zero.
        """
        B, K, N, Fd = points.shape
        if mask is None:
            feat = self.encoder2trans(self.encoder(points.reshape(B * K, N, Fd))).view(B, K, -1)
        else:
            feat = points.new_zeros(B, K, self.encoder2trans.out_features)
            if mask.any():
                feat[mask] = self.encoder2trans(self.encoder(points[mask]))
        tokens = feat + self.pos_embed(centers)
        return tokens if mask is None else tokens.masked_fill(~mask[..., None], 0.0)


# --------------------------------------------------------------------------------------------------------
# Action branch: timestep embedding, DiT block (adaLN-modulated gated self-attention + MLP), final layer
# --------------------------------------------------------------------------------------------------------

class TimestepEmbedder(nn.Module):
    """DiT timestep embedding: 256-d [cos | sin] sinusoid of scale * t, then Linear -> SiLU -> Linear."""

    def __init__(self, dim: int, scale: float, freq_dim: int = 256) -> None:
        super().__init__()
        self.scale, self.freq_dim = scale, freq_dim
        self.mlp = nn.Sequential(nn.Linear(freq_dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, t: Tensor) -> Tensor:
        half = self.freq_dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
        args = (t.float() * self.scale)[:, None] * freqs[None]
        return self.mlp(torch.cat([args.cos(), args.sin()], dim=-1).to(self.mlp[0].weight.dtype))


class Mlp(nn.Module):
    """Linear -> GELU(tanh) -> Linear."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(dim, hidden), nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(F.gelu(self.fc1(x), approximate="tanh"))


class SelfAttention(nn.Module):
    """Plain multi-head self-attention (fused qkv with bias) with attention-weight dropout."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor) -> Tensor:
        B, T, C = x.shape
        q, k, v = self.qkv(x).view(B, T, 3, self.heads, C // self.heads).permute(2, 0, 3, 1, 4)  # (B, h, T, D)
        x = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        return self.proj(x.transpose(1, 2).reshape(B, T, C))


class ActionBlock(nn.Module):
    """The action stream of one layer (Diffusion-Planner DiT block with its cross-attention replaced by the
    joint attention): `forward` = adaLN-gated self-attention + gated MLP before the joint attention,
    `ffn` = the plain pre-LN MLP after it."""

    def __init__(self, dim: int, heads: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = SelfAttention(dim, heads, dropout)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, hidden)
        self.adaLN_modulation = nn.Linear(dim, 6 * dim)  # applied to SiLU(cond)
        self.norm3 = nn.LayerNorm(dim)
        self.mlp2 = Mlp(dim, hidden)

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        shift_msa, scale_msa, gate_msa, shift_mlp, scale_mlp, gate_mlp = \
            self.adaLN_modulation(F.silu(cond)).chunk(6, dim=-1)
        x = x + gate_msa[:, None] * self.attn(modulate(self.norm1(x), shift_msa, scale_msa))
        return x + gate_mlp[:, None] * self.mlp(modulate(self.norm2(x), shift_mlp, scale_mlp))

    def ffn(self, x: Tensor) -> Tensor:
        return x + self.mlp2(self.norm3(x))


class FinalLayer(nn.Module):
    """DiT final layer as the authors extend it: adaLN-modulated LN, then LN -> 2C -> GELU -> LN -> 3."""

    def __init__(self, dim: int, out: int = 3) -> None:
        super().__init__()
        self.norm_final = nn.LayerNorm(dim)
        self.adaLN_modulation = nn.Linear(dim, 2 * dim)
        self.head = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, 2 * dim), nn.GELU(approximate="tanh"),
                                  nn.LayerNorm(2 * dim), nn.Linear(2 * dim, out))

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        shift, scale = self.adaLN_modulation(F.silu(cond)).chunk(2, dim=-1)
        return self.head(modulate(self.norm_final(x), shift, scale))


class BevHead(nn.Module):
    """Auxiliary BEV semantics from the sensor tokens: one learned query per `patch` x `patch` block of the
    raster cross-attends to the `tokens` sensor tokens (pre-LN, residual, then an MLP), and a linear layer
    gives the block's channels x patch x patch logits. Returns (B, channels, H, W). The keys get a learned
    position table: image tokens carry no absolute position of their own (DINOv3 uses RoPE)."""

    def __init__(self, dim: int, heads: int, tokens: int, grid: tuple[int, int], patch: int, channels: int) -> None:
        super().__init__()
        self.blocks = (grid[0] // patch, grid[1] // patch)
        self.patch, self.channels = patch, channels
        self.queries = nn.Parameter(torch.zeros(1, self.blocks[0] * self.blocks[1], dim))
        self.key_pos = nn.Parameter(torch.zeros(1, tokens, dim))
        self.norm_q, self.norm_kv, self.norm_mlp = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.mlp = Mlp(dim, 4 * dim)
        self.out = nn.Linear(dim, channels * patch * patch)

    def forward(self, tokens: Tensor, key_valid: Tensor | None = None) -> Tensor:
        B = tokens.shape[0]
        q = self.queries.expand(B, -1, -1)
        kv = self.norm_kv(tokens + self.key_pos)
        pad = None if key_valid is None else ~key_valid
        x = q + self.attn(self.norm_q(q), kv, kv, key_padding_mask=pad, need_weights=False)[0]
        x = x + self.mlp(self.norm_mlp(x))
        (gh, gw), p = self.blocks, self.patch
        logits = self.out(x).view(B, gh, gw, self.channels, p, p)
        return logits.permute(0, 3, 1, 4, 2, 5).reshape(B, self.channels, gh * p, gw * p)


# --------------------------------------------------------------------------------------------------------
# Modal Joint Attention
# --------------------------------------------------------------------------------------------------------

class ModalityProjection(nn.Module):
    """One modality's side of the joint attention: position table, LN, q/k/v, q/k RMSNorm, output proj."""

    def __init__(self, dim: int, tokens: int, with_query: bool) -> None:
        super().__init__()
        self.pos = nn.Parameter(torch.zeros(1, tokens, dim))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.k, self.v = nn.Linear(dim, dim), nn.Linear(dim, dim)
        self.k_norm = RMSNorm(dim)
        # The last layer only needs the action queries; sensor queries and outputs there are not built.
        self.q = nn.Linear(dim, dim) if with_query else None
        self.q_norm = RMSNorm(dim) if with_query else None
        self.o = nn.Linear(dim, dim) if with_query else None

    def project(self, x: Tensor, heads: int, query: bool) -> tuple[Tensor | None, Tensor, Tensor]:
        """(B, T, C) -> q (or None), k, v, each (B, heads, T, C/heads)."""
        B, T, C = x.shape
        x = self.norm(x + self.pos)

        def split(y: Tensor) -> Tensor:
            return y.view(B, T, heads, C // heads).transpose(1, 2)

        q = split(self.q_norm(self.q(x))) if query else None
        return q, split(self.k_norm(self.k(x))), split(self.v(x))


class JointAttention(nn.Module):
    """Modal Joint Attention (the authors' `TrimodalSelfAttention`, cf. SD3's joint block): each modality
    projects its own q/k/v, ONE scaled-dot-product attention runs over the concatenated sequence, each
    modality gets its slice back through its own zero-initialised output projection, added to its input.

    Streams are ordered [image, (lidar,) action]; `query_streams` says which streams are updated.
    """

    def __init__(self, dim: int, heads: int, lengths: list[int], query_streams: list[bool]) -> None:
        super().__init__()
        self.heads = heads
        self.lengths = lengths
        self.mods = nn.ModuleList(ModalityProjection(dim, n, q) for n, q in zip(lengths, query_streams))
        self.record: list[Tensor] | None = None  # set by Mojito.record_attention()

    def kv(self, xs: list[Tensor]) -> tuple[Tensor, Tensor]:
        """Keys and values of the given leading streams, concatenated: (B, h, sum T, D) each."""
        ks, vs = zip(*(m.project(x, self.heads, query=False)[1:] for m, x in zip(self.mods, xs)))
        return torch.cat(ks, dim=2), torch.cat(vs, dim=2)

    def forward(self, xs: list[Tensor], mask: Tensor | None, queries: list[bool]) -> list[Tensor]:
        """xs: one (B, T_m, C) tensor per stream; mask: bool (B or 1, 1, Tq, Tk) or None (True = attend);
        queries: which streams to update (the others only contribute keys and values)."""
        B, _, C = xs[0].shape
        qs, ks, vs = [], [], []
        for m, x, want in zip(self.mods, xs, queries):
            q, k, v = m.project(x, self.heads, query=want)
            ks.append(k)
            vs.append(v)
            if want:
                qs.append(q)
        k, v = torch.cat(ks, dim=2), torch.cat(vs, dim=2)  # (B, h, Tk, D)
        q = torch.cat(qs, dim=2)  # (B, h, Tq, D)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)  # (B, h, Tq, D)
        if self.record is not None and len(xs) == len(self.mods) and queries[-1]:  # action queries present
            self._record(q[:, :, -self.lengths[-1]:], k, mask)
        out = out.transpose(1, 2).reshape(B, q.shape[2], C)  # (B, Tq, C)
        return self._residual(xs, out, queries)

    def forward_action(self, x: Tensor, sensor_k: Tensor, sensor_v: Tensor, mask: Tensor | None) -> Tensor:
        """Action queries over precomputed sensor keys/values plus the action's own: (B, 8, C) -> (B, 8, C)."""
        B, T, C = x.shape
        q, k, v = self.mods[-1].project(x, self.heads, query=True)
        k, v = torch.cat([sensor_k, k], dim=2), torch.cat([sensor_v, v], dim=2)  # (B, h, Tk, D)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)  # (B, h, T, D)
        if self.record is not None:
            self._record(q, k, mask)
        return x + self.mods[-1].o(out.transpose(1, 2).reshape(B, T, C))

    def _residual(self, xs: list[Tensor], out: Tensor, queries: list[bool]) -> list[Tensor]:
        ys, start = [], 0
        for m, x, want in zip(self.mods, xs, queries):
            if want:
                n = x.shape[1]
                ys.append(x + m.o(out[:, start:start + n]))
                start += n
            else:
                ys.append(x)
        return ys

    def _record(self, q_action: Tensor, k: Tensor, mask: Tensor | None) -> None:
        """Store the action-to-image attention, averaged over heads and waypoint queries: (B, T_image)."""
        scores = (q_action.float() @ k.float().transpose(-1, -2)) / math.sqrt(q_action.shape[-1])  # (B,h,8,Tk)
        if mask is not None:
            scores = scores.masked_fill(~mask[:, :, -q_action.shape[2]:], float("-inf"))
        attn = scores.softmax(dim=-1)[..., : self.lengths[0]]  # (B, h, 8, T_image)
        self.record.append(attn.mean(dim=(1, 2)))
