"""Output files, written safely: paths checked before any work, every file written atomically.

A long run (a sweep, an atlas, the bench, a chart) checks its output path first, so that it never
ends in an unwritable path; a file is written to a temporary file beside it and renamed
(``os.replace``), so that a failure leaves no half-written output and an old file intact.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager

__all__ = ["check_output_path", "atomic_path", "atomic_write"]


def check_output_path(path, extensions, name: str = "out") -> str:
    """``path`` as a string if a file with one of ``extensions`` can be written there, else ValueError."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in extensions:
        raise ValueError(f"{name} must end in one of {', '.join(extensions)}, got {path!r}")
    if os.path.isdir(path):
        raise ValueError(f"{name} is a directory: {path!r}")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ValueError(f"{name}: directory {parent!r} does not exist")
    try:  # os.access says yes for root, and for /proc: create (and remove) a file to be sure
        fd, probe = tempfile.mkstemp(prefix=".hoppercas-probe-", dir=parent)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise ValueError(f"{name}: cannot write into directory {parent!r} ({exc.strerror})") from None
    return path


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` (``os.replace``), else it is removed.

    The file gets the permissions of a newly created file (the umask), not mkstemp's 0600.
    """
    path = os.fspath(path)
    directory, base = os.path.split(os.path.abspath(path))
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
