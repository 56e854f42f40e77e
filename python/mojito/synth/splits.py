"""A synthetic world with train / val / test splits of independent logs, written once and reused.

Each split is its own set of procedural logs (`mojito.synth.writer`), seeded `seed + SPLIT_SEED_OFFSET[split]`
so the splits never share a log. `world.json` records what was written: the same specification asked for again
reuses the folder, a different one is refused (never overwritten).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from mojito.synth.world import WorldConfig
from mojito.synth.writer import SynthConfig, synthesize

SPLITS = ("train", "val", "test")
SPLIT_SEED_OFFSET = {"train": 0, "val": 1_000, "test": 2_000}  # disjoint worlds per split


@dataclass(frozen=True)
class WorldSpec:
    """How many logs per split, how they are rendered, and the world's knobs."""

    train_logs: int = 12
    val_logs: int = 1
    test_logs: int = 3
    seed: int = 0
    width: int = 240  # camera images; 240 x 135 stitch to 128 x 512, enough for the tiny 64 x 256 input
    height: int = 135
    world: WorldConfig = field(default_factory=WorldConfig)
    workers: int = 0  # synthesis processes (0: one per CPU); does not change what is written

    def logs(self, split: str) -> int:
        return {"train": self.train_logs, "val": self.val_logs, "test": self.test_logs}[split]

    def split_seed(self, split: str) -> int:
        return self.seed + SPLIT_SEED_OFFSET[split]


def synthesize_world(out: str | Path, spec: WorldSpec, progress: bool = True) -> Path:
    """Write (or reuse) the splits of `spec` under `out` (a split of 0 logs is not written); returns `out`."""
    out = Path(out)
    if min(spec.train_logs, spec.val_logs, spec.test_logs) < 0:
        raise ValueError(f"log counts must be >= 0, got {spec}")
    marker = out / "world.json"
    wanted = json.loads(json.dumps(dataclasses.asdict(spec)))
    wanted.pop("workers")
    if marker.exists():
        if json.loads(marker.read_text()) == wanted:
            return out
        raise ValueError(f"{out} holds a different synthetic world ({marker}); choose another folder")
    for split in SPLITS:
        if spec.logs(split) > 0:
            cfg = SynthConfig(logs=spec.logs(split), seed=spec.split_seed(split), split=split, width=spec.width,
                              height=spec.height, workers=spec.workers, world=spec.world)
            synthesize(out, cfg, progress=progress)
    marker.write_text(json.dumps(wanted, indent=1))
    return out
