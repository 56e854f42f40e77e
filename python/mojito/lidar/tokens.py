"""LiDAR tokenisers: PillarGroup (MOJITO's) and FPS+KNN grouping (Uni3D's), in C++ through mojito._core.

Contract: docs/pillar_group.md §1–§7; the authors' semantics and our differences: §9.
"""

from __future__ import annotations

import inspect

from dataclasses import dataclass, fields
from typing import Any, Sequence

import numpy as np

from ._arrays import as_cloud, as_count, as_range, as_seed, is_torch


@dataclass(frozen=True)
class PillarTokens:
    """K tokens of N points with F features each (batched calls add a leading batch dimension).

    points  (K, N, F) float32   per-point features (all zero for padding tokens)
    centers (K, 3)    float32   token centre: pillar centre (cx, cy, 0) or FPS centre point
    cells   (K,)      int32     flat pillar cell iy*nx+ix (-1 for zero padding); FPS: centre's input row
    counts  (K,)      int32     real points in the pillar (0 for padding)
    mask    (K,)      bool      True for real tokens
    """

    points: Any
    centers: Any
    cells: Any
    counts: Any
    mask: Any

    def numpy(self) -> "PillarTokens":
        """The same tokens as numpy arrays."""
        return PillarTokens(*(np.asarray(v) if not is_torch(v) else v.numpy() for v in self))

    def __iter__(self):
        return (getattr(self, f.name) for f in fields(self))


def _tokens(arrays: tuple, torch_out: bool) -> PillarTokens:
    if torch_out:
        import torch

        arrays = tuple(torch.from_numpy(a) for a in arrays)
    return PillarTokens(*arrays)


def _pillar_args(x_range, y_range, z_range, grid, num_pillars, points_per_pillar, features, pad) -> tuple:
    try:
        nx, ny = (as_count(g, "grid") for g in grid)
    except TypeError:
        raise TypeError(f"grid must be a pair (nx, ny) of ints, got {grid!r}") from None
    if isinstance(features, str):
        raise TypeError(f"features must be a sequence of names such as ('dx', 'dy', 'z'), got the string {features!r}")
    features = list(features)
    if not features or not all(isinstance(f, str) for f in features):
        raise TypeError(f"features must be a non-empty sequence of names, got {features!r}")
    if not isinstance(pad, str):
        raise TypeError(f"pad must be 'empty_cells' or 'zeros', got {pad!r}")
    return (as_range(x_range, "x_range"), as_range(y_range, "y_range"), as_range(z_range, "z_range"), (nx, ny),
            as_count(num_pillars, "num_pillars"), as_count(points_per_pillar, "points_per_pillar"), features, pad)


def pillar_group(
    points: Any,
    *,
    x_range: tuple[float, float] = (0.0, 32.0),
    y_range: tuple[float, float] = (-16.0, 16.0),
    z_range: tuple[float, float] = (-3.0, 100.0),
    grid: tuple[int, int] = (32, 32),
    num_pillars: int = 512,
    points_per_pillar: int = 64,
    features: Sequence[str] = ("dx", "dy", "z"),
    pad: str = "empty_cells",
    seed: int | None = None,
) -> PillarTokens:
    """MOJITO's PillarGroup of one (M, C) cloud (x, y, z, extras...; float32/float64, numpy or CPU torch).

    Rows with NaN/inf in x, y or z are dropped; ranges are half-open. The K most populated pillars (count
    descending, ties by cell index), or all non-empty ones in cell order then padding; N points each (random
    subset without replacement, or cyclic repeats below N). Features by name: x y z dx dy dz c<k>.
    The same int seed gives the same tokens; None draws fresh randomness. Torch in gives torch out.
    Limits (ValueError beyond them, before anything is allocated): range bounds within +-1e38 and cells of
    at least FLT_MIN, at most 2^24 grid cells, K * N * F at most 2^27 values (512 MiB of float32).
    """
    cloud = as_cloud(points)
    from .. import _core

    out = _core.pillar_group(cloud, *_pillar_args(x_range, y_range, z_range, grid, num_pillars, points_per_pillar,
                                                  features, pad), as_seed(seed))
    return _tokens(out, is_torch(points))


def pillar_group_batch(
    clouds: Sequence[Any],
    *,
    seeds: Sequence[int] | int | None = None,
    num_threads: int | None = None,
    **options: Any,
) -> PillarTokens:
    """`pillar_group` of every cloud, in parallel in C++ (GIL released), stacked along a batch dimension.

    options: `pillar_group`'s (x_range, y_range, z_range, grid, num_pillars, points_per_pillar, features, pad),
    with its defaults. seeds: one int per cloud (cloud i gets exactly pillar_group(clouds[i], seed=seeds[i])),
    or one int from which per-cloud seeds are derived, or None for fresh randomness. num_threads: None = all
    cores. The result for given seeds does not depend on num_threads. Torch output if the first cloud is a
    tensor. The options are checked even for an empty batch, and B * K * N * F is capped like K * N * F.
    """
    unknown = set(options) - set(_PILLAR_OPTIONS)
    if unknown:
        raise TypeError(f"pillar_group_batch got unknown options {sorted(unknown)}; it takes {list(_PILLAR_OPTIONS)}")
    opts = {**_PILLAR_OPTIONS, **options}
    if isinstance(clouds, np.ndarray):
        if clouds.ndim != 3:
            raise TypeError(f"clouds must be a list of (M, C) arrays or one (B, M, C) array, got {clouds.shape}")
        clouds = list(clouds)
    if is_torch(clouds) or isinstance(clouds, (str, bytes)) or not hasattr(clouds, "__len__"):
        raise TypeError("clouds must be a list of (M, C) arrays or tensors")
    arrays = [as_cloud(c, f"clouds[{i}]") for i, c in enumerate(clouds)]
    n = len(arrays)
    if seeds is None or isinstance(seeds, int) and not isinstance(seeds, bool):
        base = as_seed(seeds, "seeds")
        seed_list = [int(s) for s in np.random.SeedSequence(base).generate_state(n, np.uint64)] if n else []
    else:
        if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__len__"):
            raise TypeError(f"seeds must be a sequence of ints, an int or None, got {type(seeds).__name__}")
        if len(seeds) != n:
            raise ValueError(f"need one seed per cloud: {n} clouds, {len(seeds)} seeds")
        seed_list = [as_seed(s, f"seeds[{i}]") for i, s in enumerate(seeds)]
    threads = 0 if num_threads is None else as_count(num_threads, "num_threads")
    from .. import _core

    out = _core.pillar_group_batch(arrays, *_pillar_args(**opts), seed_list, threads)
    return _tokens(out, bool(n) and is_torch(clouds[0]))


def fps_knn_group(
    points: Any, *, num_groups: int = 512, group_size: int = 64, seed: int | None = None
) -> PillarTokens:
    """Uni3D's grouping: farthest point sampling of `num_groups` centres over the whole cloud, then each
    centre's `group_size` nearest points as offsets (nearest first, exact, ties by row).

    points (G, S, 3) offsets; centers (G, 3) centre xyz; cells = the centre's row in the input; counts =
    group_size (fewer only for tiny clouds); mask True (False only for padding when the cloud has fewer than
    G valid points). FPS starts at the first valid row as pointnet2 does (seed=None), or at a seeded random
    row. Non-finite rows are ignored; a finite |coordinate| above 1e18 (whose float32 squared distances
    would overflow) raises ValueError, as does G * S * 3 above 2^27 values.
    """
    cloud = as_cloud(points)
    from .. import _core

    out = _core.fps_knn_group(cloud, as_count(num_groups, "num_groups"), as_count(group_size, "group_size"),
                              None if seed is None else as_seed(seed))
    return _tokens(out, is_torch(points))


# pillar_group's options and their defaults, which pillar_group_batch shares
_PILLAR_OPTIONS = {name: p.default for name, p in inspect.signature(pillar_group).parameters.items()
                   if p.kind is inspect.Parameter.KEYWORD_ONLY and name != "seed"}
