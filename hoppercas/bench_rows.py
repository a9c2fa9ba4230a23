"""The bench's rows and the measurements every part of it shares: a median time, W/R and field errors
against the reference."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field

import numpy as np

from hoppercas.testing import rel_error

__all__ = ["BenchRow", "median_time", "wr_error", "field_error"]


@dataclass(frozen=True)
class BenchRow:
    task: str
    method: str
    settings: str
    case: str
    build_s: float
    solve_s: float
    error_W_over_R: float | None
    error_fields: float | None
    note: str = ""
    extra: dict = field(default_factory=dict, repr=False, compare=False)


def median_time(fn, repeats, min_total_s=0.25, max_repeats=200):
    """Median wall time of ``fn`` over at least ``repeats`` calls; fast calls are repeated until
    ``min_total_s`` has passed (at most ``max_repeats``), so millisecond medians are stable too."""
    times, out = [], None
    while len(times) < repeats or (sum(times) < min_total_s and len(times) < max_repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def wr_error(res, ref):
    """Largest relative W/R error of both orders against the reference (docs/tolerances.md)."""
    if res is None or res.W_over_R_order1 is None or res.W_over_R_order0 is None:
        return None
    return max(rel_error(res.W_over_R_order0, ref.W_over_R_order0), rel_error(res.W_over_R_order1,
                                                                              ref.W_over_R_order1))


def field_error(sol, ref, names):
    """Largest |x − x_ref| / max(1, |x_ref|) over a 41-point grid."""
    if sol is None or not sol.success:
        return None
    th = np.linspace(-ref.hopper.half_angle, ref.hopper.half_angle, 41)
    exact = ref.state(th, names)
    return float(np.max(np.abs(sol.state(th, names) - exact) / np.maximum(1.0, np.abs(exact))))
