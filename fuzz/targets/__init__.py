"""Fuzz targets: a Target wraps a function of bytes. Every module in this package that defines
`TARGETS = [Target(...), ...]` is found by `load_targets`; `resolve` also takes "module:attribute" names
(targets defined outside this package, e.g. in tests)."""

from __future__ import annotations

import importlib
import os
import pkgutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

CORPUS = Path(__file__).resolve().parents[1] / "corpus"


@dataclass(frozen=True)
class Target:
    """One thing to fuzz.

    name      the name `python -m fuzz run NAME` takes
    run       the code under test, called with one input; it must return or raise one of `expected`
    expected  the exception types that mean "input refused" (anything else escaping is a finding)
    seeds     named seed inputs the target builds itself; `python -m fuzz seeds NAME` writes them to
              fuzz/corpus/NAME/, which (with `external_seeds`) starts every run
    external_seeds  seed files from outside the repository, used when present (real data)
    dictionary      byte strings the mutator splices in (keywords, magic numbers)
    max_size  mutated inputs grow to at most max(max_size, the parent's size)
    """

    name: str
    run: Callable[[bytes], object]
    expected: tuple[type[BaseException], ...] = (ValueError, TypeError)
    seeds: Callable[[], dict[str, bytes]] = field(default=lambda: {})
    external_seeds: Callable[[], list[Path]] = field(default=lambda: [])
    dictionary: tuple[bytes, ...] = ()
    max_size: int = 1 << 16

    @property
    def corpus_dir(self) -> Path:
        return CORPUS / self.name

    def corpus(self) -> list[bytes]:
        """The committed corpus and the external seeds that exist, in a fixed order."""
        files = sorted(self.corpus_dir.glob("*")) if self.corpus_dir.is_dir() else []
        return [p.read_bytes() for p in files + [p for p in self.external_seeds() if p.is_file()]]


def load_targets() -> dict[str, Target]:
    """Every target defined by a module of this package, by name."""
    found: dict[str, Target] = {}
    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{info.name}")
        for t in getattr(module, "TARGETS", []):
            if t.name in found:
                raise ValueError(f"two fuzz targets are named {t.name!r}")
            found[t.name] = t
    return found


def resolve(name: str) -> Target:
    """A registered target by name, or the Target at "module:attribute"."""
    if ":" in name:
        module, attr = name.split(":", 1)
        target = getattr(importlib.import_module(module), attr)
        if not isinstance(target, Target):
            raise TypeError(f"{name} is a {type(target).__name__}, not a fuzz Target")
        return target
    targets = load_targets()
    if name not in targets:
        raise ValueError(f"unknown fuzz target {name!r}; known: {', '.join(sorted(targets))}")
    return targets[name]


def scratch_file(name: str) -> Path:
    """A path for a target's temporary file: in the runner's scratch folder for this worker
    ($MOJITO_FUZZ_SCRATCH), else in a per-process folder under the system temp dir."""
    folder = os.environ.get("MOJITO_FUZZ_SCRATCH") or os.path.join(tempfile.gettempdir(), f"mojito-fuzz-{os.getpid()}")
    os.makedirs(folder, exist_ok=True)
    return Path(folder) / name


def shared_dir() -> Path | None:
    """The project's shared reference folder ($MOJITO_SHARED, or `shared` beside the repository), if any."""
    for c in (os.environ.get("MOJITO_SHARED"), Path(__file__).resolve().parents[2].parent / "shared"):
        if c and Path(c, "README.md").is_file():
            return Path(c)
    return None
