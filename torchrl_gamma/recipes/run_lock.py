"""An exclusive lock on a run directory: one writer at a time, released when its process dies.

A recipe run (and every sweep task, which runs the recipe) holds ``<run_dir>/.lock`` for as long
as it writes there. A second writer — a restarted sweep whose orphaned worker still runs, two
sweeps pointed at one ``--out``, a user's second terminal — is refused with :class:`RunLockedError`
naming the holder, instead of interleaving checkpoints and logs with it.

The lock is ``flock(2)`` on an open file: the kernel drops it when the holder's process exits,
however it exits (``kill -9`` included), so there is never a stale lock to clean up. On a Linux
NFS client ``flock`` is carried out with POSIX byte-range locks, which the server arbitrates
between machines: the same lock protects a run directory on a cluster's shared filesystem.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

__all__ = ["RunDirLock", "RunLockedError"]

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None
    import msvcrt


class RunLockedError(RuntimeError):
    """Another process holds the run directory's lock."""


class RunDirLock:
    """Context manager: hold ``<run_dir>/.lock`` exclusively, or raise :class:`RunLockedError`.

    Example:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> with RunDirLock(d):
        ...     try:
        ...         RunDirLock(d).acquire()
        ...     except RunLockedError as err:
        ...         print("refused")
        refused
    """

    def __init__(self, run_dir: str | os.PathLike) -> None:
        self.path = Path(run_dir) / ".lock"
        self._fd: int | None = None

    def acquire(self) -> RunDirLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            else:  # pragma: no cover
                msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            os.lseek(fd, 0, os.SEEK_SET)
            holder = os.read(fd, 4096).decode(errors="replace").strip() or "holder unknown"
            os.close(fd)
            raise RunLockedError(
                f"{self.path.parent} is being written by another process ({holder}); wait for "
                "it to finish or stop it (a run resumes from its last checkpoint), or choose "
                "another run_dir"
            ) from None
        info = dict(host=socket.gethostname(), pid=os.getpid(), since=time.strftime("%FT%T"))
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, json.dumps(info).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.close(self._fd)  # closing the last descriptor drops the flock
            self._fd = None

    def __enter__(self) -> RunDirLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
