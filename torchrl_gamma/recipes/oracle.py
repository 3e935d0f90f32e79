"""``gmve.oracle_diagnostic``: the learned γ-MVE target against an exact γ-model's."""

from __future__ import annotations

import torch

from torchrl_gamma.value import GammaMVEEstimator

__all__ = ["oracle_diagnostic"]


@torch.no_grad()
def oracle_diagnostic(
    est: GammaMVEEstimator, oracle: GammaMVEEstimator, batch, *, num_samples: int = 32
) -> dict[str, float]:
    """The learned γ-MVE target against the oracle's (exact γ-model), on the same batch.

    ``y = r + γ̃ (1 - d) V̂(s')`` from the learned γ-model and from
    :class:`~torchrl_gamma.validation.SimulatorGammaModel` (same H, reward and critics), both
    with ``num_samples`` rollouts per target so that their difference is mostly the model's
    error, not sampling noise; ``target_noise_rmse`` is the rmse between two independent
    learned estimates (the noise floor of ``target_rmse``), ``target_noise_rmse_m`` the same
    at the run's own M (the noise SAC's critics actually see). Runs under a forked RNG: the
    run's own random stream, and so its training, is the same with the diagnostic on or off;
    the estimators are only called (``GammaMVEEstimator.target``), never changed.
    """

    def target(e, samples=None, h=est.horizon):  # the γ-MVE target itself, also in a ramp
        out = e.target(batch.clone(False), horizon=h, num_samples=samples, td0_weight=0.0)
        return out.value_target.squeeze(-1)

    with torch.random.fork_rng(devices=[]):
        learned, again = target(est, num_samples), target(est, num_samples)
        exact = target(oracle, num_samples)
        at_m = target(est) - target(est)
        td0 = target(est, h=0)
    err = learned - exact
    return {
        "gmve_diag/target_bias": float(err.mean()),
        "gmve_diag/target_rmse": float(err.pow(2).mean().sqrt()),
        "gmve_diag/target_noise_rmse": float((learned - again).pow(2).mean().sqrt()),
        "gmve_diag/target_noise_rmse_m": float(at_m.pow(2).mean().sqrt()),
        "gmve_diag/target_std_oracle": float(exact.std()),
        "gmve_diag/td0_bias_vs_oracle": float((td0 - exact).mean()),
        "gmve_diag/td0_rmse_vs_oracle": float((td0 - exact).pow(2).mean().sqrt()),
    }
