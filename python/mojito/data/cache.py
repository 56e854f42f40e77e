"""On-disk feature cache: decode JPEGs and PCDs once, train from small .npz files.

    <root>/<FeatureConfig.key()>/config.json     the configuration that produced the entries
    <root>/<FeatureConfig.key()>/<token>.npz     one scene: the feature arrays + a JSON `meta` record
    <root>/<FeatureConfig.key()>/skipped*.tsv    scenes that could not be built (a sensor file missing), why

A different configuration lands in a different folder, so it never reads another's entries. Each entry's
meta holds the configuration key, the scene token, a fingerprint of its source files (path, size, mtime) and a
BLAKE2 digest of its arrays: a truncated or corrupted file, a changed source, or an entry of another
configuration is detected and rebuilt, never used. A scene whose sensor files are missing or unreadable is
skipped and listed with its reason (NAVSIM ships sensor blobs only for its splits' own frames); every other
scene is built, and a rerun builds what is still missing. `shard=(k, n)` builds one n-th of the scenes (chosen
by a hash of the token), so machines sharing the folder build one cache between them.
"""

from __future__ import annotations

import hashlib
import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Iterable

import numpy as np
from tqdm import tqdm

from mojito.data.features import FeatureConfig, build_features
from mojito.data.openscene import Scene
from mojito.npz import NPZ_ERRORS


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
        if not conf.exists():  # written atomically: shards on several machines may create it at once
            tmp = conf.with_name(f".config.json.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(asdict(cfg), indent=1))
            os.replace(tmp, conf)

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
        except NPZ_ERRORS as err:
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
        except (StaleEntry, ValueError):  # ValueError: a source file is missing, so the entry cannot be current
            return False

    def build(self, scenes: Iterable[Scene], workers: int = 0, progress: bool = True,
              shard: tuple[int, int] | None = None) -> dict[str, int]:
        """Computes every missing or stale entry (of `shard` = (k, n): the scenes whose token hashes to k mod n)
        in worker processes; returns counts: built, reused, skipped (listed in `skipped_path(shard)`)."""
        scenes = list(scenes)
        if shard is not None:
            k, n = shard
            if not (isinstance(k, int) and isinstance(n, int) and 0 <= k < n):
                raise ValueError(f"shard must be (k, n) with 0 <= k < n, got {shard}")
            scenes = [s for s in scenes if token_shard(s.token, n) == k]
        todo = [s for s in tqdm(scenes, desc="check cache", disable=not progress, leave=False) if not self.is_valid(s)]
        workers = workers or min(len(todo), os.cpu_count() or 1)
        bar = tqdm(total=len(todo), desc=f"cache {self.cfg.key()}", unit="scene", disable=not progress)
        skipped: dict[str, str] = {}
        if workers <= 1:
            results = map(_build_job, [(self.dir.parent, self.cfg, s) for s in todo])
        else:
            pool = ProcessPoolExecutor(workers)
            chunk = max(1, len(todo) // (8 * workers))
            results = pool.map(_build_job, [(self.dir.parent, self.cfg, s) for s in todo], chunksize=chunk)
        try:
            for token, reason in results:
                if reason is not None:
                    skipped[token] = reason
                bar.update()
        finally:
            if workers > 1:
                pool.shutdown()
            bar.close()
        self._write_skipped(skipped, shard)
        return {"built": len(todo) - len(skipped), "reused": len(scenes) - len(todo), "skipped": len(skipped)}

    def skipped_path(self, shard: tuple[int, int] | None = None) -> Path:
        """The report of the scenes the last build (of this shard) could not build: token, reason."""
        return self.dir / ("skipped.tsv" if shard is None else f"skipped.shard-{shard[0]}-of-{shard[1]}.tsv")

    def skipped(self) -> dict[str, str]:
        """token -> reason of every scene listed in this cache's skip reports (all shards)."""
        out: dict[str, str] = {}
        for report in sorted(self.dir.glob("skipped*.tsv")):
            for line in report.read_text().splitlines()[1:]:
                token, _, reason = line.partition("\t")
                out[token] = reason
        return out

    def _write_skipped(self, skipped: dict[str, str], shard: tuple[int, int] | None) -> None:
        path = self.skipped_path(shard)
        if not skipped:
            path.unlink(missing_ok=True)
            return
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text("token\treason\n" + "".join(f"{t}\t{r}\n" for t, r in sorted(skipped.items())))
        os.replace(tmp, path)


def token_shard(token: str, n: int) -> int:
    """Which of `n` shards builds a scene: a stable hash of its token (the same on every machine)."""
    return int.from_bytes(hashlib.blake2b(token.encode(), digest_size=8).digest(), "little") % n


def _build_job(job: tuple) -> tuple[str, str | None]:
    """(token, None) when the entry was written, (token, reason) when a sensor file is missing or unreadable."""
    root, cfg, scene = job
    try:
        fingerprint = source_fingerprint(scene, cfg)
        features = build_features(scene, cfg)
    except ValueError as err:  # the readers name the file and what is wrong with it
        FeatureCache(root, cfg).path(scene.token).unlink(missing_ok=True)  # an entry of sources now gone
        return scene.token, str(err).replace("\t", " ").replace("\n", " ")
    FeatureCache(root, cfg).write(features, fingerprint)
    return scene.token, None
