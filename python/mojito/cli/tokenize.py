"""`mojito tokenize [FILES...]`: tokenise a generated driving-like LiDAR scan (and any given cloud files) with
PillarGroup and FPS+KNN, and report what was done and how long it took."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from mojito.lidar.io import read_lidar
from mojito.lidar.synthetic import driving_cloud
from mojito.lidar.tokens import PillarTokens, fps_knn_group, pillar_group, pillar_group_batch


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="*", type=Path, help="cloud files (.pcd, nuScenes .pcd.bin, KITTI .bin)")
    p.add_argument("--no-generated", action="store_true", help="skip the generated driving-like scan")
    p.add_argument("--fps-knn", action="store_true", help="also run Uni3D's FPS+KNN grouping (slower)")
    p.add_argument("--repeat", type=_positive_int, default=20,
                   help="timed repetitions of pillar_group, at least 1 (median reported)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed")
    p.add_argument("--save", type=Path, help="write the first cloud's pillar tokens to this .npz file")
    p.add_argument("--plot", type=Path, help="write a bird's-eye view of the first cloud and its pillars (.png)")


def _positive_int(text: str) -> int:
    """argparse type: an int >= 1 (a median over zero runs would be a made-up time)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an int >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an int >= 1, got {value}")
    return value


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms"


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _describe(tok: PillarTokens) -> str:
    real = int(tok.mask.sum())
    counts = tok.counts[tok.mask]
    K, N, F = tok.points.shape
    s = f"{K} tokens x {N} points x {F} features; {real} real pillars, {K - real} padding"
    if real:
        s += f"; points per pillar min {counts.min()}, median {int(np.median(counts))}, max {counts.max()}"
        s += f"; {int((counts >= N).sum())} sampled, {int((counts < N).sum())} repeated"
    return s


def _plot(path: Path, cloud: np.ndarray, tok: PillarTokens, title: str) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    ax.scatter(cloud[:, 1], cloud[:, 0], s=0.2, c="0.6", lw=0)
    c = tok.centers[tok.mask]
    sc = ax.scatter(c[:, 1], c[:, 0], s=12, c=tok.counts[tok.mask], cmap="viridis", marker="s")
    pad = tok.centers[~tok.mask]
    ax.scatter(pad[:, 1], pad[:, 0], s=12, facecolors="none", edgecolors="r", marker="s", lw=0.5)
    fig.colorbar(sc, ax=ax, label="points in pillar")
    ax.set(xlim=(20, -20), ylim=(-4, 36), xlabel="y (m, left)", ylabel="x (m, forward)", aspect="equal",
           title=f"{title}: chosen pillars (red: padding)")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from mojito import _core  # noqa: F401  (load the C++ core and PCL now, not inside the first timing)

    clouds: list[tuple[str, np.ndarray]] = []
    if not args.no_generated:
        t0 = time.perf_counter()
        cloud = driving_cloud(seed=args.seed)
        print(f"generated a driving-like scan (64 beams x 1800 azimuths, ray-cast): {len(cloud):,} points "
              f"in {_ms(time.perf_counter() - t0)}")
        clouds.append(("generated scan", cloud))
    for path in args.files:
        t0 = time.perf_counter()
        cloud, fields = read_lidar(path)
        print(f"read {path}: {len(cloud):,} points, fields {' '.join(fields)} in {_ms(time.perf_counter() - t0)}")
        clouds.append((path.name, cloud))
    if not clouds:
        print("nothing to tokenise (give cloud files or drop --no-generated)")
        return 1
    first = None
    for name, cloud in clouds:
        tok = pillar_group(cloud, seed=args.seed)
        first = first or (name, cloud, tok)
        dt = _median_time(lambda: pillar_group(cloud, seed=args.seed), args.repeat)
        print(f"[{name}] pillar_group (x [0, 32) m, y [-16, 16) m, 32 x 32 pillars of 1 m): {_describe(tok)}; "
              f"median {_ms(dt)} over {args.repeat} runs")
        if args.fps_knn:
            t0 = time.perf_counter()
            g = fps_knn_group(cloud)
            print(f"[{name}] fps_knn_group (512 groups x 64 nearest): {int(g.mask.sum())} groups in "
                  f"{_ms(time.perf_counter() - t0)}")
    batch = [c for _, c in clouds] * max(1, 16 // len(clouds))
    for threads in (1, None):
        t0 = time.perf_counter()
        pillar_group_batch(batch, seeds=args.seed, num_threads=threads)
        label = "1 thread" if threads == 1 else "all cores"
        print(f"pillar_group_batch of {len(batch)} clouds on {label}: {_ms(time.perf_counter() - t0)}")
    name, cloud, tok = first
    if args.save:
        np.savez_compressed(args.save, points=tok.points, centers=tok.centers, cells=tok.cells,
                            counts=tok.counts, mask=tok.mask)
        print(f"saved the pillar tokens of [{name}] to {args.save}")
    if args.plot:
        _plot(args.plot, cloud, tok, name)
        print(f"plotted [{name}] to {args.plot}")
    return 0
