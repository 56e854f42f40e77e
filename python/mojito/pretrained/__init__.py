"""Weights shipped with the package, each made by a command of the package (recorded in the file's `about`).

- `tiny_sensors.pt`: MOJITO-tiny's camera and LiDAR encoders pretrained on synthetic logs that share none with
  the demo's worlds (`mojito pretrain`, `mojito.experiments.pretrain`); `mojito demo` starts from them.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

TINY_SENSORS = "tiny_sensors.pt"


def shipped(name: str) -> Path:
    """The path of a shipped weight file; ValueError naming the files when there is no such one."""
    folder = resources.files(__name__)
    files = sorted(p.name for p in folder.iterdir() if p.name.endswith(".pt"))
    if name not in files:
        raise ValueError(f"no shipped weight file {name!r}; the package has {files or 'none'}")
    return Path(str(folder / name))
