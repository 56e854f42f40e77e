"""A procedural NAVSIM-format world: road curves, the junction world and its traffic, sensor rendering, and the
writer of OpenScene-layout logs with scoring scenes (`synthesize`, `synthesize_world` for train/val/test)."""

from mojito.synth.splits import WorldSpec, synthesize_world
from mojito.synth.world import WorldConfig, make_world
from mojito.synth.writer import SynthConfig, synthesize

__all__ = ["SynthConfig", "WorldConfig", "WorldSpec", "make_world", "synthesize", "synthesize_world"]
