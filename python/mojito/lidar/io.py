"""Point-cloud files: PCD (ascii, binary, binary_compressed, any field type; read by our checked C++ reader,
written through PCL), nuScenes and KITTI raw `.bin` scans, and `read_lidar` choosing by file name."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ._arrays import as_count, is_torch

NUSCENES_FIELDS = ("x", "y", "z", "intensity", "ring")
KITTI_FIELDS = ("x", "y", "z", "reflectance")
_PCD_TYPES = {"f4": ("F", 4), "f8": ("F", 8), "i1": ("I", 1), "i2": ("I", 2), "i4": ("I", 4), "i8": ("I", 8),
              "u1": ("U", 1), "u2": ("U", 2), "u4": ("U", 4), "u8": ("U", 8)}


class LidarFileNotFoundError(FileNotFoundError, ValueError):
    """A cloud file that does not exist (both a FileNotFoundError and a ValueError)."""


def _path(path: Any) -> str:
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    p = os.fspath(path)
    if isinstance(p, bytes):
        p = os.fsdecode(p)
    if not os.path.isfile(p):
        raise LidarFileNotFoundError(2, "no such point-cloud file", p)
    return p


def read_pcd(path: str | os.PathLike, *, dtype: Any = np.float32) -> tuple[np.ndarray, list[str]]:
    """A PCD file as an (M, F) array (float32, or float64 for exact 32-bit integer fields) and its field names.

    M = WIDTH*HEIGHT (organised clouds keep their NaN points); a field of COUNT n becomes n columns
    name_0..name_{n-1}. Missing, corrupt or truncated files raise ValueError (LidarFileNotFoundError for a
    missing one). The header is read strictly, so that no header means two things: a repeated key, a line of
    only whitespace, a malformed value or a size the file cannot hold is an error naming what was wrong.
    """
    dt = np.dtype(dtype)
    if dt not in (np.float32, np.float64):
        raise TypeError(f"dtype must be float32 or float64, got {dt}")
    from .. import _core

    values, names = _core.read_pcd(_path(path), dt == np.float64)
    return values, list(names)


def write_pcd(path: str | os.PathLike, points: Any, fields: Sequence[str], *, encoding: str = "binary",
              types: Sequence[Any] | None = None) -> None:
    """Write an (M, F) array as a PCD file through PCL's writer (`encoding` ascii, binary or
    binary_compressed; `types` numpy dtypes per field, default float32; integers saturate, NaN -> 0)."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    arr = points.detach().numpy() if is_torch(points) else np.asarray(points)
    if arr.ndim != 2:
        raise ValueError(f"points must be 2-D (M, F), got shape {arr.shape}")
    if arr.dtype not in (np.float32, np.float64) or not arr.dtype.isnative or not arr.flags.aligned:
        arr = np.ascontiguousarray(arr, dtype=np.float64)
    fields = [str(f) for f in fields]
    types = [np.float32] * len(fields) if types is None else list(types)
    pcd_types = []
    for t in types:
        key = np.dtype(t).str[1:]
        if key not in _PCD_TYPES:
            raise TypeError(f"unsupported PCD field type {np.dtype(t)}: use float32/64 or (u)int8/16/32/64")
        pcd_types.append(_PCD_TYPES[key])
    from .. import _core

    _core.write_pcd(os.fspath(path), arr, fields, pcd_types, encoding)


def read_bin(path: str | os.PathLike, columns: int) -> np.ndarray:
    """A headerless little-endian float32 scan with `columns` values per point, as (M, columns) float32.

    `columns` must be an int >= 1 (a float such as 2.7 is refused rather than truncated to 2)."""
    cols = as_count(columns, "columns")
    from .. import _core

    return _core.read_bin(_path(path), cols)


def read_nuscenes_bin(path: str | os.PathLike) -> np.ndarray:
    """A nuScenes LIDAR_TOP `.pcd.bin`: (M, 5) float32 x y z intensity ring (sensor frame)."""
    return read_bin(path, 5)


def read_kitti_bin(path: str | os.PathLike) -> np.ndarray:
    """A KITTI velodyne `.bin`: (M, 4) float32 x y z reflectance."""
    return read_bin(path, 4)


def read_lidar(path: str | os.PathLike) -> tuple[np.ndarray, list[str]]:
    """Any supported cloud file by its name: `.pcd` (PCD), `.pcd.bin` (nuScenes), `.bin` (KITTI)."""
    p = _path(path)
    name = Path(p).name.lower()
    if name.endswith(".pcd.bin"):
        return read_nuscenes_bin(p), list(NUSCENES_FIELDS)
    if name.endswith(".bin"):
        return read_kitti_bin(p), list(KITTI_FIELDS)
    if name.endswith(".pcd"):
        return read_pcd(p)
    raise ValueError(f"unknown point-cloud file type '{p}': expected .pcd, .pcd.bin (nuScenes) or .bin (KITTI)")
