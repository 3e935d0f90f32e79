"""The benchmarks' job runner: every job a Ray task, on this machine or on a cluster.

``benchmarks.control.compare`` (one recipe run per task) and ``benchmarks.prediction.quality``
(one γ-model at one (env, γ) per task, after one task per (env, γ) that simulates its ground
truth into the cache) both run their jobs through :func:`run_tasks`:

* by default on a local Ray instance of ``workers`` CPUs that the script starts and stops;
* with ``address`` (``"auto"`` or ``"head-ip:6379"``), on an existing cluster, as many tasks
  at once as it has CPUs.

Each task takes one CPU and runs torch on one thread. Results come back to the driver through
Ray (the task's return value); the files a task writes (run directories, checkpoints, caches)
go to paths that must be on a filesystem every node shares — the same checkout path on every
node, ``--out`` on shared storage — which is also what lets a task that a node's death cut
short resume from its checkpoint elsewhere (Ray retries tasks whose worker died, up to
``max_retries`` times). When the driver stops — Ctrl-C, ``kill``, a finished job — Ray cancels
its tasks and stops their processes: no orphan keeps writing (and the run-directory lock,
``torchrl_gamma/recipes/run_lock.py``, refuses a second writer even if one did).
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager

from benchmarks import ROOT
from torchrl_gamma.recipes.ray_runtime import import_ray, ray_init_kwargs

__all__ = ["add_runner_arguments", "ray_session", "run_tasks"]


def add_runner_arguments(parser, workers: int = 2) -> None:
    """``--workers`` and ``--address``, the same in every benchmark script."""
    parser.add_argument(
        "--workers",
        type=int,
        default=workers,
        help="CPUs of the local Ray instance (tasks at once)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="join this Ray cluster (auto, or head-ip:6379) instead of starting a local one",
    )


def _task_environment() -> dict:
    """What a task process needs, on any node: the checkout's root on the path, so that
    ``benchmarks`` and ``recipes`` import as packages (the same path on every node), one thread
    per task, no progress bars."""
    path = [str(ROOT)]
    if os.environ.get("PYTHONPATH"):
        path.append(os.environ["PYTHONPATH"])
    return {
        "env_vars": {
            "PYTHONPATH": os.pathsep.join(path),
            "OMP_NUM_THREADS": "1",
            "TQDM_DISABLE": "1",
        }
    }


def _one_thread(fn: Callable, *args):
    import torch

    torch.set_num_threads(1)
    try:
        return fn(*args)
    except SystemExit as err:
        # In a Ray task SystemExit ends the worker: Ray retries the task, then raises a bare
        # WorkerCrashedError without the message. Raised as an error, it reaches the driver.
        raise RuntimeError(str(err)) from None


def run_tasks(
    fn: Callable,
    jobs: Iterable[tuple],
    *,
    workers: int = 2,
    address: str | None = None,
    max_retries: int = 3,
) -> Iterator[tuple[tuple, object]]:
    """Run ``fn(*job)`` for every job as a Ray task; yield ``(job, result)`` as each finishes.

    ``fn`` must be importable or picklable (module-level). A task's exception is raised here,
    with the task's traceback (a ``SystemExit`` as a ``RuntimeError`` with its message, not as
    the crash of the worker it would be in Ray); the other tasks are cancelled then. Ray is
    started here (and shut down at the end) unless it already runs in this process.

    Example:
        >>> sorted(r for _, r in run_tasks(pow, [(2, 3), (3, 2)], workers=1))
        [8, 9]
    """
    jobs = list(jobs)
    if not jobs:
        return
    with ray_session(workers=workers, address=address) as ray:
        yield from _run(ray, fn, jobs, max_retries)


@contextmanager
def ray_session(*, workers: int = 2, address: str | None = None):
    """Ray for the ``with`` block: started here (local, ``workers`` CPUs) or joined
    (``address``), and shut down at its end — unless Ray already ran in this process, which
    it then leaves as it was. Several :func:`run_tasks` calls inside share one instance."""
    ray = import_ray()
    started = not ray.is_initialized()
    if started and address:  # remote nodes get the task environment from Ray
        ray.init(**ray_init_kwargs(address, workers, runtime_env=_task_environment()))
    elif started:
        # A local instance's workers inherit this process's environment: set it for Ray's
        # start instead of a runtime_env, so that the workers Ray pre-starts run the tasks
        # (a runtime_env would start new ones: ~1.3 s more here, and two idle processes)
        saved = dict(os.environ)
        os.environ.update(_task_environment()["env_vars"])
        try:
            ray.init(**ray_init_kwargs(None, workers))
        finally:
            os.environ.clear()
            os.environ.update(saved)
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _run(ray, fn, jobs, max_retries):
    # SIGTERM (kill, a scheduler's stop) unwinds like Ctrl-C: the finally below cancels tasks
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler) if main else None
    task = ray.remote(num_cpus=1, max_retries=max_retries)(_one_thread)
    pending = {task.remote(fn, *job): job for job in jobs}
    try:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ref)
            yield job, ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if main:
            signal.signal(signal.SIGTERM, previous)
