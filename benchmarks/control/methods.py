"""The control benchmark's methods: each a recipe configuration plus hydra overrides, so that
methods differ only in their value targets (results: ``docs/results/control.md``).

The four core methods are what the results page compares; the ablations that led to today's
defaults are in :mod:`benchmarks.control.ablations`, defined against :data:`PAPER`.
"""

from __future__ import annotations

# The paper's γ-MVE setting: the H-step value, one γ-model sample per target. The recipe's
# default (``gmve``) weights the horizons by STEVE's inverse variances over M = 4 rollouts
# instead (docs/results/control.md: the two tie with SAC; docs/ablations.md: how it was chosen).
PAPER = ["gmve.horizon_weighting=last", "gmve.num_samples=1"]


def paper(*overrides: str) -> list[str]:
    """``overrides`` on top of :data:`PAPER`; a key set in both is the method's, and appears
    once in the overrides a run records.

    Example:
        >>> paper("gmve.num_samples=8")
        ['gmve.horizon_weighting=last', 'gmve.num_samples=8']
    """
    keys = {o.split("=", 1)[0] for o in overrides}
    return [*(o for o in PAPER if o.split("=", 1)[0] not in keys), *overrides]


# the flow-matching γ-model (128 x 128 field) sampled with 2 midpoint steps
FM2 = ["gamma_model=flow_matching", "gamma_model.num_steps=2"]

# method -> (recipe config, overrides)
METHODS = {
    "sac": ("sac", []),  # recipes/sac.py: TD(0) targets
    # classic MVE: a one-step Gaussian model at γ = 0, H = 1, M = 1
    "mve": ("sac_gmve", ["+preset=mve"]),
    # the recipe's defaults: model γ 0.8, γ̃ 0.99, H = 1, STEVE's weights over M = 4 rollouts
    "gmve": ("sac_gmve", []),
    "gmve_paper": ("sac_gmve", PAPER),  # the paper's setting: H-step value, M = 1
    # the model-free control for γ-MVE: SAC with n-step targets; n = 5 chosen over n = 3 on
    # Pendulum and Acrobot (protocols/nstep_select.yaml, docs/results/control.md)
    "nstep": ("sac", ["optim.nstep=5"]),
    # γ-MVE at a lower cost: the flow-matching γ-model (128 x 128 field) sampled with 2 midpoint
    # steps, and the paper's value (H-step, one sample per target): the profile of
    # docs/results/speed.md puts the cost of the default in its M = 4 rollouts' actor and
    # critic evaluations and in the spline flow's step
    "gmve_fm2": ("sac_gmve", [*FM2, *PAPER]),
    # γ-MVE on n-step windows: the recipe's default target at the end of a 3-step window (n = 3
    # chosen over n = 5 on Pendulum and Acrobot, protocols/gmve_nstep_select.yaml); n-step
    # targets through the TD(0) warm-up, the γ-model trained on the one-step pairs
    "gmve_nstep": ("sac_gmve", ["optim.nstep=3"]),
}

# Wall time compares only runs of one sweep (the machine, what ran beside): each method's
# ``wall_s`` is set against that of the SAC runs of its own sweep. The first evidence sweep ran
# sac, mve and gmve together; nstep ran beside ``sac_wall`` and gmve_fm2 beside ``sac_wall2``
# (SAC again, a seed per env, each time).
WALL_BASELINE = {
    "nstep": "sac_wall",
    "sac_wall": "sac_wall",
    "gmve_fm2": "sac_wall2",
    "sac_wall2": "sac_wall2",
    "gmve_default_oracle": "sac_wall3",
    "gmve_paper_oracle": "sac_wall3",
    "sac_wall3": "sac_wall3",
    "gmve_paper_oracle_now": "sac_wall4",
    "sac_wall4": "sac_wall4",
    "gmve_nstep": "sac_wall5",
    "sac_wall5": "sac_wall5",
    "gmve_paper_oracle_nstep": "sac_wall6",
    "gmve_paper_oracle_nstep5": "sac_wall6",
    "gmve_paper_oracle_nstep5_m4": "sac_wall6",
    "gmve_fm2_nstep": "sac_wall6",
    "gmve_fm2_nstep5": "sac_wall6",
    "gmve_fm2_nstep5_m4": "sac_wall6",
    "sac_wall6": "sac_wall6",
}


def wall_baseline(method: str) -> str:
    """The SAC label whose runs ``method``'s wall time is compared with (default ``sac``)."""
    return WALL_BASELINE.get(method, "sac")
