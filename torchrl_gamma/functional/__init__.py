"""Pure tensor math of γ-models: rollout weights, targets, estimators (no modules, no state)."""

from torchrl_gamma.functional.rollout_weights import (
    negative_binomial_pmf,
    rollout_weights,
    terminal_weight,
)

__all__ = ["negative_binomial_pmf", "rollout_weights", "terminal_weight"]
