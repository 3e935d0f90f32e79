"""`GaussianGammaModel`: a conditional diagonal Gaussian, the single-step model of MVE (γ = 0)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP

from torchrl_gamma._checks import check_positive_int
from torchrl_gamma.modules.parameterization import NormalizedGammaModel

__all__ = ["GaussianGammaModel"]


class GaussianGammaModel(NormalizedGammaModel):
    r"""μ(s_e | s, a) = N(m(s, a), diag σ(s, a)²) in the normalised space, with a density.

    .. math:: u \sim \mathcal N\big(m_\theta(\tilde s, a),\, \mathrm{diag}\,\sigma_\theta(\tilde s, a)^2\big),
              \qquad \log\sigma \in [\log\sigma_{\min}, \log\sigma_{\max}]

    Trained with γ = 0 it is the usual single-step dynamics model, and γ-MVE with it is MVE
    (Janner et al. 2020, Remark 2). Unimodal, so a poor γ-model for γ > 0; use
    :class:`FlowGammaModel` there. Defaults to the delta parameterisation (predict ``s' - s``).

    Example:
        >>> model = GaussianGammaModel(3, 1, hidden_sizes=(16,))
        >>> obs, act = torch.randn(5, 3), torch.randn(5, 1)
        >>> x = model.sample(obs, act, num_samples=2)
        >>> x.shape, model.log_prob(x, obs, act).shape
        (torch.Size([2, 5, 3]), torch.Size([2, 5]))
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        hidden_sizes: Sequence[int] = (256, 256),
        min_std: float = 1e-3,
        max_std: float = 10.0,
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
        if not 0 < min_std < max_std:
            raise ValueError(f"need 0 < min_std < max_std, got {min_std!r}, {max_std!r}")
        self.log_std_bounds = (math.log(min_std), math.log(max_std))
        self.net = MLP(
            in_features=observation_dim + action_dim,
            out_features=2 * observation_dim,
            num_cells=[check_positive_int(h, "hidden_sizes entry") for h in hidden_sizes],
            activation_class=nn.ReLU,
        )

    def _params(self, observation, action):
        mean, raw = self.net(self.param.context(observation, action)).chunk(2, dim=-1)
        lo, hi = self.log_std_bounds
        log_std = lo + 0.5 * (hi - lo) * (torch.tanh(raw) + 1)
        return mean, log_std

    def _sample(self, observation, action, num_samples):
        mean, log_std = self._params(observation, action)
        u = mean + log_std.exp() * torch.randn(num_samples, *mean.shape, device=mean.device)
        return self.param.decode(u, observation)

    def _log_prob(self, future_observation, observation, action):
        mean, log_std = self._params(observation, action)
        u = self.param.encode(future_observation, observation)
        z = (u - mean) / log_std.exp()
        d = self.observation_dim
        lp = -0.5 * z.pow(2).sum(-1) - log_std.sum(-1) - 0.5 * d * math.log(2 * math.pi)
        return lp - self.param.log_abs_det()
