"""The comparative words of the results pages, from committed per-unit errors by one rule.

Two methods are compared on the units both were scored on (the prediction benchmark's start
pairs, the reward transfer benchmark's held-out rewards): the median over units of the ratio
of their errors, with a 95 % percentile-bootstrap interval over the units
(:func:`~benchmarks.common.stats.paired_ratio_ci`), and the count of units where the first
is lower. The word is ``lower`` (the first method's error is lower: it *beats* the second)
when the whole interval is below 1, ``higher`` when above, ``tie`` otherwise
(:func:`~benchmarks.common.stats.verdict`).

    python -m benchmarks.common.verdicts prediction docs/results/prediction/converged
    python -m benchmarks.common.verdicts transfer docs/results/reward_transfer
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from benchmarks.common.csvio import write_csv
from benchmarks.common.meta import write_meta
from benchmarks.common.stats import paired_ratio_ci, verdict

__all__ = ["compare", "prediction_verdicts", "transfer_verdicts"]


def compare(a: dict, b: dict, **fields) -> dict:
    """One row: method A's errors ``{unit: error}`` against B's on their common units."""
    units = sorted(set(a) & set(b))
    ratio, lo, hi, lower, n = paired_ratio_ci([a[u] for u in units], [b[u] for u in units])
    return dict(fields, ratio=ratio, lo=lo, hi=hi, verdict=verdict(lo, hi), lower_on=lower, units=n)


def _read(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def prediction_verdicts(folder: Path, reference: str = "flow_mle@g") -> list[dict]:
    """Every model of every (env, γ) cell of a prediction run (``metrics.csv``) against the
    cell's ``reference`` (and a composed model against its model trained at the cell's γ),
    per start: the EMD and the squared value error."""
    rows = _read(Path(folder) / "metrics.csv")
    by = {}
    for r in rows:
        key = (r["env"], r["gamma"], r["model"])
        err = (float(r["value_model"]) - float(r["value_mc"])) ** 2
        by.setdefault(key, {})[int(r["start"])] = (float(r["emd"]), err)
    out = []
    for (env, gamma, model), per in by.items():
        # against the cell's spline flow; a composed model also against the same model trained
        # at the cell's γ (``<label>@from<γ0>`` against ``<label>``)
        for other in dict.fromkeys([reference, model.split("@from")[0]]):
            ref = by.get((env, gamma, other))
            if ref is None or other == model:
                continue
            for i, metric in enumerate(("emd", "value_se")):
                out.append(compare({s: v[i] for s, v in per.items()},
                                   {s: v[i] for s, v in ref.items()}, env=env, gamma=gamma,
                                   model=model, reference=other, metric=metric))  # fmt: skip
    return out


def transfer_verdicts(folder: Path, pairs=None, others=()) -> list[dict]:
    """Each γ-model method of a reward transfer run (``per_reward.csv``) against each critic
    row of the same cell, per held-out reward (the env's own reward left out); ``others``:
    more folders whose critic rows join, under ``<method>@<folder name>`` (e.g. the critics
    at another target rate)."""
    rows = _read(Path(folder) / "per_reward.csv")
    for extra in others:
        rows += [dict(r, method=f"{r['method']}@{Path(extra).name}")
                 for r in _read(Path(extra) / "per_reward.csv") if r["method"].startswith("critic")]  # fmt: skip
    by = {}
    for r in rows:
        if r["reward"] != "env" and r["rel_mse"] not in ("", "nan"):
            by.setdefault((r["env"], r["gamma"], r["method"]), {})[r["reward"]] = float(
                r["rel_mse"]
            )
    out = []
    for (env, gamma, method), per in by.items():
        if not method.startswith("gamma_model"):
            continue
        for (e, g, other), ref in by.items():
            if (e, g) == (env, gamma) and other.startswith("critic"):
                out.append(compare(per, ref, env=env, gamma=gamma, model=method, reference=other,
                                   metric="rel_mse"))  # fmt: skip
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("benchmark", choices=("prediction", "transfer"))
    parser.add_argument("folder")
    parser.add_argument("--with", dest="others", action="append", default=[],
                        help="transfer: another run's folder whose critic rows join")  # fmt: skip
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    if args.benchmark == "prediction":
        rows = prediction_verdicts(folder)
    else:
        rows = transfer_verdicts(folder, others=args.others)
    write_csv(folder / "verdicts.csv", rows)
    write_meta(folder, module="benchmarks.common.verdicts", argv=argv, protocol=None,
               config=vars(args))  # fmt: skip
    for r in rows:
        print(f"{r['env']:9s} {r['gamma']:5s} {r['model']:30s} vs {r['reference']:32s} "
              f"{r['metric']:8s} {r['ratio']:.3g} [{r['lo']:.3g}, {r['hi']:.3g}] {r['verdict']:6s} "
              f"lower on {r['lower_on']}/{r['units']}")  # fmt: skip


if __name__ == "__main__":
    main()
