"""The recipes' checkpoints: atomic writes, and refusal of a file from another configuration."""

from __future__ import annotations

import os
import random
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

__all__ = [
    "CHECKPOINT_VERSION",
    "CheckpointError",
    "load_checkpoint",
    "restore_rng",
    "rng_state",
    "save_checkpoint",
]

CHECKPOINT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (corrupt, or from another configuration)."""


def save_checkpoint(path: str | os.PathLike, state: dict) -> None:
    """Write ``state`` to ``path`` atomically: a temporary file, then a rename over the old one.

    A run killed mid-write leaves the previous checkpoint intact.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "checkpoints" / "last.pt"
        >>> save_checkpoint(path, {"version": CHECKPOINT_VERSION, "fingerprint": {}, "x": 1})
        >>> load_checkpoint(path, fingerprint={})["x"]
        1
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | os.PathLike, *, fingerprint: Mapping) -> dict:
    """Read a checkpoint written with the configuration whose fingerprint is ``fingerprint``.

    Raises:
        CheckpointError: the file is corrupt, is not a recipe checkpoint, or was written with
            another configuration (the message names the sections that differ and the fix).
    """
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the file is unusable
        raise CheckpointError(
            f"checkpoint {path} is corrupt or unreadable ({type(err).__name__}: {err}); delete it "
            "to start afresh, or set run_dir to another folder"
        ) from err
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} is not a torchrl-gamma recipe checkpoint "
            f"(version {CHECKPOINT_VERSION})"
        )
    saved, now = state["fingerprint"], dict(fingerprint)
    if saved != now:
        diff = sorted(k for k in now if saved.get(k) != now[k])
        raise CheckpointError(
            f"checkpoint {path} was written with a different configuration in {diff}: "
            f"saved {[saved.get(k) for k in diff]}, now {[now[k] for k in diff]}; resume with the "
            "original settings or use another run_dir"
        )
    return state


def rng_state() -> dict:
    """The states of every random generator a run draws from (torch, CUDA, numpy, Python)."""
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),  # noqa: NPY002
        "python": random.getstate(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
    }


def restore_rng(state: dict) -> None:
    """Put back what :func:`rng_state` saved."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    random.setstate(state["python"])
    if state["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
