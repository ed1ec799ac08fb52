"""Per-process scratch folders in the temporary folder, and the removal of those left behind.

A process that extracts archives (FMUs, SSP files) extracts them into one root folder of its
own, ``<prefix><pid>_<random>`` (``process_root``), removed at exit by atexit. A process ended
by a signal skips atexit (a pebble worker stopped with SIGTERM, a supervised child the
watchdog SIGKILLs, the OOM killer), and its root would stay for good: for this project's five
FMUs about 11 MB a process. So when a process makes its root, it first removes the roots of
the same prefix whose process no longer exists and that belong to this user
(``remove_orphans``); the sweep's pool calls that too once its workers have ended. A reused
process id only keeps a stale root until a later call finds its process gone.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import psutil

_ROOTS: dict[str, Path] = {}        # {prefix: this process's root}


def process_root(prefix: str) -> Path:
    """This process's root folder for ``prefix`` (made once, removed at exit)."""
    if prefix not in _ROOTS:
        remove_orphans(prefix)
        root = Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}_"))
        atexit.register(shutil.rmtree, root, True)
        _ROOTS[prefix] = root
    return _ROOTS[prefix]


def remove_orphans(prefix: str) -> int:
    """Remove the roots of ``prefix`` of this user's processes that are gone; return how many
    (none where the system has no user ids)."""
    if not hasattr(os, "getuid"):
        return 0
    removed = 0
    for folder in Path(tempfile.gettempdir()).glob(f"{prefix}*_*"):
        try:
            pid = int(folder.name[len(prefix):].split("_", 1)[0])
            if folder.stat().st_uid != os.getuid() or not folder.is_dir():
                continue
        except (ValueError, OSError):
            continue
        if pid != os.getpid() and not psutil.pid_exists(pid):
            shutil.rmtree(folder, ignore_errors=True)
            removed += 1
    return removed
