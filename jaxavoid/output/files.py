"""Output files: checked before the work, written atomically, saved elsewhere when that fails.

* :func:`check_dir` / :func:`check_file`: an output directory or file that can be written,
  checked (and the directory created) *before* a command computes anything; a bad one raises
  :class:`OutputError` naming the option and the path;
* :func:`atomic_path` / :func:`atomic_open` / :func:`write_text`: every file is written to a
  temporary file in the same directory, then renamed over the target (``os.replace``), so a
  reader never sees half a file and a failed write leaves the old file untouched;
* :func:`fallback_dir`: a fresh directory under the system's temporary directory for what a
  command computed when writing to the requested place failed after the work.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from ..errors import JaxavoidError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FileName = str | os.PathLike
"""A file or directory name: a ``str`` or a :class:`pathlib.Path`."""


class OutputError(JaxavoidError, OSError):
    """An output path that cannot be written (the option, the path and why)."""

    def __init__(self, option: str, path, reason: str):
        self.option = option
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{option} = {self.path!r}: {reason}")


def _writable_dir(directory: Path, option: str, path) -> None:
    """Creates ``directory`` if needed and writes (and removes) a probe file in it."""
    if directory.exists() and not directory.is_dir():
        raise OutputError(option, path, f"{str(directory)!r} exists and is not a directory")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(option, path, f"cannot create the directory {str(directory)!r} "
                                        f"({e.strerror or e})") from None
    _probe(directory, option, path)


def _probe(directory: Path, option: str, path) -> None:
    try:
        fd, name = tempfile.mkstemp(prefix=".jaxavoid-probe-", dir=directory)
    except OSError as e:
        raise OutputError(option, path, f"cannot write in {str(directory)!r} ({e.strerror or e})"
                          ) from None
    os.close(fd)
    os.unlink(name)


def check_dir(path: FileName, option: str = "--out") -> Path:
    """Creates the output directory ``path`` if needed and checks that files can be written in it.

    Raises:
      OutputError: ``path`` is an existing file, cannot be created, or is not writable.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(option, path, "exists and is not a directory (an output directory is "
                                        "expected)")
    _writable_dir(path, option, path)
    return path


def check_file(path: FileName, option: str, suffixes: Sequence[str] | None = None) -> Path:
    """Checks that the output file ``path`` can be written (its directory is created if needed).

    Args:
      suffixes: allowed file name endings (e.g. ``(".png",)``); None allows any.

    Raises:
      OutputError: ``path`` is a directory, has another suffix, or its directory is not
        writable.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(option, path, "is a directory (a file name is expected)")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise OutputError(option, path, f"must end with {' or '.join(suffixes)}")
    _writable_dir(path.parent, option, path)
    return path


@contextlib.contextmanager
def atomic_path(path: FileName) -> Iterator[Path]:
    """Yields a temporary path beside ``path`` (same suffix) and renames it to ``path`` on exit.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}",
                                dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()  # read once at import: os.umask is process-wide, not thread-safe


@contextlib.contextmanager
def atomic_open(path: FileName, mode: str = "w", **kw: Any) -> Iterator[IO]:
    """``open`` for writing, atomically (see :func:`atomic_path`); ``kw`` go to :func:`open`."""
    with atomic_path(path) as tmp, open(tmp, mode, **kw) as f:
        yield f


def write_text(path: FileName, text: str) -> Path:
    """Writes ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)


def fallback_dir(command: str) -> Path:
    """A new directory ``$TMPDIR/jaxavoid-<command>-<time>-XXXX`` for results that could not be
    written where asked."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(tempfile.mkdtemp(prefix=f"jaxavoid-{command}-{stamp}-"))


def save_figure(fig: Figure, path: FileName, **kw: Any) -> Path:
    """``fig.savefig`` to ``path`` atomically (the format follows the suffix); returns the path."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kw)
    return Path(path)
