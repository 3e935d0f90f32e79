"""Value estimators built on γ-models."""

from torchrl_gamma.value.expansion import expansion_candidates
from torchrl_gamma.value.gamma_value import GammaModelValue
from torchrl_gamma.value.gmve import GammaMVEEstimator, GammaMVEExpansion, GammaMVETarget
from torchrl_gamma.value.gpi import GPIPolicy
from torchrl_gamma.value.sac import SACPolicy, SACSoftValue, sac_alpha

__all__ = [
    "GammaModelValue",
    "GPIPolicy",
    "GammaMVEEstimator",
    "GammaMVEExpansion",
    "GammaMVETarget",
    "expansion_candidates",
    "SACPolicy",
    "SACSoftValue",
    "sac_alpha",
]
