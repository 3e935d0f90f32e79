"""The control benchmark's ablation methods: each a change to the paper's γ-MVE setting
(:data:`~benchmarks.control.methods.PAPER`) or to the recipe's default, kept so that the
archived tables (``docs/results/archive/``, read on ``docs/ablations.md``) can be rerun.
"""

from __future__ import annotations

from benchmarks.control.methods import FM2, METHODS, PAPER, paper

# method -> (recipe config, overrides)
ABLATIONS = {
    "gmve_g0.5": ("sac_gmve", paper("gmve.model_gamma=0.5")),
    "gmve_g0.95": ("sac_gmve", paper("gmve.model_gamma=0.95")),
    "gmve_h3": ("sac_gmve", paper("gmve.horizon=3")),
    "gmve_fm": ("sac_gmve", paper("gamma_model=flow_matching")),  # TD²-CFM γ-model
    # faster target network for the γ-model: generative TD propagates once per ~1/τ updates
    "gmve_tau0.05": ("sac_gmve", paper("gamma_model.tau=0.05")),
    "gmve_m8": ("sac_gmve", paper("gmve.num_samples=8")),  # 8 γ-model samples per target
    # TD(0) mixed out linearly over 2,000 updates after the warm-up (a ramp, not a step),
    # alone and with 8 γ-model samples per target
    "gmve_ramp": ("sac_gmve", paper("gmve.switch_on_updates=2000")),
    "gmve_m8_ramp": ("sac_gmve", paper("gmve.switch_on_updates=2000", "gmve.num_samples=8")),
    "gmve_oracle_ramp": (
        "sac_gmve",
        paper("gamma_model=simulator", "gmve.switch_on_updates=2000"),
    ),
    # STEVE-style inverse-variance weights over the TD(0) and γ-MVE candidates, per transition
    # (variances over 4 rollouts × 2 target critics), after the warm-up and from the first update
    "gmve_steve": (
        "sac_gmve",
        paper("gmve.horizon_weighting=inverse_variance", "gmve.num_samples=4"),
    ),
    "gmve_steve_now": (
        "sac_gmve",
        paper(
            "gmve.horizon_weighting=inverse_variance", "gmve.num_samples=4", "gmve.warmup_updates=0"
        ),
    ),
    # the control for STEVE: TD(0) with V(s') averaged over the same 4 next actions, no model
    "gmve_td0_m4": ("sac_gmve", ["gmve.horizon_weighting=[1.0,0.0]", "gmve.num_samples=4"]),
    # MVE's mean over horizons (Feinberg et al. 2018): at H = 1, ½ TD(0) + ½ γ-MVE, same a'
    "gmve_mean": ("sac_gmve", paper("gmve.horizon_weighting=mean")),
    # the 4-action averaging that helps Pendulum with (part of) the γ-model that helps Acrobot
    "gmve_mean_m4": ("sac_gmve", paper("gmve.horizon_weighting=mean", "gmve.num_samples=4")),
    "gmve_w75_m4": ("sac_gmve", ["gmve.horizon_weighting=[0.75,0.25]", "gmve.num_samples=4"]),
    # the expansion's correction to TD(0) kept in proportion to how far it stands out of its
    # Monte-Carlo noise, per transition (β = max(0, 1 - (s²/M) / d̄²), 4 rollouts)
    "gmve_shrink": ("sac_gmve", ["gmve.horizon_weighting=shrinkage", "gmve.num_samples=4"]),
    # the paper's squared critic loss (Algorithm 3: ½(Q - y)²) instead of TorchRL's Huber, whose
    # ±1 gradients fit a noisy target's median, not the mean Theorem 2 gives
    "sac_l2": ("sac", ["optim.loss_function=l2"]),
    "gmve_l2": ("sac_gmve", ["optim.loss_function=l2"]),
    # n-step SAC (the model-free control for γ-MVE): the two n the ``nstep`` method chose from
    # (protocols/nstep_select.yaml, docs/results/control.md)
    "nstep3": ("sac", ["optim.nstep=3"]),
    "nstep5": ("sac", ["optim.nstep=5"]),
    # γ-MVE on n-step windows (optim.nstep > 1 with γ-MVE: the critics expand at the window's
    # end, the γ-model trains on the one-step pairs): the n of ``gmve_nstep`` is chosen between
    # these (protocols/gmve_nstep_select.yaml)
    "gmve_nstep3": ("sac_gmve", ["optim.nstep=3"]),
    "gmve_nstep5": ("sac_gmve", ["optim.nstep=5"]),
    # ... the levers on Acrobot, where gmve_nstep trails n-step SAC (protocols/
    # gmve_nstep_levers.yaml): the exact γ-model with the paper's target on the same 3-step
    # windows (the combination's ceiling) and on n-step SAC's 5-step windows (whose warm-up
    # targets are n-step SAC's own), and the 2-step flow-matching γ-model with the paper's
    # one-sample value (gmve_fm2's cost: within 2× n-step SAC's wall time)
    "gmve_paper_oracle_nstep": ("sac_gmve", paper("gamma_model=simulator", "optim.nstep=3")),
    "gmve_paper_oracle_nstep5": ("sac_gmve", paper("gamma_model=simulator", "optim.nstep=5")),
    # ... with 4 exact samples per target instead of 1 (the one-sample target's noise)
    "gmve_paper_oracle_nstep5_m4": (
        "sac_gmve",
        paper("gamma_model=simulator", "optim.nstep=5", "gmve.num_samples=4"),
    ),
    "gmve_fm2_nstep": ("sac_gmve", [*METHODS["gmve_fm2"][1], "optim.nstep=3"]),
    # ... and on n-step SAC's 5-step windows, whose warm-up targets are n-step SAC's own
    "gmve_fm2_nstep5": ("sac_gmve", [*METHODS["gmve_fm2"][1], "optim.nstep=5"]),
    # ... with 4 samples per target (the exact model's 4 samples led n-step SAC on Acrobot)
    "gmve_fm2_nstep5_m4": (
        "sac_gmve",
        paper(*FM2, "gmve.num_samples=4", "optim.nstep=5"),
    ),
    # γ-MVE's ceiling: the exact γ-model (simulation under the live actor) with the recipe's
    # default target and with the paper's (protocols/oracle_ceiling.yaml); the latter is the
    # configuration of ``gmve_oracle`` under the ceiling study's name
    "gmve_default_oracle": ("sac_gmve", ["gamma_model=simulator"]),
    "gmve_paper_oracle": ("sac_gmve", paper("gamma_model=simulator")),
    "sac_wall3": ("sac", []),  # beside the ceiling study
    # ... with γ-MVE targets from the first update: the exact model needs no TD(0) warm-up,
    # and n-step SAC's lead on Acrobot is built while the ceiling's rows still train on TD(0)
    # (protocols/oracle_ceiling_now.yaml)
    "gmve_paper_oracle_now": (
        "sac_gmve",
        paper("gamma_model=simulator", "gmve.warmup_updates=0"),
    ),
    "sac_wall4": ("sac", []),  # beside gmve_paper_oracle_now
    "sac_wall5": ("sac", []),  # beside gmve_nstep
    "sac_wall6": ("sac", []),  # beside gmve_nstep's levers
    # SAC again beside the methods of a later sweep: wall times compare only runs of one sweep
    # (``benchmarks.control.methods.WALL_BASELINE``)
    "sac_wall": ("sac", []),  # beside nstep
    "sac_wall2": ("sac", []),  # beside gmve_fm2
    "gmve_paper_l2": ("sac_gmve", [*PAPER, "optim.loss_function=l2"]),
    "gmve_oracle_l2": ("sac_gmve", paper("gamma_model=simulator", "optim.loss_function=l2")),
    # the paper's setting, plus the learned-vs-oracle target diagnostic on logged steps
    "gmve_diag": ("sac_gmve", paper("gmve.oracle_diagnostic=true")),
    # the oracle γ-model (exact samples by simulation under the live actor)
    "gmve_oracle": ("sac_gmve", paper("gamma_model=simulator")),
    "gmve_oracle_m8": ("sac_gmve", paper("gamma_model=simulator", "gmve.num_samples=8")),
    # ... with γ-MVE targets from the first update (no TD(0) warm-up, no abrupt switch-on)
    "gmve_oracle_m8_now": (
        "sac_gmve",
        paper("gamma_model=simulator", "gmve.num_samples=8", "gmve.warmup_updates=0"),
    ),
}

DIAGNOSTICS = (
    "target_bias",
    "target_rmse",
    "target_noise_rmse",
    "target_noise_rmse_m",
    "td0_bias_vs_oracle",
    "td0_rmse_vs_oracle",
)
# scalars an ablation's runs log, exported per method by
# :func:`benchmarks.control.analysis.logged_scalars`: (CSV logger group, metrics, output
# name, panel title)
LOGGED = {
    "gmve_diag": ("gmve_diag", DIAGNOSTICS, "diagnostic", "learned γ-MVE target − oracle's"),
    # STEVE's mean weight on each horizon's candidate (h0: TD(0), h1: the γ-MVE expansion)
    "gmve_steve": ("gmve", ("weight_h0", "weight_h1"), "steve_weights", "mean horizon weights"),
    # the shrinkage weighting's mean β (weight_h1) and 1 - β (weight_h0)
    "gmve_shrink": ("gmve", ("weight_h0", "weight_h1"), "shrink_weights", "mean horizon weights"),
}
