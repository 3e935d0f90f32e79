"""Acting on rewards nobody trained for: generalised policy improvement over γ-models, against
the best base policy, a random policy and SAC trained on each reward.

Base policies: the SAC recipe trained on N *training* goal rewards of the reward transfer
family (:mod:`benchmarks.transfer.goal_envs`, goals drawn with ``--train-goal-seed``: neither the
held-out seed 0 nor the validation seed 1), each for ``--frames`` frames, and for each a
flow-matching γ-model (the prediction benchmark's ``fm_td2@w256x3m2`` family) trained by
generative TD on its own replay buffer, without rewards, for ``--model-steps`` updates at
``--model-gamma``. Test: the reward transfer benchmark's 16 held-out goal rewards (seed 0),
never used for a choice. Per reward, the mean return (the episode's sum of that reward) over
``--episodes`` evaluation episodes (the same seeded starts for every method) of

- ``gpi``: :class:`torchrl_gamma.GPIPolicy` over the N (actor, γ-model) pairs with the reward's
  module, zero training on it (``--samples`` rollouts per candidate, ``--candidates`` sampled
  actions per policy besides its mode);
- ``gpi_states`` (``--variants states``): the same with each γ-model's samples kept on its
  buffer's support and the env's valid states
  (:func:`~benchmarks.prediction.models.support_model` with ``state=True``: Reacher's target
  held, its fingertip from the joint angles); ``gpi_modes``, ``gpi_states_modes``
  (``modes``, ``states_modes``): each policy's mode alone as its candidate;
- ``base_<i>``: each base policy alone (its mode); ``best_base``: the best of them per reward
  (an oracle choice: it needs every base policy's return on the new reward);
- ``random``: uniform random actions;
- ``sac_per_reward``: the SAC recipe trained on that reward for ``--frames`` frames.

Normalised return: (R − R_random) / (R_sac_per_reward − R_random). Every task writes one file
under ``--out`` (a killed run resumes); the SAC runs' checkpoints and the γ-model files stay
out of git. Outputs: ``table.csv`` (env, reward, method, return, normalized_return, episodes,
...), ``summary.csv`` (median and quartiles over the rewards, wins of GPI over the best base
policy), ``goals.csv`` (the base policies' and the held-out rewards' goals), ``per_reward.png``,
``meta.json``. Results: ``docs/results/gpi.md``.

    python -m benchmarks.transfer.gpi                  # Pendulum and Reacher (hours on 2 cores)
    python -m benchmarks.transfer.gpi --smoke          # tiny (tests)
    python -m benchmarks.transfer.gpi --analyse-only   # tables and figure from --out
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "False")  # target updates are GammaModelTrainer's

import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks import ROOT  # noqa: E402
from benchmarks.common.csvio import write_csv  # noqa: E402
from benchmarks.common.files import read_json, write_text_atomic  # noqa: E402
from benchmarks.common.meta import write_meta  # noqa: E402
from benchmarks.common.runner import add_runner_arguments, ray_session, run_tasks  # noqa: E402
from benchmarks.prediction.models import (  # noqa: E402
    FM_DEFAULTS,
    MODELS,
    support_model,
    train_gamma_model,
)
from benchmarks.prediction.truth import load_policy  # noqa: E402
from benchmarks.transfer.goal_envs import (  # noqa: E402
    goal_env_name,
    goal_reward_module,
    register_goal_env,
)
from benchmarks.transfer.rewards import goals_for  # noqa: E402
from torchrl_gamma import GPIPolicy  # noqa: E402

HELD_OUT_SEED = 0  # the reward transfer benchmark's held-out goals
VALIDATION_SEED = 1  # the prediction benchmark's validation goals
# --variants: the GPI variants' methods (modes: each policy's mode alone as its candidate)
VARIANTS = {"states": "gpi_states", "modes": "gpi_modes", "states_modes": "gpi_states_modes"}


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.transfer.gpi", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--smoke", action="store_true", help="tiny everything (tests)")
    parser.add_argument("--envs", default="pendulum,reacher")
    parser.add_argument("--num-base", type=int, default=4, help="base policies N")
    parser.add_argument("--train-goal-seed", type=int, default=2)
    parser.add_argument("--num-goals", type=int, default=16, help="held-out rewards")
    parser.add_argument("--frames", type=int, default=6000, help="SAC frames per policy")
    parser.add_argument("--model-gamma", type=float, default=0.95)
    parser.add_argument("--model-steps", type=int, default=6000, help="γ-model updates")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--max-steps", type=int, default=1000, help="steps per episode at most")
    parser.add_argument("--samples", type=int, default=4, help="γ-model rollouts per candidate")
    parser.add_argument("--candidates", type=int, default=4, help="sampled actions per policy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--variants", default="states,modes,states_modes",
        help=f"GPI variants besides gpi, comma list of {sorted(VARIANTS)} ('' for none)",
    )  # fmt: skip
    parser.add_argument("--out", default=str(ROOT / "docs" / "results" / "gpi"))
    parser.add_argument("--analyse-only", action="store_true")
    add_runner_arguments(parser)
    args = parser.parse_args(argv)
    if args.train_goal_seed in (HELD_OUT_SEED, VALIDATION_SEED):
        parser.error(
            f"--train-goal-seed {args.train_goal_seed} draws the held-out (0) or validation (1) "
            "goals; base policies must train on others"
        )
    if args.num_base < 1 or args.num_goals < 1 or args.episodes < 1:
        parser.error("--num-base, --num-goals and --episodes must be >= 1")
    unknown = set(filter(None, args.variants.split(","))) - set(VARIANTS)
    if unknown:
        parser.error(f"--variants: unknown {sorted(unknown)}; choose from {sorted(VARIANTS)}")
    args.tiny = args.smoke
    if args.smoke:
        args.envs, args.num_base, args.num_goals, args.frames = "pendulum", 2, 2, 300
        args.model_steps, args.episodes, args.samples, args.candidates = 20, 2, 2, 1
        args.max_steps = 20
    return args


def _record(args, *parts) -> Path:
    return Path(args.out, "records", *parts)


def _write(path: Path, value) -> None:
    write_text_atomic(path, json.dumps(value, indent=1))


def _policy(env, seed, index, num_goals, args):
    """``(actor, buffer, seconds)`` of the SAC recipe trained on goal ``index`` of ``seed``
    (trained on first use, its run directory under ``--out/runs``)."""
    name = register_goal_env(env, seed, index, num_goals)
    record = _record(args, f"{name}_sac.json")
    t0 = time.perf_counter()
    actor, data, _ = load_policy(env, Path(args.out, "runs", name), args.frames, args.tiny,
                                 env_name=name)  # fmt: skip
    if (found := read_json(record)) is None:
        found = dict(train_s=time.perf_counter() - t0, frames=args.frames)
        _write(record, found)
    return actor, data, found["train_s"]


def train_policy(env, seed, index, num_goals, args) -> dict:
    """A Ray task: one SAC policy on a goal reward (a base policy, or a per-reward reference)."""
    torch.set_num_threads(1)
    return dict(train_s=_policy(env, seed, index, num_goals, args)[2])


def _model_path(env, index, args) -> Path:
    return Path(args.out, "models", f"{env}_base{index}.pt")


def train_model(env, index, args) -> dict:
    """A Ray task: base policy ``index``'s γ-model, trained on its buffer without rewards."""
    record = _record(args, f"{env}_base{index}_model.json")
    if (found := read_json(record)) is not None and _model_path(env, index, args).exists():
        return found
    torch.set_num_threads(1)
    actor, data, _ = _policy(env, args.train_goal_seed, index, args.num_base, args)
    spec = MODELS["fm_td2"]
    hidden = (16,) if args.tiny else (256, 256, 256)
    model, _, info = train_gamma_model(
        spec, data["observation"].shape[-1], data["action"].shape[-1], data, actor,
        args.model_gamma, args.model_steps, hidden, args.seed, 0.05,
        fm_options=dict(FM_DEFAULTS, num_steps=2),
    )  # fmt: skip
    path = _model_path(env, index, args)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model, path)
    found = dict(train_s=info["seconds"], steps=info["steps"])
    _write(record, found)
    return found


def _episodes(env_name, policy, episodes, seed, max_steps):
    """Returns ``[episodes]`` (sums of the env's reward) and seconds per environment step of
    ``episodes`` batched episodes from seeded starts, at most ``max_steps`` steps each
    (``policy=None``: uniform random actions). The envs here end only by their time limit,
    all at the same step, so one rollout to the first end is one whole episode per env."""
    from torchrl.envs import SerialEnv
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_gamma.envs import make_env

    env = SerialEnv(episodes, lambda: make_env(env_name))
    env.set_seed(seed)
    t0 = time.perf_counter()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(max_steps, policy)  # to the first end: every episode ends together
    seconds = time.perf_counter() - t0
    env.close()
    returns = td["next", "reward"].sum(-2).reshape(episodes)
    return returns.tolist(), seconds / td.shape[-1]


def methods(args) -> list[str]:
    variants = [VARIANTS[v] for v in filter(None, args.variants.split(","))]
    return ["gpi", *variants, "random", "sac_per_reward",
            *(f"base_{i}" for i in range(args.num_base))]  # fmt: skip


def evaluate(env, index, args) -> dict:
    """A Ray task: every method's returns on held-out reward ``index`` (the same seeded
    starts for each), ``{method: {returns, step_s}}``."""
    record = _record(args, f"{env}_r{index}.json")
    found = read_json(record) or {}
    missing = [m for m in methods(args) if m not in found]
    if not missing:
        return found
    torch.set_num_threads(1)
    name = register_goal_env(env, HELD_OUT_SEED, index, args.num_goals)
    trained = [_policy(env, args.train_goal_seed, i, args.num_base, args)
               for i in range(args.num_base)]  # fmt: skip
    bases = [actor for actor, _, _ in trained]
    models = [torch.load(_model_path(env, i, args), weights_only=False).eval()
              for i in range(args.num_base)]  # fmt: skip
    goal = goals_for(env, args.num_goals, HELD_OUT_SEED)[index]

    def gpi(gamma_models, candidates=args.candidates):
        return GPIPolicy(
            list(zip(bases, gamma_models, strict=True)), goal_reward_module(env, goal),
            model_gamma=args.model_gamma, num_samples=args.samples,
            num_candidates=candidates,
        )  # fmt: skip

    def on_states():
        return [support_model(m, env, data, state=True)
                for m, (_, data, _) in zip(models, trained, strict=True)]  # fmt: skip

    makers = {
        "gpi": lambda: gpi(models),
        "gpi_states": lambda: gpi(on_states()),
        "gpi_modes": lambda: gpi(models, candidates=0),
        "gpi_states_modes": lambda: gpi(on_states(), candidates=0),
        "random": lambda: None,
        "sac_per_reward": lambda: _policy(env, HELD_OUT_SEED, index, args.num_goals, args)[0],
        **{f"base_{i}": (lambda a=actor: a) for i, actor in enumerate(bases)},
    }  # fmt: skip
    policies = {m: makers[m]() for m in missing}
    for method, policy in policies.items():
        torch.manual_seed(args.seed)
        returns, step_s = _episodes(name, policy, args.episodes, args.seed + 100 * index,
                                    args.max_steps)  # fmt: skip
        found[method] = dict(returns=returns, step_s=step_s)
    _write(record, found)
    return found


def _call(fn, job):
    return fn(*job)


def run(args, envs) -> None:
    t0 = time.perf_counter()
    with ray_session(workers=args.workers, address=args.address):
        jobs = [(train_policy, (env, args.train_goal_seed, i, args.num_base, args))
                for env in envs for i in range(args.num_base)]  # fmt: skip
        for (_, job), _ in run_tasks(_call, jobs):
            print(f"[{time.perf_counter() - t0:6.0f} s] base policy {job[:3]}", flush=True)
        jobs = [(train_model, (env, i, args)) for env in envs for i in range(args.num_base)]
        jobs += [(train_policy, (env, HELD_OUT_SEED, k, args.num_goals, args))
                 for env in envs for k in range(args.num_goals)]  # fmt: skip
        for (fn, job), _ in run_tasks(_call, jobs):
            what = job[:2] if fn is train_model else job[:3]
            print(f"[{time.perf_counter() - t0:6.0f} s] {fn.__name__} {what}", flush=True)
        jobs = [(evaluate, (env, k, args)) for env in envs for k in range(args.num_goals)]
        for (_, job), _ in run_tasks(_call, jobs):
            print(f"[{time.perf_counter() - t0:6.0f} s] evaluate {job[:2]}", flush=True)


def table_rows(args, envs) -> list[dict]:
    """One row per (env, reward, method) from the records, ``best_base`` added; rows of a
    reward are left out until its random and per-reward SAC returns exist."""
    rows = []
    for env in envs:
        held_out = goals_for(env, args.num_goals, HELD_OUT_SEED)
        base_s = [
            read_json(_record(args, f"{env}_base{i}_model.json")) for i in range(args.num_base)
        ]
        sac_s = [read_json(_record(args, f"{goal_env_name(env, args.train_goal_seed, i)}_sac.json"))
                 for i in range(args.num_base)]  # fmt: skip
        for k in range(args.num_goals):
            if (found := read_json(_record(args, f"{env}_r{k}.json"))) is None:
                continue
            low = float(np.mean(found["random"]["returns"]))
            high = float(np.mean(found["sac_per_reward"]["returns"]))
            bases = {m: v for m, v in found.items() if m.startswith("base_")}
            best = max(bases, key=lambda m: np.mean(bases[m]["returns"]))
            found["best_base"] = dict(bases[best], best=best)
            for method, value in found.items():
                ret = float(np.mean(value["returns"]))
                # undefined where per-reward SAC does not beat random (no scale to normalise by)
                row = dict(env=env, reward=k, method=method, **{"return": ret},
                           normalized_return=(ret - low) / (high - low) if high > low else np.nan,
                           episodes=len(value["returns"]), step_ms=1e3 * value["step_s"],
                           goal_x=float(held_out[k, 0]), goal_y=float(held_out[k, 1]))  # fmt: skip
                if method.startswith("gpi"):
                    row.update(train_frames=args.num_base * args.frames,
                               train_s=sum(r["train_s"] for r in base_s + sac_s if r))  # fmt: skip
                if method == "sac_per_reward":
                    rec = read_json(
                        _record(args, f"{goal_env_name(env, HELD_OUT_SEED, k)}_sac.json")
                    )
                    row.update(train_frames=args.frames, train_s=rec["train_s"] if rec else np.nan)
                if method == "best_base":
                    row["best"] = value["best"]
                rows.append(row)
    return rows


def goal_rows(args, envs) -> list[dict]:
    """``goals.csv``: every goal of the run, the base policies' (``train``, seed
    ``--train-goal-seed``) and the held-out rewards' (``held_out``, seed 0)."""
    rows = []
    for env in envs:
        for split, seed, n in (("train", args.train_goal_seed, args.num_base),
                               ("held_out", HELD_OUT_SEED, args.num_goals)):  # fmt: skip
            rows += [dict(env=env, split=split, index=i, x=float(g[0]), y=float(g[1]))
                     for i, g in enumerate(goals_for(env, n, seed))]  # fmt: skip
    return rows


def summary_rows(rows) -> list[dict]:
    out = []
    for env in dict.fromkeys(r["env"] for r in rows):
        by = {}
        for r in rows:
            if r["env"] == env:
                by.setdefault(r["method"], {})[r["reward"]] = r
        for method, per in by.items():
            values = np.array([r["normalized_return"] for r in per.values()], dtype=float)
            lo, med, hi = (
                np.nanpercentile(values, [25, 50, 75])
                if np.isfinite(values).any()
                else [np.nan] * 3
            )
            row = dict(env=env, method=method, rewards=len(per), median_normalized=med,
                       iqr_lo=lo, iqr_hi=hi, undefined=int((~np.isfinite(values)).sum()))  # fmt: skip
            if method.startswith("gpi") and "best_base" in by:
                common = [k for k in per if k in by["best_base"]]
                row["wins_over_best_base"] = sum(
                    per[k]["return"] >= by["best_base"][k]["return"] for k in common
                )
                row["step_ms"] = float(np.mean([r["step_ms"] for r in per.values()]))
            out.append(row)
    return out


def plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["env"] for r in rows))
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.2), squeeze=False)
    for ax, env in zip(axes[0], envs, strict=True):
        shown = [m for m in ("gpi", "gpi_states", "gpi_states_modes", "best_base", "sac_per_reward")
                 if any(r["method"] == m for r in rows)]  # fmt: skip
        width = 0.8 / len(shown)
        for i, method in enumerate(shown):
            pts = [r for r in rows if r["env"] == env and r["method"] == method]
            ax.bar([r["reward"] + (i - (len(shown) - 1) / 2) * width for r in pts],
                   [r["normalized_return"] for r in pts], width=width, label=method)  # fmt: skip
        ax.axhline(0.0, color="gray", lw=0.8)
        ax.set(title=env, xlabel="held-out reward", ylabel="normalised return")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    args = parse_args(argv)
    envs = args.envs.split(",")
    write_meta(Path(args.out), module="benchmarks.transfer.gpi", argv=argv, protocol=None,
               config=vars(args))  # fmt: skip
    if not args.analyse_only:
        run(args, envs)
    rows = table_rows(args, envs)
    if not rows:
        raise SystemExit(f"no finished rewards under {args.out} yet")
    summary = summary_rows(rows)
    write_csv(Path(args.out, "table.csv"), rows)
    write_csv(Path(args.out, "summary.csv"), summary)
    write_csv(Path(args.out, "goals.csv"), goal_rows(args, envs))
    plot(rows, Path(args.out, "per_reward.png"))
    for s in summary:
        print(f"{s['env']:9s} {s['method']:15s} median normalised return "
              f"{s['median_normalized']:6.2f} [{s['iqr_lo']:.2f}, {s['iqr_hi']:.2f}]"
              + (f"  ≥ best base on {s['wins_over_best_base']}/{s['rewards']}"
                 if "wins_over_best_base" in s else ""))  # fmt: skip


if __name__ == "__main__":
    main()
