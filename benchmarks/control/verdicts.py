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

writes ``verdicts.csv`` and ``verdicts.md`` there (the control page quotes ``verdicts.md``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.common.csvio import read_rows, write_csv
from benchmarks.common.meta import write_meta

__all__ = ["REFERENCES", "control_verdicts", "markdown", "verdict"]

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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="a sweep's folder (its table.csv)")
    parser.add_argument("--references", default=",".join(REFERENCES), help="comma list")
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    rows = control_verdicts(read_rows(folder / "table.csv", TEXT), args.references.split(","))
    if not rows:
        raise SystemExit(f"no method of {folder / 'table.csv'} has a reference among them")
    write_csv(folder / "verdicts.csv", rows)
    (folder / "verdicts.md").write_text(markdown(rows))
    write_meta(folder, module="benchmarks.control.verdicts", argv=argv, protocol=None,
               config=vars(args))  # fmt: skip
    print(markdown(rows))


if __name__ == "__main__":
    main()
