"""On-disk feature cache: decode JPEGs and PCDs once, train from small .npz files.

    <root>/<FeatureConfig.key()>/config.json     the configuration that produced the entries
    <root>/<FeatureConfig.key()>/<token>.npz     one scene: the feature arrays + a JSON `meta` record

A different configuration lands in a different folder, so it never reads another's entries. Each entry's
meta holds the configuration key, the scene token, a fingerprint of its source files (path, size, mtime) and a
BLAKE2 digest of its arrays: a truncated or corrupted file, a changed source, or an entry of another
configuration is detected and rebuilt, never used.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Iterable

import numpy as np
from tqdm import tqdm

from mojito.data.features import FeatureConfig, build_features
from mojito.data.openscene import Scene


class StaleEntry(ValueError):
    """A cache entry that is missing, unreadable, corrupt or built from other inputs."""


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.blake2b(digest_size=16)
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def source_fingerprint(scene: Scene, cfg: FeatureConfig) -> list[list]:
    """(relative path, size, mtime_ns) of every file the scene's features are computed from."""
    paths = scene.sensor_paths(cfg.cameras, lidar=cfg.lidar)
    out = []
    for p in paths:
        try:
            st = p.stat()
        except OSError as err:
            raise ValueError(f"{p}: sensor file missing ({err.strerror})") from err
        out.append([str(p.relative_to(scene.sensor_root)), st.st_size, st.st_mtime_ns])
    return out


class FeatureCache:
    """Feature entries of one configuration under `root`."""

    def __init__(self, root: str | Path, cfg: FeatureConfig) -> None:
        self.cfg = cfg
        self.dir = Path(root) / cfg.key()
        self.dir.mkdir(parents=True, exist_ok=True)
        conf = self.dir / "config.json"
        if not conf.exists():
            conf.write_text(json.dumps(asdict(cfg), indent=1))

    def path(self, token: str) -> Path:
        return self.dir / f"{token}.npz"

    def write(self, features: dict, fingerprint: list) -> None:
        """Stores one scene's features atomically (a temp file renamed into place)."""
        token = str(features["token"])
        arrays = {k: np.asarray(v) for k, v in features.items() if k != "token"}
        meta = {"key": self.cfg.key(), "token": token, "sources": fingerprint, "digest": _digest(arrays)}
        tmp = self.dir / f".{token}.{os.getpid()}.tmp"
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
        os.replace(tmp, self.path(token))

    def load(self, token: str, fingerprint: list | None = None) -> dict:
        """The entry's arrays (+ token); StaleEntry if it is absent, corrupt, of another configuration, or —
        when `fingerprint` is given — built from different source files."""
        path = self.path(token)
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except FileNotFoundError as err:
            raise StaleEntry(f"{path}: not cached") from err
        except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, KeyError, RuntimeError,
                NotImplementedError) as err:  # a damaged zip directory can claim encryption or another codec
            raise StaleEntry(f"{path}: unreadable cache entry ({type(err).__name__}: {err})") from err
        try:
            meta = json.loads(arrays.pop("meta").tobytes().decode())
        except (KeyError, ValueError) as err:
            raise StaleEntry(f"{path}: cache entry without a valid meta record") from err
        if not isinstance(meta, dict):
            raise StaleEntry(f"{path}: the meta record is a {type(meta).__name__}, not a mapping")
        if meta.get("key") != self.cfg.key() or meta.get("token") != token:
            raise StaleEntry(f"{path}: built for configuration {meta.get('key')} / token {meta.get('token')}")
        if meta.get("digest") != _digest(arrays):
            raise StaleEntry(f"{path}: contents do not match their digest (corrupt)")
        if fingerprint is not None and meta.get("sources") != fingerprint:
            raise StaleEntry(f"{path}: its source files changed since it was built")
        arrays["token"] = token
        return arrays

    def is_valid(self, scene: Scene) -> bool:
        try:
            self.load(scene.token, source_fingerprint(scene, self.cfg))
            return True
        except StaleEntry:
            return False

    def build(self, scenes: Iterable[Scene], workers: int = 0, progress: bool = True) -> dict[str, int]:
        """Computes every missing or stale entry in worker processes; returns counts (built, reused)."""
        scenes = list(scenes)
        todo = [s for s in tqdm(scenes, desc="check cache", disable=not progress, leave=False) if not self.is_valid(s)]
        workers = workers or min(len(todo), os.cpu_count() or 1)
        bar = tqdm(total=len(todo), desc=f"cache {self.cfg.key()}", unit="scene", disable=not progress)
        if workers <= 1:
            for s in todo:
                _build_one(self.dir.parent, self.cfg, s)
                bar.update()
        elif todo:
            with ProcessPoolExecutor(workers) as pool:
                chunk = max(1, len(todo) // (8 * workers))
                for _ in pool.map(_build_job, [(self.dir.parent, self.cfg, s) for s in todo], chunksize=chunk):
                    bar.update()
        bar.close()
        return {"built": len(todo), "reused": len(scenes) - len(todo)}


def _build_one(root: Path, cfg: FeatureConfig, scene: Scene) -> str:
    cache = FeatureCache(root, cfg)
    cache.write(build_features(scene, cfg), source_fingerprint(scene, cfg))
    return scene.token


def _build_job(job: tuple) -> str:
    return _build_one(*job)
