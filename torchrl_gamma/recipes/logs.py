"""The recipes' logs: TorchRL's logger (wandb offline by default) and the learning-curve plot."""

from __future__ import annotations

import os
from pathlib import Path

from torchrl.record.loggers import get_logger

__all__ = ["make_logger", "plot_history"]


def make_logger(
    backend: str,
    run_dir: str | os.PathLike,
    name: str,
    *,
    wandb_mode: str = "offline",
    wandb_project: str = "torchrl-gamma",
    config: dict | None = None,
    state: dict | None = None,
):
    """TorchRL logger: ``wandb`` (``wandb_mode="offline"``: nothing leaves the machine),
    ``csv`` or ``tensorboard``, writing under ``run_dir/logs``.

    On resume (``state``: the logger's saved ``state_dict``), csv and tensorboard loggers
    continue their files; an offline wandb run cannot be resumed (that needs the server), so a
    new offline run ``<name>-resumed`` starts, its steps still counted in environment frames.
    """
    kwargs = {}
    if backend == "wandb":
        os.environ.setdefault("WANDB_SILENT", "true")
        kwargs["wandb_kwargs"] = {"mode": wandb_mode, "project": wandb_project, "config": config}
        if state is not None and wandb_mode == "offline":
            state, name = None, name + "-resumed"
    elif backend not in ("csv", "tensorboard"):
        raise ValueError(f"logger backend must be wandb, csv or tensorboard, got {backend!r}")
    return get_logger(
        backend,
        logger_name=str(Path(run_dir) / "logs"),
        experiment_name=name,
        state_dict=state,
        **kwargs,
    )


def plot_history(history: list[dict], path: str | os.PathLike, title: str) -> None:
    """Training-episode and evaluation returns against environment steps, as a PNG.

    Needs matplotlib (the ``recipes`` extra).
    """
    try:
        import matplotlib
    except ImportError as err:
        raise ImportError(
            'plotting the learning curve needs matplotlib: pip install "torchrl-gamma[recipes]"'
        ) from err
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    train = [
        (h["frames"], h["train/episode_return"]) for h in history if "train/episode_return" in h
    ]
    evals = [(h["frames"], h["eval/return"]) for h in history if "eval/return" in h]
    if train:
        ax.plot(*zip(*train, strict=True), ".", alpha=0.4, label="train episodes")
    if evals:
        ax.plot(*zip(*evals, strict=True), "o-", label="deterministic evaluation")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
