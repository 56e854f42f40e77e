"""MojitoConfig: every size and switch of the MOJITO model, with the `paper` and `tiny` presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

MODALITIES = (("camera", "lidar"), ("camera",))
FREEZE_POLICIES = ("none", "reference", "backbones")
TIME_SAMPLING = ("uniform", "log_snr")

# Trajectory normalisation ranges of the authors' planner (docs/model.md §8.1): x in [-1.2, 55.7] m,
# y in [-20, 26] m, heading in [-2, 1.9] rad are mapped linearly to [-1, 1].
REFERENCE_TRAJ_RANGE = ((-1.2, 55.7), (-20.0, 26.0), (-2.0, 1.9))


@dataclass(frozen=True)
class MojitoConfig:
    """Sizes and switches of the model. Build one with `MojitoConfig.preset(name, **overrides)`."""

    # trunk
    depth: int = 12  # aligned layers: image block, LiDAR block, action block, joint attention
    width: int = 384  # one width for all three streams (DINOv3 ViT-S+ and EVA02-S are both 384)
    heads: int = 6  # image and LiDAR branch self-attention heads (6 x 64 in DINOv3-S+ / EVA02-S)
    joint_heads: int = 8  # Modal Joint Attention heads (the authors use 8 x 48)
    action_heads: int = 8  # action self-attention heads (8 x 48)
    # inputs
    image_size: tuple[int, int] = (256, 1024)  # (H, W), multiples of patch_size
    patch_size: int = 16
    num_pillars: int = 512  # K LiDAR tokens
    points_per_pillar: int = 64  # N points per token
    point_features: int = 3  # F per point: (dx, dy, z) in the reference
    num_waypoints: int = 8  # 0.5 s ... 4.0 s
    status_dim: int = 8  # command one-hot (4) + velocity (2) + acceleration (2)
    # options
    modalities: tuple[str, ...] = ("camera", "lidar")
    lidar_tokenizer: str = "pillar"  # "pillar" or "fps_knn": same tensors, only the grouping differs upstream
    joint_attention: str = "self"  # "self": full bidirectional; "cross": sensor queries do not see action keys
    padding_mask: bool = True  # mask padded pillars as keys everywhere (the reference attends to them)
    freeze: str = "reference"  # "none", "reference" (the authors' policy) or "backbones" (all pretrained parts)
    # The last layer's sensor-side joint-attention queries/outputs cannot affect the plan (only action tokens
    # are read after it). The authors' uniform layers have them and the paper's parameter counts include them
    # (127 M; 33.4/64.4/95.5 M): True builds them, frozen and never computed; False leaves them out (-0.59 M).
    parity_params: bool = True
    # The reference builds a learned waypoint embedding (traj_pos_embed) but never adds it, so the 8 action
    # tokens are told apart only through the zero-initialised joint-attention path: True adds it (the fix).
    waypoint_pos_embed: bool = True
    # The status encoder: one Linear 8 -> width (the reference), or True for Linear -> SiLU -> Linear as DiT embeds
    # its time, so that products of speed, acceleration and command can reach the adaLN condition (on the
    # synthetic world it did not help the tiny planner: benchmarks/RESULTS.md).
    status_mlp: bool = False
    adaln_zero: bool = True  # zero-initialise adaLN modulation and the final layer as DiT (reference: default init)
    # LiDAR tokeniser (Uni3D mini-PointNet): hidden of the first conv, its output, the second conv / encoder dim
    pointnet_dims: tuple[int, int, int] = (128, 256, 512)
    lidar_pos_hidden: int = 128  # centre position MLP 3 -> hidden -> width
    # regularisation
    drop_path: float = 0.1  # image blocks: constant; LiDAR blocks: linear 0 -> drop_path over depth
    action_attn_dropout: float = 0.2  # dropout on the action self-attention weights (reference 0.2)
    # Sensor dropout: in training, this fraction of scenes plans with every image and LiDAR key masked out of
    # the joint attention (the action stream then sees only time and status), so the planner must learn the
    # ego's own dynamics instead of memorising scenes through the sensors. 0 (the authors' recipe) turns it off.
    sensor_dropout: float = 0.0
    # Mirror augmentation: in training, this fraction of scenes is mirrored left-right (image columns, LiDAR y,
    # command left <-> right, lateral velocity and acceleration, target y and heading): the mirrored scene is a
    # consistent world (driving on the other side), so the planner sees twice the situations. Needs the
    # reference point features (dx, dy, z). 0 (the authors' recipe) turns it off.
    mirror_augment: float = 0.0
    # Command dropout: in training, this fraction of scenes has its driving command replaced by NAVSIM's
    # one-hot "unknown" (0, 0, 0, 1) before encoding, so the planner also learns to drive without being told
    # the way: at a junction its samples may then spread over the exits the scene offers, where a recorded
    # command picks one (mirroring swaps left and right only, so a withheld command stays unknown). 0 (the
    # authors' recipe) turns it off.
    command_dropout: float = 0.0
    # Auxiliary BEV semantics (TransFuser's BEV head; not in the paper): with bev_weight > 0 a query decoder
    # reads the last layer's sensor tokens and predicts the batch's `bev` raster (mojito.data.bev: drivable
    # area, route, vehicles, vulnerable road users, static objects, red lights), and its mean BCE times
    # bev_weight joins the loss, so that the sensor streams must learn where the road and the agents are.
    # Training only: planning never runs the head. 0 (the authors' recipe) builds no head.
    bev_weight: float = 0.0
    bev_grid: tuple[int, int] = (32, 32)  # raster rows (forward) x columns (left), mojito.data.BevConfig.grid
    bev_channels: int = 6  # len(mojito.data.BEV_CHANNELS)
    bev_patch: int = 4  # each decoder query predicts a bev_patch x bev_patch block of cells
    rope_rescale: float = 2.0  # train-time RoPE coordinate rescale in [1/r, r] (DINOv3); 1 turns it off
    layerscale_init: float = 1e-5  # DINOv3 LayerScale init when no weights are loaded
    # diffusion
    beta_min: float = 0.1
    beta_max: float = 20.0
    t_min: float = 1e-3  # training times lie in [t_min, 1]; the sampler ends at t_min
    # How training draws t: "uniform" in t (the reference), or "log_snr": uniform in the half-log-SNR lambda
    # between lambda(1) and lambda(t_min), the spacing of DPM-Solver++'s own time grid. Under the linear VP
    # schedule, x_t tells anything about a trajectory (noise below a few metres) only for t below about 0.03:
    # 3 % of uniform draws, a quarter of log-SNR ones; with too few, the denoiser learns to ignore x_t and
    # every sample of a scene is the same mean plan.
    time_sampling: str = "uniform"
    # Output parameterisation: 0 (the reference) makes the network's output the x0 prediction itself, so that
    # reading x_t must be learnt, and a planner trained briefly ignores it (every sample of a scene is then the
    # same plan); > 0 is the data's standard deviation of EDM's preconditioning (Karras et al. 2022, sigma_data
    # 0.5 for data scaled to [-1, 1]): x0 = c_skip(t) x_t + c_out(t) F(c_in(t) x_t), so that x_t reaches the
    # prediction by construction where it says more than the condition (Mojito.preconditioning).
    sigma_data: float = 0.0
    time_scale: float = 1000.0  # t is multiplied by this before the sinusoid (reference 1.0, see README)
    loss_type: str = "l1"  # "l1" (reference) or "l2"
    last_waypoint_weight: float = 10.0
    loss_scale: float = 12.0  # trajectory_weight of the reference
    traj_range: tuple[tuple[float, float], ...] = field(default=REFERENCE_TRAJ_RANGE)

    def __post_init__(self) -> None:
        def need(cond: bool, msg: str) -> None:
            if not cond:
                raise ValueError(f"MojitoConfig: {msg}")

        need(self.depth >= 1, f"depth must be >= 1, got {self.depth}")
        for name in ("heads", "joint_heads", "action_heads"):
            h = getattr(self, name)
            need(h >= 1 and self.width % h == 0, f"width {self.width} must be divisible by {name}={h}")
        need((self.width // self.heads) % 4 == 0, "image head dim must be a multiple of 4 for the 2-D RoPE")
        h, w = self.image_size
        need(h > 0 and w > 0 and h % self.patch_size == 0 and w % self.patch_size == 0,
             f"image_size {self.image_size} must be positive multiples of patch_size {self.patch_size}")
        need(tuple(self.modalities) in MODALITIES, f"modalities must be one of {MODALITIES}, got {self.modalities}")
        need(self.lidar_tokenizer in ("pillar", "fps_knn"), f"unknown lidar_tokenizer {self.lidar_tokenizer!r}")
        need(self.joint_attention in ("self", "cross"), f"unknown joint_attention {self.joint_attention!r}")
        need(self.freeze in FREEZE_POLICIES, f"freeze must be one of {FREEZE_POLICIES}, got {self.freeze!r}")
        need(self.time_sampling in TIME_SAMPLING, f"time_sampling must be one of {TIME_SAMPLING}, got "
             f"{self.time_sampling!r}")
        need(self.sigma_data >= 0, f"sigma_data must be >= 0, got {self.sigma_data}")
        need(self.loss_type in ("l1", "l2"), f"loss_type must be 'l1' or 'l2', got {self.loss_type!r}")
        need(min(self.num_pillars, self.points_per_pillar, self.point_features) >= 1, "LiDAR sizes must be >= 1")
        need(len(self.traj_range) == 3 and all(lo < hi for lo, hi in self.traj_range), "traj_range: 3 (lo, hi)")
        need(0.0 < self.t_min < 1.0 and 0.0 < self.beta_min < self.beta_max, "diffusion schedule out of range")
        need(self.rope_rescale >= 1.0, "rope_rescale must be >= 1")
        need(0.0 <= self.sensor_dropout < 1.0, f"sensor_dropout must be in [0, 1), got {self.sensor_dropout}")
        if isinstance(self.command_dropout, bool) or not isinstance(self.command_dropout, (int, float)):
            raise TypeError(f"MojitoConfig: command_dropout must be a number, got {self.command_dropout!r}")
        need(0.0 <= self.command_dropout < 1.0, f"command_dropout must be in [0, 1), got {self.command_dropout}")
        need(0.0 <= self.mirror_augment <= 1.0, f"mirror_augment must be in [0, 1], got {self.mirror_augment}")
        need(self.mirror_augment == 0.0 or self.point_features == 3,
             f"mirror_augment needs the (dx, dy, z) point features, got point_features={self.point_features}")
        need(self.bev_weight >= 0.0, f"bev_weight must be >= 0, got {self.bev_weight}")
        need(len(self.bev_grid) == 2 and self.bev_patch >= 1 and self.bev_channels >= 1
             and all(g >= 1 and g % self.bev_patch == 0 for g in self.bev_grid),
             f"bev_grid {self.bev_grid} must be positive multiples of bev_patch {self.bev_patch}")
        object.__setattr__(self, "modalities", tuple(self.modalities))
        object.__setattr__(self, "bev_grid", tuple(self.bev_grid))
        object.__setattr__(self, "image_size", tuple(self.image_size))

    # derived sizes
    @property
    def use_lidar(self) -> bool:
        return "lidar" in self.modalities

    @property
    def grid(self) -> tuple[int, int]:
        """Patch grid (rows, columns) of the image branch."""
        return self.image_size[0] // self.patch_size, self.image_size[1] // self.patch_size

    @property
    def num_image_tokens(self) -> int:
        return self.grid[0] * self.grid[1]

    @property
    def image_ffn_hidden(self) -> int:
        """DINOv3 SwiGLU hidden: int(6 * width * 2/3) rounded up to a multiple of 8 (1536 at width 384)."""
        return -(-int(6 * self.width * 2 / 3) // 8) * 8

    @property
    def lidar_mlp_hidden(self) -> int:
        """EVA02 GLU hidden (per half): width * 8/3 (1024 at width 384), a multiple of 8."""
        return int(self.width * 8 / 3) // 8 * 8

    @property
    def action_mlp_hidden(self) -> int:
        return 4 * self.width

    def replace(self, **overrides) -> "MojitoConfig":
        return dataclasses.replace(self, **overrides)

    @staticmethod
    def preset(name: str, **overrides) -> "MojitoConfig":
        """`paper` (the authors' 12 x 384 structure, about 126 M parameters) or `tiny` (trains on a CPU)."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
        fields = {f.name for f in dataclasses.fields(MojitoConfig)}
        bad = sorted(set(overrides) - fields)
        if bad:
            raise ValueError(f"unknown MojitoConfig field(s) {bad}")
        return dataclasses.replace(PRESETS[name], **overrides)


PRESETS: dict[str, MojitoConfig] = {
    "paper": MojitoConfig(),
    # Pinned for the data and training engineers: 64 x 256 images (4 x 16 patches), 64 pillars x 32 points x 3.
    # Trained from scratch, so nothing is frozen and the paper's regularisers are off; about 4.7 M parameters.
    # 64 LiDAR tokens (as many as image tokens) make a CPU training step much cheaper than 128. Sensor
    # dropout 0.5: on a few hundred training scenes the tiny planner otherwise memorises scenes through the
    # sensors and under-brakes where the ego's own deceleration says stop (the measurements behind 0.5 over
    # 0.25 and none: benchmarks/RESULTS.md). Command dropout 0.25: a quarter of the training scenes plan
    # under the "unknown" command, so that without a command the samples can spread over a junction's exits
    # while the recorded command still decides the exit in the other three quarters.
    "tiny": MojitoConfig(
        depth=4, width=128, heads=2, joint_heads=4, action_heads=4,
        image_size=(64, 256), num_pillars=64, points_per_pillar=32, point_features=3,
        pointnet_dims=(32, 64, 128), lidar_pos_hidden=32,
        freeze="none", drop_path=0.0, action_attn_dropout=0.0, rope_rescale=1.0, layerscale_init=0.1,
        sensor_dropout=0.5, command_dropout=0.25,
    ),
}
