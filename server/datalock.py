"""One process at a time writes a data folder: an OS file lock on ``<data>/hsc.lock``.

``hsc serve`` (and every command that writes the store) takes the lock before anything
touches the database, and holds it until it exits; the operating system releases it when the
process dies, even by ``kill -9``, so a stale lock file never blocks a restart. A second
process gets :class:`DataFolderBusy`, naming the holder's PID from the lock file. Standard
library only: the CLI takes the lock before importing the platform.
"""

from __future__ import annotations

import fcntl
import os
import sys
from pathlib import Path

LOCK_NAME = "hsc.lock"


class DataFolderBusy(RuntimeError):
    """Another process holds the data folder's lock."""


class DataLock:
    """An exclusive ``flock`` on the folder's lock file, held while this object is open."""

    def __init__(self, folder: Path, fd: int) -> None:
        self.folder, self._fd = Path(folder), fd

    @property
    def path(self) -> Path:
        return self.folder / LOCK_NAME

    @classmethod
    def acquire(cls, folder: Path | str, what: str | None = None) -> DataLock:
        """Lock ``folder`` (created if missing) or raise :class:`DataFolderBusy` at once."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / LOCK_NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)  # not truncated: the holder's PID stays readable
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise DataFolderBusy(f"the data folder {str(folder)!r} is in use by {holder} (lock file {path}); "
                                 "stop it first, or use another --data folder") from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {what or ' '.join(['hsc', *sys.argv[1:2]])}\n".encode(), 0)
        return cls(folder, fd)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> DataLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    text = os.pread(fd, 200, 0).decode(errors="replace").strip()
    pid, _, what = text.partition(" ")
    if not pid.isdigit():
        return "another process (its PID is not recorded yet)"
    return f"{what or 'another process'} (PID {pid})"
