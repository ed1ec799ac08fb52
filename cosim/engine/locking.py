"""The one lock of an output folder, for a run, a compare and a sweep alike (filelock).

    with folder_lock(Path("results"), ".cosim.lock", "output folder", "run"):
        ...                                   # ConfigurationError at once if another holds it

- **Non-blocking**: a second run or sweep into a locked folder is refused at once with a
  ConfigurationError (exit status 2) naming the folder and what holds it, never waits.
- **What filelock does for us**: ``fcntl.flock`` on POSIX and ``msvcrt`` locking on Windows
  behind one class, so the folder is exclusive on every platform, and the lock file stays after
  release (removing it would let two runs lock two different files).
- **File systems without locks** (NFS mounted ``nolock``, some FUSE): the lock cannot be taken
  for a reason other than a holder; the run goes on unlocked with a logged warning instead of
  failing a user whose results folder lives there.
- **Forked children** (cosim.engine.supervisor) inherit the descriptor and leave with
  ``os._exit``, so they never release the parent's lock.
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path
from typing import Iterator

import filelock

from .errors import ConfigurationError

_log = logging.getLogger(__name__)

__all__ = ["folder_lock"]


@contextlib.contextmanager
def folder_lock(folder: Path, lock_name: str, what: str = "output folder",
                holder: str = "run", shown: str | os.PathLike | None = None) -> Iterator[None]:
    """Create ``folder`` (with its parents) and hold ``folder / lock_name`` exclusively for the
    ``with`` block (module docstring).

    ``what`` names the folder in messages ("output folder", "sweep folder"), ``holder`` what
    may hold it ("run", "sweep"), ``shown`` the folder as the user gave it (default:
    ``folder``). Raises ConfigurationError when another holder has it or the folder or the
    lock file cannot be created.
    """
    where = str(folder if shown is None else shown)
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigurationError(f"cannot write to {what} {where!r}: "
                                 f"{exc.strerror or exc}") from None
    lock = filelock.FileLock(str(Path(folder) / lock_name), timeout=0)
    held = False
    try:
        lock.acquire()
        held = True
    except filelock.Timeout:
        raise ConfigurationError(f"{what} {where!r} is in use by another {holder} (wait for "
                                 f"it, or choose another --out)") from None
    except PermissionError as exc:
        raise ConfigurationError(f"cannot write to {what} {where!r}: "
                                 f"{exc.strerror or exc}") from None
    except OSError as exc:          # no locks on this file system: go on unlocked
        _log.warning("cannot lock %s %r (%s): two %ss into it at once would not be refused",
                     what, where, exc.strerror or exc, holder)
    try:
        yield
    finally:
        if held:
            lock.release()
