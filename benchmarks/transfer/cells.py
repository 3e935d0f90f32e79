"""The reward transfer benchmark's Ray tasks, one file of results each (so that a killed run
resumes where it stopped): a γ-model trained without rewards, its values for every reward,
and the per-reward critics trained for the same rewards on the same data.

Every task takes the prediction benchmark's resolved options (``pargs``: the policy, its
buffer, the start pairs and their cached ground truth, the γ-models' training rule) and this
benchmark's (``args``).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import torch
from torchrl.modules import MLP

from benchmarks.common.csvio import read_rows
from benchmarks.common.files import read_json, write_text_atomic
from benchmarks.prediction.cells import (
    SUPPORT,
    cell_inputs,
    fit_model,
    model_options,
    scored_model,
)
from benchmarks.prediction.models import support_model
from benchmarks.transfer.critics import GroupedMLP, fit_q, seconds_per_update
from benchmarks.transfer.rewards import reward_family
from benchmarks.transfer.values import relative_mse, true_values
from torchrl_gamma import GammaModelValue
from torchrl_gamma.functional import horizon_for_tail, terminal_weight

__all__ = [
    "critic_budgets",
    "critic_chunks",
    "critic_setup",
    "composed_label",
    "critic_unit",
    "evaluate_critics",
    "evaluate_gamma_model",
    "merge_chunks",
    "prepare_cell",
    "train_gamma_model",
]


def _path(args, *parts) -> Path:
    return Path(args.out).joinpath(*parts)


def _write(path: Path, value) -> None:
    write_text_atomic(path, json.dumps(value, indent=1))


def _truth(inputs, rewards, gamma, seed):
    """The Monte-Carlo values ``(Q, se²)`` ``[starts, 1 + K]`` of the cell's reported starts."""
    return true_values(
        rewards, inputs["actor"], inputs["obs"], inputs["act"], inputs["truth"], gamma, seed
    )


def composed_label(label: str, source_gamma: float) -> str:
    """The name of ``label``'s γ-model of discount ``source_gamma`` composed to a cell's γ."""
    return f"{label}@from{source_gamma}"


def _evaluation_path(env, gamma, label, args, source_gamma=None, support=False) -> Path:
    """Where :func:`evaluate_gamma_model` writes the γ-model ``label``'s values (composed from
    the model of discount ``source_gamma`` when given; on the data's support with
    ``support``)."""
    if source_gamma is not None:
        label = composed_label(label, source_gamma)
    return _path(args, "cells", f"{env}_g{gamma}_{label}{SUPPORT * support}.json")


def prepare_cell(env, gamma, pargs) -> None:
    """A Ray task: the cell's Monte-Carlo ground truth (reported and validation starts) into
    the prediction benchmark's cache, once, before the tasks that read it."""
    torch.set_num_threads(1)
    cell_inputs(env, gamma, pargs)


def train_gamma_model(env, gamma, label, pargs, args, composed_to=(), supports=(False,)) -> dict:
    """A Ray task: one γ-model (a prediction-benchmark label) trained by generative TD on the
    policy's buffer — no reward anywhere — to the prediction benchmark's convergence rule;
    saved to ``<out>/models/``. Returns ``{train_s, steps, best_step}``.

    The record (kept with the results) outlives the model file (a checkpoint, never
    committed): a run resumed on another machine before the model's evaluation was written
    trains it again, deterministically, and keeps the first record, whose ``train_s`` the
    critics' budgets may already be counted from. ``composed_to``: the longer discounts whose
    composed evaluations (:func:`evaluate_gamma_model` with ``source_gamma=gamma``) also read
    the model file, and ``supports`` says which of the plain (False) and the support (True)
    evaluations do."""
    info_path = _path(args, "models", f"{env}_g{gamma}_{label}.json")
    model_file = info_path.with_suffix(".pt")
    found = read_json(info_path)
    evaluations = [_evaluation_path(env, gamma, label, args, None, s) for s in supports]
    evaluations += [_evaluation_path(env, g, label, args, gamma, s)
                    for g in composed_to for s in supports]  # fmt: skip
    evaluated = all(path.exists() for path in evaluations)
    if found is not None and (model_file.exists() or evaluated):
        return found
    if found is None and (taken := _from_prediction_run(env, gamma, label, args, model_file)):
        _write(info_path, taken)
        return taken
    torch.set_num_threads(1)
    options = model_options(pargs, label)
    model, _, info = fit_model(env, gamma, options, cell_inputs(env, gamma, pargs))
    if found is not None and info["steps"] != found["steps"]:
        raise RuntimeError(
            f"{info_path.name}: the γ-model trained again for its missing model file ran "
            f"{info['steps']} updates, the record says {found['steps']}: not the same model "
            "(another protocol or library version?); remove the record to start the cell afresh"
        )
    model_file.parent.mkdir(parents=True, exist_ok=True)
    tmp = model_file.with_name(f"{model_file.name}.{os.getpid()}.tmp")
    torch.save(model, tmp)
    os.replace(tmp, model_file)  # the model before its record: a record means a whole model
    if found is not None:
        return found
    result = dict(train_s=info["seconds"], steps=info["steps"], best_step=info["best_step"])
    _write(info_path, result)
    return result


def _from_prediction_run(env, gamma, label, args, model_file: Path) -> dict | None:
    """With ``--models-from DIR`` (a prediction benchmark run with ``--save-models`` on the
    same policies, starts and training rule): its model file of (env, γ, label) copied to
    ``model_file`` and the record made from its ``metrics.csv`` (training seconds, updates
    to the stop, the kept state's updates); ``None`` when that run does not have it."""
    source = getattr(args, "models_from", None)
    if not source:
        return None
    path = Path(source, "models", f"{env}_g{gamma}_{label}.pt")
    rows = [r for r in read_rows(Path(source, "metrics.csv")) if r["model"] == label
            and r["env"] == env and r["gamma"] == gamma] if path.exists() else []  # fmt: skip
    if not rows:
        return None
    model_file.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(path, model_file)
    first = rows[0]
    return dict(train_s=first["train_seconds"], steps=int(first["stop_steps"]),
                best_step=int(first["train_steps"]), trained_in=str(source))  # fmt: skip


def evaluate_gamma_model(env, gamma, label, pargs, args, source_gamma=None, support=False) -> dict:
    """A Ray task: the saved γ-model's values for all 1 + K rewards at the reported starts
    (:class:`~torchrl_gamma.GammaModelValue`, one sampling pass), their relative MSE against
    the Monte-Carlo truth, and the seconds one pass takes for all rewards and for one.

    With ``source_gamma`` < γ: the model of discount ``source_gamma`` composed to the cell's γ
    (Theorem 1, no value network: the tail beyond H on the last step, H the smallest with
    w_H <= ``args.compose_tail``), scored against the cell's truth. ``support``: the model's
    samples (every rollout step's) projected onto the data's support."""
    path = _evaluation_path(env, gamma, label, args, source_gamma, support)
    if (found := read_json(path)) is not None:
        return found
    torch.set_num_threads(1)
    inputs = cell_inputs(env, gamma, pargs)
    rewards = reward_family(env, args.num_goals, args.goal_seed)
    q, se2 = _truth(inputs, rewards, gamma, args.seed)
    trained_gamma = gamma if source_gamma is None else source_gamma
    model_file = _path(args, "models", f"{env}_g{trained_gamma}_{label}.pt")
    model = torch.load(model_file, weights_only=False)
    model.eval()
    model = scored_model(model, env, model_options(pargs, label), inputs["data"])
    if support:
        model = support_model(model, env, inputs["data"])
    composition = {}
    if source_gamma is not None:
        horizon = horizon_for_tail(source_gamma, gamma, args.compose_tail)
        composition = dict(model_gamma=source_gamma, gamma=gamma, horizon=horizon)
    own_only = reward_family(env, 0, args.goal_seed)  # the env's reward alone: one column

    def values(reward_network):
        value = GammaModelValue(
            model, inputs["actor"], reward_network, num_samples=args.model_samples,
            **(composition or dict(model_gamma=gamma)),
        )  # fmt: skip
        torch.manual_seed(args.seed)
        t0 = time.perf_counter()
        with torch.no_grad():
            out = value.action_value(inputs["obs"], inputs["act"])
        return out, time.perf_counter() - t0

    values(own_only)  # warm-up: first calls pay for allocations
    one = min(values(own_only)[1] for _ in range(args.eval_repeats))
    timed = [values(rewards) for _ in range(args.eval_repeats)]
    estimate, eval_s = timed[0][0], min(t for _, t in timed)
    result = dict(
        rel_mse=relative_mse(estimate, q).tolist(),
        floor=(se2.mean(0) / q.var(0, unbiased=False)).tolist(),
        true_mean=q.mean(0).tolist(),  # the values' level and spread over the starts, per
        true_std=q.std(0, unbiased=False).tolist(),  # reward (a small spread: a hard rel. MSE)
        estimate_mean=estimate.mean(0).tolist(),  # against true_mean: the level's share
        estimate_std=estimate.std(0, unbiased=False).tolist(),
        eval_s=eval_s,
        eval_one_s=one,
    )
    if composition:
        tail = float(terminal_weight(**composition))
        result.update(horizon=composition["horizon"], tail_weight=tail)
    _write(path, result)
    return result


def critic_budgets(train_s: float, seconds_per_critic_update: float, ks) -> dict:
    """``{K: updates}``: the updates each of K per-reward critics gets when they share the
    γ-model's training time ``train_s`` equally (K = 1: the whole time each).

    Example:
        >>> critic_budgets(10.0, 0.01, [1, 4])
        {1: 1000, 4: 250}
    """
    return {int(k): int(train_s / (k * seconds_per_critic_update)) for k in ks}


def critic_setup(env, gamma, pargs, args):
    """The cell's inputs, its 1 + K reward columns on the buffer ``[N, 1 + K]``, the critics'
    input width and a constructor ``make(kind, width)``."""
    inputs = cell_inputs(env, gamma, pargs)
    data = inputs["data"]
    rewards = reward_family(env, args.num_goals, args.goal_seed)
    with torch.no_grad():
        columns = rewards(data.select("observation", "action").clone())["reward"]
    in_features = data["observation"].shape[-1] + data["action"].shape[-1]
    hidden = [int(h) for h in args.critic_hidden.split(",")]

    def make(kind: str, width: int):
        if kind == "multihead":
            return MLP(in_features=in_features, out_features=width, num_cells=hidden)
        return GroupedMLP(width, in_features, hidden)

    return inputs, rewards, columns, make


def _critic_options(args) -> dict:
    return dict(batch_size=args.critic_batch, lr=args.critic_lr, tau=args.critic_tau)


def critic_unit(env, gamma, pargs, args) -> dict:
    """A Ray task: the seconds one update costs — of one critic (``separate``: the unit every
    per-reward critic's budget is counted in) and of the multihead network with a head per
    reward — measured once per cell, so that every chunk of critics gets the same budgets."""
    path = _path(args, "cells", f"{env}_g{gamma}_critic_unit.json")
    if (found := read_json(path)) is not None:
        return found
    torch.set_num_threads(1)
    inputs, _, columns, make = critic_setup(env, gamma, pargs, args)
    data, actor, options = inputs["data"], inputs["actor"], _critic_options(args)
    n = columns.shape[-1]
    result = dict(
        separate=seconds_per_update(lambda: make("separate", 1), actor, data, columns[:, :1],
                                    gamma, **options),
        multihead=seconds_per_update(lambda: make("multihead", n), actor, data, columns, gamma,
                                     **options),
    )  # fmt: skip
    _write(path, result)
    return result


def critic_chunks(num_rewards: int, chunk: int) -> list[range]:
    """The reward columns ``0..num_rewards-1`` in tasks of at most ``chunk`` critics
    (``chunk = 0``: all in one).

    Example:
        >>> critic_chunks(5, 2)
        [range(0, 2), range(2, 4), range(4, 5)]
    """
    if not (isinstance(chunk, int) and chunk >= 0):
        raise ValueError(f"the critics per task must be an integer >= 0, got {chunk!r}")
    step = chunk or num_rewards
    return [range(i, min(i + step, num_rewards)) for i in range(0, num_rewards, step)]


def evaluate_critics(env, gamma, kind, pargs, args, reference: dict, unit: dict,
                     columns: range | None = None) -> dict:  # fmt: skip
    """A Ray task: critics for the reward columns ``columns`` (default: all 1 + K), trained by
    fitted Q-evaluation on the policy's buffer with the budget of the γ-model's training time
    ``reference["train_s"]`` at the cell's measured cost of an update ``unit``
    (:func:`critic_unit`).

    ``kind="separate"``: one independent critic per reward (a :class:`GroupedMLP`), scored at
    the update counts of :func:`critic_budgets` for every K of ``args.ks`` (K = 1 + K held-out
    is equal total compute, K = 1 the whole time each); critics are independent, so the
    columns can be split across tasks (:func:`critic_chunks`). ``kind="multihead"``: one
    network with a head per reward, trained for the whole time (it knows every reward in
    advance; all columns, one task).
    """
    num_rewards = 1 + args.num_goals
    columns = range(num_rewards) if columns is None else columns
    if kind == "multihead" and len(columns) != num_rewards:
        raise ValueError("the multihead critic trains on every reward at once: no columns")
    path = critics_path(args.out, env, gamma, kind, columns, num_rewards)
    if (found := read_json(path)) is not None:
        return found
    torch.set_num_threads(1)
    inputs, reward_network, all_columns, make = critic_setup(env, gamma, pargs, args)
    data, actor = inputs["data"], inputs["actor"]
    rewards = all_columns[:, columns.start : columns.stop]
    q = _truth(inputs, reward_network, gamma, args.seed)[0][:, columns.start : columns.stop]
    ks = [1] if kind == "multihead" else args.ks
    budgets = critic_budgets(reference["train_s"], unit[kind], ks)
    if args.critic_max_updates:
        budgets = {k: min(u, args.critic_max_updates) for k, u in budgets.items()}
    inputs_at_starts = torch.cat([inputs["obs"], inputs["act"]], -1)
    torch.manual_seed(args.seed + columns.start)
    critic = make(kind, len(columns))
    scores, elapsed = fit_q(
        critic, actor, data, rewards, gamma, milestones=budgets.values(),
        evaluate=lambda critic: relative_mse(critic(inputs_at_starts), q).tolist(),
        seed=args.seed + columns.start, **_critic_options(args),
    )  # fmt: skip
    with torch.no_grad():
        t0 = time.perf_counter()
        critic(inputs_at_starts)
        eval_s = time.perf_counter() - t0
    result = dict(
        columns=[columns.start, columns.stop],
        eval_s=eval_s,
        seconds_per_update=unit[kind],
        budgets={str(k): u for k, u in budgets.items()},
        rel_mse={str(k): scores[u] for k, u in budgets.items()},
        wall_s={str(k): elapsed[u] for k, u in budgets.items()},
    )
    _write(path, result)
    return result


def critics_path(out, env, gamma, kind: str, columns: range, num_rewards: int) -> Path:
    """Where :func:`evaluate_critics` writes the critics of reward ``columns`` (all of the
    ``num_rewards``: no column suffix)."""
    whole = len(columns) == num_rewards
    suffix = "" if whole else f"_r{columns.start}-{columns.stop}"
    return Path(out, "cells", f"{env}_g{gamma}_critics_{kind}{suffix}.json")


def read_critics(out, env, gamma, kind: str, num_rewards: int, chunk: int) -> dict | None:
    """The critics result of a cell, its chunks merged (:func:`merge_chunks`); ``None`` until
    every chunk is written."""
    chunks = critic_chunks(num_rewards, chunk) if kind == "separate" else [range(num_rewards)]
    results = [read_json(critics_path(out, env, gamma, kind, c, num_rewards)) for c in chunks]
    return None if any(r is None for r in results) else merge_chunks(results)


def merge_chunks(results: list[dict]) -> dict:
    """One critics result from the chunks of :func:`evaluate_critics` (in column order): the
    rewards' scores side by side, their wall times and evaluation seconds summed.

    Example:
        >>> a = dict(columns=[0, 1], eval_s=1.0, seconds_per_update=0.1, budgets={"1": 5},
        ...          rel_mse={"1": [0.5]}, wall_s={"1": 2.0})
        >>> b = dict(a, columns=[1, 3], rel_mse={"1": [0.2, 0.3]})
        >>> merge_chunks([b, a])["rel_mse"], merge_chunks([a, b])["wall_s"]
        ({'1': [0.5, 0.2, 0.3]}, {'1': 4.0})
    """
    results = sorted(results, key=lambda r: r["columns"][0])
    first = results[0]
    for a, b in zip(results, results[1:], strict=False):
        if a["columns"][1] != b["columns"][0] or a["budgets"] != b["budgets"]:
            raise ValueError(
                f"critic chunks {a['columns']} and {b['columns']} do not join: another protocol's?"
            )
    return dict(
        columns=[first["columns"][0], results[-1]["columns"][1]],
        eval_s=sum(r["eval_s"] for r in results),
        seconds_per_update=first["seconds_per_update"],
        budgets=first["budgets"],
        rel_mse={k: [v for r in results for v in r["rel_mse"][k]] for k in first["rel_mse"]},
        wall_s={k: sum(r["wall_s"][k] for r in results) for k in first["wall_s"]},
    )
