r"""Combining the γ-MVE candidates of horizons 0..H into one value.

Two floors: the weight formulas (:func:`inverse_variance_weights`, STEVE's; :func:`shrinkage_weight`,
a correction's signal-to-noise ratio), then the *combiners* over the per-rollout candidates
:math:`\hat V_h^{(m)}` — the plain γ-MVE value, MVE's mean, STEVE's inverse variance, shrinkage
towards TD(0) and fixed weights — chosen by name in :data:`COMBINERS` or passed as a callable
(:func:`resolve_combiner`).

A combiner is a pure function ``combiner(samples, variances) -> (value, weights)``:

* ``samples``: ``[H + 1, M, *B]`` the candidates of each of the M rollouts
  (:math:`\hat V_h^{(m)}`: the γ-MVE value of the first h steps of rollout m, bootstrapped
  with V at its step h; :math:`\hat V_0^{(m)} = V(s', a'_m)`);
* ``variances``: ``[H + 1, *B]`` the variance of each candidate (over the M rollouts and the
  value ensemble's members, see :class:`~torchrl_gamma.value.GammaMVEEstimator`);
* returns ``value [*B]``, the combination, and ``weights [H + 1, *B]``, the weight it put on
  each candidate mean :math:`\hat V_h = \frac1M \sum_m \hat V_h^{(m)}` (non-negative,
  summing to 1: every combiner here is a convex combination
  :math:`\sum_h w_h \hat V_h`, its weights possibly per transition).

What a combiner needs is declared on it (:func:`horizon_combiner`): ``min_samples``, the
rollouts M it needs (2 for those that estimate variances from them), and ``last_only``, whether
it reads V̂_H alone (then only that candidate is computed). A callable without them needs
M >= 1 and reads every candidate. :func:`resolve_combiner` checks them, for a name and a
callable alike.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import torch

__all__ = [
    "COMBINERS",
    "HORIZON_WEIGHTINGS",
    "check_horizon_weighting",
    "combine_fixed",
    "combine_inverse_variance",
    "combine_last",
    "combine_mean",
    "combine_shrinkage",
    "horizon_combiner",
    "horizons_read",
    "inverse_variance_weights",
    "resolve_combiner",
    "shrinkage_weight",
]

Combiner = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def horizon_combiner(*, min_samples: int = 1, last_only: bool = False):
    """Declare what a combiner needs: at least ``min_samples`` rollouts M, and whether it reads
    the last candidate V̂_H only (``last_only``). Use it on your own combiner as on the ones
    here; :func:`resolve_combiner` checks M against it.

    Example:
        >>> @horizon_combiner(min_samples=2)
        ... def spread_weighted(samples, variances):
        ...     return combine_inverse_variance(samples, variances)
        >>> spread_weighted.min_samples, spread_weighted.last_only
        (2, False)
    """

    def declare(combiner: Combiner) -> Combiner:
        combiner.min_samples = int(min_samples)
        combiner.last_only = bool(last_only)
        return combiner

    return declare


def inverse_variance_weights(
    variances: torch.Tensor, dim: int = 0, *, validate: bool = False
) -> torch.Tensor:
    r"""Normalised inverse-variance weights along ``dim`` (Buckman et al. 2018, STEVE).

    .. math:: w_h = \frac{\sigma_h^{-2}}{\sum_j \sigma_j^{-2}}

    Candidates with zero variance share all the weight equally (the limit of the formula), so
    an exact candidate is returned exactly, never through a ``1/ε`` approximation.

    Args:
        variances: ``[..., K, ...]`` non-negative variances of K candidates along ``dim``.
        dim: the candidates' dimension.
        validate: raise ``ValueError`` unless every variance is finite and non-negative (a
            host sync, so off by default; invalid variances give invalid weights).

    Returns:
        Weights of the same shape, non-negative, summing to 1 along ``dim``.

    Example:
        >>> inverse_variance_weights(torch.tensor([1.0, 3.0]))
        tensor([0.7500, 0.2500])
        >>> inverse_variance_weights(torch.tensor([0.0, 3.0]))
        tensor([1., 0.])
    """
    if validate and not bool((torch.isfinite(variances) & (variances >= 0)).all()):
        raise ValueError("variances must be finite and non-negative")
    exact = variances == 0
    inv = 1.0 / variances.masked_fill(exact, 1.0)
    weights = inv / inv.sum(dim, keepdim=True)
    any_exact = exact.any(dim, keepdim=True)
    exact_w = exact.to(variances.dtype) / exact.sum(dim, keepdim=True).clamp_min(1)
    return torch.where(any_exact, exact_w, weights)


def shrinkage_weight(
    differences: torch.Tensor, dim: int = 0, *, validate: bool = False
) -> torch.Tensor:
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
        validate: raise ``ValueError`` unless every difference is finite (a host sync, so off
            by default).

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
    if validate and not bool(torch.isfinite(differences).all()):
        raise ValueError("differences must be finite")
    mean_sq = differences.mean(dim).square()
    noise = differences.var(dim) / m  # the variance of the mean
    keep = mean_sq > noise
    beta = 1.0 - noise / mean_sq.masked_fill(~keep, 1.0)
    return torch.where(keep, beta, torch.zeros_like(beta))


def _one_hot(samples: torch.Tensor, index: int) -> torch.Tensor:
    """``[H + 1, *B]`` weights with all the mass on candidate ``index``."""
    weights = torch.zeros_like(samples[:, 0])
    weights[index] = 1
    return weights


@horizon_combiner(last_only=True)
def combine_last(
    samples: torch.Tensor, variances: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The plain γ-MVE value: all the weight on the H-step candidate.

    .. math:: \hat V = \hat V_H = \frac1M \sum_{m=1}^M \hat V_H^{(m)}

    the value of Theorem 2 with the whole rollout (Janner et al. 2020). Registered as
    ``"last"``.

    See Janner et al. 2020, Theorem 2.

    Args:
        samples: ``[H + 1, M, *B]`` per-rollout candidates; only the last row is read.
        variances: unused.

    Returns:
        ``(value [*B], weights [H + 1, *B])``, the weights one-hot on V̂_H.

    Example:
        >>> samples = torch.tensor([[[1.0], [3.0]], [[2.0], [6.0]]])  # H = 1, M = 2, B = 1
        >>> value, weights = combine_last(samples)
        >>> value, weights.squeeze(-1)  # (2 + 6) / 2
        (tensor([4.]), tensor([0., 1.]))
    """
    return samples[-1].mean(0), _one_hot(samples, -1)


@horizon_combiner()
def combine_mean(
    samples: torch.Tensor, variances: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""MVE's average over horizons: the mean of the candidates.

    .. math:: \hat V = \frac{1}{H + 1} \sum_{h=0}^H \hat V_h

    See Feinberg et al. 2018 (model-based value expansion).

    Args:
        samples: ``[H + 1, M, *B]`` per-rollout candidates.
        variances: unused.

    Returns:
        ``(value [*B], weights [H + 1, *B])``, every weight ``1 / (H + 1)``.

    Example:
        >>> samples = torch.tensor([[[1.0], [3.0]], [[2.0], [6.0]]])  # V̂_0 = 2, V̂_1 = 4
        >>> value, weights = combine_mean(samples)
        >>> value, weights.squeeze(-1)
        (tensor([3.]), tensor([0.5000, 0.5000]))
    """
    candidates = samples.mean(1)
    return candidates.mean(0), torch.full_like(candidates, 1 / candidates.shape[0])


@horizon_combiner(min_samples=2)
def combine_inverse_variance(
    samples: torch.Tensor, variances: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""STEVE's combination: each candidate weighted by its inverse variance, per transition.

    .. math:: \hat V = \sum_{h=0}^H w_h \hat V_h, \qquad
              w_h = \frac{\sigma_h^{-2}}{\sum_j \sigma_j^{-2}}

    A candidate of zero variance takes all the weight (shared equally among several), exactly
    (:func:`inverse_variance_weights`).

    See Buckman et al. 2018 (STEVE), Section 4.

    Args:
        samples: ``[H + 1, M, *B]`` per-rollout candidates.
        variances: ``[H + 1, *B]`` the candidates' variances σ_h².

    Returns:
        ``(value [*B], weights [H + 1, *B])``.

    Example:
        >>> samples = torch.tensor([[[1.0], [3.0]], [[2.0], [6.0]]])  # V̂_0 = 2, V̂_1 = 4
        >>> value, weights = combine_inverse_variance(samples, torch.tensor([[1.0], [3.0]]))
        >>> value, weights.squeeze(-1)  # 0.75 · 2 + 0.25 · 4
        (tensor([2.5000]), tensor([0.7500, 0.2500]))
    """
    candidates = samples.mean(1)
    if variances is None or variances.shape != candidates.shape:
        raise ValueError(
            f"inverse_variance needs variances of the candidates' shape "
            f"{tuple(candidates.shape)}, got "
            f"{None if variances is None else tuple(variances.shape)}"
        )
    weights = inverse_variance_weights(variances, 0)
    return (weights * candidates).sum(0), weights


@horizon_combiner(min_samples=2)
def combine_shrinkage(
    samples: torch.Tensor, variances: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""TD(0) plus the expansion's correction, shrunk by its own Monte-Carlo noise.

    .. math:: \hat V = \hat V_0 + \beta\,(\hat V_H - \hat V_0), \qquad
              \beta = \max\Big(0,\ 1 - \frac{s_d^2 / M}{\bar d^{\,2}}\Big)

    per transition, with :math:`\bar d`, :math:`s_d^2` the mean and unbiased variance of the
    M paired differences :math:`d_m = \hat V_H^{(m)} - \hat V_0^{(m)}`
    (:func:`shrinkage_weight`). A correction that is all noise gives V̂_0 (TD(0) averaged over
    the M next actions), one without noise gives V̂_H.

    This project's estimator, not the paper's: :func:`shrinkage_weight` derives β.

    Args:
        samples: ``[H + 1, M, *B]`` per-rollout candidates, M >= 2; the first and last rows
            are read.
        variances: unused (β comes from the paired differences).

    Returns:
        ``(value [*B], weights [H + 1, *B])``: ``1 - β`` on V̂_0, ``β`` on V̂_H, 0 elsewhere.

    Example:
        >>> samples = torch.tensor([[[1.0], [3.0]], [[2.0], [6.0]]])  # d = (1, 3): β = 0.75
        >>> value, weights = combine_shrinkage(samples)
        >>> value, weights.squeeze(-1)  # 0.25 · 2 + 0.75 · 4
        (tensor([3.5000]), tensor([0.2500, 0.7500]))
    """
    beta = shrinkage_weight(samples[-1] - samples[0], dim=0)  # [*B]
    candidates = samples.mean(1)
    weights = torch.zeros_like(candidates)
    weights[0] = 1 - beta
    weights[-1] += beta  # H = 0: one candidate, weight 1
    return (1 - beta) * candidates[0] + beta * candidates[-1], weights


@functools.lru_cache(maxsize=64)
def _fixed_weights(weights: tuple, dtype, device) -> torch.Tensor:
    """Fixed weights as a tensor on ``device``, made once per setting (not copied each call)."""
    return torch.tensor(weights, dtype=dtype, device=device)


@horizon_combiner()
def combine_fixed(
    samples: torch.Tensor, variances: torch.Tensor | None = None, *, weights
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Fixed convex weights over the candidates.

    .. math:: \hat V = \sum_{h=0}^H w_h \hat V_h

    ``(1, 0)`` is TD(0) with V(s') averaged over the M rollouts' next actions (the control for
    what the γ-model adds), ``(0.5, 0.5)`` at H = 1 is :func:`combine_mean`. A tuple
    ``horizon_weighting`` is resolved to this combiner with its weights bound.

    Args:
        samples: ``[H + 1, M, *B]`` per-rollout candidates.
        variances: unused.
        weights: H + 1 numbers, non-negative, summing to 1 (:func:`check_horizon_weighting`).

    Returns:
        ``(value [*B], weights [H + 1, *B])``.

    Example:
        >>> samples = torch.tensor([[[1.0], [3.0]], [[2.0], [6.0]]])  # V̂_0 = 2, V̂_1 = 4
        >>> value, w = combine_fixed(samples, weights=(0.75, 0.25))
        >>> value, w.squeeze(-1)  # 0.75 · 2 + 0.25 · 4
        (tensor([2.5000]), tensor([0.7500, 0.2500]))
    """
    candidates = samples.mean(1)
    fixed = check_horizon_weighting(weights, candidates.shape[0] - 1)
    if not isinstance(fixed, tuple):
        raise ValueError(f"combine_fixed needs a sequence of numbers as weights, got {weights!r}")
    fixed = _fixed_weights(fixed, candidates.dtype, candidates.device)
    fixed = fixed.view(-1, *[1] * (candidates.ndim - 1))
    return (fixed * candidates).sum(0), fixed.expand_as(candidates)


# name -> combiner
COMBINERS: dict[str, Combiner] = {
    "last": combine_last,
    "mean": combine_mean,
    "inverse_variance": combine_inverse_variance,
    "shrinkage": combine_shrinkage,
}
HORIZON_WEIGHTINGS = tuple(COMBINERS)


def check_horizon_weighting(weighting, horizon: int | None = None):
    r"""``weighting`` validated: a name in :data:`HORIZON_WEIGHTINGS`, a combiner (any
    callable, returned as is), or fixed convex weights :math:`(w_0, …, w_H)` (returned as a
    tuple of floats).

    Fixed weights must be finite, non-negative and sum to 1 (within 1e-6); with ``horizon``
    given, there must be ``horizon + 1`` of them.

    Example:
        >>> check_horizon_weighting([0.75, 0.25], horizon=1)
        (0.75, 0.25)
        >>> check_horizon_weighting("mean")
        'mean'
    """
    expected = (
        f"horizon_weighting must be one of {HORIZON_WEIGHTINGS}, a combiner (callable) or a "
        "sequence of H + 1"
    )
    if isinstance(weighting, str):
        if weighting not in HORIZON_WEIGHTINGS:
            raise ValueError(f"{expected} fixed weights, got {weighting!r}")
        return weighting
    if callable(weighting):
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


def resolve_combiner(
    weighting, horizon: int | None = None, num_samples: int | None = None
) -> Combiner:
    """The combiner ``weighting`` names (see :func:`check_horizon_weighting`): a registered
    one, fixed weights bound to :func:`combine_fixed`, or the callable itself; with
    ``num_samples`` given, checked to have the rollouts M it declares it needs
    (:func:`horizon_combiner`), whether it was named or passed as a callable.

    Example:
        >>> resolve_combiner("last") is combine_last
        True
        >>> resolve_combiner((0.5, 0.5), horizon=1).keywords
        {'weights': (0.5, 0.5)}
        >>> resolve_combiner(combine_shrinkage, num_samples=1)
        Traceback (most recent call last):
        ...
        ValueError: horizon_weighting=combine_shrinkage estimates variances from the M rollouts, so it needs num_samples >= 2, got 1 (a weighting of one rollout: 'last', the paper's, or 'mean')
    """
    weighting = check_horizon_weighting(weighting, horizon)
    if isinstance(weighting, str):
        combiner = COMBINERS[weighting]
    elif isinstance(weighting, tuple):
        combiner = functools.partial(combine_fixed, weights=weighting)
    else:
        combiner = weighting
    need = getattr(combiner, "min_samples", 1)
    if num_samples is not None and num_samples < need:
        name = (
            repr(weighting)
            if isinstance(weighting, str)
            else getattr(combiner, "__name__", combiner)
        )
        raise ValueError(
            f"horizon_weighting={name} estimates variances from the M rollouts, so it needs "
            f"num_samples >= {need}, got {num_samples} (a weighting of one rollout: 'last', "
            "the paper's, or 'mean')"
        )
    return combiner


def horizons_read(combiner: Combiner, horizon: int) -> range:
    """The candidates a combiner reads: V̂_H alone for one declared ``last_only``
    (:func:`combine_last`: the bootstrap V is then needed at s_H only, as in Theorem 2's
    formula), V̂_0..V̂_H for every other one.

    Example:
        >>> horizons_read(combine_last, 3), horizons_read(combine_mean, 3)
        (range(3, 4), range(0, 4))
    """
    if getattr(combiner, "last_only", False):
        return range(horizon, horizon + 1)
    return range(horizon + 1)
