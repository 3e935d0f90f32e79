"""Sample efficiency: SAC vs SAC + MVE vs SAC + γ-MVE, several seeds, equal env-step budgets.

Every run is the recipe itself (``recipes/sac_gmve.py:train``) with the method's overrides, so the
methods differ only in their value targets. Runs go to ``<out>/runs/<env>/<method>/seed<k>``;
a finished run (``summary.json``) is skipped and an interrupted one resumes from its checkpoint,
so the script can be killed and started again. Runs execute as Ray tasks (``_runner.py``: one
CPU and one torch thread each) on a local Ray instance of ``--workers`` CPUs, or on a cluster
with ``--address`` (README: Running on a cluster); each holds its run directory's lock.

    python benchmarks/control.py                      # the README's run (see its budget)
    python benchmarks/control.py --envs pendulum --methods sac,gmve --seeds 0,1,2 --workers 2
    python benchmarks/control.py --smoke              # tiny (CI): CSV, table and PNG
    python benchmarks/control.py --address auto --seeds 0,1,2,3,4   # on a running Ray cluster
    python benchmarks/control.py --evidence --sweep '' --seeds 0,1,2,3,4 --out results/control_ev

Outputs in ``<out>``: ``curves.csv`` (every evaluation of every seed), ``table.csv`` / ``table.md``
(final return, area under the curve, steps to the env's threshold, 95 % bootstrap intervals
over seeds; ``wall_s``: mean wall time of the runs that were not resumed), ``runs.csv`` (each
run's frames, wall time and the frame it resumed from) and ``curves.png`` (mean and bootstrap
band per method, one panel per env).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(BENCH))
from _csvio import write_csv  # noqa: E402
from _runner import add_runner_arguments, run_tasks  # noqa: E402
from _stats import (  # noqa: E402
    area_under_curve,
    bootstrap_ci,
    iqm_ci,
    probability_of_improvement_ci,
    steps_to_threshold,
)

# The paper's γ-MVE setting (H-step value, one γ-model sample per target), the recipe's default
# until issue 13's fourth round; every sweep method defined against it pins it (``_paper``), so
# the tables of those rounds rerun unchanged under today's defaults (STEVE's weights, M = 4).
PAPER = ["gmve.horizon_weighting=none", "gmve.num_samples=1"]


def _paper(*overrides: str) -> list[str]:
    """``overrides`` on top of :data:`PAPER`; a key set in both is the method's, and appears once
    in the overrides a run records."""
    keys = {o.split("=", 1)[0] for o in overrides}
    return [*(o for o in PAPER if o.split("=", 1)[0] not in keys), *overrides]


# method -> (recipe config, overrides)
METHODS = {
    "sac": ("sac", []),
    "mve": ("sac_gmve", ["+preset=mve"]),
    # the recipe's defaults: model γ 0.8, γ̃ 0.99, H = 1, STEVE's weights over M = 4 rollouts
    "gmve": ("sac_gmve", []),
    "gmve_paper": ("sac_gmve", PAPER),  # the paper's setting: H-step value, M = 1
    "gmve_g0.5": ("sac_gmve", _paper("gmve.model_gamma=0.5")),
    "gmve_g0.95": ("sac_gmve", _paper("gmve.model_gamma=0.95")),
    "gmve_h3": ("sac_gmve", _paper("gmve.horizon=3")),
    "gmve_fm": ("sac_gmve", _paper("gamma_model=flow_matching")),  # TD²-CFM γ-model
    # faster target network for the γ-model: generative TD propagates once per ~1/τ updates
    "gmve_tau0.05": ("sac_gmve", _paper("gamma_model.tau=0.05")),
    "gmve_m8": ("sac_gmve", _paper("gmve.num_samples=8")),  # 8 γ-model samples per target
    # fix candidates: TD(0) mixed out linearly over 2,000 updates after the warm-up (a ramp,
    # not a step), alone and with 8 γ-model samples per target
    "gmve_ramp": ("sac_gmve", _paper("gmve.switch_on_updates=2000")),
    "gmve_m8_ramp": ("sac_gmve", _paper("gmve.switch_on_updates=2000", "gmve.num_samples=8")),
    "gmve_oracle_ramp": (
        "sac_gmve",
        _paper("gamma_model=simulator", "gmve.switch_on_updates=2000"),
    ),
    # STEVE-style inverse-variance weights over the TD(0) and γ-MVE candidates, per transition
    # (variances over 4 rollouts × 2 target critics), after the warm-up and from the first update
    "gmve_steve": (
        "sac_gmve",
        _paper("gmve.horizon_weighting=inverse_variance", "gmve.num_samples=4"),
    ),
    "gmve_steve_now": (
        "sac_gmve",
        _paper(
            "gmve.horizon_weighting=inverse_variance", "gmve.num_samples=4", "gmve.warmup_updates=0"
        ),
    ),
    # the control for STEVE: TD(0) with V(s') averaged over the same 4 next actions, no model
    "gmve_td0_m4": ("sac_gmve", ["gmve.horizon_weighting=[1.0,0.0]", "gmve.num_samples=4"]),
    # MVE's mean over horizons (Feinberg et al. 2018): at H = 1, ½ TD(0) + ½ γ-MVE, same a'
    "gmve_mean": ("sac_gmve", _paper("gmve.horizon_weighting=mean")),
    # next candidates (round 3's reading): the 4-action averaging that helps Pendulum with
    # (part of) the γ-model that helps Acrobot
    "gmve_mean_m4": ("sac_gmve", _paper("gmve.horizon_weighting=mean", "gmve.num_samples=4")),
    "gmve_w75_m4": ("sac_gmve", ["gmve.horizon_weighting=[0.75,0.25]", "gmve.num_samples=4"]),
    # the expansion's correction to TD(0) kept in proportion to how far it stands out of its
    # Monte-Carlo noise, per transition (β = max(0, 1 - (s²/M) / d̄²), 4 rollouts; round 5)
    "gmve_shrink": ("sac_gmve", ["gmve.horizon_weighting=shrinkage", "gmve.num_samples=4"]),
    # the paper's squared critic loss (Algorithm 3: ½(Q - y)²) instead of TorchRL's Huber, whose
    # ±1 gradients fit a noisy target's median, not the mean Theorem 2 gives (issue 13, round 5)
    "sac_l2": ("sac", ["optim.loss_function=l2"]),
    "gmve_l2": ("sac_gmve", ["optim.loss_function=l2"]),
    "gmve_paper_l2": ("sac_gmve", [*PAPER, "optim.loss_function=l2"]),
    "gmve_oracle_l2": ("sac_gmve", _paper("gamma_model=simulator", "optim.loss_function=l2")),
    # gmve, plus the learned-vs-oracle target diagnostic on logged steps (same training)
    "gmve_diag": ("sac_gmve", _paper("gmve.oracle_diagnostic=true")),
    # the oracle γ-model (exact samples by simulation under the live actor; issue 13)
    "gmve_oracle": ("sac_gmve", _paper("gamma_model=simulator")),
    "gmve_oracle_m8": ("sac_gmve", _paper("gamma_model=simulator", "gmve.num_samples=8")),
    # ... with γ-MVE targets from the first update (no TD(0) warm-up, no abrupt switch-on)
    "gmve_oracle_m8_now": (
        "sac_gmve",
        _paper("gamma_model=simulator", "gmve.num_samples=8", "gmve.warmup_updates=0"),
    ),
}
# env -> frames budget, threshold for "steps to threshold" (on the evaluation return, or with
# goal=True on the fraction of evaluation episodes that reach the goal: MountainCar's
# shaped return Σx says little), overrides for all methods.
# Pendulum runs the recipe's defaults. The 4,000-frame budgets (3,000 updates) shorten the
# γ-model's schedule so that γ-MVE is on for the last 2,000 updates: γ burn-in 500, ramp 500,
# TD(0) warm-up 1,000 (recipe defaults: 1,000 / 1,000 / 2,000). The γ-model settings are
# ignored by SAC.
SHORT = [
    "++gamma_model.burn_in_steps=500",  # ++: set, or add to groups without it (simulator)
    "++gamma_model.ramp_steps=500",
    "gmve.warmup_updates=1000",
]
# ``required``: what the env itself needs whatever the budget (Reacher has no analytic reward
# for the γ-MVE value); the only overrides of the --evidence protocol.
ENVS = {
    "pendulum": dict(frames=6000, threshold=-400.0, overrides=[], required=[]),
    "mountaincar": dict(frames=4000, threshold=0.5, goal=True, overrides=SHORT, required=[]),
    "acrobot": dict(frames=4000, threshold=0.0, overrides=SHORT, required=[]),
    "reacher": dict(
        frames=4000,
        threshold=-10.0,
        overrides=[*SHORT, "gmve.reward=learned"],
        required=["gmve.reward=learned"],
    ),
}
# issue 13's evidence protocol (--evidence): every env this many steps, the recipe's own
# γ-model schedule (burn-in 1,000, ramp 1,000, TD(0) warm-up 2,000), only ``required`` changed
EVIDENCE_FRAMES = 10_000
COMMON = [
    "logger.backend=csv",
    "logger.eval_every=500",
    "logger.eval_episodes=5",
    "collector.frames_per_batch=100",
    "checkpoint.every=1000",
]
SMOKE = [
    "collector.init_random_frames=100",
    "replay_buffer.batch_size=32",
    "network.hidden_sizes=[32,32]",
    "++gamma_model.hidden_sizes=[16]",
    "++gamma_model.num_layers=2",
    "++gamma_model.batch_size=32",
    "++gamma_model.burn_in_steps=20",
    "++gamma_model.ramp_steps=20",
    "gmve.warmup_updates=50",
    "logger.eval_every=100",
    "logger.eval_episodes=1",
    "checkpoint.every=100",
]


def run_overrides(
    env: str, method: str, seed: int, frames: int, run_dir: Path, smoke: bool, evidence=False
):
    name, extra = METHODS[method]
    env_overrides = ENVS[env]["required" if evidence else "overrides"]
    overrides = [*COMMON, *env_overrides, *extra, *(SMOKE if smoke else [])]
    overrides += [
        f"env={env}",
        f"seed={seed}",
        f"collector.total_frames={frames}",
        f"run_dir={run_dir}",
    ]
    if (run_dir / "checkpoints" / "last.pt").exists():
        overrides.append("resume=true")
    return name, overrides


def run_one(
    env: str, method: str, seed: int, frames: int, run_dir: str, smoke: bool, evidence=False
) -> dict:
    """One recipe run (a Ray task): holds the run directory's lock while it trains — resuming
    from its checkpoint if an earlier attempt left one — and writes curve.csv and summary.json.
    A run that another sweep on the same ``--out`` finished after this one planned it is not run
    again: its summary is returned as it is, with ``reused=True``.
    """
    os.environ["TQDM_DISABLE"] = "1"
    import torch
    from hydra import compose, initialize_config_dir

    torch.set_num_threads(1)
    from recipes.sac_gmve import train
    from torchrl_gamma.recipes.run_lock import RunDirLock

    run_dir = Path(run_dir)
    with RunDirLock(run_dir):  # taken before the resume check: no other writer from here on
        job = (env, method, seed, frames, str(run_dir), smoke, evidence)
        if (run_dir / "summary.json").exists() and check_same_protocol(run_dir, job) == "reuse":
            # finished by another sweep on this --out after this one planned it: resuming would
            # "train" from its last frame and overwrite its summary (wall time, resume point)
            return {**json.loads((run_dir / "summary.json").read_text()), "reused": True}
        name, overrides = run_overrides(env, method, seed, frames, run_dir, smoke, evidence)
        with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config"), version_base="1.3"):
            cfg = compose(name, overrides=overrides)
        summary = train(cfg, lock=False)
        history = torch.load(summary["checkpoint"], weights_only=False)["history"]
        with open(run_dir / "curve.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["frames", "eval_return", "eval_terminated"])
            for h in history:
                if "eval/return" in h:
                    w.writerow([h["frames"], h["eval/return"], h.get("eval/terminated", "")])
        summary.update(env=env, method=method, seed=seed, overrides=overrides)
        _write_atomic(run_dir / "summary.json", json.dumps(summary, indent=1))
    return summary


def parse_frames(text: str | None, envs) -> dict:
    """``--frames``: ``None`` (each env's budget), ``"N"`` (every env N steps) or
    ``"env=N,..."`` (those envs N steps, the others their budget) -> ``{env: N}``."""
    if not text:
        return {}
    if text.isdigit():
        return dict.fromkeys(envs, int(text))
    budgets = {}
    for item in text.split(","):
        env, _, n = item.partition("=")
        if env not in ENVS or not n.isdigit() or int(n) <= 0:
            raise SystemExit(
                f"--frames {text!r}: give a positive int (every env) or env=N pairs with env in "
                f"{sorted(ENVS)}, e.g. --frames mountaincar=30000"
            )
        budgets[env] = int(n)
    return budgets


def check_same_protocol(run_dir: Path, job: tuple) -> str:
    """A finished run is reused only if it ran with the overrides this sweep would give it
    (budget, protocol, method): otherwise two protocols would mix in one table. Returns
    ``"reuse"``, or ``"extend"`` where the only difference is a smaller budget (the run goes on
    from its last checkpoint: the recipe's ``collector.total_frames`` is not part of what a
    checkpoint must match). An extended run is the same protocol as a fresh longer one, not
    the same trajectory: at the resume the collector starts a new episode (measured: a
    300-frame smoke run extended to 400 and a fresh 400-frame run part at the evaluation
    after 300 frames)."""
    env, method, seed, frames, _, smoke, evidence = job
    _, planned = run_overrides(env, method, seed, frames, run_dir, smoke, evidence)
    summary = json.loads((run_dir / "summary.json").read_text())
    recorded = summary.get("overrides", [])

    def kept(overrides):  # where and whether it resumed say nothing about the protocol
        return [o for o in overrides if o != "resume=true" and not o.startswith("run_dir=")]

    def unbudgeted(overrides):
        return [o for o in overrides if not o.startswith("collector.total_frames=")]

    planned, recorded = kept(planned), kept(recorded)
    if planned == recorded:
        return "reuse"
    if unbudgeted(planned) == unbudgeted(recorded) and summary["frames"] < frames:
        return "extend"
    missing = [o for o in planned if o not in recorded]
    extra = [o for o in recorded if o not in planned]
    raise SystemExit(
        f"{run_dir} finished under other overrides than this sweep gives it (this sweep "
        f"adds {missing}, the run had {extra}): a different budget or protocol — give this "
        "sweep its own --out, or delete the run to redo it"
    )


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def read_curve(run_dir: Path):
    """``(frames, eval returns, fractions of eval episodes terminated)`` of one run; the last
    is NaN for runs from before it was recorded."""
    with open(run_dir / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    goal = [float(r["eval_terminated"]) if r.get("eval_terminated") else np.nan for r in rows]
    return [int(r["frames"]) for r in rows], [float(r["eval_return"]) for r in rows], goal


def _fmt(mean, lo, hi, digits=0):
    if not np.isfinite(mean):
        return "never"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def analyse(out: Path, envs, methods, seeds, baseline: str = "sac") -> list[dict]:
    """Curves CSV, table (CSV + markdown) and the figure from the finished runs.

    Per env and method, over seeds (rliable's stratified bootstrap, 95 %): mean final return
    and AUC with intervals, the AUC's IQM, steps to the env's threshold, and against
    ``baseline`` (when it ran), on the seeds both finished (``compared_seeds``): P(method's
    AUC > baseline's) and the steps the method's mean curve needs to reach the baseline's mean
    final return, as a fraction of the baseline's own.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, table, runs = [], [], []
    fig, axes = plt.subplots(1, len(envs), figsize=(4.5 * len(envs), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs, strict=True):
        threshold, on_goal = ENVS[env]["threshold"], ENVS[env].get("goal", False)
        found = {}
        for method in methods:
            curves, goals, frames, walls, ran = [], [], None, [], []
            for seed in seeds:
                run_dir = out / "runs" / env / method / f"seed{seed}"
                if not (run_dir / "summary.json").exists():
                    continue
                summary = json.loads((run_dir / "summary.json").read_text())
                runs.append(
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
                rows += [
                    dict(env=env, method=method, seed=seed, frames=a, eval_return=b, goal=c)
                    for a, b, c in zip(f, r, g, strict=True)
                ]
            if curves:
                found[method] = (frames, np.array(curves), np.array(goals), walls, ran)
        base = found.get(baseline)
        for method, (frames, curves, goals, walls, ran) in found.items():
            mean, lo, hi = bootstrap_ci(curves)
            ax.plot(frames, mean, label=f"{method} ({len(curves)} seeds)")
            ax.fill_between(frames, lo, hi, alpha=0.2)
            final = bootstrap_ci(curves[:, -1])
            aucs = area_under_curve(frames, curves)
            auc, iqm = bootstrap_ci(aucs), iqm_ci(aucs)
            measured = goals if on_goal else curves
            # runs from before the goal was recorded: NaN, never counted as reaching it
            steps = steps_to_threshold(frames, np.nan_to_num(measured, nan=-np.inf), threshold)
            reached = np.isfinite(steps)
            # seeds that never reach it count as the budget (a censored, optimistic number)
            censored = np.where(reached, steps, frames[-1])
            st = bootstrap_ci(censored) if reached.any() else (np.inf,) * 3
            vs = dict(p_improve=np.nan, p_improve_lo=np.nan, p_improve_hi=np.nan)
            vs.update(
                steps_to_base_final=np.nan, base_steps_to_final=np.nan, frac_base_steps=np.nan
            )
            # against the baseline on the seeds both finished: a sweep in progress must not
            # compare one method's seeds with another set of the baseline's
            common = [s for s in ran if base is not None and s in base[4]]
            if base is not None and method != baseline and base[0] == frames and common:
                ours_at = [ran.index(s) for s in common]
                base_curves = base[1][[base[4].index(s) for s in common]]
                base_aucs = area_under_curve(frames, base_curves)
                p = probability_of_improvement_ci(aucs[ours_at], base_aucs)
                vs.update(p_improve=p[0], p_improve_lo=p[1], p_improve_hi=p[2])
                target = base_curves[:, -1].mean()  # the baseline's mean final return
                mine = curves[ours_at].mean(0, keepdims=True)
                ours = steps_to_threshold(frames, mine, target)[0]
                theirs = steps_to_threshold(frames, base_curves.mean(0, keepdims=True), target)[0]
                vs.update(
                    steps_to_base_final=ours,
                    base_steps_to_final=theirs,
                    frac_base_steps=ours / theirs,
                )
            table.append(
                dict(
                    env=env,
                    method=method,
                    seeds=len(curves),
                    frames=frames[-1],
                    final=float(final[0]),
                    final_lo=float(final[1]),
                    final_hi=float(final[2]),
                    auc=float(auc[0]),
                    auc_lo=float(auc[1]),
                    auc_hi=float(auc[2]),
                    threshold=threshold,
                    threshold_on="goal fraction" if on_goal else "return",
                    reached=f"{int(reached.sum())}/{len(curves)}",
                    steps=float(st[0]),
                    steps_lo=float(st[1]),
                    steps_hi=float(st[2]),
                    auc_iqm=float(iqm[0]),
                    auc_iqm_lo=float(iqm[1]),
                    auc_iqm_hi=float(iqm[2]),
                    baseline=baseline,
                    **{k: float(v) for k, v in vs.items()},
                    compared_seeds=len(common) if method != baseline else 0,
                    # mean wall time of the seeds that ran in one go (as recorded: what else
                    # ran on the machine is the sweep's to say), and how many those were
                    wall_s=float(np.mean(walls)) if walls else np.nan,
                    wall_s_runs=len(walls),
                )
            )
        if not on_goal:
            ax.axhline(threshold, color="grey", lw=0.8, ls=":")
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("deterministic eval return")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)
    if rows:
        write_csv(out / "curves.csv", rows)
        write_csv(out / "runs.csv", runs)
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


DIAGNOSTICS = (
    "target_bias",
    "target_rmse",
    "target_noise_rmse",
    "target_noise_rmse_m",
    "td0_bias_vs_oracle",
    "td0_rmse_vs_oracle",
)


# logged scalars exported per method: (CSV logger group, metrics, output name, panel title)
LOGGED = {
    "gmve_diag": ("gmve_diag", DIAGNOSTICS, "diagnostic", "learned γ-MVE target − oracle's"),
    # STEVE's mean weight on each horizon's candidate (h0: TD(0), h1: the γ-MVE expansion)
    "gmve_steve": ("gmve", ("weight_h0", "weight_h1"), "steve_weights", "mean horizon weights"),
    # the shrinkage weighting's mean β (weight_h1) and 1 - β (weight_h0)
    "gmve_shrink": ("gmve", ("weight_h0", "weight_h1"), "shrink_weights", "mean horizon weights"),
}


def logged_scalars(out: Path, envs, seeds, method: str = "gmve_diag") -> list[dict]:
    """Scalars that ``method``'s runs logged through the recipe's CSV logger (:data:`LOGGED`:
    the learned-vs-oracle target diagnostic of ``gmve.oracle_diagnostic``, STEVE's weights),
    per env, seed and logged step: ``<name>.csv`` and ``<name>.png`` (mean over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    group, metrics, name, title = LOGGED[method]
    rows = []
    for env in envs:
        for seed in seeds:
            logs = out / "runs" / env / method / f"seed{seed}" / "logs"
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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="pendulum,mountaincar,acrobot,reacher")
    parser.add_argument("--methods", default="sac,mve,gmve")
    parser.add_argument("--sweep-env", default="pendulum", help="env of the γ/H sweep")
    parser.add_argument(
        "--sweep", default="gmve_g0.5,gmve_h3,gmve_fm", help="sweep methods ('' none)"
    )
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument(
        "--frames",
        default=None,
        help="override every env's budget (an int), or some envs' (env=N,...: e.g. "
        "mountaincar=30000); a finished run with a smaller budget and otherwise the same "
        "overrides is extended from its last checkpoint",
    )
    parser.add_argument(
        "--evidence",
        action="store_true",
        help=f"issue 13's protocol: every env {EVIDENCE_FRAMES:,} steps (or --frames), the "
        "recipe's own γ-model schedule, only what an env requires overridden (use its own --out)",
    )
    add_runner_arguments(parser)
    parser.add_argument("--out", default=str(ROOT / "results" / "control"))
    parser.add_argument("--analyse-only", action="store_true")
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.smoke:  # tiny defaults; flags given explicitly are kept
        smoke = dict(envs="pendulum", methods="sac,gmve", sweep="", seeds="0,1")
        for key, value in smoke.items():
            if getattr(args, key) == parser.get_default(key):
                setattr(args, key, value)
        args.frames = args.frames or "300"
    envs, methods = args.envs.split(","), args.methods.split(",")
    budgets = parse_frames(args.frames, envs)
    sweep = [m for m in args.sweep.split(",") if m]
    seeds = [int(s) for s in args.seeds.split(",")]
    for name in [*methods, *sweep]:
        if name not in METHODS:
            raise SystemExit(f"unknown method {name!r}; choose from {sorted(METHODS)}")
    for env in envs:
        if env not in ENVS:
            raise SystemExit(f"unknown env {env!r}; choose from {sorted(ENVS)}")
    out = Path(args.out)
    # Main methods for every seed first, then the sweep, seed by seed: a run cut short by the
    # clock leaves whole seeds of the main comparison.
    plan = [(seed, env, method) for seed in seeds for env in envs for method in methods]
    if args.sweep_env in envs:
        plan += [(seed, args.sweep_env, method) for seed in seeds for method in sweep]
    jobs = []
    for seed, env, method in plan:
        run_dir = out / "runs" / env / method / f"seed{seed}"
        frames = budgets.get(env) or (EVIDENCE_FRAMES if args.evidence else ENVS[env]["frames"])
        job = (env, method, seed, frames, str(run_dir), args.smoke, args.evidence)
        if not (run_dir / "summary.json").exists():
            jobs.append(job)
        elif not args.analyse_only and check_same_protocol(run_dir, job) == "extend":
            if not (run_dir / "checkpoints" / "last.pt").exists():
                print(
                    f"{run_dir}: finished at a smaller budget but its checkpoint is gone "
                    f"(checkpoints are not committed): it runs again from frame 0 to {frames}",
                    flush=True,
                )
            jobs.append(job)
    start = time.perf_counter()
    if jobs and not args.analyse_only:
        where = args.address or f"a local Ray instance of {args.workers} CPU(s)"
        print(f"{len(jobs)} runs to do, on {where}", flush=True)
        for _, s in run_tasks(run_one, jobs, workers=args.workers, address=args.address):
            resumed = f", resumed at {s['resumed_from_frames']}" if s["resumed_from_frames"] else ""
            if s.get("reused"):
                resumed += "; finished meanwhile by another sweep, kept as it was"
            print(
                f"[{time.perf_counter() - start:6.0f} s] {s['env']:12s} {s['method']:10s} "
                f"seed {s['seed']}: final {s['final_eval_return']:.1f} "
                f"({s['wall_time_s']:.0f} s{resumed})",
                flush=True,
            )
    ran = [*methods, *[m for m in sweep if args.sweep_env in envs]]
    analyse(out, envs, ran, seeds)
    for method in LOGGED:
        if method in ran:
            logged_scalars(out, envs, seeds, method)
    print(f"wrote {out}/curves.png, curves.csv, table.csv, table.md")


if __name__ == "__main__":
    main()
