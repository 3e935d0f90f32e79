"""Cheaper per-step plumbing for training loops: one-kernel Polyak updates and fused Adam."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torchrl.objectives import SoftUpdate

__all__ = ["ForeachSoftUpdate", "make_adam"]


class ForeachSoftUpdate(SoftUpdate):
    r"""TorchRL's ``SoftUpdate`` with the Polyak step done by one ``torch._foreach_lerp_``.

    .. math:: \bar\theta \leftarrow \bar\theta + \tau\,(\theta - \bar\theta)

    Same targets, same sources, same ``lerp_`` arithmetic as ``SoftUpdate`` (so the result is
    bit-identical), but the per-network ``TensorDict.data`` views and per-tensor calls that
    ``SoftUpdate.step`` makes on every update are replaced by one multi-tensor kernel over
    lists gathered from the same TensorDicts. The tensor lists are gathered afresh on every
    step, so a ``loss.to(...)`` or ``load_state_dict`` in between is followed. Like ``SoftUpdate``, it
    averages parameters only (buffers such as a fixed normalisation are not averaged).

    Args:
        loss_module: a TorchRL ``LossModule`` with target parameters.
        tau: Polyak rate τ (``eps = 1 - τ`` is not accepted here: name what you mean).

    Example:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_gamma import FlowGammaModel, GammaModelLoss
        >>> model = FlowGammaModel(2, 1, num_layers=1, hidden_sizes=(8,))
        >>> actor = TensorDictModule(torch.nn.Linear(2, 1), ["observation"], ["action"])
        >>> loss = GammaModelLoss(model, actor_network=actor, model_gamma=0.5)
        >>> updater = ForeachSoftUpdate(loss, tau=0.5)
        >>> with torch.no_grad():
        ...     for p in loss.parameters():     # the γ-model's parameters move by +1 ...
        ...         _ = p.add_(1.0)
        >>> before = [p.clone() for p in loss.target_gamma_model_params.values(True, True)]
        >>> updater.step()                      # ... and the target copy by τ = 0.5 of that
        >>> after = loss.target_gamma_model_params.values(True, True)
        >>> sorted({round(float((a - b).abs().max()), 4) for a, b in zip(after, before)})
        [0.0, 0.5]
    """

    def __init__(self, loss_module, *, tau: float) -> None:
        if not 0 < tau <= 1:
            raise ValueError(f"tau must be in (0, 1], got {tau!r}")
        super().__init__(loss_module, tau=tau)
        self.tau = float(tau)

    def _leaves(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        # gathered on every step (tens of microseconds): always the loss's current tensors
        sources, targets = [], []
        for key, source in self._sources.items():
            target = self._targets.get(f"target_{key}")
            if target.requires_grad:
                raise RuntimeError("the target parameter is part of a graph.")
            if isinstance(source, torch.Tensor):
                sources.append(source.data)
                targets.append(target.data)
                continue
            for k, s in source.items(True, True):
                sources.append(s.data)
                targets.append(target.get(k).data)
        return sources, targets

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError(
                f"{type(self).__name__} must be initialized (`init_()`) before step()"
            )
        for name in self._target_names:  # as SoftUpdate: touch the loss's target properties
            getattr(self.loss_module, name)
        sources, targets = self._leaves()
        torch._foreach_lerp_(targets, sources, self.tau)


def make_adam(params: Iterable[torch.Tensor], **kwargs) -> torch.optim.Adam:
    """``torch.optim.Adam`` with the fused kernel (one kernel per step for all parameters).

    Same algorithm and hyper-parameters as the default (for-loop) Adam, one kernel instead of
    a loop over parameters (the recipe's SAC step: 1.2 → 0.25 ms in a one-off CPU timing with
    zero gradients). Results agree to float rounding.

    Example:
        >>> opt = make_adam(torch.nn.Linear(3, 1).parameters(), lr=1e-3)
        >>> opt.defaults["fused"], opt.defaults["lr"]
        (True, 0.001)
    """
    return torch.optim.Adam(params, fused=True, **kwargs)
