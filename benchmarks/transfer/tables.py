"""The reward transfer benchmark's tables and figure, from the results its tasks wrote."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks.common.csvio import write_csv
from benchmarks.common.files import read_json
from benchmarks.prediction.cells import SUPPORT
from benchmarks.transfer.cells import composed_label, read_critics

__all__ = ["summary_row", "write_tables"]

CRITIC_METHODS = ("critic_equal_total", "critic_equal_each")


def summary_row(rel_mse, **fields) -> dict:
    """One table row: the held-out rewards' (columns 1..K of ``rel_mse``) median and
    quartiles of the relative value MSE, the env reward's (column 0), and ``fields``.

    Example:
        >>> row = summary_row([0.5, 0.1, 0.2, 0.3, 0.4], method="m")
        >>> row["method"], row["rewards"], row["median_rel_mse"], row["own_rel_mse"]
        ('m', 4, 0.25, 0.5)
    """
    values = np.asarray(rel_mse, dtype=float)
    held_out = values[1:][np.isfinite(values[1:])]
    lo, med, hi = np.percentile(held_out, [25, 50, 75]) if held_out.size else (np.nan,) * 3
    return dict(
        fields,
        rewards=int(values.size - 1),
        median_rel_mse=float(med),
        iqr_lo=float(lo),
        iqr_hi=float(hi),
        own_rel_mse=float(values[0]),
        undefined=int(values.size - 1 - held_out.size),
    )


def write_tables(out: Path, cells, labels: dict, args) -> list[dict]:
    """``table.csv``/``table.md`` (env, γ, method), ``per_reward.csv`` and ``vs_k.csv`` from
    ``<out>/models`` and ``<out>/cells``; cells not finished yet are left out."""
    out = Path(out)
    table, per_reward, vs_k = [], [], []
    for env, gamma in cells:
        cell = dict(env=env, gamma=gamma)
        trained = {
            m: read_json(out / "models" / f"{env}_g{gamma}_{lab}.json") for m, lab in labels.items()
        }
        source = getattr(args, "compose_from", None)
        models = [(m, lab, trained[m]) for m, lab in labels.items()]
        if source is not None and gamma > source:  # the source cell's models, composed
            models += [
                (f"{m}_composed", composed_label(lab, source),
                 read_json(out / "models" / f"{env}_g{source}_{lab}.json"))
                for m, lab in labels.items() if m in getattr(args, "composing", labels)
            ]  # fmt: skip
        if getattr(args, "also_support", False):
            supported = getattr(args, "supported", labels)
            models += [(f"{m}_support", f"{lab}{SUPPORT}", rec) for m, lab, rec in models
                       if m.removesuffix("_composed") in supported]  # fmt: skip
        for method, label, record in models:
            result = read_json(out / "cells" / f"{env}_g{gamma}_{label}.json")
            if result is None or record is None:
                continue
            fields = dict(cell, method=method, model=label, train_s=record["train_s"],
                          eval_s=result["eval_s"], eval_one_s=result["eval_one_s"],
                          updates=record["best_step"])  # fmt: skip
            row = summary_row(result["rel_mse"], **fields)
            row["floor_median"] = float(np.nanmedian(result["floor"][1:]))
            row.update({k: result[k] for k in ("horizon", "tail_weight") if k in result})
            table.append(row)
            keys = ("floor", "true_mean", "true_std", "estimate_mean", "estimate_std")
            extra = {k: result[k] for k in keys if k in result}
            per_reward += _per_reward(cell, method, result["rel_mse"], extra)
            vs_k += [dict(cell, method=method, k=k, **_stats(result["rel_mse"])) for k in args.ks]
        n = 1 + args.num_goals  # every reward has its critic
        separate = read_critics(out, env, gamma, "separate", n, args.critic_chunk)
        if separate is not None:
            for method, k in {CRITIC_METHODS[0]: str(n), CRITIC_METHODS[1]: "1"}.items():
                if k in separate["rel_mse"]:
                    table.append(_critic_row(cell, method, separate, k, critics=n))
                    per_reward += _per_reward(cell, method, separate["rel_mse"][k])
            for k, rel in separate["rel_mse"].items():
                vs_k.append(dict(cell, method="critic", k=int(k), **_stats(rel)))
        multihead = read_critics(out, env, gamma, "multihead", n, args.critic_chunk)
        if multihead is not None:
            table.append(_critic_row(cell, "critic_multihead", multihead, "1", critics=1))
            per_reward += _per_reward(cell, "critic_multihead", multihead["rel_mse"]["1"])
    if table:
        write_csv(out / "table.csv", table)
        write_csv(out / "per_reward.csv", per_reward)
        write_csv(out / "vs_k.csv", vs_k)
        (out / "table.md").write_text(_markdown(table))
        from benchmarks.transfer.plots import plot_vs_k

        plot_vs_k(vs_k, out / "error_vs_k.png")
    return table


def _critic_row(cell, method, result: dict, k: str, critics: int) -> dict:
    """The table row of critics scored at budget ``k`` of a critics task's ``result``, charged
    the budget's updates of each of ``critics`` networks at the measured cost of one."""
    updates = result["budgets"][k]
    fields = dict(
        cell, method=method, model="critic", eval_s=result["eval_s"], updates=updates,
        train_s=updates * result["seconds_per_update"] * critics,
        train_wall_s=result["wall_s"][k],
    )  # fmt: skip
    return summary_row(result["rel_mse"][k], **fields)


def _stats(rel_mse) -> dict:
    row = summary_row(rel_mse)
    return {k: row[k] for k in ("median_rel_mse", "iqr_lo", "iqr_hi")}


def _per_reward(cell, method, rel_mse, columns: dict | None = None) -> list[dict]:
    """One row per reward column: its relative MSE and each of ``columns``' values."""
    rows = []
    for i, value in enumerate(rel_mse):
        row = dict(cell, method=method, reward="env" if i == 0 else f"goal{i - 1}", rel_mse=value)
        row.update({k: v[i] for k, v in (columns or {}).items()})
        rows.append(row)
    return rows


def _markdown(table) -> str:
    head = (
        "| env | γ | method | held-out median rel. MSE [IQR] | env reward rel. MSE "
        "| train s | eval s |\n|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {r['env']} | {r['gamma']} | {r['method']} | {r['median_rel_mse']:.3f} "
        f"[{r['iqr_lo']:.3f}, {r['iqr_hi']:.3f}] | {r['own_rel_mse']:.3f} | "
        f"{r['train_s']:.0f} | {r['eval_s']:.3f} |"
        for r in table
    ]
    return head + "\n".join(lines) + "\n"
