"""Polygons of a metric cache from their WKB (ISO, polygons only), without shapely: rings as numpy arrays."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from mojito.scoring.scene import PolygonSet


_BOX_WKB_LEN = 1 + 4 + 4 + 4 + 5 * 16  # one ring of 5 points (4 corners + closing vertex)


_D2 = struct.Struct("<2d")


_D2_BE = struct.Struct(">2d")


_U32 = struct.Struct("<I")


_U32_BE = struct.Struct(">I")


def parse_polygon_wkb(data: bytes) -> list[np.ndarray]:
    """Rings (open, (K, 2)) of one WKB Polygon."""
    return [
        np.frombuffer(data, dtype="<f8" if little else ">f8", count=2 * k, offset=off).reshape(k, 2)
        for little, off, k, _ in _polygon_rings(data)
    ]


def _polygon_rings(data: Any) -> list[tuple[bool, int, int, int]]:
    """(little-endian, byte offset, open vertex count, stored vertex count) of each ring of one WKB
    Polygon; the closing vertex (a last vertex equal to the first) is not counted in the open count."""
    if not isinstance(data, (bytes, bytearray)):
        raise ValueError(f"a WKB polygon is {type(data).__name__}, not bytes")
    if len(data) < 9:
        raise ValueError("truncated WKB polygon")
    little = data[0] == 1
    u32, d2 = (_U32, _D2) if little else (_U32_BE, _D2_BE)
    (gtype,) = u32.unpack_from(data, 1)
    if gtype != 3:
        raise ValueError(f"WKB geometry type {gtype} is not a Polygon")
    (nrings,) = u32.unpack_from(data, 5)
    off, rings, size = 9, [], len(data)
    for _ in range(nrings):
        if off + 4 > size:
            raise ValueError("truncated WKB polygon")
        (npts,) = u32.unpack_from(data, off)
        off += 4
        if off + 16 * npts > size:
            raise ValueError("truncated WKB polygon")
        k = npts
        if npts > 1 and d2.unpack_from(data, off) == d2.unpack_from(data, off + 16 * (npts - 1)):
            k -= 1  # the closing vertex (compared as floats, as np.array_equal does)
        rings.append((little, off, k, npts))
        off += 16 * npts
    return rings


def polygon_set(wkbs: list) -> PolygonSet:
    """A `PolygonSet` of WKB polygons in one pass: the same vertices, ring and polygon starts (and the same
    errors) as `PolygonSet.from_list` of the parsed rings, with one numpy call for all coordinates."""
    chunks: list[bytes] = []
    ring_start, poly_ring_start = [0], [0]
    n = 0
    for w in wkbs:
        rings = _polygon_rings(w)
        if not rings:
            raise ValueError("a WKB polygon has no rings")
        for little, off, k, _ in rings:
            d2 = _D2 if little else _D2_BE
            if k > 1 and d2.unpack_from(w, off) == d2.unpack_from(w, off + 16 * (k - 1)):
                k -= 1  # PolygonSet.from_list drops a (second) repeated closing vertex too
            if k < 3:
                raise ValueError(f"a polygon ring needs at least 3 distinct vertices, got {k}")
            part = bytes(w[off : off + 16 * k])
            chunks.append(part if little else np.frombuffer(part, ">f8").astype("<f8").tobytes())
            n += k
            ring_start.append(n)
        poly_ring_start.append(len(ring_start) - 1)
    xy = np.frombuffer(bytearray(b"".join(chunks)), dtype="<f8").reshape(-1, 2) if chunks else np.zeros((0, 2))
    return PolygonSet(xy, np.asarray(ring_start, np.int64), np.asarray(poly_ring_start, np.int64))


def box_corners_from_wkb(wkbs: list[bytes]) -> np.ndarray:
    """Corners (M, 4, 2) of M box polygons, batch-parsed when all are little-endian 5-point rings."""
    if not wkbs:
        return np.zeros((0, 4, 2))
    blob = b"".join(wkbs)
    if len(blob) == _BOX_WKB_LEN * len(wkbs):
        rows = np.frombuffer(blob, dtype=np.uint8).reshape(len(wkbs), _BOX_WKB_LEN)
        head = rows[:, :13]
        expected = np.frombuffer(b"\x01\x03\x00\x00\x00\x01\x00\x00\x00\x05\x00\x00\x00", np.uint8)
        if np.all(head == expected):
            pts = rows[:, 13:].copy().view("<f8").reshape(len(wkbs), 5, 2)
            return np.ascontiguousarray(pts[:, :4])
    out = np.empty((len(wkbs), 4, 2))
    for i, w in enumerate(wkbs):
        rings = parse_polygon_wkb(w)
        if len(rings) != 1 or len(rings[0]) != 4:
            raise ValueError("an object box polygon is not a 4-corner ring")
        out[i] = rings[0]
    return out
