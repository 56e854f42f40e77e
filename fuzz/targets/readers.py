"""Fuzz targets of the pickle- and npz-based readers: NAVSIM metric caches, OpenScene logs, NAVSIM submissions,
our scene files.

Each reader must return what it promises or raise ValueError/TypeError (UnsafePickleError is a ValueError).
Seeds: files the package writes itself (logs as OpenScene pickles them, submissions in both formats, scene
files); the official metric caches of the shared NAVSIM vectors when present, as they are and decompressed."""

from __future__ import annotations

import io
import lzma
import pickle
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from fuzz.targets import Target, scratch_file, shared_dir

PICKLE_WORDS = (b"\x80\x05", b"\x80\x04", b"\x80\x02", b"numpy._core.numeric", b"numpy.core.multiarray",
                b"_frombuffer", b"_reconstruct", b"ndarray", b"dtype", b"builtins", b"R", b"b", b"\x93", b"\x95")


def _metric_cache(data: bytes) -> None:
    from mojito.scoring import ScoringScene, load_metric_cache

    path = scratch_file("metric_cache.pkl")
    path.write_bytes(data)
    assert isinstance(load_metric_cache(path), ScoringScene)


def _log(data: bytes) -> None:
    from mojito.data import load_log

    path = scratch_file("log.pkl")
    path.write_bytes(data)
    frames = load_log(path)
    assert isinstance(frames, list) and all(isinstance(f, dict) for f in frames)


def _submission(data: bytes) -> None:
    from mojito.scoring.submission import read_submission

    path = scratch_file("submission.pkl")
    path.write_bytes(data)
    sub = read_submission(path)
    for poses in sub.trajectories().values():
        assert poses.ndim == 2 and poses.shape[1] == 3 and poses.dtype == np.float64


def _scene_file(data: bytes) -> None:
    from mojito.scoring import ScoringScene, load_scene

    path = scratch_file("scene.npz")
    path.write_bytes(data)
    assert isinstance(load_scene(path), ScoringScene)


def _frames(n: int) -> list[dict]:
    rng = np.random.default_rng(n)
    return [{"token": f"{k:016x}", "timestamp": 500_000 * k, "ego2global_translation": rng.normal(0, 10, 3),
             "ego2global_rotation": np.array([1.0, 0.0, 0.0, 0.0]), "ego_dynamic_state": [1.0, 0.0, 0.1, 0.0],
             "driving_command": np.array([0, 1, 0, 0]), "roadblock_ids": ["a"], "cams": {},
             "anns": {"gt_boxes": rng.normal(0, 1, (2, 7)).astype(np.float32), "gt_names": np.array(["car", "ped"])}}
            for k in range(n)]


def _log_seeds() -> dict[str, bytes]:
    return {f"log_p{p}.pkl": pickle.dumps(_frames(3), protocol=p) for p in (2, 4, 5)}


def _submission_seeds() -> dict[str, bytes]:
    from mojito.scoring.submission import write_submission

    rng = np.random.default_rng(0)
    plans = {f"{i:016x}": rng.normal(0, 5, (8, 3)) for i in range(2)}
    out = {}
    for fmt in ("v1", "v2"):
        path = scratch_file(f"seed_{fmt}.pkl")
        path.unlink(missing_ok=True)
        write_submission(path, plans, team_name="t", authors=["a"], email="e", institution="i", country="c",
                         format=fmt)
        out[f"submission_{fmt}.pkl"] = path.read_bytes()
    return out


def _scene_seeds() -> dict[str, bytes]:
    from mojito.scoring.scene import scene_to_bytes
    from mojito.synth.world import WorldConfig, make_world
    from mojito.synth.writer import SynthConfig, log_frames, scoring_scenes

    cfg = SynthConfig(logs=1, seed=0, width=32, height=18, world=WorldConfig(num_frames=15))
    world = make_world(0, 0, cfg.world)
    scene = scene_to_bytes(scoring_scenes(world, log_frames(world, cfg), cfg)[0])
    # found fuzzing: an array header numpy cannot tokenize (an unclosed bracket) raised tokenize.TokenError;
    # the member is rewritten whole, so its CRC holds and numpy reaches the header
    with zipfile.ZipFile(io.BytesIO(scene)) as z:
        members = {name: z.read(name) for name in z.namelist()}
    first = next(name for name in members if name != "header.json.npy")
    members[first] = members[first].replace(b"{'descr'", b"{('descr", 1)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for name, data in members.items():
            z.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), data)
    return {"scene.npz": scene, "regress_npy_header_token_error.npz": out.getvalue()}


def _official_caches() -> list:
    root = shared_dir()
    return sorted((root / "navsim_vectors").glob("v[12]/*.pkl"))[:12] if root else []


def _official_caches_decompressed() -> list:
    """The official caches as plain pickles (the reader takes those too), so that mutations reach the unpickler
    rather than the xz layer, whose checksum refuses nearly every mutant."""
    folder = Path(tempfile.gettempdir()) / "mojito-fuzz-plain-caches"
    folder.mkdir(exist_ok=True)
    out = []
    for path in _official_caches():
        plain = folder / f"{path.parent.name}_{path.name}"
        if not plain.is_file():
            plain.write_bytes(lzma.decompress(path.read_bytes()))
        out.append(plain)
    return out


TARGETS = [
    Target(name="metric_cache", run=_metric_cache, seeds=lambda: {}, external_seeds=_official_caches,
           dictionary=PICKLE_WORDS, max_size=1 << 18),
    Target(name="metric_cache_pickle", run=_metric_cache, seeds=lambda: {},
           external_seeds=_official_caches_decompressed, dictionary=PICKLE_WORDS, max_size=1 << 19),
    Target(name="openscene_log", run=_log, seeds=_log_seeds, dictionary=PICKLE_WORDS, max_size=1 << 14),
    Target(name="submission", run=_submission, seeds=_submission_seeds, dictionary=PICKLE_WORDS, max_size=1 << 14),
    Target(name="scene_file", run=_scene_file, seeds=_scene_seeds, dictionary=(b"PK\x03\x04", b"header.json",
                                                                               b"format_version", b"\x93NUMPY"),
           max_size=1 << 16),
]
