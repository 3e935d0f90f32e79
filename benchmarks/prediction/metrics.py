"""The prediction benchmark's metrics: per-start distances and value errors of a γ-model
against the ground truth, the Pendulum value map, and their summaries over starts."""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from benchmarks.common.csvio import parse_row, read_rows
from benchmarks.prediction.truth import (
    FLOOR_MODEL,
    _save_atomic,
    numpy_policy,
    reward_pi,
    sample_actions,
)
from torchrl_gamma.envs import make_gym_env
from torchrl_gamma.functional import earth_movers_distance, energy_distance, sliced_wasserstein
from torchrl_gamma.validation import monte_carlo_value


# ---------------------------------------------------------------------------- evaluation
@torch.no_grad()
def evaluate_gamma_model(model, obs, act, truth, reward, actor, gamma, seed=0):
    """Metrics of ``model`` against ground-truth samples ``truth [K, N, D]``; one dict per start.

    Also returns the model's samples ``[K, N, D]`` (for plots).
    """
    torch.manual_seed(seed)  # the same r_π actions on the ground truth for every model
    truth = torch.as_tensor(truth, dtype=torch.float32)
    n = truth.shape[1]
    r_true = reward_pi(reward, actor, truth)  # [K, N]
    v_true = r_true.mean(1) / (1 - gamma)
    samples = model.sample(obs, act, num_samples=n).transpose(0, 1)  # [K, N, D]
    v_model = reward_pi(reward, actor, samples).mean(1) / (1 - gamma)
    nll = None
    if model.has_log_prob:
        nll = -model.log_prob(truth.transpose(0, 1), obs, act).mean(0)  # [K]
    g = torch.Generator().manual_seed(seed)
    rows = []
    for k in range(len(obs)):
        x, y = samples[k].double(), truth[k].double()
        rows.append(
            dict(
                start=k,
                emd=float(earth_movers_distance(x, y)),
                energy=float(energy_distance(x, y)),
                sw2=float(sliced_wasserstein(x, y, 128, generator=g)),
                spread=_spread_ratio(x, y),
                **_coordinate_spread(x, y),
                **_coordinate_w1(x, y),
                nll=float(nll[k]) if nll is not None else float("nan"),
                value_model=float(v_model[k]),
                value_mc=float(v_true[k]),
                value_se=float(r_true[k].std() / (1 - gamma) / n**0.5),
            )
        )
    return rows, samples.numpy()


def _coordinate_w1(x: torch.Tensor, y: torch.Tensor) -> dict:
    """``w1_d<i>``: the exact 1-D Wasserstein-1 distance of observation coordinate i between
    the two equal-size sample sets (mean |sorted x_i − sorted y_i|): which coordinates an EMD
    is made of (each ≤ the EMD, whose Euclidean cost couples them)."""
    xs, ys = x.sort(0).values, y.sort(0).values
    return {f"w1_d{i}": float(v) for i, v in enumerate((xs - ys).abs().mean(0))}


def _coordinate_spread(x: torch.Tensor, y: torch.Tensor) -> dict:
    """``spread_d<i>``: Var(x_i) / Var(y_i), the model samples' variance of observation
    coordinate i over the ground truth's (which coordinates a ``spread`` below or above 1
    comes from); NaN where the truth does not vary in that coordinate."""
    truth = y.var(0)
    ratio = torch.where(truth > 0, x.var(0) / truth, torch.full_like(truth, float("nan")))
    return {f"spread_d{i}": float(v) for i, v in enumerate(ratio)}


def _spread_ratio(x: torch.Tensor, y: torch.Tensor) -> float:
    """tr Cov(x) / tr Cov(y): the model samples' total variance over the ground truth's
    (> 1: over-dispersed, which biases the value of a concave reward downwards)."""
    truth = float(y.var(0).sum())
    return float(x.var(0).sum()) / truth if truth > 0 else float("nan")


def value_map(env, model_list, actor, reward, gamma, grid, model_samples, rollouts, cache):
    """Q(s, a) on a (θ, dθ/dt) grid for Pendulum: Monte-Carlo returns and each γ-model's
    r(s, a) + γ (1-γ)^{-1} E_μ[r_π]. One action a ~ π(s) per grid point, shared by all."""
    th, thd = np.meshgrid(np.linspace(-np.pi, np.pi, grid), np.linspace(-8, 8, grid))
    states = np.stack([th.ravel(), thd.ravel()], -1)
    obs = torch.tensor(
        np.stack([np.cos(states[:, 0]), np.sin(states[:, 0]), states[:, 1]], -1),
        dtype=torch.float32,
    )
    torch.manual_seed(1)
    act = sample_actions(actor, obs)
    path = (
        cache
        / f"valuemap_{env}_{hashlib.sha1(act.numpy().tobytes()).hexdigest()[:8]}_g{gamma}_{grid}_{rollouts}.npy"
    )
    if path.exists():
        q_mc = np.load(path)
    else:
        reps = np.repeat(np.arange(len(states)), rollouts)
        q, _ = monte_carlo_value(
            lambda: make_gym_env(env),
            numpy_policy(actor),
            states[reps],
            act.numpy()[reps],
            gamma,
            1,
        )
        q_mc = q.reshape(len(states), rollouts).mean(1)
        _save_atomic(path, q_mc)
    maps = {"Monte Carlo": q_mc.reshape(grid, grid)}
    with torch.no_grad():
        r0 = reward(TensorDict(observation=obs, action=act, batch_size=[len(obs)]))["reward"]
        for name, model in model_list:
            x = model.sample(obs, act, num_samples=model_samples)  # [S, G², D]
            v = reward_pi(reward, actor, x).mean(0) / (1 - gamma)
            maps[name] = (r0.reshape(-1) + gamma * v).numpy().reshape(grid, grid)
    return th, thd, maps


def merge_rows(rows, path: Path) -> list[dict]:
    """``rows`` plus the rows of ``path`` (another run's metrics.csv) of every (env, γ, model)
    cell ``rows`` does not have yet (a model already in ``rows`` for that env and γ keeps its
    rows there; the same model name in another env or γ joins).

    Every cell of the other run joins (also (env, γ) cells this run lacks); where both runs hold
    a start, their Monte-Carlo values must agree (same policy, starts and ground truth), and at
    least one start must be shared when both runs have rows — otherwise nothing proves the two
    runs measured the same thing.
    """
    with open(path) as f:
        other = list(csv.DictReader(f))
    truth = {(r["env"], r["gamma"], r["start"]): r["value_mc"] for r in rows}
    have = {(r["env"], float(r["gamma"]), r["model"]) for r in rows}
    merged, checked = list(rows), 0
    for r in other:
        key = (r["env"], float(r["gamma"]), int(r["start"]))
        if (r["env"], key[1], r["model"]) in have:
            continue
        if key in truth:
            # same ground truth -> same value up to the r_π action draws of older runs (~1e-4)
            if abs(float(r["value_mc"]) - truth[key]) > 1e-3 * max(1.0, abs(truth[key])):
                raise SystemExit(
                    f"--merge {path}: start {key} has Monte-Carlo value {r['value_mc']} there "
                    f"and {truth[key]} here: another policy or other starts, cannot compare"
                )
            checked += 1
        merged.append(
            parse_row(r)
            | {"gamma": key[1], "start": key[2], "train_steps": int(float(r["train_steps"]))}
        )
    if rows and len(merged) > len(rows) and not checked:
        raise SystemExit(
            f"--merge {path}: no (env, γ, start) in common with the rows so far, so nothing "
            "shows they share a policy and ground truth; merge runs that share at least one γ"
        )
    return merged


def merge_curves(curve, path: Path, cells) -> list[dict]:
    """``curve`` plus the validation-curve points of ``cells`` ((env, γ, model) triples) from
    the ``curves.csv`` beside ``path`` (another run's metrics.csv), so that a merged table
    keeps the curves of every model it reports. A run trained without ``--converge`` has no
    curves.csv: nothing joins. Points of a cell ``curve`` already has are not added twice.
    """
    other = Path(path).with_name("curves.csv")
    if not cells or not other.exists():
        return list(curve)
    have = {(p["env"], float(p["gamma"]), p["model"]) for p in curve}
    points = read_rows(other)
    return [
        *curve,
        *(
            p
            for p in points
            if (key := (p["env"], p["gamma"], p["model"])) in cells and key not in have
        ),
    ]


def _ratio(a, b) -> float:
    return float(a / b) if b > 0 else float("nan")


def mean_metrics(rows) -> dict:
    """Over one model's per-start rows: mean EMD, value MSE, and that MSE divided by the
    variance of the true values over the starts (1 = no better than predicting every start's
    value by their mean; NaN when the true values do not vary)."""
    value_mse = float(np.mean([(r["value_model"] - r["value_mc"]) ** 2 for r in rows]))
    return dict(
        emd=float(np.mean([r["emd"] for r in rows])),
        value_mse=value_mse,
        value_rel=_ratio(value_mse, np.var([r["value_mc"] for r in rows])),
    )


def summarise(rows):
    out = []
    keys = sorted({(r["env"], r["gamma"], r["model"]) for r in rows})
    for env, gamma, name in keys:
        rs = [r for r in rows if (r["env"], r["gamma"], r["model"]) == (env, gamma, name)]
        means = mean_metrics(rs)
        out.append(
            dict(
                env=env,
                gamma=gamma,
                model=name,
                starts=len(rs),
                emd=means["emd"],
                energy=float(np.mean([r["energy"] for r in rs])),
                sw2=float(np.mean([r["sw2"] for r in rs])),
                # the median over starts: a start whose true occupancy is almost a point
                # (Pendulum held upright) has a ratio in the hundreds; runs before this
                # metric have no spread column: NaN there
                spread=float(np.median([r.get("spread", np.nan) for r in rs])),
                nll=float(np.mean([r["nll"] for r in rs])),
                **{k: float(np.mean([r[k] for r in rs])) for k in rs[0] if k.startswith("w1_d")},
                # per coordinate, the median over starts as for ``spread``
                **{
                    k: float(np.median([r[k] for r in rs]))
                    for k in rs[0]
                    if k.startswith("spread_d")
                },
                value_mse=means["value_mse"],
                # mean V̂ − V over starts: the shared part of the error (bias² ≤ value_mse)
                value_bias=float(np.mean([r["value_model"] - r["value_mc"] for r in rs])),
                value_mc_se2=float(np.mean([r["value_se"] ** 2 for r in rs])),
                value_rel=means["value_rel"],
                train_steps=rs[0]["train_steps"],
                train_seconds=rs[0]["train_seconds"],
                # updates done (> train_steps, the best validation step, when it converged)
                stop_steps=rs[0].get("stop_steps", rs[0]["train_steps"]),
            )
        )
    return out


def summary_markdown(summary) -> str:
    """The summary as a markdown table, one row per env and γ, models side by
    side: EMD / value MSE (in parentheses: relative to the variance of the true values over
    starts, 1 = no better than one constant value)."""
    models = list(dict.fromkeys(r["model"] for r in summary))
    cells = {(r["env"], r["gamma"], r["model"]): r for r in summary}
    lines = [
        "| env | γ | " + " | ".join(f"{m} EMD / value MSE (rel.)" for m in models) + " |",
        "|---|---|" + "---|" * len(models),
    ]
    for env, gamma in dict.fromkeys((r["env"], r["gamma"]) for r in summary):
        row = []
        for m in models:
            r = cells.get((env, gamma, m))
            row.append(
                f"{r['emd']:.3f} / {r['value_mse']:.3g} ({r['value_rel']:.2g})" if r else "–"
            )
        lines.append(f"| {env} | {gamma} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def convergence_markdown(summary, reference: str = "flow_mle", floor: str = FLOOR_MODEL) -> str:
    """The summary as a markdown table (``summary_detail.md``): one row per (env, γ, model)
    with the reported starts' EMD and value MSE (relative), the updates to the best validation
    model and to the stop, the training seconds to the stop, and each metric as a ratio to
    ``reference``'s in the same cell, and the energy distance's ratio (unbiased: no floor).

    Where the cell has a ``floor`` row (``--floor``: a second exact sample set scored as a
    model), a column adds the EMD *above* that floor as a ratio,
    (EMD − EMD_floor) / (EMD_ref − EMD_floor): the part of the distance a better model can
    remove (an exact model scores 0 there, while its plain EMD ratio stays well above 0)."""
    cells = {(r["env"], r["gamma"], r["model"]): r for r in summary}
    has_floor = any(r["model"] == floor for r in summary)
    extra = f" (EMD − floor) ÷ {reference} |" if has_floor else ""
    lines = [
        f"| env | γ | model | EMD | value MSE (rel.) | best / stop updates | train s | "
        f"EMD ÷ {reference} | value MSE ÷ {reference} | time ÷ {reference} | "
        f"energy ÷ {reference} |{extra}",
        "|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if has_floor else ""),
    ]
    for r in summary:
        ref = cells.get((r["env"], r["gamma"], reference))
        low = cells.get((r["env"], r["gamma"], floor))

        def ratio(key, r=r, ref=ref):
            return f"{r[key] / ref[key]:.2f}" if ref and ref[key] > 0 else "–"

        line = (
            f"| {r['env']} | {r['gamma']} | {r['model']} | {r['emd']:.3f} | "
            f"{r['value_mse']:.3g} ({r['value_rel']:.2g}) | "
            f"{int(r['train_steps'])} / {int(r['stop_steps'])} | {r['train_seconds']:.0f} | "
            f"{ratio('emd')} | {ratio('value_mse')} | {ratio('train_seconds')} | "
            f"{ratio('energy')} |"
        )
        if has_floor:
            above = _ratio(r["emd"] - low["emd"], ref["emd"] - low["emd"]) if low and ref else None
            line += f" {above:.2f} |" if above is not None and above == above else " – |"
        lines.append(line)
    return "\n".join(lines) + "\n"
