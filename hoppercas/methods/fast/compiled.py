"""The fast path of one setting as a compiled (or CasADi-VM) Function, loaded from the disk cache without building its graph, and called through CasADi's buffers."""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from hoppercas.model.stages import N_PARAMETERS, sizing_stage_name, stage, stages_for
from hoppercas.methods.fast.codes import NON_FINITE
from hoppercas.methods.fast.settings import DEFAULT_ATOL, DEFAULT_RTOL, ORDERS, default_steps, validate_order, validate_steps
from hoppercas.methods.fast.unknowns import stage_chain, chain_unknown_names, default_guess
from hoppercas.methods.fast.path import fast_path_orders, fast_path_function, order_prefix

__all__ = ["OUTCOME_FIELDS", "FastSizingFunction", "higher_orders", "fast_sizing_function"]


#: The outputs :meth:`FastSizing._outcome` (and :func:`status_reason`) read, of every order.
OUTCOME_FIELDS = frozenset(prefix + name for prefix in ("",) + tuple(order_prefix(k) for k in ORDERS[1:]) for name in (
    "status", "estimate", "curve_estimate", "relative_estimate", "steps", "regrades", "homotopy", "grid", "r_star",
    "r_wall", "W_over_R", "u_fine", "nodes", "rates", "curves_r", "iterations", "attempts", "residual",
    "min_margin", "residual_fine", "downstream_breakdown", "r_star_fine", "W_over_R_fine", "max_abs_psi0",
    "reused_stress"))


class FastSizingFunction:
    """The fast path of one setting as a compiled (or VM) Function, called without Python-side conversions.

    Parameters
    ----------
    function : casadi.Function
        (u0 [5], grid0 [steps + 1], p [5], tol [2]; at order 2 u0 [6]) → one
        packed column, read by :meth:`evaluate` and :meth:`outcome_values` through ``layout``.
    layout : dict
        Output name → (offset, size, shape) in the packed column.
    kind : {"stress", "velocity"}
    stage_names : tuple of str
        The blocks, in order: order0, order1, sizing_<kind>.
    unknown_names : tuple of str
        What ``u`` holds: ``ln_sigma0_theta1``, ``w_theta1``, ``z_theta1``, ``ln_r_up0_theta1``,
        ``ln_r_up1_theta1``.
    steps : int
    compiled : bool
    compile_error : str or None
    build_time_s : float

    Notes
    -----
    The outputs (of the attempt that answered): ``status`` (:data:`FAST_STATUS`); ``u_fine``,
    ``u_coarse`` [5]; ``r_star_fine``, ``r_star_coarse`` [2]; ``residual_fine``,
    ``residual_coarse`` [10] (every boundary row of every block); ``iterations`` [6] (fine, then
    coarse, per block); ``grid`` [steps + 1] (s of the nodes, θ = −θW + 2θW s); ``nodes``,
    ``rates`` (d/dθ) [8, steps + 1] in the sizing stage's state order; ``margins`` [4, steps + 1];
    ``min_margin`` [4] (over every node and RK stage); ``wall_coarse`` [2]; ``node_estimate``
    [8] (every state's Richardson estimate); ``local_error`` [steps // 2]; ``W_over_R_fine``,
    ``W_over_R_coarse``, ``estimate`` (of W/R), ``curve_estimate`` (of the curves, in W/R),
    ``relative_estimate`` (the larger of the two over |W/R|), ``r_star``, ``r_wall``,
    ``W_over_R`` (extrapolated) [2, one per order]; ``curves_r`` [4, steps + 1]
    (:data:`CURVE_KEYS` order); ``residual`` (the largest boundary residual); ``homotopy``,
    ``regrades``, ``attempts``.  At ``order=2`` (``u0`` [6]: the sixth a neighbour's ln r*₂, paired with
    the fifth, its ln r*₁, or NaN; see :func:`order2_first_attempt`) also
    the order-2 attempt's outputs prefixed ``order2_`` (as above for the 12-state chain of
    ``order2_stage_names``, one order; plus ``order2_max_abs_psi0``), ``order2_regrades``,
    ``order2_steps``, ``order2_attempts`` and ``order2_reused_stress`` (1 if the answering order-2
    attempt reused the order-0/1 stress of the order-1 answer, 0 if it solved it again).
    """

    def __init__(self, function, layout, kind, stage_names, unknown_names, steps, compiled, compile_error,
                 build_time_s, order=1, state_names=None, higher=None):
        self.function, self.layout, self.kind = function, layout, kind
        self.stage_names, self.unknown_names, self.steps = stage_names, unknown_names, steps
        self.compiled, self.compile_error, self.build_time_s = compiled, compile_error, build_time_s
        self.order = order
        #: The states of the last stage of the order-1 chain (the rows of ``nodes``), where the loader
        #: knows them (None: read them from ``stage(stage_names[-1]).states``, which builds the stage).
        self.state_names = None if state_names is None else tuple(state_names)
        #: Per order k = 2 … ``order``: its chain (order0 … order{k}, sizing_order{k}_<kind>), shooting
        #: unknowns and states, as ``{"stage_names", "unknown_names", "state_names"}`` (given by a
        #: loader that stored them: no stage is built).
        self.higher = {k: {name: tuple(values) for name, values in entry.items()}
                       for k, entry in (higher if higher is not None else higher_orders(kind, order)).items()}
        self._u0 = np.zeros(function.size1_in(0))
        self._p = np.zeros(N_PARAMETERS)
        self._grid = np.zeros(steps + 1)
        self._tol = np.zeros(2)
        self._out = np.zeros(function.size1_out(0))
        self._buffer, self._call = function.buffer()
        for i, arg in enumerate((self._u0, self._grid, self._p, self._tol)):
            self._buffer.set_arg(i, memoryview(arg))
        self._buffer.set_res(0, memoryview(self._out))
        self._lock = threading.Lock()
        # (name, slice, shape or None): views of the copied output, reshaped only where 2-D.
        self._fields = tuple((name, slice(offset, offset + size), shape if len(shape) == 2 else None)
                             for name, (offset, size, shape) in layout.items())
        self._outcome_fields = tuple(f for f in self._fields if f[0] in OUTCOME_FIELDS)
        # What FastSizing reads: its one-entry outputs gathered as Python floats in one read, the others
        # as views (:meth:`outcome_values`).
        single = [(name, layout[name][0]) for name, _, _ in self._outcome_fields if layout[name][1] == 1]
        self._single_names = tuple(name for name, _ in single)
        self._single_index = np.array([offset for _, offset in single], dtype=np.intp)
        self._array_fields = tuple(f for f in self._outcome_fields if f[0] not in self._single_names)
        #: The uniform grid (s of the nodes), the first attempt's default.
        self.uniform_grid = np.linspace(0.0, 1.0, steps + 1)
        self.iteration_names = tuple(f"{grid} {name}" for grid in ("fine", "coarse") for name in stage_names)
        for entry in self.higher.values():
            entry["iteration_names"] = tuple(f"{grid} {name}" for grid in ("fine", "coarse")
                                             for name in entry["stage_names"])

    @property
    def order2_stage_names(self) -> tuple:
        """The order-2 chain (empty below order 2)."""
        return self.higher[2]["stage_names"] if 2 in self.higher else ()

    @property
    def order2_unknown_names(self) -> tuple:
        return self.higher[2]["unknown_names"] if 2 in self.higher else ()

    def evaluate(self, u0, p, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, grid=None, outcome_only=False) -> dict:
        """The outputs (see Notes) for the start ``u0`` [5], parameters ``p`` [5] and the first
        attempt's ``grid`` [steps + 1] (default uniform), as numpy arrays; with ``outcome_only`` just
        those :class:`FastSizing` reads (:data:`OUTCOME_FIELDS`, about two thirds of them)."""
        out = self._run(u0, p, rtol, atol, grid)
        return {name: out[where] if shape is None else out[where].reshape(shape, order="F")
                for name, where, shape in (self._outcome_fields if outcome_only else self._fields)}

    def outcome_values(self, u0, p, rtol, atol, grid=None) -> dict:
        """:meth:`evaluate` with ``outcome_only``, its one-entry outputs as floats (one read for all)."""
        out = self._run(u0, p, rtol, atol, grid)
        values = dict(zip(self._single_names, out[self._single_index].tolist()))
        values.update((name, out[where] if shape is None else out[where].reshape(shape, order="F"))
                      for name, where, shape in self._array_fields)
        return values

    def _run(self, u0, p, rtol, atol, grid) -> np.ndarray:
        """One call: a copy of the packed output."""
        u0, p = np.ravel(u0), np.ravel(p)
        if u0.size != self._u0.size or p.size != N_PARAMETERS:
            raise ValueError(f"u0 must have {self._u0.size} entries {self.unknown_names} and p {N_PARAMETERS}, "
                             f"got {u0.size} and {p.size}")
        if grid is not None and np.size(grid) != self._grid.size:
            raise ValueError(f"grid must have {self._grid.size} entries, got {np.size(grid)}")
        with self._lock:
            self._grid[:] = self.uniform_grid if grid is None else np.ravel(grid)
            self._u0[:] = u0
            self._p[:] = p
            self._tol[:] = (rtol, atol)
            self._call()
            if self._buffer.ret():
                return self._failed_column()
            return self._out.copy()

    def _failed_column(self) -> np.ndarray:
        """The column of a call that failed (CasADi's VM stops where a linear solve meets a singular or
        non-finite matrix; the generated C carries NaNs through instead): every output NaN, each
        order's status NON_FINITE and its counts zero, as the C code's status would say."""
        out = np.full(self._out.size, math.nan)
        for name, (offset, size, _) in self.layout.items():
            field = name.split("_", 1)[1] if name.startswith("order") and name[5:6].isdigit() else name
            if field == "status":
                out[offset:offset + size] = NON_FINITE
            elif field in ("steps", "regrades", "homotopy", "attempts", "iterations", "reused_stress",
                           "downstream_breakdown"):
                out[offset:offset + size] = 0
        return out

    def default_guess(self, p) -> np.ndarray:
        """Newton's starting point from the boundary values alone (no solution needed), shape (n_u,).

        Above order 1 the entries after the fifth, the starts of ln r*_k (k = 2 … order), are NaN:
        "start from the answer's ln r*_(k−1)"."""
        u = np.asarray(default_guess(np.asarray(p, dtype=float).ravel()), dtype=float).ravel()
        return np.append(u, np.full(self.order - 1, math.nan))


def higher_orders(kind: str, order: int) -> dict:
    """k → {"stage_names", "unknown_names", "state_names"} of the order-k chain, k = 2 … ``order``."""
    out = {}
    for k in range(2, order + 1):
        chain = stage_chain(kind, k)
        out[k] = {"stage_names": chain, "unknown_names": chain_unknown_names(chain), "state_names": stage(chain[-1]).states}
    return out


_CACHE: dict = {}


def fast_sizing_function(kind: str = "stress", steps: int | None = None, compiled="auto",
                         order: int = 1) -> FastSizingFunction:
    """The fast path for ``kind`` characteristics on ``steps`` RK6 steps (None: :func:`default_steps` of
    ``order``), orders 0..``order`` (1 … :data:`MAX_FAST_ORDER`), built once per setting."""
    validate_order(order)
    steps = default_steps(order) if steps is None else steps
    validate_steps(steps)
    if compiled not in (True, False, "auto"):
        raise ValueError(f"compiled must be one of (True, False, 'auto'), got {compiled!r}")
    sizing_stage_name(kind)
    key = (kind, steps, compiled, order)
    if key in _CACHE:
        return _CACHE[key]
    t0 = time.perf_counter()
    built = {}

    def build():
        # The graph and everything FastSizingFunction reads besides it: stored beside the compiled
        # library (hoppercas.codegen.cache.keyed_library), so a process with a warm cache builds no graph.
        fn, layout = fast_path_function(kind, steps) if order == 1 else fast_path_orders(kind, steps, order)
        chain = stages_for(sizing_stage_name(kind, 1, monolithic=False))
        names = chain_unknown_names(chain) + tuple(f"ln_r_up{k}_theta1" for k in range(2, order + 1))
        built["function"] = fn
        return [fn], {"layout": {name: [offset, size, list(shape)] for name, (offset, size, shape) in layout.items()},
                      "stage_names": list(chain), "unknown_names": list(names),
                      "state_names": list(stage(chain[-1]).states),
                      "higher": {str(k): {name: list(values) for name, values in entry.items()}
                                 for k, entry in higher_orders(kind, order).items()}}

    is_compiled, error, fn = False, None, None
    if compiled:
        from hoppercas.codegen.cache import keyed_library

        try:
            lib = keyed_library(f"hoppercas_fast_sizing_{kind}_N{steps}_order{order}",
                                {"kind": kind, "steps": steps, "order": order}, build,
                                what=f"the fast path ({kind} characteristics, {steps} steps, orders 0-{order})")
        except RuntimeError as exc:
            if compiled is True:
                raise
            error = str(exc).splitlines()[0]
        else:
            (fn,), meta, is_compiled = lib.functions.values(), lib.metadata, not lib.pending
    if fn is None:  # CasADi's VM (no compiler, or compiled=False)
        meta = build()[1]
        fn = built["function"]
    layout = {name: (offset, size, tuple(shape)) for name, (offset, size, shape) in meta["layout"].items()}
    result = FastSizingFunction(fn, layout, kind, tuple(meta["stage_names"]), tuple(meta["unknown_names"]), steps,
                                is_compiled, error, time.perf_counter() - t0, order, state_names=meta["state_names"],
                                higher={int(k): entry for k, entry in meta["higher"].items()})
    _CACHE[key] = result
    return result
