"""An output folder that one run owns at a time and that never mixes two runs' files.

    with OutputFolder("results") as folder:      # ConfigurationError if another run holds it
        write files into folder.staging
        folder.publish()                          # they replace the previous run's files

- **Exclusive**: ``open`` takes an advisory lock (``fcntl.flock`` on ``.cosim.lock`` in the
  folder, non-blocking); a second run into the same folder fails at once with exit status 2
  instead of interleaving its rows with the first's.
- **Atomic**: the files are written into a hidden staging folder inside the output folder (the
  same file system, so each move is a ``rename``). ``publish`` then removes the files the
  previous run listed in ``.cosim-files.json`` (its plots included) and moves the new ones in,
  metrics.json last, and lists them. A failed or interrupted run publishes its partial rows
  and status the same way; a run rejected before it started publishes nothing, and the folder
  keeps the previous run's files.
- **Nothing lost**: when writing or moving fails (disk full, a file-size limit, a file that
  cannot be replaced), ``OutputError`` says what failed and where the files written so far
  are kept (the staging folder, which is then left in place).
- Without ``fcntl`` (not POSIX) there is no lock; everything else holds.
- The lock file stays (removing it would let two runs lock two different files); nothing else
  of a run's bookkeeping remains after ``close``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from .errors import ConfigurationError, OutputError

try:
    import fcntl
except ImportError:          # not POSIX (Windows): no lock, the staging still holds
    fcntl = None

__all__ = ["OutputFolder", "LOCK_NAME", "MANIFEST_NAME"]

LOCK_NAME = ".cosim.lock"
MANIFEST_NAME = ".cosim-files.json"
_STAGING_PREFIX = ".cosim-partial-"
#: Published last, so that a reader who sees the new metrics sees the new table too.
_LAST = "metrics.json"


class OutputFolder:
    """The output folder of one run or compare (module docstring)."""

    def __init__(self, path: str | os.PathLike, expected: tuple = ("result.csv", "metrics.json")):
        self.path = Path(path)
        self.expected = expected
        self.staging: Path | None = None
        self._lock = None
        self._keep = False      # a failed write keeps the staging folder (it is named)

    def __enter__(self) -> "OutputFolder":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        """Create the folder, lock it, check the files it will replace, make the staging."""
        where = str(self.path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._lock = open(self.path / LOCK_NAME, "a+")
        except OSError as exc:
            raise ConfigurationError(f"cannot write to output folder {where!r}: "
                                     f"{exc.strerror or exc}") from None
        try:
            if fcntl is not None:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            self._lock = None
            raise ConfigurationError(f"output folder {where!r} is in use by another run "
                                     f"(wait for it, or choose another --out)") from None
        for name in self.expected:
            target = self.path / name
            if target.is_dir() and not target.is_symlink():
                self.close()
                raise ConfigurationError(f"cannot write {str(target)!r}: it is a folder")
        try:
            self.staging = Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=self.path))
        except OSError as exc:
            self.close()
            raise ConfigurationError(f"cannot write to output folder {where!r}: "
                                     f"{exc.strerror or exc}") from None

    def close(self) -> None:
        """Drop an unpublished staging folder and release the lock."""
        if self.staging is not None and self.staging.exists() and not self._keep:
            shutil.rmtree(self.staging, ignore_errors=True)
        if self._lock is not None:
            if fcntl is not None:
                fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def fail(self, what: str, exc: OSError, note: str = "") -> OutputError:
        """An OutputError for a failed write; the staging folder is kept and named."""
        self._keep = True
        reason = exc.strerror or str(exc)
        return OutputError(f"{what} failed ({reason}); the files written so far are kept in "
                           f"{self.staging}{note}")

    def publish(self) -> list:
        """Replace the previous run's files with the staged ones; return the new paths."""
        if self.staging is None:
            raise RuntimeError(f"OutputFolder({str(self.path)!r}).publish() before open()")
        new = sorted(p.name for p in self.staging.iterdir())
        new.sort(key=lambda n: n == _LAST)
        old = self._previous()
        try:
            for name in old:
                if name not in new:
                    _remove(self.path / name)
            for name in new:
                _move(self.staging / name, self.path / name)
            (self.path / MANIFEST_NAME).write_text(json.dumps(new) + "\n")
        except OSError as exc:
            raise self.fail(f"putting the files in {str(self.path)!r} "
                            f"({getattr(exc, 'filename', '') or ''})", exc) from None
        shutil.rmtree(self.staging, ignore_errors=True)
        self.staging = None
        return [self.path / n for n in new]

    def _previous(self) -> list:
        try:
            names = json.loads((self.path / MANIFEST_NAME).read_text())
        except (OSError, ValueError):
            return []
        # Only plain names inside the folder (a hand-edited list cannot delete elsewhere).
        return [n for n in names if isinstance(n, str) and n and "/" not in n
                and n not in (".", "..", LOCK_NAME, MANIFEST_NAME)]


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _move(src: Path, dst: Path) -> None:
    """``rename`` src onto dst; a folder replaces a folder (the old one removed after)."""
    if src.is_dir() and dst.is_dir() and not dst.is_symlink():
        trash = dst.with_name(f"{_STAGING_PREFIX}old-{dst.name}-{os.getpid()}")
        os.replace(dst, trash)
        os.replace(src, dst)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(src, dst)
