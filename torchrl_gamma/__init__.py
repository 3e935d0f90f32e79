"""torchrl-gamma: γ-models and γ-model value expansion for TorchRL.

Janner, Mordatch & Levine, "Generative Temporal Difference Learning for Infinite-Horizon
Prediction", NeurIPS 2020.
"""

from torchrl_gamma import functional
from torchrl_gamma.functional import negative_binomial_pmf, rollout_weights, terminal_weight
from torchrl_gamma.modules import (
    AnalyticReward,
    ClampedGammaModel,
    ComposedGammaModel,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelModule,
    GANGammaModel,
    GaussianGammaModel,
    NormalizedGammaModel,
    PendulumReward,
    RewardModel,
    RewardModelLoss,
    StateParameterization,
    gamma_rollout,
)
from torchrl_gamma.objectives import (
    DiscountSchedule,
    GammaModelLoss,
    GammaModelTrainer,
    LazyTD0SACLoss,
)
from torchrl_gamma.value import (
    GammaModelValue,
    GammaMVEEstimator,
    GPIPolicy,
    SACPolicy,
    SACSoftValue,
)

__version__ = "0.1.0.dev0"

__all__ = [
    "ClampedGammaModel",
    "ComposedGammaModel",
    "AnalyticReward",
    "PendulumReward",
    "RewardModel",
    "RewardModelLoss",
    "GammaModelValue",
    "GPIPolicy",
    "GammaMVEEstimator",
    "SACPolicy",
    "SACSoftValue",
    "DiscountSchedule",
    "GammaModelLoss",
    "GammaModelTrainer",
    "LazyTD0SACLoss",
    "FlowGammaModel",
    "FlowMatchingGammaModel",
    "GANGammaModel",
    "GaussianGammaModel",
    "GammaModelModule",
    "NormalizedGammaModel",
    "StateParameterization",
    "gamma_rollout",
    "functional",
    "negative_binomial_pmf",
    "rollout_weights",
    "terminal_weight",
]
