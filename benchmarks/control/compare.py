"""Sample efficiency: SAC vs SAC + MVE vs SAC + γ-MVE, several seeds, equal env-step budgets.

Every run is the recipe itself (``recipes/sac_gmve.py:train``) with the method's overrides
(:mod:`benchmarks.control.methods`, :mod:`benchmarks.control.ablations`), so the methods
differ only in their value targets. A named protocol (``protocols/<name>.yaml``: envs,
methods, seeds, budgets, overrides) says what runs; flags override its values. Runs go to
``<runs>/<env>/<method>/seed<k>`` (``--runs``, default ``<out>/runs``); a finished run
(``summary.json``) is skipped and an interrupted one resumes from its checkpoint, so the script
can be killed and started again. Runs execute as Ray tasks (:mod:`benchmarks.common.runner`:
one CPU and one torch thread each) on a local Ray instance of ``--workers`` CPUs, or on a
cluster with ``--address``; each holds its run directory's lock.

    python -m benchmarks.control.compare                  # the evidence protocol (the default)
    python -m benchmarks.control.compare --protocol evidence_mc30k \
        --out docs/results/control/evidence_mc30k         # MountainCar, 30,000 steps
    python -m benchmarks.control.compare --envs pendulum --methods sac,gmve --seeds 0,1,2
    python -m benchmarks.control.compare --smoke          # tiny (tests): CSV, table and PNG
    python -m benchmarks.control.compare --address auto   # on a running Ray cluster
    python -m benchmarks.control.compare --analyse-only \
        --runs docs/results/control/evidence/runs --out /tmp/evidence   # tables only

Outputs in ``<out>``: see :mod:`benchmarks.control.analysis`, and ``meta.json`` (the command,
the commit, the protocol and every method's overrides per env).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from benchmarks import ROOT
from benchmarks.common.meta import write_meta
from benchmarks.common.protocols import load_protocol, protocol_names
from benchmarks.common.runner import add_runner_arguments, run_tasks
from benchmarks.control.ablations import LOGGED
from benchmarks.control.analysis import analyse, logged_scalars
from benchmarks.control.runs import (
    ALL_METHODS,
    ENVS,
    check_same_protocol,
    method_overrides,
    parse_frames,
    plan_run,
    run_one,
)

PROTOCOLS = Path(__file__).resolve().parent / "protocols"
# the evidence protocol: the table of docs/results/control.md
DEFAULT_PROTOCOL = "evidence"
LISTS = ("envs", "methods", "sweep", "seeds")  # protocol lists that are comma lists as flags
KEYS = (*LISTS, "sweep_env", "frames", "overrides", "env_overrides", "last_overrides", "wall_runs")


def load(name: str) -> dict:
    """The control protocol ``name`` (``protocols/<name>.yaml``), with the optional keys'
    defaults: no sweep, no overrides."""
    protocol = load_protocol(PROTOCOLS, name, KEYS)
    missing = [k for k in ("envs", "methods", "seeds", "frames") if k not in protocol]
    if missing:
        raise SystemExit(f"protocol {name!r} must set {missing}")
    optional = dict(sweep=[], sweep_env="pendulum", overrides=[], env_overrides={}, wall_runs={})
    return {**optional, "last_overrides": [], **protocol}


def protocol_of(argv) -> dict:
    """The protocol the command line names: ``--protocol``, ``--smoke`` (the smoke protocol) or
    ``--evidence`` (the evidence protocol, as older commands say), else the default."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--protocol", default=None)
    pre.add_argument("--smoke", action="store_true")
    pre.add_argument("--evidence", action="store_true")
    known, _ = pre.parse_known_args(argv)
    names = [n for n in (known.protocol, known.smoke and "smoke") if n]
    names += ["evidence"] if known.evidence else []
    if len(set(names)) > 1:
        raise SystemExit(f"name one protocol, got {sorted(set(names))}")
    return load(names[0] if names else DEFAULT_PROTOCOL)


def parser_for(protocol: dict) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.control.compare", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--protocol",
        default=protocol["name"],
        help=f"one of {protocol_names(PROTOCOLS)} (benchmarks/control/protocols/); "
        f"default {DEFAULT_PROTOCOL}, the table of docs/results/control.md",
    )
    parser.add_argument("--smoke", action="store_true", help="the smoke protocol")
    parser.add_argument("--evidence", action="store_true", help="the evidence protocol")
    parser.add_argument("--envs", help=f"comma list of {sorted(ENVS)}")
    parser.add_argument("--methods", help="comma list: the main comparison, every env")
    parser.add_argument("--sweep", help="comma list of methods on --sweep-env only ('' none)")
    parser.add_argument("--sweep-env", help="env of the sweep")
    parser.add_argument("--seeds", help="comma list")
    parser.add_argument(
        "--frames",
        default=None,
        help="override every env's budget (an int), or some envs' (env=N,...: e.g. "
        "mountaincar=30000); a finished run with a smaller budget and otherwise the same "
        "overrides is extended from its last checkpoint",
    )
    add_runner_arguments(parser)
    parser.add_argument("--out", default=None, help="default results/control/<protocol>")
    parser.add_argument("--runs", default=None, help="the run directories (default <out>/runs)")
    parser.add_argument("--analyse-only", action="store_true", help="tables from finished runs")
    parser.set_defaults(
        **{k: ",".join(map(str, protocol[k])) for k in LISTS}, sweep_env=protocol["sweep_env"]
    )
    return parser


def budgets_of(protocol: dict, envs, frames_flag: str | None) -> dict:
    """``{env: frames}``: the protocol's budgets (one for every env, or per env), then
    ``--frames``."""
    frames = protocol["frames"]
    budgets = dict.fromkeys(envs, frames) if isinstance(frames, int) else dict(frames)
    budgets.update(parse_frames(frames_flag, envs))
    missing = [env for env in envs if env not in budgets]
    if missing:
        raise SystemExit(
            f"protocol {protocol['name']!r} gives no budget for {missing}: add --frames "
            + ",".join(f"{env}=N" for env in missing)
        )
    return {env: budgets[env] for env in envs}


def main(argv=None):
    protocol = protocol_of(argv)
    args = parser_for(protocol).parse_args(argv)
    envs, methods = args.envs.split(","), args.methods.split(",")
    sweep = [m for m in args.sweep.split(",") if m]
    seeds = [int(s) for s in args.seeds.split(",")]
    # SAC again on a few seeds beside later methods, for same-sweep wall times (every env)
    wall_runs = {m: [int(s) for s in ss] for m, ss in protocol["wall_runs"].items()}
    for name in [*methods, *sweep, *wall_runs]:
        if name not in ALL_METHODS:
            raise SystemExit(f"unknown method {name!r}; choose from {sorted(ALL_METHODS)}")
    for env in envs:
        if env not in ENVS:
            raise SystemExit(f"unknown env {env!r}; choose from {sorted(ENVS)}")
    budgets = budgets_of(protocol, envs, args.frames)
    out = Path(args.out or ROOT / "results" / "control" / protocol["name"])
    runs = Path(args.runs) if args.runs else out / "runs"
    # Main methods for every seed first, then the sweep, seed by seed: a run cut short by the
    # clock leaves whole seeds of the main comparison.
    plan = [
        (seed, env, method)
        for seed in seeds
        for env in envs
        for method in [*methods, *(m for m, ss in wall_runs.items() if seed in ss)]
    ]
    if args.sweep_env in envs:
        plan += [(seed, args.sweep_env, method) for seed in seeds for method in sweep]
    todo = []
    for seed, env, method in plan:
        run_dir = runs / env / method / f"seed{seed}"
        run = plan_run(protocol, env, method, seed, budgets[env], run_dir)
        if not (run_dir / "summary.json").exists():
            todo.append(run)
        elif not args.analyse_only and check_same_protocol(run) == "extend":
            if not (run_dir / "checkpoints" / "last.pt").exists():
                print(
                    f"{run_dir}: finished at a smaller budget but its checkpoint is gone "
                    f"(checkpoints are not committed): it runs again from frame 0 to {run.frames}",
                    flush=True,
                )
            todo.append(run)
    ran = [*methods, *wall_runs, *[m for m in sweep if args.sweep_env in envs]]
    resolved = dict(protocol, envs=envs, methods=methods, sweep=sweep, sweep_env=args.sweep_env)
    resolved.update(seeds=seeds, frames=budgets, runs=str(runs))
    # what each label ran with, per env: every override but env, seed, budget and run_dir
    resolved["run_overrides"] = {
        env: {
            m: [f"config={ALL_METHODS[m][0]}", *method_overrides(protocol, env, m)]
            for m in ran
            if env == args.sweep_env or m not in sweep
        }
        for env in envs
    }
    write_meta(out, module="benchmarks.control.compare", argv=argv, protocol=protocol["name"],
               config=resolved)  # fmt: skip
    start = time.perf_counter()
    if todo and not args.analyse_only:
        where = args.address or f"a local Ray instance of {args.workers} CPU(s)"
        print(f"{len(todo)} runs to do, on {where}", flush=True)
        jobs = [(run,) for run in todo]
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
    analyse(out, envs, ran, seeds, runs=runs)
    for method in LOGGED:
        if method in ran:
            logged_scalars(out, envs, seeds, method, runs=runs)
    print(f"wrote {out}/curves.png, curves.csv, table.csv, table.md, meta.json")


if __name__ == "__main__":
    main()
