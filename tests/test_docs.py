"""The front door holds: every relative link in README.md and docs/**/*.md resolves, every
``#anchor`` names a heading of its target, and the API site builds with ``mkdocs build --strict``.
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", ROOT / "CHANGELOG.md", *(ROOT / "docs").rglob("*.md")])
PAGES = [p for p in PAGES if p.exists()]

_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
_INLINE_CODE = re.compile(r"`[^`\n]*`")
# [text](target "title") and ![alt](target); the target ends at whitespace or ')'
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)
_HTML_ID = re.compile(r"<a\s+(?:name|id)=\"([^\"]+)\"")


def _strip_code(text: str) -> str:
    return _INLINE_CODE.sub("", _FENCE.sub("", text))


def github_slug(heading: str) -> str:
    """GitHub's anchor for a heading: lowercase, punctuation other than ``-``/``_`` dropped,
    each space a hyphen (no collapsing).

    >>> github_slug("Running on a cluster (Ray)")
    'running-on-a-cluster-ray'
    >>> github_slug("Speed: `benchmarks/recipe_speed.py`")
    'speed-benchmarksrecipe_speedpy'
    """
    text = re.sub(r"<[^>]+>", "", heading).strip().lower()
    text = "".join(c for c in text if c.isalnum() or c in " -_")
    return text.replace(" ", "-")


def markdown_slug(heading: str) -> str:
    """Python-Markdown's ``toc`` anchor (what the MkDocs site uses): ASCII-folded, punctuation
    dropped, runs of spaces and hyphens one hyphen.

    >>> markdown_slug("γ-MVE at SAC's cost")
    '-mve-at-sacs-cost'
    """
    text = unicodedata.normalize("NFKD", re.sub(r"<[^>]+>", "", heading))
    text = text.encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    """Every anchor a link may name in ``page``: its headings under both slug rules (with
    GitHub's ``-1``, ``-2`` suffixes for repeats) and explicit ``<a id=...>`` targets."""
    text = _FENCE.sub("", page.read_text(encoding="utf-8"))
    found: set[str] = set(_HTML_ID.findall(text))
    seen: dict[str, int] = {}
    for _, title in _HEADING.findall(text):
        title = title.replace("`", "")
        for slug in {github_slug(title), markdown_slug(title)}:
            n = seen.get(slug, 0)
            found.add(slug if n == 0 else f"{slug}-{n}")
            found.add(f"{slug}_{n}")  # Python-Markdown's suffix for repeats
            seen[slug] = n + 1
    return found


def links(page: Path) -> list[str]:
    return _LINK.findall(_strip_code(page.read_text(encoding="utf-8")))


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """The links of ``page`` that do not resolve, each with the reason (paths from ``root``)."""
    bad = []
    for target in links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto: ...
            continue
        path, _, anchor = target.partition("#")
        dest = page if not path else (page.parent / path).resolve()
        if not dest.exists():
            where = dest.relative_to(root) if dest.is_relative_to(root) else dest
            bad.append(f"{target}: no file {where}")
            continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {dest.relative_to(root)}")
    return bad


def test_the_pages_exist():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    for page in (
        "README.md",
        "CHANGELOG.md",
        "docs/index.md",
        "docs/guide.md",
        "docs/recipes.md",
        "docs/ablations.md",
        "docs/results/control.md",
        "docs/results/prediction.md",
        "docs/results/speed.md",
        "docs/results/reward_transfer.md",
    ):
        assert page in names, f"{page} is missing"


def test_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines; the front door holds at most 250"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_and_anchor_resolves(page):
    assert broken_links(page) == []


def test_the_link_checker_can_fail(tmp_path):
    (tmp_path / "a.md").write_text("# Title here\n\ntext\n", encoding="utf-8")
    page = tmp_path / "b.md"
    page.write_text(
        "[ok](a.md) [ok](a.md#title-here) [file](missing.md) [anchor](a.md#nope) "
        "[self](#nowhere) [web](https://example.org) `[code](missing2.md)`\n"
        "```\n[fenced](missing3.md)\n```\n",
        encoding="utf-8",
    )
    bad = broken_links(page, root=tmp_path)
    assert [b.split(":")[0] for b in bad] == ["missing.md", "a.md#nope", "#nowhere"]


def test_mkdocs_build_strict(tmp_path):
    """The API site builds with every docstring and page, warnings as errors."""
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},  # mkdocs-material's banner
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    site = tmp_path / "site"
    api = (site / "api" / "value" / "index.html").read_text(encoding="utf-8")
    assert "GammaMVEEstimator" in api  # the docstrings were rendered, not just the page titles
    assert 'class="arithmatex"' in (site / "api" / "functional" / "index.html").read_text()
    for page in ("control", "prediction", "speed"):  # each results page, not a folder's README
        title = (ROOT / "docs" / "results" / f"{page}.md").read_text().splitlines()[0]
        html = (site / "results" / page / "index.html").read_text(encoding="utf-8")
        assert title.lstrip("# ") in html, f"results/{page}/ is not {page}.md"


def _interval(row: dict, name: str) -> str:
    """``mean [lo, hi]`` as the pages print it: Reacher's (returns of about -10) with one
    decimal, the other envs' (hundreds) with none."""
    values = [float(row[k]) for k in (name, f"{name}_lo", f"{name}_hi")]
    digits = 1 if row["env"] == "reacher" else 0
    return "{:.{d}f} [{:.{d}f}, {:.{d}f}]".format(*values, d=digits)


def test_the_readme_control_table_is_the_committed_csv():
    """Every row of the README's four-env table, cell by cell, from
    docs/results/control/evidence/table.csv and, for ``gmve_nstep``, from its own sweep's
    docs/results/control/gmve_nstep/table.csv (no number typed by hand)."""
    control = ROOT / "docs" / "results" / "control"
    rows = {
        (r["env"], r["method"]): r for r in csv.DictReader(open(control / "evidence" / "table.csv"))
    }
    for r in csv.DictReader(open(control / "gmve_nstep" / "table.csv")):
        if r["method"] == "gmve_nstep":
            rows[(r["env"], r["method"])] = r
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    head = lines.index("| env | method | final return | AUC (mean return) | P(AUC > SAC) |")
    table = []
    for line in lines[head + 2 :]:
        if not line.startswith("|"):
            break
        table.append([c.strip() for c in line.strip("|").split("|")])
    assert len(table) >= 12
    for env, method, final, auc, p_improve in table:
        row = rows[(env, method)]
        assert final == _interval(row, "final"), (env, method)
        assert auc == _interval(row, "auc"), (env, method)
        if method == "sac":
            assert p_improve == "–"
        else:
            p = [float(row[k]) for k in ("p_improve", "p_improve_lo", "p_improve_hi")]
            assert p_improve == "{:.2f} [{:.2f}, {:.2f}]".format(*p), (env, method)


def _page_tables(text: str, header: str):
    """(source CSV, rows) for every markdown table on ``text`` under ``header``: the source is
    the last ``control/<folder>/table.csv`` link before the table."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line != header:
            continue
        links = re.findall(r"\(control/([\w.]+)/table\.csv\)", "\n".join(lines[:i]))
        rows = []
        for row in lines[i + 2 :]:
            if not row.startswith("|"):
                break
            rows.append([c.strip() for c in row.strip("|").split("|")])
        yield links[-1], rows


def test_the_control_page_tables_are_the_committed_csvs():
    """Every five-seed table on the control page, final return and AUC cell by cell, from the
    table.csv linked just above it; the levers' table's AUC and wall ratio likewise."""
    control = ROOT / "docs" / "results" / "control"
    text = (ROOT / "docs" / "results" / "control.md").read_text(encoding="utf-8")

    def rows_of(folder):
        with open(control / folder / "table.csv") as f:
            return {(r["env"], r["method"]): r for r in csv.DictReader(f)}

    head = (
        "| env | method | final return | AUC (mean return) | AUC IQM | P(AUC > SAC) "
        "| steps to threshold (reached) | steps to SAC's final (× SAC's) |"
    )
    checked = 0
    for folder, table in _page_tables(text, head):
        rows = rows_of(folder)
        for env, method, final, auc, *_ in table:
            assert final == _interval(rows[(env, method)], "final"), (folder, env, method)
            assert auc == _interval(rows[(env, method)], "auc"), (folder, env, method)
            checked += 1
    assert checked >= 24
    head = "| method | window | γ-model | target | AUC | wall × SAC |"
    (folder, table), *more = list(_page_tables(text, head))
    assert folder == "gmve_nstep_levers" and not more and len(table) == 8
    rows = rows_of(folder)
    for method, _, _, _, auc, wall in table:
        row = rows[("acrobot", method)]
        values = [float(row[k]) for k in ("auc", "auc_lo", "auc_hi")]
        assert auc == "{:.1f} [{:.1f}, {:.1f}]".format(*values), method
        assert wall == f"{float(row['wall_vs_base']):.2f}×", method
