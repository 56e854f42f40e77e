"""Diffusion for the planner: the linear VP-SDE and DPM-Solver++ (multistep, data prediction).

Facts from Diffusion-Planner / DPM-Solver as the authors use them (docs/model.md §8): beta(t) linear
0.1 -> 20 on t in [0, 1], x_t = alpha(t) x0 + sigma(t) eps, time grid uniform in half-log-SNR lambda,
multistep order 2 with `lower_order_final` (so with fewer than 10 steps the last step is first order) and a
final "denoise to zero" evaluation: `steps + 1` network evaluations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor


@dataclass(frozen=True)
class VPSDE:
    """Linear-beta variance-preserving SDE; every function maps times (any shape) elementwise."""

    beta_min: float = 0.1
    beta_max: float = 20.0

    def log_alpha(self, t: Tensor) -> Tensor:
        return -0.25 * t**2 * (self.beta_max - self.beta_min) - 0.5 * t * self.beta_min

    def alpha(self, t: Tensor) -> Tensor:
        return self.log_alpha(t).exp()

    def sigma(self, t: Tensor) -> Tensor:
        return (-torch.expm1(2 * self.log_alpha(t))).sqrt()

    def lam(self, t: Tensor) -> Tensor:
        """Half log-SNR: log alpha - log sigma."""
        la = self.log_alpha(t)
        return la - 0.5 * torch.log(-torch.expm1(2 * la))

    def t_of_lam(self, lam: Tensor) -> Tensor:
        """Inverse of `lam` (solves the quadratic in t)."""
        db = self.beta_max - self.beta_min
        tmp = 2.0 * db * torch.logaddexp(-2.0 * lam, torch.zeros_like(lam))
        return tmp / ((self.beta_min**2 + tmp).sqrt() + self.beta_min) / db

    def time_grid(self, steps: int, t_start: float = 1.0, t_end: float = 1e-3) -> Tensor:
        """steps + 1 times from t_start to t_end, uniform in lambda (float64 for a stable grid)."""
        ends = torch.tensor([t_start, t_end], dtype=torch.float64)
        lam = self.lam(ends)
        return self.t_of_lam(torch.linspace(float(lam[0]), float(lam[1]), steps + 1, dtype=torch.float64))


def dpm_solver_pp(
    x0_fn: Callable[[Tensor, Tensor], Tensor],
    x_T: Tensor,
    sde: VPSDE,
    steps: int = 2,
    order: int = 2,
    t_start: float = 1.0,
    t_end: float = 1e-3,
) -> Tensor:
    """Sample with multistep DPM-Solver++ from x_T at t_start; return the final x0 prediction.

    x0_fn(x, t) predicts x0 from x_t, with t a (B,) tensor. Orders: the first step is first order, later
    ones use `order` (at most 2), and with fewer than 10 steps the final step drops to first order
    (`lower_order_final`); after the last step the model is evaluated once more at t_end ("denoise to zero").
    Network evaluations: steps + 1.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order}")
    B = x_T.shape[0]
    ts = sde.time_grid(steps, t_start, t_end)
    lams, alphas, sigmas = sde.lam(ts), sde.alpha(ts), sde.sigma(ts)

    def at(i: int) -> Tensor:
        return ts[i].to(x_T.dtype).expand(B).to(x_T.device)

    x = x_T
    history = [x0_fn(x, at(0))]  # x0 predictions at the grid points visited so far
    for i in range(1, steps + 1):
        step_order = min(order, i, steps + 1 - i) if steps < 10 else min(order, i)
        h = float(lams[i] - lams[i - 1])
        phi = float(torch.expm1(torch.tensor(-h, dtype=torch.float64)))  # e^{-h} - 1
        ratio, a_t = float(sigmas[i] / sigmas[i - 1]), float(alphas[i])
        d = history[-1]
        if step_order == 2:  # second-order multistep correction from the previous two x0 predictions
            r = float(lams[i - 1] - lams[i - 2]) / h
            d = d + 0.5 * (history[-1] - history[-2]) / r
        x = ratio * x - a_t * phi * d
        if i < steps:
            history.append(x0_fn(x, at(i)))
    return x0_fn(x, at(steps))  # denoise to zero
