"""Running a recipe from the command line: a user's mistake is one line, a bug a traceback."""

from __future__ import annotations

import sys
from collections.abc import Callable

from torchrl_gamma.recipes.checkpoint import CheckpointError
from torchrl_gamma.recipes.config import ConfigError
from torchrl_gamma.recipes.guard import NonFiniteError
from torchrl_gamma.recipes.run_lock import RunLockedError

__all__ = ["USER_ERRORS", "report", "run_or_exit"]

# what a user can cause and fix: a bad setting, a checkpoint that does not fit, a run directory
# another process writes, a run that diverged (each message says what to change)
USER_ERRORS = (ConfigError, CheckpointError, RunLockedError, NonFiniteError)


def run_or_exit(fn: Callable, *args, **kwargs):
    """``fn(*args, **kwargs)``; one of :data:`USER_ERRORS` ends the process with its message on
    one line (``error: ...``) and exit status 2, without a traceback. Anything else — a bug —
    propagates with its traceback.

    Example (the message goes to stderr):
        >>> def bad():
        ...     raise ConfigError("optim.lr must be > 0, got -1")
        >>> try:
        ...     run_or_exit(bad)
        ... except SystemExit as stop:
        ...     print(stop.code)
        2
    """
    try:
        return fn(*args, **kwargs)
    except USER_ERRORS as err:
        print(f"error: {err}", file=sys.stderr)
        sys.stderr.flush()
        raise SystemExit(2) from None


def report(summary: dict) -> None:
    """Print where a finished run's results are."""
    print(
        f"\nDone: {summary['frames']} frames in {summary['wall_time_s']:.0f} s, "
        f"final deterministic return {summary['final_eval_return']}\n"
        f"  updates:    {summary['counters']}\n"
        f"  logs:       {summary['logs']}\n"
        f"  plot:       {summary['plot']}\n"
        f"  checkpoint: {summary['checkpoint']}"
    )
