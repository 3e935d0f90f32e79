"""Each benchmark script runs end to end in its tiny smoke mode and prints its table."""

import runpy
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.parametrize(
    "script,expect",
    [
        ("generators.py", "ratio ours/nflows"),
        ("losses.py", "x SAC time"),
        ("gmve.py", "x TD(0)"),
    ],
)
def test_benchmark_smoke(script, expect, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", [script, "--smoke"])
    monkeypatch.syspath_prepend(str(BENCH))
    runpy.run_path(str(BENCH / script), run_name="__main__")
    out = capsys.readouterr().out
    assert expect in out
