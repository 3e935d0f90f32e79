"""`FlowGammaModel`: a conditional neural-spline-flow γ-model on `nflows` coupling transforms."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from nflows.transforms import CompositeTransform, PiecewiseRationalQuadraticCouplingTransform
from nflows.transforms.splines.rational_quadratic import (
    DEFAULT_MIN_BIN_HEIGHT,
    DEFAULT_MIN_BIN_WIDTH,
    DEFAULT_MIN_DERIVATIVE,
)
from nflows.utils import torchutils
from tensordict.utils import NestedKey
from torch import nn
from torch.nn import functional as F
from torchrl.modules import MLP

from torchrl_gamma._checks import check_positive_int
from torchrl_gamma.functional.splines import rational_quadratic_spline
from torchrl_gamma.modules.parameterization import NormalizedGammaModel

__all__ = ["FlowGammaModel", "MaskFreeRQSplineCoupling"]

_LOG_2PI = float(np.log(2 * np.pi))


class _Conditioner(nn.Module):
    """Coupling conditioner: MLP on ``[identity features, context]`` (nflows' net signature)."""

    def __init__(self, in_features: int, out_features: int, hidden: Sequence[int]) -> None:
        super().__init__()
        # nflows divides the spline logits by sqrt(hidden_features) when this attribute exists.
        self.hidden_features = hidden[-1]
        self.net = MLP(
            in_features=in_features,
            out_features=out_features,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )
        last = self.net[-1]
        # Near-constant spline at initialisation (as nflows' ResidualNet does), while keeping
        # every weight non-zero so that gradients reach all layers from the first step.
        nn.init.uniform_(last.weight, -1e-3, 1e-3)
        nn.init.uniform_(last.bias, -1e-3, 1e-3)

    def forward(self, inputs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([inputs, context], dim=-1))


class MaskFreeRQSplineCoupling(PiecewiseRationalQuadraticCouplingTransform):
    """nflows' rational-quadratic spline coupling with linear tails, without masked indexing.

    nflows' ``unconstrained_rational_quadratic_spline`` gathers the inside-interval entries
    with boolean masks (data-dependent shapes and a host sync per layer). This subclass runs
    the rational-quadratic spline on every entry, clamped into ``[-tail_bound, tail_bound]``,
    and selects the identity tail with ``torch.where``: the same function (linear tails,
    boundary derivative 1) in fixed shapes. The spline is
    :func:`torchrl_gamma.functional.splines.rational_quadratic_spline` — nflows' arithmetic
    without its per-call domain check and assert, which would sync the host and break
    ``torch.compile`` graphs (the clamp makes the check moot).
    """

    def __init__(self, mask, transform_net_create_fn, num_bins: int, tail_bound: float) -> None:
        super().__init__(
            mask,
            transform_net_create_fn,
            num_bins=num_bins,
            tails="linear",
            tail_bound=tail_bound,
        )
        # Boundary derivative logit: softplus(c) + min_derivative == 1 (linear tails).
        self._boundary_logit = float(np.log(np.exp(1 - self.min_derivative) - 1))

    def inverse_outputs(self, inputs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """``inverse(inputs, context)[0]`` without the log-determinant: what sampling needs.

        The same operations as nflows' ``CouplingTransform.inverse`` on ``inputs [N, D]`` (no
        unconditional transform here), less the log-derivative arithmetic.
        """
        identity_split = inputs[:, self.identity_features, ...]
        params = self.transform_net(identity_split, context)
        params = params.reshape(inputs.shape[0], self.num_transform_features, -1)
        transform_split, _ = self._piecewise_cdf(
            inputs[:, self.transform_features, ...], params, inverse=True, with_logabsdet=False
        )
        outputs = torch.empty_like(inputs)
        outputs[:, self.identity_features] = identity_split
        outputs[:, self.transform_features] = transform_split
        return outputs

    def _piecewise_cdf(self, inputs, transform_params, inverse=False, with_logabsdet=True):
        nb = self.num_bins
        norm = float(np.sqrt(self.transform_net.hidden_features))
        widths = transform_params[..., :nb] / norm
        heights = transform_params[..., nb : 2 * nb] / norm
        derivatives = F.pad(transform_params[..., 2 * nb :], pad=(1, 1), value=self._boundary_logit)
        bound = self.tail_bound
        inside = (inputs >= -bound) & (inputs <= bound)
        out, logabsdet = rational_quadratic_spline(
            inputs=inputs.clamp(-bound, bound),
            unnormalized_widths=widths,
            unnormalized_heights=heights,
            unnormalized_derivatives=derivatives,
            inverse=inverse,
            left=-bound,
            right=bound,
            bottom=-bound,
            top=bound,
            min_bin_width=DEFAULT_MIN_BIN_WIDTH,
            min_bin_height=DEFAULT_MIN_BIN_HEIGHT,
            min_derivative=DEFAULT_MIN_DERIVATIVE,
            with_logabsdet=with_logabsdet,
        )
        out = torch.where(inside, out, inputs)
        return out, None if logabsdet is None else torch.where(inside, logabsdet, 0.0)


class FlowGammaModel(NormalizedGammaModel):
    r"""Conditional neural-spline-flow γ-model: an invertible map from N(0, I) to μ(·|s, a).

    .. math::

        \log\mu(s_e \mid s, a) = \log\mathcal N(f(u; c); 0, I) + \log|\det \partial f/\partial u|
        - \textstyle\sum_i \log \sigma_i, \qquad u = (y - m)/\sigma,\; c = (\tilde s, a)

    with ``y = s_e`` (or ``s_e - s`` when ``delta=True``), fixed normalisation ``m, σ`` (see
    :class:`StateParameterization`, set with ``set_normalization`` / ``fit_normalization``)
    and ``f`` a stack of rational-quadratic spline couplings (Durkan et al. 2019) whose
    conditioner MLPs read the untouched half of ``u`` and the context ``c``. Outside
    ``[-tail_bound, tail_bound]`` each spline is the identity (linear tails).

    Paper defaults (Janner et al. 2020, Appendix C): 6 couplings, 16 bins on [-10, 10],
    conditioners with 3 hidden layers of 256. Sampling is one pass (coupling, not
    autoregressive), reparameterised, and skips the log-determinant it does not use. A 1-D
    observation is supported: each layer then transforms its single feature conditioned on
    the context only.

    Args:
        observation_dim: observation size D.
        action_dim: action size.
        num_layers: number of coupling transforms (alternating masks).
        num_bins: spline bins per feature.
        tail_bound: spline domain ``[-B, B]`` in normalised units.
        hidden_sizes: conditioner MLP hidden layers.
        delta: model ``s_e - s`` instead of ``s_e``.
        in_keys, out_keys, validate_args: see :class:`GammaModelModule`.

    Example:
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> model = FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(32, 32))
        >>> obs, act = torch.randn(8, 3), torch.randn(8, 1)
        >>> s_e = model.sample(obs, act, num_samples=5)
        >>> s_e.shape, model.log_prob(s_e, obs, act).shape
        (torch.Size([5, 8, 3]), torch.Size([5, 8]))
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        num_layers: int = 4,
        num_bins: int = 16,
        tail_bound: float = 10.0,
        hidden_sizes: Sequence[int] = (128, 128),
        delta: bool = True,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        validate_args: bool = False,
    ) -> None:
        super().__init__(
            observation_dim,
            action_dim,
            in_keys=in_keys,
            out_keys=out_keys,
            validate_args=validate_args,
            delta=delta,
        )
        num_layers = check_positive_int(num_layers, "num_layers")
        num_bins = check_positive_int(num_bins, "num_bins")
        if not tail_bound > 0:
            raise ValueError(f"tail_bound must be > 0, got {tail_bound!r}")
        hidden = [check_positive_int(h, "hidden_sizes entry") for h in hidden_sizes]
        if not hidden:
            raise ValueError("hidden_sizes must list at least one hidden layer size, got ()")
        context_dim = observation_dim + action_dim

        def make_net(in_features, out_features):
            return _Conditioner(in_features + context_dim, out_features, hidden)

        layers = []
        for i in range(num_layers):
            if observation_dim == 1:
                mask = torch.ones(1)
            else:
                mask = torchutils.create_alternating_binary_mask(observation_dim, even=i % 2 == 0)
            layers.append(MaskFreeRQSplineCoupling(mask, make_net, num_bins, float(tail_bound)))
        self.transform = CompositeTransform(layers)

    # flow ------------------------------------------------------------------------
    def _sample(self, observation, action, num_samples):
        n = observation.shape[0]
        context = self.param.context(observation, action).repeat(num_samples, 1)
        noise = torch.randn(
            num_samples * n, self.observation_dim, device=context.device, dtype=context.dtype
        )
        u = noise  # the inverse of the coupling stack, last layer first, as nflows runs it
        for layer in reversed(self.transform._transforms):
            u = layer.inverse_outputs(u, context)
        u = u.reshape(num_samples, n, self.observation_dim)
        return self.param.decode(u, observation)

    def _log_prob(self, future_observation, observation, action):
        context = self.param.context(observation, action)
        u = self.param.encode(future_observation, observation)
        z, logabsdet = self.transform(u, context=context)
        base = -0.5 * (z.pow(2).sum(-1) + self.observation_dim * _LOG_2PI)
        return base + logabsdet - self.param.log_abs_det()
