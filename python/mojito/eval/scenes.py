"""The scenes an evaluation plans and scores: each one's model input features and its scoring scene."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from mojito.data.split import Split


@dataclass
class EvalScene:
    """One scene to evaluate: its token, the agent's input features (no batch dim) and its scoring scene."""

    token: str
    features: dict[str, torch.Tensor]
    scene: Any  # mojito.scoring.ScoringScene

    def ground_truth(self) -> np.ndarray:
        """The logged future (8, 3) of the scene (its `target` feature)."""
        return self.features["target"].double().numpy()


def eval_scenes(split: Split, model_config: Any = None, tokens: list[str] | None = None, *, limit: int = 0,
                progress: bool = True) -> list[EvalScene]:
    """The split's scenes that have a scoring scene (or `tokens` of them; the first `limit` when > 0), with the
    features `model_config` reads. Scenes without a scoring scene are skipped, as NAVSIM skips scenes without a
    metric-cache entry."""
    tokens = split.scored_tokens() if tokens is None else list(tokens)
    if not tokens:
        raise ValueError(f"no scene of split {split.split!r} has a scoring scene in {split.scoring_source}"
                         + ("" if split.metric_cache is not None else "; pass --metric-cache for a NAVSIM root"))
    if limit:
        tokens = tokens[:limit]
    feats = split.features(model_config, tokens, progress=progress)  # without scenes whose sensors are missing
    out = []
    for i, t in enumerate(feats.tokens):
        item = feats[i]
        out.append(EvalScene(token=t, features={k: v for k, v in item.items() if k != "token"},
                             scene=split.scoring_scene(t)))
    return out
