"""TensorDict modules: γ-model generators and rollouts."""

from torchrl_gamma.modules.actor_dist import reused_distribution
from torchrl_gamma.modules.base import GammaModelModule
from torchrl_gamma.modules.clamp import ClampedGammaModel
from torchrl_gamma.modules.composed import ComposedGammaModel
from torchrl_gamma.modules.flow import FlowGammaModel, MaskFreeRQSplineCoupling
from torchrl_gamma.modules.flow_matching import FlowMatchingGammaModel
from torchrl_gamma.modules.gan import GANGammaModel
from torchrl_gamma.modules.gaussian import GaussianGammaModel
from torchrl_gamma.modules.parameterization import NormalizedGammaModel, StateParameterization
from torchrl_gamma.modules.reward import (
    AnalyticReward,
    PendulumReward,
    RewardModel,
    RewardModelLoss,
)
from torchrl_gamma.modules.rollout import gamma_rollout

__all__ = [
    "ClampedGammaModel",
    "ComposedGammaModel",
    "AnalyticReward",
    "PendulumReward",
    "RewardModel",
    "RewardModelLoss",
    "FlowGammaModel",
    "FlowMatchingGammaModel",
    "GANGammaModel",
    "GaussianGammaModel",
    "GammaModelModule",
    "MaskFreeRQSplineCoupling",
    "NormalizedGammaModel",
    "StateParameterization",
    "gamma_rollout",
    "reused_distribution",
]
