"""Every committed results table regenerates from its committed runs, without training: the
analysis-only commands the results pages cite write the committed tables again."""

import csv
import math
from pathlib import Path

import pytest

from benchmarks.control.compare import main as control
from benchmarks.prediction.cost import main as cost
from benchmarks.prediction.quality import main as prediction
from benchmarks.transfer.reward_transfer import main as transfer

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


def same_numbers(ours: Path, committed: Path, rel: float = 0.0) -> None:
    """The two CSVs hold the same rows, and ours every committed column (a folder written before
    a column was added lacks it), numbers equal as numbers (0 or 0.0, NaN as NaN) — to a
    relative ``rel`` where a statistic sums floats in an order numpy versions may change."""

    def rows(path):
        with open(path) as f:
            return list(csv.DictReader(f))

    a, b = rows(ours), rows(committed)
    assert len(a) == len(b) and set(b[0]) <= set(a[0]), committed
    for x, y in zip(a, b, strict=True):
        for key in y:
            if x[key] == y[key]:
                continue
            u, v = float(x[key]), float(y[key])
            same = u == pytest.approx(v, rel=rel, abs=0) if rel else u == v
            assert same or (math.isnan(u) and math.isnan(v)), (committed, key, x[key], y[key])


@pytest.mark.slow
@pytest.mark.parametrize(
    "protocol,folder,runs",
    [
        ("evidence", "evidence", "evidence"),
        ("evidence_mc30k", "evidence_mc30k", "evidence_mc30k"),
        ("evidence_acrobot20k", "evidence_acrobot20k", "evidence_acrobot20k"),
        # the ceiling's runs sit beside the evidence sweep's references in its run folder
        ("oracle_ceiling", "oracle_ceiling", "evidence"),
        ("gmve_nstep", "gmve_nstep", "evidence"),
        ("gmve_nstep_select", "gmve_nstep_select", "gmve_nstep_select"),
        ("gmve_nstep_levers", "gmve_nstep_levers", "evidence"),
    ],
)
def test_control_tables_regenerate_from_the_committed_runs(tmp_path, protocol, folder, runs):
    committed = RESULTS / "control" / folder
    argv = [
        "--protocol",
        protocol,
        "--analyse-only",
        "--runs",
        str(RESULTS / "control" / runs / "runs"),
    ]
    control([*argv, "--out", str(tmp_path)])
    for name in ("table.csv", "table.md", "curves.csv", "runs.csv"):
        assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), name


@pytest.mark.slow
def test_prediction_tables_regenerate_from_the_committed_metrics(tmp_path):
    """The converged table (archive/prediction_converged/round4: summaries and the time ratios) and the
    across-γ table (archive/prediction_across_gamma/), each from its committed metrics.csv and cost.csv."""
    round4 = RESULTS / "archive" / "prediction_converged" / "round4"
    prediction(["--models", "", "--no-floor", "--merge", str(round4 / "metrics.csv"),
                "--out", str(tmp_path / "r4")])  # fmt: skip
    for name in ("summary.md", "summary_detail.md", "curves.csv"):
        assert (tmp_path / "r4" / name).read_bytes() == (round4 / name).read_bytes(), name
    same_numbers(tmp_path / "r4" / "summary.csv", round4 / "summary.csv")
    cost(["--costs", str(round4 / "cost.csv"), "--summary", str(round4 / "summary.csv"),
          "--out", str(tmp_path / "r4")])  # fmt: skip
    assert (tmp_path / "r4" / "time.csv").read_bytes() == (round4 / "time.csv").read_bytes()
    across = RESULTS / "archive" / "prediction_across_gamma"
    prediction(["--protocol", "across_gamma", "--models", "", "--merge",
                str(across / "metrics.csv"), "--out", str(tmp_path / "across")])  # fmt: skip
    assert (tmp_path / "across" / "summary.md").read_bytes() == (across / "summary.md").read_bytes()
    same_numbers(tmp_path / "across" / "summary.csv", across / "summary.csv")


@pytest.mark.parametrize(
    "folder,options",
    [
        ("reward_transfer", []),
        ("reward_transfer_tau", ["--gammas", "0.99", "--critic-tau", "0.05", "--ks", "17",
                                 "--no-multihead", "--compose-from", "none", "--extra-models",
                                 "", "--compose-methods", ""]),
        ("reward_transfer_compose/from_0.9", ["--protocol", "compose_from_0.9"]),
        ("reward_transfer_compose/from_0.95", ["--protocol", "compose_from_0.95"]),
        ("reward_transfer_compose/state_from_0.9", ["--protocol", "compose_state_from_0.9"]),
    ],
)  # fmt: skip
def test_reward_transfer_tables_regenerate_from_the_committed_results(tmp_path, folder, options):
    """The reward transfer tables from the committed task results (``models/*.json``,
    ``cells/*.json``), with ``--analyse-only``: nothing trains."""
    committed = RESULTS / folder
    for folder in ("models", "cells"):
        (tmp_path / folder).mkdir()
        for path in (committed / folder).glob("*.json"):
            (tmp_path / folder / path.name).write_bytes(path.read_bytes())
    transfer([*options, "--analyse-only", "--out", str(tmp_path)])
    for name in ("table.csv", "table.md", "per_reward.csv", "vs_k.csv"):
        assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), name


def test_learning_curve_tables_regenerate_from_the_committed_cells(tmp_path):
    """rules.csv, rule_summary.csv, curves.csv and critics.csv from the committed task results
    (``cells/*.json``), with ``--analyse-only``: nothing trains."""
    from benchmarks.prediction.curves import main as curves

    committed = RESULTS / "prediction" / "curves"
    (tmp_path / "cells").mkdir()
    for path in (committed / "cells").glob("*.json"):
        (tmp_path / "cells" / path.name).write_bytes(path.read_bytes())
    curves(["--critic-taus", "0.05", "--analyse-only", "--out", str(tmp_path)])
    for name in ("rules.csv", "curves.csv", "critics.csv", "rules.md"):
        assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), name
    # geometric means over curves: the last digit follows numpy's summation order
    same_numbers(tmp_path / "rule_summary.csv", committed / "rule_summary.csv", rel=1e-12)


def test_prediction_page_tables_and_verdicts_regenerate(tmp_path):
    """The prediction page's run (prediction/converged): its summaries from the committed
    metrics.csv, and the verdicts of both pages from their committed per-unit errors."""
    from benchmarks.common.verdicts import main as verdicts

    converged = RESULTS / "prediction" / "converged"
    prediction(["--models", "", "--no-floor", "--merge", str(converged / "metrics.csv"),
                "--out", str(tmp_path / "p")])  # fmt: skip
    for name in ("summary.md", "summary_detail.md"):
        assert (tmp_path / "p" / name).read_bytes() == (converged / name).read_bytes(), name
    same_numbers(tmp_path / "p" / "summary.csv", converged / "summary.csv")
    (tmp_path / "v").mkdir()
    (tmp_path / "v" / "metrics.csv").write_bytes((converged / "metrics.csv").read_bytes())
    verdicts(["prediction", str(tmp_path / "v")])
    # bootstrap medians of ratios: the last digit follows numpy's summation order
    same_numbers(tmp_path / "v" / "verdicts.csv", converged / "verdicts.csv", rel=1e-12)
    for folder in ("reward_transfer", "reward_transfer_tau"):
        (tmp_path / folder).mkdir()
        src = RESULTS / folder / "per_reward.csv"
        (tmp_path / folder / "per_reward.csv").write_bytes(src.read_bytes())
    verdicts(["transfer", str(tmp_path / "reward_transfer"), "--with",
              str(tmp_path / "reward_transfer_tau")])  # fmt: skip
    same_numbers(tmp_path / "reward_transfer" / "verdicts.csv",
                 RESULTS / "reward_transfer" / "verdicts.csv", rel=1e-12)  # fmt: skip


@pytest.mark.parametrize(
    "folder,goal",
    [
        ("evidence", None),
        ("evidence_mc30k", None),
        ("evidence_acrobot20k", None),
        ("oracle_ceiling", None),
        ("gmve_nstep", "gmve_nstep"),
    ],
)
def test_control_verdicts_regenerate_and_the_page_quotes_them(tmp_path, folder, goal):
    """The control verdicts (one rule on the AUC intervals) and, where a sweep has one, its
    goal.md, from the committed table.csv, byte for byte; the control page quotes the verdicts
    of the evidence sweep, the ceiling and γ-MVE on n-step windows verbatim."""
    from benchmarks.control.verdicts import main as control_verdicts

    committed = RESULTS / "control" / folder
    (tmp_path / "table.csv").write_bytes((committed / "table.csv").read_bytes())
    control_verdicts([str(tmp_path), *(["--goal", goal] if goal else [])])
    for name in ("verdicts.csv", "verdicts.md", *(["goal.md"] if goal else [])):
        assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), name
    if folder in ("evidence", "oracle_ceiling", "gmve_nstep"):
        page = (RESULTS / "control.md").read_text()
        quoted = page.split(f"<!-- verdicts: control/{folder}/verdicts.md -->\n")[1]
        assert quoted.split("<!-- /verdicts -->")[0] == (committed / "verdicts.md").read_text()


@pytest.mark.parametrize(
    "folder,options", [("gpi", []), ("gpi_g0.99", ["--model-gamma", "0.99", "--envs", "pendulum"])]
)
def test_gpi_tables_regenerate_from_the_committed_records(tmp_path, folder, options):
    """The GPI tables from the committed task records, with ``--analyse-only``."""
    from benchmarks.transfer.gpi import main as gpi

    committed = RESULTS / folder
    (tmp_path / "records").mkdir()
    for path in (committed / "records").glob("*.json"):
        (tmp_path / "records" / path.name).write_bytes(path.read_bytes())
    gpi([*options, "--analyse-only", "--out", str(tmp_path)])
    for name in ("table.csv", "summary.csv", "goals.csv"):
        assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), name


def test_prediction_reproduction_matches_the_committed_run():
    """The Reacher re-run on a fresh clone equals the committed prediction run: every metric to
    a relative 1e-5 (distances in float32), training seconds aside; summary.md's rows alike."""
    committed = RESULTS / "prediction" / "converged"
    again = RESULTS / "prediction" / "reproduction_reacher"

    def rows(path):
        with open(path) as f:
            return {(r["env"], r["gamma"], r["model"], r["start"]): r for r in csv.DictReader(f)}

    new = rows(again / "metrics.csv")
    old = {k: r for k, r in rows(committed / "metrics.csv").items() if k[0] == "reacher"}
    assert set(new) == set(old) and len(new) == 256
    for key, row in new.items():
        for column, value in row.items():
            if column != "train_seconds" and value != old[key][column]:
                assert float(value) == pytest.approx(float(old[key][column]), rel=1e-5), (
                    key,
                    column,
                )

    def reacher_lines(path):
        return [line for line in path.read_text().splitlines() if "reacher" in line]

    assert reacher_lines(again / "summary.md") == reacher_lines(committed / "summary.md")
