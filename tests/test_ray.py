"""Scaling out on Ray: the sweep runner's kill-and-resume, the run-directory lock,
and the recipe's RayCollector backend. A local Ray instance of 2 CPUs, as CI has."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from recipes.sac_gmve import train
from tests.test_recipes import config
from torchrl_gamma.envs import WorkerEnv, make_env
from torchrl_gamma.recipes.config import ConfigError, validate_config
from torchrl_gamma.recipes.run_lock import RunDirLock, RunLockedError

ROOT = Path(__file__).resolve().parents[1]

torch.set_num_threads(1)


# --------------------------------------------------------------------------- the lock
def test_lock_refuses_a_second_writer_and_frees_on_exit(tmp_path):
    with RunDirLock(tmp_path):
        with pytest.raises(RunLockedError, match=rf'"pid": {os.getpid()}'):
            RunDirLock(tmp_path).acquire()
        # another process is refused too (flock is arbitrated by the kernel)
        probe = (
            "import sys\nfrom torchrl_gamma.recipes.run_lock import *\n"
            f"try:\n    RunDirLock({str(tmp_path)!r}).acquire()\n"
            "except RunLockedError:\n    sys.exit(3)\n"
        )
        assert subprocess.run([sys.executable, "-c", probe]).returncode == 3
    RunDirLock(tmp_path).acquire().release()  # free again once released
    # a holder killed with SIGKILL leaves no stale lock
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time\nfrom torchrl_gamma.recipes.run_lock import RunDirLock\n"
            f"RunDirLock({str(tmp_path)!r}).acquire()\n"
            "print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(RunLockedError):
        RunDirLock(tmp_path).acquire()
    holder.kill()
    holder.wait()
    RunDirLock(tmp_path).acquire().release()


def test_recipe_refuses_a_run_dir_in_use(tmp_path):
    with RunDirLock(tmp_path):
        with pytest.raises(RunLockedError, match="is being written by another process"):
            train(config(name="sac", run_dir=tmp_path))
    assert not (tmp_path / "checkpoints").exists()  # refused before writing anything


# ---------------------------------------------------------------------- worker seeds
def test_collector_workers_have_their_own_seeds():
    first = [WorkerEnv("pendulum", seed=4, index=i)().reset()["observation"] for i in range(2)]
    assert torch.equal(first[0], make_env("pendulum", seed=4).reset()["observation"])
    assert not torch.allclose(first[0], first[1])
    WorkerEnv("pendulum", seed=4, index=1)()
    a = torch.rand(3)
    WorkerEnv("pendulum", seed=4, index=2)()
    assert not torch.equal(a, torch.rand(3))  # each worker's random-action stream differs


def test_missing_ray_names_the_extra(monkeypatch):
    from torchrl_gamma.recipes import ray_runtime

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r'pip install "torchrl-gamma\[ray\]"'):
        ray_runtime.import_ray()


# ------------------------------------------------------------------ recipe on Ray
@pytest.mark.slow
def test_ray_collector_counts_frames_and_updates_like_the_local_one(tmp_path):
    ray = pytest.importorskip("ray")  # the test extra installs it: skipped only by hand
    local = train(config(run_dir=tmp_path / "local"))
    cfg = config(
        overrides=["collector.backend=ray", "collector.num_workers=2"], run_dir=tmp_path / "ray"
    )
    stopped = train(cfg, stop_after_frames=150)  # a killed run ...
    assert stopped["stopped_early"] and stopped["frames"] == 150
    cfg.resume = True
    remote = train(cfg)  # ... resumed from its checkpoint, on Ray again
    assert not ray.is_initialized()  # the collector shut down the instance it started
    assert remote["resumed_from_frames"] == 150
    for key in ("frames", "counters", "replay_buffer_size"):
        assert remote[key] == local[key], key
    history = torch.load(remote["checkpoint"], weights_only=False)["history"]
    assert [h["frames"] for h in history] == list(range(50, 301, 50))  # none counted twice
    evals = [h["frames"] for h in history if "eval/return" in h]
    assert evals == [150, 300]


def test_bad_collector_backend_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="collector.backend must be 'local' or 'ray'"):
        validate_config(config(overrides=["collector.backend=mpi"], run_dir=tmp_path))


# ------------------------------------------------------------ sweep: kill and resume
@pytest.mark.slow
def test_a_task_that_exits_reaches_the_driver_with_its_message():
    """A sweep task's SystemExit (e.g. a run finished under other overrides) would end its Ray
    worker, be retried and surface as a bare WorkerCrashedError; the runner raises it as an
    error with the message instead, without retrying."""
    pytest.importorskip("ray")
    from benchmarks.common.runner import run_tasks

    def exit_with(message):  # defined here: Ray pickles it by value, whatever sys.exit is now
        raise SystemExit(message)

    with pytest.raises(Exception, match="other overrides: stop") as err:
        list(run_tasks(exit_with, [("other overrides: stop",)], workers=1))
    assert isinstance(err.value, RuntimeError)


def _checkpoint_frames(run_dir: Path) -> int:
    path = run_dir / "checkpoints" / "last.pt"
    return torch.load(path, weights_only=False)["frames"] if path.exists() else 0


@pytest.mark.slow
def test_control_sweep_on_ray_resumes_killed_runs(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.control.compare",
        "--smoke",
        "--methods=sac",
        "--seeds=0,1",
        "--frames=800",
        "--workers=2",
        f"--out={out}",
    ]
    runs = [out / "runs" / "pendulum" / "sac" / f"seed{s}" for s in (0, 1)]
    env = dict(os.environ, TQDM_DISABLE="1")
    driver = subprocess.Popen(
        cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 180
    while time.time() < deadline and not all(_checkpoint_frames(r) >= 200 for r in runs):
        assert driver.poll() is None, "the sweep ended before it could be interrupted"
        time.sleep(0.2)
    driver.send_signal(signal.SIGTERM)  # a scheduler's stop, mid-run
    assert driver.wait(60) != 0
    # the tasks died with the driver: their run directories are free (no orphan writes)
    deadline = time.time() + 30
    for run in runs:
        while True:
            try:
                RunDirLock(run).acquire().release()
                break
            except RunLockedError:
                assert time.time() < deadline, f"an orphaned task still holds {run}"
                time.sleep(0.2)
    interrupted = {r: _checkpoint_frames(r) for r in runs}
    assert all(200 <= f < 800 for f in interrupted.values()), interrupted
    assert not any((r / "summary.json").exists() for r in runs)
    time.sleep(0.5)
    assert {r: _checkpoint_frames(r) for r in runs} == interrupted  # nothing writes any more
    done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    for run in runs:
        summary = json.loads((run / "summary.json").read_text())
        assert summary["resumed_from_frames"] == interrupted[run]  # resumed, not restarted
        assert summary["frames"] == 800
        assert summary["counters"]["sac_updates"] == 700  # 800 frames - 100 random: once each
        frames = [
            h["frames"]
            for h in torch.load(run / "checkpoints/last.pt", weights_only=False)["history"]
        ]
        assert frames == list(range(100, 801, 100)), frames
    assert (out / "table.csv").is_file() and (out / "curves.png").is_file()
