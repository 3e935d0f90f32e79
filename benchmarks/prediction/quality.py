"""Prediction quality of γ-models against Monte-Carlo ground truth (the paper's Figs. 3, 4, 6).

For a policy trained by the SAC recipe (trained here once and cached, or any recipe checkpoint
via ``--policy-dir``), γ-models are trained by generative TD on that run's replay buffer
(a' ~ π(s'), the fixed final policy) and compared, for K start pairs (s, a) drawn from the
buffer, with exact samples of μ(·|s, a; γ) from the simulator
(:func:`torchrl_gamma.validation.monte_carlo_occupancy`, cached on disk by env, policy, γ).
Results: ``docs/results/prediction.md``.

A named protocol (``protocols/<name>.yaml``) sets the options; flags override them. The
default, ``converged``, is the results page's table: γ = 0.99, each model trained to
convergence (``--converge``: every ``--eval-every`` updates scored on ``--val-starts``
validation starts with their own ground truth; stopped when the ``--monitor`` metric has not
improved by ``--min-rel`` for ``--patience`` evaluations counted from the first at the final
γ; the best validation state kept), scored on ``--starts`` other starts, with the sampling
floor (``--floor``). ``across_gamma`` is the fixed-budget protocol across four discounts.

Metrics per start (``metrics.csv``), averaged over starts in ``summary.csv``:

- ``emd``: exact earth mover's distance (W1, Euclidean cost on observations, optimal assignment)
  between N model samples and N ground-truth samples. ``energy`` (squared energy distance, an
  unbiased estimator) and ``sw2`` (sliced W2) beside it; ``w1_d<i>``, coordinate i's 1-D W1.
- ``nll``: −mean log μ(s_e | s, a) of the ground-truth samples (models with a density only).
- ``value_mse``: squared error of V(s, a) = (1-γ)^{-1} E_μ[r_π(s_e)] against the same formula on
  ground-truth samples (r_π(x) = r(x, a~π(x)), departure rewards; Q(s, a) = r(s, a) + γ V).
  ``value_rel`` divides it by the variance of the true values over the starts (1: no better
  than one constant value for every start); ``value_bias`` is the mean V̂ − V.
- ``spread``: median over starts of tr Cov(model samples) / tr Cov(truth); ``spread_d<i>`` the
  same for coordinate i.
- ``--floor``: a second exact sample set of the reported starts scored as the model
  ``monte_carlo``, each metric's sampling floor.

Models (``--models``): a family of :data:`~benchmarks.prediction.models.MODELS`, a named
variant of one (:data:`~benchmarks.prediction.models.VARIANTS`: ``fm_td2@w256x3m2`` is the
256 × 3 flow-matching field with 2 midpoint steps), or a ``torch.save``'d
:class:`~torchrl_gamma.GammaModelModule` given by ``--load name=path.pt`` (not trained).
``--tag`` appends to every label, so that runs with other options ``--merge`` side by side;
``--merge`` joins an earlier run's ``metrics.csv`` (and the ``curves.csv`` beside it).

Outputs: ``metrics.csv``, ``summary.csv``, ``summary.md``, ``summary_detail.md`` (updates,
training time, ratios to the spline flow's), ``curves.csv`` and ``convergence.png``
(``--converge``), ``samples_<env>.png``, ``value_map_pendulum.png``, ``metrics_vs_gamma.png``,
``models/`` (``--save-models``) and ``meta.json``.

    python -m benchmarks.prediction.quality                        # the converged protocol
    python -m benchmarks.prediction.quality --protocol across_gamma   # 4 γ, 1,500 updates
    python -m benchmarks.prediction.quality --envs pendulum --models fm_td2@w512x3
    python -m benchmarks.prediction.quality --smoke                # tiny (tests)
    python -m benchmarks.prediction.quality --address auto         # Ray tasks on a cluster
    python -m benchmarks.prediction.quality --models '' --no-floor \
        --merge a/metrics.csv --merge b/metrics.csv --out c        # tables of earlier runs

Split by concern: :mod:`~benchmarks.prediction.truth` (the policy, Monte-Carlo ground truth
and its cache), :mod:`~benchmarks.prediction.models` (model families, variants, training),
:mod:`~benchmarks.prediction.metrics` (per-start metrics, value map, summaries),
:mod:`~benchmarks.prediction.plots` (figures), :mod:`~benchmarks.prediction.cells` (the Ray
tasks); this file holds the command line.
"""

from __future__ import annotations

import argparse
import os
import re
import time
from dataclasses import fields
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "False")  # target updates are GammaModelTrainer's

from benchmarks import ROOT  # noqa: E402
from benchmarks.common.csvio import write_csv  # noqa: E402
from benchmarks.common.meta import write_meta  # noqa: E402
from benchmarks.common.protocols import protocol_from_argv, protocol_names  # noqa: E402
from benchmarks.common.runner import add_runner_arguments, ray_session, run_tasks  # noqa: E402
from benchmarks.prediction.cells import (  # noqa: E402
    SUPPORT,
    composed_label,
    floor_cell,
    get_policy,
    merge_cells,
    model_options,
    prepare_cell,
    run_composed,
    run_model,
)
from benchmarks.prediction.metrics import (  # noqa: E402
    convergence_markdown,
    merge_curves,
    merge_rows,
    summarise,
    summary_markdown,
)
from benchmarks.prediction.models import MODELS, VARIANTS, family  # noqa: E402
from benchmarks.prediction.plots import (  # noqa: E402
    PLOT_COORDS,
    plot_convergence,
    plot_metrics,
    plot_samples,
    plot_value_map,
)
from benchmarks.prediction.truth import FLOOR_MODEL  # noqa: E402

PROTOCOLS = Path(__file__).resolve().parent / "protocols"
# the converged protocol: the table of docs/results/prediction.md
DEFAULT_PROTOCOL = "converged"
# options a protocol may set (the flags' names); the rest are where and how a run runs
KEYS = (
    "envs", "gammas", "models", "steps", "tau", "tau_end", "curriculum_steps", "converge",
    "eval_every", "patience", "min_rel", "monitor", "val_starts", "fm_hidden", "fm_steps",
    "fm_method", "fm_frequencies", "save_models", "starts", "samples", "grid", "map_samples",
    "map_rollouts", "policy_frames", "floor", "seed", "tiny", "compose_from", "compose_tail",
    "monitor_gamma", "val_goals", "val_goal_seed", "support", "also_support",
)  # fmt: skip


def protocol_of(argv) -> dict:
    """The protocol the command line names (``--protocol``; ``--smoke``: the smoke one)."""
    return protocol_from_argv(argv, PROTOCOLS, KEYS, DEFAULT_PROTOCOL)


def as_flag_value(value):
    """A protocol value as its flag's default: lists as comma lists."""
    return ",".join(map(str, value)) if isinstance(value, list) else value


def parser_for(protocol: dict) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.prediction.quality", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--protocol",
        default=protocol["name"],
        help=f"one of {protocol_names(PROTOCOLS)} (benchmarks/prediction/protocols/); default "
        f"{DEFAULT_PROTOCOL}, the table of docs/results/prediction.md",
    )
    parser.add_argument("--smoke", action="store_true", help="the smoke protocol")
    parser.add_argument("--envs", default="pendulum")
    parser.add_argument("--gammas", default="0.99")
    parser.add_argument("--models", default="flow_mle", help="families or variants, comma list")
    parser.add_argument("--load", action="append", default=[], help="name=path.pt (no training)")
    parser.add_argument("--steps", type=int, default=1500, help="γ-model updates per model")
    parser.add_argument(
        "--tau",
        type=float,
        default=0.05,
        help="target network Polyak rate (the paper's 0.005 needs far more updates for the TD "
        "fixed point to propagate at γ ≥ 0.9: docs/results/prediction.md)",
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
        action=argparse.BooleanOptionalAction,
        default=False,
        help="evaluate every --eval-every updates on validation starts, stop when --monitor has "
        "not improved by --min-rel for --patience evaluations (counted once γ is reached), "
        "keep the best validation model; writes curves.csv and convergence.png",
    )
    comp = parser.add_argument_group("composition (Theorem 1)")
    comp.add_argument(
        "--compose-from",
        type=float,
        default=None,
        help="also score each model trained at this discount (one of --gammas) composed to "
        "every longer one of --gammas, as <model>@from<γ0> (charged its training)",
    )
    comp.add_argument(
        "--compose-tail", type=float, default=0.01, help="the composition's largest tail weight"
    )
    conv.add_argument("--eval-every", type=int, default=500)
    conv.add_argument("--patience", type=int, default=4)
    conv.add_argument("--min-rel", type=float, default=0.02, help="relative improvement needed")
    conv.add_argument(
        "--monitor",
        choices=("emd", "value_rel", "goal_rel"),
        default="emd",
        help="the validation metric the rule watches; goal_rel: the median relative value MSE "
        "of --val-goals goal rewards drawn with --val-goal-seed (not the reward transfer "
        "benchmark's held-out seed 0)",
    )
    conv.add_argument(
        "--monitor-gamma", type=float, default=None,
        help="with --monitor goal_rel: score the validation values of the model composed to "
        "this longer discount (Theorem 1, --compose-tail), against its truth; cells at or "
        "above it score the model itself",
    )  # fmt: skip
    conv.add_argument("--val-goals", type=int, default=16)
    conv.add_argument("--val-goal-seed", type=int, default=1)
    parser.add_argument(
        "--also-support",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="also score every model (and composed model) on the data's support, as "
        "<model>+support, from the same trained model",
    )
    parser.add_argument(
        "--support",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="score every model (and compose it) with its samples projected onto the data's "
        "support: angle pairs on the unit circle, each coordinate in the buffer's range",
    )
    conv.add_argument("--val-starts", type=int, default=8, help="validation start pairs")
    fm = parser.add_argument_group("flow matching (fm_* models)")
    fm.add_argument("--fm-hidden", default="", help="field MLP widths, e.g. 512,512,512")
    fm.add_argument("--fm-steps", type=int, default=8, help="integration steps")
    fm.add_argument("--fm-method", choices=("euler", "midpoint"), default="midpoint")
    fm.add_argument("--fm-frequencies", type=int, default=4, help="time Fourier features")
    parser.add_argument(
        "--save-models",
        action=argparse.BooleanOptionalAction,
        default=False,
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
    parser.add_argument(
        "--policy-store",
        default=str(ROOT / "docs/results/prediction/policies"),
        help="committed policies <env>.pt, read first (written when missing); '' for none",
    )
    parser.add_argument("--cache", default=str(ROOT / "benchmarks/cache/ground_truth"))
    parser.add_argument("--out", default=None, help="default results/prediction/<protocol>")
    parser.add_argument(
        "--merge",
        action="append",
        default=[],
        help="metrics.csv of an earlier run on the same policy and starts (repeatable): its "
        "models join the summary and metric plots (checked: same Monte-Carlo values per start); "
        "with --models '' (and --no-floor) the runs are only merged",
    )
    parser.add_argument(
        "--tag",
        default="",
        help="appended to every model's name in the outputs and saved files (e.g. "
        "'@wide'), so that runs of one model with different options --merge side by side",
    )
    parser.add_argument(
        "--floor",
        action=argparse.BooleanOptionalAction,
        default=False,
        help=f"also score a second, independent Monte-Carlo sample set of the reported starts "
        f"as the model {FLOOR_MODEL!r}: each metric's sampling floor (two exact 512-sample sets "
        "are an EMD > 0 apart, more so in more dimensions); summary_detail.md then adds the "
        "EMD above that floor as a ratio to the spline flow's",
    )
    add_runner_arguments(parser)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)
    parser.set_defaults(
        **{k: as_flag_value(v) for k, v in protocol.items() if k not in ("name", "description",
                                                                         "results")}
    )  # fmt: skip
    return parser


def model_config(args, labels, loaded) -> dict:
    """What each label of this run is: its family's spec and its own options (``meta.json``)."""
    config = {}
    for label in labels:
        options = model_options(args, label)
        if options.family in loaded:
            config[options.label] = dict(loaded=loaded[options.family])
            continue
        spec = MODELS[options.family]
        keys = ("steps", "tau", "tau_end", "curriculum_steps", "converge", "monitor", "patience",
                "support")  # fmt: skip
        if options.family.startswith("fm_"):
            keys += ("fm_hidden", "fm_steps", "fm_method", "fm_frequencies")
        own = {f.name: getattr(spec, f.name) for f in fields(spec) if f.name != "build"}
        config[options.label] = dict(
            family=options.family, **own, **{k: getattr(options, k) for k in keys}
        )
    return config


def run_cells(cells, runs: dict, loaded: dict, args) -> tuple[dict, list]:
    """Ray tasks: first each (env, γ) cell's ground truth into the cache (``--cache``, shared by
    every node), then one task per (env, γ, model), then the floors; results come back through
    Ray. Returns the models' results by (env, γ, label) and the floor rows."""
    with ray_session(workers=args.workers, address=args.address):
        for _ in run_tasks(prepare_cell, [(*cell, args) for cell in cells]):
            pass
        tasks = [(*cell, options, loaded) for cell in cells for options in runs.values()]
        results = {(*t[:2], t[2].label): r for t, r in run_tasks(run_model, tasks)}
        source = args.compose_from
        tasks = [(env, gamma, options, source, results[(env, source, label)]["rows"])
                 for env, gamma in cells if source is not None and gamma > source
                 for label, options in runs.items()]  # fmt: skip
        for t, r in run_tasks(run_composed, tasks):
            results[(*t[:2], composed_label(t[2].label, source))] = r
        for (env, gamma, label), r in list(results.items()):
            for suffix, variant in r.pop("variants", {}).items():
                results[(env, gamma, label + suffix)] = dict(r, **variant, curve=[])
                results[(env, gamma, label + suffix)].pop("value_map", None)
        floor_tasks = [(*cell, args) for cell in cells] if args.floor else []
        floors = [r for _, rs in run_tasks(floor_cell, floor_tasks) for r in rs]
    return results, floors


def main(argv=None):
    protocol = protocol_of(argv)
    args = parser_for(protocol).parse_args(argv)
    out = Path(args.out or ROOT / "results" / "prediction" / protocol["name"])
    args.out = str(out)
    if args.tiny:
        args.policy_dir = str(out / "policies" / "{env}")  # never the real cache
        args.cache = str(out / "ground_truth")
    envs = args.envs.split(",")
    args.gamma_list = [float(g) for g in args.gammas.split(",")]
    if not re.fullmatch(r"[A-Za-z0-9_.@+-]*", args.tag):
        raise SystemExit(
            f"--tag {args.tag!r}: use letters, digits and _ . @ + - only (it becomes part of "
            "file names), e.g. --tag @wide"
        )
    loaded = dict(item.split("=", 1) for item in args.load)
    labels = [m for m in args.models.split(",") if m] + list(loaded)
    for label in labels:
        if family(label) not in MODELS and label not in loaded:
            raise SystemExit(
                f"unknown model {label!r}; choose a family {sorted(MODELS)}, a variant "
                f"{sorted(VARIANTS)} or --load name=path.pt"
            )
    for env in envs:
        if env not in PLOT_COORDS:
            raise SystemExit(f"env {env!r} not supported here; choose from {sorted(PLOT_COORDS)}")
    if args.monitor == "goal_rel" and args.val_goal_seed == 0:
        raise SystemExit(
            "--val-goal-seed 0 draws the reward transfer benchmark's held-out goals: a rule "
            "may not choose on them; pick another seed"
        )
    if args.compose_from is not None:
        targets = [g for g in args.gamma_list if g > args.compose_from]
        if args.compose_from not in args.gamma_list or not targets:
            raise SystemExit(
                f"--compose-from {args.compose_from} composes the models trained at that "
                f"discount to longer ones: it must be one of --gammas {args.gamma_list}, below "
                "another"
            )
        if not 0 < args.compose_tail < 1:
            raise SystemExit(f"--compose-tail must lie in (0, 1), got {args.compose_tail}")
        args.save_models = True  # the composed models read the trained ones' files
    out.mkdir(parents=True, exist_ok=True)
    resolved = {k: v for k, v in vars(args).items() if k != "gamma_list"}
    resolved["model_config"] = model_config(args, labels, loaded)
    write_meta(out, module="benchmarks.prediction.quality", argv=argv,
               protocol=protocol["name"], config=resolved)  # fmt: skip
    t0 = time.perf_counter()
    runs = {label + args.tag: model_options(args, label) for label in labels}
    cells = [(e, g) for e in envs for g in args.gamma_list] if labels or args.floor else []
    for env in dict.fromkeys(env for env, _ in cells):  # each policy once, before the workers
        get_policy(env, args)
    results, floors = run_cells(cells, runs, loaded, args) if cells else ({}, [])
    composed = [composed_label(label, args.compose_from) for label in runs] * (
        args.compose_from is not None
    )
    labels_here = [*runs, *composed]
    labels_here += [label + SUPPORT for label in labels_here] * args.also_support
    by_cell = merge_cells(cells, results, labels_here) if runs else {}
    rows = [r for c in by_cell.values() for r in c["rows"]] + floors
    curve = [p for result in results.values() for p in result["curve"]]
    here = labels_here  # the models with samples (plots of samples show these)
    for path in args.merge:
        before = {(r["env"], float(r["gamma"]), r["model"]) for r in rows}
        rows = merge_rows(rows, Path(path))
        joined = {(r["env"], float(r["gamma"]), r["model"]) for r in rows} - before
        curve = merge_curves(curve, Path(path), joined)
    if curve:
        write_csv(out / "curves.csv", curve)
        plot_convergence(curve, out / "convergence.png")
    models = list(dict.fromkeys([*here, *(r["model"] for r in rows)]))
    if not rows:
        raise SystemExit("no models: give --models, --load or --merge")
    summary = summarise(rows)
    write_csv(out / "metrics.csv", rows)
    write_csv(out / "summary.csv", summary)
    (out / "summary.md").write_text(summary_markdown(summary))
    present = {r["model"] for r in summary}  # the spline flow the ratios are taken to
    reference = next((m for m in ("flow_mle@g", "flow_mle") if m in present), "flow_mle")
    (out / "summary_detail.md").write_text(convergence_markdown(summary, reference))
    for env in envs if here else []:
        plot_samples(env, by_cell, here, args.gamma_list, out / f"samples_{env}.png")
    plot_metrics(summary, envs, models, out / "metrics_vs_gamma.png")
    for cell in by_cell.values():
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
