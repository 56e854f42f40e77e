"""The capabilities' measured figures: command following at junctions, sample diversity, and attention-capture overhead.

    .venv/bin/python benchmarks/bench_capabilities.py --checkpoint runs/demo/mojito/checkpoint.pt --data runs/demo/world

Prints the fraction of junction scenes of `--split` where "turn left" ends left of "turn right" (and on the correct
sides), the mean pairwise FDE / mode diversity of S samples, and the plan time with and without the attention hook.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from mojito.agents import load_checkpoint_model
from mojito.data.dataset import collate
from mojito.eval.diversity import mean_pairwise_fde, mode_diversity
from mojito.eval.instructions import command_following
from mojito.report.qualitative import attention_maps
from mojito.data.split import Split


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--samples", type=int, default=8)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    model = load_checkpoint_model(args.checkpoint)
    split = Split(args.data, args.split)
    junctions = split.junction_tokens()
    feats = split.features(model.config, junctions, progress=False)
    t = time.perf_counter()
    follow = command_following(model, feats, num_samples=4)
    print(f"command following over {len(junctions)} junction scenes ({time.perf_counter() - t:.0f} s):",
          {k: round(v, 3) for k, v in follow.summary().items()})
    div = []
    for i in range(len(feats)):
        s = model.plan(collate([feats[i]]), num_samples=args.samples, generator=torch.Generator().manual_seed(i))[0]
        div.append((mean_pairwise_fde(s.numpy()), mode_diversity(s.numpy())))
    print(f"diversity of {args.samples} samples: mean pairwise FDE {np.mean([d[0] for d in div]):.3f} m, "
          f"mode diversity {np.mean([d[1] for d in div]):.3f}")
    batch = collate([feats[i] for i in range(min(8, len(feats)))])
    for name, fn in (("plan", lambda: model.plan(batch, generator=torch.Generator().manual_seed(0))),
                     ("plan + attention capture", lambda: attention_maps(model, batch))):
        fn()
        t = time.perf_counter()
        for _ in range(5):
            fn()
        print(f"{name}: {1000 * (time.perf_counter() - t) / 5:.0f} ms per batch of {len(batch['status'])}")


if __name__ == "__main__":
    main()
