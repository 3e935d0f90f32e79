"""The prediction benchmark's γ-model families (:data:`MODELS`) and their training by
generative TD on a fixed policy's replay buffer."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from benchmarks.prediction.convergence import Plateau, train_to_convergence
from torchrl_gamma import (
    ClampedGammaModel,
    DiscountSchedule,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelLoss,
    GammaModelModule,
    GammaModelTrainer,
    GANGammaModel,
)
from torchrl_gamma.envs import ENVIRONMENTS


@dataclass(frozen=True)
class ModelSpec:
    """How to build and train one γ-model family for the benchmark."""

    build: Callable[[int, int, tuple], GammaModelModule]  # (obs_dim, act_dim, hidden) -> model
    objective: str
    hidden_sizes: tuple = (128, 128)
    lr: float = 1e-3
    betas: tuple = (0.9, 0.999)
    batch_size: int = 256
    num_samples: int | None = None  # generator samples per pair (GAN objectives)


def _flow(o, a, hidden):
    return FlowGammaModel(o, a, num_layers=4, num_bins=16, hidden_sizes=hidden, delta=True)


# the flow-matching knobs the benchmark exposes (--fm-steps, --fm-method, --fm-frequencies)
FM_DEFAULTS = dict(num_steps=8, method="midpoint", num_frequencies=4)


def _flow_matching(o, a, hidden, **options):
    return FlowMatchingGammaModel(o, a, hidden_sizes=hidden, delta=True, **options)


def _gan(o, a, hidden):
    return GANGammaModel(o, a, noise_dim=16, hidden_sizes=hidden, delta=True)


MODELS: dict[str, ModelSpec] = {
    "flow_density": ModelSpec(_flow, "density"),
    "flow_mle": ModelSpec(_flow, "mle"),
    # flow matching (Temporal Difference Flows), the recipe's gamma_model=flow_matching
    "fm_td2": ModelSpec(_flow_matching, "td2_cfm", hidden_sizes=(256, 256), lr=3e-4),
    "fm_td_cfm": ModelSpec(_flow_matching, "td_cfm", hidden_sizes=(256, 256), lr=3e-4),
    # td_cfm with the bootstrap sample's own noise as the path's start (coupled)
    "fm_td_cfm_c": ModelSpec(_flow_matching, "td_cfm_c", hidden_sizes=(256, 256), lr=3e-4),
    "gan": ModelSpec(
        _gan,
        "gan",
        hidden_sizes=(256, 256),
        lr=1e-4,
        betas=(0.5, 0.9),
        batch_size=128,
        num_samples=16,
    ),
}


# Named variants: a family of :data:`MODELS` with options of its own, under the label the
# committed runs use (``<family>@<options>``: ``w256x3`` a 256 × 3 field; ``m2`` 2 midpoint
# integration steps, ``e4`` 4 Euler steps, none: 8 midpoint steps; ``f0`` no time features;
# ``c1250`` a 1,250-update discount curriculum; ``s20k`` a 20,000-update cap; ``v`` the
# value monitor). A label in ``--models`` or a protocol's ``models`` is a family or a variant.
W256X3 = dict(model="fm_td2", fm_hidden="256,256,256")
VARIANTS: dict[str, dict] = {
    "fm_td2@w256x3": W256X3,
    "fm_td2@w512x3": dict(model="fm_td2", fm_hidden="512,512,512"),
    "fm_td2@w256x3m1": dict(W256X3, fm_steps=1),
    # the results page's flow-matching model (docs/results/prediction.md): the lowest value
    # error of the models that cost less than the spline flow
    "fm_td2@w256x3m2": dict(W256X3, fm_steps=2),
    "fm_td2@w256x3m4": dict(W256X3, fm_steps=4),
    "fm_td2@w256x3e4": dict(W256X3, fm_steps=4, fm_method="euler"),
    "fm_td2@w256x3m2f0": dict(W256X3, fm_steps=2, fm_frequencies=0),
    "fm_td2@w256x3m2f16": dict(W256X3, fm_steps=2, fm_frequencies=16),
    "fm_td2@w256x3m2v": dict(W256X3, fm_steps=2, monitor="value_rel"),
    "fm_td2@w256x3c1250": dict(W256X3, curriculum_steps=1250),
    # twice the cap with the 10,000-update run's discount schedule
    "fm_td2@w256x3m2s20k": dict(W256X3, fm_steps=2, steps=20000, curriculum_steps=2500),
    "fm_td_cfm_c@w256x3m2": dict(W256X3, model="fm_td_cfm_c", fm_steps=2),
    "flow_mle@c1250": dict(model="flow_mle", curriculum_steps=1250),
    # the benchmark's rule (docs/results/learning_curves.md): stopped on a plateau of the
    # validation goal rewards' value error, scored with the samples on the data's support
    "fm_td2@w256x3m2g": dict(W256X3, fm_steps=2, monitor="goal_rel", support=True),
    "flow_mle@g": dict(model="flow_mle", monitor="goal_rel", support=True),
    # the same rule with the composed horizon in view: trained at a shorter discount, stopped
    # on the validation goal rewards' error of its composition to 0.99 (Theorem 1)
    "fm_td2@w256x3m2c": dict(
        W256X3, fm_steps=2, monitor="goal_rel", support=True, monitor_gamma=0.99
    ),  # fmt: skip
    "flow_mle@c": dict(model="flow_mle", monitor="goal_rel", support=True, monitor_gamma=0.99),
    # the benchmark's rule with the samples on the env's valid states (support="state":
    # Reacher's target kept, its fingertip from the joint angles; the same as "g" elsewhere)
    "fm_td2@w256x3m2gs": dict(W256X3, fm_steps=2, monitor="goal_rel", support="state"),
    "flow_mle@gs": dict(model="flow_mle", monitor="goal_rel", support="state"),
}
# what a variant may set: the training options of the command line
VARIANT_OPTIONS = (
    "model", "steps", "tau", "tau_end", "curriculum_steps", "monitor", "fm_hidden", "fm_steps",
    "fm_method", "fm_frequencies", "support", "monitor_gamma",
)  # fmt: skip


def family(label: str) -> str:
    """The :data:`MODELS` family of a model label (a family or a :data:`VARIANTS` name)."""
    return VARIANTS[label]["model"] if label in VARIANTS else label


# ------------------------------------------------------------------------------ training
def is_flow_matching(spec: ModelSpec) -> bool:
    return spec.build is _flow_matching


def train_gamma_model(
    spec: ModelSpec,
    obs_dim,
    act_dim,
    data,
    actor,
    gamma,
    steps,
    hidden,
    seed,
    tau,
    *,
    fm_options: dict | None = None,
    curriculum_steps: int | None = None,
    tau_end: float | None = None,
    evaluate: Callable | None = None,
    eval_every: int = 500,
    rule: Plateau | None = None,
    monitor: str = "emd",
):
    """Generative TD on ``data``: at most ``steps`` updates, target network moved by Polyak
    averaging at rate ``tau`` (geometric to ``tau_end`` over ``steps`` when given), γ held at
    min(0.5, γ) for ``curriculum_steps`` updates then ramped linearly to γ over as many
    (default ``steps // 4`` each: γ reached at half the budget).

    With ``evaluate`` (model -> validation metrics) the model is evaluated every
    ``eval_every`` updates and ``rule`` (a :class:`~benchmarks.prediction.convergence.Plateau` on ``monitor``,
    counted only once γ is reached) stops it and restores the best validation state.

    Returns ``(model, curve, info)`` (see :func:`~benchmarks.prediction.convergence.train_to_convergence`).
    """
    torch.manual_seed(seed)
    options = {**FM_DEFAULTS, **(fm_options or {})} if is_flow_matching(spec) else {}
    model = spec.build(obs_dim, act_dim, hidden, **options)
    if hasattr(model, "fit_normalization"):
        model.fit_normalization(data["observation"])
    loss = GammaModelLoss(
        model,
        actor_network=actor,
        model_gamma=gamma,
        objective=spec.objective,
        num_samples=spec.num_samples,
    )
    loss.target_gamma_model_params.data.update_(loss.gamma_model_params.data)
    ramp = steps // 4 if curriculum_steps is None else curriculum_steps
    schedule = DiscountSchedule(
        loss, start=min(0.5, gamma), end=gamma, burn_in_steps=ramp, ramp_steps=ramp
    )
    trainer = GammaModelTrainer(loss, lr=spec.lr, betas=spec.betas, tau=tau, schedule=schedule)
    if rule is not None:  # the stopping rule counts from the first evaluation at the final γ
        rule.start = -(-2 * ramp // eval_every) - 1
    g = torch.Generator().manual_seed(seed)

    def batch():
        return data[torch.randint(len(data), (spec.batch_size,), generator=g)]

    curve, info = train_to_convergence(
        model,
        trainer,
        batch,
        evaluate,
        max_steps=steps,
        eval_every=eval_every,
        rule=rule,
        monitor=monitor,
        tau=tau,
        tau_end=tau_end,
    )
    return model, curve, info


def support_model(model: GammaModelModule, env: str, data, state: bool = False):
    """``model`` with its samples kept on the data's support: ``env``'s (cos, sin) pairs onto
    the unit circle, then every coordinate into the range the buffer ``data`` spans
    (its observations and next observations); with ``state``, also onto the env's valid
    states: its constant entries kept from the conditioning state and its derived entries
    recomputed (:class:`~torchrl_gamma.envs.EnvironmentSpec`: Reacher's target and
    fingertip; nothing more elsewhere)."""
    obs = torch.cat([data["observation"], data["next", "observation"]])
    spec = ENVIRONMENTS[env]
    constraints = dict(constant_dims=spec.constant_dims, derived=spec.derived) if state else {}
    return ClampedGammaModel(
        model, low=obs.min(0).values, high=obs.max(0).values, angle_pairs=spec.angle_pairs,
        **constraints,
    )  # fmt: skip
