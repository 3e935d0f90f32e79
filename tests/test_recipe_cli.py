"""The recipes run from the command line both as scripts (``python recipes/sac.py``) and as
modules of the checkout's root (``python -m recipes.sac``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# a run of seconds: 50 random frames, 50 updates, one evaluation and one checkpoint at the end
TINY = [
    "collector.total_frames=100",
    "collector.init_random_frames=50",
    "collector.frames_per_batch=50",
    "replay_buffer.batch_size=16",
    "network.hidden_sizes=[16]",
    "++gamma_model.hidden_sizes=[16]",
    "++gamma_model.num_layers=1",
    "++gamma_model.batch_size=16",
    "gmve.warmup_updates=10",
    "logger.backend=csv",
    "logger.eval_every=100",
    "logger.eval_episodes=1",
    "checkpoint.every=100",
]


def run(command: list[str], cwd: Path, run_dir: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "TQDM_DISABLE": "1", "OMP_NUM_THREADS": "1"}  # one core per test
    env.pop("PYTHONPATH", None)  # only what Python itself puts on the path for each invocation
    return subprocess.run(
        [sys.executable, *command, *TINY, f"run_dir={run_dir}"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


def assert_finished(proc: subprocess.CompletedProcess, run_dir: Path, updates: dict) -> None:
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "Done: 100 frames" in proc.stdout, proc.stdout[-2000:]
    assert f"updates:    {updates}" in proc.stdout, proc.stdout[-2000:]
    assert (run_dir / "checkpoints" / "last.pt").is_file() and (run_dir / "returns.png").is_file()


SAC = {"sac_updates": 50, "gamma_updates": 0, "reward_updates": 0}
GMVE = {"sac_updates": 50, "gamma_updates": 50, "reward_updates": 0}


def test_the_sac_baseline_runs_as_a_script_from_any_directory(tmp_path):
    """``python recipes/sac.py``: Python puts recipes/ on the path, the train loop is found
    there (from another working directory too)."""
    run_dir = tmp_path / "run"
    proc = run([str(ROOT / "recipes" / "sac.py")], cwd=tmp_path, run_dir=run_dir)
    assert_finished(proc, run_dir, SAC)


def test_the_sac_baseline_runs_as_a_module(tmp_path):
    """``python -m recipes.sac`` from the checkout's root: the train loop is the package's
    ``recipes.sac_gmve``."""
    run_dir = tmp_path / "run"
    proc = run(["-m", "recipes.sac"], cwd=ROOT, run_dir=run_dir)
    assert_finished(proc, run_dir, SAC)


@pytest.mark.slow
def test_the_gamma_mve_recipe_runs_as_a_module(tmp_path):
    run_dir = tmp_path / "run"
    proc = run(["-m", "recipes.sac_gmve"], cwd=ROOT, run_dir=run_dir)
    assert_finished(proc, run_dir, GMVE)


def test_both_recipes_import_as_modules_of_the_checkout():
    import recipes.sac as sac
    import recipes.sac_gmve as sac_gmve

    assert sac.train is sac_gmve.train
