"""Output files written so that nothing is lost and nothing is half-written under its name.

Every file the bench writes (signal traces, frame logs, report files) goes through
:class:`SafeOutput`:

* it is written as ``NAME.partial`` in the same folder, created exclusively and held under an
  advisory lock (``fcntl.flock``) for the whole run, so a second run aimed at the same file is
  refused with one line instead of corrupting the first one's;
* on a clean end (the run's end, Ctrl-C, SIGTERM) it is flushed, ``fsync``-ed and renamed to
  ``NAME`` (an existing ``NAME`` is replaced only then, in one step);
* on a write error (disk full, I/O error) the partial file keeps the prefix that was
  completely written (a trace is cut back to its last whole row) and the error names it
  (:class:`hil.errors.OutputError`, exit code 3); ``NAME`` itself is never touched;
* a process killed outright (SIGKILL, power loss) leaves ``NAME.partial`` with what was flushed
  (a trace flushes whole rows every 500 rows), and the next run aimed at ``NAME`` refuses to
  start until that file has been moved away, so a crashed recording is never overwritten.

Paths that exist and are not regular files (``/dev/null``, ``/dev/full``, a FIFO) are written
directly: no partial file, no lock, no rename. :func:`check_outputs` refuses, before anything
is opened, an output equal to an input or to another output, a directory, a missing folder,
and an output another process is writing.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import IO

from hil.errors import ConfigError, OutputError

__all__ = [
    "PARTIAL_SUFFIX",
    "FolderLock",
    "SafeOutput",
    "check_outputs",
    "io_error_text",
    "partial_path",
    "write_text_atomic",
]

PARTIAL_SUFFIX = ".partial"


def partial_path(path: str | os.PathLike[str]) -> Path:
    """Where ``path`` is written until its clean end: ``NAME.partial`` beside it."""
    p = Path(path)
    return p.with_name(p.name + PARTIAL_SUFFIX)


def io_error_text(err: OSError) -> str:
    """``No space left on device`` rather than ``[Errno 28] ...: 'path'``."""
    return err.strerror or (os.strerror(err.errno) if err.errno else str(err)) or type(err).__name__


def _is_special(path: Path) -> bool:
    """True for an existing path that is not a regular file or folder (device, FIFO, socket)."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return a.samefile(b)
    except OSError:
        return False


def _locked_by_other(path: Path) -> bool:
    """True if another process holds the advisory lock of ``path``."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing drops the lock we may just have taken
    return False


def check_outputs(
    outputs: Mapping[str, str | os.PathLike[str] | None],
    inputs: Mapping[str, str | os.PathLike[str] | None] = {},
) -> None:
    """Refuse outputs that would destroy an input, each other or another run's file.

    Parameters
    ----------
    outputs, inputs:
        Option name (``--trace``) -> path, ``None`` for one not given. Inputs that are not
        files (built-in names) are ignored.

    Raises
    ------
    ConfigError
        One line naming the option and path.
    """
    given = [(opt, Path(p)) for opt, p in outputs.items() if p is not None]
    files = [(opt, Path(p)) for opt, p in inputs.items() if p is not None and Path(p).is_file()]
    for k, (opt, path) in enumerate(given):
        for in_opt, in_path in files:
            if _same_file(path, in_path):
                raise ConfigError(
                    f"{opt} {path}: is the input {in_opt} {in_path}; refusing to overwrite it"
                )
        for other_opt, other in given[:k]:
            if _same_file(path, other) and not _is_special(path):
                raise ConfigError(f"{opt} {path}: same file as {other_opt}")
        if _is_special(path):
            continue
        if path.is_dir():
            raise ConfigError(f"{opt} {path}: is a folder, give a file name")
        folder = path.parent
        if not folder.is_dir():
            raise ConfigError(f"{opt} {path}: folder {folder} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ConfigError(f"{opt} {path}: folder {folder} is not writable")
        part = partial_path(path)
        if part.exists():
            if _locked_by_other(part):
                raise ConfigError(f"{opt} {path}: another process is writing it ({part} is locked)")
            raise ConfigError(
                f"{opt} {path}: {part} exists, left by a run that did not end cleanly; "
                "move it away (it holds that run's data) or delete it"
            )


class SafeOutput:
    """One output file: ``NAME.partial`` under an advisory lock, renamed to ``NAME`` at the end.

    Parameters
    ----------
    path:
        The final file name.
    what:
        What the file is, for the error lines ("trace", "frame log").

    Raises
    ------
    ConfigError
        The file cannot be created (folder missing, not writable, locked by another run,
        a partial file left by a crashed run).
    """

    def __init__(self, path: str | os.PathLike[str], what: str) -> None:
        self.path = Path(path)
        self.what = what
        self.direct = _is_special(self.path)
        self.write_path = self.path if self.direct else partial_path(self.path)
        self._lock_fd: int | None = None
        self.finished = False
        if self.direct:
            return
        try:
            fd = os.open(self.write_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError as err:
            busy = _locked_by_other(self.write_path)
            raise ConfigError(
                f"{what} {self.path}: "
                + (
                    f"another process is writing it ({self.write_path} is locked)"
                    if busy
                    else f"{self.write_path} exists, left by a run that did not end cleanly; "
                    "move it away or delete it"
                )
            ) from err
        except OSError as err:
            raise ConfigError(f"{what}: cannot write {self.path}: {io_error_text(err)}") from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:  # pragma: no cover - the file was created by us just now
            os.close(fd)
            raise ConfigError(f"{what} {self.path}: cannot lock {self.write_path}: {err}") from err
        self._lock_fd = fd

    def open_text(self) -> IO[str]:
        """The file for writing text (for writers that take a file object)."""
        try:
            return open(self.write_path, "w", newline="", encoding="utf-8")
        except OSError as err:
            self.abandon()
            raise ConfigError(
                f"{self.what}: cannot write {self.path}: {io_error_text(err)}"
            ) from err

    def commit(self) -> None:
        """Clean end: flush to disk and rename ``NAME.partial`` to ``NAME`` (writer closed)."""
        if self.finished:
            return
        self.finished = True
        if self.direct:
            return
        assert self._lock_fd is not None
        try:
            os.fsync(self._lock_fd)
            os.replace(self.write_path, self.path)
            _fsync_dir(self.path.parent)
        except OSError as err:
            raise OutputError(
                f"{self.what} {self.path}: cannot finish ({io_error_text(err)}); "
                f"the data is in {self.write_path}"
            ) from err
        finally:
            self._unlock()

    def abandon(self) -> None:
        """Error end: keep ``NAME.partial`` as it is (what was written), release the lock."""
        self.finished = True
        if self._lock_fd is not None:
            try:
                os.fsync(self._lock_fd)
            except OSError:
                pass  # the disk that refused the data may refuse the sync too; the prefix stays
        self._unlock()

    def discard(self) -> None:
        """Remove the partial file (nothing worth keeping was written)."""
        self.finished = True
        if not self.direct:
            try:
                self.write_path.unlink()
            except OSError:
                pass
        self._unlock()

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def failure(self, err: OSError, kept: str) -> OutputError:
        """The one-line error of a failed write: what failed and what was kept where."""
        where = self.write_path
        return OutputError(
            f"{self.what} {self.path}: write failed ({io_error_text(err)}); kept {kept}"
            + ("" if self.direct else f" in {where}")
        )


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.EBADF):  # some file systems cannot
            raise
    finally:
        os.close(fd)


def write_text_atomic(path: str | os.PathLike[str], text: str, what: str = "output") -> None:
    """Write a whole small file (JSON, Markdown) through ``NAME.partial`` and a rename.

    Raises
    ------
    OutputError
        The write failed; ``NAME`` is untouched (its old content, or absent).
    """
    out = SafeOutput(path, what)
    try:
        with open(out.write_path, "w", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as err:
        out.discard()
        raise OutputError(
            f"{what} {out.path}: write failed ({io_error_text(err)}); nothing kept"
        ) from err
    out.commit()


class FolderLock:
    """An advisory lock on a whole output folder (``hil report --out DIR``) while it is
    written; partial files a killed writer left in it are removed (they are regenerated).

    Raises
    ------
    ConfigError
        Another process holds the folder.
    """

    def __init__(self, folder: str | os.PathLike[str], what: str) -> None:
        self.folder = Path(folder)
        self._fd = os.open(self.folder, os.O_RDONLY)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(self._fd)
            raise ConfigError(f"{what} {self.folder}: another process is writing it") from err
        for stale in self.folder.glob(f"*{PARTIAL_SUFFIX}"):
            if not _locked_by_other(stale):
                stale.unlink(missing_ok=True)

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
