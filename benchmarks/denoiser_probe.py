"""Does a trained MOJITO denoiser read its noisy input x_t? And how far apart are its samples?

    python benchmarks/denoiser_probe.py --checkpoint runs/demo/mojito/checkpoint.pt --world runs/demo/world

On the junction scenes of the world's test split (`mojito.eval.exits.junction_scenes`), x_t is built from
the logged future at several t, and the 4 s endpoint error of the network's x0 prediction is compared with
the error of x_t itself and with the prediction from an unrelated x_t of the same t. A denoiser that reads
x_t beats both where x_t is close to the answer (small t); one that ignores it predicts the same plan
whatever x_t is, so its samples coincide. Then 8 samples per scene under the recorded and the "unknown"
command: the mean pairwise distance of their endpoints, for each number of solver steps.
"""

from __future__ import annotations

import argparse

import torch

from mojito.agents.registry import load_checkpoint_model
from mojito.data.split import Split
from mojito.eval.exits import junction_scenes
from mojito.model.batch import withhold_commands

TIMES = (0.005, 0.02, 0.05, 0.1, 0.2, 0.35, 0.6, 1.0)


def endpoint_error(traj: torch.Tensor, target: torch.Tensor) -> float:
    """Mean distance (m) between the 4 s endpoints of (B, 8, 3) trajectories."""
    return float((traj[:, -1, :2] - target[:, -1, :2]).norm(dim=-1).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--world", required=True, help="a synthetic world (its test split is probed)")
    ap.add_argument("--scenes", type=int, default=48, help="junction scenes probed")
    ap.add_argument("--steps", default="2,10", help="solver steps of the sample spread, comma-separated")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_checkpoint_model(args.checkpoint).eval()
    split = Split(args.world, "test")
    features = split.features(model.config, junction_scenes(split, limit=args.scenes), progress=False)
    items = [features[i] for i in range(len(features))]
    batch = {k: torch.stack([it[k] for it in items]) for k, v in items[0].items() if isinstance(v, torch.Tensor)}
    target, g = batch["target"], torch.Generator().manual_seed(0)
    print(f"{len(items)} junction scenes of {args.world}")
    print("| t | x0 prediction from x_t (m) | from an unrelated x_t (m) | x_t itself (m) |\n|---|---|---|---|")
    with torch.no_grad():
        ctx, x0 = model.encode(batch), model.normalize_traj(target)
        for t in TIMES:
            tt = torch.full((len(items),), t)
            a, s = model.sde.alpha(tt)[:, None, None], model.sde.sigma(tt)[:, None, None]
            x_t = (a * x0 + s * torch.randn(x0.shape, generator=g)).clamp(-1, 1)
            other = (a * x0.roll(1, 0) + s * torch.randn(x0.shape, generator=g)).clamp(-1, 1)
            errors = [endpoint_error(model.denormalize_traj(model.denoise(ctx, x, tt)), target) for x in (x_t, other)]
            own = endpoint_error(model.denormalize_traj(x_t), target)
            print(f"| {t} | {errors[0]:.2f} | {errors[1]:.2f} | {own:.2f} |")
        unknown = withhold_commands(batch, torch.ones(len(items), dtype=torch.bool))
        print("\n| solver steps | spread, recorded command (m) | spread, unknown command (m) |\n|---|---|---|")
        for steps in (int(s) for s in args.steps.split(",")):
            spread = []
            for b in (batch, unknown):
                plans = model.plan(b, num_samples=8, steps=steps, generator=torch.Generator().manual_seed(1))
                ends = plans[:, :, -1, :2]
                spread.append(float((ends[:, :, None] - ends[:, None]).norm(dim=-1).sum((1, 2)).div(8 * 7).mean()))
            print(f"| {steps} | {spread[0]:.3f} | {spread[1]:.3f} |")


if __name__ == "__main__":
    main()
