"""The control benchmark's analysis: curves, the table and the figures from finished runs.

Outputs in ``<out>``: ``curves.csv`` (every evaluation of every seed), ``table.csv`` / ``table.md``
(final return, area under the curve, steps to the env's threshold, 95 % bootstrap intervals
over seeds; ``wall_s``: mean wall time of the runs that were not resumed, ``wall_vs_base``: its
ratio to that of the SAC runs of the method's own sweep, ``wall_base``), ``runs.csv`` (each
run's frames, wall time and the frame it resumed from) and ``curves.png`` (mean and bootstrap
band per method, one panel per env); for the ablations that log scalars
(:data:`~benchmarks.control.ablations.LOGGED`), ``<name>.csv`` and ``<name>.png``.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.common.csvio import write_csv
from benchmarks.common.stats import (
    area_under_curve,
    bootstrap_ci,
    iqm_ci,
    probability_of_improvement_ci,
    steps_to_threshold,
)
from benchmarks.control.ablations import LOGGED
from benchmarks.control.methods import wall_baseline
from benchmarks.control.runs import ENVS, read_curve


def _fmt(mean, lo, hi, digits=0):
    if not np.isfinite(mean):
        return "never"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


@dataclass
class Found:
    """One method's finished runs on one env: evaluation frames, returns and goal fractions
    ``[seeds, evaluations]``, the wall times of the runs not resumed, the seeds."""

    frames: list
    curves: np.ndarray
    goals: np.ndarray
    walls: list
    seeds: list


def collect(runs: Path, env: str, method: str, seeds, curve_rows: list, run_rows: list):
    """The finished runs of ``method`` on ``env`` under ``runs`` (a :class:`Found`, or None
    when none finished); their evaluations and run records are appended to the row lists."""
    curves, goals, frames, walls, ran = [], [], None, [], []
    for seed in seeds:
        run_dir = runs / env / method / f"seed{seed}"
        if not (run_dir / "summary.json").exists():
            continue
        summary = json.loads((run_dir / "summary.json").read_text())
        run_rows.append(
            dict(
                env=env,
                method=method,
                seed=seed,
                frames=summary["frames"],
                wall_time_s=summary["wall_time_s"],
                resumed_from_frames=summary["resumed_from_frames"],
            )
        )
        if not summary["resumed_from_frames"]:  # a resumed run timed only its rest
            walls.append(summary["wall_time_s"])
        f, r, g = read_curve(run_dir)
        frames = f if frames is None else frames
        if f != frames:
            raise RuntimeError(f"{run_dir}: evaluation frames {f} differ from {frames}")
        curves.append(r)
        goals.append(g)
        ran.append(seed)
        curve_rows += [
            dict(env=env, method=method, seed=seed, frames=a, eval_return=b, goal=c)
            for a, b, c in zip(f, r, g, strict=True)
        ]
    return Found(frames, np.array(curves), np.array(goals), walls, ran) if curves else None


def against_baseline(found: Found, base: Found | None) -> tuple[dict, int]:
    """P(AUC > baseline's) and the steps to the baseline's mean final return (and their ratio
    to the baseline's own), on the seeds both finished: a sweep in progress must not compare
    one method's seeds with another set of the baseline's. NaN without a comparable baseline.
    Returns the values and the number of seeds compared."""
    vs = dict(p_improve=np.nan, p_improve_lo=np.nan, p_improve_hi=np.nan)
    vs.update(steps_to_base_final=np.nan, base_steps_to_final=np.nan, frac_base_steps=np.nan)
    common = [s for s in found.seeds if base is not None and s in base.seeds]
    if base is None or base is found or base.frames != found.frames or not common:
        return vs, len(common)
    frames = found.frames
    ours_at = [found.seeds.index(s) for s in common]
    base_curves = base.curves[[base.seeds.index(s) for s in common]]
    base_aucs = area_under_curve(frames, base_curves)
    p = probability_of_improvement_ci(area_under_curve(frames, found.curves)[ours_at], base_aucs)
    vs.update(p_improve=p[0], p_improve_lo=p[1], p_improve_hi=p[2])
    target = base_curves[:, -1].mean()  # the baseline's mean final return
    ours = steps_to_threshold(frames, found.curves[ours_at].mean(0, keepdims=True), target)[0]
    theirs = steps_to_threshold(frames, base_curves.mean(0, keepdims=True), target)[0]
    vs.update(steps_to_base_final=ours, base_steps_to_final=theirs, frac_base_steps=ours / theirs)
    return vs, len(common)


def interval(name: str, estimate) -> dict:
    """``{name, name_lo, name_hi}`` of a ``(point, low, high)`` estimate, as floats."""
    point, low, high = (float(v) for v in estimate)
    return {name: point, f"{name}_lo": low, f"{name}_hi": high}


def table_row(
    env: str, method: str, found: Found, base: Found | None, baseline: str, wall: Found | None
) -> dict:
    """One row of ``table.csv`` (see :func:`analyse`); ``wall``: the runs of the SAC label
    of ``method``'s sweep (:func:`~benchmarks.control.methods.wall_baseline`)."""
    threshold, on_goal = ENVS[env]["threshold"], ENVS[env].get("goal", False)
    frames, curves = found.frames, found.curves
    final = bootstrap_ci(curves[:, -1])
    aucs = area_under_curve(frames, curves)
    auc, iqm = bootstrap_ci(aucs), iqm_ci(aucs)
    measured = found.goals if on_goal else curves
    # runs from before the goal was recorded: NaN, never counted as reaching it
    steps = steps_to_threshold(frames, np.nan_to_num(measured, nan=-np.inf), threshold)
    reached = np.isfinite(steps)
    # seeds that never reach it count as the budget (a censored, optimistic number)
    censored = np.where(reached, steps, frames[-1])
    st = bootstrap_ci(censored) if reached.any() else (np.inf,) * 3
    vs, compared = against_baseline(found, base)
    return dict(
        env=env,
        method=method,
        seeds=len(curves),
        frames=frames[-1],
        **interval("final", final),
        **interval("auc", auc),
        threshold=threshold,
        threshold_on="goal fraction" if on_goal else "return",
        reached=f"{int(reached.sum())}/{len(curves)}",
        **interval("steps", st),
        **interval("auc_iqm", iqm),
        baseline=baseline,
        **{k: float(v) for k, v in vs.items()},
        compared_seeds=compared if method != baseline else 0,
        # mean wall time of the seeds that ran in one go (as recorded: what else ran on the
        # machine is the sweep's to say), and how many those were
        wall_s=float(np.mean(found.walls)) if found.walls else np.nan,
        wall_s_runs=len(found.walls),
        # ... against the SAC runs of the same sweep
        wall_base=wall_baseline(method),
        wall_vs_base=_wall_ratio(found, wall),
    )


def _wall_ratio(found: Found, wall: Found | None) -> float:
    if wall is None or not found.walls or not wall.walls:
        return np.nan
    return float(np.mean(found.walls) / np.mean(wall.walls))


def analyse(
    out: Path, envs, methods, seeds, baseline: str = "sac", runs: Path | None = None
) -> list[dict]:
    """Curves CSV, table (CSV + markdown) and the figure in ``out`` from the finished runs in
    ``runs`` (default ``out/runs``), laid out as ``<env>/<method>/seed<k>``.

    Per env and method, over seeds (rliable's stratified bootstrap, 95 %): mean final return
    and AUC with intervals, the AUC's IQM, steps to the env's threshold, and against
    ``baseline`` (when it ran), on the seeds both finished (``compared_seeds``): P(method's
    AUC > baseline's) and the steps the method's mean curve needs to reach the baseline's mean
    final return, as a fraction of the baseline's own.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out, runs = Path(out), Path(runs) if runs is not None else Path(out) / "runs"
    out.mkdir(parents=True, exist_ok=True)
    rows, table, run_rows = [], [], []
    fig, axes = plt.subplots(1, len(envs), figsize=(4.5 * len(envs), 3.6), squeeze=False)
    # matplotlib's ten default colours, or twenty where more methods would repeat one
    palette = plt.cm.tab20.colors if len(methods) > 10 else plt.cm.tab10.colors
    for ax, env in zip(axes[0], envs, strict=True):
        found = {m: collect(runs, env, m, seeds, rows, run_rows) for m in methods}
        found = {m: f for m, f in found.items() if f is not None}
        walls = {b: found.get(b) for b in {wall_baseline(m) for m in found}}
        for b in [b for b, f in walls.items() if f is None]:  # not a method: not in the rows
            walls[b] = collect(runs, env, b, seeds, [], [])
        for i, (method, f) in enumerate(found.items()):
            colour = palette[i % len(palette)]
            mean, lo, hi = bootstrap_ci(f.curves)
            ax.plot(f.frames, mean, color=colour, label=f"{method} ({len(f.curves)} seeds)")
            ax.fill_between(f.frames, lo, hi, color=colour, alpha=0.2)
            base, wall = found.get(baseline), walls[wall_baseline(method)]
            table.append(table_row(env, method, f, base, baseline, wall))
        if not ENVS[env].get("goal", False):
            ax.axhline(ENVS[env]["threshold"], color="grey", lw=0.8, ls=":")
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("deterministic eval return")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)
    if rows:
        write_csv(out / "curves.csv", rows)
        write_csv(out / "runs.csv", run_rows)
    if table:
        write_csv(out / "table.csv", table)
        (out / "table.md").write_text(table_markdown(table))
        print(table_markdown(table))
    return table


def table_markdown(table: list[dict]) -> str:
    """The table as markdown: mean [95 % interval] over seeds; IQM of the AUC; against the
    baseline, P(AUC > baseline's) and the fraction of the baseline's steps needed to reach its
    final return (< 1: faster; "never": not reached in the budget)."""
    lines = [
        "| env | method | seeds | final return | AUC (mean return) | AUC IQM | steps to threshold "
        "(reached) | P(AUC > base) | steps to base's final (× base's) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t in table:
        steps = _fmt(t["steps"], t["steps_lo"], t["steps_hi"])
        what = "goal reached in a fraction" if t["threshold_on"] != "return" else "return"
        if np.isnan(t["p_improve"]):
            p_improve = frac = "–"
        else:
            p_improve = _fmt(t["p_improve"], t["p_improve_lo"], t["p_improve_hi"], 2)
            frac = (
                f"{t['steps_to_base_final']:.0f} ({t['frac_base_steps']:.2f}×)"
                if np.isfinite(t["frac_base_steps"])
                else "never"
            )
        lines.append(
            f"| {t['env']} | {t['method']} | {t['seeds']} | "
            f"{_fmt(t['final'], t['final_lo'], t['final_hi'])} | "
            f"{_fmt(t['auc'], t['auc_lo'], t['auc_hi'])} | "
            f"{_fmt(t['auc_iqm'], t['auc_iqm_lo'], t['auc_iqm_hi'])} | "
            f"{steps} ({what} ≥ {t['threshold']:g}: {t['reached']}) | {p_improve} | {frac} |"
        )
    return "\n".join(lines) + "\n"


def logged_scalars(
    out: Path, envs, seeds, method: str = "gmve_diag", runs: Path | None = None
) -> list[dict]:
    """Scalars that ``method``'s runs logged through the recipe's CSV logger (:data:`LOGGED`:
    the learned-vs-oracle target diagnostic of ``gmve.oracle_diagnostic``, STEVE's weights),
    per env, seed and logged step: ``<name>.csv`` and ``<name>.png`` (mean over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    group, metrics, name, title = LOGGED[method]
    out, runs = Path(out), Path(runs) if runs is not None else Path(out) / "runs"
    rows = []
    for env in envs:
        for seed in seeds:
            logs = runs / env / method / f"seed{seed}" / "logs"
            for metric in metrics:
                for path in logs.rglob(f"{group}/{metric}.csv"):
                    for line in path.read_text().splitlines():
                        step, value = line.split(",")[:2]
                        rows.append(
                            dict(
                                env=env,
                                seed=seed,
                                frames=int(float(step)),
                                metric=metric,
                                value=float(value),
                            )
                        )
    if not rows:
        return rows
    write_csv(out / f"{name}.csv", rows)
    envs_seen = sorted({r["env"] for r in rows})
    fig, axes = plt.subplots(1, len(envs_seen), figsize=(5 * len(envs_seen), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs_seen, strict=True):
        for metric in metrics:
            pts = defaultdict(list)
            for r in rows:
                if r["env"] == env and r["metric"] == metric:
                    pts[r["frames"]].append(r["value"])
            frames = sorted(pts)
            ax.plot(frames, [np.mean(pts[f]) for f in frames], label=metric)
        ax.axhline(0, color="grey", lw=0.8)
        ax.set_title(f"{env}: {title} ({method})")
        ax.set_xlabel("environment steps")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"{name}.png", dpi=110)
    plt.close(fig)
    return rows
