"""Silence C-level stderr while CasADi evaluates a function that may fail.

CasADi prints a failed integrator's inputs to the C stderr before raising;
the caller turns the exception into a status and a message, so the dump is
noise.  File descriptor 2 is redirected for the duration of the call only.
"""

from __future__ import annotations

import contextlib
import os
import sys

__all__ = ["quiet_stderr"]


@contextlib.contextmanager
def quiet_stderr():
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (some embedders): nothing to silence
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
