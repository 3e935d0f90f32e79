"""Reward transfer: one γ-model's values for many rewards, against per-reward critics.

A γ-model μ(·|s, a; γ) of a policy π is trained once, without rewards; the policy's value for
any reward is then an average over its samples (:class:`torchrl_gamma.GammaModelValue`). This
benchmark asks what that buys against the obvious alternative, one TD critic per reward, on
rewards that neither saw in training: for the prediction benchmark's SAC policies (Pendulum,
Acrobot, Reacher) at each γ, K held-out goal rewards (:mod:`benchmarks.transfer.rewards`) plus
the env's own reward, scored against Monte-Carlo values at the prediction benchmark's reported
start pairs (:mod:`benchmarks.transfer.values`). Results: ``docs/results/reward_transfer.md``.

Methods (the ``method`` column):

- ``gamma_model_fm``, ``gamma_model_flow``: the flow-matching field and the spline flow of the
  prediction benchmark (its labels ``--fm-model``, ``--flow-model``), trained to its
  convergence rule on the policy's buffer (:mod:`benchmarks.prediction.models`), then one
  sampling pass of ``--model-samples`` rollouts per start for all rewards;
- ``critic_equal_total``: one fitted-Q critic per reward (:mod:`benchmarks.transfer.critics`)
  on the same buffer, each given the γ-model's training time divided by the number of rewards
  (the budget in updates, at the measured cost of one critic's update);
- ``critic_equal_each``: the same critics given the γ-model's whole training time each;
- ``critic_multihead`` (``--multihead``): one network with a head per reward, the γ-model's
  training time in all: it needs every reward before training, so it is an upper reference;
- ``gamma_model_fm_composed``, ``gamma_model_flow_composed`` (``--compose-from γ_0``): in each
  cell of a discount γ > γ_0, the γ_0 cell's γ-models composed to γ (Theorem 1, no value
  network, H the smallest with a tail weight at most ``--compose-tail``), charged the γ_0
  model's training time.

The critics' budget is the flow-matching γ-model's training time (``--budget-model``).
Runs are Ray tasks (:mod:`benchmarks.common.runner`); each writes its result under
``<out>/models`` or ``<out>/cells``, so a killed run resumes where it stopped. Outputs:
``table.csv`` (one row per env, γ, method), ``per_reward.csv``, ``vs_k.csv`` (held-out error
of critics sharing the budget K ways), ``error_vs_k.png``, ``table.md`` and ``meta.json``.

    python -m benchmarks.transfer.reward_transfer                # the default protocol
    python -m benchmarks.transfer.reward_transfer --envs pendulum --gammas 0.95
    python -m benchmarks.transfer.reward_transfer --smoke        # tiny (tests)
    python -m benchmarks.transfer.reward_transfer --analyse-only # tables from <out>
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "False")  # target updates are GammaModelTrainer's

from benchmarks import ROOT  # noqa: E402
from benchmarks.common.meta import write_meta  # noqa: E402
from benchmarks.common.protocols import protocol_from_argv, protocol_names  # noqa: E402
from benchmarks.common.runner import add_runner_arguments, ray_session, run_tasks  # noqa: E402
from benchmarks.prediction import quality  # noqa: E402
from benchmarks.prediction.cells import get_policy  # noqa: E402
from benchmarks.prediction.models import VARIANTS  # noqa: E402
from benchmarks.transfer.cells import (  # noqa: E402
    critic_chunks,
    critic_unit,
    evaluate_critics,
    evaluate_gamma_model,
    prepare_cell,
    train_gamma_model,
)
from benchmarks.transfer.rewards import FEATURES  # noqa: E402
from benchmarks.transfer.tables import write_tables  # noqa: E402

PROTOCOLS = Path(__file__).resolve().parent / "protocols"
DEFAULT_PROTOCOL = "heldout"
KEYS = (
    "envs", "gammas", "fm_model", "flow_model", "budget_model", "prediction_protocol",
    "num_goals", "goal_seed", "model_samples", "eval_repeats", "ks", "multihead",
    "critic_hidden", "critic_batch", "critic_lr", "critic_tau", "critic_max_updates",
    "critic_chunk", "seed", "compose_from", "compose_tail", "extra_models", "also_support",
    "compose_methods", "support_methods", "critics",
)  # fmt: skip


def protocol_of(argv) -> dict:
    """The protocol the command line names (``--protocol``; ``--smoke``: the smoke one)."""
    return protocol_from_argv(argv, PROTOCOLS, KEYS, DEFAULT_PROTOCOL)


def parser_for(protocol: dict) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.transfer.reward_transfer", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--protocol", default=protocol["name"],
        help=f"one of {protocol_names(PROTOCOLS)} (benchmarks/transfer/protocols/)",
    )  # fmt: skip
    parser.add_argument("--smoke", action="store_true", help="the smoke protocol")
    parser.add_argument("--envs", help=f"comma list of {sorted(FEATURES)}")
    parser.add_argument("--gammas", help="comma list of discounts")
    parser.add_argument("--fm-model", help="the prediction benchmark's flow-matching label")
    parser.add_argument("--flow-model", help="the prediction benchmark's spline-flow label")
    parser.add_argument("--budget-model", choices=("fm", "flow"), help="the critics' budget")
    parser.add_argument(
        "--prediction-protocol",
        help="the prediction benchmark's protocol for the policy, starts, ground truth and "
        "γ-model training (benchmarks/prediction/protocols/)",
    )
    parser.add_argument("--num-goals", type=int, help="held-out goal rewards K per env")
    parser.add_argument("--goal-seed", type=int, help="the seed the goals are drawn with")
    parser.add_argument("--model-samples", type=int, help="γ-model rollouts per start")
    parser.add_argument("--eval-repeats", type=int, help="timed evaluations (the fastest)")
    parser.add_argument("--ks", help="comma list: critics sharing the budget K ways")
    parser.add_argument("--multihead", action=argparse.BooleanOptionalAction)
    parser.add_argument(
        "--critics", action=argparse.BooleanOptionalAction, default=True,
        help="train the per-reward critics (--no-critics: the γ-models' rows alone)",
    )  # fmt: skip
    parser.add_argument("--critic-hidden", help="critic MLP widths, comma list")
    parser.add_argument("--critic-batch", type=int)
    parser.add_argument("--critic-lr", type=float)
    parser.add_argument("--critic-tau", type=float, help="target critics' Polyak rate")
    parser.add_argument(
        "--critic-max-updates", type=int, help="cap on a critic's updates (0: none)"
    )
    parser.add_argument(
        "--critic-chunk", type=int,
        help="per-reward critics per task (0: a cell's all in one): a killed run loses one "
        "chunk's training at most, and a cell's critics train in parallel",
    )  # fmt: skip
    parser.add_argument("--seed", type=int)
    parser.add_argument(
        "--compose-from", type=_discount_or_none,
        help="also score this discount's γ-models composed to each longer one (a --gammas "
        "entry); 'none': no composition",
    )  # fmt: skip
    parser.add_argument(
        "--compose-tail", type=float, default=0.01,
        help="the largest weight left beyond the composed rollout (picks its H)",
    )  # fmt: skip
    add_runner_arguments(parser)
    parser.add_argument("--out", default=None, help="default results/transfer/<protocol>")
    parser.add_argument("--analyse-only", action="store_true", help="tables from <out>")
    parser.add_argument(
        "--extra-models",
        help="more γ-models as method=label pairs (prediction-benchmark labels), comma list",
    )
    parser.add_argument(
        "--compose-methods", help="the methods --compose-from composes (default: all)"
    )
    parser.add_argument(
        "--support-methods", help="the methods --also-support scores (default: all)"
    )
    parser.add_argument(
        "--models-from",
        help="a prediction benchmark run (--save-models, the same --prediction-protocol): its "
        "trained γ-models are used instead of training them again",
    )
    parser.add_argument(
        "--also-support",
        action=argparse.BooleanOptionalAction,
        help="also score every γ-model (and composed one) on the data's support, as "
        "<method>_support, from the same model file",
    )
    defaults = {k: v for k, v in protocol.items() if k in KEYS}
    parser.set_defaults(**{k: quality.as_flag_value(v) for k, v in defaults.items()})
    return parser


def prediction_args(args, out: Path) -> argparse.Namespace:
    """The prediction benchmark's options under ``args.prediction_protocol`` (its policy,
    starts, ground truth and γ-model training rule), with a tiny protocol's policy and cache
    kept inside ``out``."""
    name = args.prediction_protocol
    pargs = quality.parser_for(quality.protocol_of(["--protocol", name])).parse_args(
        ["--protocol", name]
    )
    pargs.seed = args.seed
    if pargs.tiny:
        pargs.policy_dir = str(out / "policies" / "{env}")
        pargs.cache = str(out / "ground_truth")
    return pargs


def main(argv=None):
    protocol = protocol_of(argv)
    args = parser_for(protocol).parse_args(argv)
    out = Path(args.out or ROOT / "results" / "transfer" / protocol["name"])
    args.out = str(out)
    envs, gammas = args.envs.split(","), [float(g) for g in args.gammas.split(",")]
    args.ks = [int(k) for k in str(args.ks).split(",")]
    for env in envs:
        if env not in FEATURES:
            raise SystemExit(f"unknown env {env!r}; choose from {sorted(FEATURES)}")
    if any(k < 1 for k in args.ks):
        raise SystemExit(f"--ks must be integers >= 1, got {args.ks}")
    pargs = prediction_args(args, out)
    labels = {m: lab for m, lab in (("gamma_model_fm", args.fm_model),
                                    ("gamma_model_flow", args.flow_model)) if lab}  # fmt: skip
    for item in filter(None, str(args.extra_models or "").split(",")):
        method, _, label = item.partition("=")
        if not (method and label) or method in labels:
            raise SystemExit(
                f"--extra-models {item!r}: give method=label pairs with new method names, e.g. "
                "gamma_model_fm_val=fm_td2@w256x3m2g"
            )
        labels[method] = label
    budget = labels.get(f"gamma_model_{args.budget_model}")  # the critics' budget's label
    if args.critics and not (budget and all(trains_at(budget, g) for g in gammas)):
        raise SystemExit(
            f"the critics' budget is the gamma_model_{args.budget_model} model's training time "
            f"(--budget-model), and this run does not train it in every cell ({budget!r}); "
            "name one, or --no-critics"
        )
    cells = [(env, g) for env in envs for g in gammas]
    composed_to = composition_targets(args, gammas)
    composing = _methods(args.compose_methods, labels, "--compose-methods")
    supported = (
        _methods(args.support_methods, labels, "--support-methods") if args.also_support else []
    )

    def supports_of(method):
        return (False, True) if method in supported else (False,)

    args.composing, args.supported = composing, supported  # for the tables
    write_meta(out, module="benchmarks.transfer.reward_transfer", argv=argv,
               protocol=protocol["name"], config=dict(vars(args), labels=labels))  # fmt: skip
    t0 = time.perf_counter()
    if not args.analyse_only:
        for env in envs:  # each policy once, before the workers
            get_policy(env, pargs)
        with ray_session(workers=args.workers, address=args.address):
            for _ in run_tasks(prepare_cell, [(*cell, pargs) for cell in cells]):
                pass
            # the γ-models, and each cell's cost of a critic update (the critics' unit)
            jobs = [(train_gamma_model, (*cell, label, pargs, args,
                                         composed_to * (cell[1] == args.compose_from
                                                        and method in composing),
                                         supports_of(method)))
                    for cell in cells for method, label in labels.items()
                    if trains_at(label, cell[1])]  # fmt: skip
            jobs += [(critic_unit, (*cell, pargs, args)) for cell in cells if args.critics]
            done = {}
            for (fn, job), result in run_tasks(_call, jobs):  # keys: (task, env, γ[, label])
                done[(fn.__name__, *job[:2], *job[2:3] * (fn is train_gamma_model))] = result
                _progress(t0, fn, job)
            chunks = critic_chunks(1 + args.num_goals, args.critic_chunk)
            # the γ-models' evaluations first: their model files are not kept with the results
            jobs = [(evaluate_gamma_model, (*cell, label, pargs, args, None, s))
                    for cell in cells for method, label in labels.items()
                    if trains_at(label, cell[1]) for s in supports_of(method)]  # fmt: skip
            jobs += [(evaluate_gamma_model, (env, g, label, pargs, args, args.compose_from, s))
                     for env in envs for g in composed_to for method, label in labels.items()
                     if method in composing for s in supports_of(method)]  # fmt: skip
            for cell in cells if args.critics else []:
                reference = done[("train_gamma_model", *cell, budget)]
                unit = done[("critic_unit", *cell)]
                jobs += [(evaluate_critics, (*cell, "separate", pargs, args, reference, unit, c))
                         for c in chunks]  # fmt: skip
                if args.multihead:
                    jobs.append((evaluate_critics, (*cell, "multihead", pargs, args, reference,
                                                    unit)))  # fmt: skip
            for (fn, job), _ in run_tasks(_call, jobs):
                _progress(t0, fn, job)
    table = write_tables(out, cells, labels, args)
    for row in table:
        print(
            f"{row['env']:9s} γ={row['gamma']:<5} {row['method']:20s} held-out median rel. MSE "
            f"{row['median_rel_mse']:8.3f} [{row['iqr_lo']:.3f}, {row['iqr_hi']:.3f}]  train "
            f"{row['train_s']:7.0f} s  eval {row['eval_s']:.3f} s"
        )
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s")


def trains_at(label: str, gamma: float) -> bool:
    """Whether the cell of discount ``gamma`` trains the γ-model ``label``: not when its
    variant is stopped on its composition to a discount (``monitor_gamma``) at or below
    ``gamma`` (there it would be the plain rule's model again); it is composed from shorter
    discounts' cells."""
    target = VARIANTS.get(label, {}).get("monitor_gamma")
    return target is None or gamma < target


def _discount_or_none(text: str) -> float | None:
    return None if text.lower() == "none" else float(text)


def _methods(given, labels: dict, flag: str) -> list[str]:
    """The methods a comma list names (all of ``labels`` when none is given)."""
    if not given:
        return list(labels)
    methods = [m for m in str(given).split(",") if m]
    unknown = [m for m in methods if m not in labels]
    if unknown:
        raise SystemExit(f"{flag}: unknown methods {unknown}; the run's are {sorted(labels)}")
    return methods


def composition_targets(args, gammas) -> list[float]:
    """The cells' discounts that ``--compose-from`` composes to (none without it)."""
    if args.compose_from is None:
        return []
    targets = [g for g in gammas if g > args.compose_from]
    if args.compose_from not in gammas or not targets:
        raise SystemExit(
            f"--compose-from {args.compose_from} composes that discount's γ-models (trained in "
            f"its cells) to longer ones: it must be one of --gammas {gammas}, below another"
        )
    if not 0 < args.compose_tail < 1:
        raise SystemExit(f"--compose-tail must lie in (0, 1), got {args.compose_tail}")
    return targets


def _call(fn, job):
    return fn(*job)


def _progress(t0, fn, job) -> None:
    what = [j for j in job[:3] if isinstance(j, str | float)]
    columns = [f"rewards {j.start}-{j.stop - 1}" for j in job[3:] if isinstance(j, range)]
    print(f"[{time.perf_counter() - t0:6.0f} s] {fn.__name__} {(*what, *columns)}", flush=True)


if __name__ == "__main__":
    main()
