"""Batch sizing of arbitrary designs: one row per design, each with its status and reason.

Unlike a sweep or an atlas, the designs of a batch are unrelated (a table of materials and hoppers),
so every design starts cold; one built solver per process serves them all.  A design whose
parameters are invalid gets :data:`~hoppercas.status.Status.INVALID_INPUT` and its message, and the
batch goes on; with ``out=`` every finished row is written (and flushed) as soon as the rows before
it are done, so an interrupted batch keeps what it finished.

The executors and the progress bar are the atlas's and the sweep's (:mod:`hoppercas.tasks.sweep`):
in process, on any :class:`concurrent.futures.Executor`, on a pool of ``workers`` processes, or on a
dask cluster (``scheduler=``).
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass, field

from hoppercas.files import check_output_path
from hoppercas.model.expansion import MAX_ORDER
from hoppercas.status import Status
from hoppercas.tasks.points import by_order, prepare
from hoppercas.tasks.sweep import (HOPPER_KEYS, MATERIAL_KEYS, check_supported, client_threads, close_client,
                                   dask_client, positive_int, process_pool, progress_bar, run_chunks, validate_method)

__all__ = ["size_many", "read_designs", "BatchRow", "BatchResult", "INPUT_COLUMNS", "MAX_DESIGNS"]

#: The columns a design table may have (angles in degrees); ``name`` is carried through unchanged.
INPUT_COLUMNS = ("name",) + MATERIAL_KEYS + HOPPER_KEYS
#: The largest batch (memory: one row of results each in the parent process).
MAX_DESIGNS = 10_000_000
#: Designs per task on an executor: enough that the per-task submit cost is small beside the designs'
#: own (a fast-path sizing each; measured: docs/performance.md).
DESIGNS_PER_CHUNK = 64


@dataclass(frozen=True)
class BatchRow:
    """One design of a batch and its outcome.

    Attributes
    ----------
    index : int
        Position in the input (0-based).
    design : dict
        The design as given (``name`` and the Material/Hopper keyword arguments).
    status : Status
    message : str
        The reason (for ``OK``: what accepted the answer).
    outputs : dict
        ``{key}_order{k}`` for r_star, W_over_R, R, W, r_wall and k = 0..order (None where undefined);
        with order >= 2 also ``expansion_error_W_over_R`` and ``expansion_verdict``.
    answered_by : str
    solve_time_s : float
    """

    index: int
    design: dict
    status: Status
    message: str
    outputs: dict = field(default_factory=dict)
    answered_by: str = ""
    solve_time_s: float = math.nan

    @property
    def success(self) -> bool:
        return self.status is Status.OK

    def as_dict(self) -> dict:
        """The row as written: index, the design's columns, status, status_name, answered_by, outputs,
        solve_time_s, message."""
        return {"index": self.index, **{k: self.design.get(k) for k in INPUT_COLUMNS},
                "status": int(self.status), "status_name": self.status.name, "answered_by": self.answered_by,
                **self.outputs, "solve_time_s": self.solve_time_s, "message": self.message}


@dataclass(frozen=True)
class BatchResult:
    """A finished batch: ``rows`` in input order, and what it took."""

    rows: tuple
    method: str
    order: int
    wall_time_s: float

    def counts(self) -> dict:
        """Status → number of rows."""
        out = {}
        for row in self.rows:
            out[row.status] = out.get(row.status, 0) + 1
        return out


def _output_keys(order: int) -> list:
    keys = [f"{key}_order{k}" for k in range(order + 1) for key in ("r_star", "W_over_R", "R", "W", "r_wall")]
    return keys + (["expansion_error_W_over_R", "expansion_verdict"] if order >= 2 else [])


def columns(order: int) -> list:
    """The output table's columns for ``order``."""
    return (["index", *INPUT_COLUMNS, "status", "status_name", "answered_by", *_output_keys(order),
             "solve_time_s", "message"])


# ---------------------------------------------------------------------------
# Reading a design table
# ---------------------------------------------------------------------------

def read_designs(path) -> list:
    """The designs of a CSV file with a header row of :data:`INPUT_COLUMNS` (any subset, any order).

    Cells are kept as text where they are not numbers (the row then fails on its own with
    INVALID_INPUT); empty cells are left out.  ValueError for a missing file, a missing header or an
    unknown column.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"--from: no such file {path!r}")
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        if not header:
            raise ValueError(f"--from {path!r}: no header row (expected columns among {', '.join(INPUT_COLUMNS)})")
        unknown = [h for h in header if h not in INPUT_COLUMNS]
        if unknown:
            raise ValueError(f"--from {path!r}: unknown column(s) {', '.join(map(repr, unknown))}; allowed: "
                             f"{', '.join(INPUT_COLUMNS)}")
        designs = []
        for raw in reader:
            design = {}
            for key, value in raw.items():
                if key is None:  # more cells than header names
                    design["_extra"] = value
                    continue
                value = (value or "").strip()
                if value:
                    design[key.strip()] = value if key.strip() == "name" else _number(value)
            designs.append(design)
            if len(designs) > MAX_DESIGNS:
                raise ValueError(f"--from {path!r}: more than {MAX_DESIGNS} designs")
    return designs


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return text  # named in the row's own message


# ---------------------------------------------------------------------------
# One design
# ---------------------------------------------------------------------------

def _design_inputs(design):
    """(Material, Hopper) of one design (a dict of keyword arguments, or a (Material, Hopper) pair)."""
    from hoppercas.model.parameters import Hopper, Material

    if isinstance(design, (tuple, list)) and len(design) == 2 and isinstance(design[0], Material) \
            and isinstance(design[1], Hopper):
        material, hopper = design
    elif isinstance(design, dict):
        if "_extra" in design:
            raise ValueError(f"more cells than columns: {design['_extra']!r}")
        unknown = sorted(set(design) - set(INPUT_COLUMNS))
        if unknown:
            raise ValueError(f"unknown keys {unknown}; allowed: {', '.join(INPUT_COLUMNS)}")
        for key in ("delta", "half_angle"):
            if key not in design:
                raise ValueError(f"{key} is missing")
        material = Material(**{k: design[k] for k in MATERIAL_KEYS if k in design})
        hopper = Hopper(**{k: design[k] for k in HOPPER_KEYS if k in design})
    else:
        raise ValueError(f"a design must be a dict of Material/Hopper keyword arguments or a (Material, Hopper) "
                         f"pair, got {type(design).__name__}")
    check_supported(hopper)
    return material, hopper


def _as_columns(design) -> dict:
    """The design as table cells (a (Material, Hopper) pair as its keyword arguments)."""
    if isinstance(design, dict):
        return {k: v for k, v in design.items() if k in INPUT_COLUMNS}
    material, hopper = design
    return {"delta": material.delta, "wall_friction": float(material.wall_friction),
            "insert_wall_friction": float(material.insert_wall_friction), "half_angle": hopper.half_angle,
            "a": hopper.a}


def size_one(index: int, design, method: str, order: int, characteristics: str) -> BatchRow:
    """Size one design; never raises for a bad design (its row says why)."""
    from hoppercas.tasks.sizing import size_insert

    t0 = time.perf_counter()
    cells = _as_columns(design) if isinstance(design, (dict, tuple, list)) else {}
    try:
        material, hopper = _design_inputs(design)
    except (ValueError, TypeError) as exc:
        return BatchRow(index, cells, Status.INVALID_INPUT, f"invalid design: {exc}", {}, "", 0.0)
    try:
        res = size_insert(material, hopper, characteristics=characteristics, method=method, order=order)
    except ValueError as exc:
        return BatchRow(index, cells, Status.INVALID_INPUT, f"invalid design: {exc}", {}, "",
                        time.perf_counter() - t0)
    except (ArithmeticError, RuntimeError) as exc:  # a numerical failure of one design must not stop the batch
        return BatchRow(index, cells, Status.NOT_CONVERGED, f"the solver failed: {type(exc).__name__}: {exc}", {},
                        "", time.perf_counter() - t0)
    outputs = by_order(res, order)
    if order >= 2:
        outputs.update(expansion_error_W_over_R=res.expansion_error_W_over_R,
                       expansion_verdict=res.expansion_verdict)
    return BatchRow(index, cells, res.status, res.message, outputs, res.answered_by or "",
                    time.perf_counter() - t0)


def _size_chunk(method, order, characteristics, items, on_row=None):
    """A chunk of (index, design) → rows (runs in worker processes too: plain arguments)."""
    prepare("size", method)
    rows = []
    for index, design in items:
        rows.append(size_one(index, design, method, order, characteristics))
        if on_row is not None:
            on_row(rows[-1])
    return rows


# ---------------------------------------------------------------------------
# Writing rows as they finish
# ---------------------------------------------------------------------------

class _RowWriter:
    """Rows written to ``path`` in input order as soon as they (and all before them) are done; flushed each time.

    The file is written beside ``path`` as ``path.partial`` and renamed to ``path`` when closed, also
    after an interruption: a finished row is never lost, and an older file at ``path`` is replaced
    only by a file with every row finished so far.
    """

    def __init__(self, path, order: int):
        self.path = os.fspath(path)
        self.partial = self.path + ".partial"
        self._fh = open(self.partial, "w", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=columns(order), extrasaction="ignore")
        self._writer.writeheader()
        self._fh.flush()
        self._pending, self._next = {}, 0
        self.written = 0

    def add(self, row: BatchRow) -> None:
        self._pending[row.index] = row
        while self._next in self._pending:
            self._writer.writerow(self._pending.pop(self._next).as_dict())
            self._next += 1
            self.written += 1
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()
        os.replace(self.partial, self.path)


# ---------------------------------------------------------------------------
# The public function
# ---------------------------------------------------------------------------

def size_many(designs, *, method: str = "auto", order: int = 1, characteristics: str = "stress", out=None,
              executor=None, scheduler=None, workers: int = 1, chunk_size: int | None = None,
              progress=False) -> BatchResult:
    """Size every design of ``designs``: one row each, with its status and reason.

    Parameters
    ----------
    designs : sequence
        Each a dict of Material/Hopper keyword arguments (``delta``, ``wall_friction`` or ``mu``,
        ``insert_wall_friction`` or ``insert_mu``, ``half_angle``, ``a``; optional ``name``), or a
        ``(Material, Hopper)`` pair.  A bad design gets INVALID_INPUT and its message; the others go on.
    method : {"auto", "fast", "nlp", "shooting", "fast-only"}
    order : int
        1 (default) to :data:`~hoppercas.model.expansion.MAX_ORDER`, as :func:`~hoppercas.size_insert`.
    characteristics : {"stress", "velocity"}
    out : str or path, optional
        A ``.csv`` file: every row is written as soon as it and the rows before it are finished (in
        ``out.partial``, renamed to ``out`` at the end or on an interruption).
    executor : concurrent.futures.Executor, optional
        Runs chunks of designs (the atlas's executors); else ``workers`` > 1 starts a pool of that
        many spawned processes, each building its solver once.
    scheduler : distributed.Client or str, optional
        A dask client, a scheduler address ``"tcp://host:8786"``, or ``"local"`` (a LocalCluster of
        ``workers`` processes), as :func:`hoppercas.tasks.atlas.atlas`.
    workers : int
        1 (default): in process.
    chunk_size : int, optional
        Designs per task on an executor (default: at most :data:`DESIGNS_PER_CHUNK`, and at least
        four tasks a worker).
    progress : bool or "always"
        A tqdm bar on stderr (True: only on a terminal).

    Returns
    -------
    BatchResult
        ``rows`` in input order.  On KeyboardInterrupt the rows finished so far are written (with
        ``out``) and the interruption is raised again.
    """
    from hoppercas.model.equations import CHARACTERISTIC_KINDS

    validate_method("size", method)
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= MAX_ORDER:
        raise ValueError(f"order must be an integer in [1, {MAX_ORDER}], got {order!r}")
    if characteristics not in CHARACTERISTIC_KINDS:
        raise ValueError(f"characteristics must be one of {CHARACTERISTIC_KINDS}, got {characteristics!r}")
    positive_int("workers", workers, allow_none=False)
    positive_int("chunk_size", chunk_size)
    if isinstance(designs, (str, bytes, dict)):
        raise ValueError(f"designs must be a sequence of designs, got {type(designs).__name__}")
    designs = list(designs)
    if not designs:
        raise ValueError("designs is empty: nothing to size")
    if len(designs) > MAX_DESIGNS:
        raise ValueError(f"designs: {len(designs)} designs, more than the maximum {MAX_DESIGNS}")
    if out is not None:
        check_output_path(out, (".csv",), "out")
    if executor is not None and scheduler is not None:
        raise ValueError("give executor or scheduler, not both")
    t0 = time.perf_counter()
    parallel = executor is not None or scheduler is not None or workers > 1
    items = list(enumerate(designs))
    # on an executor: at most DESIGNS_PER_CHUNK a task, and at least 4 tasks a worker (as the atlas)
    bar = progress_bar(len(items), progress, "size")
    writer = _RowWriter(out, order) if out is not None else None
    rows, own_executor, client, own_client = {}, False, None, False

    def finished(row):
        rows[row.index] = row
        if writer is not None:
            writer.add(row)
        if bar is not None:
            bar.update(1)

    try:
        if scheduler is not None:
            client, own_client = dask_client(scheduler, workers)
        elif parallel and executor is None:
            executor, own_executor = process_pool(workers, "size", method), True
        parallelism = client_threads(client) if client is not None else workers
        # on an executor: at most DESIGNS_PER_CHUNK a task, and at least 4 tasks a worker (as the atlas)
        per = (chunk_size or max(1, min(DESIGNS_PER_CHUNK, math.ceil(len(items) / (4 * parallelism))))) \
            if parallel else len(items)
        chunks = [(method, order, characteristics, items[k:k + per]) for k in range(0, len(items), per)]
        local = None if parallel else {"on_row": finished}
        for _, chunk_rows in run_chunks(_size_chunk, chunks, executor=executor if parallel else None,
                                        client=client, local_kwargs=local):
            if parallel:
                for row in chunk_rows:
                    finished(row)
    finally:
        if bar is not None:
            bar.close()
        if own_executor:
            executor.shutdown(cancel_futures=True)
        if own_client:
            close_client(client)
        if writer is not None:
            writer.close()
    return BatchResult(rows=tuple(rows[i] for i in sorted(rows)), method=method, order=order,
                       wall_time_s=time.perf_counter() - t0)
