"""Pure tensor math of γ-models: rollout weights, targets, estimators (no modules, no state)."""

from torchrl_gamma.functional.distances import (
    earth_movers_distance,
    energy_distance,
    sliced_wasserstein,
)
from torchrl_gamma.functional.flow_matching import (
    INTEGRATORS,
    gaussian_marginal_velocity,
    integrate,
    linear_path,
)
from torchrl_gamma.functional.gmve import CONVENTIONS, gamma_mve_value
from torchrl_gamma.functional.horizon_weights import (
    COMBINERS,
    HORIZON_WEIGHTINGS,
    combine_fixed,
    combine_inverse_variance,
    combine_last,
    combine_mean,
    combine_shrinkage,
    horizon_combiner,
    inverse_variance_weights,
    resolve_combiner,
    shrinkage_weight,
)
from torchrl_gamma.functional.rollout_weights import (
    composition_weights,
    horizon_for_tail,
    negative_binomial_pmf,
    rollout_weights,
    terminal_weight,
)
from torchrl_gamma.functional.targets import (
    bootstrap_weight,
    bootstrapped_log_prob,
    gaussian_log_prob,
    sample_bootstrapped,
)
from torchrl_gamma.functional.td0_schedule import td0_weight_schedule

__all__ = [
    "earth_movers_distance",
    "energy_distance",
    "sliced_wasserstein",
    "CONVENTIONS",
    "INTEGRATORS",
    "gaussian_marginal_velocity",
    "integrate",
    "linear_path",
    "gamma_mve_value",
    "COMBINERS",
    "HORIZON_WEIGHTINGS",
    "combine_fixed",
    "combine_inverse_variance",
    "combine_last",
    "combine_mean",
    "combine_shrinkage",
    "horizon_combiner",
    "inverse_variance_weights",
    "resolve_combiner",
    "shrinkage_weight",
    "bootstrap_weight",
    "bootstrapped_log_prob",
    "gaussian_log_prob",
    "negative_binomial_pmf",
    "rollout_weights",
    "composition_weights",
    "horizon_for_tail",
    "sample_bootstrapped",
    "td0_weight_schedule",
    "terminal_weight",
]
