"""Re-weighting of γ-model rollouts (Janner et al. 2020, Theorem 1 and Lemma 1).

A γ-model with discount γ jumps ``Δ ~ Geom(1-γ)`` steps at a time, so after ``n`` jumps the
elapsed time is negative-binomial ``NB(n, 1-γ)``. Mixing the ``n``-th step distributions
μ_n with weights α_n gives the γ̃-model of any larger discount γ̃ ∈ [γ, 1).
"""

from __future__ import annotations

import math

import torch

from torchrl_gamma._checks import check_discounts, check_model_gamma, check_nonneg_int

__all__ = [
    "composition_weights",
    "horizon_for_tail",
    "negative_binomial_pmf",
    "rollout_weights",
    "terminal_weight",
]


def _ratio(model_gamma: float, gamma: float) -> float:
    # (γ̃ - γ) / (1 - γ): the per-step decay of the weights, in [0, 1).
    return (gamma - model_gamma) / (1.0 - model_gamma)


def rollout_weights(
    model_gamma: float, gamma: float, horizon: int, *, dtype: torch.dtype = torch.float64
) -> torch.Tensor:
    r"""Weights α_1 … α_H that turn a γ-model rollout into a γ̃-model (Theorem 1).

    .. math::

        \alpha_n = \frac{1-\tilde\gamma}{1-\gamma}
                   \left(\frac{\tilde\gamma-\gamma}{1-\gamma}\right)^{n-1},
        \qquad \sum_{n\ge 1} \alpha_n\, \mu_n(\cdot\mid s;\gamma) = \mu(\cdot\mid s;\tilde\gamma).

    The product form is used instead of the appendix's ``(1-γ̃)(γ̃-γ)^{n-1}/(1-γ)^n``, whose
    numerator and denominator under/overflow separately for long horizons; every factor here
    lies in [0, 1]. With γ = 0 (a single-step model) α_n = (1-γ̃) γ̃^{n-1} (Remark 2); with
    γ = γ̃ all weight is on the first step.

    See Janner et al. 2020, Theorem 1.

    Args:
        model_gamma: the γ-model's discount γ, in [0, 1).
        gamma: the target discount γ̃, in [γ, 1).
        horizon: number of rollout steps H >= 0.
        dtype: floating dtype of the result.

    Returns:
        Tensor of shape ``[horizon]``: α_1, …, α_H.

    Example:
        >>> rollout_weights(0.5, 0.75, 3)
        tensor([0.5000, 0.2500, 0.1250], dtype=torch.float64)
        >>> rollout_weights(0.0, 0.9, 2, dtype=torch.float32)
        tensor([0.1000, 0.0900])
    """
    g, gt = check_discounts(model_gamma, gamma)
    h = check_nonneg_int(horizon, "horizon")
    ratio = torch.tensor(_ratio(g, gt), dtype=torch.float64)
    # pow(0, 0) == 1, so γ = γ̃ gives [1, 0, 0, ...] exactly.
    powers = ratio.pow(torch.arange(h, dtype=torch.float64))
    return (((1.0 - gt) / (1.0 - g)) * powers).to(dtype)


def terminal_weight(
    model_gamma: float, gamma: float, horizon: int, *, dtype: torch.dtype = torch.float64
) -> torch.Tensor:
    r"""Weight w_H left on the terminal value after H γ-model steps (Lemma 1).

    .. math::

        w_H = \left(\frac{\tilde\gamma-\gamma}{1-\gamma}\right)^H = 1 - \sum_{n=1}^H \alpha_n.

    With γ = 0, w_H = γ̃^H (Remark 2); w_0 = 1.

    See Janner et al. 2020, Lemma 1.

    Args:
        model_gamma: the γ-model's discount γ, in [0, 1).
        gamma: the target discount γ̃, in [γ, 1).
        horizon: number of rollout steps H >= 0.
        dtype: floating dtype of the result.

    Returns:
        0-dim tensor w_H.

    Example:
        >>> terminal_weight(0.5, 0.75, 3)
        tensor(0.1250, dtype=torch.float64)
        >>> float(terminal_weight(0.5, 0.75, 3) + rollout_weights(0.5, 0.75, 3).sum())
        1.0
    """
    g, gt = check_discounts(model_gamma, gamma)
    h = check_nonneg_int(horizon, "horizon")
    ratio = torch.tensor(_ratio(g, gt), dtype=torch.float64)
    return ratio.pow(h).to(dtype)


def composition_weights(
    model_gamma: float, gamma: float, horizon: int, *, dtype: torch.dtype = torch.float64
) -> torch.Tensor:
    r"""Theorem 1's weights truncated at H, the tail carried by the last step.

    .. math::

        \beta_n = \alpha_n \ (n < H), \qquad \beta_H = \alpha_H + w_H,
        \qquad \sum_{n=1}^H \beta_n = 1,

    so :math:`\sum_n \beta_n \mu_n` is a law: μ(·|s, a; γ̃) with the mass of the steps beyond
    H, w_H, moved onto step H (the step nearest to them). It differs from μ(·|s, a; γ̃) by at
    most w_H in total variation, so the expectation of a function with values in an interval
    of width R moves by at most w_H · R (:func:`horizon_for_tail` picks H for a given w_H).

    Args:
        model_gamma: the γ-model's discount γ, in [0, 1).
        gamma: the target discount γ̃, in [γ, 1).
        horizon: number of rollout steps H >= 1.
        dtype: floating dtype of the result.

    Returns:
        Tensor of shape ``[horizon]``: β_1, …, β_H.

    Example:
        >>> composition_weights(0.5, 0.75, 3)  # α = (0.5, 0.25, 0.125), w_3 = 0.125
        tensor([0.5000, 0.2500, 0.2500], dtype=torch.float64)
    """
    h = check_nonneg_int(horizon, "horizon")
    if h < 1:
        raise ValueError("composition needs horizon >= 1 (the steps that carry the weight)")
    weights = rollout_weights(model_gamma, gamma, h)
    weights[-1] += terminal_weight(model_gamma, gamma, h)
    return weights.to(dtype)


def horizon_for_tail(model_gamma: float, gamma: float, tail_weight: float) -> int:
    r"""The smallest H >= 1 whose terminal weight :math:`w_H = ((\tilde\gamma-\gamma) /
    (1-\gamma))^H` is at most ``tail_weight``.

    Example:
        >>> horizon_for_tail(0.95, 0.99, 0.01)  # 0.8^21 = 0.0092
        21
        >>> horizon_for_tail(0.9, 0.9, 0.01)  # γ̃ = γ: one step carries everything
        1
    """
    g, gt = check_discounts(model_gamma, gamma)
    if isinstance(tail_weight, bool) or not 0 < float(tail_weight) < 1:
        raise ValueError(f"tail_weight must lie in (0, 1), got {tail_weight!r}")
    ratio = _ratio(g, gt)
    if ratio == 0:
        return 1
    h = max(1, math.ceil(math.log(tail_weight) / math.log(ratio) - 1e-12))
    while ratio**h > tail_weight:  # guard the float rounding of the logarithms
        h += 1
    return h


def negative_binomial_pmf(
    n, t, model_gamma: float, *, dtype: torch.dtype = torch.float64
) -> torch.Tensor:
    r"""Law of the time elapsed after ``n`` γ-model steps: NB(n, 1-γ) over total trials.

    .. math::

        p_n(t) = \binom{t-1}{t-n}\, \gamma^{t-n} (1-\gamma)^n \quad (t \ge n),
        \qquad p_n(t) = 0 \quad (t < n).

    Evaluated in log space with ``lgamma`` (and ``xlogy`` so that γ = 0 gives the point mass
    at t = n), so it neither overflows nor underflows for t in the thousands.

    See Janner et al. 2020, Appendix A, Equation 7.

    Args:
        n: number of γ-model steps, an integer (or integer tensor) >= 1.
        t: elapsed time, an integer (or integer tensor) >= 0; broadcast against ``n``.
        model_gamma: the γ-model's discount γ, in [0, 1).
        dtype: floating dtype of the result.

    Returns:
        Tensor of the broadcast shape of ``n`` and ``t``.

    Example:
        >>> negative_binomial_pmf(1, torch.arange(1, 4), 0.5)
        tensor([0.5000, 0.2500, 0.1250], dtype=torch.float64)
        >>> negative_binomial_pmf(2, 3, 0.5)
        tensor(0.2500, dtype=torch.float64)
    """
    g = check_model_gamma(model_gamma)
    n_t = _as_int_tensor(n, "n")
    t_t = _as_int_tensor(t, "t")
    if bool((n_t < 1).any()):
        raise ValueError(f"n (number of γ-model steps) must be >= 1, got {n!r}")
    if bool((t_t < 0).any()):
        raise ValueError(f"t (elapsed time) must be >= 0, got {t!r}")
    n_f, t_f = torch.broadcast_tensors(n_t.double(), t_t.double())
    k = (t_f - n_f).clamp_min(0.0)  # failures before the n-th success
    log_binom = torch.lgamma(t_f.clamp_min(1.0)) - torch.lgamma(k + 1.0) - torch.lgamma(n_f)
    g_t = torch.tensor(g, dtype=torch.float64)
    log_p = log_binom + torch.xlogy(k, g_t) + n_f * torch.log1p(-g_t)
    pmf = torch.where(t_f >= n_f, log_p.exp(), torch.zeros_like(log_p))
    return pmf.to(dtype)


def _as_int_tensor(value, name: str) -> torch.Tensor:
    tensor = torch.as_tensor(value)
    if tensor.is_floating_point() or tensor.is_complex() or tensor.dtype == torch.bool:
        raise ValueError(f"{name} must be an integer or integer tensor, got {value!r}")
    return tensor
