"""`ComposedGammaModel`: a longer-horizon γ̃-model sampled by composing a γ-model (Theorem 1)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gamma._checks import check_discounts, check_positive_int
from torchrl_gamma.functional.rollout_weights import (
    composition_weights,
    horizon_for_tail,
    terminal_weight,
)
from torchrl_gamma.modules.actor_dist import reused_distribution
from torchrl_gamma.modules.base import GammaModelModule

__all__ = ["ComposedGammaModel"]


class ComposedGammaModel(GammaModelModule):
    r"""Samples of μ(·|s, a; γ̃) for γ̃ >= γ from a γ-model of discount γ and its policy.

    .. math::

        s_e = s^N, \quad N \sim \beta, \qquad s^n \sim \mu(\cdot \mid s^{n-1}, a^{n-1}; \gamma),
        \; a^n \sim \pi(s^n), \; (s^0, a^0) = (s, a),

    with β the Theorem 1 weights truncated at H, the tail w_H on step H
    (:func:`~torchrl_gamma.functional.composition_weights`): the law of s_e is
    :math:`\sum_{n<H} \alpha_n \mu_n + (\alpha_H + w_H) \mu_H`, which differs from μ(·|s, a; γ̃)
    by at most w_H = ``tail_weight`` in total variation. So a value computed from it, e.g.
    :class:`~torchrl_gamma.GammaModelValue` with ``model_gamma=gamma``, is off by at most
    :math:`\frac{\tilde\gamma}{1-\tilde\gamma} w_H (r_{\max} - r_{\min})` (departure rewards;
    :math:`\frac{1}{1-\tilde\gamma}` for arrival ones) besides the base model's own error.

    Each sample rolls the base model H steps under ``actor_network`` (RANDOM exploration) and
    keeps step N: H base samples and H - 1 actor calls per sample, no host sync. It has no
    density. It is a :class:`GammaModelModule` like any other: the estimator, ``GammaModelValue``
    and the benchmarks take it as a γ-model of discount γ̃.

    Args:
        gamma_model: the base γ-model μ(·|s, a; γ) (held by reference).
        actor_network: the policy π of the base model, reading ``observation``, writing
            ``action``.
        model_gamma: the base model's discount γ.
        gamma: the composed model's discount γ̃ >= γ.
        horizon: rollout steps H >= 1; or
        tail_weight: the largest w_H allowed, H the smallest that meets it
            (:func:`~torchrl_gamma.functional.horizon_for_tail`). Give exactly one.
        observation_key, action_key: the keys the actor reads and writes.

    Example:
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_gamma import GaussianGammaModel
        >>> actor = TensorDictModule(torch.nn.Linear(3, 1), ["observation"], ["action"])
        >>> base = GaussianGammaModel(3, 1, hidden_sizes=(8,))
        >>> composed = ComposedGammaModel(base, actor, model_gamma=0.95, gamma=0.99,
        ...                               tail_weight=0.01)
        >>> composed.horizon, round(composed.tail_weight, 4)
        (21, 0.0092)
        >>> composed.sample(torch.zeros(5, 3), torch.zeros(5, 1), num_samples=2).shape
        torch.Size([2, 5, 3])
    """

    def __init__(
        self,
        gamma_model: GammaModelModule,
        actor_network: TensorDictModuleBase,
        *,
        model_gamma: float,
        gamma: float,
        horizon: int | None = None,
        tail_weight: float | None = None,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
    ) -> None:
        if not isinstance(gamma_model, GammaModelModule):
            raise ValueError(
                f"gamma_model must be a GammaModelModule, got {type(gamma_model).__name__}"
            )
        if not callable(actor_network):
            raise ValueError(f"actor_network must be a TorchRL actor, got {actor_network!r}")
        g, gt = check_discounts(model_gamma, gamma)
        if (horizon is None) == (tail_weight is None):
            raise ValueError(
                "give exactly one of horizon (the rollout steps H) and tail_weight (the largest "
                f"w_H allowed), got horizon={horizon!r}, tail_weight={tail_weight!r}"
            )
        h = horizon_for_tail(g, gt, tail_weight) if horizon is None else horizon
        h = check_positive_int(h, "horizon")
        super().__init__(
            gamma_model.observation_dim,
            gamma_model.action_dim,
            in_keys=gamma_model.in_keys,
            out_keys=gamma_model.out_keys,
        )
        self.model_gamma, self.gamma, self.horizon = g, gt, h
        self.tail_weight = float(terminal_weight(g, gt, h))
        self.observation_key, self.action_key = observation_key, action_key
        self.__dict__["base"] = gamma_model  # by reference: its parameters stay its trainer's
        self.__dict__["actor_network"] = actor_network
        self.__dict__["_dists"] = {}  # the actor's reused distributions (no host sync)
        self.register_buffer("weights", composition_weights(g, gt, h, dtype=torch.float32))

    def _sample(self, observation, action, num_samples):
        n = observation.shape[0]
        weights = self.weights.to(observation.device)
        steps = torch.multinomial(weights, num_samples * n, replacement=True).view(num_samples, n)
        x = self.base.sample(observation, action, num_samples=num_samples)  # s^1: [S, N, D]
        out = x
        with (
            set_exploration_type(ExplorationType.RANDOM),
            reused_distribution(self.actor_network, self._dists),
        ):
            for k in range(1, self.horizon):  # s^{k+1} from (s^k, a^k); keep s^N
                td = TensorDict({self.observation_key: x}, batch_size=x.shape[:-1])
                a = self.actor_network(td).get(self.action_key)
                x = self.base.sample(x, a)
                out = torch.where((steps >= k)[..., None], x, out)  # steps holds N - 1
        return out

    def extra_repr(self) -> str:
        return (
            f"model_gamma={self.model_gamma}, gamma={self.gamma}, horizon={self.horizon}, "
            f"tail_weight={self.tail_weight:.3g}"
        )
