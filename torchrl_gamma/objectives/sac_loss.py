"""`LazyTD0SACLoss`: TorchRL's SACLoss, without the TD(0) bootstrap its value estimator ignores."""

from __future__ import annotations

import torch
from torch import Tensor
from torchrl.objectives import SACLoss

__all__ = ["LazyTD0SACLoss"]


class LazyTD0SACLoss(SACLoss):
    r"""TorchRL's ``SACLoss`` (version 2) that computes its TD(0) bootstrap only when its value
    estimator reads it.

    For every critic update SACLoss computes

    .. math:: V(s') = \min_j \bar Q_j(s', a') - \alpha \log\pi(a'|s'),\qquad a' \sim \pi(s'),

    (an actor pass and the K target critics on the batch) and hands it to its value estimator
    as ``("next", value)``. A :class:`~torchrl_gamma.value.GammaMVEEstimator` past its TD(0)
    warm-up (``td0_weight = 0``, ``horizon >= 1``) bootstraps on its own expansion and never
    reads it: its :attr:`~torchrl_gamma.value.GammaMVEEstimator.reads_next_value` is then
    ``False``, and this loss skips that work. It still draws the standard-normal noise a' would
    have been sampled with, so the random stream — and every loss for a fixed seed — is the
    plain SACLoss's (the recipe's golden tests hold it to that).

    Any other estimator (one without ``reads_next_value``, e.g. TorchRL's TD(0)), SAC version 1
    and ``skip_done_states=True`` take SACLoss's own path. The decision reads the estimator's
    current settings, so this one method is kept out of an enclosing ``torch.compile`` (the
    TD(0) weight changes during training and would recompile it); what it calls still compiles.

    Takes SACLoss's arguments. Example:
        >>> import torch
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl.data import Bounded
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> spec = Bounded(-1.0, 1.0, shape=(1,))
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(torch.nn.Sequential(MLP(3, 2, num_cells=[8]),
        ...                      NormalParamExtractor()), ["observation"], ["loc", "scale"]),
        ...     in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal)
        >>> critic = ValueOperator(MLP(4, 1, num_cells=[8]), in_keys=["observation", "action"])
        >>> loss = LazyTD0SACLoss(actor, critic, action_spec=spec)
        >>> isinstance(loss, SACLoss)
        True
    """

    @torch.compiler.disable(recursive=False)  # the estimator's settings change in training
    def _compute_target_v2(self, tensordict) -> Tensor:
        if self.skip_done_states or getattr(self.value_estimator, "reads_next_value", True):
            return super()._compute_target_v2(tensordict)
        action = tensordict.get(self.tensor_keys.action)
        torch.empty_like(action).normal_()  # the noise of SACLoss's a' ~ π(s'), unused
        with torch.no_grad():
            return self.value_estimator.value_estimate(tensordict.clone(False)).squeeze(-1)
