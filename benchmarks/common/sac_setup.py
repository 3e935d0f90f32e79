"""SAC networks, loss and a synthetic transition batch for benchmarks (no environment)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate


def make_sac(obs_dim: int, act_dim: int, hidden=(256, 256)):
    """TorchRL SACLoss (v2, 2 critics) with MLPs like TorchRL's SAC recipe, plus optimiser."""
    actor_net = torch.nn.Sequential(
        MLP(
            in_features=obs_dim,
            out_features=2 * act_dim,
            num_cells=list(hidden),
            activation_class=torch.nn.ReLU,
        ),
        NormalParamExtractor(),
    )
    spec = Bounded(-1.0, 1.0, (act_dim,))
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        spec=spec,
    )
    qvalue = ValueOperator(
        MLP(
            in_features=obs_dim + act_dim,
            out_features=1,
            num_cells=list(hidden),
            activation_class=torch.nn.ReLU,
        ),
        in_keys=["observation", "action"],
    )
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, action_spec=spec)
    return loss, torch.optim.Adam(loss.parameters(), 3e-4), SoftUpdate(loss, tau=5e-3)


def sac_step_fn(loss, optim, updater, td):
    def step():
        out = loss(td)
        total = out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]
        optim.zero_grad(set_to_none=True)
        total.backward()
        optim.step()
        updater.step()

    return step


def transitions(n: int, obs_dim: int, act_dim: int) -> TensorDict:
    return TensorDict(
        {
            "observation": torch.randn(n, obs_dim),
            "action": torch.rand(n, act_dim) * 2 - 1,
            "next": {
                "observation": torch.randn(n, obs_dim),
                "reward": torch.randn(n, 1),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )


def reward_module():
    def reward(observation, action):
        return -observation.pow(2).sum(-1, keepdim=True) - 0.1 * action.pow(2).sum(-1, keepdim=True)

    return TensorDictModule(reward, ["observation", "action"], ["reward"])
