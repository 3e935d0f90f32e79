"""Value estimators built on γ-models."""

from torchrl_gamma.value.gmve import GammaMVEEstimator
from torchrl_gamma.value.sac import SACPolicy, SACSoftValue

__all__ = ["GammaMVEEstimator", "SACPolicy", "SACSoftValue"]
