"""Systems with known γ-models: ground truth for tests and for validating γ-models."""

from torchrl_gamma.validation.dynamics import DYNAMICS, BatchedDynamics
from torchrl_gamma.validation.finite_mdp import ExactGammaModel, FiniteMDP
from torchrl_gamma.validation.linear_gaussian import LinearGaussianSystem
from torchrl_gamma.validation.monte_carlo import (
    LinearGaussianEnv,
    monte_carlo_occupancy,
    monte_carlo_value,
    set_state,
    simulate,
)
from torchrl_gamma.validation.simulator_gamma import SimulatorGammaModel

__all__ = [
    "DYNAMICS",
    "BatchedDynamics",
    "SimulatorGammaModel",
    "ExactGammaModel",
    "FiniteMDP",
    "LinearGaussianEnv",
    "LinearGaussianSystem",
    "monte_carlo_occupancy",
    "monte_carlo_value",
    "set_state",
    "simulate",
]
