"""The discount a γ-model's values behave as if they had: is its error a short horizon?

A γ-model trained by generative TD whose bootstrapping has not propagated far enough predicts
a future that is too near: its occupancy is closer to μ(·|s, a; γ') for some γ' < γ. For a
policy whose near future is worse than its far future (Pendulum's swing-up, Reacher's
approach) that reads as a pessimistic value. This script reads a quality benchmark's
``metrics.csv`` (its per-start values V̂ at the trained γ), simulates the same starts'
ground truth at a grid of discounts γ' (cached like the benchmark's), and compares the mean
rewards r̄ = (1 − γ) V̂ with the Monte-Carlo r̄(γ') = E_{μ(γ')}[r_π]:

    γ_eff = argmin_{γ'} mean over starts of (r̄_model − r̄_MC(γ'))²

written per model to ``horizon.csv`` with the whole curve (``rbar_mse`` at every γ'). γ_eff = γ
says the error is not a horizon error; γ_eff < γ says the values are those of a shorter one.

    python -m benchmarks.prediction.horizon \\
        --metrics docs/results/archive/prediction_converged/round4/metrics.csv --out results/prediction/horizon

The defaults are the converged protocol's (its envs, γ = 0.99, 32 starts, 512 samples, the
cached policies). ``--smoke``: the metrics come from the quality benchmark's smoke protocol (its
tiny policy; pass that run's ``--policy-dir``, ``--cache``, ``--starts``, ``--samples`` and
``--policy-frames``).
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "False")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks import ROOT  # noqa: E402
from benchmarks.common.csvio import write_csv  # noqa: E402
from benchmarks.common.meta import write_meta  # noqa: E402
from benchmarks.prediction.truth import (  # noqa: E402
    ground_truth,
    load_policy,
    prediction_reward,
    reward_pi,
    start_order,
)


def effective_gamma(rbar_model: np.ndarray, rbar_mc: dict[float, np.ndarray]) -> tuple:
    """``(γ_eff, {γ': mean squared r̄ difference})`` over starts (arrays ``[K]``)."""
    mse = {g: float(np.mean((rbar_model - v) ** 2)) for g, v in rbar_mc.items()}
    return min(mse, key=mse.get), mse


def main(argv=None):
    # the defaults are the converged protocol's (docs/results/prediction.md: horizon.csv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--metrics", help="a quality benchmark's metrics.csv")
    parser.add_argument("--envs", default="pendulum,acrobot,reacher")
    parser.add_argument("--gamma", type=float, default=0.99, help="the models' trained γ")
    parser.add_argument("--grid", default="0.9,0.95,0.97,0.98,0.985,0.99")
    parser.add_argument("--starts", type=int, default=32, help="as the metrics' run")
    parser.add_argument("--samples", type=int, default=512)
    parser.add_argument("--policy-frames", type=int, default=6000)
    parser.add_argument("--policy-dir", default=str(ROOT / "benchmarks/cache/policies/{env}"))
    parser.add_argument("--cache", default=str(ROOT / "benchmarks/cache/ground_truth"))
    parser.add_argument("--seed", type=int, default=0, help="as the metrics' run")
    parser.add_argument("--out", default=str(ROOT / "results" / "prediction" / "horizon"))
    parser.add_argument("--smoke", action="store_true", help="a smoke protocol run's metrics")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    grid = sorted(float(g) for g in args.grid.split(","))
    if args.gamma not in grid:
        raise SystemExit(f"--grid {args.grid} must contain the trained --gamma {args.gamma}")
    with open(args.metrics) as f:
        rows = [r for r in csv.DictReader(f) if float(r["gamma"]) == args.gamma]
    out_rows = []
    for env in args.envs.split(","):
        env_rows = [r for r in rows if r["env"] == env]
        if not env_rows:
            raise SystemExit(f"{args.metrics} has no rows for env {env!r} at γ = {args.gamma}")
        policy_dir = Path(args.policy_dir.format(env=env))
        actor, data, policy_id = load_policy(env, policy_dir, args.policy_frames, args.smoke)
        idx = start_order(data, args.seed)
        obs, act = data["observation"][idx[: args.starts]], data["action"][idx[: args.starts]]
        reward = prediction_reward(env)
        rbar_mc = {}
        for g in grid:
            truth = ground_truth(env, actor, policy_id, obs, act, g, args.samples, Path(args.cache))
            torch.manual_seed(args.seed)
            x = torch.as_tensor(truth, dtype=torch.float32)
            rbar_mc[g] = reward_pi(reward, actor, x).mean(1).numpy()
        # the metrics' own Monte-Carlo values at γ are this grid point's, or these are other starts
        mc_at_gamma = {int(r["start"]): float(r["value_mc"]) * (1 - args.gamma) for r in env_rows}
        here = rbar_mc[args.gamma][sorted(mc_at_gamma)]
        there = np.array([mc_at_gamma[k] for k in sorted(mc_at_gamma)])
        if not np.allclose(here, there, rtol=1e-3, atol=1e-4):
            raise SystemExit(
                f"{env}: the Monte-Carlo values at γ = {args.gamma} differ from {args.metrics}'s "
                "(another policy, starts or seed): pass that run's --starts/--seed/--policy-dir"
            )
        for model in dict.fromkeys(r["model"] for r in env_rows):
            by_start = {int(r["start"]): r for r in env_rows if r["model"] == model}
            ks = sorted(by_start)
            rbar = np.array([float(by_start[k]["value_model"]) * (1 - args.gamma) for k in ks])
            g_eff, mse = effective_gamma(rbar, {g: v[ks] for g, v in rbar_mc.items()})
            out_rows.append(
                dict(env=env, model=model, gamma=args.gamma, gamma_eff=g_eff,
                     rbar_model=float(rbar.mean()), rbar_mc=float(rbar_mc[args.gamma][ks].mean()),
                     **{f"rbar_mse@{g}": v for g, v in mse.items()})
            )  # fmt: skip
            print(
                f"{env:9s} {model:22s} γ_eff {g_eff:<6} r̄ model {rbar.mean():8.4f}  "
                f"r̄ MC(γ') " + " ".join(f"{g}:{rbar_mc[g][ks].mean():.4f}" for g in grid),
                flush=True,
            )
    write_csv(Path(args.out) / "horizon.csv", out_rows)
    write_meta(Path(args.out), module="benchmarks.prediction.horizon", argv=argv, protocol=None,
               config=vars(args))  # fmt: skip


if __name__ == "__main__":
    main()
