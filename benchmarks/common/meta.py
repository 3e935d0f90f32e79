"""``meta.json``: what every benchmark writes beside its outputs — the command line, the git
commit, the protocol and the resolved configuration — so that a label means one thing per
results folder."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from benchmarks import ROOT
from benchmarks.common.files import write_text_atomic

__all__ = ["command_line", "git_commit", "write_meta"]

# what a result depends on: a change here that is not committed makes the commit say too little
WATCHED = ("benchmarks", "recipes", "torchrl_gamma")


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=30, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_commit() -> str:
    """``git rev-parse HEAD`` of the checkout, or ``"unknown"`` outside a git checkout."""
    return _git("rev-parse", "HEAD") or "unknown"


def _dirty() -> bool | None:
    status = _git("status", "--porcelain", "--", *WATCHED)
    return None if status is None else bool(status)


def command_line(module: str, argv: Sequence[str] | None) -> str:
    """The command that runs ``module`` with ``argv`` from the checkout's root.

    Example:
        >>> command_line("benchmarks.control.compare", ["--seeds", "0,1", "--sweep", ""])
        "python -m benchmarks.control.compare --seeds 0,1 --sweep ''"
    """
    args = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["python", "-m", module, *map(str, args)])


def write_meta(
    out: Path,
    *,
    module: str,
    argv: Sequence[str] | None,
    protocol: str | None,
    config: dict,
) -> dict:
    """Write ``out/meta.json``: ``command``, ``commit``, ``dirty`` (uncommitted changes to
    :data:`WATCHED` when it ran; ``null`` outside git), ``protocol`` and ``config`` (the
    resolved configuration). A folder written before by another command or commit keeps
    those in ``earlier``, oldest first. Returns what it wrote."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "meta.json"
    meta = dict(
        command=command_line(module, argv),
        commit=git_commit(),
        dirty=_dirty(),
        protocol=protocol,
        config=config,
    )
    earlier = []
    if path.is_file():
        try:
            before = json.loads(path.read_text())
        except json.JSONDecodeError:
            before = {}
        earlier = before.get("earlier", [])
        if (before.get("command"), before.get("commit")) != (meta["command"], meta["commit"]):
            keep = ("command", "commit", "dirty", "protocol")
            earlier.append({k: before.get(k) for k in keep})
    if earlier:
        meta["earlier"] = earlier
    write_text_atomic(path, json.dumps(meta, indent=1, default=str) + "\n")
    return meta
