"""Named protocols: small YAML files under a question's ``protocols/`` folder, so that a
results page cites ``--protocol <name>`` rather than a dozen flags.

A protocol file holds the values of the script's options (the same names as its flags, with
``_`` for ``-``), a ``description`` and the ``results`` page it produces; ``base: <name>``
starts from another protocol's values. Flags given on the command line override the
protocol's values, and the script writes the resolved values into its output's ``meta.json``.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from pathlib import Path

import yaml

__all__ = ["load_protocol", "protocol_from_argv", "protocol_names"]

ALWAYS = ("description", "results")


def protocol_names(folder: Path) -> list[str]:
    """The protocols in ``folder`` (its ``*.yaml`` files), sorted."""
    return sorted(p.stem for p in Path(folder).glob("*.yaml"))


def load_protocol(folder: Path, name: str, keys: Iterable[str]) -> dict:
    """The protocol ``name`` from ``folder/<name>.yaml``, its ``base`` resolved (the file's
    own values over its base's), with its ``name``; a key outside ``keys`` is an error.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> _ = (folder / "long.yaml").write_text("seeds: [0, 1]\\nframes: 100\\n")
        >>> _ = (folder / "longer.yaml").write_text("base: long\\nframes: 300\\n")
        >>> load_protocol(folder, "longer", ["seeds", "frames"])
        {'seeds': [0, 1], 'frames': 300, 'name': 'longer'}
    """
    folder, keys = Path(folder), set(keys) | set(ALWAYS)
    path = folder / f"{name}.yaml"
    if not path.is_file():
        raise SystemExit(
            f"unknown protocol {name!r}: choose from {protocol_names(folder)} (the files in "
            f"{folder}), or add {path.name} there"
        )
    values = yaml.safe_load(path.read_text()) or {}
    if not isinstance(values, dict):
        raise SystemExit(f"{path}: a protocol is a mapping of option: value, got {values!r}")
    base = values.pop("base", None)
    unknown = sorted(set(values) - keys)
    if unknown:
        raise SystemExit(f"{path}: unknown keys {unknown}; a protocol sets {sorted(keys)}")
    if base is not None:
        inherited = load_protocol(folder, base, keys)
        inherited.pop("description", None)  # a protocol's description is its own
        values = {**inherited, **values}
    return {**values, "name": name}


def protocol_from_argv(argv: Sequence[str] | None, folder: Path, keys, default: str) -> dict:
    """The protocol a command line names: ``--protocol <name>``, or ``--smoke`` (the
    ``smoke`` protocol), else ``default`` — read before the script's own parser, whose
    defaults it sets.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> _ = (folder / "smoke.yaml").write_text("seeds: [0]\\n")
        >>> protocol_from_argv(["--smoke", "--out", "x"], folder, ["seeds"], "full")
        {'seeds': [0], 'name': 'smoke'}
    """
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--protocol", default=None)
    pre.add_argument("--smoke", action="store_true")
    known, _ = pre.parse_known_args(argv)
    if known.smoke and known.protocol not in (None, "smoke"):
        raise SystemExit(f"--smoke is the smoke protocol; drop it or --protocol {known.protocol}")
    name = "smoke" if known.smoke else known.protocol or default
    return load_protocol(folder, name, keys)
