"""Output files, written safely: paths checked before any work, every file written atomically.

A long run (a sweep, an atlas, the bench, a chart) checks its output path first, so that it never
ends in an unwritable path; a file is written to a temporary file beside it and renamed
(``os.replace``), so that a failure leaves no half-written output and an old file intact.

One rule for missing output folders, on every command: they are created (by
:func:`make_directories`, which returns what it created, so that the caller can say so), once the
inputs are checked and before the work starts.  :func:`check_output_path` accepts a path whose
folders are missing if the nearest existing folder above it is writable.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager

__all__ = ["check_output_path", "check_output_directory", "make_directories", "atomic_path", "atomic_write"]


def _existing_ancestor(directory: str, name: str) -> str:
    """The nearest existing folder at or above ``directory``; ValueError if that is a file."""
    current = directory
    while not os.path.exists(current):
        parent = os.path.dirname(current)
        if parent == current:
            break
        current = parent
    if not os.path.isdir(current):
        raise ValueError(f"{name}: {current!r} is a file, not a directory")
    return current


def _probe(directory: str, name: str) -> None:
    try:  # os.access says yes for root, and for /proc: create (and remove) a file to be sure
        fd, probe = tempfile.mkstemp(prefix=".hoppercas-probe-", dir=directory)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise ValueError(f"{name}: cannot write into directory {directory!r} ({exc.strerror})") from None


def check_output_path(path, extensions, name: str = "out") -> str:
    """``path`` as a string if a file with one of ``extensions`` can be written there, else ValueError.

    Missing folders are allowed (:func:`make_directories` creates them) where the nearest existing
    folder above them is writable.  Nothing is created here.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in extensions:
        raise ValueError(f"{name} must end in one of {', '.join(extensions)}, got {path!r}")
    if os.path.isdir(path):
        raise ValueError(f"{name} is a directory: {path!r}")
    _probe(_existing_ancestor(os.path.dirname(os.path.abspath(path)), name), name)
    return path


def check_output_directory(path, name: str = "out") -> str:
    """``path`` as a string if it is (or can be created as) a writable directory, else ValueError."""
    path = os.fspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{name} must be a directory, got the file {path!r}")
    _probe(_existing_ancestor(os.path.abspath(path), name), name)
    return path


def make_directories(directory) -> str | None:
    """Create ``directory`` and its missing parents; return the outermost one created, or None if it existed.

    For a file's folder pass ``os.path.dirname(path)``.  ValueError (naming the folder) if it cannot be created.
    """
    directory = os.path.abspath(os.fspath(directory) or ".")
    if os.path.isdir(directory):
        return None
    outermost = directory
    while not os.path.exists(os.path.dirname(outermost)):
        outermost = os.path.dirname(outermost)
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the directory {directory!r} ({exc.strerror or exc})") from None
    return outermost


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` (``os.replace``), else it is removed.

    The file gets the permissions of a newly created file (the umask), not mkstemp's 0600.
    """
    path = os.fspath(path)
    directory, base = os.path.split(os.path.abspath(path))
    make_directories(directory)  # the one rule: missing output folders are created
    # the same extension at the end: writers that infer the format from the name (matplotlib) see it
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.tmp.", suffix=os.path.splitext(base)[1], dir=directory)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def atomic_write(path, data: bytes | str) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
