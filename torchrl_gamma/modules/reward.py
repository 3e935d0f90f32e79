"""Reward modules for γ-MVE: analytic rewards where the task's is known, a learned one otherwise."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP
from torchrl.objectives import LossModule

from torchrl_gamma._checks import check_positive_int

__all__ = ["AnalyticReward", "PendulumReward", "RewardModel", "RewardModelLoss"]


class AnalyticReward(TensorDictModuleBase):
    """A known reward function ``r(observation, action)`` as a TensorDict module.

    The function takes the tensors named by ``in_keys`` (any batch dims) and returns
    ``[*B]`` or ``[*B, 1]``; the module writes ``[*B, 1]`` under ``out_key`` (TorchRL's reward
    shape). No parameters: nothing to train, nothing to leak into an optimiser.

    Example:
        >>> r = AnalyticReward(lambda obs, act: -obs.pow(2).sum(-1))
        >>> td = r(TensorDict(observation=torch.ones(4, 3), action=torch.zeros(4, 1),
        ...                   batch_size=[4]))
        >>> td["reward"][:, 0].tolist()
        [-3.0, -3.0, -3.0, -3.0]
    """

    def __init__(
        self,
        fn: Callable[..., torch.Tensor],
        in_keys: Sequence[NestedKey] = ("observation", "action"),
        out_key: NestedKey = "reward",
    ) -> None:
        super().__init__()
        if not callable(fn):
            raise ValueError(f"fn must be callable, got {fn!r}")
        self.fn = fn
        self.in_keys = list(in_keys)
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        args = [tensordict.get(key) for key in self.in_keys]
        reward = self.fn(*args)
        batch = args[0].shape[:-1]
        if reward.shape == batch:
            reward = reward.unsqueeze(-1)
        if reward.shape != (*batch, 1):
            raise ValueError(
                f"reward function returned shape {list(reward.shape)}, expected {list(batch)} "
                f"or {[*batch, 1]}"
            )
        tensordict.set(self.out_keys[0], reward)
        return tensordict


class PendulumReward(AnalyticReward):
    r"""Gymnasium ``Pendulum-v1`` reward from the observation ``[cos θ, sin θ, θ̇]`` and torque u.

    .. math:: r(s, u) = -\big(\theta^2 + 0.1\,\dot\theta^2 + 0.001\,\mathrm{clip}(u, -2, 2)^2\big),
              \quad \theta = \operatorname{atan2}(\sin\theta, \cos\theta)

    Departure convention: the reward of the state the step leaves, as Gymnasium pays it.

    Example:
        >>> r = PendulumReward()
        >>> td = TensorDict(observation=torch.tensor([[1.0, 0.0, 0.0]]),
        ...                 action=torch.tensor([[0.0]]), batch_size=[1])
        >>> float(r(td)["reward"])
        -0.0
    """

    max_torque = 2.0

    def __init__(self, in_keys=("observation", "action"), out_key="reward") -> None:
        super().__init__(self.reward, in_keys, out_key)

    @classmethod
    def reward(cls, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        theta = torch.atan2(observation[..., 1], observation[..., 0])
        u = action[..., 0].clamp(-cls.max_torque, cls.max_torque)
        return -(theta.pow(2) + 0.1 * observation[..., 2].pow(2) + 0.001 * u.pow(2))


class RewardModel(TensorDictModule):
    """A learned reward r̂(s, a): an MLP on ``[observation, action]`` writing ``[*B, 1]``.

    Train it with :class:`RewardModelLoss` on the replay buffer's rewards, for tasks whose
    reward function is not known in closed form.

    Example:
        >>> model = RewardModel(3, 1, hidden_sizes=(16,))
        >>> td = model(TensorDict(observation=torch.zeros(2, 3), action=torch.zeros(2, 1),
        ...                       batch_size=[2]))
        >>> td["reward"].shape
        torch.Size([2, 1])
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        hidden_sizes: Sequence[int] = (256, 256),
        in_keys: Sequence[NestedKey] = ("observation", "action"),
        out_key: NestedKey = "reward",
    ) -> None:
        obs = check_positive_int(observation_dim, "observation_dim")
        act = check_positive_int(action_dim, "action_dim")
        net = MLP(
            in_features=obs + act,
            out_features=1,
            num_cells=[check_positive_int(h, "hidden_sizes entry") for h in hidden_sizes],
            activation_class=nn.ReLU,
        )
        super().__init__(_Concat(net), in_keys=list(in_keys), out_keys=[out_key])


class _Concat(nn.Module):
    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, *inputs):
        return self.net(torch.cat(inputs, dim=-1))


class RewardModelLoss(LossModule):
    r"""Regression loss of a learned reward model on observed rewards.

    .. math:: \mathcal L = \tfrac12\,\mathbb E\big[(\hat r(s_t, a_t) - r_t)^2\big]

    The model reads what its own ``in_keys`` name (rename them on the reward network); the
    one key of this loss (``set_keys``) is the target ``reward`` (``("next", "reward")``, where
    TorchRL stores r_t). Returns ``loss_reward`` and the detached diagnostic ``reward_rmse``.

    Example:
        >>> model = RewardModel(3, 1, hidden_sizes=(16,))
        >>> loss = RewardModelLoss(model)
        >>> td = TensorDict({"observation": torch.randn(8, 3), "action": torch.randn(8, 1),
        ...                  ("next", "reward"): torch.randn(8, 1)}, [8])
        >>> sorted(loss(td).keys())
        ['loss_reward', 'reward_rmse']
    """

    @dataclass
    class _AcceptedKeys:
        """Input keys (the model's inputs are its own ``in_keys``).

        Attributes:
            reward: observed reward r_t. Defaults to ``("next", "reward")``.
        """

        reward: NestedKey = ("next", "reward")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    reward_network: TensorDictModule

    def __init__(self, reward_network: TensorDictModule) -> None:
        super().__init__()
        self.reward_network = reward_network  # a plain submodule: no functional or target copy

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        target = tensordict.get(keys.reward, None)
        if target is None:
            raise KeyError(
                f"RewardModelLoss could not find the reward key {keys.reward!r}; set it with "
                "loss.set_keys(reward=...)"
            )
        in_keys = list(self.reward_network.in_keys)
        missing = [k for k in in_keys if tensordict.get(k, None) is None]
        if missing:
            raise KeyError(
                f"RewardModelLoss's reward network reads {in_keys}, but the input has no "
                f"{missing} (its keys: {sorted(map(str, tensordict.keys(True, True)))}); rename "
                "the network's in_keys to the keys the data has"
            )
        inputs = tensordict.select(*in_keys).copy()
        pred = self.reward_network(inputs).get(self.reward_network.out_keys[0])
        error = pred - target.reshape(pred.shape)
        return TensorDict(
            {
                "loss_reward": 0.5 * error.pow(2).mean(),
                "reward_rmse": error.detach().pow(2).mean().sqrt(),
            },
            batch_size=[],
        )
