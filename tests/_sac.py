"""A small TorchRL SAC set-up shared by the estimator tests (no environment needed)."""

import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss

from torchrl_gamma import FlowGammaModel, GammaMVEEstimator

OBS, ACT = 3, 1


def make_sac_loss(version=2, seed=0):
    torch.manual_seed(seed)
    actor_net = torch.nn.Sequential(
        MLP(in_features=OBS, out_features=2 * ACT, num_cells=[16]), NormalParamExtractor()
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        spec=Bounded(-1.0, 1.0, (ACT,)),
    )
    qvalue = ValueOperator(
        MLP(in_features=OBS + ACT, out_features=1, num_cells=[16]),
        in_keys=["observation", "action"],
    )
    kwargs = {}
    if version == 1:
        kwargs["value_network"] = ValueOperator(
            MLP(in_features=OBS, out_features=1, num_cells=[16]), in_keys=["observation"]
        )
    return SACLoss(
        actor, qvalue, num_qvalue_nets=2, action_spec=Bounded(-1.0, 1.0, (ACT,)), **kwargs
    )


def reward_module():
    def reward(observation, action):
        return -(
            observation.pow(2).sum(-1, keepdim=True) + 0.1 * action.pow(2).sum(-1, keepdim=True)
        )

    return TensorDictModule(reward, ["observation", "action"], ["reward"])


def transitions(n=32, seed=1, terminated=None):
    g = torch.Generator().manual_seed(seed)
    term = torch.zeros(n, 1, dtype=torch.bool) if terminated is None else terminated
    return TensorDict(
        {
            "observation": torch.randn(n, OBS, generator=g),
            "action": torch.rand(n, ACT, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(n, OBS, generator=g),
                "reward": torch.randn(n, 1, generator=g),
                "done": term.clone(),
                "terminated": term.clone(),
            },
        },
        [n],
    )


def small_flow(seed=0):
    torch.manual_seed(seed)
    return FlowGammaModel(OBS, ACT, num_layers=2, num_bins=4, hidden_sizes=(16,))


def sac_estimator(weighting, horizon=2, m=4, model=None):
    """A SAC v2 loss and a γ-MVE estimator on it (``small_flow()`` unless ``model``)."""
    loss = make_sac_loss(2)
    est = GammaMVEEstimator.from_sac_loss(
        loss,
        gamma_model=model if model is not None else small_flow(),
        reward_network=reward_module(),
        model_gamma=0.8,
        horizon=horizon,
        num_samples=m,
        horizon_weighting=weighting,
    )
    return loss, est
