"""Parameter sweeps with continuation, for any task (fields, sizing, stagnant zone).

One built solver per process serves the whole sweep (material and geometry are parameters);
each point is warm-started from its neighbour.  When a point fails, the step towards it is
shortened (bisected) from the last good point; if even short steps fail, the sweep records an
*existence limit* — the last value with a solution and the first without — and carries on
(later points are tried from a cold start).

This module also holds the machinery that :mod:`hoppercas.tasks.atlas` shares:

* :func:`run_chunk` — continuation along one line of values (the one chunk runner);
* :func:`run_chunks` — chunks run in process, on any :class:`concurrent.futures.Executor`, or on a
  ``dask.distributed.Client`` (results in completion order);
* :func:`progress_bar` (tqdm on stderr) and the atomic writers :func:`write_csv` /
  :func:`write_text` with :func:`check_output_path`.

The solver calls themselves are in one adapter, :func:`hoppercas.tasks.points.solve_point`.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from hoppercas.files import atomic_path, check_output_path
from hoppercas.ladder import FAST_METHODS, METHODS as LADDER_METHODS
from hoppercas.model.parameters import SUPPORTED_RANGES, Hopper, Material, check_supported  # re-exported
from hoppercas.status import Status
from hoppercas.tasks import points as adapter  # (the name "points" is the sweeps' results)

__all__ = ["sweep", "SweepResult", "SweepPoint", "SWEEP_PARAMETERS", "SWEEP_TASKS", "METHODS", "run_chunks",
           "progress_bar", "write_csv", "write_text", "check_output_path", "MissingDependency", "warm_worker",
           "SUPPORTED_RANGES", "check_supported", "point_inputs"]

SWEEP_PARAMETERS = ("mu", "wall_friction", "delta", "half_angle", "a")
SWEEP_TASKS = ("solve", "size", "stagnant")
#: The ladder's method names (hoppercas.ladder); "fast" and "fast-only" are for sizing only.
METHODS = LADDER_METHODS
#: The status of a point whose parameters are invalid (it is not solved).
INVALID_INPUT_STATUS = adapter.INVALID_INPUT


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
        """One numeric output across the sweep (NaN where a point failed or the output is undefined)."""
        return np.array([_num(p.outputs.get(name)) for p in self.points])

    def rows(self) -> list:
        keys = sorted({k for p in self.points for k in p.outputs})
        return [{self.parameter: p.value, "status": p.status, **{k: p.outputs.get(k) for k in keys},
                 "solve_time_s": p.solve_time_s, "message": p.message} for p in self.points]

    def to_csv(self, path) -> None:
        """One row per point: the parameter, ``status``, the outputs (sorted), ``solve_time_s``, ``message``."""
        rows = self.rows()
        write_csv(path, list(rows[0]), rows)

    def to_json(self, path=None) -> str:
        text = json.dumps({"task": self.task, "parameter": self.parameter, "method": self.method, "base": self.base,
                           "limits": list(self.limits), "wall_time_s": self.wall_time_s,
                           "points": [{**asdict(p), "status_name": Status(p.status).name,
                                       "answered_by": p.outputs.get("answered_by", "")} for p in self.points]},
                          default=_json_default)
        if path is not None:
            write_text(path, text)
        return text


def _num(v):
    return math.nan if v is None else float(v)


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ---------------------------------------------------------------------------
# Output files: checked before any work, written atomically
# ---------------------------------------------------------------------------

def write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        fh.write(text)


def write_csv(path, fieldnames, rows) -> None:
    """Write dict ``rows`` with columns ``fieldnames`` to ``path`` atomically (stdlib csv; None → empty cell)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fieldnames))
        writer.writeheader()
        writer.writerows(rows)


# ---------------------------------------------------------------------------
# Progress: tqdm on stderr
# ---------------------------------------------------------------------------

def progress_bar(total: int, progress, desc: str):
    """A tqdm bar on stderr counting points, or None.

    ``progress``: False (none), True (only when stderr is a terminal, so logs are not garbled by
    carriage returns) or ``"always"`` (also when stderr is redirected).
    """
    if progress not in (False, True, "always"):
        raise ValueError(f"progress must be False, True or 'always', got {progress!r}")
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="pt", file=sys.stderr, disable=None if progress is True else False,
                mininterval=0.5, dynamic_ncols=True)


class MissingDependency(ImportError):
    """An optional dependency of atlases (and of sweeps on dask) is not installed."""

    def __init__(self, what: str):
        super().__init__(f"{what} is needed for design atlases: pip install hoppercas[atlas]")


# ---------------------------------------------------------------------------
# Building the inputs of one point
# ---------------------------------------------------------------------------

MATERIAL_KEYS = ("delta", "wall_friction", "mu", "insert_wall_friction", "insert_mu")
HOPPER_KEYS = ("half_angle", "a")


def point_inputs(base: dict, parameter: str, value: float):
    """(Material, Hopper) with ``parameter`` set to ``value`` (raises ValueError naming it)."""
    kw = dict(base)
    if parameter in ("mu", "wall_friction"):
        kw.pop("mu", None)
        kw.pop("wall_friction", None)
    kw[parameter] = float(value)
    material = Material(**{k: kw[k] for k in MATERIAL_KEYS if kw.get(k) is not None})
    hopper = Hopper(**{k: kw[k] for k in HOPPER_KEYS if kw.get(k) is not None})
    check_supported(hopper)
    return material, hopper


# ---------------------------------------------------------------------------
# The chunk runner: continuation along one line of values
# ---------------------------------------------------------------------------

def run_chunk(task: str, method: str, parameter: str, base: dict, values, max_halvings: int = 4,
               on_point=None, order: int = 1, invalid_status: int = INVALID_INPUT_STATUS):
    """Continuation along ``values`` of ``parameter`` (the rest fixed by ``base``); returns (points, limits).

    The one chunk runner of sweeps and atlases; runs in worker processes too, so its arguments
    are plain parameters (each process builds its own solver). ``on_point`` is called after each
    point (progress); ``invalid_status`` is the status of a point with invalid parameters.
    """
    def run(material, hopper, guess):
        return adapter.solve_point(task, material, hopper, guess, method, order=order)

    points, limits = [], []
    last_value, last_guess = None, None
    for value in values:
        t0 = time.perf_counter()
        try:
            material, hopper = point_inputs(base, parameter, value)
        except ValueError as exc:
            points.append(SweepPoint(float(value), invalid_status, f"invalid parameters: {exc}", {}, 0.0))
            last_value, last_guess = None, None
            if on_point is not None:
                on_point()
            continue
        status, message, outputs, guess = run(material, hopper, last_guess)
        if guess is None and last_guess is not None:
            # Shorten the step: walk from the last good value towards this one by halves.
            status, message, outputs, guess, limit = _shortened(run, base, parameter, last_value, last_guess,
                                                                float(value), max_halvings, (status, message,
                                                                                             outputs))
            if limit is not None:
                limits.append(limit)
        points.append(SweepPoint(float(value), int(status), message, outputs, time.perf_counter() - t0))
        last_value, last_guess = (float(value), guess) if guess is not None else (None, None)
        if on_point is not None:
            on_point()
    return points, limits


def _shortened(run, base, parameter, good_value, good_guess, target, max_halvings, failed):
    """Approach ``target`` from ``good_value`` in shorter steps; locate the existence limit if it fails."""
    lo, guess = good_value, good_guess
    hi = target
    # A physical verdict at the target (breakdown, no solution) is a property of the equations there,
    # not of the start: the halvings then only locate the limit, without trying the target again.
    physical = Status(failed[0]).physical
    for _ in range(max_halvings):
        mid = 0.5 * (lo + hi)
        try:
            material, hopper = point_inputs(base, parameter, mid)
        except ValueError:
            hi = mid  # not reached between two valid values (ranges are intervals); kept for safety
            continue
        status, message, outputs, g = run(material, hopper, guess)
        if g is None:
            hi = mid  # the limit lies before mid
            continue
        lo, guess = mid, g
        if physical:
            continue
        material, hopper = point_inputs(base, parameter, target)
        status, message, outputs, g = run(material, hopper, guess)
        if g is not None:
            return status, message, outputs, g, None
    status, message, outputs = failed
    limit = {"last_solved": lo, "first_failed": hi,
             "message": f"solutions cease to exist (or the solver fails) between {parameter} = {lo:.6g} "
                        f"and {hi:.6g}: {message}"}
    return status, message, outputs, None, limit


# ---------------------------------------------------------------------------
# Running chunks: in process, on an Executor, or on a dask Client
# ---------------------------------------------------------------------------

def warm_worker(task: str, method: str) -> None:
    """Process-pool initializer: build this process' solver before the first chunk arrives."""
    adapter.prepare(task, method)


def process_pool(workers: int, task: str, method: str):
    """A ``ProcessPoolExecutor`` of ``workers`` fresh (spawned) processes, each building its solver at start.

    Spawned, not forked: the parent may hold threads (tqdm's monitor, a dask client) and CasADi
    state that a fork would copy half-way.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=warm_worker, initargs=(task, method))


def dask_client(scheduler, workers: int | None):
    """(client, owned) for ``scheduler``: a ``distributed.Client``, an address, or ``"local"``.

    ``"local"`` starts a ``distributed.LocalCluster`` of ``workers`` processes, one thread each
    (closed with the client). An address connects to a running scheduler.
    """
    try:
        import distributed
    except ImportError as exc:
        raise MissingDependency("dask.distributed") from exc
    if isinstance(scheduler, distributed.Client):
        return scheduler, False
    if not isinstance(scheduler, str) or not scheduler:
        raise ValueError(f"scheduler must be a dask Client, an address such as 'tcp://host:8786', or 'local', "
                         f"got {scheduler!r}")
    if scheduler == "local":
        import warnings

        with warnings.catch_warnings():
            # its HTTP server moves to a free port when 8787 is taken: nothing the user must act on
            warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
            cluster = distributed.LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=True,
                                               dashboard_address=None, host="127.0.0.1")
        client = distributed.Client(cluster)
        # close the cluster with the client
        client._hoppercas_cluster = cluster  # noqa: SLF001 - our own attribute on our own client
        return client, True
    try:
        return distributed.Client(scheduler, timeout="10s"), True
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"scheduler: cannot connect to {scheduler!r}: {exc}") from exc


def close_client(client) -> None:
    cluster = getattr(client, "_hoppercas_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def client_threads(client) -> int:
    """Total worker threads of a dask client (its parallelism), at least 1."""
    return max(1, sum(client.nthreads().values()))


def run_chunks(fn, chunks, *, executor=None, client=None, local_kwargs=None):
    """``fn(*args)`` for each ``args`` in ``chunks``; yields ``(index, result)`` in completion order.

    In process when neither ``executor`` nor ``client`` is given (then with ``local_kwargs``, e.g.
    a per-point progress callback that cannot travel to another process). On a dask ``client`` a chunk
    lost with its worker is rerun elsewhere by the scheduler (``distributed.scheduler.allowed-failures``);
    a ``ProcessPoolExecutor`` whose process dies raises ``BrokenProcessPool`` instead. On an
    exception (or KeyboardInterrupt) the chunks not yet started are cancelled.
    """
    chunks = list(chunks)
    if executor is None and client is None:
        for i, args in enumerate(chunks):
            yield i, fn(*args, **(local_kwargs or {}))
        return
    if client is not None:
        import distributed

        futures = {client.submit(fn, *args, pure=False): i for i, args in enumerate(chunks)}
        done_iter = distributed.as_completed(futures)
    else:
        from concurrent.futures import as_completed

        futures = {executor.submit(fn, *args): i for i, args in enumerate(chunks)}
        done_iter = as_completed(futures)
    try:
        for fut in done_iter:
            yield futures[fut], fut.result()
    finally:
        for fut in futures:
            if not fut.done():
                fut.cancel()


# ---------------------------------------------------------------------------
# The public function
# ---------------------------------------------------------------------------

def validate_method(task: str, method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method in FAST_METHODS and task != "size":
        raise ValueError(f"method {method!r} exists for task 'size' only (task {task!r}: use 'auto', 'nlp' or 'shooting')")


def positive_int(name, value, allow_none=True):
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def sweep(task: str, parameter: str, values, base: dict, *, method: str = "auto", executor=None,
          scheduler=None, workers: int | None = None, chunk_size: int | None = None, progress=False,
          max_halvings: int = 4) -> SweepResult:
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
    method : {"auto", "fast", "nlp", "shooting", "fast-only"}
        The ladder of every point (:mod:`hoppercas.ladder`), as for one solve and as ``hoppercas sweep``:
        ``auto`` (default) the task's ladder (for sizing the fast path first), each point warm-started from
        its neighbour; ``nlp`` the IPOPT rungs, then the reference; ``shooting`` the reference alone.
    executor : concurrent.futures.Executor, optional
        Runs contiguous chunks in parallel (one continuation each); give ``workers`` (its
        parallelism) or ``chunk_size`` with it.
    scheduler : distributed.Client, str, optional
        A dask client, a scheduler address, or ``"local"`` (a LocalCluster of ``workers`` processes).
    workers : int, optional
        The number of chunks run in parallel; with no executor or scheduler, a process pool of
        this many processes (1 = in process).
    chunk_size : int, optional
        Values per chunk (instead of ``workers`` chunks).
    progress : bool or "always"
        A tqdm progress bar on stderr (True: only on a terminal).
    max_halvings : int
        Step shortenings tried before declaring an existence limit.
    """
    if task not in SWEEP_TASKS:
        raise ValueError(f"task must be one of {SWEEP_TASKS}, got {task!r}")
    if parameter not in SWEEP_PARAMETERS:
        raise ValueError(f"parameter must be one of {SWEEP_PARAMETERS}, got {parameter!r}")
    validate_method(task, method)
    values = np.asarray(values, dtype=float).ravel()
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(f"values must be a non-empty sequence of finite numbers, got {values!r}")
    if not isinstance(base, dict):
        raise ValueError(f"base must be a dict of Material/Hopper keyword arguments, got {type(base).__name__}")
    unknown = set(base) - set(MATERIAL_KEYS) - set(HOPPER_KEYS)
    if unknown:
        raise ValueError(f"base has unknown keys {sorted(unknown)}; allowed: {MATERIAL_KEYS + HOPPER_KEYS}")
    positive_int("workers", workers)
    positive_int("chunk_size", chunk_size)
    if executor is not None and scheduler is not None:
        raise ValueError("give executor or scheduler, not both")
    if executor is not None and workers is None and chunk_size is None:
        # An Executor does not say how parallel it is (no public attribute): the caller does.
        raise ValueError("with an executor, give workers= (its parallelism) or chunk_size=")
    point_inputs(base, parameter, values[0])  # fail fast on a bad base (the message names the parameter)

    t0 = time.perf_counter()
    parallel = executor is not None or scheduler is not None or (workers or 1) > 1 or chunk_size is not None
    bar = progress_bar(values.size, progress, f"sweep {task}")
    try:
        if not parallel:
            points, limits = run_chunk(task, method, parameter, base, values, max_halvings,
                                        bar.update if bar is not None else None)
        else:
            points, limits = _run_parallel(task, method, parameter, base, values, max_halvings, executor,
                                           scheduler, workers, chunk_size, bar)
    finally:
        if bar is not None:
            bar.close()
    return SweepResult(task=task, parameter=parameter, method=method, base=dict(base), points=tuple(points),
                       limits=tuple(limits), wall_time_s=time.perf_counter() - t0)


def _run_parallel(task, method, parameter, base, values, max_halvings, executor, scheduler, workers, chunk_size,
                  bar):
    client, own_client, own_executor = None, False, False
    if scheduler is not None:
        client, own_client = dask_client(scheduler, workers)
    elif executor is None:
        executor, own_executor = process_pool(workers or 1, task, method), True
    try:
        if chunk_size is not None:
            n_chunks = math.ceil(values.size / chunk_size)
        else:
            n_chunks = workers if workers is not None else client_threads(client)
        chunks = [c for c in np.array_split(values, min(n_chunks, values.size)) if c.size]
        results = [None] * len(chunks)
        for i, res in run_chunks(run_chunk, [(task, method, parameter, base, c, max_halvings) for c in chunks],
                                 executor=executor, client=client):
            results[i] = res
            if bar is not None:
                bar.update(chunks[i].size)
    finally:
        if own_executor:
            executor.shutdown(cancel_futures=True)
        if own_client:
            close_client(client)
    points, limits = [], []
    for pts, lims in results:
        points.extend(pts)
        limits.extend(lims)
    limits.extend(_chunk_boundary_limits(points, parameter, limits))
    return points, limits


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
