"""Reading official NAVSIM metric caches (v1.1 and v2.x) without nuPlan or NAVSIM installed.

A metric cache is `lzma.compress(pickle.dumps(MetricCache))` (docs/navsim_scoring.md). It is read by a
restricted unpickler (`unpickle`) into inert records, whose WKB polygons are parsed (`wkb`) and which are
converted into a `ScoringScene` of numpy arrays (`convert`).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Iterator

from mojito.scoring.metric_cache.convert import scene_from_cache
from mojito.scoring.metric_cache.unpickle import Record, UnsafeCacheError, read_records
from mojito.scoring.scene import ScoringScene

__all__ = ["UnsafeCacheError", "iter_metric_cache_folder", "load_metric_cache"]


def load_metric_cache(path: str | Path) -> ScoringScene:
    """Reads an official NAVSIM metric cache file (v1.1 or v2.x) into a `ScoringScene`.

    Raises `UnsafeCacheError` for a pickle naming any class a metric cache never holds, and ValueError
    for a truncated or malformed file (with the path and the reason)."""
    import gc

    # the cyclic collector stays paused through the conversion too: re-enabled after the unpickling, its
    # first young-generation pass would walk every record of the cache just built (and find nothing)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _load(Path(path))
    finally:
        if was_enabled:
            gc.enable()


def _load(path: Path) -> ScoringScene:
    try:
        cache = read_records(path)  # its ValueErrors (UnsafeCacheError among them) name the file
    except OSError as err:
        raise ValueError(f"{path}: cannot read the metric cache ({err.strerror or err})") from err
    if type(cache).__name__ != "MetricCache" or not isinstance(cache, Record):
        raise ValueError(f"{path}: the pickle holds {type(cache).__name__}, not a MetricCache")
    try:
        return scene_from_cache(cache, str(path))
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
    except (KeyError, AttributeError, TypeError, IndexError, OverflowError, MemoryError, RecursionError) as err:
        raise ValueError(f"{path}: metric cache lacks an expected field ({type(err).__name__}: {err})") from err


def iter_metric_cache_folder(root: str | Path) -> Iterator[tuple[str, Path]]:
    """(token, file) of every cache of a NAVSIM metric-cache folder: the `metadata/*.csv` index when
    present (first line a header, then one file path per line; relative paths resolved under `root`), else
    the layout `<log>/unknown/<token>/metric_cache.pkl`. The token is the file's parent folder name."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: not a metric-cache folder")
    csvs = sorted((root / "metadata").glob("*.csv")) if (root / "metadata").is_dir() else []
    seen: set[Path] = set()
    if csvs:
        for index in csvs:
            with open(index, newline="") as fh:
                rows = list(csv.reader(fh))
            for row in rows[1:]:
                if not row or not row[0].strip():
                    continue
                p = Path(row[0].strip())
                if not p.is_absolute():
                    p = root / p
                if not p.exists():  # an index written on another machine: re-root at this folder
                    parts = p.parts
                    if len(parts) >= 4:
                        p = root.joinpath(*parts[-4:])
                if p not in seen:
                    seen.add(p)
                    yield p.parent.name, p
        return
    for p in sorted(root.glob("*/*/*/metric_cache.pkl")):
        yield p.parent.name, p
