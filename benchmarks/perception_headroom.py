"""How many PDMS points can perception add on a world? Privileged ego-status MLPs, and sensor probes.

    python benchmarks/perception_headroom.py --train-world runs/demo/world --test-world runs/demo/world [--probe]
    python benchmarks/perception_headroom.py ... --probe-only --lidar-x-range 0 64 --lidar-y-range -32 32 \
        --num-pillars 256 --point-features dx dy z c3

Oracle part: NAVSIM's ego-status MLP (3 x 512, ReLU, L1 on the 8 x 3 plan; the demo's schedule: 1500 steps
at batch 16, lr 1e-3 with warm-up and cosine to 2e-5) is trained again with extra inputs read from each
scene's scoring scene at t0: the route centreline ahead, the nearest object in the ego's lane and in the
lanes beside it, the nearest red light. Every variant is scored with `mojito.eval.evaluate` on the test world's
navtest-style scenes (constant velocity PDMS < 0.8). A fact's gain over the plain MLP is what a planner of
this kind gains from perceiving that fact perfectly, on that much training data.

Probe part (--probe): can the camera strip, or the LiDAR (its pillars, or a bird's-eye raster of its cloud), tell
where the route goes? A small CNN (or a PointNet over the pillars) regresses the route points 10-40 m ahead from
that sensor and the status; its
held-out error is compared with an MLP on the status alone. Error below the status-only one means the
sensor's road cue transfers to unseen logs. The LiDAR probe reads the tiny model's pillars unless a --lidar-*,
--num-pillars, --points-per-pillar or --point-features option asks for other ones: those are grouped for the
probe alone from each scene's raw cloud (x, y, z, intensity, ring, lidar id; feature c3 is the intensity).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from mojito.agents import ConstantVelocityAgent
from mojito.data.features import FeatureConfig, scene_seed
from mojito.data.split import Split
from mojito.eval.evaluate import EvalResult, evaluate, hard_subset, score_plans, subset
from mojito.eval.scenes import EvalScene, eval_scenes
from mojito.geometry import to_local
from mojito.lidar import pillar_group
from mojito.model import MojitoConfig
from mojito.training import TrainConfig, lr_at

FACTS = {  # name -> inputs it adds
    "route": "route centreline points 5, 10, 15, 20, 30, 40 m ahead (x, y)",
    "route_near": "route points 5-20 m ahead only",
    "route_far": "route points 30 and 40 m ahead only",
    "lead": "nearest object ahead within 2 m of the route, and within 2-5 m: distance, offset, relative speed",
    "light": "nearest red light ahead within 3 m of the route: distance",
}
ROUTE_DISTANCES = {"route": (5, 10, 15, 20, 30, 40), "route_near": (5, 10, 15, 20), "route_far": (30, 40)}
PROBE_DISTANCES = (10, 20, 30, 40)
PROBE_SENSORS = ("none", "camera", "lidar", "lidar_bev")
BEV_CELLS = 64  # the "lidar_bev" probe's LiDAR raster: cells per side over its crop
NONE = 3.0  # "nothing within 60 m": the normalised distance of an absent object
COLUMNS = ("NC", "v1_no_at_fault_collisions"), ("DAC", "v1_drivable_area_compliance"), \
    ("TTC", "v1_time_to_collision_within_bound"), ("EP", "v1_ego_progress"), ("PDMS", "v1_score")


def route_points(scene, distances) -> np.ndarray:
    """(len(distances), 2) ego-frame points of the route centreline at these arc lengths ahead of the ego."""
    line = to_local(scene.centerline[:, :2], scene.ego_state)
    start = int(np.argmin((line ** 2).sum(1)))
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(line[start:], axis=0), axis=1))]
    idx = np.minimum(np.searchsorted(arc, distances), len(arc) - 1)
    return line[start + idx].astype(np.float32)


def _route_offset(line: np.ndarray, p: np.ndarray) -> float:
    """Lateral offset of an ego-frame point from the nearest route point."""
    return float(p[1] - line[int(np.argmin(((line - p) ** 2).sum(1))), 1])


def privileged(scene, facts: tuple[str, ...]) -> np.ndarray:
    """The scene's privileged inputs at t0 (step 0 of the scoring scene), scaled to about unit range."""
    ego = scene.ego_state
    line = to_local(scene.centerline[:, :2], ego)
    out: list[float] = []
    for fact in facts:
        if fact in ROUTE_DISTANCES:
            out += list((route_points(scene, ROUTE_DISTANCES[fact]) / 20.0).ravel())
        elif fact == "lead":
            now = scene.box_step == 0
            pos = to_local(scene.box_pose[now, :2], ego)
            c, s = math.cos(ego[2]), math.sin(ego[2])
            vx = c * scene.box_velocity[now, 0] + s * scene.box_velocity[now, 1]
            for lo, hi in ((0.0, 2.0), (2.0, 5.0)):
                best = None
                for p, v in zip(pos, vx):
                    off = _route_offset(line, p) if 0 < p[0] <= 60 else math.inf
                    if lo <= abs(off) < hi and (best is None or p[0] < best[0]):
                        best = (p[0], off, v)
                out += [0.0, NONE, 0.0, 0.0] if best is None else [1.0, best[0] / 20, best[1] / 2, (best[2] - ego[3]) / 10]
        elif fact == "light":
            dist = [p[0] for k in np.nonzero(scene.red_light_step == 0)[0]
                    for p in [to_local(scene.red_light_polygons.exterior(k).mean(0)[None], ego)[0]]
                    if 0 < p[0] < 60 and abs(_route_offset(line, p)) < 3]
            out += [0.0, NONE] if not dist else [1.0, min(dist) / 20]
        else:
            raise ValueError(f"unknown fact {fact!r}; choose from {sorted(FACTS)}")
    return np.asarray(out, np.float32)


def mlp(inputs: int, outputs: int, hidden: int = 512, depth: int = 3) -> nn.Sequential:
    """NAVSIM's ego-status MLP structure (ReLU hidden layers) with `inputs` inputs."""
    layers: list[nn.Module] = []
    for i in range(depth):
        layers += [nn.Linear(inputs if i == 0 else hidden, hidden), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(hidden, outputs))


@dataclass
class Schedule:
    """The demo's MLP schedule (`mojito demo`: 1500 steps, batch 16, lr 1e-3 -> 2e-5)."""

    steps: int = 1500
    batch_size: int = 16
    lr: float = 1e-3

    def train(self, model: nn.Module, inputs: tuple[torch.Tensor, ...], target: torch.Tensor, seed: int) -> nn.Module:
        """L1 regression of `target` from `inputs` (passed to model(*inputs)) with AdamW, as `mojito train`."""
        cfg = TrainConfig(agent="ego_mlp", max_steps=self.steps, warmup_steps=max(1, self.steps // 20),
                          batch_size=self.batch_size, lr=self.lr, min_lr=self.lr / 50)
        opt = torch.optim.AdamW(model.parameters(), lr=self.lr, weight_decay=1e-4)
        gen = torch.Generator().manual_seed(seed)
        model.train()
        for step in range(self.steps):
            for group in opt.param_groups:
                group["lr"] = lr_at(step, cfg)
            idx = torch.randint(0, len(target), (self.batch_size,), generator=gen)
            loss = (model(*(x[idx] for x in inputs)) - target[idx]).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        return model.eval()


def oracle_inputs(scenes: list[EvalScene], facts: tuple[str, ...]) -> torch.Tensor:
    """(N, 8 + extra) status and privileged inputs of each scene."""
    return torch.stack([torch.cat([s.features["status"].float(), torch.from_numpy(privileged(s.scene, facts))])
                        for s in scenes])


def train_oracle(train: list[EvalScene], test: list[EvalScene], facts: tuple[str, ...], seed: int,
                 schedule: Schedule) -> EvalResult:
    """One privileged MLP given `facts`, trained on `train` and scored on every scene of `test`."""
    target = torch.stack([s.features["target"] for s in train]).float().flatten(1)
    x, x_test = oracle_inputs(train, facts), oracle_inputs(test, facts)
    torch.manual_seed(seed)
    model = schedule.train(mlp(x.shape[1], target.shape[1]), (x,), target, seed)
    with torch.no_grad():
        plans = model(x_test).view(len(test), -1, 3).double().numpy()
    return score_plans(test, {s.token: p for s, p in zip(test, plans)}, "oracle")


def oracle(train: list[EvalScene], test: list[EvalScene], hard: list[int], variants: list[tuple[str, ...]],
           seeds: list[int], schedule: Schedule) -> None:
    """Train and score one privileged MLP per variant and seed; print one table row each."""
    print("| inputs | seed | " + " | ".join(c for c, _ in COLUMNS) + " | PDMS, all |")
    print("|---" * (len(COLUMNS) + 3) + "|")
    for facts in variants:
        for seed in seeds:
            result = train_oracle(train, test, facts, seed, schedule)
            h = subset(result, hard)
            cells = " | ".join(f"{100 * h.mean(key):.1f}" for _, key in COLUMNS)
            print(f"| status{''.join(' + ' + f for f in facts)} | {seed} | {cells} | {100 * result.pdms:.1f} |", flush=True)


class RouteProbe(nn.Module):
    """Route points from the status and one sensor: the camera strip (4 stride-2 conv layers), the LiDAR
    pillars (a PointNet per pillar, max-pooled over the real ones), a LiDAR raster in bird's-eye view (the
    camera's CNN over point count, mean intensity and top height per cell), or none."""

    def __init__(self, sensor: str, image_size: tuple[int, int], outputs: int,
                 point_scale: tuple[float, ...] = (10.0, 10.0, 10.0)) -> None:
        super().__init__()
        ch = (3, 24, 48, 64, 96)
        self.sensor, feat = sensor, 0
        if sensor in ("camera", "lidar_bev"):
            self.cnn = nn.Sequential(*[m for i in range(4) for m in
                                       (nn.Conv2d(ch[i], ch[i + 1], 3, 2, 1), nn.BatchNorm2d(ch[i + 1]), nn.ReLU())])
            h, w = image_size if sensor == "camera" else (BEV_CELLS, BEV_CELLS)
            feat = ch[-1] * (h // 16) * (w // 16)
        elif sensor == "lidar":
            self.register_buffer("point_scale", torch.tensor(point_scale))
            self.points = nn.Sequential(nn.Linear(len(point_scale), 64), nn.ReLU(), nn.Linear(64, 128))
            self.pillars = nn.Sequential(nn.Linear(128 + 3, 256), nn.ReLU(), nn.Linear(256, 256))
            feat = 256
        self.head = nn.Sequential(nn.Linear(8 + feat, 256), nn.ReLU(), nn.Linear(256, outputs))

    def forward(self, image, points, centers, mask, bev, status: torch.Tensor) -> torch.Tensor:
        if self.sensor in ("camera", "lidar_bev"):
            status = torch.cat([status, self.cnn(image if self.sensor == "camera" else bev).flatten(1)], dim=1)
        elif self.sensor == "lidar":  # (B, K, N, F) points and (B, K, 3) centres in metres, scaled to tens of m
            pillar = self.points(points / self.point_scale).amax(dim=2)
            pillar = self.pillars(torch.cat([pillar, centers / 30], dim=-1))
            pillar = pillar.masked_fill(~mask[..., None], float("-inf")).amax(dim=1)
            status = torch.cat([status, torch.nan_to_num(pillar, neginf=0.0)], dim=1)
        return self.head(status)


def regroup_lidar(split: Split, scenes: list[EvalScene], cfg: FeatureConfig) -> None:
    """Replaces each scene's LiDAR tokens by `cfg`'s pillars of its raw cloud (all six columns, so c3 = intensity)."""
    for s in scenes:
        tok = pillar_group(split.loader[s.token].lidar(), seed=scene_seed(s.token, cfg.seed), **cfg.pillar_kwargs())
        s.features.update(lidar_points=torch.from_numpy(tok.points), lidar_centers=torch.from_numpy(tok.centers),
                          lidar_mask=torch.from_numpy(tok.mask))


def lidar_raster(cloud: np.ndarray, x_range: tuple[float, float], y_range: tuple[float, float]) -> np.ndarray:
    """(3, BEV_CELLS, BEV_CELLS) of a (P, >= 4) cloud over the crop: log(1 + points), mean intensity / 100 and
    the top height / 3 m of each cell (rows ahead, columns to the left); 0 where a cell is empty."""
    (x0, x1), (y0, y1) = x_range, y_range
    row = np.floor((cloud[:, 0] - x0) / (x1 - x0) * BEV_CELLS).astype(np.int64)
    col = np.floor((cloud[:, 1] - y0) / (y1 - y0) * BEV_CELLS).astype(np.int64)
    keep = (row >= 0) & (row < BEV_CELLS) & (col >= 0) & (col < BEV_CELLS)
    cell, pts = row[keep] * BEV_CELLS + col[keep], cloud[keep]
    size = BEV_CELLS * BEV_CELLS
    count = np.bincount(cell, minlength=size)
    intensity = np.bincount(cell, weights=pts[:, 3], minlength=size) / np.maximum(count, 1) / 100
    top = np.full(size, -np.inf)
    np.maximum.at(top, cell, pts[:, 2])
    top = np.where(count > 0, top / 3, 0.0)
    return np.stack([np.log1p(count), intensity, top]).reshape(3, BEV_CELLS, BEV_CELLS).astype(np.float32)


def rasterize_lidar(split: Split, scenes: list[EvalScene], x_range: tuple[float, float],
                    y_range: tuple[float, float]) -> None:
    """Adds each scene's `lidar_raster` of its raw cloud as the feature "lidar_bev"."""
    for s in scenes:
        s.features["lidar_bev"] = torch.from_numpy(lidar_raster(split.loader[s.token].lidar(), x_range, y_range))


def probe(train: list[EvalScene], test: list[EvalScene], image_size: tuple[int, int], seed: int,
          sensors: tuple[str, ...] = PROBE_SENSORS, point_features: tuple[str, ...] = ("dx", "dy", "z")) -> None:
    """Held-out |error| (m) of the route points: status alone, camera + status, LiDAR + status (`sensors` of
    them). Point features are scaled by 10 m, cloud columns c<k> (the intensity, 0-255) by 100."""
    point_scale = tuple(100.0 if f.startswith("c") else 10.0 for f in point_features)
    def tensors(scenes):
        def stack(key):
            return torch.stack([s.features[key] for s in scenes])
        bev = stack("lidar_bev") if "lidar_bev" in scenes[0].features else torch.zeros(len(scenes), 1)
        return (stack("image").float(), stack("lidar_points").float(), stack("lidar_centers").float(),
                stack("lidar_mask").bool(), bev, stack("status").float(),
                torch.from_numpy(np.stack([route_points(s.scene, PROBE_DISTANCES) for s in scenes])).flatten(1))
    train_t, test_t = tensors(train), tensors(test)
    schedule = Schedule(batch_size=32)
    print(f"\n| probe input | {' | '.join(f'lateral error at {d} m' for d in PROBE_DISTANCES)} | "
          f"longitudinal error at {PROBE_DISTANCES[-1]} m | train lateral error at {PROBE_DISTANCES[-1]} m |")
    print("|---" * (len(PROBE_DISTANCES) + 3) + "|")
    for sensor in sensors:
        torch.manual_seed(seed)
        model = schedule.train(RouteProbe(sensor, image_size, 2 * len(PROBE_DISTANCES), point_scale), train_t[:-1],
                               train_t[-1], seed)
        with torch.no_grad():
            def err(t):
                pred = torch.cat([model(*(x[i:i + 64] for x in t[:-1])) for i in range(0, len(t[0]), 64)])
                return (pred - t[-1]).abs().view(len(t[0]), -1, 2).mean(0)  # (points, xy)
            e, e_train = err(test_t), err(train_t)
        lateral = " | ".join(f"{v:.2f}" for v in e[:, 1].tolist())
        name = "status" if sensor == "none" else f"{sensor} + status"
        print(f"| {name} | {lateral} | {e[-1, 0]:.2f} | {e_train[-1, 1]:.2f} |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train-world", required=True, help="world whose train split trains the MLPs")
    p.add_argument("--test-world", required=True, help="world whose test split scores them")
    p.add_argument("--variants", nargs="+", default=["", "route", "route_near", "route_far", "lead", "light",
                                                     "route+lead+light"],
                   help="'+'-joined facts ('' = status only): " + "; ".join(f"{k}: {v}" for k, v in FACTS.items()))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--probe", action="store_true", help="also run the camera and LiDAR probes (minutes on a CPU)")
    p.add_argument("--probe-only", action="store_true", help="run the probes and not the privileged MLPs")
    p.add_argument("--probe-sensors", nargs="+", choices=PROBE_SENSORS, default=list(PROBE_SENSORS))
    p.add_argument("--lidar-x-range", type=float, nargs=2, metavar=("LO", "HI"), help="LiDAR probe crop ahead (m)")
    p.add_argument("--lidar-y-range", type=float, nargs=2, metavar=("LO", "HI"),
                   help="LiDAR probe lateral crop (m, y to the left)")
    p.add_argument("--lidar-grid", type=int, nargs=2, metavar=("NX", "NY"), help="LiDAR probe pillar grid")
    p.add_argument("--num-pillars", type=int, help="LiDAR probe pillars (the most populated ones)")
    p.add_argument("--points-per-pillar", type=int, help="LiDAR probe points per pillar")
    p.add_argument("--point-features", nargs="+", help="LiDAR probe point features: x y z dx dy dz c<k> (column k of "
                                                       "the cloud: c3 intensity, c4 ring, c5 lidar id)")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    variants = [tuple(f for f in v.split("+") if f) for v in a.variants]
    for facts in variants:
        for f in facts:
            if f not in FACTS:
                p.error(f"unknown fact {f!r}; choose from {sorted(FACTS)}")
    lidar = {k: tuple(v) if isinstance(v, list) else v for k, v in
             dict(x_range=a.lidar_x_range, y_range=a.lidar_y_range, grid=a.lidar_grid, num_pillars=a.num_pillars,
                  points_per_pillar=a.points_per_pillar, pillar_features=a.point_features).items() if v is not None}
    lidar_cfg = FeatureConfig.preset("tiny", **lidar)
    model_cfg = MojitoConfig.preset("tiny")
    train_split, test_split = Split(a.train_world, "train"), Split(a.test_world, "test")
    train = eval_scenes(train_split, model_cfg, progress=False)
    test = eval_scenes(test_split, model_cfg, progress=False)
    print(f"{len(train)} training scenes; {len(test)} held-out scenes")
    if not a.probe_only:
        hard = hard_subset(test, evaluate(ConstantVelocityAgent(), test, "cv"))
        print(f"{len(hard)} navtest-style held-out scenes (PDMS in %)\n")
        oracle(train, test, hard, variants, a.seeds, Schedule())
    if a.probe or a.probe_only:
        if lidar and "lidar" in a.probe_sensors:
            regroup_lidar(train_split, train, lidar_cfg)
            regroup_lidar(test_split, test, lidar_cfg)
        if "lidar_bev" in a.probe_sensors:  # over the LiDAR crop asked for, else 64 m ahead and 32 m to each side
            crop = (a.lidar_x_range or (0.0, 64.0), a.lidar_y_range or (-32.0, 32.0))
            rasterize_lidar(train_split, train, *crop)
            rasterize_lidar(test_split, test, *crop)
        print(f"LiDAR probe tokens: {lidar_cfg.pillar_kwargs()}")
        probe(train, test, model_cfg.image_size, a.seeds[0], tuple(a.probe_sensors), lidar_cfg.pillar_features)


if __name__ == "__main__":
    main()
