"""The prediction benchmark's Ray tasks: one (env, γ) cell's ground truth, one γ-model trained
and scored on it, the metrics' sampling floor, and the cells' results put together.

Every task takes the resolved command-line options (``args``); a model's task takes its own
copy (:func:`model_options`), with its variant's options applied.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from benchmarks.prediction.convergence import Plateau
from benchmarks.prediction.metrics import evaluate_gamma_model, mean_metrics, value_map
from benchmarks.prediction.models import (
    MODELS,
    VARIANTS,
    family,
    is_flow_matching,
    support_model,
    train_gamma_model,
)
from benchmarks.prediction.truth import (
    FLOOR_MODEL,
    FLOOR_SEED,
    EmpiricalOccupancy,
    ground_truth,
    load_policy,
    prediction_reward,
    start_order,
)
from benchmarks.transfer.rewards import reward_family
from benchmarks.transfer.values import relative_mse, true_values
from torchrl_gamma import ComposedGammaModel


def policy_dir(args, env) -> Path:
    return Path(args.policy_dir.format(env=env))


def policy_store(args) -> Path | None:
    """Where the committed policies are read from (and written to when missing): none for a
    tiny protocol or an empty ``--policy-store``."""
    store = getattr(args, "policy_store", "")
    return None if args.tiny or not store else Path(store)


def get_policy(env, args):
    """``(actor, buffer, policy id)`` of ``env`` under ``args`` (:func:`load_policy`)."""
    return load_policy(
        env, policy_dir(args, env), args.policy_frames, args.tiny, policy_store(args)
    )


def cell_inputs(env, gamma, args) -> dict:
    """What every model of one (env, γ) cell is evaluated on: the policy and its buffer, the
    start pairs and their Monte-Carlo ground truth (simulated on the first call, then read
    from the cache; :func:`prepare_cell` makes that first call, and the value map's), and
    with ``--converge`` the validation starts (disjoint from the reported ones) and theirs."""
    torch.set_num_threads(1)
    actor, data, policy_id = get_policy(env, args)
    idx = start_order(data, args.seed)
    out = dict(actor=actor, data=data, policy_id=policy_id)
    splits = [("", idx[: args.starts])]
    if args.converge:
        splits.append(("val_", idx[args.starts : args.starts + args.val_starts]))
    for prefix, rows in splits:
        obs, act = data["observation"][rows], data["action"][rows]
        truth = ground_truth(env, actor, policy_id, obs, act, gamma, args.samples, Path(args.cache))
        out.update({f"{prefix}obs": obs, f"{prefix}act": act, f"{prefix}truth": truth})
    return out


def has_value_map(env, gamma, args) -> bool:
    return env == "pendulum" and gamma == max(args.gamma_list)


def _map_args(args):
    return args.grid, args.map_samples, args.map_rollouts, Path(args.cache)


def prepare_cell(env, gamma, args) -> None:
    """A Ray task: the cell's ground truth (and value-map returns) into the cache, before its
    model tasks read them — so that they are simulated once, not once per model."""
    inputs = cell_inputs(env, gamma, args)
    if has_value_map(env, gamma, args):
        reward = prediction_reward(env)
        value_map(env, [], inputs["actor"], reward, gamma, *_map_args(args))


def floor_cell(env, gamma, args) -> list[dict]:
    """A Ray task (``--floor``): a second, independent Monte-Carlo sample set of the cell's
    reported starts (cached like the first, seed :data:`FLOOR_SEED`) scored against the first
    as the model ``monte_carlo`` — each metric's sampling floor (see
    :class:`~benchmarks.prediction.truth.EmpiricalOccupancy`)."""
    inputs = cell_inputs(env, gamma, args)
    actor, obs, act = inputs["actor"], inputs["obs"], inputs["act"]
    second = ground_truth(
        env, actor, inputs["policy_id"], obs, act, gamma, args.samples, Path(args.cache),
        seed=FLOOR_SEED,
    )  # fmt: skip
    rows, _ = evaluate_gamma_model(
        EmpiricalOccupancy(second), obs, act, inputs["truth"], prediction_reward(env), actor,
        gamma, seed=args.seed,
    )  # fmt: skip
    for r in rows:
        r.update(
            env=env, gamma=gamma, model=FLOOR_MODEL, train_steps=0, train_seconds=0.0,
            stop_steps=0,
        )  # fmt: skip
    return rows


def validation_metrics(inputs, reward, gamma, seed, goals=None, project=None) -> Callable:
    """``model -> {emd, value_mse, value_rel}`` on the cell's validation starts (the
    convergence curve; under a forked RNG, so evaluating does not change training). With
    ``goals`` (a reward family, :func:`~benchmarks.transfer.rewards.reward_family`, of goals
    disjoint from the held-out ones) also ``goal_rel``: the median over its goal rewards of the
    relative MSE of Q at the validation starts. ``project`` (model -> model): what is scored,
    e.g. :func:`~benchmarks.prediction.models.support_model`."""
    truth_q = None
    if goals is not None:
        truth_q = true_values(goals, inputs["actor"], inputs["val_obs"], inputs["val_act"],
                              inputs["val_truth"], gamma, seed)[0]  # fmt: skip

    def evaluate(model) -> dict:
        scored = model if project is None else project(model)
        with torch.random.fork_rng(devices=[]):
            rows, samples = evaluate_gamma_model(
                scored, inputs["val_obs"], inputs["val_act"], inputs["val_truth"], reward,
                inputs["actor"], gamma, seed=seed,
            )  # fmt: skip
        metrics = mean_metrics(rows)
        if truth_q is not None:
            q_hat = true_values(goals, inputs["actor"], inputs["val_obs"], inputs["val_act"],
                                samples, gamma, seed)[0]  # fmt: skip
            metrics["goal_rel"] = float(np.nanmedian(relative_mse(q_hat, truth_q)[1:]))
        return metrics

    return evaluate


def scored_model(model, env, args, data):
    """The model as the benchmark scores it: on the data's support with ``--support``
    (a variant's ``support="state"``: on the env's valid states too)."""
    support = getattr(args, "support", False)
    return support_model(model, env, data, state=support == "state") if support else model


def model_options(args, label: str) -> argparse.Namespace:
    """``args`` for the model ``label`` (a :data:`MODELS` family, a :data:`VARIANTS` name or a
    ``--load`` name): the variant's options over the command line's, its ``family`` and its
    output ``label`` (with ``--tag``)."""
    options = argparse.Namespace(**vars(args))
    options.family, options.label = family(label), label + args.tag
    for key, value in VARIANTS.get(label, {}).items():
        if key != "model":
            setattr(options, key, value)
    return options


def model_path(args, env, gamma) -> Path:
    return Path(args.out) / "models" / f"{env}_g{gamma}_{args.label}.pt"


def fit_model(env, gamma, args, inputs, evaluate: Callable | None = None) -> tuple:
    """Train one γ-model (``args`` from :func:`model_options`) on the cell's buffer —
    with ``--converge`` to the validation rule; with ``evaluate`` (model -> metrics, ``emd``
    among them) for all ``args.steps`` updates, recording ``evaluate`` every
    ``--eval-every`` — and return ``(model, curve, info)``
    (:func:`~benchmarks.prediction.models.train_gamma_model`)."""
    data = inputs["data"]
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    spec = MODELS[args.family]
    hidden = (16,) if args.tiny else spec.hidden_sizes
    if is_flow_matching(spec) and args.fm_hidden and not args.tiny:
        hidden = tuple(int(h) for h in str(args.fm_hidden).split(","))
    converge = {}
    if evaluate is not None:
        converge = dict(evaluate=evaluate, eval_every=args.eval_every, rule=None)
    elif args.converge:
        goals = None
        if args.monitor == "goal_rel":
            goals = reward_family(env, args.val_goals, args.val_goal_seed)
        project = (lambda m: scored_model(m, env, args, data)) if args.support else None
        scored_gamma, val_inputs = gamma, inputs
        target = getattr(args, "monitor_gamma", None)
        if target is not None and target > gamma:  # the composed horizon in view
            scored_gamma, val_inputs = target, cell_inputs(env, target, args)
            project = _composing(project, inputs["actor"], gamma, target, args.compose_tail)
        converge = dict(
            evaluate=validation_metrics(
                val_inputs, prediction_reward(env), scored_gamma, args.seed, goals, project
            ),  # fmt: skip
            eval_every=args.eval_every,
            rule=Plateau(patience=args.patience, min_rel=args.min_rel),
            monitor=args.monitor,
        )
    fm = dict(num_steps=args.fm_steps, method=args.fm_method, num_frequencies=args.fm_frequencies)
    return train_gamma_model(
        spec, obs_dim, act_dim, data, inputs["actor"], gamma, args.steps, hidden, args.seed,
        args.tau, fm_options=fm, curriculum_steps=args.curriculum_steps, tau_end=args.tau_end,
        **converge,
    )  # fmt: skip


def _composing(project, actor, gamma: float, target: float, tail: float) -> Callable:
    """``model -> `` the (projected) model composed from ``gamma`` to ``target`` (Theorem 1,
    H the smallest with a tail weight at most ``tail``); with ``project``, every rollout step
    is projected."""

    def compose(model):
        base = model if project is None else project(model)
        return ComposedGammaModel(base, actor, model_gamma=gamma, gamma=target, tail_weight=tail)

    return compose


SUPPORT = "+support"  # the label suffix of a model scored on the data's support


def _scored(model, env, gamma, inputs, args, label, fields, on_support=None) -> dict:
    """``model``'s per-start rows (tagged ``label`` and ``fields``) and samples on the cell's
    reported starts; with ``--also-support``, under ``variants`` the same for ``on_support``
    (default: ``model`` on the data's support; label ``<label>+support``)."""
    obs, act, truth = inputs["obs"], inputs["act"], inputs["truth"]
    reward, actor = prediction_reward(env), inputs["actor"]

    def score(m, name):
        rows, samples = evaluate_gamma_model(m, obs, act, truth, reward, actor, gamma, args.seed)
        for r in rows:
            r.update(env=env, gamma=gamma, model=name, **fields)
        means = mean_metrics(rows)
        print(f"  {env:9s} γ={gamma:<5} {name:13s} EMD {means['emd']:7.3f}  "
              f"value MSE {means['value_mse']:10.3f}", flush=True)  # fmt: skip
        return dict(rows=rows, samples=samples)

    out = dict(score(model, label), truth=truth[:3], obs=obs[:3].numpy(), curve=[])
    if getattr(args, "also_support", False):
        out["variants"] = {
            SUPPORT: score(support_model(model, env, inputs["data"]), label + SUPPORT)
        }
    return out


def run_model(env, gamma, args, loaded) -> dict:
    """A Ray task: train (or load) one γ-model (``args`` from :func:`model_options`) at one
    (env, γ) and evaluate it on the cell's cached ground truth; returns its per-start rows,
    samples, value map (Pendulum), with ``--converge`` its validation curve and with
    ``--also-support`` its scores on the data's support (``variants``). ``--save-models``
    writes the trained module."""
    inputs = cell_inputs(env, gamma, args)
    curve, info = [], dict(steps=0, best_step=0, seconds=0.0)
    if args.family in loaded:
        model = torch.load(loaded[args.family], weights_only=False)
    else:
        model, curve, info = fit_model(env, gamma, args, inputs)
        print(f"  {env:9s} γ={gamma:<5} {args.label}: trained {info['seconds']:5.0f} s, "
              f"{info['steps']} updates (best {info['best_step']})", flush=True)  # fmt: skip
        if args.save_models:
            path = model_path(args, env, gamma)
            path.parent.mkdir(parents=True, exist_ok=True)
            torch.save(model, path)
    model.eval()
    model = scored_model(model, env, args, inputs["data"])
    label = args.label
    fields = dict(train_steps=info["best_step"], train_seconds=info["seconds"],
                  stop_steps=info["steps"])  # fmt: skip
    out = _scored(model, env, gamma, inputs, args, label, fields)
    for point in curve:
        point.update(env=env, gamma=gamma, model=label)
    out["curve"] = curve
    if has_value_map(env, gamma, args):
        reward = prediction_reward(env)
        out["value_map"] = value_map(
            env, [(label, model)], inputs["actor"], reward, gamma, *_map_args(args)
        )
    return out


def composed_label(label: str, source_gamma: float) -> str:
    """The name of ``label``'s γ-model of discount ``source_gamma`` composed to a cell's γ."""
    return f"{label}@from{source_gamma}"


def run_composed(env, gamma, args, source_gamma, source_rows) -> dict:
    """A Ray task: the model ``args.label`` trained in the (env, ``source_gamma``) cell (its
    saved file) composed to the cell's γ by Theorem 1 (:class:`~torchrl_gamma.ComposedGammaModel`,
    H the smallest rollout whose tail weight is at most ``--compose-tail``) and scored on the
    cell's ground truth like a trained model; charged the source model's training
    (``source_rows``: its per-start rows). Its support variant keeps every rollout step on
    the data's support."""
    inputs = cell_inputs(env, gamma, args)
    base = torch.load(model_path(args, env, source_gamma), weights_only=False)
    base.eval()
    base = scored_model(base, env, args, inputs["data"])

    def composed(model):
        return ComposedGammaModel(
            model, inputs["actor"], model_gamma=source_gamma, gamma=gamma,
            tail_weight=args.compose_tail,
        )  # fmt: skip

    model, first = composed(base), source_rows[0]
    fields = dict(
        train_steps=first["train_steps"], train_seconds=first["train_seconds"],
        stop_steps=first["stop_steps"], horizon=model.horizon,
        tail_weight=float(model.tail_weight),
    )  # fmt: skip
    label = composed_label(args.label, source_gamma)
    on_support = None  # the projection at every rollout step, not only on the last
    if getattr(args, "also_support", False):
        on_support = composed(support_model(base, env, inputs["data"]))
    return _scored(model, env, gamma, inputs, args, label, fields, on_support)


def merge_cells(cells, results: dict, labels) -> dict:
    """Per (env, γ) cell: the models' rows, samples and value maps together, in ``labels``
    order (``results`` keyed by (env, γ, label))."""
    merged = {}
    for cell in cells:
        here = [label for label in labels if (*cell, label) in results]  # composed: some cells
        parts = [results[(*cell, label)] for label in here]
        out = dict(
            rows=[r for p in parts for r in p["rows"]],
            samples={label: p["samples"] for label, p in zip(here, parts, strict=True)},
            truth=parts[0]["truth"],
            obs=parts[0]["obs"],
        )
        if "value_map" in parts[0]:
            th, thd, maps = parts[0]["value_map"]
            for p in parts[1:]:
                maps.update(p.get("value_map", (None, None, {}))[2])
            out["value_map"] = (th, thd, maps)
        merged[cell] = out
    return merged
