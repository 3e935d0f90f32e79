"""Rational-quadratic spline (Durkan et al. 2019) on a fixed interval, without host syncs."""

from __future__ import annotations

import torch
from torch.nn import functional as F

__all__ = ["rational_quadratic_spline"]


def _bin_index(bin_locations: torch.Tensor, inputs: torch.Tensor, eps: float = 1e-6):
    # nflows' torchutils.searchsorted, including its in-place nudge of the last edge (so that
    # an input equal to the right edge falls into the last bin).
    bin_locations[..., -1] += eps
    return torch.sum(inputs[..., None] >= bin_locations, dim=-1) - 1


def _knots(unnormalized: torch.Tensor, min_size: float, low: float, high: float):
    """Bin sizes (softmax, floored at ``min_size``) on ``[low, high]``: knot positions
    ``[*B, K + 1]`` (ends exact) and sizes ``[*B, K]``, as nflows computes them."""
    num_bins = unnormalized.shape[-1]
    sizes = F.softmax(unnormalized, dim=-1)
    sizes = min_size + (1 - min_size * num_bins) * sizes
    cum = torch.cumsum(sizes, dim=-1)
    cum = F.pad(cum, pad=(1, 0), mode="constant", value=0.0)
    cum = (high - low) * cum + low
    cum[..., 0] = low
    cum[..., -1] = high
    return cum, cum[..., 1:] - cum[..., :-1]


def rational_quadratic_spline(
    inputs: torch.Tensor,
    unnormalized_widths: torch.Tensor,
    unnormalized_heights: torch.Tensor,
    unnormalized_derivatives: torch.Tensor,
    *,
    inverse: bool = False,
    left: float = 0.0,
    right: float = 1.0,
    bottom: float = 0.0,
    top: float = 1.0,
    min_bin_width: float = 1e-3,
    min_bin_height: float = 1e-3,
    min_derivative: float = 1e-3,
    with_logabsdet: bool = True,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    r"""Monotone rational-quadratic spline y = g(x) on ``[left, right] -> [bottom, top]``.

    With K bins of widths w_k and heights h_k (softmax of the unnormalised values, floored by
    ``min_bin_*``), knot slopes d_k = min_derivative + softplus(·), s_k = h_k / w_k and
    θ = (x - x_k) / w_k inside bin k:

    .. math::

        g(x) = y_k + \frac{h_k\,[s_k θ^2 + d_k θ(1-θ)]}{s_k + (d_{k+1} + d_k - 2 s_k)\,θ(1-θ)},
        \qquad \log g'(x) = \log\frac{s_k^2 [d_{k+1} θ^2 + 2 s_k θ(1-θ) + d_k (1-θ)^2]}
        {[s_k + (d_{k+1} + d_k - 2 s_k) θ(1-θ)]^2}

    (Durkan et al. 2019, Eqs. 4 and 5; the inverse solves the quadratic for θ). The same
    operations, in the same order, as ``nflows.transforms.splines.rational_quadratic_spline``
    — so the results are identical — without its two host synchronisations: the domain check
    ``min(inputs) < left or max(inputs) > right`` and the inverse's ``assert discriminant >=
    0``. Both stall an accelerator and break a ``torch.compile`` graph on every call. Callers
    own the domain: :class:`~torchrl_gamma.modules.flow.MaskFreeRQSplineCoupling` clamps its
    inputs into the interval and selects the identity tail outside it.

    Args:
        inputs: ``[*B]`` points inside the domain (``[bottom, top]`` when ``inverse``).
        unnormalized_widths, unnormalized_heights: ``[*B, K]``.
        unnormalized_derivatives: ``[*B, K + 1]`` (slopes at the K + 1 knots).
        inverse: evaluate g⁻¹ instead of g.
        with_logabsdet: ``False`` skips the log-derivative (``None`` is returned in its
            place): a sampler that discards it saves its arithmetic; the outputs are the same.

    Returns:
        ``(outputs [*B], logabsdet [*B])``: g(x) and log g'(x), or g⁻¹(y) and -log g'(g⁻¹(y)).

    Example:
        >>> import torch
        >>> x = torch.tensor([0.1, 0.5, 0.9])
        >>> w, h, d = torch.zeros(3, 4), torch.zeros(3, 4), torch.zeros(3, 5)
        >>> y, logdet = rational_quadratic_spline(x, w, h, d)   # equal bins: close to identity
        >>> x_back, inv_logdet = rational_quadratic_spline(y, w, h, d, inverse=True)
        >>> bool(torch.allclose(x_back, x, atol=1e-5)), bool(torch.allclose(logdet, -inv_logdet))
        (True, True)
    """
    num_bins = unnormalized_widths.shape[-1]
    if min_bin_width * num_bins > 1.0:
        raise ValueError(f"min_bin_width * num_bins must be <= 1, got {min_bin_width} * {num_bins}")
    if min_bin_height * num_bins > 1.0:
        raise ValueError(
            f"min_bin_height * num_bins must be <= 1, got {min_bin_height} * {num_bins}"
        )

    cumwidths, widths = _knots(unnormalized_widths, min_bin_width, left, right)
    derivatives = min_derivative + F.softplus(unnormalized_derivatives)
    cumheights, heights = _knots(unnormalized_heights, min_bin_height, bottom, top)

    bin_idx = _bin_index(cumheights if inverse else cumwidths, inputs)[..., None]

    input_cumwidths = cumwidths.gather(-1, bin_idx)[..., 0]
    input_bin_widths = widths.gather(-1, bin_idx)[..., 0]
    input_cumheights = cumheights.gather(-1, bin_idx)[..., 0]
    delta = heights / widths
    input_delta = delta.gather(-1, bin_idx)[..., 0]
    input_derivatives = derivatives.gather(-1, bin_idx)[..., 0]
    input_derivatives_plus_one = derivatives[..., 1:].gather(-1, bin_idx)[..., 0]
    input_heights = heights.gather(-1, bin_idx)[..., 0]

    if inverse:
        a = (inputs - input_cumheights) * (
            input_derivatives + input_derivatives_plus_one - 2 * input_delta
        ) + input_heights * (input_delta - input_derivatives)
        b = input_heights * input_derivatives - (inputs - input_cumheights) * (
            input_derivatives + input_derivatives_plus_one - 2 * input_delta
        )
        c = -input_delta * (inputs - input_cumheights)
        discriminant = b.pow(2) - 4 * a * c  # >= 0 for a monotone spline (no host check)
        root = (2 * c) / (-b - torch.sqrt(discriminant))
        outputs = root * input_bin_widths + input_cumwidths
        if not with_logabsdet:
            return outputs, None
        theta_one_minus_theta = root * (1 - root)
        denominator = input_delta + (
            (input_derivatives + input_derivatives_plus_one - 2 * input_delta)
            * theta_one_minus_theta
        )
        derivative_numerator = input_delta.pow(2) * (
            input_derivatives_plus_one * root.pow(2)
            + 2 * input_delta * theta_one_minus_theta
            + input_derivatives * (1 - root).pow(2)
        )
        logabsdet = torch.log(derivative_numerator) - 2 * torch.log(denominator)
        return outputs, -logabsdet

    theta = (inputs - input_cumwidths) / input_bin_widths
    theta_one_minus_theta = theta * (1 - theta)
    numerator = input_heights * (
        input_delta * theta.pow(2) + input_derivatives * theta_one_minus_theta
    )
    denominator = input_delta + (
        (input_derivatives + input_derivatives_plus_one - 2 * input_delta) * theta_one_minus_theta
    )
    outputs = input_cumheights + numerator / denominator
    if not with_logabsdet:
        return outputs, None
    derivative_numerator = input_delta.pow(2) * (
        input_derivatives_plus_one * theta.pow(2)
        + 2 * input_delta * theta_one_minus_theta
        + input_derivatives * (1 - theta).pow(2)
    )
    logabsdet = torch.log(derivative_numerator) - 2 * torch.log(denominator)
    return outputs, logabsdet
