"""Value estimators built on γ-models."""

from torchrl_gamma.value.gamma_value import GammaModelValue
from torchrl_gamma.value.gmve import GammaMVEEstimator
from torchrl_gamma.value.sac import SACPolicy, SACSoftValue, sac_alpha

__all__ = ["GammaModelValue", "GammaMVEEstimator", "SACPolicy", "SACSoftValue", "sac_alpha"]
