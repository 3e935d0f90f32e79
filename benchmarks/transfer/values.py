r"""Ground-truth values and the relative value error of the reward transfer benchmark.

For start pairs (s, a) with Monte-Carlo samples s_e^j ∼ μ(·|s, a; γ) (j = 1..N, simulated under
π) and a_e^j ∼ π(s_e^j), the departure-convention value of reward column k is

.. math:: Q_k(s, a) = r_k(s, a) + \frac{\gamma}{1-\gamma}\,\frac1N \sum_j r_k(s_e^j, a_e^j),

with Monte-Carlo variance :math:`\mathrm{se}^2_k = (\gamma/(1-\gamma))^2\,\mathrm{Var}_j[r_k]/N`.
An estimate Q̂ is scored per reward by its relative MSE over the S starts,
:math:`\sum_s (\hat Q_k - Q_k)^2 / \sum_s (Q_k - \bar Q_k)^2` (1: no better than one constant
for every start); an exact Q̂ still scores about mean(se²)/Var_s(Q_k) against the noisy
truth, the floor this module also returns.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from benchmarks.prediction.truth import sample_actions

__all__ = ["relative_mse", "true_values"]


@torch.no_grad()
def true_values(rewards, actor, obs, act, samples, gamma: float, seed: int = 0):
    """``(Q [S, K], se² [S, K])`` from ``samples`` ``[S, N, obs_dim]`` of μ(·|s, a; γ) at the
    starts ``obs`` ``[S, obs_dim]``, ``act`` ``[S, act_dim]``; ``rewards`` writes ``reward``
    ``[*, K]`` (departure convention). Actions at the samples are drawn with ``seed``."""
    samples = torch.as_tensor(np.asarray(samples), dtype=torch.float32)
    s, n = samples.shape[:2]
    flat = samples.reshape(s * n, -1)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        a_e = sample_actions(actor, flat)
    r_e = rewards(TensorDict(observation=flat, action=a_e, batch_size=[s * n]))["reward"]
    r_e = r_e.reshape(s, n, -1).double()
    r_0 = rewards(TensorDict(observation=obs, action=act, batch_size=[s]))["reward"].double()
    scale = gamma / (1 - gamma)
    q = r_0 + scale * r_e.mean(1)
    se2 = scale**2 * r_e.var(1, unbiased=True) / n
    return q, se2


def relative_mse(estimate, truth) -> np.ndarray:
    """Per column k: Σ_s (estimate − truth)² / Σ_s (truth − mean_s truth)², ``[K]``; NaN for
    a column whose truth is constant over the starts (no variance to explain).

    Example:
        >>> truth = torch.tensor([[0.0, 1.0], [2.0, 1.0]])
        >>> relative_mse(truth + 0.5, truth)  # off by 0.5 everywhere: 0.5 / Var 1; constant col
        array([0.25,  nan])
    """
    estimate = torch.as_tensor(estimate, dtype=torch.float64)
    truth = torch.as_tensor(truth, dtype=torch.float64)
    if estimate.shape != truth.shape or truth.ndim != 2:
        raise ValueError(
            f"estimate and truth must both be [starts, rewards], got {list(estimate.shape)} "
            f"and {list(truth.shape)}"
        )
    err = (estimate - truth).pow(2).sum(0)
    spread = (truth - truth.mean(0)).pow(2).sum(0)
    out = (err / spread).numpy()
    out[spread.numpy() <= 1e-12 * max(float(truth.abs().max()), 1.0) ** 2] = np.nan
    return out
