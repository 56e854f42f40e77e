"""The MOJITO model: config presets, the planner module, example batches and pretrained-weight loaders."""

from .config import MojitoConfig
from .batch import batch_spec, example_batch, mirror_scenes, validate_batch, withhold_commands
from .mojito import Context, Mojito
from .weights import LoadReport, load_dinov3, load_uni3d

__all__ = ["MojitoConfig", "Mojito", "Context", "example_batch", "batch_spec", "validate_batch",
           "LoadReport", "load_dinov3", "load_uni3d", "mirror_scenes",
           "withhold_commands"]
