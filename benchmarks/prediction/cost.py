"""Milliseconds per γ-model update of the prediction benchmark's models, side by side.

:mod:`benchmarks.prediction.quality` reports each model's training seconds, but a model trained
beside other work is timed under whatever else ran then, so its ``time ÷ flow_mle`` ratio
drifts from run to run (the same 256 × 3 flow-matching run measured 1.38× and 0.87× the spline
flow's seconds in two runs). This script times one update (batch as in
:data:`~benchmarks.prediction.models.MODELS`, bootstrapped targets at γ = 0.99, Polyak step)
of the spline flow (``flow_mle``) and of flow-matching fields (``fm_td2``) by width × depth and
integration (method, steps), interleaved in one run at each environment's observation and
action sizes, on one thread. With ``--summary`` (a ``summary.csv`` of the quality benchmark)
it multiplies each model's per-update ratio by its updates to the stop: that run's time ratio
with both models timed alike (evaluation excluded, as there):

    time ÷ flow ≈ (ms per update ÷ the flow's) × (stop updates ÷ the flow's)

The estimate and a contended run can differ a lot: under load the spline flow (many small
kernels, overhead-bound) slows more than a wide field (a few large matrix products), so a
512 × 3 field measured 3.3× the flow's seconds beside other work where this estimate gives 5.4×.

    python -m benchmarks.prediction.cost --out results/prediction/cost
    python -m benchmarks.prediction.cost --costs docs/results/archive/prediction_converged/round4/cost.csv \
        --summary results/prediction/converged/summary.csv   # reuse measured costs
    python -m benchmarks.prediction.cost --smoke
"""

from __future__ import annotations

import argparse
import csv
import os
import re
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "False")

import torch  # noqa: E402
from tensordict.nn import TensorDictModule  # noqa: E402

from benchmarks.common.csvio import read_rows, write_csv  # noqa: E402
from benchmarks.common.meta import write_meta  # noqa: E402
from benchmarks.common.sac_setup import transitions  # noqa: E402
from benchmarks.common.timing import interleaved_ms  # noqa: E402
from benchmarks.prediction.models import FM_DEFAULTS, MODELS  # noqa: E402
from torchrl_gamma import GammaModelLoss, GammaModelTrainer  # noqa: E402
from torchrl_gamma.envs import make_gym_env  # noqa: E402

# the fields and integrations of the converged runs (docs/results/prediction.md: time.csv)
FIELDS = ((256, 256), (256, 256, 256), (512, 512, 512))
INTEGRATION = (("midpoint", 8), ("midpoint", 4), ("midpoint", 2), ("euler", 4))


def variant_name(hidden, method, steps) -> str:
    """The label convention of the committed runs (as in
    :data:`~benchmarks.prediction.models.VARIANTS`): ``fm_td2@w256x3m4`` = 256 × 3 field, 4
    midpoint steps (the default 8 midpoint steps add nothing; Euler adds ``e``); the default
    field with the default integration is plain ``fm_td2``."""
    if tuple(hidden) == MODELS["fm_td2"].hidden_sizes and (method, steps) == ("midpoint", 8):
        return "fm_td2"  # the benchmark's default field and integration
    width = f"w{hidden[0]}x{len(hidden)}"
    steps_tag = "" if (method, steps) == ("midpoint", 8) else f"{method[0]}{steps}"
    return f"fm_td2@{width}{steps_tag}"


def update_fn(name, hidden, obs_dim, act_dim, batch, **options):
    spec = MODELS[name]
    torch.manual_seed(0)
    model = spec.build(obs_dim, act_dim, hidden, **options)
    actor = TensorDictModule(torch.nn.Linear(obs_dim, act_dim), ["observation"], ["action"])
    loss = GammaModelLoss(
        model, actor_network=actor, model_gamma=0.99, objective=spec.objective,
        num_samples=spec.num_samples,
    )  # fmt: skip
    trainer = GammaModelTrainer(loss, lr=spec.lr, betas=spec.betas, tau=0.05)
    data = transitions(batch or spec.batch_size, obs_dim, act_dim)
    return lambda: trainer.step(data)


def measure(envs, fields, integration, smoke=False) -> list[dict]:
    rows = []
    kw = dict(rounds=1, repeats=2, warmup=1) if smoke else dict(rounds=3, repeats=8, warmup=2)
    for env in envs:
        gym_env = make_gym_env(env)
        obs_dim, act_dim = gym_env.observation_space.shape[0], gym_env.action_space.shape[0]
        gym_env.close()
        batch = 16 if smoke else None
        flow_hidden = (16,) if smoke else MODELS["flow_mle"].hidden_sizes
        fns = {"flow_mle": update_fn("flow_mle", flow_hidden, obs_dim, act_dim, batch)}
        for hidden in fields:
            for method, steps in integration:
                options = {**FM_DEFAULTS, "method": method, "num_steps": steps}
                fns[variant_name(hidden, method, steps)] = update_fn(
                    "fm_td2", hidden, obs_dim, act_dim, batch, **options
                )
        ms = interleaved_ms(fns, **kw)
        for name, value in ms.items():
            rows.append(
                dict(
                    env=env, obs_dim=obs_dim, act_dim=act_dim, model=name,
                    ms_per_update=value, per_update_vs_flow=value / ms["flow_mle"],
                )
            )  # fmt: skip
    return rows


def timed_as(model: str, timed) -> str | None:
    """The timed variant a run's model name is: itself, or the longest timed name it extends
    with a tag that changes neither field nor integration (``fm_td2@w256x3m2s20k`` is
    ``fm_td2@w256x3m2`` trained longer; ``flow_mle@c1250`` is ``flow_mle``); ``None`` when what
    follows names another field (``@w…``) or integration (``m1``, ``e2``: not timed here)."""
    best = None
    for name in timed:
        rest = model[len(name) :]
        if model.startswith(name) and not re.match(r"@w|[me]\d", rest):
            best = name if best is None or len(name) > len(best) else best
    return best


def estimated_time_ratios(costs: list[dict], summary_path: Path) -> list[dict]:
    """Per (env, γ, model) of a quality benchmark's summary whose model was timed here:
    per-update ratio × stop-update ratio, against that cell's spline flow (``flow_mle@g``,
    else ``flow_mle``): the estimated time ratio of that run, both models timed alike. A
    composed model's stop is its source's (it is charged that training)."""
    per_update = {(r["env"], r["model"]): r["per_update_vs_flow"] for r in costs}
    with open(summary_path) as f:
        summary = list(csv.DictReader(f))
    stops = {(r["env"], r["gamma"], r["model"]): float(r["stop_steps"]) for r in summary}
    out = []
    for r in summary:
        reference = next(
            (stops[(r["env"], r["gamma"], m)] for m in ("flow_mle@g", "flow_mle")
             if (r["env"], r["gamma"], m) in stops), None,
        )  # fmt: skip  # the cell's spline flow: under the benchmark's rule when it ran
        flow = reference
        timed = timed_as(r["model"], [m for e, m in per_update if e == r["env"]])
        ratio = per_update.get((r["env"], timed))
        if flow and ratio is not None:
            out.append(
                dict(
                    env=r["env"], gamma=r["gamma"], model=r["model"],
                    stop_steps=int(float(r["stop_steps"])), per_update_vs_flow=ratio,
                    est_time_vs_flow=ratio * float(r["stop_steps"]) / flow,
                )
            )  # fmt: skip
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="pendulum,acrobot,reacher")
    parser.add_argument("--summary", default=None, help="a quality benchmark's summary.csv")
    parser.add_argument(
        "--costs", default=None, help="an earlier run's cost.csv: reuse it, measure nothing"
    )
    parser.add_argument("--out", default=None, help="write cost.csv (and time.csv) here")
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    fields, integration = FIELDS, INTEGRATION
    if args.smoke:
        args.envs, fields, integration = "pendulum", ((16,),), INTEGRATION[:2]
    if args.costs:
        costs = read_rows(Path(args.costs))
    else:
        costs = measure(args.envs.split(","), fields, integration, smoke=args.smoke)
    print(f"{'env':9s} {'model':22s} {'ms/update':>10s} {'÷ flow':>7s}")
    for r in costs:
        print(f"{r['env']:9s} {r['model']:22s} {r['ms_per_update']:10.1f} "
              f"{r['per_update_vs_flow']:7.2f}")  # fmt: skip
    times = estimated_time_ratios(costs, Path(args.summary)) if args.summary else []
    for r in times:
        print(f"{r['env']:9s} γ={r['gamma']} {r['model']:22s} stop {r['stop_steps']:>6d}  "
              f"time ÷ flow ≈ {r['est_time_vs_flow']:.2f}")  # fmt: skip
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / "cost.csv", costs)
        if times:
            write_csv(out / "time.csv", times)
        config = dict(vars(args), fields=fields, integration=integration)
        write_meta(out, module="benchmarks.prediction.cost", argv=argv, protocol=None,
                   config=config)  # fmt: skip


if __name__ == "__main__":
    main()
