"""Systems with known γ-models: ground truth for tests and for validating γ-models."""

from torchrl_gamma.validation.finite_mdp import ExactGammaModel, FiniteMDP
from torchrl_gamma.validation.linear_gaussian import LinearGaussianSystem

__all__ = ["ExactGammaModel", "FiniteMDP", "LinearGaussianSystem"]
