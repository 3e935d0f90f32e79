"""Combining value targets of several horizons: uniform (MVE), inverse-variance (STEVE), and
shrinkage of the expansion's correction towards TD(0) by its signal-to-noise ratio."""

from __future__ import annotations

import torch

__all__ = [
    "HORIZON_WEIGHTINGS",
    "SAMPLED_WEIGHTINGS",
    "check_horizon_weighting",
    "combine_horizons",
    "inverse_variance_weights",
    "shrinkage_weight",
]

HORIZON_WEIGHTINGS = ("none", "mean", "inverse_variance", "shrinkage")
# the weightings that estimate variances from the γ-model's M rollouts (need M >= 2)
SAMPLED_WEIGHTINGS = ("inverse_variance", "shrinkage")


def check_horizon_weighting(weighting, horizon: int | None = None):
    r"""``weighting`` validated: one of :data:`HORIZON_WEIGHTINGS`, or fixed convex weights
    :math:`(w_0, …, w_H)` over the candidates (returned as a tuple of floats).

    Fixed weights must be finite, non-negative and sum to 1 (within 1e-6); with ``horizon``
    given, there must be ``horizon + 1`` of them. ``(1, 0)`` is TD(0) with V(s') averaged
    over the rollouts' next actions; ``(0.5, 0.5)`` at H = 1 is ``"mean"``.

    Example:
        >>> check_horizon_weighting([0.75, 0.25], horizon=1)
        (0.75, 0.25)
        >>> check_horizon_weighting("mean")
        'mean'
    """
    expected = f"horizon_weighting must be one of {HORIZON_WEIGHTINGS} or a sequence of H + 1"
    if isinstance(weighting, str):
        if weighting not in HORIZON_WEIGHTINGS:
            raise ValueError(f"{expected} fixed weights, got {weighting!r}")
        return weighting
    try:
        weights = tuple(float(w) for w in weighting)
    except (TypeError, ValueError):
        raise ValueError(f"{expected} fixed weights (numbers), got {weighting!r}") from None
    total = sum(weights)
    if not weights or any(not (w >= 0) or w == float("inf") for w in weights):
        raise ValueError(f"fixed horizon weights must be finite and >= 0, got {weights}")
    if abs(total - 1.0) > 1e-6:
        raise ValueError(f"fixed horizon weights must sum to 1, got {weights} (sum {total:g})")
    if horizon is not None and horizon > 0 and len(weights) != horizon + 1:
        raise ValueError(
            f"fixed horizon weights need one weight per candidate V̂_0..V̂_H, i.e. horizon + 1 = "
            f"{horizon + 1}, got {len(weights)}: {weights}"
        )
    return weights


def inverse_variance_weights(variances: torch.Tensor, dim: int = 0) -> torch.Tensor:
    r"""Normalised inverse-variance weights along ``dim`` (Buckman et al. 2018, STEVE).

    .. math:: w_h = \frac{\sigma_h^{-2}}{\sum_j \sigma_j^{-2}}

    Candidates with zero variance share all the weight equally (the limit of the formula), so
    an exact candidate is returned exactly, never through a ``1/ε`` approximation.

    Args:
        variances: ``[..., K, ...]`` non-negative variances of K candidates along ``dim``.
        dim: the candidates' dimension.

    Returns:
        Weights of the same shape, non-negative, summing to 1 along ``dim``.

    Example:
        >>> inverse_variance_weights(torch.tensor([1.0, 3.0]))
        tensor([0.7500, 0.2500])
        >>> inverse_variance_weights(torch.tensor([0.0, 3.0]))
        tensor([1., 0.])
    """
    if (variances < 0).any() or not torch.isfinite(variances).all():
        raise ValueError("variances must be finite and non-negative")
    exact = variances == 0
    inv = 1.0 / variances.masked_fill(exact, 1.0)
    weights = inv / inv.sum(dim, keepdim=True)
    any_exact = exact.any(dim, keepdim=True)
    exact_w = exact.to(variances.dtype) / exact.sum(dim, keepdim=True).clamp_min(1)
    return torch.where(any_exact, exact_w, weights)


def shrinkage_weight(differences: torch.Tensor, dim: int = 0) -> torch.Tensor:
    r"""How much of a noisy correction to keep: the positive-part plug-in of the MSE-optimal
    shrinkage factor, from M paired samples :math:`d_1, …, d_M` of the correction along ``dim``.

    .. math:: \beta = \max\Big(0,\ 1 - \frac{s_d^2 / M}{\bar d^{\,2}}\Big)

    with :math:`\bar d` their mean and :math:`s_d^2` their unbiased variance. Among
    :math:`\beta \bar d`, the squared error :math:`E[(\beta \bar d - \mu)^2]` is least at
    :math:`\beta^* = \mu^2 / (\mu^2 + \sigma^2 / M)`; :math:`\bar d^{\,2} - s_d^2/M` is an
    unbiased estimate of :math:`\mu^2`, which gives the formula. A correction within its own
    Monte-Carlo noise (:math:`\bar d^{\,2} \le s_d^2 / M`, or :math:`\bar d = 0`) is dropped
    (β = 0), one with no noise is kept whole (β = 1).

    Args:
        differences: ``[..., M, ...]`` paired samples of the correction (M >= 2 along ``dim``).
        dim: the samples' dimension.

    Returns:
        ``β`` in [0, 1], ``differences``' shape without ``dim``.

    Example:
        >>> shrinkage_weight(torch.tensor([1.0, 3.0]))  # mean 2, s² = 2: 1 - (2/2)/4
        tensor(0.7500)
        >>> shrinkage_weight(torch.tensor([[1.0, -1.0], [2.0, 2.0]]), dim=1)
        tensor([0., 1.])
    """
    m = differences.shape[dim]
    if m < 2:
        raise ValueError(f"shrinkage needs M >= 2 samples along dim {dim}, got {m}")
    if not torch.isfinite(differences).all():
        raise ValueError("differences must be finite")
    mean_sq = differences.mean(dim).square()
    noise = differences.var(dim) / m  # the variance of the mean
    keep = mean_sq > noise
    beta = 1.0 - noise / mean_sq.masked_fill(~keep, 1.0)
    return torch.where(keep, beta, torch.zeros_like(beta))


def combine_horizons(
    candidates: torch.Tensor, weighting, variances: torch.Tensor | None = None
) -> torch.Tensor:
    r"""One value from the candidate values :math:`\hat V_0, …, \hat V_H` (``dim 0``).

    * ``"mean"``: :math:`\frac{1}{H+1}\sum_h \hat V_h` (MVE's average over horizons,
      Feinberg et al. 2018);
    * ``"inverse_variance"``: :math:`\sum_h w_h \hat V_h` with
      :func:`inverse_variance_weights` of ``variances`` (STEVE, Buckman et al. 2018);
    * fixed weights :math:`(w_0, …, w_H)`: :math:`\sum_h w_h \hat V_h`
      (checked by :func:`check_horizon_weighting`).

    Args:
        candidates: ``[H + 1, *B]`` candidate values.
        weighting: ``"mean"``, ``"inverse_variance"`` or a sequence of H + 1 fixed weights.
        variances: ``[H + 1, *B]``, needed by ``"inverse_variance"``.

    Returns:
        ``[*B]`` the combined value.

    Example:
        >>> v = torch.tensor([[1.0], [3.0]])
        >>> combine_horizons(v, "mean")
        tensor([2.])
        >>> combine_horizons(v, "inverse_variance", torch.tensor([[1.0], [3.0]]))
        tensor([1.5000])
        >>> combine_horizons(v, (0.75, 0.25))
        tensor([1.5000])
    """
    if not isinstance(weighting, str):
        weights = check_horizon_weighting(weighting, candidates.shape[0] - 1)
        weights = candidates.new_tensor(weights).view(-1, *[1] * (candidates.ndim - 1))
        return (weights * candidates).sum(0)
    if weighting == "mean":
        return candidates.mean(0)
    if weighting == "inverse_variance":
        if variances is None or variances.shape != candidates.shape:
            raise ValueError(
                f"inverse_variance needs variances of the candidates' shape "
                f"{tuple(candidates.shape)}, got "
                f"{None if variances is None else tuple(variances.shape)}"
            )
        return (inverse_variance_weights(variances, 0) * candidates).sum(0)
    raise ValueError(
        f"weighting must be 'mean' or 'inverse_variance' (or a sequence of fixed weights) to "
        f"combine horizons, got {weighting!r}"
    )
