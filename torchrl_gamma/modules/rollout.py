"""γ-model rollouts: s^n ~ μ(·|s^{n-1}, a^{n-1}), a^n ~ π(s^n) (Janner et al. 2020, Section 4)."""

from __future__ import annotations

from contextlib import nullcontext

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gamma._checks import check_positive_int
from torchrl_gamma.modules.base import GammaModelModule

__all__ = ["gamma_rollout"]


def gamma_rollout(
    gamma_model: GammaModelModule,
    actor: TensorDictModuleBase,
    observation: torch.Tensor,
    action: torch.Tensor,
    horizon: int,
    *,
    num_samples: int = 1,
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    exploration_type: ExplorationType | None = ExplorationType.RANDOM,
) -> TensorDictBase:
    r"""Roll a γ-model out for ``horizon`` steps under a TorchRL actor.

    .. math::

        s^0 = s,\; a^0 = a,\qquad s^n \sim \mu(\cdot \mid s^{n-1}, a^{n-1}),\;
        a^n \sim \pi(\cdot \mid s^n), \qquad n = 1, \dots, H.

    The law μ_n of ``s^n`` is the γ-model's ``n``-step distribution; re-weighted by
    :func:`~torchrl_gamma.functional.rollout_weights` the steps give any longer-horizon γ̃-model
    (Theorem 1). Only ``gamma_model.sample`` is used, so any :class:`GammaModelModule` works.
    ``num_samples`` independent rollouts start from each ``(s, a)``: the first step draws
    ``num_samples`` samples, later steps one per rollout.

    See Janner et al. 2020, Theorem 1 and Algorithm 3.

    Args:
        gamma_model: the γ-model μ.
        actor: a TorchRL actor reading ``observation_key`` and writing ``action_key`` (and
            anything else, e.g. ``action_log_prob``, which is kept).
        observation: ``[*B, obs_dim]`` start states s.
        action: ``[*B, act_dim]`` start actions a.
        horizon: number of γ-model steps H >= 1.
        num_samples: rollouts per start M >= 1.
        observation_key, action_key: keys the actor reads and writes.
        exploration_type: exploration mode for the actor (RANDOM: sample a^n ~ π); ``None``
            keeps the caller's.

    Returns:
        TensorDict of batch size ``[M, *B, H]`` (the step dim is last, as in TorchRL
        trajectories) with ``observation_key`` = s^1..s^H, ``action_key`` = a^1..a^H, every
        other entry the actor wrote, and ``"step"`` = n (int64, ``[M, *B, H]``).

    Example:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_gamma import FlowGammaModel
        >>> model = FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(16,))
        >>> actor = TensorDictModule(torch.nn.Linear(3, 1), ["observation"], ["action"])
        >>> td = gamma_rollout(model, actor, torch.zeros(5, 3), torch.zeros(5, 1), horizon=4,
        ...                    num_samples=2)
        >>> td.batch_size, td["observation"].shape, td["step"][0, 0].tolist()
        (torch.Size([2, 5, 4]), torch.Size([2, 5, 4, 3]), [1, 2, 3, 4])
    """
    horizon = check_positive_int(horizon, "horizon")
    num_samples = check_positive_int(num_samples, "num_samples")
    if not isinstance(gamma_model, GammaModelModule):
        raise ValueError(
            f"gamma_model must be a GammaModelModule, got {type(gamma_model).__name__}"
        )
    ctx = set_exploration_type(exploration_type) if exploration_type is not None else nullcontext()
    steps = []
    with ctx:
        s = gamma_model.sample(observation, action, num_samples=num_samples)  # [M, *B, D]
        for n in range(1, horizon + 1):
            td = actor(TensorDict({observation_key: s}, batch_size=s.shape[:-1], device=s.device))
            if action_key not in td.keys(include_nested=True):
                raise ValueError(
                    f"actor did not write the action key {action_key!r}; it wrote "
                    f"{sorted(map(str, td.keys(True, True)))}. Pass action_key=..."
                )
            td.set("step", torch.full(td.batch_size, n, dtype=torch.int64, device=s.device))
            steps.append(td)
            if n < horizon:
                s = gamma_model.sample(s, td.get(action_key))
    return torch.stack(steps, dim=len(steps[0].batch_size))
