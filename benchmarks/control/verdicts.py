"""The control pages' comparative words, from a sweep's ``table.csv`` by one rule.

Method A against method B on one env, from their AUCs over seeds (the trapezoidal average of
the evaluation return over the run's frames) and 95 % stratified-bootstrap intervals:
A is **ahead** of B when A's interval lies wholly above B's, **behind** when wholly below,
and **ties** B when the two overlap; "apart" means ahead or behind. Beside it, the ratio of
their wall times, each first taken relative to the SAC runs of its own sweep (``wall_vs_base``:
methods that ran in different sweeps compare through their sweeps' SAC). Every method is compared
with each reference (``sac``, ``gmve``, ``nstep`` by default) present in the table; the
single-seed timing rows (``sac_wall*``) are left out.

    python -m benchmarks.control.verdicts docs/results/control/evidence

writes ``verdicts.csv`` and ``verdicts.md`` there (the control page quotes ``verdicts.md``);
``--goal gmve_nstep`` adds ``goal.md``: whether that method reaches the γ-MVE goal against
n-step SAC (:func:`goal`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.common.csvio import read_rows, write_csv
from benchmarks.common.meta import write_meta

__all__ = ["REFERENCES", "control_verdicts", "goal", "goal_markdown", "markdown", "verdict"]

REFERENCES = ("sac", "gmve", "nstep")
TEXT = ("env", "method", "threshold_on", "reached", "baseline", "wall_base")  # table.csv's


def verdict(lo: float, hi: float, ref_lo: float, ref_hi: float) -> str:
    """``ahead`` / ``behind`` / ``ties`` for the interval [lo, hi] against [ref_lo, ref_hi].

    Example:
        >>> verdict(-380, -330, -442, -438), verdict(-10.9, -9.7, -9.6, -8.5)
        ('ahead', 'behind')
        >>> verdict(-11.0, -9.66, -9.69, -8.7)
        'ties'
    """
    if lo > ref_hi:
        return "ahead"
    if hi < ref_lo:
        return "behind"
    return "ties"


def control_verdicts(rows: list[dict], references=REFERENCES) -> list[dict]:
    """One row per (env, method, reference) of a sweep's table rows (``read_rows``)."""
    rows = [r for r in rows if not str(r["method"]).startswith("sac_wall")]
    by = {(r["env"], r["method"]): r for r in rows}
    out = []
    for r in rows:
        for ref in references:
            b = by.get((r["env"], ref))
            if b is None or ref == r["method"]:
                continue
            out.append(
                dict(
                    env=r["env"], method=r["method"], reference=ref,
                    auc=r["auc"], auc_lo=r["auc_lo"], auc_hi=r["auc_hi"],
                    ref_auc=b["auc"], ref_lo=b["auc_lo"], ref_hi=b["auc_hi"],
                    verdict=verdict(r["auc_lo"], r["auc_hi"], b["auc_lo"], b["auc_hi"]),
                    wall_ratio=r["wall_vs_base"] / b["wall_vs_base"],
                )
            )  # fmt: skip
    return out


def markdown(verdicts: list[dict]) -> str:
    """The verdicts as the page's table: per env and method, the word against each reference
    and the wall-time ratio."""
    given = list(dict.fromkeys(v["reference"] for v in verdicts))
    refs = [r for r in REFERENCES if r in given] + [r for r in given if r not in REFERENCES]
    head = "| env | method | " + " | ".join(f"against {r} (wall ×)" for r in refs) + " |\n"
    head += "|---|---|" + "---|" * len(refs) + "\n"
    cells = {}
    for v in verdicts:
        cells.setdefault((v["env"], v["method"]), {})[v["reference"]] = (
            f"{v['verdict']} ({v['wall_ratio']:.2f}×)"
        )
    lines = [
        f"| {env} | {method} | " + " | ".join(per.get(r, "–") for r in refs) + " |"
        for (env, method), per in cells.items()
    ]
    return head + "\n".join(lines) + "\n"


def goal(verdicts: list[dict], method: str, reference: str = "nstep", max_wall: float = 2.0):
    """Whether ``method`` reaches the goal against ``reference`` over the envs where both ran:
    its mean AUC at least the reference's on every env, **ahead** (intervals apart) on at least
    one, and its wall-time ratio (:func:`control_verdicts`) at most ``max_wall`` on every env.

    Returns ``(rows, failed)``: one row per env (``auc_ok``, ``wall_ok``, ``max_wall``), and
    the conditions not met (empty when the goal is reached).

    Example:
        >>> v = [dict(env="a", method="m", reference="nstep", auc=-9.0, ref_auc=-10.0,
        ...           verdict="ahead", wall_ratio=1.5)]
        >>> goal(v, "m")[1]
        []
        >>> goal([{**v[0], "verdict": "ties", "wall_ratio": 2.5}], "m")[1]
        ['ahead of nstep on no env', 'wall time over 2× nstep on a']
    """
    rows = [
        {
            **v,
            "auc_ok": v["auc"] >= v["ref_auc"],
            "wall_ok": v["wall_ratio"] <= max_wall,
            "max_wall": max_wall,
        }
        for v in verdicts
        if v["method"] == method and v["reference"] == reference
    ]
    if not rows:
        raise SystemExit(f"no verdict of {method!r} against {reference!r} in the table")
    failed = [f"mean AUC below {reference} on {r['env']}" for r in rows if not r["auc_ok"]]
    if not any(r["verdict"] == "ahead" for r in rows):
        failed.append(f"ahead of {reference} on no env")
    failed += [f"wall time over {max_wall:g}× {reference} on {r['env']}" for r in rows
               if not r["wall_ok"]]  # fmt: skip
    return rows, failed


def goal_markdown(rows: list[dict], failed: list[str]) -> str:
    """:func:`goal`'s rows as a table and its conclusion as one line."""
    m, ref, max_wall = rows[0]["method"], rows[0]["reference"], rows[0]["max_wall"]
    head = (
        f"| env | {m} AUC | {ref} AUC | verdict | wall × | AUC ≥ {ref} | wall ≤ {max_wall:g}× |\n"
        "|---|---|---|---|---|---|---|\n"
    )
    yes = {True: "yes", False: "no"}
    lines = [
        f"| {r['env']} | {r['auc']:.1f} | {r['ref_auc']:.1f} | {r['verdict']} | "
        f"{r['wall_ratio']:.2f}× | {yes[bool(r['auc_ok'])]} | {yes[bool(r['wall_ok'])]} |"
        for r in rows
    ]
    end = "**Goal reached.**" if not failed else "**Goal not reached**: " + "; ".join(failed) + "."
    return head + "\n".join(lines) + "\n\n" + end + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="a sweep's folder (its table.csv)")
    parser.add_argument("--references", default=",".join(REFERENCES), help="comma list")
    parser.add_argument("--goal", help="a method: write goal.md (goal() against nstep)")
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    rows = control_verdicts(read_rows(folder / "table.csv", TEXT), args.references.split(","))
    if not rows:
        raise SystemExit(f"no method of {folder / 'table.csv'} has a reference among them")
    write_csv(folder / "verdicts.csv", rows)
    (folder / "verdicts.md").write_text(markdown(rows))
    if args.goal:
        (folder / "goal.md").write_text(goal_markdown(*goal(rows, args.goal)))
    write_meta(folder, module="benchmarks.control.verdicts", argv=argv, protocol=None,
               config=vars(args))  # fmt: skip
    print(markdown(rows))


if __name__ == "__main__":
    main()
