"""Prediction quality of γ-models against Monte-Carlo ground truth (the paper's Figs. 3, 4, 6).

For a policy trained by the SAC recipe (trained here once and cached, or any recipe checkpoint
via ``--policy-dir``), γ-models are trained by generative TD on that run's replay buffer
(a' ~ π(s'), the fixed final policy) and compared, for K start pairs (s, a) drawn from the
buffer, with exact samples of μ(·|s, a; γ) from the simulator
(:func:`torchrl_gamma.validation.monte_carlo_occupancy`, cached on disk by env, policy, γ).

Metrics per start, averaged over starts in ``summary.csv``:

- ``emd``: exact earth mover's distance (W1, Euclidean cost on observations, optimal assignment)
  between N model samples and N ground-truth samples — the metric of the γ-model literature
  (Temporal Difference Flows reports it the same way). ``energy`` (squared energy distance, an
  unbiased estimator) and ``sw2`` (sliced W2) are reported beside it.
- ``nll``: −mean log μ(s_e | s, a) of the ground-truth samples (models with a density only).
- ``value_mse``: squared error of V(s, a) = (1-γ)^{-1} E_μ[r_π(s_e)] against the same formula on
  ground-truth samples (r_π(x) = r(x, a~π(x)), departure rewards; Q(s, a) = r(s, a) + γ V).
  ``value_rel`` divides it by the variance of the true values over the starts (the scale of V
  grows as (1-γ)^{-1}, so raw MSEs are not comparable across γ; 1 means no better than one
  constant value for every start).

Plots: ``samples_<env>.png`` (model samples over ground truth for 3 starts, per model and γ, in
the two most telling coordinates), ``value_map_pendulum.png`` (Q over (θ, θ̇) from each γ-model
beside Monte-Carlo returns, at the largest γ), ``metrics_vs_gamma.png``.

Any :class:`~torchrl_gamma.GammaModelModule` is compared by the same code: add a
:class:`ModelSpec` to :data:`MODELS` (or call :func:`evaluate_gamma_model` on a trained one), or
``--load name=path.pt`` evaluates a ``torch.save``'d module without training it.

Training budget: ``--steps`` 1,500 updates per model with a target-network rate ``--tau`` 0.05
(ten times the paper's 0.005). Generative TD converges like fitted value iteration: each
1/τ updates apply the Bellman operator about once, contracting the error by γ, so τ = 0.005 needs
~200·ln(10)/ln(1/γ) ≈ 4,400 updates at γ = 0.9 (44,000 at 0.99) for a tenth of the initial
error. Measured on Pendulum at γ = 0.9 and 1,500 updates: τ = 0.005 gave EMD 1.34 / value MSE
572 (flow, mle) and 1.35 / 442 (flow matching); τ = 0.05 gave 0.97 / 61 and 1.00 / 25.

Convergence (``--converge``, issue 15): ``--steps`` becomes the most updates; every
``--eval-every`` updates the model is evaluated on ``--val-starts`` *validation* starts (their
own cached ground truth, disjoint from the reported starts), training stops when the monitored
validation metric (``--monitor`` emd | value_rel) has not improved by ``--min-rel`` for
``--patience`` evaluations counted from the first one at the final γ, and the best validation
model is kept (``_convergence.py``). ``curves.csv`` and ``convergence.png`` hold the validation
curves against updates and training seconds (evaluation time excluded); ``summary_detail.md``
(every run) adds the updates, the training time and the ratios to the spline flow's. Knobs kept as options:
``--tau-end`` (target rate annealed geometrically from ``--tau``), ``--curriculum-steps``
(discount curriculum), ``--fm-hidden``/``--fm-steps``/``--fm-method``/``--fm-frequencies``
(flow matching's field width/depth, integration steps and method, time features; measured
at γ = 0.99 on 32 starts, ``--fm-hidden 512,512,512`` moved it most: Pendulum EMD 1.74 → 0.64,
value MSE 7.9e4 → 733, at 4.3× the training time — README, issue 15's third round; a 256 × 3
field with ``--fm-steps 2`` is better than with 8 and cheaper per update than the spline
flow — the fourth round). ``--floor`` scores a second exact sample set of the reported starts
as the model ``monte_carlo`` (each metric's sampling floor); ``summary.csv`` also has
``spread`` (median over starts of tr Cov(model samples) / tr Cov(truth)), ``spread_d<i>``
(the same for coordinate i's variance), ``w1_d<i>`` (coordinate i's 1-D W1) and ``value_bias``
(mean V̂ − V). Beside this script: ``prediction_cost.py`` (ms per update of each model, side
by side, and the time ratios they imply) and ``prediction_horizon.py`` (the discount a
model's values behave as).
``--save-models`` writes each trained module (loads into ``GammaMVEEstimator`` or ``--load``).
``--tag @wide`` renames a run's models (``fm_td2@wide``), so that runs of one family with
different options ``--merge`` into one table; ``--merge`` also joins the validation curves
(the ``curves.csv`` beside each merged metrics.csv) into this run's curves.csv and figure.
Reacher's value metric uses Reacher's own reward formula as a reward of the state
(:func:`_prediction_truth.prediction_reward`).

    python benchmarks/prediction.py                  # Pendulum + Acrobot, 4 γ, 3 models
    python benchmarks/prediction.py --envs pendulum,acrobot,reacher --gammas 0.99 \
        --models flow_mle,gan,fm_td2 --steps 10000 --converge --save-models   # converged
    python benchmarks/prediction.py --envs pendulum --gammas 0.99 --models flow_mle --steps 8000
    python benchmarks/prediction.py --smoke          # tiny (CI)
    python benchmarks/prediction.py --address auto   # one Ray task per model, on a cluster
    python benchmarks/prediction.py --models "" --merge a/metrics.csv --merge b/metrics.csv --out c
    python benchmarks/prediction.py --models fm_td2 --fm-hidden 512,512,512 --tag @wide \
        --merge a/metrics.csv --out d   # a variant beside an earlier run's models

Split by concern: ``_prediction_truth.py`` (the policy, Monte-Carlo ground truth and its cache),
``_prediction_models.py`` (model families, training), ``_prediction_metrics.py`` (per-start
metrics, value map, summaries), ``_prediction_plots.py`` (figures); this file holds the Ray
tasks and the command line.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "False")  # target updates are GammaModelTrainer's

import torch  # noqa: E402

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(BENCH))
from _convergence import Plateau  # noqa: E402
from _csvio import write_csv  # noqa: E402
from _prediction_metrics import (  # noqa: E402
    convergence_markdown,
    evaluate_gamma_model,
    mean_metrics,
    merge_curves,
    merge_rows,
    summarise,
    summary_markdown,
    value_map,
)
from _prediction_models import MODELS, is_flow_matching, train_gamma_model  # noqa: E402
from _prediction_plots import (  # noqa: E402
    PLOT_COORDS,
    plot_convergence,
    plot_metrics,
    plot_samples,
    plot_value_map,
)
from _prediction_truth import (  # noqa: E402
    FLOOR_MODEL,
    FLOOR_SEED,
    EmpiricalOccupancy,
    ground_truth,
    load_policy,
    prediction_reward,
    start_order,
)
from _runner import add_runner_arguments, ray_session, run_tasks  # noqa: E402


# ---------------------------------------------------------------------------------- cells
def cell_inputs(env, gamma, args) -> dict:
    """What every model of one (env, γ) cell is evaluated on: the policy and its buffer, the
    start pairs and their Monte-Carlo ground truth (simulated on the first call, then read
    from the cache; :func:`prepare_cell` makes that first call, and the value map's), and
    with ``--converge`` the validation starts (disjoint from the reported ones) and theirs."""
    torch.set_num_threads(1)
    actor, data, policy_id = load_policy(env, policy_dir(args, env), args.policy_frames, args.smoke)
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
    :class:`~_prediction_truth.EmpiricalOccupancy`)."""
    inputs = cell_inputs(env, gamma, args)
    actor, obs, act = inputs["actor"], inputs["obs"], inputs["act"]
    second = ground_truth(
        env,
        actor,
        inputs["policy_id"],
        obs,
        act,
        gamma,
        args.samples,
        Path(args.cache),
        seed=FLOOR_SEED,
    )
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


def _map_args(args):
    return args.grid, args.map_samples, args.map_rollouts, Path(args.cache)


def validation_metrics(inputs, reward, gamma, seed) -> Callable:
    """``model -> {emd, value_mse, value_rel}`` on the cell's validation starts (the
    convergence curve; under a forked RNG, so evaluating does not change training)."""

    def evaluate(model) -> dict:
        with torch.random.fork_rng(devices=[]):
            rows, _ = evaluate_gamma_model(
                model, inputs["val_obs"], inputs["val_act"], inputs["val_truth"], reward,
                inputs["actor"], gamma, seed=seed,
            )  # fmt: skip
        return mean_metrics(rows)

    return evaluate


def fm_options(args) -> dict:
    return dict(num_steps=args.fm_steps, method=args.fm_method, num_frequencies=args.fm_frequencies)


def model_path(args, env, gamma, name) -> Path:
    return Path(args.out) / "models" / f"{env}_g{gamma}_{name}{args.tag}.pt"


def run_model(env, gamma, name, args, loaded) -> dict:
    """A Ray task: train (or load) one γ-model at one (env, γ) and evaluate it on the cell's
    cached ground truth; returns its per-start rows, samples, value map (Pendulum) and, with
    ``--converge``, its validation curve. ``--save-models`` writes the trained module."""
    inputs = cell_inputs(env, gamma, args)
    actor, data, obs, act = (inputs[k] for k in ("actor", "data", "obs", "act"))
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    reward = prediction_reward(env)
    curve, info = [], dict(steps=0, best_step=0, seconds=0.0)
    if name in loaded:
        model = torch.load(loaded[name], weights_only=False)
    else:
        spec = MODELS[name]
        hidden = (16,) if args.smoke else spec.hidden_sizes
        if is_flow_matching(spec) and args.fm_hidden and not args.smoke:
            hidden = tuple(int(h) for h in args.fm_hidden.split(","))
        converge = {}
        if args.converge:
            converge = dict(
                evaluate=validation_metrics(inputs, reward, gamma, args.seed),
                eval_every=args.eval_every,
                rule=Plateau(patience=args.patience, min_rel=args.min_rel),
                monitor=args.monitor,
            )
        model, curve, info = train_gamma_model(
            spec, obs_dim, act_dim, data, actor, gamma, args.steps, hidden, args.seed, args.tau,
            fm_options=fm_options(args), curriculum_steps=args.curriculum_steps,
            tau_end=args.tau_end, **converge,
        )  # fmt: skip
        if args.save_models:
            path = model_path(args, env, gamma, name)
            path.parent.mkdir(parents=True, exist_ok=True)
            torch.save(model, path)
    model.eval()
    per_start, samples = evaluate_gamma_model(
        model, obs, act, inputs["truth"], reward, actor, gamma, seed=args.seed
    )
    label = name + args.tag
    for r in per_start:
        r.update(
            env=env, gamma=gamma, model=label, train_steps=info["best_step"],
            train_seconds=info["seconds"], stop_steps=info["steps"],
        )  # fmt: skip
    for point in curve:
        point.update(env=env, gamma=gamma, model=label)
    means = mean_metrics(per_start)
    print(
        f"  {env:9s} γ={gamma:<5} {label:13s} EMD {means['emd']:7.3f}  "
        f"value MSE {means['value_mse']:10.3f}  "
        f"train {info['seconds']:5.0f} s, {info['steps']} updates (best {info['best_step']})",
        flush=True,
    )
    out = dict(
        rows=per_start, samples=samples, truth=inputs["truth"][:3], obs=obs[:3].numpy(),
        curve=curve,
    )  # fmt: skip
    if has_value_map(env, gamma, args):
        out["value_map"] = value_map(env, [(label, model)], actor, reward, gamma, *_map_args(args))
    return out


def merge_cells(jobs, results: dict, models, tag="") -> dict:
    """Per (env, γ): the models' rows, samples and value maps together, in ``models`` order
    (samples under the models' output names, ``name + tag``)."""
    cells = {}
    for job in jobs:
        parts = [results[(*job, name)] for name in models]
        cell = dict(
            rows=[r for p in parts for r in p["rows"]],
            samples={name + tag: p["samples"] for name, p in zip(models, parts, strict=True)},
            truth=parts[0]["truth"],
            obs=parts[0]["obs"],
        )
        if "value_map" in parts[0]:
            th, thd, maps = parts[0]["value_map"]
            for p in parts[1:]:
                maps.update(p["value_map"][2])
            cell["value_map"] = (th, thd, maps)
        cells[job] = cell
    return cells


def policy_dir(args, env) -> Path:
    return Path(args.policy_dir.format(env=env))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="pendulum,acrobot")
    parser.add_argument("--gammas", default="0.5,0.9,0.95,0.99")
    parser.add_argument("--models", default="flow_density,flow_mle,gan")
    parser.add_argument("--load", action="append", default=[], help="name=path.pt (no training)")
    parser.add_argument("--steps", type=int, default=1500, help="γ-model updates per model")
    parser.add_argument(
        "--tau",
        type=float,
        default=0.05,
        help="target network Polyak rate (the paper's 0.005 needs far more than --steps updates "
        "for the TD fixed point to propagate at γ ≥ 0.9)",
    )
    parser.add_argument(
        "--tau-end",
        type=float,
        default=None,
        help="anneal the target rate geometrically from --tau to this over --steps (fast early, "
        "slow late); default: constant --tau",
    )
    parser.add_argument(
        "--curriculum-steps",
        type=int,
        default=None,
        help="discount curriculum: γ held at min(0.5, γ) for this many updates, then ramped to γ "
        "over as many (default --steps // 4)",
    )
    conv = parser.add_argument_group("convergence (--converge: --steps is the most updates)")
    conv.add_argument(
        "--converge",
        action="store_true",
        help="evaluate every --eval-every updates on validation starts, stop when --monitor has "
        "not improved by --min-rel for --patience evaluations (counted once γ is reached), "
        "keep the best validation model; writes curves.csv and convergence.png",
    )
    conv.add_argument("--eval-every", type=int, default=500)
    conv.add_argument("--patience", type=int, default=4)
    conv.add_argument("--min-rel", type=float, default=0.02, help="relative improvement needed")
    conv.add_argument("--monitor", choices=("emd", "value_rel"), default="emd")
    conv.add_argument("--val-starts", type=int, default=8, help="validation start pairs")
    fm = parser.add_argument_group("flow matching (fm_* models)")
    fm.add_argument("--fm-hidden", default="", help="field MLP widths, e.g. 512,512,512")
    fm.add_argument("--fm-steps", type=int, default=8, help="integration steps")
    fm.add_argument("--fm-method", choices=("euler", "midpoint"), default="midpoint")
    fm.add_argument("--fm-frequencies", type=int, default=4, help="time Fourier features")
    parser.add_argument(
        "--save-models",
        action="store_true",
        help="torch.save every trained γ-model to <out>/models/<env>_g<γ>_<model>.pt (loads "
        "into GammaMVEEstimator, or back here with --load)",
    )
    parser.add_argument("--starts", type=int, default=8, help="start pairs (s, a)")
    parser.add_argument("--samples", type=int, default=512, help="samples per start")
    parser.add_argument("--grid", type=int, default=15, help="value map grid per axis")
    parser.add_argument("--map-samples", type=int, default=128)
    parser.add_argument("--map-rollouts", type=int, default=8)
    parser.add_argument("--policy-frames", type=int, default=6000)
    parser.add_argument("--policy-dir", default=str(ROOT / "benchmarks/cache/policies/{env}"))
    parser.add_argument("--cache", default=str(ROOT / "benchmarks/cache/ground_truth"))
    parser.add_argument("--out", default=str(ROOT / "results" / "prediction"))
    parser.add_argument(
        "--merge",
        action="append",
        default=[],
        help="metrics.csv of an earlier run on the same policy and starts (repeatable): its "
        "models join the summary and metric plots (checked: same Monte-Carlo values per start); "
        "with --models '' the runs are only merged",
    )
    parser.add_argument(
        "--tag",
        default="",
        help="appended to every model's name in the outputs and saved files (e.g. "
        "'@wide'), so that runs of one model with different options --merge side by side",
    )
    parser.add_argument(
        "--floor",
        action="store_true",
        help=f"also score a second, independent Monte-Carlo sample set of the reported starts "
        f"as the model {FLOOR_MODEL!r}: each metric's sampling floor (two exact 512-sample sets "
        "are an EMD > 0 apart, more so in more dimensions); summary_detail.md then adds the "
        "EMD above that floor as a ratio to the spline flow's",
    )
    add_runner_arguments(parser)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.smoke:
        args.envs, args.gammas = "pendulum", "0.5,0.9"
        if args.models == parser.get_default("models"):
            args.models = "flow_mle,gan"
        args.steps, args.starts, args.samples, args.policy_frames = 10, 2, 32, 300
        args.grid, args.map_samples, args.map_rollouts = 3, 8, 2
        args.val_starts, args.eval_every = 2, 4
        args.policy_dir = str(Path(args.out) / "policies" / "{env}")  # never the real cache
        args.cache = str(Path(args.out) / "ground_truth")
    envs = args.envs.split(",")
    args.gamma_list = [float(g) for g in args.gammas.split(",")]
    if not re.fullmatch(r"[A-Za-z0-9_.@+-]*", args.tag):
        raise SystemExit(
            f"--tag {args.tag!r}: use letters, digits and _ . @ + - only (it becomes part of "
            "file names), e.g. --tag @wide"
        )
    loaded = dict(item.split("=", 1) for item in args.load)
    models = [m for m in args.models.split(",") if m] + list(loaded)
    for name in models:
        if name not in MODELS and name not in loaded:
            raise SystemExit(f"unknown model {name!r}; choose from {sorted(MODELS)} or --load")
    for env in envs:
        if env not in PLOT_COORDS:
            raise SystemExit(f"env {env!r} not supported here; choose from {sorted(PLOT_COORDS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cells_wanted = models or args.floor
    jobs = [(env, gamma) for env in envs for gamma in args.gamma_list] if cells_wanted else []
    for env in dict.fromkeys(env for env, _ in jobs):  # each policy once, before the workers
        load_policy(env, policy_dir(args, env), args.policy_frames, args.smoke)
    # Ray tasks: first each (env, γ) cell's ground truth into the cache (--cache, shared by
    # every node), then one task per (env, γ, model); results come back through Ray
    with ray_session(workers=args.workers, address=args.address):
        for _ in run_tasks(prepare_cell, [(*job, args) for job in jobs]):
            pass
        tasks = [(*job, name, args, loaded) for job in jobs for name in models]
        results = {task[:3]: out for task, out in run_tasks(run_model, tasks)}
        floor_tasks = [(*job, args) for job in jobs] if args.floor else []
        floors = [r for _, rs in run_tasks(floor_cell, floor_tasks) for r in rs]
    cells = merge_cells(jobs, results, models, args.tag) if models else {}
    rows = [r for c in cells.values() for r in c["rows"]] + floors
    curve = [p for out_ in results.values() for p in out_["curve"]]
    models = [name + args.tag for name in models]  # the names in every output from here on
    here = list(models)  # the models with samples (plots of samples show these)
    for path in args.merge:
        before = {(r["env"], float(r["gamma"]), r["model"]) for r in rows}
        rows = merge_rows(rows, Path(path))
        joined = {(r["env"], float(r["gamma"]), r["model"]) for r in rows} - before
        curve = merge_curves(curve, Path(path), joined)
    if curve:
        write_csv(out / "curves.csv", curve)
        plot_convergence(curve, out / "convergence.png")
    models = list(dict.fromkeys([*models, *(r["model"] for r in rows)]))
    if not rows:
        raise SystemExit("no models: give --models, --load or --merge")
    summary = summarise(rows)
    write_csv(out / "metrics.csv", rows)
    write_csv(out / "summary.csv", summary)
    (out / "summary.md").write_text(summary_markdown(summary))
    (out / "summary_detail.md").write_text(convergence_markdown(summary))
    for env in envs if here else []:
        plot_samples(env, cells, here, args.gamma_list, out / f"samples_{env}.png")
    plot_metrics(summary, envs, models, out / "metrics_vs_gamma.png")
    for cell in cells.values():
        if "value_map" in cell:
            plot_value_map(*cell["value_map"], max(args.gamma_list), out / "value_map_pendulum.png")
    print(
        f"\n{'env':9s} {'γ':>5s} {'model':13s} {'EMD':>8s} {'NLL':>8s} {'value MSE':>11s} "
        f"{'MC se²':>9s} {'train s':>8s}"
    )
    for s in summary:
        print(
            f"{s['env']:9s} {s['gamma']:5} {s['model']:13s} {s['emd']:8.3f} {s['nll']:8.2f} "
            f"{s['value_mse']:11.3f} {s['value_mc_se2']:9.3f} {s['train_seconds']:8.0f}"
        )
    print(f"\nwrote {out} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
