"""Writing the benchmarks' CSV outputs, and reading their numeric rows back."""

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


def parse_row(row: dict, text=("env", "model")) -> dict:
    """A ``csv.DictReader`` row with every column but ``text`` as a float; empty cells (a
    column an older writer did not have) are left out."""
    return {k: (v if k in text else float(v)) for k, v in row.items() if v != ""}


def read_rows(path: Path, text=("env", "model")) -> list[dict]:
    """Every row of the CSV at ``path``, parsed by :func:`parse_row`."""
    with open(path) as f:
        return [parse_row(r, text) for r in csv.DictReader(f)]
