"""Learning curves of γ-models at γ = 0.99, the stopping rules they choose between, and the
per-reward critics on the same axis of seconds.

For each env, the prediction benchmark's flow-matching field and spline flow train on the
policy's buffer with the ``converged`` protocol's schedule (γ = 0.5 for 2,500 updates, ramped to
0.99 by 5,000, target rate 0.05) but with no stopping rule, for ``--fm-steps`` and
``--flow-steps`` updates; every ``--eval-every`` updates the model is scored on

- the 32 *validation* starts: EMD against their Monte-Carlo samples, and the relative value
  MSE of a *validation* goal-reward family (goals drawn with ``--val-goal-seed``, disjoint from
  the held-out family) — what a stopping rule may read;
- the 32 *reported* starts: EMD, the env reward's value error, and the held-out goal rewards'
  (the reward transfer benchmark's family, ``--goal-seed``) — reported, never used to choose;

each with the model's own samples and with the same samples projected onto the data's support
(``_clamped``: :func:`~benchmarks.prediction.models.support_model`). The stopping rules of
:mod:`benchmarks.prediction.stopping` are then replayed on each curve (``rules.csv``): which
state each keeps, what it costs, and how good the kept state is on held-out rewards.

Critics: for each target rate of ``--critic-taus``, one fitted-Q critic per reward (the reward
transfer benchmark's, :mod:`benchmarks.transfer.critics`) for the env's reward and the 16
held-out ones, scored at ``--critic-points`` update counts; their seconds are charged as in
that benchmark (updates × the measured cost of one critic's update × 17 critics: the γ-model's
time shared by the critics, "equal total compute"), up to the flow-matching curve's seconds.

Outputs (``--out``): ``curves.csv``, ``critics.csv``, ``rules.csv``, ``rules.md``,
``curves.png``, ``meta.json``; each task's result under ``cells/`` (a killed run resumes).

    python -m benchmarks.prediction.curves                 # the study (hours on 2 cores)
    python -m benchmarks.prediction.curves --smoke         # tiny (tests)
    python -m benchmarks.prediction.curves --analyse-only  # tables and figure from --out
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
from benchmarks.prediction import quality  # noqa: E402
from benchmarks.prediction.cells import cell_inputs, fit_model, model_options  # noqa: E402
from benchmarks.prediction.models import support_model  # noqa: E402
from benchmarks.prediction.stopping import RULES, select  # noqa: E402
from benchmarks.transfer.cells import critic_setup  # noqa: E402
from benchmarks.transfer.critics import fit_q, seconds_per_update  # noqa: E402
from benchmarks.transfer.rewards import reward_family  # noqa: E402
from benchmarks.transfer.values import relative_mse, true_values  # noqa: E402
from torchrl_gamma.functional import earth_movers_distance  # noqa: E402

SPLITS = (("val", "val_"), ("test", ""))  # (metric prefix, cell_inputs prefix)
VARIANTS = ("", "_clamped")  # the model's samples, and the same projected onto the support


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.prediction.curves", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--smoke", action="store_true", help="tiny everything (tests)")
    parser.add_argument("--envs", default="pendulum,acrobot,reacher")
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--fm-model", default="fm_td2@w256x3m2")
    parser.add_argument("--flow-model", default="flow_mle")
    parser.add_argument("--fm-steps", type=int, default=30000)
    parser.add_argument("--flow-steps", type=int, default=10000)
    parser.add_argument("--cap", type=int, default=10000, help="the benchmark's update cap")
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--num-goals", type=int, default=16)
    parser.add_argument("--goal-seed", type=int, default=0, help="the held-out goals' seed")
    parser.add_argument("--val-goal-seed", type=int, default=1, help="the validation goals'")
    parser.add_argument("--critic-taus", default="0.005,0.05")
    parser.add_argument("--critic-points", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(ROOT / "results" / "prediction" / "curves"))
    parser.add_argument("--analyse-only", action="store_true")
    add_runner_arguments(parser)
    args = parser.parse_args(argv)
    if args.val_goal_seed == args.goal_seed:
        parser.error("--val-goal-seed must differ from --goal-seed (validation goals are not "
                     "the held-out ones)")  # fmt: skip
    if args.smoke:
        args.envs, args.fm_steps, args.flow_steps, args.cap = "pendulum", 12, 8, 8
        args.eval_every, args.num_goals, args.critic_points = 4, 3, 2
        args.critic_taus = "0.05"
    args.critic_tau_list = [float(t) for t in args.critic_taus.split(",")]
    return args


def prediction_args(args) -> argparse.Namespace:
    """The prediction benchmark's options (its policy, starts, ground truth and schedule):
    the ``converged`` protocol, or the smoke one with its policy and cache in ``--out``."""
    name = "smoke" if args.smoke else "converged"
    pargs = quality.parser_for(quality.protocol_of(["--protocol", name])).parse_args(
        ["--protocol", name]
    )
    pargs.converge, pargs.seed, pargs.eval_every = True, args.seed, args.eval_every
    pargs.curriculum_steps = args.cap // 4  # the capped run's schedule, whatever the length
    if pargs.tiny:
        pargs.policy_dir = str(Path(args.out, "policies", "{env}"))
        pargs.cache = str(Path(args.out, "ground_truth"))
    return pargs


def _families(env, args):
    return {
        "val": reward_family(env, args.num_goals, args.val_goal_seed),
        "test": reward_family(env, args.num_goals, args.goal_seed),
    }


def curve_evaluator(env, inputs, args):
    """``model -> metrics`` on both splits (under a forked RNG, so that evaluating does not
    change training): ``<split>_emd`` (mean over starts of the exact EMD of the model's samples
    to the Monte-Carlo ones), and of the model's samples and of the same samples projected
    onto the data's support (``_clamped``): ``<split>_goal_rel`` (median over the split's goal
    rewards of the relative MSE of Q), ``<split>_own_rel`` (the env reward's) and
    ``<split>_goal_level`` (median over goals of mean Q̂ / mean Q); ``emd`` (the validation
    EMD) is what the training loop requires."""
    actor, data, gamma, seed = inputs["actor"], inputs["data"], args.gamma, args.seed
    families = _families(env, args)
    truth_q = {
        split: true_values(families[split], actor, inputs[f"{p}obs"], inputs[f"{p}act"],
                           inputs[f"{p}truth"], gamma, seed)[0]
        for split, p in SPLITS
    }  # fmt: skip
    truth = {split: torch.as_tensor(inputs[f"{p}truth"]).double() for split, p in SPLITS}

    def evaluate(model) -> dict:
        out = {}
        projection = support_model(model, env, data)
        with torch.random.fork_rng(devices=[]), torch.no_grad():
            for split, p in SPLITS:
                obs, act, n = inputs[f"{p}obs"], inputs[f"{p}act"], truth[split].shape[1]
                torch.manual_seed(seed)
                raw = model.sample(obs, act, num_samples=n).transpose(0, 1)  # [S, N, D]
                pairs = zip(raw.double(), truth[split], strict=True)
                out[f"{split}_emd"] = float(
                    np.mean([earth_movers_distance(x, y) for x, y in pairs])
                )
                for suffix, samples in zip(VARIANTS, (raw, projection.project(raw)), strict=True):
                    q_hat = true_values(families[split], actor, obs, act, samples, gamma, seed)[0]
                    rel = relative_mse(q_hat, truth_q[split])
                    level = q_hat[:, 1:].mean(0) / truth_q[split][:, 1:].mean(0)
                    out.update({
                        f"{split}_goal_rel{suffix}": float(np.nanmedian(rel[1:])),
                        f"{split}_own_rel{suffix}": float(rel[0]),
                        f"{split}_goal_level{suffix}": float(level.median()),
                    })  # fmt: skip
        out["emd"] = out["val_emd"]
        return out

    return evaluate


def _cell(args, name) -> Path:
    return Path(args.out, "cells", f"{name}.json")


def curve_task(env, label, steps, pargs, args) -> dict:
    """A Ray task: one γ-model trained for ``steps`` updates with no stopping rule, its curve
    (:func:`curve_evaluator` every ``--eval-every``) written to ``cells/<env>_<label>.json``."""
    path = _cell(args, f"{env}_{label}")
    if (found := read_json(path)) is not None:
        return found
    torch.set_num_threads(1)
    options = model_options(pargs, label)
    options.steps = steps
    inputs = cell_inputs(env, args.gamma, pargs)
    _, curve, info = fit_model(env, args.gamma, options, inputs, curve_evaluator(env, inputs, args))
    result = dict(env=env, model=label, curve=curve, info=info)
    write_text_atomic(path, json.dumps(result, indent=1))
    return result


def critic_task(env, tau, seconds, pargs, args) -> dict:
    """A Ray task: 1 + K per-reward critics at target rate ``tau``, scored at
    ``--critic-points`` update counts up to ``seconds`` of charged time (17 critics × updates
    × one critic's measured cost per update), on the reported starts."""
    path = _cell(args, f"{env}_critics_tau{tau}")
    if (found := read_json(path)) is not None:
        return found
    torch.set_num_threads(1)
    # the reward transfer benchmark's critics: SAC's 256 x 256 network, batch 256, Adam 3e-4
    own = argparse.Namespace(num_goals=args.num_goals, goal_seed=args.goal_seed,
                             critic_hidden="256,256")  # fmt: skip
    inputs, rewards, columns, make = critic_setup(env, args.gamma, pargs, own)
    data, actor = inputs["data"], inputs["actor"]
    q = true_values(rewards, actor, inputs["obs"], inputs["act"], inputs["truth"], args.gamma,
                    args.seed)[0]  # fmt: skip
    width = columns.shape[-1]
    options = dict(batch_size=256, lr=3e-4, tau=tau)
    unit = seconds_per_update(lambda: make("separate", 1), actor, data, columns[:, :1],
                              args.gamma, **options)  # fmt: skip
    most = max(int(seconds / (width * unit)), args.critic_points)
    milestones = sorted(
        {int(most * (i + 1) / args.critic_points) for i in range(args.critic_points)}
    )
    torch.manual_seed(args.seed)
    critic = make("separate", width)
    starts = torch.cat([inputs["obs"], inputs["act"]], -1)
    scores, elapsed = fit_q(
        critic, actor, data, columns, args.gamma, milestones=milestones,
        evaluate=lambda c: relative_mse(c(starts), q).tolist(), seed=args.seed, **options,
    )  # fmt: skip
    points = [
        dict(updates_each=u, seconds=u * width * unit, wall_s=elapsed[u],
             goal_rel=float(np.nanmedian(scores[u][1:])), own_rel=float(scores[u][0]))
        for u in milestones
    ]  # fmt: skip
    result = dict(env=env, critic_tau=tau, seconds_per_update=unit, critics=width, points=points)
    write_text_atomic(path, json.dumps(result, indent=1))
    return result


def _call(fn, job):
    return fn(*job)


def run(args, pargs, envs, labels) -> None:
    """The tasks: ground truth, the curves, then the critics up to each env's longest curve."""
    steps = {args.fm_model: args.fm_steps, args.flow_model: args.flow_steps}
    t0 = time.perf_counter()
    with ray_session(workers=args.workers, address=args.address):
        for _ in run_tasks(_call, [(cell_inputs, (env, args.gamma, pargs)) for env in envs]):
            pass
        jobs = [(curve_task, (env, label, steps[label], pargs, args))
                for label in labels for env in envs]  # fmt: skip
        seconds = {}
        for (_, job), result in run_tasks(_call, jobs):
            env, label = job[:2]
            print(f"[{time.perf_counter() - t0:6.0f} s] curve {env} {label}", flush=True)
            if label == args.fm_model:
                seconds[env] = result["curve"][-1]["seconds"]
        jobs = [(critic_task, (env, tau, seconds[env], pargs, args))
                for env in envs for tau in args.critic_tau_list]  # fmt: skip
        for (_, job), _ in run_tasks(_call, jobs):
            print(f"[{time.perf_counter() - t0:6.0f} s] critics {job[0]} τ={job[1]}", flush=True)


def rule_rows(result, args) -> list[dict]:
    """``rules.csv``'s rows of one curve: every rule × variant × cap (the benchmark's cap and
    the curve's end), the kept state's held-out metrics and the training time to the stop."""
    curve, rows = result["curve"], []
    final = 2 * (args.cap // 4)
    caps = sorted({min(args.cap, curve[-1]["step"]), curve[-1]["step"]})
    for cap in caps:
        for suffix in VARIANTS:
            for rule in RULES:
                kept, stop = select(curve, rule, cap=cap, final_step=final, suffix=suffix)
                point = curve[kept]
                rows.append(dict(
                    env=result["env"], model=result["model"], rule=rule,
                    projection="support" if suffix else "none", cap=cap,
                    kept_step=point["step"], stop_step=curve[stop]["step"],
                    train_s=curve[stop]["seconds"],
                    val_emd=point["val_emd"], test_emd=point["test_emd"],
                    **{k: point[f"{k}{suffix}"] for k in (
                        "val_goal_rel", "test_goal_rel", "test_own_rel", "test_goal_level")},
                ))  # fmt: skip
    return rows


def rule_summary(rows, cap: int) -> list[dict]:
    """Per (rule, projection) at the update ``cap``, over the (env, model) curves: the median
    held-out goal error, the geometric mean of its ratio to the EMD plateau without the
    projection (the earlier rule), on how many curves it is the lowest of all, and the
    training seconds in all (what the rule costs)."""
    at = [r for r in rows if r["cap"] == cap]
    curves = sorted({(r["env"], r["model"]) for r in at})
    best = {c: min(r["test_goal_rel"] for r in at if (r["env"], r["model"]) == c) for c in curves}
    base = {(r["env"], r["model"]): r["test_goal_rel"] for r in at
            if r["rule"] == "emd_plateau" and r["projection"] == "none"}  # fmt: skip
    out = []
    for rule in RULES:
        for projection in ("none", "support"):
            mine = [r for r in at if r["rule"] == rule and r["projection"] == projection]
            ratios = [r["test_goal_rel"] / base[(r["env"], r["model"])] for r in mine]
            out.append(dict(
                rule=rule, projection=projection, cap=cap, curves=len(mine),
                median_test_goal_rel=float(np.median([r["test_goal_rel"] for r in mine])),
                ratio_to_emd_plateau=float(np.exp(np.mean(np.log(ratios)))),
                lowest_on=sum(r["test_goal_rel"] == best[(r["env"], r["model"])] for r in mine),
                train_s=float(sum(r["train_s"] for r in mine)),
            ))  # fmt: skip
    return out


def rules_markdown(rows) -> str:
    lines = [
        "| env | model | cap | projection | rule | kept / stop | train s | held-out goals | "
        "env reward | EMD | level |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['env']} | {r['model']} | {r['cap']} | {r['projection']} | {r['rule']} | "
            f"{r['kept_step']} / {r['stop_step']} | {r['train_s']:.0f} | "
            f"{r['test_goal_rel']:.3g} | {r['test_own_rel']:.3g} | {r['test_emd']:.3f} | "
            f"{r['test_goal_level']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def analyse(args, envs, labels) -> None:
    out = Path(args.out)
    curves, critics, rules = [], [], []
    for env in envs:
        for label in labels:
            if (result := read_json(_cell(args, f"{env}_{label}"))) is None:
                continue
            curves += [dict(env=env, model=label, **p) for p in result["curve"]]
            rules += rule_rows(result, args)
        for tau in args.critic_tau_list:
            if (result := read_json(_cell(args, f"{env}_critics_tau{tau}"))) is not None:
                critics += [dict(env=env, critic_tau=tau, **p) for p in result["points"]]
    if not curves:
        raise SystemExit(f"no curves under {out / 'cells'} yet")
    write_csv(out / "curves.csv", curves)
    write_csv(out / "rules.csv", rules)
    write_csv(
        out / "rule_summary.csv", rule_summary(rules, min(args.cap, max(r["cap"] for r in rules)))
    )
    (out / "rules.md").write_text(rules_markdown(rules))
    if critics:
        write_csv(out / "critics.csv", critics)
    from benchmarks.prediction.plots import plot_curves

    plot_curves(curves, critics, out / "curves.png")
    print(rules_markdown(rules))


def main(argv=None):
    args = parse_args(argv)
    envs, labels = args.envs.split(","), [args.fm_model, args.flow_model]
    pargs = prediction_args(args)
    if pargs.tiny:
        args.fm_model, args.flow_model = "fm_td2", "flow_mle"
        labels = [args.fm_model, args.flow_model]
    config = {k: v for k, v in vars(args).items() if k != "critic_tau_list"}
    write_meta(Path(args.out), module="benchmarks.prediction.curves", argv=argv, protocol=None,
               config=config)  # fmt: skip
    if not args.analyse_only:
        run(args, pargs, envs, labels)
    analyse(args, envs, labels)


if __name__ == "__main__":
    main()
