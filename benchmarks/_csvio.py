"""Writing the benchmarks' CSV outputs."""

from __future__ import annotations

import csv
from pathlib import Path


def write_csv(path: Path, rows: list[dict]) -> None:
    """``rows`` as a CSV with a header, in ``path`` (its folder made if missing).

    The columns are every key of every row, in first-seen order, so rows written by an older
    version (fewer columns) and newer ones share one file; a row's missing columns are empty.
    """
    fields = list(dict.fromkeys(k for row in rows for k in row))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(rows)
