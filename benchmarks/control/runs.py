"""One control run: a recipe run with its method's and its protocol's overrides, a Ray task
that resumes from its checkpoint and refuses to mix protocols in one run directory."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.common.files import write_text_atomic
from benchmarks.common.recipe_config import recipe_config
from benchmarks.control.ablations import ABLATIONS
from benchmarks.control.methods import METHODS

if _both := sorted(METHODS.keys() & ABLATIONS.keys()):  # one label, one meaning
    raise ImportError(f"control methods defined twice (methods.py and ablations.py): {_both}")
ALL_METHODS = {**METHODS, **ABLATIONS}

# env -> threshold for "steps to threshold" (on the evaluation return, or with goal=True on
# the fraction of evaluation episodes that reach the goal: MountainCar's shaped return Σx says
# little), and what the env requires whatever the protocol (Reacher has no analytic reward for
# the γ-MVE value)
ENVS = {
    "pendulum": dict(threshold=-400.0, required=[]),
    "mountaincar": dict(threshold=0.5, goal=True, required=[]),
    "acrobot": dict(threshold=0.0, required=[]),
    "reacher": dict(threshold=-10.0, required=["gmve.reward=learned"]),
}


@dataclass(frozen=True)
class Run:
    """One planned run: where it goes and the recipe configuration it runs with."""

    env: str
    method: str
    seed: int
    frames: int
    run_dir: str
    config: str  # "sac" or "sac_gmve"
    overrides: tuple[str, ...]  # without resume=true, which the run adds if it resumes


def method_overrides(protocol: dict, env: str, method: str) -> list[str]:
    """Every override of ``method``'s runs on ``env`` under ``protocol`` but the run's own
    (env, seed, budget, run directory): the protocol's, the env's, the method's, the
    protocol's last ones, in that order (a later one wins)."""
    _, extra = ALL_METHODS[method]
    return [
        *protocol["overrides"],
        *protocol["env_overrides"].get(env, []),
        *ENVS[env]["required"],
        *extra,
        *protocol["last_overrides"],
    ]


def plan_run(protocol: dict, env: str, method: str, seed: int, frames: int, run_dir) -> Run:
    """The :class:`Run` of ``method`` on ``env`` with ``seed`` and ``frames`` steps."""
    if method not in ALL_METHODS:
        raise SystemExit(f"unknown method {method!r}; choose from {sorted(ALL_METHODS)}")
    if env not in ENVS:
        raise SystemExit(f"unknown env {env!r}; choose from {sorted(ENVS)}")
    overrides = [
        *method_overrides(protocol, env, method),
        f"env={env}",
        f"seed={seed}",
        f"collector.total_frames={frames}",
        f"run_dir={run_dir}",
    ]
    config, _ = ALL_METHODS[method]
    return Run(env, method, seed, frames, str(run_dir), config, tuple(overrides))


def run_one(run: Run) -> dict:
    """One recipe run (a Ray task): holds the run directory's lock while it trains — resuming
    from its checkpoint if an earlier attempt left one — and writes curve.csv and summary.json.
    A run that another sweep on the same ``--out`` finished after this one planned it is not run
    again: its summary is returned as it is, with ``reused=True``.
    """
    os.environ["TQDM_DISABLE"] = "1"
    import torch

    torch.set_num_threads(1)  # as in a Ray task, also under another runner

    from recipes.sac_gmve import train
    from torchrl_gamma.recipes.run_lock import RunDirLock

    run_dir = Path(run.run_dir)
    with RunDirLock(run_dir):  # taken before the resume check: no other writer from here on
        if (run_dir / "summary.json").exists() and check_same_protocol(run) == "reuse":
            # finished by another sweep on this --out after this one planned it: resuming would
            # "train" from its last frame and overwrite its summary (wall time, resume point)
            return {**json.loads((run_dir / "summary.json").read_text()), "reused": True}
        overrides = list(run.overrides)
        if (run_dir / "checkpoints" / "last.pt").exists():
            overrides.append("resume=true")
        summary = train(recipe_config(run.config, overrides), lock=False)
        history = torch.load(summary["checkpoint"], weights_only=False)["history"]
        with open(run_dir / "curve.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["frames", "eval_return", "eval_terminated"])
            for h in history:
                if "eval/return" in h:
                    w.writerow([h["frames"], h["eval/return"], h.get("eval/terminated", "")])
        summary.update(env=run.env, method=run.method, seed=run.seed, overrides=overrides)
        write_text_atomic(run_dir / "summary.json", json.dumps(summary, indent=1))
    return summary


def parse_frames(text: str | None, envs) -> dict:
    """``--frames``: ``None`` (no change), ``"N"`` (every env N steps) or ``"env=N,..."``
    (those envs N steps) -> ``{env: N}``.

    Example:
        >>> parse_frames("mountaincar=30000", ["pendulum", "mountaincar"])
        {'mountaincar': 30000}
    """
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


def check_same_protocol(run: Run) -> str:
    """A finished run is reused only if it ran with the overrides this sweep would give it
    (budget, protocol, method): otherwise two protocols would mix in one table. Returns
    ``"reuse"``, or ``"extend"`` where the only difference is a smaller budget (the run goes on
    from its last checkpoint: the recipe's ``collector.total_frames`` is not part of what a
    checkpoint must match). An extended run is the same protocol as a fresh longer one, not
    the same trajectory: at the resume the collector starts a new episode
    (``docs/results/control/extension_check/``)."""
    run_dir = Path(run.run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    recorded = summary.get("overrides", [])

    def kept(overrides):  # where and whether it resumed say nothing about the protocol
        return [o for o in overrides if o != "resume=true" and not o.startswith("run_dir=")]

    def unbudgeted(overrides):
        return [o for o in overrides if not o.startswith("collector.total_frames=")]

    planned, recorded = kept(run.overrides), kept(recorded)
    if planned == recorded:
        return "reuse"
    if unbudgeted(planned) == unbudgeted(recorded) and summary["frames"] < run.frames:
        return "extend"
    missing = [o for o in planned if o not in recorded]
    extra = [o for o in recorded if o not in planned]
    raise SystemExit(
        f"{run_dir} finished under other overrides than this sweep gives it (this sweep "
        f"adds {missing}, the run had {extra}): a different budget or protocol — give this "
        "sweep its own --out, or delete the run to redo it"
    )


def read_curve(run_dir: Path):
    """``(frames, eval returns, fractions of eval episodes terminated)`` of one run; the last
    is NaN for runs from before it was recorded."""
    with open(run_dir / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    goal = [float(r["eval_terminated"]) if r.get("eval_terminated") else np.nan for r in rows]
    return [int(r["frames"]) for r in rows], [float(r["eval_return"]) for r in rows], goal
