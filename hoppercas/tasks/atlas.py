"""Design atlases: a task (size, stagnant, solve) on a grid of parameters, as an ``xarray.Dataset``.

The grid is an ordered mapping axis → 1-D values over ``delta``, ``wall_friction`` (or ``mu``),
``insert_wall_friction``, ``half_angle`` and ``a``; parameters not on the grid come from ``base``.
The atlas is cut into *lines* along one axis (the continuation axis, by default the last one):
each line is one continuation — the sweep's chunk runner :func:`hoppercas.tasks.sweep.run_chunk`,
warm-started from the neighbour, steps shortened at failures — and starts cold, so that a line's
answers do not depend on where, in which order or in which chunk it runs. Lines are grouped into
chunks and run in process, on any :class:`concurrent.futures.Executor`, or on a dask cluster
(``scheduler=``: a ``distributed.Client``, an address, or ``"local"`` for a LocalCluster);
with ``resume=DIR`` every finished chunk is stored as it arrives, and a rerun skips it.

Every point carries a ``status`` (attributes of the variable map code → meaning); a point whose
parameters are invalid (e.g. wall friction above δ there) gets :data:`INVALID_INPUT` and is not
solved — only a grid with no valid point at all raises ``ValueError``.

Needs the optional extra ``atlas`` (xarray, dask/distributed, netCDF4): ``pip install hoppercas[atlas]``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping
from itertools import product

import numpy as np

from hoppercas.model.expansion import MAX_ORDER
from hoppercas.status import Status
from hoppercas.tasks.points import INVALID_INPUT, prepare, worker_info
from hoppercas.tasks.sweep import (HOPPER_KEYS, MissingDependency, MATERIAL_KEYS, METHODS, SWEEP_TASKS, atomic_path, check_output_path,
                                   client_threads, close_client, dask_client, positive_int, process_pool, progress_bar,
                                   run_chunk, run_chunks, validate_method, write_csv)

__all__ = ["atlas", "write_atlas", "atlas_rows", "failures", "worker_info", "AXES", "TASKS", "METHODS",
           "INVALID_INPUT", "MAX_POINTS",
           "MissingDependency", "status_meanings", "remove_resume_store", "check_atlas_output"]

TASKS = SWEEP_TASKS
#: Grid axes (angles in degrees); ``wall_friction`` and ``mu`` are two spellings of one axis.
AXES = ("delta", "wall_friction", "mu", "insert_wall_friction", "half_angle", "a")
UNITS = {"delta": "deg", "wall_friction": "deg", "insert_wall_friction": "deg", "half_angle": "deg",
         "mu": "1", "a": "length (the unit of r_star, R, W, r_wall)"}
LONG_NAMES = {"delta": "angle of internal friction", "wall_friction": "hopper wall friction angle Phi_w",
              "mu": "hopper wall friction coefficient tan(Phi_w)", "insert_wall_friction": "insert wall friction angle",
              "half_angle": "hopper half opening angle theta_W", "a": "distance of the origin O from the axis"}
#: Largest number of grid points (memory: about 15 float64 values a point in the parent process).
MAX_POINTS = 10_000_000
OUTPUT_EXTENSIONS = (".nc", ".csv")

#: Outputs by task: (name, kind); kinds "order" (an ``order`` dimension), "float", "flag" (int8 1/0, -1 undefined).
OUTPUTS = {
    "size": (("W_over_R", "order"), ("r_star", "order"), ("R", "order"), ("W", "order"), ("r_wall", "order")),
    "stagnant": (("theta_star_deg", "float"), ("has_stagnant_zone", "flag"), ("psi_w_deg", "float")),
    "solve": tuple((n, "float") for n in ("sigma0_insert", "sigma0_hopper", "psi0_insert_deg", "psi0_hopper_deg",
                                          "sigma0_mid", "psi0_mid_deg", "max_bc_residual", "w_insert", "z_insert",
                                          "sigma1_insert", "v_r0_mid", "v_r1_insert", "v_theta1_mid")),
}
DESCRIPTIONS = {
    "W_over_R": ("insert size W/R by the stress-characteristics criterion, expanded to this order", "1"),
    "r_star": ("distance of the insert's bottom edge from O along the insert wall", "length"),
    "R": ("insert base radius R = a - r* sin(theta_W)", "length"),
    "W": ("horizontal gap W = 2 r* sin(theta_W)", "length"),
    "r_wall": ("where the downstream characteristic from the insert top meets the hopper wall", "length"),
    "theta_star_deg": ("stagnant-zone boundary theta* (theta_W when there is none)", "deg"),
    "has_stagnant_zone": ("1 stagnant zone, 0 none, -1 undefined (see status)", "1"),
    "psi_w_deg": ("wall value of psi0 on the hopper wall", "deg"),
    "sigma0_insert": ("order-0 stress sigma0 on the insert wall", "1"),
    "sigma0_hopper": ("order-0 stress sigma0 on the hopper wall", "1"),
    "psi0_insert_deg": ("psi0 on the insert wall", "deg"),
    "psi0_hopper_deg": ("psi0 on the hopper wall", "deg"),
    "sigma0_mid": ("sigma0 at theta = 0", "1"), "psi0_mid_deg": ("psi0 at theta = 0", "deg"),
    "max_bc_residual": ("largest boundary-condition residual", "1"),
    "w_insert": ("order-1 stress w on the insert wall", "1"), "z_insert": ("order-1 stress z on the insert wall", "1"),
    "sigma1_insert": ("order-1 stress sigma1 on the insert wall", "1"),
    "v_r0_mid": ("order-0 radial velocity at theta = 0", "1"),
    "v_r1_insert": ("order-1 radial velocity on the insert wall", "1"),
    "v_theta1_mid": ("order-1 angular velocity at theta = 0", "1"),
}
#: Names of the methods that answered, as stored (int codes) in ``answered_by``; others are appended.
ANSWERED_BY = ("none", "fast", "nlp", "shooting")


def _require_xarray():
    try:
        import xarray
    except ImportError as exc:
        raise MissingDependency("xarray") from exc
    return xarray


# ---------------------------------------------------------------------------
# Statuses: the library's one Status
# ---------------------------------------------------------------------------

def status_meanings(task: str = "size") -> dict:
    """Status code → meaning, as stored in the ``status`` variable's attributes."""
    return {int(status): status.message for status in Status}


# ---------------------------------------------------------------------------
# The grid
# ---------------------------------------------------------------------------

def _normalise_grid(grid) -> dict:
    if not isinstance(grid, Mapping) or not grid:
        raise ValueError("grid must be a non-empty mapping axis name -> 1-D values")
    axes = {}
    for name, values in grid.items():
        if name not in AXES:
            raise ValueError(f"grid: unknown axis {name!r}; allowed: {', '.join(AXES)}")
        try:
            v = np.asarray(values, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"grid[{name!r}] must be 1-D numbers: {exc}") from exc
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"grid[{name!r}] must be a non-empty 1-D sequence, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"grid[{name!r}] must be finite, got {v!r}")
        d = np.diff(v)
        if v.size > 1 and not (np.all(d > 0) or np.all(d < 0)):
            raise ValueError(f"grid[{name!r}] must be strictly increasing or decreasing (no repeated values)")
        axes[name] = v
    if "wall_friction" in axes and "mu" in axes:
        raise ValueError("grid: give wall_friction or mu, not both (one axis, two spellings)")
    total = math.prod(v.size for v in axes.values())
    if total > MAX_POINTS:
        raise ValueError(f"grid has {total} points, more than the maximum {MAX_POINTS}")
    return axes


def _normalise_base(base, axes) -> dict:
    base = {} if base is None else base
    if not isinstance(base, Mapping):
        raise ValueError(f"base must be a dict of Material/Hopper keyword arguments, got {type(base).__name__}")
    allowed = MATERIAL_KEYS + HOPPER_KEYS
    unknown = set(base) - set(allowed)
    if unknown:
        raise ValueError(f"base has unknown keys {sorted(unknown)}; allowed: {', '.join(allowed)}")
    base = {k: v for k, v in base.items() if v is not None}
    twins = {"wall_friction": "mu", "mu": "wall_friction", "insert_wall_friction": "insert_mu"}
    for name in axes:
        for clash in (name, twins.get(name)):
            if clash in base:
                raise ValueError(f"{clash} is given both on the grid ({name}) and in base")
    for needed, alternatives in (("delta", ("delta",)), ("half_angle", ("half_angle",)),
                                 ("wall_friction", ("wall_friction", "mu"))):
        if not any(a in axes or a in base for a in alternatives):
            raise ValueError(f"{needed} is required: on the grid or in base")
    return {k: float(v) if not isinstance(v, bool) else v for k, v in base.items()}


def _validity(axes, base):
    """(mask of valid grid points, first invalid message or None): Material/Hopper checks per sub-grid."""
    names = list(axes)
    shape = tuple(v.size for v in axes.values())
    mask = np.ones(shape, dtype=bool)
    first = None
    for keys in (MATERIAL_KEYS, HOPPER_KEYS):
        sub = [n for n in names if n in keys]
        sub_shape = [axes[n].size for n in sub]
        ok = np.ones(sub_shape, dtype=bool)
        fixed = {k: base[k] for k in keys if k in base}
        for idx in product(*(range(s) for s in sub_shape)):
            kw = {**fixed, **{n: float(axes[n][i]) for n, i in zip(sub, idx)}}
            try:
                _inputs_check(keys, kw)
            except ValueError as exc:
                ok[idx] = False
                where = f" (at {', '.join(f'{n} = {kw[n]:g}' for n in sub)})" if sub else ""
                first = first or f"{exc}{where}"
        bshape = [axes[n].size if n in sub else 1 for n in names]
        mask &= ok.reshape(bshape) if sub else ok
    return mask, first


def _inputs_check(keys, kw):
    from hoppercas.model.parameters import Hopper, Material

    if keys is MATERIAL_KEYS:
        Material(**kw)
    else:
        Hopper(**kw)


# ---------------------------------------------------------------------------
# Lines, chunks and the resume store
# ---------------------------------------------------------------------------

def _run_lines(task, method, axis, order, max_halvings, lines, on_point=None):
    """Chunk of lines: [(line index, points, limits)]; each line one continuation from a cold start."""
    prepare(task, method)  # built (or taken from this process' cache) before any point is timed
    out = []
    for index, line_base, values in lines:
        points, limits = run_chunk(task, method, axis, line_base, values, max_halvings, on_point=on_point,
                                    order=order, invalid_status=INVALID_INPUT)
        out.append((index, points, limits))
    return out


def _point_to_json(p):
    return [p.value, p.status, p.message, p.outputs, p.solve_time_s]


def _point_from_json(row):
    from hoppercas.tasks.sweep import SweepPoint

    return SweepPoint(float(row[0]), int(row[1]), row[2], dict(row[3]), float(row[4]))


class _ResumeStore:
    """Finished chunks of one atlas in a directory: ``manifest.json`` plus one ``lines-*.json`` per chunk."""

    def __init__(self, directory, manifest: dict):
        self.directory = os.fspath(directory)
        if os.path.exists(self.directory) and not os.path.isdir(self.directory):
            raise ValueError(f"resume must be a directory, got the file {self.directory!r}")
        os.makedirs(self.directory, exist_ok=True)
        path = os.path.join(self.directory, "manifest.json")
        text = json.dumps(manifest, sort_keys=True)
        if os.path.exists(path):
            with open(path) as fh:
                old = json.load(fh)
            if old != json.loads(text):
                differ = sorted(k for k in set(old) | set(manifest) if old.get(k) != json.loads(text).get(k))
                raise ValueError(f"resume directory {self.directory!r} holds a different atlas (differs in: "
                                 f"{', '.join(differ)}); use another directory or delete it")
        else:
            with atomic_path(path) as tmp, open(tmp, "w") as fh:
                fh.write(text)

    def completed(self) -> dict:
        done = {}
        for name in sorted(os.listdir(self.directory)):
            if name.startswith("lines-") and name.endswith(".json"):
                with open(os.path.join(self.directory, name)) as fh:
                    for index, points, limits in json.load(fh):
                        done[int(index)] = ([_point_from_json(r) for r in points], limits)
        return done

    def save(self, chunk) -> None:
        first = chunk[0][0]
        data = [[index, [_point_to_json(p) for p in points], limits] for index, points, limits in chunk]
        with atomic_path(os.path.join(self.directory, f"lines-{first:09d}.json")) as tmp, open(tmp, "w") as fh:
            json.dump(data, fh)



def remove_resume_store(directory) -> None:
    """Delete a resume directory's own files (manifest, stored chunks), and the directory if it is then empty."""
    directory = os.fspath(directory)
    if not os.path.isdir(directory):
        return
    for name in os.listdir(directory):
        if name == "manifest.json" or (name.startswith("lines-") and name.endswith(".json")):
            os.remove(os.path.join(directory, name))
    if not os.listdir(directory):
        os.rmdir(directory)


# ---------------------------------------------------------------------------
# The public function
# ---------------------------------------------------------------------------

def atlas(task: str, grid, *, base=None, order: int = 1, method: str = "auto", executor=None, scheduler=None,
          workers: int = 1, progress=False, resume=None, axis: str | None = None,
          lines_per_chunk: int | None = None, max_halvings: int = 4):
    """Run ``task`` on every point of ``grid``; returns an ``xarray.Dataset``.

    Parameters
    ----------
    task : {"size", "stagnant", "solve"}
    grid : mapping axis → 1-D values
        Axes among :data:`AXES` (angles in degrees), in the order of the dataset's dimensions;
        each strictly monotonic; at most :data:`MAX_POINTS` points in all.
    base : dict, optional
        Parameters not on the grid (Material/Hopper keyword arguments; ``a`` defaults to 1).
    order : int
        Highest order of the expansion stored for ``size`` (``order`` dimension 0..order); 1 today.
    method : {"auto", "fast", "nlp", "shooting", "fast-only"}
        auto: size by the compiled fast path (with its fallbacks), stagnant by shooting, solve by the NLP.
    executor : concurrent.futures.Executor, optional
        Runs the chunks; ``workers`` then states its parallelism (used only to group lines into chunks).
    scheduler : distributed.Client or str, optional
        A dask client, a scheduler address ``"tcp://host:8786"``, or ``"local"`` (a LocalCluster of
        ``workers`` processes, one thread each, closed at the end).
    workers : int
        With neither executor nor scheduler: 1 runs in process, N > 1 a pool of N spawned processes.
    progress : bool or "always"
        tqdm bar on stderr (True: only on a terminal), updated per point in process, per chunk in parallel.
    resume : path, optional
        Directory storing each finished chunk; a rerun with the same arguments skips those chunks.
    axis : str, optional
        The continuation axis (default: the last grid axis).
    lines_per_chunk : int, optional
        Lines per task (default: 1 in process; else about 256 points a chunk on an executor, 1024 on
        dask, but at least 4 chunks a worker).
    max_halvings : int
        Step shortenings before a continuation declares an existence limit.

    Raises
    ------
    ValueError
        Invalid arguments, or a grid with no valid point (invalid points of an otherwise valid grid
        get status :data:`INVALID_INPUT` instead).
    MissingDependency
        xarray (or dask for ``scheduler``) is not installed.
    """
    t_start = time.perf_counter()
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    validate_method(task, method)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
        raise ValueError(f"order must be a non-negative integer, got {order!r}")
    if task == "size" and not 1 <= order <= MAX_ORDER:
        raise ValueError(f"order must be an integer in [1, {MAX_ORDER}] (size_insert's orders), got {order}")
    order = int(order) if task == "size" else 0
    axes = _normalise_grid(grid)
    base = _normalise_base(base, axes)
    axis = list(axes)[-1] if axis is None else axis
    if axis not in axes:
        raise ValueError(f"axis must be one of the grid's axes {list(axes)}, got {axis!r}")
    positive_int("workers", workers, allow_none=False)
    positive_int("lines_per_chunk", lines_per_chunk)
    if isinstance(max_halvings, bool) or not isinstance(max_halvings, (int, np.integer)) or max_halvings < 0:
        raise ValueError(f"max_halvings must be a non-negative integer, got {max_halvings!r}")
    if executor is not None and scheduler is not None:
        raise ValueError("give executor or scheduler, not both")
    xr = _require_xarray()
    mask, first_invalid = _validity(axes, base)
    if not mask.any():
        raise ValueError(f"no point of the grid is valid: {first_invalid}")

    names = list(axes)
    others = [n for n in names if n != axis]
    other_shape = tuple(axes[n].size for n in others)
    n_lines = math.prod(other_shape)
    values = axes[axis]

    def line(index):
        idx = np.unravel_index(index, other_shape) if others else ()
        return index, {**base, **{n: float(axes[n][i]) for n, i in zip(others, idx)}}, values

    manifest = {"task": task, "method": method, "order": order, "axis": axis, "base": base,
                "grid": {n: axes[n].tolist() for n in names}, "max_halvings": max_halvings}
    store = _ResumeStore(resume, manifest) if resume is not None else None
    results = store.completed() if store is not None else {}
    todo = [i for i in range(n_lines) if i not in results]

    parallel = executor is not None or scheduler is not None or workers > 1
    client, own_client, own_executor = None, False, False
    bar = progress_bar(n_lines * values.size, progress, f"atlas {task}")
    if bar is not None and results:
        bar.update(len(results) * values.size)
    try:
        if parallel and todo:
            if scheduler is not None:
                client, own_client = dask_client(scheduler, workers)
            elif executor is None:
                executor, own_executor = process_pool(workers, task, method), True
        parallelism = client_threads(client) if client is not None else workers
        # A dask task costs the scheduler (in this process) more than an executor's submit: its chunks
        # are larger (measured: docs/atlas.md, docs/performance.md).
        points_per_chunk = 1024 if client is not None else 256
        per = lines_per_chunk or (1 if not parallel else
                                  max(1, min(math.ceil(points_per_chunk / values.size),
                                             math.ceil(len(todo) / (4 * parallelism)))))
        chunks = [[line(i) for i in todo[k:k + per]] for k in range(0, len(todo), per)]
        calls = [(task, method, axis, order, max_halvings, ch) for ch in chunks]
        local = {"on_point": bar.update} if (bar is not None and not parallel) else None
        for _, chunk in run_chunks(_run_lines, calls, executor=executor, client=client, local_kwargs=local):
            if store is not None:
                store.save(chunk)
            for index, points, limits in chunk:
                results[index] = (points, limits)
            if bar is not None and parallel:
                bar.update(len(chunk) * values.size)
    finally:
        if bar is not None:
            bar.close()
        if own_executor:
            executor.shutdown(cancel_futures=True)
        if own_client:
            close_client(client)
    ds = _dataset(xr, task, method, order, axes, base, axis, results, other_shape)
    ds.attrs["wall_time_s"] = time.perf_counter() - t_start
    ds.attrs["lines_resumed"] = n_lines - len(todo)
    return ds


# ---------------------------------------------------------------------------
# Assembling the dataset
# ---------------------------------------------------------------------------

def _dataset(xr, task, method, order, axes, base, axis, results, other_shape):
    names = list(axes)
    c = names.index(axis)
    n_lines, n_c = math.prod(other_shape), axes[axis].size
    spec = OUTPUTS[task]
    n_order = order + 1
    status = np.zeros((n_lines, n_c), dtype=np.int16)
    solve_time = np.full((n_lines, n_c), np.nan)
    answered = np.zeros((n_lines, n_c), dtype=np.int16)
    codes = {name: i for i, name in enumerate(ANSWERED_BY)}
    data = {}
    for name, kind in spec:
        data[name] = (np.full((n_lines, n_c, n_order), np.nan) if kind == "order" else
                      np.full((n_lines, n_c), -1, dtype=np.int8) if kind == "flag" else np.full((n_lines, n_c), np.nan))
    fail_line, fail_j, fail_msg = [], [], []
    lim_line, lim_j, lim_lo, lim_hi = [], [], [], []
    grid_values = axes[axis]
    increasing = n_c < 2 or grid_values[1] > grid_values[0]
    for li in range(n_lines):
        points, limits = results[li]
        for j, p in enumerate(points):
            status[li, j] = p.status
            solve_time[li, j] = p.solve_time_s
            out = p.outputs
            who = out.get("answered_by") or "none"
            if who not in codes:
                codes[who] = len(codes)
            answered[li, j] = codes[who]
            for name, kind in spec:
                if kind == "order":
                    for k in range(n_order):
                        v = out.get(f"{name}_order{k}")
                        data[name][li, j, k] = np.nan if v is None else v
                elif kind == "flag":
                    v = out.get(name)
                    data[name][li, j] = -1 if v is None else int(bool(v))
                else:
                    v = out.get(name)
                    data[name][li, j] = np.nan if v is None else v
            if p.status != 0:
                fail_line.append(li)
                fail_j.append(j)
                fail_msg.append(p.message)
        for lim in limits:
            # the grid point whose step was shortened: the first one at or beyond first_failed
            target = lim["first_failed"]
            j = (int(np.searchsorted(grid_values, target - 1e-12 * max(1.0, abs(target))))) if increasing else \
                int(n_c - np.searchsorted(grid_values[::-1], target + 1e-12 * max(1.0, abs(target)), side="right"))
            lim_line.append(li)
            lim_j.append(min(j, n_c - 1))
            lim_lo.append(lim["last_solved"])
            lim_hi.append(lim["first_failed"])

    shape = tuple(axes[n].size for n in names)

    def grid_array(a):
        """(lines, n_c, ...) → grid shape (+ trailing dims), axes in grid order."""
        a = a.reshape(other_shape + (n_c,) + a.shape[2:])
        return np.moveaxis(a, len(other_shape), c)

    def flat_index(lines, js):
        if not lines:
            return np.zeros(0, dtype=np.int32)
        other_idx = np.unravel_index(np.asarray(lines), other_shape) if other_shape else ()
        full = list(other_idx)
        full.insert(c, np.asarray(js))
        return np.ravel_multi_index(tuple(full), shape).astype(np.int32)

    dims = tuple(names)
    coords = {n: (n, axes[n], {"units": UNITS[n], "long_name": LONG_NAMES[n]}) for n in names}
    if task == "size":
        coords["order"] = ("order", np.arange(n_order, dtype=np.int32),
                           {"long_name": "order of the expansion in r/a (0: without correction)"})
    meanings = status_meanings(task)
    flag_codes = sorted(meanings)
    variables = {
        "status": (dims, grid_array(status), {
            "long_name": "outcome at this point (0 success)", "flag_values": np.array(flag_codes, dtype=np.int16),
            "flag_meanings": " ".join(Status(k).name.lower() for k in flag_codes),
            "meanings": json.dumps({str(k): v for k, v in meanings.items()})}),
        "answered_by": (dims, grid_array(answered), {
            "long_name": "method that answered", "flag_values": np.arange(len(codes), dtype=np.int16),
            "flag_meanings": " ".join(n.replace("-", "_") for n in codes), "names": json.dumps(list(codes))}),
        "solve_time_s": (dims, grid_array(solve_time), {"long_name": "wall time of this point (steps included)",
                                                        "units": "s"}),
    }
    for name, kind in spec:
        text, units = DESCRIPTIONS[name]
        d = dims + ("order",) if kind == "order" else dims
        attrs = {"long_name": text, "units": units}
        if kind == "flag":
            attrs.update(flag_values=np.array([-1, 0, 1], dtype=np.int8), flag_meanings="undefined no yes")
        variables[name] = (d, grid_array(data[name]), attrs)
    variables["failure_index"] = (("failure",), flat_index(fail_line, fail_j),
                                  {"long_name": "flat (C-order) grid index of a point with status != 0"})
    variables["failure_message"] = (("failure",), np.array(fail_msg, dtype=object),
                                    {"long_name": "why the point failed"})
    variables["limit_index"] = (("limit",), flat_index(lim_line, lim_j),
                                {"long_name": "flat grid index of the point where a continuation stopped"})
    variables["limit_last_solved"] = (("limit",), np.array(lim_lo, dtype=float),
                                      {"long_name": f"last {axis} with a solution (refined by step halving)"})
    variables["limit_first_failed"] = (("limit",), np.array(lim_hi, dtype=float),
                                       {"long_name": f"first {axis} without one"})
    from importlib.metadata import PackageNotFoundError, version

    try:
        __version__ = version("hoppercas")
    except PackageNotFoundError:  # run from a source tree without installing
        __version__ = "unknown"

    attrs = {"title": f"hoppercas design atlas: task {task}", "task": task, "method": method,
             "continuation_axis": axis, "base": json.dumps(base), "hoppercas_version": __version__,
             "status_meanings": json.dumps({str(k): v for k, v in meanings.items()})}
    if task == "size":
        attrs["order"] = order
    return xr.Dataset(variables, coords=coords, attrs=attrs)


# ---------------------------------------------------------------------------
# Reading it back: failures, rows, files
# ---------------------------------------------------------------------------

def _grid_axes(ds):
    return [d for d in ds["status"].dims]


def failures(ds) -> list:
    """The points with status != 0: dicts of their coordinates, ``status`` and ``message``."""
    names = _grid_axes(ds)
    shape = ds["status"].shape
    out = []
    for flat, msg in zip(np.asarray(ds["failure_index"].values), ds["failure_message"].values):
        idx = np.unravel_index(int(flat), shape)
        row = {n: float(ds[n].values[i]) for n, i in zip(names, idx)}
        row.update(status=int(ds["status"].values[idx]), message=str(msg))
        out.append(row)
    return out


def atlas_rows(ds):
    """(columns, rows) of the long format: one row per grid point (C-order), NaN and undefined as None.

    Columns: the grid axes, ``status``, ``answered_by`` (name), ``solve_time_s``, the outputs
    (``{name}_order{k}`` for variables with an order dimension), ``message`` (failures only).
    """
    names = _grid_axes(ds)
    task = ds.attrs["task"]
    shape = ds["status"].shape
    who = json.loads(ds["answered_by"].attrs["names"])
    columns = list(names) + ["status", "answered_by", "solve_time_s"]
    arrays = []
    for name, kind in OUTPUTS[task]:
        if kind == "order":
            for k in ds["order"].values:
                columns.append(f"{name}_order{int(k)}")
                arrays.append(("float", ds[name].sel(order=k).values.reshape(-1)))
        else:
            columns.append(name)
            arrays.append((kind, ds[name].values.reshape(-1)))
    columns.append("message")
    messages = {int(i): str(m) for i, m in zip(ds["failure_index"].values, ds["failure_message"].values)}
    status = ds["status"].values.reshape(-1)
    answered = ds["answered_by"].values.reshape(-1)
    solve_time = ds["solve_time_s"].values.reshape(-1)
    coords = [ds[n].values for n in names]

    def rows():
        for flat in range(status.size):
            idx = np.unravel_index(flat, shape)
            row = [float(coords[d][i]) for d, i in enumerate(idx)]
            row += [int(status[flat]), who[int(answered[flat])], _cell(solve_time[flat])]
            for kind, a in arrays:
                v = a[flat]
                row.append((None if v < 0 else int(v)) if kind == "flag" else _cell(v))
            row.append(messages.get(flat, ""))
            yield dict(zip(columns, row))

    return columns, rows()


def _cell(v):
    v = float(v)
    return None if math.isnan(v) else v


def _netcdf_engine():
    import importlib.util

    for module, engine in (("netCDF4", "netcdf4"), ("scipy", "scipy")):
        if importlib.util.find_spec(module) is not None:
            return engine
    raise MissingDependency("netCDF4 (or scipy)")


def check_atlas_output(path) -> str:
    """``path`` if an atlas can be written there (extension .nc or .csv, writable directory, engine present)."""
    path = check_output_path(path, OUTPUT_EXTENSIONS)
    if path.lower().endswith(".nc"):
        _netcdf_engine()
    return path


def write_atlas(ds, path) -> str:
    """Write ``ds`` to ``path``: netCDF (``.nc``, via xarray) or CSV (``.csv``, long format); atomic.

    Returns the path.
    """
    path = check_atlas_output(path)
    if path.lower().endswith(".nc"):
        engine = _netcdf_engine()
        with atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine=engine)
    else:
        columns, rows = atlas_rows(ds)
        write_csv(path, columns, rows)
    return path
