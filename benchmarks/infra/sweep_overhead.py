"""Ray's cost on a sweep: the same control runs through the Ray runner and a process pool.

:mod:`benchmarks.control.compare` runs its jobs through
:func:`benchmarks.common.runner.run_tasks` (Ray tasks); the baseline is a
``ProcessPoolExecutor`` of spawned processes, the runner the sweep would otherwise need, kept
here and only here. Both run exactly the same jobs
(:func:`benchmarks.control.runs.run_one`: SAC on Pendulum under the evidence protocol's
overrides, ``--runs`` seeds, ``--frames`` frames each, ``--workers`` at once) into fresh
directories, alternating runner by runner over ``--rounds`` rounds. Reported: sweep wall time
of each (median over rounds), Ray's overhead as a ratio and in seconds, and the mean time of
the runs' own training loops under each runner (if those are equal, the overhead is start-up
and scheduling — Ray's start, task processes' start and imports — which longer runs amortise;
if not, the runs themselves ran slower beside Ray's processes).

    python -m benchmarks.infra.sweep_overhead --out docs/results/ray   # docs/results/speed.md
    python -m benchmarks.infra.sweep_overhead --smoke
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from benchmarks import ROOT
from benchmarks.common.csvio import write_csv
from benchmarks.common.meta import write_meta
from benchmarks.common.runner import run_tasks
from benchmarks.control.compare import load
from benchmarks.control.runs import plan_run, run_one


def pool_sweep(runs, workers: int) -> list[float]:
    """Spawned worker processes, one run each at a time. Returns each run's own training time
    (``wall_time_s`` of its summary)."""
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        futures = [pool.submit(run_one, run) for run in runs]
        return [fut.result()["wall_time_s"] for fut in as_completed(futures)]


def ray_sweep(runs, workers: int) -> list[float]:
    jobs = [(run,) for run in runs]
    return [s["wall_time_s"] for _, s in run_tasks(run_one, jobs, workers=workers)]


RUNNERS = {"process pool": pool_sweep, "ray": ray_sweep}


def main(argv=None):
    # the defaults are the measurement of docs/results/speed.md#ray
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4, help="runs per sweep (seeds)")
    parser.add_argument("--frames", type=int, default=3000, help="frames per run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default=str(ROOT / "results" / "ray"))
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.smoke:
        args.runs, args.frames, args.rounds = 1, 200, 1
    os.environ["TQDM_DISABLE"] = "1"
    protocol = load("smoke" if args.smoke else "evidence")
    times = {name: [] for name in RUNNERS}
    run_times = {name: [] for name in RUNNERS}  # the runs' own training loops
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, sweep in RUNNERS.items():
                out = Path(tmp) / f"{name.replace(' ', '_')}{r}"
                runs = [
                    plan_run(protocol, "pendulum", "sac", s, args.frames, out / f"seed{s}")
                    for s in range(args.runs)
                ]
                start = time.perf_counter()
                run_times[name] += sweep(runs, args.workers)
                times[name].append(time.perf_counter() - start)
                print(f"round {r}: {name:12s} {times[name][-1]:7.1f} s", flush=True)
    pool, ray = (statistics.median(times[n]) for n in RUNNERS)
    row = dict(
        runs=args.runs,
        frames=args.frames,
        workers=args.workers,
        rounds=args.rounds,
        pool_s=round(pool, 2),
        ray_s=round(ray, 2),
        overhead_ratio=round(ray / pool - 1, 4),
        overhead_s=round(ray - pool, 2),
        # mean time of a run's own loop: separates slower runs from start-up and scheduling
        pool_run_s=round(statistics.mean(run_times["process pool"]), 2),
        ray_run_s=round(statistics.mean(run_times["ray"]), 2),
        pool_rounds_s=" ".join(f"{t:.1f}" for t in times["process pool"]),
        ray_rounds_s=" ".join(f"{t:.1f}" for t in times["ray"]),
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "sweep_overhead.csv"  # one row per measurement, earlier rows kept
    rows = list(csv.DictReader(open(path))) if path.exists() else []
    rows.append(row)
    write_csv(path, rows)  # older rows: new columns empty
    config = dict(vars(args), protocol=protocol["name"], overrides=list(runs[0].overrides[:-4]))
    write_meta(out, module="benchmarks.infra.sweep_overhead", argv=argv, protocol=None,
               config=config)  # fmt: skip
    print(
        f"\n{args.runs} runs × {args.frames} frames on {args.workers} workers: process pool "
        f"{pool:.1f} s, Ray {ray:.1f} s, overhead {100 * (ray / pool - 1):+.1f} % "
        f"({ray - pool:+.1f} s); appended to {path}"
    )


if __name__ == "__main__":
    main()
