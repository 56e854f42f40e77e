"""The exponential moving average of a model's weights, which plans use (DiT keeps one too)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn


class WeightAverage:
    """The exponential moving average of a model's floating-point parameters and buffers (DiT keeps one too).

    Plans come from the average (the usual practice for diffusion models; its effect was not measured apart
    from the other changes of the demo's recipe). The decay warms up as min(decay, (1 + n) / (10 + n)) after n updates, so a short run is not
    dominated by its random initialisation. Every rank holds the same average (DDP keeps weights equal).
    """

    def __init__(self, model: nn.Module, decay: float):
        self.decay, self.updates = decay, 0
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for k, v in model.state_dict().items():
            if v.dtype.is_floating_point:
                self.shadow[k].lerp_(v.detach(), 1.0 - d)
            else:
                self.shadow[k].copy_(v)

    @contextlib.contextmanager
    def swapped_in(self, model: nn.Module) -> Iterator[None]:
        """Run the model with the averaged weights inside the block; the trained weights come back after."""
        current = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.shadow)
        try:
            yield
        finally:
            model.load_state_dict(current)

    def load(self, shadow: dict[str, torch.Tensor], updates: int) -> None:
        self.updates = int(updates)
        for k, v in shadow.items():
            self.shadow[k].copy_(v)
