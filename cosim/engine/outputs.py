"""An output folder that one run owns at a time and that never mixes two runs' files.

    with OutputFolder("results") as folder:      # ConfigurationError if another run holds it
        write files into folder.staging
        folder.publish()                          # they replace the previous run's files

- **Exclusive**: ``open`` takes the folder's lock (cosim.engine.locking: ``.cosim.lock`` in the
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
- The lock file stays (removing it would let two runs lock two different files); nothing else
  of a run's bookkeeping remains after ``close``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path

from .errors import ConfigurationError, OutputError
from .locking import folder_lock

_log = logging.getLogger(__name__)

__all__ = ["OutputFolder", "LOCK_NAME", "MANIFEST_NAME"]

LOCK_NAME = ".cosim.lock"
MANIFEST_NAME = ".cosim-files.json"
_STAGING_PREFIX = ".cosim-partial-"
#: Published last, so that a reader who sees the new metrics sees the new table too.
_LAST = "metrics.json"


class OutputFolder:
    """The output folder of one run or compare (module docstring).

    ``files`` are the names of files a run will write (a folder there is refused);
    ``folders`` the subfolders a compare will write: an existing folder of that name is
    replaced only if an earlier run listed it (it is the user's otherwise, and refused).
    """

    def __init__(self, path: str | os.PathLike, files: tuple = ("result.csv", "metrics.json"),
                 folders: tuple = ()):
        self.path = Path(path).absolute()      # a chdir during the run cannot move it
        self.shown = str(path)                 # as the user gave it, for messages
        self.files, self.folders = files, folders
        self.staging: Path | None = None
        self._lock = None
        self._keep = False      # a failed write keeps the staging folder (it is named)

    def __enter__(self) -> "OutputFolder":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        """Create the folder, lock it, check what it will replace, make the staging."""
        where = self.shown
        self._lock = contextlib.ExitStack()
        self._lock.enter_context(folder_lock(self.path, LOCK_NAME, "output folder", "run",
                                             shown=where))
        previous = set(self._previous())
        problem = None
        for name in self.files:
            target = self.path / name
            if target.is_dir() and not target.is_symlink():
                problem = f"cannot write {str(Path(where) / name)!r}: it is a folder"
        for name in self.folders:
            target = self.path / name
            if (target.exists() or target.is_symlink()) and name not in previous:
                problem = (f"cannot write {str(Path(where) / name)!r}: it exists and no "
                           f"earlier run wrote it (move it, or choose another --out)")
        if problem is None:
            try:
                self.staging = Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=self.path))
            except OSError as exc:
                problem = f"cannot write to output folder {where!r}: {exc.strerror or exc}"
        if problem is not None:
            self.close()
            raise ConfigurationError(problem)

    def close(self) -> None:
        """Drop an unpublished staging folder and release the lock."""
        if self.staging is not None and self.staging.exists() and not self._keep:
            shutil.rmtree(self.staging, ignore_errors=True)
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def fail(self, what: str, exc: OSError, note: str = "") -> OutputError:
        """An OutputError for a failed write; the staging folder is kept and named."""
        self._keep = True
        reason = exc.strerror or str(exc)
        return OutputError(f"{what} failed ({reason}); the files written so far are kept in "
                           f"{self.staging}{note}")

    def publish(self) -> list:
        """Replace the previous run's files with the staged ones; return the new paths.

        The previous entries (the listed ones, and any of the new names) are first moved
        into a trash folder, then the new ones in, metrics.json last; on a failure every move
        is undone, so the folder holds the previous run's files, never a mix.
        """
        if self.staging is None:
            raise RuntimeError(f"OutputFolder({self.shown!r}).publish() before open()")
        new = sorted(p.name for p in self.staging.iterdir())
        new.sort(key=lambda n: n == _LAST)
        old = [n for n in dict.fromkeys(self._previous() + new)
               if (self.path / n).exists() or (self.path / n).is_symlink()]
        trash = Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX + "old-", dir=self.path))
        moved_out, moved_in = [], []
        try:
            for name in old:
                os.replace(self.path / name, trash / name)
                moved_out.append(name)
            for name in new:
                os.replace(self.staging / name, self.path / name)
                moved_in.append(name)
            manifest = self.path / (MANIFEST_NAME + ".new")
            manifest.write_text(json.dumps(new) + "\n")
            os.replace(manifest, self.path / MANIFEST_NAME)
        except OSError as exc:
            for name in reversed(moved_in):
                with contextlib.suppress(OSError):
                    os.replace(self.path / name, self.staging / name)
            for name in reversed(moved_out):
                with contextlib.suppress(OSError):
                    os.replace(trash / name, self.path / name)
            shutil.rmtree(trash, ignore_errors=True)
            raise self.fail(f"putting the files in {self.shown!r} "
                            f"({getattr(exc, 'filename', '') or ''})", exc) from None
        shutil.rmtree(trash, ignore_errors=True)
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
                and n not in (".", "..", LOCK_NAME, MANIFEST_NAME)
                and not n.startswith(_STAGING_PREFIX)]
