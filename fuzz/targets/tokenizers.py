"""Fuzz targets `pillar_group` and `fps_knn_group`: the tokenisers' arguments decoded from the input bytes.

Each byte string decodes (deterministically; missing bytes read as zero) into a cloud (dtype, size,
columns, memory layout, scale, scattered special values), ranges, sizes, features, padding, seed and, for
pillar_group, sometimes a batch. Numbers come mostly from the edges: 0, FLT_MIN, 1e18, +-1e38, 3.4e38, 1e39,
1e308, inf, nan, and sizes such as 2^24 and 2^31 - 1. The oracle checks the tokens' shapes and invariants
(cells inside the grid, counts, finite coordinates) whenever a call returns."""

from __future__ import annotations

import random
import struct

import numpy as np

from fuzz.targets import Target

FLOATS = (0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 4.0, 16.0, -16.0, 32.0, 100.0, 1e-45, 1.1754943508222875e-38, 1e-40,
          1e-300, 1e18, -1e18, 1e19, 1e30, 1e38, -1e38, 9.9e37, 3e38, -3e38, 3.4028235e38, 1e39, -1e39, 1e308,
          -1e308, float("inf"), float("-inf"), float("nan"), 2.0**24, 2.0**31)
INTS = (0, -1, 2**10, 2**12, 2**15, 2**16, 2**20, 2**24, 2**24 + 1, 2**31 - 1, 2**31, 2**63)
MODERATE = (1.0, 4.0, 16.0, 32.0, 100.0, 0.25, 3.0, 10.0)
FEATURES = ("x", "y", "z", "dx", "dy", "dz", "c0", "c1", "c2", "c3")
BAD_FEATURES = ("c4", "c5", "c9", "c-1", "w", "", "c99999999999")


class ByteReader:
    """Values drawn from a byte string, front to back; past its end every byte reads as 0."""

    def __init__(self, data: bytes):
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk + bytes(n - len(chunk))

    def byte(self) -> int:
        return self.take(1)[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def choice(self, options: tuple):
        return options[self.byte() % len(options)]

    def number(self) -> float:
        """A moderate value, an edge value, a small integer, or any float64 bit pattern."""
        b = self.byte()
        if b < 100:
            return self.choice(MODERATE) * (1 if b % 2 else -1)
        if b < 200:
            return self.choice(FLOATS)
        if b < 245:
            return float(b - 222)
        return struct.unpack("<d", self.take(8))[0]

    def count(self) -> int:
        """A size: small (1-64) most often, else an edge value or any int32."""
        b = self.byte()
        if b < 224:
            return 1 + b % 64
        if b < 250:
            return self.choice(INTS)
        return self.u32() - 2**31

    def feature(self) -> str:
        return self.choice(FEATURES) if self.byte() < 250 else self.choice(BAD_FEATURES)

    def range(self, default: tuple[float, float]) -> tuple[float, float]:
        mode = self.byte() % 8
        if mode < 5:
            return default
        lo = self.number()
        with np.errstate(all="ignore"):
            return (lo, self.number()) if mode == 5 else (lo, float(np.float64(lo) + abs(np.float64(self.number()))))

    def cloud(self) -> np.ndarray:
        dtype = self.choice((np.float32, np.float64))
        m = self.byte() * self.choice((1, 1, 1, 4, 16))
        c = 3 + self.byte() % 4
        rng = np.random.default_rng(self.u32())
        scale, offset = self.number(), self.number()
        with np.errstate(all="ignore"):
            pts = rng.uniform(-1.0, 1.0, (m, c)) * scale + offset
            for _ in range(self.byte() % 8):
                if m:
                    pts[self.u32() % m, self.byte() % c] = self.number()
            pts = pts.astype(dtype)
        layout = self.byte() % 4
        if layout == 1:
            return np.asfortranarray(pts)
        if layout == 2:
            return pts[::-1]
        if layout == 3:
            wide = np.zeros((m, c + 2), dtype)
            wide[:, 1:c + 1] = pts
            return wide[:, 1:c + 1]
        return pts


def _check_tokens(tok, k: int, n: int, features: tuple, cells_in_grid: int | None) -> None:
    """Shapes and invariants of (batched) tokens: real tokens have a cell in the grid (or a valid row) and
    a positive count; padding has count 0; centres are finite, and so are the coordinate features."""
    points, centers, cells, counts, mask = (np.asarray(v) for v in tok)
    assert points.shape[-3:] == (k, n, len(features)) and centers.shape[-2:] == (k, 3)
    assert cells.shape == counts.shape == mask.shape == points.shape[:-2]
    assert (counts[mask] >= 1).all() and (counts[~mask] == 0).all()
    assert (cells[mask] >= 0).all()
    if cells_in_grid is not None:
        assert (cells < cells_in_grid).all() and (cells >= -1).all()
    assert np.isfinite(centers).all()
    for j, f in enumerate(features):  # one feature at a time: no copy of a large output
        assert f.startswith("c") or np.isfinite(points[..., j]).all(), f


def pillar(data: bytes) -> None:
    import mojito

    r = ByteReader(data)
    opts = dict(x_range=r.range((0.0, 32.0)), y_range=r.range((-16.0, 16.0)), z_range=r.range((-3.0, 100.0)),
                grid=(r.count(), r.count()), num_pillars=r.count(), points_per_pillar=r.count(),
                features=tuple(r.feature() for _ in range(1 + r.byte() % 5)),
                pad="edge" if r.byte() >= 248 else r.choice(("empty_cells", "zeros")))
    seed = r.u64()
    if r.byte() % 4 == 0:
        clouds = [r.cloud() for _ in range(r.byte() % 4)]
        tok = mojito.pillar_group_batch(clouds, seeds=seed, num_threads=1 + r.byte() % 2, **opts)
    else:
        tok = mojito.pillar_group(r.cloud(), seed=seed, **opts)
    _check_tokens(tok, opts["num_pillars"], opts["points_per_pillar"], opts["features"],
                  opts["grid"][0] * opts["grid"][1])


def fps_knn(data: bytes) -> None:
    import mojito

    r = ByteReader(data)
    g, s = r.count(), r.count()
    seed = r.u64() if r.byte() % 2 else None
    pts = r.cloud()
    tok = mojito.fps_knn_group(pts, num_groups=g, group_size=s, seed=seed)
    _check_tokens(tok, g, s, ("dx", "dy", "dz"), None)
    valid = int(np.isfinite(pts[:, :3]).all(1).sum())
    assert int(tok.mask.sum()) == min(g, valid) and (tok.cells[tok.mask] < len(pts)).all()


def random_seeds(count: int, salt: int) -> dict[str, bytes]:
    """Byte strings of 48-256 random bytes: each decodes to some mix of valid and edge arguments."""
    rng = random.Random(salt)
    return {f"random_{i:02d}.bin": rng.randbytes(rng.randint(48, 256)) for i in range(count)}


TARGETS = [
    Target(name="pillar_group", run=pillar, seeds=lambda: random_seeds(24, 1), max_size=512),
    Target(name="fps_knn_group", run=fps_knn, seeds=lambda: random_seeds(24, 2), max_size=512),
]
