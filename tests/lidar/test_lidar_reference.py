"""An independent, deliberately plain numpy PillarGroup, written from the contract (docs/pillar_group.md §1–§7) and the
authors' semantics (docs/pillar_group.md §1–§7, §9): the judge of the C++ kernel's deterministic outputs.

It returns what is deterministic (chosen cells, counts, centres, each pillar's member rows in cloud order);
sampling is checked against the member lists by the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Reference:
    cells: np.ndarray    # (R,) real chosen cells in token order
    counts: np.ndarray   # (R,)
    centers: np.ndarray  # (R, 3) float32
    members: list        # R arrays of input row indices, in cloud order
    empty_cells: np.ndarray  # ascending empty cells (the padding pool)


def reference_pillar_group(points, x_range=(0.0, 32.0), y_range=(-16.0, 16.0), z_range=(-3.0, 100.0),
                           grid=(32, 32), num_pillars=512) -> Reference:
    p = np.asarray(points)
    t = p.dtype.type  # compute in the input precision, as the kernel and the authors' torch code do
    nx, ny = grid
    xlo, xhi, ylo, yhi, zlo, zhi = (t(v) for v in (*x_range, *y_range, *z_range))
    sx, sy = t((x_range[1] - x_range[0]) / nx), t((y_range[1] - y_range[0]) / ny)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    with np.errstate(invalid="ignore"):
        inside = (x >= xlo) & (x < xhi) & (y >= ylo) & (y < yhi) & (z >= zlo) & (z < zhi)
    rows = np.flatnonzero(inside)
    ix = np.minimum(np.floor((x[rows] - xlo) / sx).astype(np.int64), nx - 1)
    iy = np.minimum(np.floor((y[rows] - ylo) / sy).astype(np.int64), ny - 1)
    cell = iy * nx + ix
    counts = np.bincount(cell, minlength=nx * ny)
    nonempty = np.flatnonzero(counts > 0)
    if len(nonempty) >= num_pillars:
        # most populated first; equal counts by ascending cell index (lexsort: last key is primary)
        chosen = np.lexsort((np.arange(nx * ny), -counts))[:num_pillars]
    else:
        chosen = nonempty
    members = [rows[cell == c] for c in chosen]
    cx = (x_range[0] + (chosen % nx + 0.5) * ((x_range[1] - x_range[0]) / nx)).astype(np.float32)
    cy = (y_range[0] + (chosen // nx + 0.5) * ((y_range[1] - y_range[0]) / ny)).astype(np.float32)
    centers = np.stack([cx, cy, np.zeros_like(cx)], 1)
    return Reference(chosen.astype(np.int32), counts[chosen].astype(np.int32), centers, members,
                     np.flatnonzero(counts == 0))


def reference_features(points, rows, center, features) -> np.ndarray:
    """Feature rows (len(rows), F) float32 for the given input rows of a pillar centred at `center`."""
    p = np.asarray(points)
    t = p.dtype.type
    sel = p[rows]
    cols = []
    for f in features:
        if f in ("x", "y", "z"):
            cols.append(sel[:, "xyz".index(f)])
        elif f == "dx":
            cols.append(sel[:, 0] - t(center[0]))
        elif f == "dy":
            cols.append(sel[:, 1] - t(center[1]))
        elif f == "dz":
            cols.append(sel[:, 2])
        else:
            cols.append(sel[:, int(f[1:])])
    return np.stack(cols, 1).astype(np.float32)


def test_reference_on_a_hand_checked_cloud():
    """The reference itself, on a cloud small enough to check by hand (2x2 grid of 1 m cells on [0,2)^2)."""
    pts = np.array([[0.5, 0.5, 0.0],   # cell 0
                    [1.5, 0.5, 0.0],   # cell 1
                    [1.2, 0.1, 0.0],   # cell 1
                    [0.5, 1.5, 0.0],   # cell 2
                    [2.0, 0.5, 0.0],   # x == hi: out (half-open)
                    [np.nan, 0.5, 0.0],
                    [1.5, 1.5, 9.0],   # z out of range
                    [0.7, 0.2, 1.0]], np.float32)  # cell 0
    ref = reference_pillar_group(pts, (0, 2), (0, 2), (-1, 2), (2, 2), num_pillars=2)
    assert ref.cells.tolist() == [0, 1]         # counts 2, 2, 1: the tie goes to the lower cell
    assert ref.counts.tolist() == [2, 2]
    assert [m.tolist() for m in ref.members] == [[0, 7], [1, 2]]
    assert ref.centers.tolist() == [[0.5, 0.5, 0.0], [1.5, 0.5, 0.0]]
    few = reference_pillar_group(pts, (0, 2), (0, 2), (-1, 2), (2, 2), num_pillars=4)
    assert few.cells.tolist() == [0, 1, 2] and few.empty_cells.tolist() == [3]
    f = reference_features(pts, np.array([2]), few.centers[1], ("dx", "dy", "z", "x"))
    np.testing.assert_allclose(f, [[1.2 - 1.5, 0.1 - 0.5, 0.0, 1.2]], rtol=1e-6)
