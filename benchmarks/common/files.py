"""Result files that concurrent tasks and killed runs cannot leave half-written."""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["read_json", "write_text_atomic"]


def write_text_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` through a temporary file beside it (``<name>.<pid>.tmp``) and an
    atomic rename: a reader sees the old file or the whole new one; the folder is made if
    missing.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "a" / "x.json"
        >>> write_text_atomic(path, "{}"); path.read_text(), sorted(os.listdir(path.parent))
        ('{}', ['x.json'])
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def read_json(path: Path):
    """The JSON value in ``path``, or ``None`` when there is no such file (not written yet)."""
    path = Path(path)
    return json.loads(path.read_text()) if path.is_file() else None
