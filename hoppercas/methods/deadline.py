"""The time left of a call: a deadline the ladder sets, which the methods read.

:meth:`hoppercas.ladder.Ladder.climb` runs each rung :func:`within` its deadline; IPOPT stops at it
(an iteration callback), CVODES calls of the shooting reference are not started after it
(:class:`OutOfTime`), and the continuations start no step past it.  Time spent building solvers
(:func:`building`: NLPs, integrators, compiled Functions loaded) moves the deadline by as much:
building is never charged to a budget, so a design takes the same path in a fresh process and in
a warm one.  Outside a climb there is no deadline (``time_left()`` is infinite).

:data:`clock` is the one clock (``time.perf_counter``); tests replace it to run a budget in steps
instead of seconds.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import math
import time

from hoppercas.errors import HoppercasError

__all__ = ["OutOfTime", "within", "building", "builder", "time_left", "untimed", "expired", "built_s", "now", "clock"]

#: The clock of every deadline (seconds; replaceable by a test).
clock = time.perf_counter


class OutOfTime(HoppercasError):
    """The deadline of the running rung has passed (raised before work that would start past it)."""


class _Deadline:
    __slots__ = ("at", "paused", "parent")

    def __init__(self, at, parent):
        self.at, self.paused, self.parent = at, 0.0, parent


_CURRENT: contextvars.ContextVar = contextvars.ContextVar("hoppercas_deadline", default=None)


def now() -> float:
    """:data:`clock`'s reading."""
    return clock()


@contextlib.contextmanager
def within(at: float):
    """Run the block with the deadline ``at`` (a :func:`now` reading; ``math.inf``: none), inside any
    running one (building moves both)."""
    token = _CURRENT.set(_Deadline(at, _CURRENT.get()))
    try:
        yield
    finally:
        _CURRENT.reset(token)


@contextlib.contextmanager
def building():
    """Mark the block as building (not solving): the running deadline moves by its duration, and
    :func:`built_s` counts it."""
    global _built, _depth
    start, _depth = clock(), _depth + 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:  # (a block inside another is counted once, by the outer one)
            spent = clock() - start
            _built += spent
            current = _CURRENT.get()
            while current is not None:
                current.paused += spent
                current = current.parent


_built, _depth = 0.0, 0


def builder(fn):
    """Decorator: every call of ``fn`` is :func:`building` (under ``functools.lru_cache``: the misses only)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with building():
            return fn(*args, **kwargs)
    return wrapper


def built_s() -> float:
    """Seconds spent in :func:`building` blocks by this process so far (outermost blocks only)."""
    return _built


def time_left() -> float:
    """Seconds until the running deadline (``math.inf`` without one), building excluded."""
    current = _CURRENT.get()
    if current is None or current.at == math.inf:
        return math.inf
    return current.at + current.paused - clock()


def untimed() -> bool:
    """True inside a climb without a budget (``within(math.inf)`` outermost): no wall-clock limit at
    all applies, not even a method's own per-stage one; its work limits (iterations, steps) alone do."""
    current = _CURRENT.get()
    while current is not None and current.parent is not None:
        current = current.parent
    return current is not None and current.at == math.inf


def expired() -> bool:
    """True if the running deadline has passed."""
    return time_left() <= 0


