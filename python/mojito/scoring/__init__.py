"""NAVSIM-exact PDM scoring (PDMS v1.1, EPDMS v2): scenes, the metric-cache reader, the C++ scorer."""

from mojito.scoring.api import PreparedScene, pdm_score, pdm_score_many, prepare
from mojito.scoring.metric_cache import UnsafeCacheError, iter_metric_cache_folder, load_metric_cache
from mojito.scoring.scene import (MAP_LAYERS, OBJECT_TYPES, STATE_FIELDS, PolygonSet, ScoringScene, box_corners,
                                  load_scene, save_scene)

__all__ = ["MAP_LAYERS", "OBJECT_TYPES", "STATE_FIELDS", "PolygonSet", "PreparedScene", "ScoringScene", "UnsafeCacheError",
           "box_corners", "iter_metric_cache_folder", "load_metric_cache", "load_scene", "pdm_score",
           "pdm_score_many", "prepare", "save_scene"]
