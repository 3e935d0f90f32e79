"""Value estimators built on γ-models."""

from torchrl_gamma.value.gamma_value import GammaModelValue
from torchrl_gamma.value.gmve import GammaMVEEstimator
from torchrl_gamma.value.sac import SACPolicy, SACSoftValue

__all__ = ["GammaModelValue", "GammaMVEEstimator", "SACPolicy", "SACSoftValue"]
