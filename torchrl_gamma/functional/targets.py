"""The bootstrapped generative-TD target: a mixture of a single-step Gaussian and a γ-model.

    μ_target(x | s, a) = (1 - w) N(x; s', σ² I) + w μ_θ̄(x | s', a'),   w = γ (1 - terminated)

(Janner et al. 2020, Section 3; Algorithm 1 draws from it, Algorithm 2 scores it.)
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "bootstrap_weight",
    "bootstrapped_log_prob",
    "gaussian_log_prob",
    "sample_bootstrapped",
]


def bootstrap_weight(model_gamma: float | torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
    r"""Mixture weight of the bootstrapped γ-model term, ``w_t = γ (1 - terminated_t)``.

    A terminated transition is absorbing: all target mass is on the single-step term
    (``w = 0``). Truncation is not termination: pass only the ``terminated`` flag.

    Args:
        model_gamma: the γ-model discount γ (float or 0-dim tensor).
        terminated: ``[*B]`` bool or {0, 1} tensor.

    Returns:
        ``[*B]`` float tensor of weights in [0, γ].

    Example:
        >>> bootstrap_weight(0.9, torch.tensor([False, True]))
        tensor([0.9000, 0.0000])
    """
    live = 1.0 - terminated.to(torch.get_default_dtype())
    return model_gamma * live


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, sigma: float) -> torch.Tensor:
    r"""Isotropic Gaussian log-density summed over the last dim.

    .. math:: \log\mathcal N(x; m, \sigma^2 I) = -\tfrac{\|x-m\|^2}{2\sigma^2}
              - D \log\sigma - \tfrac D2 \log 2\pi

    Args:
        x: ``[*B, D]`` points (broadcast against ``mean``).
        mean: ``[*B, D]`` means.
        sigma: standard deviation σ > 0.

    Returns:
        ``[*B]`` log-densities.

    Example:
        >>> round(float(gaussian_log_prob(torch.zeros(2), torch.zeros(2), 1.0)), 4)
        -1.8379
    """
    d = x.shape[-1]
    sq = (x - mean).pow(2).sum(-1)
    return -0.5 * sq / sigma**2 - d * math.log(sigma) - 0.5 * d * math.log(2 * math.pi)


def bootstrapped_log_prob(
    single_step_log_prob: torch.Tensor, bootstrap_log_prob: torch.Tensor, weight: torch.Tensor
) -> torch.Tensor:
    r"""Log-density of the bootstrapped target mixture, computed stably.

    .. math:: \log\big[(1-w)\, p_1(x) + w\, \mu_{\bar\theta}(x)\big]
              = \operatorname{logsumexp}\big(\log(1-w) + \log p_1,\; \log w + \log\mu_{\bar\theta}\big)

    ``w = 0`` (terminated, or γ = 0) gives exactly ``log p_1``.

    See Janner et al. 2020, Algorithm 2.

    Args:
        single_step_log_prob: ``[*B]`` log N(x; s', σ²I).
        bootstrap_log_prob: ``[*B]`` log μ_θ̄(x | s', a').
        weight: ``[*B]`` mixture weights w (broadcast).

    Returns:
        ``[*B]`` log-densities.

    Example:
        >>> lp = bootstrapped_log_prob(torch.tensor([0.0]), torch.tensor([0.0]), torch.tensor([0.3]))
        >>> float(lp)
        0.0
    """
    weight = torch.as_tensor(weight, dtype=single_step_log_prob.dtype)
    terms = torch.stack(
        [torch.log1p(-weight) + single_step_log_prob, torch.log(weight) + bootstrap_log_prob]
    )
    return torch.logsumexp(terms, dim=0)


def sample_bootstrapped(
    single_step_samples: torch.Tensor, bootstrap_samples: torch.Tensor, weight: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Draw from the target mixture given draws from both of its components.

    .. math:: x = b\, x_{\bar\theta} + (1-b)\, x_1, \qquad b \sim \mathrm{Bernoulli}(w)

    Fixed shapes (both components are drawn for every row, one is kept), so no host sync.

    Args:
        single_step_samples: ``[*S, *B, D]`` draws from N(s', σ²I).
        bootstrap_samples: ``[*S, *B, D]`` draws from μ_θ̄(·|s', a').
        weight: ``[*B]`` mixture weights.

    Returns:
        ``(samples [*S, *B, D], from_bootstrap [*S, *B] bool)``.

    Example:
        >>> x, b = sample_bootstrapped(torch.zeros(4, 2, 1), torch.ones(4, 2, 1),
        ...                            torch.tensor([0.0, 1.0]))
        >>> x[..., 0].tolist(), b.all(0).tolist()
        ([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]], [False, True])
    """
    shape = single_step_samples.shape[:-1]
    weight = torch.as_tensor(weight, dtype=single_step_samples.dtype).expand(shape)
    from_bootstrap = torch.rand(shape, device=single_step_samples.device) < weight
    samples = torch.where(from_bootstrap[..., None], bootstrap_samples, single_step_samples)
    return samples, from_bootstrap
