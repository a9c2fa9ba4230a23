"""Parameter sweeps with continuation, for any task (fields, sizing, stagnant zone).

One built solver serves the whole sweep (material and geometry are NLP parameters);
each point is warm-started from its neighbour.  When a point fails, the step towards
it is shortened (bisected) from the last good point; if even short steps fail, the
sweep records an *existence limit* — the last value with a solution and the first
without — and carries on (later points are tried from a cold start).

Parallel sweeps split the values into contiguous chunks, one continuation per chunk, run
through any :class:`concurrent.futures.Executor` (e.g. ``ProcessPoolExecutor``, or
``dask.distributed.Client(...).get_executor()`` for a cluster).
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from hoppercas.model.parameters import Hopper, Material

__all__ = ["sweep", "SweepResult", "SweepPoint", "SWEEP_PARAMETERS", "SWEEP_TASKS"]

SWEEP_PARAMETERS = ("mu", "wall_friction", "delta", "half_angle", "a")
SWEEP_TASKS = ("solve", "size", "stagnant")
METHODS = ("auto", "fast", "nlp", "shooting")


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep: the parameter value, the outcome and the scalar outputs."""

    value: float
    status: int
    message: str
    outputs: dict = field(default_factory=dict)
    solve_time_s: float = math.nan

    @property
    def success(self) -> bool:
        return self.status == 0


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep.

    Attributes
    ----------
    task, parameter, method : str
    base : dict
        The fixed parameters (Material/Hopper keyword arguments).
    points : tuple of SweepPoint
        In the order of the requested values.
    limits : tuple of dict
        Existence limits found: ``{"last_solved", "first_failed", "message"}``.
    wall_time_s : float
    """

    task: str
    parameter: str
    method: str
    base: dict
    points: tuple
    limits: tuple
    wall_time_s: float

    @property
    def values(self) -> np.ndarray:
        return np.array([p.value for p in self.points])

    def column(self, name: str) -> np.ndarray:
        """One output across the sweep (NaN where a point failed or the output is undefined)."""
        return np.array([_num(p.outputs.get(name)) for p in self.points])

    def rows(self) -> list:
        keys = sorted({k for p in self.points for k in p.outputs})
        return [{self.parameter: p.value, "status": p.status, **{k: p.outputs.get(k) for k in keys},
                 "solve_time_s": p.solve_time_s, "message": p.message} for p in self.points]

    def to_csv(self, path) -> None:
        rows = self.rows()
        with open(path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    def to_json(self, path=None) -> str:
        text = json.dumps({"task": self.task, "parameter": self.parameter, "method": self.method, "base": self.base,
                           "limits": list(self.limits), "wall_time_s": self.wall_time_s,
                           "points": [asdict(p) for p in self.points]}, default=_json_default)
        if path is not None:
            with open(path, "w") as fh:
                fh.write(text)
        return text


def _num(v):
    return math.nan if v is None else float(v)


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ---------------------------------------------------------------------------
# Building the inputs of one point
# ---------------------------------------------------------------------------

_MATERIAL_KEYS = ("delta", "wall_friction", "mu", "insert_wall_friction", "insert_mu")
_HOPPER_KEYS = ("half_angle", "a")


def _inputs(base: dict, parameter: str, value: float):
    """(Material, Hopper) with ``parameter`` set to ``value`` (raises ValueError naming it)."""
    kw = dict(base)
    if parameter in ("mu", "wall_friction"):
        kw.pop("mu", None)
        kw.pop("wall_friction", None)
    kw[parameter] = float(value)
    material = Material(**{k: kw[k] for k in _MATERIAL_KEYS if kw.get(k) is not None})
    hopper = Hopper(**{k: kw[k] for k in _HOPPER_KEYS if kw.get(k) is not None})
    return material, hopper


class _Task:
    """A task's solve by a named method (the tasks cache their built solvers per process) and its outputs."""

    def __init__(self, task: str, method: str):
        self.task, self.method = task, method

    def run(self, material, hopper, guess):
        """(status, message, outputs, warm-start object) for one point."""
        if self.task == "size":
            from hoppercas.tasks.sizing import size_insert

            res = size_insert(material, hopper, method=self.method, initial_guess=guess)
            out = {k: v for k, v in res.as_dict().items()
                   if k not in ("status", "status_name", "success", "message", "method", "characteristics",
                                "solve_time_s", "answered_by", "attempts")}
            # a broken-down corrected criterion still yields the order-0 size: keep it as a solution
            ok = res.r_star_order0 is not None
            return res.status, res.message, out, (res if ok else None)
        from hoppercas.tasks.fields import solve

        fields_task = "velocity" if self.task == "solve" else "order0"
        sol = solve(material, hopper, fields_task, method=self.method, initial_guess=guess)
        if self.task == "stagnant":
            from hoppercas.tasks.stagnant import stagnant_from_fields

            res = stagnant_from_fields(sol)
            out = {"theta_star_deg": res.theta_star_deg, "has_stagnant_zone": res.has_stagnant_zone,
                   "psi_w_deg": res.psi_w_deg}
            return res.status, res.message, out, (sol if sol.success else None)
        out = {}
        if sol.stages:
            th = hopper.half_angle
            out = {"sigma0_insert": sol.sigma0(-th), "sigma0_mid": sol.sigma0(0.0), "psi0_mid_deg":
                   math.degrees(sol.psi0(0.0)), "max_bc_residual": sol.max_bc_residual}
            if sol.has("w"):
                out.update(w_insert=sol.w(-th), z_insert=sol.z(-th), sigma1_insert=sol.sigma1(-th))
            if sol.has("v_r0"):
                out.update(v_r0_mid=sol.v_r0(0.0), v_r1_insert=sol.v_r1(-th), v_theta1_mid=sol.v_theta1(0.0))
        return sol.status, sol.message, out, (sol if sol.success else None)


# ---------------------------------------------------------------------------
# Continuation along one chunk of values
# ---------------------------------------------------------------------------

def _run_chunk(task: str, method: str, parameter: str, base: dict, values, max_halvings: int = 4,
               progress=None):
    """Continuation along ``values``; returns (points, limits). Runs in a worker process too."""
    runner = _Task(task, method)
    points, limits = [], []
    last_value, last_guess = None, None
    for value in values:
        t0 = time.perf_counter()
        try:
            material, hopper = _inputs(base, parameter, value)
        except ValueError as exc:
            points.append(SweepPoint(float(value), 2, f"invalid parameters: {exc}", {}, 0.0))
            last_value, last_guess = None, None
            _tick(progress)
            continue
        status, message, outputs, guess = runner.run(material, hopper, last_guess)
        if guess is None and last_guess is not None:
            # Shorten the step: walk from the last good value towards this one by halves.
            status, message, outputs, guess, limit = _shortened(runner, base, parameter, last_value, last_guess,
                                                                float(value), max_halvings, (status, message,
                                                                                             outputs))
            if limit is not None:
                limits.append(limit)
        points.append(SweepPoint(float(value), int(status), message, outputs, time.perf_counter() - t0))
        last_value, last_guess = (float(value), guess) if guess is not None else (None, None)
        _tick(progress)
    return points, limits


def _shortened(runner, base, parameter, good_value, good_guess, target, max_halvings, failed):
    """Approach ``target`` from ``good_value`` in shorter steps; locate the existence limit if it fails."""
    lo, guess = good_value, good_guess
    hi = target
    for _ in range(max_halvings):
        mid = 0.5 * (lo + hi)
        material, hopper = _inputs(base, parameter, mid)
        status, message, outputs, g = runner.run(material, hopper, guess)
        if g is None:
            hi = mid  # the limit lies before mid
            continue
        lo, guess = mid, g
        material, hopper = _inputs(base, parameter, target)
        status, message, outputs, g = runner.run(material, hopper, guess)
        if g is not None:
            return status, message, outputs, g, None
    status, message, outputs = failed
    limit = {"last_solved": lo, "first_failed": hi,
             "message": f"solutions cease to exist (or the solver fails) between {parameter} = {lo:.6g} "
                        f"and {hi:.6g}: {message}"}
    return status, message, outputs, None, limit


def _tick(progress):
    if progress is not None:
        progress.step()


class _Progress:
    """A one-line text progress bar on stderr."""

    def __init__(self, total, stream=None, width=30):
        self.total, self.done, self.width = total, 0, width
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()

    def step(self, n=1):
        self.done += n
        filled = int(self.width * self.done / max(self.total, 1))
        elapsed = time.perf_counter() - self.t0
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} "
                          f"{elapsed:.1f} s")
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


# ---------------------------------------------------------------------------
# The public function
# ---------------------------------------------------------------------------

def sweep(task: str, parameter: str, values, base: dict, *, method: str = "auto", executor=None,
          workers: int | None = None, progress: bool = False, max_halvings: int = 4) -> SweepResult:
    """Sweep ``parameter`` over ``values`` for ``task`` with continuation.

    Parameters
    ----------
    task : {"solve", "size", "stagnant"}
    parameter : {"mu", "wall_friction", "delta", "half_angle", "a"}
        Angles in degrees.
    values : sequence of float
        In sweep order (continuation follows it).
    base : dict
        The fixed parameters as Material/Hopper keyword arguments, e.g.
        ``{"delta": 40, "wall_friction": 23, "half_angle": 35}``.
    method : {"auto", "fast", "nlp", "shooting"}
        As in :func:`hoppercas.size_insert`; each point is warm-started from its neighbour.
    executor : concurrent.futures.Executor, optional
        Runs contiguous chunks in parallel (one continuation each).
    workers : int, optional
        With no executor: a ``ProcessPoolExecutor`` of this many processes (1 = in process).
    progress : bool
        A progress bar on stderr.
    max_halvings : int
        Step shortenings tried before declaring an existence limit.
    """
    if task not in SWEEP_TASKS:
        raise ValueError(f"task must be one of {SWEEP_TASKS}, got {task!r}")
    if parameter not in SWEEP_PARAMETERS:
        raise ValueError(f"parameter must be one of {SWEEP_PARAMETERS}, got {parameter!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    values = np.asarray(values, dtype=float).ravel()
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(f"values must be a non-empty sequence of finite numbers, got {values!r}")
    if not isinstance(base, dict):
        raise ValueError(f"base must be a dict of Material/Hopper keyword arguments, got {type(base).__name__}")
    unknown = set(base) - set(_MATERIAL_KEYS) - set(_HOPPER_KEYS)
    if unknown:
        raise ValueError(f"base has unknown keys {sorted(unknown)}; allowed: {_MATERIAL_KEYS + _HOPPER_KEYS}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    _inputs(base, parameter, values[0])  # fail fast on a bad base (the message names the parameter)

    t0 = time.perf_counter()
    bar = _Progress(values.size) if progress else None
    if executor is None and (workers is None or workers == 1):
        points, limits = _run_chunk(task, method, parameter, base, values, max_halvings, bar)
    else:
        own = executor is None
        if own:
            from concurrent.futures import ProcessPoolExecutor

            executor = ProcessPoolExecutor(max_workers=workers)
        n_chunks = workers or getattr(executor, "_max_workers", None) or 2
        chunks = [c for c in np.array_split(values, min(n_chunks, values.size)) if c.size]
        try:
            futures = [executor.submit(_run_chunk, task, method, parameter, base, c, max_halvings) for c in chunks]
            points, limits = [], []
            for fut, chunk in zip(futures, chunks):
                pts, lims = fut.result()
                points.extend(pts)
                limits.extend(lims)
                if bar is not None:
                    bar.step(chunk.size)
        finally:
            if own:
                executor.shutdown()
        limits.extend(_chunk_boundary_limits(points, parameter, limits))
    return SweepResult(task=task, parameter=parameter, method=method, base=dict(base), points=tuple(points),
                       limits=tuple(limits), wall_time_s=time.perf_counter() - t0)


def _chunk_boundary_limits(points, parameter, known):
    """Success → failure transitions that no chunk refined (they straddle chunk boundaries)."""
    seen = {(lim["last_solved"], lim["first_failed"]) for lim in known}
    out = []
    for a, b in zip(points, points[1:]):
        if a.success and not b.success and not any(lo >= a.value and hi <= b.value for lo, hi in seen):
            out.append({"last_solved": a.value, "first_failed": b.value,
                        "message": f"solutions cease between {parameter} = {a.value:.6g} and {b.value:.6g} "
                                   f"(at a chunk boundary, not refined): {b.message}"})
    return out
