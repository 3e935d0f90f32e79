"""Adapters that expose a TorchRL `SACLoss`'s policy and soft value as TensorDict modules.

They hold the loss by reference (never as a submodule) and read its *current* parameters at
call time — actor, target critics (or target value network for SAC v1) and α — so an estimator
built from them follows training without being rebuilt.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, set_composite_lp_aggregate
from torch.func import functional_call
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules.distributions.utils import rsample_and_log_prob

from torchrl_gamma.modules.actor_dist import reused_distribution

__all__ = ["SACPolicy", "SACSoftValue", "sac_alpha"]


def sac_alpha(loss) -> torch.Tensor:
    r"""The entropy coefficient α of a TorchRL ``SACLoss``, detached, from its public state.

    .. math:: \alpha = \exp\big(\mathrm{clamp}(\log\alpha,\ \log\alpha_{\min},\ \log\alpha_{\max})\big)

    from ``loss.log_alpha`` and the bounds ``loss.min_log_alpha`` / ``loss.max_log_alpha``
    (``None`` when unset): the value SACLoss itself uses. TorchRL 0.15 has no public α property
    (its private ``_alpha`` computes the same, clamping ``log_alpha`` in place); this reads α
    without writing anything.

    Example:
        >>> from types import SimpleNamespace
        >>> loss = SimpleNamespace(log_alpha=torch.tensor(0.0), min_log_alpha=None,
        ...                        max_log_alpha=torch.tensor(-1.0))
        >>> sac_alpha(loss)  # exp(-1)
        tensor(0.3679)
    """
    log_alpha = loss.log_alpha.detach()
    low, high = loss.min_log_alpha, loss.max_log_alpha
    if low is not None or high is not None:
        log_alpha = log_alpha.clamp(low, high)
    return log_alpha.exp()


def _leading_copies(tensordict: TensorDictBase, keys) -> int:
    """n when every entry ``keys`` of ``tensordict`` is one tensor expanded n > 1 times along
    the leading dim (stride 0, as the γ-MVE estimator's M copies of s'), else 0."""
    if tensordict.batch_dims < 2 or tensordict.batch_size[0] < 2:
        return 0
    values = [tensordict.get(k, None) for k in keys]
    if any(v is None or v.stride(0) != 0 for v in values):
        return 0
    return tensordict.batch_size[0]


def _sample_with_log_prob(loss, tensordict: TensorDictBase, cache: dict):
    """a ~ π(s) (rsample) and log π(a|s) with the loss's actor. An input that is n copies of
    one batch (:func:`_leading_copies`) runs the actor network once and draws the n samples
    with ``sample_shape=(n,)``: the same noise, in the same order, as n rows would draw."""
    copies = _leading_copies(tensordict, loss.actor_network.in_keys)
    with (
        set_exploration_type(ExplorationType.RANDOM),
        loss.actor_network_params.to_module(loss.actor_network, preserve_module_state=False),
        set_composite_lp_aggregate(True),
        reused_distribution(loss.actor_network, cache),
    ):
        if copies:
            dist = loss.actor_network.get_dist(tensordict[0])
            return rsample_and_log_prob(dist, (copies,))
        dist = loss.actor_network.get_dist(tensordict)
        return rsample_and_log_prob(dist)


def _target_critics(loss, td: TensorDictBase) -> torch.Tensor:
    """``[K, *B, 1]``: each of the loss's K target critics on ``td`` (its ``state_action_value``)."""
    params = loss.target_qvalue_network_params.data
    net, key = loss.qvalue_network, loss.tensor_keys.state_action_value
    return torch.stack(
        [
            functional_call(net, dict(params[i].flatten_keys(".").items()), (td.copy(),)).get(key)
            for i in range(params.shape[0])
        ]
    )


class SACPolicy(TensorDictModuleBase):
    """π(·|s) of a SACLoss: writes a sampled ``action`` and its ``log_prob_key``.

    An input that is n copies of one batch along its leading dim (an ``expand``, as the γ-MVE
    estimator's M rollouts of s') runs the actor network once and draws the n actions from
    it: the same draws as on n materialised copies, for 1/n of the network's cost.

    Args:
        loss: a TorchRL ``SACLoss``.
        log_prob_key: where to write log π(a|s).
    """

    def __init__(self, loss, log_prob_key="action_log_prob") -> None:
        super().__init__()
        self.__dict__["loss"] = loss
        self.__dict__["_dists"] = {}  # the actor's reused distributions
        self.in_keys = list(loss.actor_network.in_keys)
        self.out_keys = [loss.tensor_keys.action, log_prob_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action, log_prob = _sample_with_log_prob(self.loss, tensordict, self._dists)
        tensordict.set(self.out_keys[0], action)
        tensordict.set(self.out_keys[1], log_prob)
        return tensordict


class SACSoftValue(TensorDictModuleBase):
    r"""SAC's bootstrap state value, one-sample estimate.

    * version 2 (no value network): :math:`V(s) = \min_j \bar Q_j(s, a) - \alpha \log\pi(a|s)`,
      ``a ~ π(s)``, with the target critics — the quantity SACLoss itself bootstraps on.
    * version 1: the target value network :math:`\bar V(s)`.

    Writes ``loss.tensor_keys.value`` (``[*B, 1]``) and, for v2, the per-critic values
    :math:`\bar Q_j(s, a) - \alpha \log\pi(a|s)` under ``ensemble_key`` (``[*B, K]``, for
    :class:`~torchrl_gamma.value.GammaMVEEstimator`'s inverse-variance weighting). For v2, an action already in the input
    together with its log-probability (``log_prob_key``, as :class:`SACPolicy` writes them) is
    reused instead of drawing a new one: γ-MVE evaluates V and r_π at the same (s_H, a_H),
    which saves an actor pass and cancels the entropy term of ``V - r_π`` exactly. The target
    critics are evaluated one after the other with ``torch.func.functional_call`` (on CPU this
    beats the loss's vmapped call, whose batched matmuls and broadcast bias adds are slower
    than one ``addmm`` per critic at the estimator's M × B × (H + 1) rows; equal up to float
    rounding).
    """

    def __init__(
        self, loss, log_prob_key="action_log_prob", ensemble_key="state_value_ensemble"
    ) -> None:
        super().__init__()
        self.__dict__["loss"] = loss
        self.__dict__["_dists"] = {}  # the actor's reused distributions
        self.log_prob_key = log_prob_key
        self.ensemble_key = ensemble_key
        self.version = loss._version
        if self.version == 1:
            self.in_keys = list(loss.value_network.in_keys)
        else:
            self.in_keys = list(loss.actor_network.in_keys)
        self.out_keys = [loss.tensor_keys.value]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        if self.version == 1:
            td = tensordict.select(*self.in_keys).copy()
            with loss.target_value_network_params.data.to_module(loss.value_network):
                loss.value_network(td)
            tensordict.set(self.out_keys[0], td.get(loss.tensor_keys.value))
            return tensordict
        action = tensordict.get(loss.tensor_keys.action, None)
        log_prob = tensordict.get(self.log_prob_key, None)
        if action is None or log_prob is None:
            action, log_prob = _sample_with_log_prob(loss, tensordict, self._dists)
        td = tensordict.select(*loss.qvalue_network.in_keys, strict=False).copy()
        td.set(loss.tensor_keys.action, action)
        q = _target_critics(loss, td)  # [K, *B, 1]
        q_min = q.min(0)[0]
        if log_prob.shape != q_min.shape:
            log_prob = log_prob.unsqueeze(-1)
        bonus = sac_alpha(loss) * log_prob
        tensordict.set(self.out_keys[0], q_min - bonus)
        tensordict.set(self.ensemble_key, q.squeeze(-1).movedim(0, -1) - bonus)
        return tensordict
