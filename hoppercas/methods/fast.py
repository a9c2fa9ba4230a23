"""Block-by-block shooting on fixed RK6 steps, compiled to C: the fast path of insert sizing.

One CasADi Function is the whole fast path: (u0, grid0, p, tolerances) → status and numbers.
Inside it (docs/sizing.md, "The fast path", derives and measures each part):

* **An attempt** solves the sizing system block by block (order-0 stress, order-1 stress, the
  characteristics) on a grid of ``steps`` steps of Butcher's 7-stage RK of order 6, and again
  on every other node of that grid (``steps // 2`` steps) from the fine solution; the fine
  values are returned and ``(y_N − y_{N/2}) / 15`` (the h⁴ law, on the safe side of h⁶) is
  their error estimate.  The RK solution of a block-triangular system is computed block by
  block, exactly: the stages of an RK step are block-triangular too, so each block is
  integrated with the earlier blocks' stage values as inputs.  The order-0 stress is solved by
  Newton on its shooting unknown (:func:`_block_solver`), the linear blocks by one sweep with
  their sensitivities (:func:`_affine_block_solver`), the curves by Newton on the upstream ones
  with the downstream ones as an initial-value problem (:func:`_curves_block_solver`).
* **Refinement by regrading.**  Where the estimates exceed the tolerance, the attempt is
  repeated on a graded grid of as many steps, which equidistributes the local errors the first
  attempt measured (:func:`_regrade`), then on twice the steps: the steep stretches of the
  corrected characteristics get the small steps.
* **A homotopy in wall friction.**  Where Newton does not converge from the start given (or a
  curve leaves its admissible range from it), the solve is continued from the boundary-value
  guess through the wall frictions t·μ, t in :data:`CONTINUATION`, on a coarse grid, and the
  attempt is repeated from the result.
* **One status** (:data:`FAST_STATUS`), checked in this order: a downstream curve (from the
  insert's top) not admissible with the stress converged (BREAKDOWN at once), non-finite, Newton
  not converged (every boundary residual ≤ :data:`RESIDUAL_TOLERANCE`), a characteristic not
  admissible at some node or RK stage, no admissible insert (r* ≤ 0 or R ≤ 0), an estimate above
  ``rtol·|W/R| + atol``.

**Order 2** (``FastSizing(kind, settings, order=2)``, docs/expansion.md §10): the same Function
first, unchanged, then three more blocks on the grid of its answer — velocities 0 and 1, the
order-2 stress (both linear), the order-2 curves (Newton on ln r*₂) — reusing its order-0/1 stress,
with their own checks (|ψ⁰| < 45° at every node and RK stage, else VELOCITY_SINGULAR), Richardson
estimate and refinement, and their own status (:class:`OrderTwoOutcome`): order 2 may be undefined
while orders 0 and 1 are answered.

The steps are ``mapaccum`` loops, the branches ``Function.conditional`` and the homotopy a
``mapaccum`` over its friction values, so the generated C stays small; it is compiled once
through :mod:`hoppercas.codegen.cache` (or evaluated in CasADi's VM without a compiler) and
called through CasADi's buffer interface.  :class:`FastSizing` is the Python face of it;
:mod:`hoppercas.codegen.export` writes the same Function as C.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from dataclasses import dataclass, field
from fractions import Fraction as _F

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.stages import N_PARAMETERS, sizing_order_stage_name, sizing_stage_name, stage, stages_for
from hoppercas.status import Status
from hoppercas.tolerances import TOLERANCES
from hoppercas.model.equations import A_SCALE, THETA_W

__all__ = ["FastSizing", "FixedStepShooting", "FastOutcome", "OrderOutcome", "OrderTwoOutcome", "FAST_STATUS",
           "AS_STATUS", "ORDERS", "MAX_FAST_ORDER", "attempt_function_order", "order_prefix",
           "status_name", "fast_sizing_function", "FastSizingFunction",
           "default_guess", "CURVE_KEYS", "STEP_TOLERANCE", "RESIDUAL_TOLERANCE",
           "MAX_ITERATIONS", "CONTINUATION", "REGRADES", "DEFAULT_STEPS", "DEFAULT_RTOL", "DEFAULT_ATOL",
           "uniform_grid", "attempt_function", "attempt_function_order2", "fast_path_function"]

#: Status codes of the fast path (the compiled Function's ``status`` output), in one place:
#: code → (name, what it means).  :func:`status_name` maps a code to its name.
FAST_STATUS = {
    0: ("OK", "answer accepted: converged, curves admissible, error estimates within tolerance"),
    1: ("NOT_CONVERGED", "Newton did not converge (a boundary residual above 1e-10), after the homotopy too"),
    2: ("BREAKDOWN", "a characteristic leaves its admissible range (a property of the equations)"),
    3: ("NO_INSERT", "no admissible insert: r* <= 0 or W/R <= 0"),
    4: ("ESTIMATE", "an error estimate stays above rtol*|W/R| + atol after the refinement"),
    5: ("NON_FINITE", "not finite (an integration ran into a singularity)"),
    6: ("VELOCITY_SINGULAR", "|psi0| >= 45 deg at a node or RK stage: the velocities, hence every order >= 2, "
                             "are undefined (order 2 only)"),
}
OK, NOT_CONVERGED, BREAKDOWN, NO_INSERT, ESTIMATE, NON_FINITE, VELOCITY_SINGULAR = range(7)


#: The fast path's codes as the library's one :class:`~hoppercas.status.Status` (the ladder reads
#: only this; "no admissible insert" is a property of the equations, like a breakdown).
AS_STATUS = {OK: Status.OK, NOT_CONVERGED: Status.NOT_CONVERGED, BREAKDOWN: Status.BREAKDOWN,
             NO_INSERT: Status.BREAKDOWN, ESTIMATE: Status.RECHECK_FAILED, NON_FINITE: Status.NOT_CONVERGED,
             VELOCITY_SINGULAR: Status.VELOCITY_SINGULAR}


def status_name(code: int) -> str:
    """The name of a :data:`FAST_STATUS` code ("OK", "NOT_CONVERGED", ...): the one switch to the lead's enum."""
    return FAST_STATUS[int(code)][0]


#: A block stops iterating after a Newton step of max-norm at most this (relative to max(1, |u|)):
#: Newton's convergence is quadratic, so what is left after such a step is of the order of its
#: square; the residuals returned (:data:`RESIDUAL_TOLERANCE`) say whether that was so.
STEP_TOLERANCE = 1e-6
#: The boundary residuals of every block must end below this, else the solve has not converged.
RESIDUAL_TOLERANCE = 1e-10
#: Newton iterations allowed per nonlinear block: on the fine grid of an attempt, on its coarse grid
#: (from the fine solution, which is within the discretisation error of its own: one step), and in
#: each homotopy step; keyed by the block's role (:func:`_block_key`).  A linear block (every
#: order-k stress for k >= 1, every velocity block: :func:`_linear`) takes one step, which solves it.
MAX_ITERATIONS = {"fine": {"order0": 10, "sizing": 10, "sizing_order": 12},
                  "coarse": {"order0": 3, "sizing": 3, "sizing_order": 3},
                  "homotopy": {"order0": 8, "sizing": 14}}
#: The highest expansion order the fast path is built for (orders 0 and 1 always come together).
MAX_FAST_ORDER = 6
#: Expansion orders the fast path answers: 1 (orders 0 and 1), 2 (also order 2), ... MAX_FAST_ORDER.
ORDERS = tuple(range(1, MAX_FAST_ORDER + 1))
#: Largest Newton step (max-norm, in ln σ⁰ and ln r*) of the nonlinear blocks: a longer step is
#: shortened to this.  Full steps far from the solution can carry a characteristic into its
#: inadmissible range, where its slope has a pole; this keeps the iterates in the basin.
MAX_STEP = 0.5
#: The wall-friction fractions of the homotopy, denser towards 1 where r* moves fastest
#: (ψ_w → 45°); each step starts from the previous one's solution.
CONTINUATION = (0.0, 0.3, 0.55, 0.75, 0.87, 0.94, 0.98, 1.0)
#: The starts of σ⁰(θ1) the homotopy chooses from (ρ g a units), see :func:`_homotopy`.
SIGMA0_CANDIDATES = (0.3, 1.0, 3.0, 10.0, 30.0)
#: Steps of the homotopy's grid (coarse: it only has to lead Newton into the basin).
HOMOTOPY_STEPS = 40
#: How often an attempt whose estimates are too large is repeated on a regraded grid.
REGRADES = 1
DEFAULT_STEPS = 48
DEFAULT_RTOL, DEFAULT_ATOL = 1e-8, 1e-12
#: The curves, in the order of the ``curves_r`` output.
CURVE_KEYS = ((0, "downstream"), (0, "upstream"), (1, "downstream"), (1, "upstream"))


@dataclass(frozen=True)
class FixedStepShooting:
    """Settings of the fast path (what :class:`FastSizing` and the ladder's ``Rung("fast", ...)`` take).

    Parameters
    ----------
    steps : int
        RK6 steps of every attempt (even, >= 8); the error estimates solve again on ``steps // 2``.
    rtol, atol : float
        An answer is accepted where both error estimates of each order are at most
        ``rtol * |W/R| + atol`` (relative: W/R can be as small as 1e-5).
    tolerance : float or None
        If given, an absolute tolerance instead (``rtol = 0``, ``atol = tolerance``); ``1.0``
        accepts whatever converged (the bench's rows "estimate not enforced").
    compiled : {True, False, "auto"}
        Compile to C (True: required; "auto": if a compiler is found).
    """

    steps: int = DEFAULT_STEPS
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    tolerance: float | None = None
    compiled: object = "auto"

    def __post_init__(self):
        _validate_steps(self.steps)
        for name in ("rtol", "atol", "tolerance"):
            value = getattr(self, name)
            if value is None and name == "tolerance":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.tolerance is not None and self.tolerance <= 0:
            raise ValueError(f"tolerance must be a finite number > 0, got {self.tolerance!r}")
        if self.compiled not in (True, False, "auto"):
            raise ValueError(f"compiled must be one of (True, False, 'auto'), got {self.compiled!r}")

    def describe(self) -> str:
        tol = (f"absolute tolerance {self.tolerance:g}" if self.tolerance is not None
               else f"rtol {self.rtol:g} (relative)")
        return f"fixed-step RK6 shooting on {self.steps} graded steps, refined inside; estimate {tol}"

    @property
    def tolerances(self) -> tuple:
        """(rtol, atol) as the compiled Function takes them."""
        return (0.0, float(self.tolerance)) if self.tolerance is not None else (float(self.rtol), float(self.atol))


#: The fixed-step scheme: Butcher's seven-stage Runge-Kutta method of order 6 (Butcher 1964; the
#: order conditions are checked numerically in tests/test_fast_shooting.py).  Its global error is
#: C h⁶ + O(h⁷), so the half-step solve gives the estimate (y_N − y_{N/2}) / (2⁶ − 1).
TABLEAU_C = (0, _F(1, 3), _F(2, 3), _F(1, 3), _F(1, 2), _F(1, 2), 1)
TABLEAU_A = ((), (_F(1, 3),), (0, _F(2, 3)), (_F(1, 12), _F(1, 3), _F(-1, 12)),
             (_F(-1, 16), _F(9, 8), _F(-3, 16), _F(-3, 8)), (0, _F(9, 8), _F(-3, 8), _F(-3, 4), _F(1, 2)),
             (_F(9, 44), _F(-9, 11), _F(63, 44), _F(18, 11), 0, _F(-16, 11)))
TABLEAU_B = (_F(11, 120), 0, _F(27, 40), _F(27, 40), _F(-4, 15), _F(-4, 15), _F(11, 120))
ORDER = 6
STAGES = len(TABLEAU_C)
#: The estimate of the fine solution's error is |y_N − y_{N/2}| / ESTIMATE_DIVISOR: exact if the
#: error falls as h⁴ between the two grids, a factor (2⁶ − 1)/(2⁴ − 1) = 4.2 on the safe side where
#: it already falls as h⁶ (the scheme's order).  The safety is needed: on a grid regraded once the
#: half-step solve is not always in its asymptotic regime (docs/sizing.md has a case where
#: (y_N − y_{N/2})/63 is 3× below the true error).
ESTIMATE_DIVISOR = 2 ** 4 - 1


# ---------------------------------------------------------------------------
# One block: RK6 steps with the known blocks' stage values as inputs
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class _Block:
    name: str                 # the stage it belongs to
    own: tuple                # the stage's states integrated here (indices into Stage.states)
    known: tuple              # the states its equations need: RK stage values given as inputs
    parametric: ca.Function   # map: (s, h, K, p) → q, what the steps need that does not depend on x
    nominal: ca.Function      # mapaccum: (x, q, s, h, K, p) → (x after each step, stage values, dx/ds at each start)
    sensitivity: ca.Function  # mapaccum: (x, S, q, s, h, K, p) → (x, S after each step)


def _rk_stages(st, own: tuple, known: tuple, x, s, h, K, p):
    """One explicit RK step (the TABLEAU_*) of the states ``own`` of stage ``st`` from s to s + h, the
    ``known`` ones' RK stage values given as the columns of K: (x after the step, stage values, rates)."""
    n = len(own)

    def f(i, y):
        full = [ca.SX(0)] * st.n_states  # states neither own nor known do not enter (see _split)
        for row, j in enumerate(known):
            full[j] = K[row, i]
        for row, j in enumerate(own):
            full[j] = y[row]
        return st.rhs(s + float(TABLEAU_C[i]) * h, ca.vertcat(*full), p)[list(own)]

    values, rates = [], []
    for i in range(STAGES):
        X = x + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rates) if a), ca.SX.zeros(n))
        values.append(X)
        rates.append(f(i, X))
    x_next = x + h * sum((float(b) * k for b, k in zip(TABLEAU_B, rates) if b), ca.SX.zeros(n))
    return x_next, values, rates


def _hoist_parametric(outputs, s, h, K, p):
    """Everything of ``outputs`` that depends on s, h, K and p only (sin θ, the known blocks' stresses,
    tan ε, ...), computed once per solve of a block, not once per Newton iteration: (the outputs
    in terms of q, q's symbol, q's expressions)."""
    flat, q, q_exprs = ca.extract_parametric(ca.vertcat(*[ca.vec(o) for o in outputs]),
                                             ca.vertcat(s, h, ca.vec(K), p))
    q = ca.vertcat(*q) if q else ca.SX(0, 1)
    parts, offset = [], 0
    for o in outputs:
        parts.append(ca.reshape(flat[offset:offset + o.numel()], o.shape))
        offset += o.numel()
    return parts, q, (ca.cse(ca.vertcat(*q_exprs)) if q_exprs else ca.SX(0, 1))


@functools.lru_cache(maxsize=None)
def _step(name: str, own: tuple, known: tuple, n_unknowns: int):
    """One RK6 step of the states ``own`` of stage ``name`` from s to s + h, the ``known`` ones'
    stage values as inputs: (parametric, nominal step, sensitivity step along ``n_unknowns``
    directions), built once so that every grid length shares the same generated code."""
    st = stage(name)
    n = len(own)
    x, s, h, p = ca.SX.sym("x", n), ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", len(known), STAGES)  # the known states at the RK stages of this step
    x_next, values, rates = _rk_stages(st, own, known, x, s, h, K, p)
    k1 = rates[0]
    tag = f"{name}_{'_'.join(st.states[i] for i in own)}"
    # The derivative of the discrete step (not of the ODE): Newton then solves the RK equations
    # exactly.  Forward directional derivatives, or the Jacobian (its structural zeros) times S,
    # whichever takes fewer operations.
    S = ca.SX.sym("S", n, n_unknowns)
    tangent = min((ca.jtimes(x_next, x, S), ca.mtimes(ca.jacobian(x_next, x), S)),
                  key=lambda e: ca.Function("count", [x, S, s, h, K, p], [e]).n_instructions())
    parts, q, q_exprs = _hoist_parametric([x_next, ca.horzcat(*values), k1, tangent], s, h, K, p)
    parametric = ca.Function(f"{tag}_parametric", [s, h, K, p], [q_exprs])
    step = ca.Function(f"{tag}_rk", [x, q, s, h, K, p], parts[:3])
    step_s = ca.Function(f"{tag}_rk_sens", [x, S, q, s, h, K, p], [parts[0], parts[3]])
    return parametric, step, step_s


def _block(name: str, steps: int, own: tuple, known: tuple, n_unknowns: int) -> _Block:
    """RK6 on ``steps`` steps (any grid) of the states ``own`` of stage ``name``.

    The equations of ``own`` must not involve states outside ``own`` and ``known``.
    """
    parametric, step, step_s = _step(name, own, known, n_unknowns)
    tag = step.name().removesuffix("_rk")
    return _Block(name=name, own=own, known=known, parametric=parametric.map(steps),
                  nominal=step.mapaccum(f"{tag}_rk_N{steps}", steps, 1),
                  sensitivity=step_s.mapaccum(f"{tag}_rk_sens_N{steps}", steps, 2))


#: The shooting unknowns of each block: the initial values Newton iterates on.  Every other
#: initial value and free scalar follows from the block's boundary conditions at θ1, each of
#: which is affine in one of them (ψ⁰(θ1) = −ψ_w; ln r_down(θ1) = ln r_top; r* = exp(ln r_up(θ1))),
#: so Newton solves only the conditions at θ2 — the paper's shooting formulation.  σ⁰(θ1) > 0 is
#: iterated on as its logarithm.  Order 1 keeps both initial values unknown: solving its θ1
#: condition for z(θ1) divides by 1 + μ sin 2ψ⁰(θ1)/sin δ, which vanishes where ψ_w = 45°.
#: At order 2 (docs/expansion.md, "The fast path at order 2"): the velocities of orders 0 and 1
#: start from v_r⁰(θ1), v_r¹(θ1) (flux⁰(θ1) = 0 and v_θ¹(θ1) = 0 fix the others), the order-2 stress
#: keeps both (w₂, z₂)(θ1) for the reason order 1 does, and the order-2 curves iterate on
#: ln r_up2(θ1) = ln r*₂ (the downstream curve from the top is an initial-value problem).
_LOGARITHMIC = ("sigma0",)


@functools.lru_cache(maxsize=None)
def _shooting_unknowns(name: str) -> tuple:
    """The shooting unknowns of a stage's block, derived from its boundary rows at θ1: every state of
    the block that no θ1 row fixes alone.  A row fixes a state alone where it involves that one state
    of the block and no free scalar, affinely with a coefficient free of the block's states
    (ψ⁰(θ1) = −ψ_w, flux⁰(θ1) = 0, v_θ^k(θ1) = 0, ln r_down(θ1) = ln r_top).  So σ⁰(θ1) (no row),
    both (w_k, z_k)(θ1) (their friction row couples them, and solving it for one divides by
    1 + μ sin 2ψ⁰(θ1)/sin δ, which vanishes where ψ_w = 45°), v_r^k(θ1) and ln r_up(θ1) (its row
    also holds the free r*) are iterated on: the paper's shooting formulation."""
    st = stage(name)
    n, nk, nf = st.n_unknown, st.unknown.start, st.n_free
    xa, xb, v = ca.SX.sym("xa", n), ca.SX.sym("xb", n), ca.SX.sym("v", nf)
    r = st.bc(ca.vertcat(ca.SX.sym("xa_known", nk), xa), ca.vertcat(ca.SX.sym("xb_known", nk), xb),
              ca.SX.sym("p", N_PARAMETERS), v)
    fixed = set()
    for row in range(r.numel()):
        expr = r[row]
        if ca.depends_on(expr, xb) or (nf and ca.depends_on(expr, v)):
            continue
        involved = [i for i in range(n) if ca.depends_on(expr, xa[i])]
        if len(involved) == 1 and not ca.depends_on(ca.jacobian(expr, xa), xa):
            fixed.add(involved[0])
    return tuple(state for i, state in enumerate(st.states[st.unknown]) if i not in fixed)


@functools.lru_cache(maxsize=None)
def _linear(name: str) -> bool:
    """True where the block's right-hand side is affine in its own states (one Newton step solves it):
    every stress block of order k >= 1 and every velocity block; not σ⁰, ψ⁰ nor the curves."""
    st = stage(name)
    x = ca.SX.sym("x", st.n_states)
    f = st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))[st.unknown.start:]
    own = x[st.unknown.start:]
    return not name.startswith("sizing") and not ca.depends_on(ca.jacobian(f, own), own)


def _block_key(name):
    """The role of a nonlinear stage in MAX_ITERATIONS: "order0", "sizing" (the order-0/1 curves) or
    "sizing_order" (the curves of one order k >= 2, either kind)."""
    if name.startswith("sizing_order"):
        return "sizing_order"
    return "sizing" if name.startswith("sizing") else name


def _iterations(name: str, limits: str) -> int:
    """Newton iterations allowed to stage ``name`` under ``limits`` ("fine", "coarse", "homotopy")."""
    return 1 if _linear(name) else MAX_ITERATIONS[limits][_block_key(name)]


def _chain(kind: str, order: int = 1) -> tuple:
    """The stages solved block by block: order0, order1, sizing_<kind> (order 1); order0, order1,
    velocity1, order2, sizing_order2_<kind> (order 2: the order-2 curves alone)."""
    if order == 1:
        return stages_for(sizing_stage_name(kind, 1, monolithic=False))
    return stages_for(sizing_order_stage_name(kind, order))


def _parametrisation(name: str) -> tuple:
    """(u, xa_known, p) → (x(θ1) of the block, free scalars v, dx(θ1)/du, dv/du) for the shooting unknowns u.

    Also returns the indices of the boundary residual rows left to Newton (those at θ2, and any
    at θ1 not used to fix an initial value).
    """
    st = stage(name)
    n, nk, nf = st.n_unknown, st.unknown.start, st.n_free
    block_states = st.states[st.unknown]
    chosen = _shooting_unknowns(name)
    u = ca.SX.sym("u", len(chosen))
    xa, xb, v = ca.SX.sym("xa", n), ca.SX.sym("xb", n), ca.SX.sym("v", nf)
    xa_known, xb_known, p = ca.SX.sym("xa_known", nk), ca.SX.sym("xb_known", nk), ca.SX.sym("p", N_PARAMETERS)
    r = st.bc(ca.vertcat(xa_known, xa), ca.vertcat(xb_known, xb), p, v)
    value = {}  # variable (an entry of xa or v, by key) → expression in u, xa_known, p
    for i, state in enumerate(chosen):
        value[("x", block_states.index(state))] = ca.exp(u[i]) if state in _LOGARITHMIC else u[i]
    symbols = {("x", i): xa[i] for i in range(n)} | {("v", i): v[i] for i in range(nf)}
    equations_left = []
    for row in range(r.numel()):
        expr = r[row]
        if ca.depends_on(expr, xb):
            equations_left.append(row)
            continue
        open_vars = [key for key, sym in symbols.items() if key not in value and ca.depends_on(expr, sym)]
        if not open_vars:
            equations_left.append(row)
            continue
        if len(open_vars) > 1:
            raise RuntimeError(f"{name}: boundary row {row} at theta1 involves {open_vars}: cannot fix one from it")
        key = open_vars[0]
        coefficient = ca.jacobian(expr, symbols[key])
        if ca.depends_on(coefficient, symbols[key]):
            raise RuntimeError(f"{name}: boundary row {row} at theta1 is not affine in {key}")
        value[key] = -ca.substitute(expr, symbols[key], 0) / coefficient
    missing = [key for key in symbols if key not in value]
    if missing or len(equations_left) != len(chosen):
        raise RuntimeError(f"{name}: shooting unknowns {chosen} leave {missing} undetermined and "
                           f"{len(equations_left)} equations for {len(chosen)} unknowns")
    # Substitute until the expressions are in u, xa_known, p only (a row may use a fixed value).
    keys = list(symbols)
    exprs = ca.vertcat(*[value[k] for k in keys])
    for _ in range(len(keys)):
        exprs = ca.substitute(exprs, ca.vertcat(*[symbols[k] for k in keys]), exprs)
    x0 = ca.vertcat(*[exprs[keys.index(("x", i))] for i in range(n)])
    v0 = ca.vertcat(*[exprs[keys.index(("v", i))] for i in range(nf)]) if nf else ca.SX(0, 1)
    fn = ca.Function(f"{name}_initial_values", [u, xa_known, p],
                     [x0, v0, ca.jacobian(x0, u), ca.jacobian(v0, u) if nf else ca.SX(0, len(chosen))])
    return fn, tuple(equations_left)


def _split(name: str, initial_values) -> tuple:
    """The stage's unknown block as (states fixed at θ1, states that depend on the shooting unknowns).

    A state whose initial value does not depend on the unknowns, and whose equation does not
    involve the states that do (the downstream curves: they start at the insert's top), is an
    initial-value problem: it is integrated once, outside Newton's iterations.
    """
    st = stage(name)
    block = tuple(range(st.unknown.start, st.n_states))
    u = ca.SX.sym("u", initial_values.size1_in(0))
    x0 = initial_values(u, ca.SX.sym("k", initial_values.size1_in(1)), ca.SX.sym("p", N_PARAMETERS))[0]
    shot = [j for row, j in enumerate(block) if ca.depends_on(x0[row], u)]
    fixed = [j for j in block if j not in shot]
    x = ca.SX.sym("x", st.n_states)
    rates = st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))
    if any(ca.depends_on(rates[j], x[k]) for j in fixed for k in shot):
        return (), block
    return tuple(fixed), tuple(shot)


def _bc_functions(name: str, rows: tuple):
    """The boundary conditions of a stage's block, in SX: (bc, bc_all) with
    bc: (xa, xb, v, xa_known, xb_known, p) → (the ``rows`` left to Newton, their Jacobians in xa, xb, v)
    and bc_all: the same arguments → every boundary row (the caller's convergence check)."""
    st = stage(name)
    nk, n, nf = st.unknown.start, st.n_states - st.unknown.start, st.n_free
    sa, sb = ca.SX.sym("xa", n), ca.SX.sym("xb", n)
    ska, skb = ca.SX.sym("xa_known", nk), ca.SX.sym("xb_known", nk)
    sv, sp = ca.SX.sym("v", nf), ca.SX.sym("p", N_PARAMETERS)
    r_all = st.bc(ca.vertcat(ska, sa), ca.vertcat(skb, sb), sp, sv)
    r = r_all[list(rows)]
    bc = ca.Function(f"{name}_bc_jac", [sa, sb, sv, ska, skb, sp],
                     [r, ca.jacobian(r, sa), ca.jacobian(r, sb), ca.jacobian(r, sv)])
    return bc, ca.Function(f"{name}_bc", [sa, sb, sv, ska, skb, sp], [r_all])


def _newton_iterations(tag: str, newton_in: list, u_new, size, max_iterations: int, args: list, allowed=None):
    """Up to ``max_iterations`` Newton steps as unrolled conditionals: (u, iterations run).

    ``newton_in`` are the step's symbols (the first the unknowns u), ``u_new`` and ``size`` (the
    step's max-norm relative to max(1, |u|)) expressions in them, ``args`` the values of
    ``newton_in`` but u.  Iteration i runs unless the previous step was already below
    STEP_TOLERANCE (or ``allowed`` is false: then none runs).
    """
    u_s = newton_in[0]
    step = ca.Function(f"{tag}_newton_step", newton_in, [u_new, size / ca.fmax(1, ca.mmax(ca.fabs(u_s)))])
    stay = ca.Function(f"{tag}_converged", newton_in, [u_s, ca.MX(0)])
    iterate = ca.Function.conditional(f"{tag}_newton_iteration", [stay], step)
    u, last, count = args[0], ca.MX(math.inf), ca.MX(0)
    for _ in range(max_iterations):
        go = last > STEP_TOLERANCE if allowed is None else ca.logic_and(last > STEP_TOLERANCE, allowed)
        u, last = iterate(go, u, *args[1:])
        count = count + go
    return u, count


#: The input and output names of every block solver's Function (:func:`_block_inputs`).
BLOCK_INPUTS = ("u0", "grid", "K", "xa_known", "xb_known", "p")
BLOCK_OUTPUTS = ("u", "residual", "nodes", "stages", "iterations", "rates_ds", "free")


def _block_inputs(m: int, nk: int, steps: int) -> tuple:
    """The symbols of a block solver on ``steps`` steps, m unknowns, nk known states: (u, grid
    [1, steps + 1], its step starts s and lengths h [1, steps], K [nk, 7 steps], xa_known, xb_known,
    p, P = p repeated per step)."""
    u = ca.MX.sym("u", m)
    grid = ca.MX.sym("grid", 1, steps + 1)
    s_grid, h_grid = grid[:, :steps], grid[:, 1:] - grid[:, :steps]
    K = ca.MX.sym("K", nk, STAGES * steps)
    xa_known, xb_known = ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk)
    p = ca.MX.sym("p", N_PARAMETERS)
    return u, grid, s_grid, h_grid, K, xa_known, xb_known, p, ca.repmat(p, 1, steps)


@functools.lru_cache(maxsize=None)
def _block_solver(name: str, steps: int, max_iterations: int):
    """The solve of a nonlinear block without an initial-value part (the order-0 stress) on a grid of
    ``steps`` RK6 steps, as a Function.

    (u0, grid [1, steps + 1], K, xa_known, xb_known, p) → (u, residual, nodes, stage values,
    iterations, dx/ds, free), where K, xa_known, xb_known hold the states before the block
    (stage order) and nodes, stage values and dx/ds the block's states in stage order.  Newton on
    the conditions at θ2 through the RK steps' sensitivities, each step shortened to MAX_STEP.
    """
    st = stage(name)
    initial_values, rows = _parametrisation(name)
    fixed, shot = _split(name, initial_values)
    if fixed:
        raise RuntimeError(f"{name}: a block with an initial-value part is solved by _curves_block_solver")
    m, nk = len(rows), st.unknown.start
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = _block_inputs(m, nk, steps)
    shooting = _block(name, steps, shot, tuple(range(nk)), m)
    bc, bc_all = _bc_functions(name, rows)

    # One Newton step on the conditions left (at θ2), through the RK steps' sensitivities.
    q = shooting.parametric(s_grid, h_grid, K, P)
    u_s, K_s = ca.MX.sym("u", m), ca.MX.sym("K", nk, STAGES * steps)
    q_s = ca.MX.sym("q", q.shape[0], q.shape[1])
    g_s = ca.MX.sym("grid", 1, steps + 1)
    xa_s, xb_s, p_s = ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk), ca.MX.sym("p", N_PARAMETERS)
    x0, v, dx0, dv = initial_values(u_s, xa_s, p_s)
    X, S = shooting.sensitivity(x0, dx0, q_s, g_s[:, :steps], g_s[:, 1:] - g_s[:, :steps], K_s,
                                ca.repmat(p_s, 1, steps))
    res, ja, jb, jv = bc(x0, X[:, -1], v, xa_s, xb_s, p_s)
    du = ca.solve(ca.mtimes(ja, dx0) + ca.mtimes(jb, S[:, -m:]) + ca.mtimes(jv, dv), res)
    size = ca.mmax(ca.fabs(du))
    it_u, count = _newton_iterations(f"{name}_N{steps}", [u_s, q_s, g_s, K_s, xa_s, xb_s, p_s],
                                     u_s - ca.fmin(1, MAX_STEP / size) * du, size, max_iterations,
                                     [u, q, grid, K, xa_known, xb_known, p])
    x0, v, _, _ = initial_values(it_u, xa_known, p)
    X, values, rates = shooting.nominal(x0, q, s_grid, h_grid, K, P)
    nodes = ca.horzcat(x0, X)
    res = bc_all(x0, nodes[:, -1], v, xa_known, xb_known, p)
    return ca.Function(f"{name}_solve_N{steps}_it{max_iterations}", [u, grid, K, xa_known, xb_known, p],
                       [it_u, res, nodes, values, count, rates, v],
                       list(BLOCK_INPUTS), list(BLOCK_OUTPUTS))


# The linear blocks (:func:`_linear`): their RK6 map is affine in the initial values, so one sweep
# with the sensitivities — of the nodes, the stage values and the rates — gives the solution for
# every u (:func:`_affine_block_solver`); no second sweep, and the step is matrix-vector arithmetic
# in the coefficients A, b of the right-hand side (:func:`_affine_step`).  The velocities of orders
# 0 and 1 are homogeneous (:func:`_homogeneous`): their tangents alone are swept.


def _rearrangeable(name: str) -> bool:
    """True for the blocks above order 1 (never in an order-0/1 solve): their generated code may be
    rearranged to the last bit (:func:`_shared_reciprocals`); the order-0/1 blocks' may not, so that
    orders 0 and 1 are the same numbers from every Function."""
    return name not in ("order0", "order1") and not name.startswith("sizing")


def _shared_reciprocals(fn: ca.Function) -> ca.Function:
    """``fn`` (an SX Function) with every division by a value that divides more than once replaced by a
    product with its reciprocal, computed once: the same expressions to rounding (the reciprocal is
    0.5 · (2 / d), which is fl(1/d) exactly and which CasADi does not fold back into a division).
    The order-2 stress coefficients divide 258 times per step by about 50 values."""
    inputs = fn.sx_in()
    ops = [fn.instruction_id(k) for k in range(fn.n_instructions())]

    def replay(uses=None):
        work, producer, count, reciprocal = {}, {}, {}, {}
        outputs = [[None] * fn.nnz_out(i) for i in range(fn.n_out())]
        for k, op in enumerate(ops):
            if op == ca.OP_OUTPUT:
                i, nz = fn.instruction_output(k)
                outputs[i][nz] = work[fn.instruction_input(k)[0]]
                continue
            o = fn.instruction_output(k)[0]
            producer[o] = k
            if op == ca.OP_INPUT:
                i, nz = fn.instruction_input(k)
                work[o] = inputs[i].nz[nz]
            elif op == ca.OP_CONST:
                work[o] = ca.SX(fn.instruction_constant(k))
            else:
                slots = fn.instruction_input(k)
                args = [work[j] for j in slots]
                if op == ca.OP_DIV:
                    key = producer[slots[1]]
                    count[key] = count.get(key, 0) + 1
                    if uses is not None and uses[key] > 1:
                        if key not in reciprocal:
                            reciprocal[key] = 0.5 * (2 / args[1])
                        work[o] = args[0] * reciprocal[key]
                        continue
                work[o] = ca.SX.unary(op, args[0]) if len(args) == 1 else ca.SX.binary(op, args[0], args[1])
        return outputs, count

    _, uses = replay()
    outputs, _ = replay(uses)
    return ca.Function(fn.name(), inputs, [ca.SX(fn.sparsity_out(i), ca.vertcat(*o)) if o else ca.SX(fn.sparsity_out(i))
                                           for i, o in enumerate(outputs)], fn.name_in(), fn.name_out())


def _linear_coefficients(name: str, own: tuple, known: tuple):
    """The right-hand side of a linear block, A(θ) y + b(θ), at the 7 RK stages of one step, in SX:
    (s, h, p, K, pattern, [(A_i, b_i)]) with K the known blocks' stage values [len(known), 7] and
    pattern the union of the A_i's sparsity (their structural zeros — blocks of states that do not
    couple — are kept: only the nonzeros go into the parametric part)."""
    st = stage(name)
    n = len(own)
    s, h, p = ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", len(known), STAGES)
    y = ca.SX.sym("y", n)
    coefficients = []
    for i in range(STAGES):
        full = [ca.SX(0)] * st.n_states
        for row, j in enumerate(known):
            full[j] = K[row, i]
        for row, j in enumerate(own):
            full[j] = y[row]
        f = st.rhs(s + float(TABLEAU_C[i]) * h, ca.vertcat(*full), p)[list(own)]
        A = ca.jacobian(f, y)
        if ca.depends_on(A, y):
            raise RuntimeError(f"{name}: the right-hand side of {[st.states[j] for j in own]} is not linear in them")
        coefficients.append((A, ca.substitute(f, y, ca.SX.zeros(n))))
    pattern = coefficients[0][0].sparsity()
    for A, _ in coefficients[1:]:
        pattern = pattern + A.sparsity()
    return s, h, p, K, pattern, coefficients


@functools.lru_cache(maxsize=None)
def _affine_step(name: str, own: tuple, known: tuple, n_unknowns: int):
    """One RK6 step of a linear block and its tangents: (parametric, step) with step
    (x, S, q, s, h, K, p) → (x⁺, S⁺, stage values [n, 7], their tangents [7n, m], dx/ds [n],
    its tangent [n, m]).

    The right-hand side of a linear block is A(θ) x + b(θ) with A, b functions of the known
    blocks alone: they are the parametric part q (A = ∂f/∂x by AD, b = f at x = 0, at each RK
    stage), and the step is plain matrix-vector arithmetic in them — not the right-hand side's own
    expression tree, whose every node that touches x would be evaluated at every stage.
    """
    st = stage(name)
    n = len(own)
    s, h, p, K, pattern, coefficients = _linear_coefficients(name, own, known)
    nnz = pattern.nnz()
    q_exprs = ca.cse(ca.vertcat(*[ca.vertcat(*ca.project(A, pattern).nonzeros(), b) for A, b in coefficients]))
    q = ca.SX.sym("q", q_exprs.numel())
    size = nnz + n
    x, S = ca.SX.sym("x", n), ca.SX.sym("S", n, n_unknowns)
    values, tangents, rates, rate_tangents = [], [], [], []
    for i in range(STAGES):
        A = ca.SX(pattern, q[i * size:i * size + nnz])
        b = q[i * size + nnz:(i + 1) * size]
        X = x + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rates) if a), ca.SX.zeros(n))
        dX = S + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rate_tangents) if a), ca.SX.zeros(n, n_unknowns))
        values.append(X)
        tangents.append(dX)
        rates.append(ca.mtimes(A, X) + b)
        rate_tangents.append(ca.mtimes(A, dX))
    x_next = x + h * sum((float(c) * k for c, k in zip(TABLEAU_B, rates) if c), ca.SX.zeros(n))
    S_next = S + h * sum((float(c) * k for c, k in zip(TABLEAU_B, rate_tangents) if c), ca.SX.zeros(n, n_unknowns))
    tag = f"{name}_{'_'.join(st.states[i] for i in own)}"
    parametric = ca.Function(f"{tag}_affine_parametric", [s, h, K, p], [q_exprs])
    if _rearrangeable(name):
        parametric = _shared_reciprocals(parametric)
    step = ca.Function(f"{tag}_rk_affine", [x, S, q, s, h, K, p],
                       [x_next, S_next, ca.horzcat(*values), ca.vertcat(*tangents), rates[0], rate_tangents[0]])
    return parametric, step


@functools.lru_cache(maxsize=None)
def _affine_block_solver(name: str, steps: int):
    """:func:`_block_solver` for a block whose equations are linear in its own states (:func:`_linear`):
    one sweep from u0 with the sensitivities, one linear solve, and the nodes, stage values and rates
    at the solution as u0's plus their sensitivities times the step — exact, as the RK6 map is affine."""
    st = stage(name)
    initial_values, rows = _parametrisation(name)
    m, nk, nf = len(rows), st.unknown.start, st.n_free
    own = tuple(range(nk, st.n_states))
    known = tuple(range(nk))
    n = len(own)
    parametric, step = _affine_step(name, own, known, m)
    sweep = step.mapaccum(f"{step.name()}_N{steps}", steps, 2)
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = _block_inputs(m, nk, steps)
    bc, bc_all = _bc_functions(name, rows)
    x0, v, dx0, dv = initial_values(u, xa_known, p)
    q = parametric.map(steps)(s_grid, h_grid, K, P)
    X, S, V, dV, R, dR = sweep(x0, dx0, q, s_grid, h_grid, K, P)
    res, ja, jb, jv = bc(x0, X[:, -1], v, xa_known, xb_known, p)
    jac = ca.mtimes(ja, dx0) + ca.mtimes(jb, S[:, -m:]) + ca.mtimes(jv, dv)
    du = -ca.solve(jac, res)  # the step to the solution (exact: the residual is affine in u)
    u_new = u + du
    for i in range(m):  # columns of S, dV, dR: the m directions of each step, step after step
        X = X + S[:, i::m] * du[i]
        V = V + ca.reshape(dV[:, i::m] * du[i], n, STAGES * steps)
        R = R + dR[:, i::m] * du[i]
    x0_new = x0 + ca.mtimes(dx0, du)
    v_new = v + ca.mtimes(dv, du) if nf else v
    nodes = ca.horzcat(x0_new, X)
    res = bc_all(x0_new, nodes[:, -1], v_new, xa_known, xb_known, p)
    return ca.Function(f"{name}_affine_solve_N{steps}", [u, grid, K, xa_known, xb_known, p],
                       [u_new, res, nodes, V, ca.MX(1), R, v_new],
                       list(BLOCK_INPUTS), list(BLOCK_OUTPUTS))


def _homogeneous(name: str) -> bool:
    """A linear block whose right-hand side has no inhomogeneous part (b ≡ 0, structurally) and whose
    initial values are linear in the shooting unknowns (x(θ1) = 0 at u = 0): the velocities.  Its RK6
    solution is then the tangents times u, and :func:`_homogeneous_block_solver` sweeps the tangents
    alone, in their structural sparsity."""
    st = stage(name)
    nk = st.unknown.start
    initial_values, _ = _parametrisation(name)
    u = ca.SX.sym("u", initial_values.size1_in(0))
    x0 = initial_values(u, ca.SX.sym("k", initial_values.size1_in(1)), ca.SX.sym("p", N_PARAMETERS))[0]
    x = ca.SX.sym("x", st.n_states)
    f = st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))[nk:]
    return (ca.substitute(f, x[nk:], ca.SX.zeros(st.n_unknown)).is_zero()
            and ca.substitute(x0, u, ca.SX.zeros(u.numel())).is_zero())


@functools.lru_cache(maxsize=None)
def _homogeneous_step(name: str, own: tuple, known: tuple, tangent_triplet: tuple):
    """:func:`_affine_step` for a homogeneous block (:func:`_homogeneous`): (parametric, step) with step
    (S, q, s, h, K, p) → (S⁺, stage tangents [7 nnz], dx/ds's tangent [nnz]), S and its images held as
    the nonzeros of the pattern ``tangent_triplet`` (n, m, rows, columns: which states depend on which
    unknown), and q the nonzeros of A at the 7 stages (b is zero)."""
    st = stage(name)
    n, m, nz_rows, nz_cols = tangent_triplet
    tangent_pattern = ca.Sparsity.triplet(n, m, list(nz_rows), list(nz_cols))
    s, h, p, K, pattern, coefficients = _linear_coefficients(name, own, known)  # (b = 0: homogeneous)
    nnz = pattern.nnz()
    q_exprs = ca.cse(ca.vertcat(*[ca.vertcat(*ca.project(A, pattern).nonzeros()) for A, _ in coefficients]))
    q = ca.SX.sym("q", q_exprs.numel())
    S_nz = ca.SX.sym("S", tangent_pattern.nnz())
    S = ca.SX(tangent_pattern, S_nz)

    def held(M):
        return ca.vertcat(*ca.project(M, tangent_pattern).nonzeros())

    tangents, rate_tangents = [], []
    for i in range(STAGES):
        A = ca.SX(pattern, q[i * nnz:(i + 1) * nnz])
        dX = S + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rate_tangents) if a), ca.SX(n, m))
        tangents.append(dX)
        rate_tangents.append(ca.mtimes(A, dX))
    S_next = S + h * sum((float(c) * k for c, k in zip(TABLEAU_B, rate_tangents) if c), ca.SX(n, m))
    tag = f"{name}_{'_'.join(st.states[i] for i in own)}"
    parametric = ca.Function(f"{tag}_homogeneous_parametric", [s, h, K, p], [q_exprs])
    if _rearrangeable(name):
        parametric = _shared_reciprocals(parametric)
    step = ca.Function(f"{tag}_rk_homogeneous", [S_nz, q, s, h, K, p],
                       [held(S_next), ca.vertcat(*[held(t) for t in tangents]), held(rate_tangents[0])])
    return parametric, step


@functools.lru_cache(maxsize=None)
def _homogeneous_block_solver(name: str, steps: int):
    """:func:`_affine_block_solver` for a homogeneous block (:func:`_homogeneous`): one sweep of the
    tangents alone (in their structural sparsity), the solution their combination with u — the same
    numbers as the affine solver's from u0 = 0 (its nominal sweep is zero there), in half the work."""
    st = stage(name)
    initial_values, rows = _parametrisation(name)
    m, nk, nf = len(rows), st.unknown.start, st.n_free
    own = tuple(range(nk, st.n_states))
    n = len(own)
    # Which states depend on which unknown: the initial values' pattern, closed under A's.
    x = ca.SX.sym("x", st.n_states)
    coupling = ca.jacobian(st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))[nk:], x[nk:]).sparsity()
    u_sym = ca.SX.sym("u", m)
    tangent = ca.jacobian(initial_values(u_sym, ca.SX.sym("k", nk), ca.SX.sym("p", N_PARAMETERS))[0], u_sym).sparsity()
    while True:
        grown = tangent + ca.mtimes(ca.DM(coupling, 1), ca.DM(tangent, 1)).sparsity()
        if grown.nnz() == tangent.nnz():
            break
        tangent = grown
    nz_rows, nz_cols = tangent.get_triplet()
    parametric, step = _homogeneous_step(name, own, tuple(range(nk)), (n, m, tuple(nz_rows), tuple(nz_cols)))
    sweep = step.mapaccum(f"{step.name()}_N{steps}", steps, 1)
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = _block_inputs(m, nk, steps)
    bc, bc_all = _bc_functions(name, rows)
    x0, v, dx0, dv = initial_values(u, xa_known, p)
    q = parametric.map(steps)(s_grid, h_grid, K, P)
    S0 = ca.vertcat(*[dx0[r, c] for r, c in zip(nz_rows, nz_cols)])
    S, dV, dR = sweep(S0, q, s_grid, h_grid, K, P)

    # The solution at u: Σ_c (tangent column c) u[c], per step for the node, stage values and rate.
    nnz = len(nz_rows)
    w_s, T_s = ca.SX.sym("u", m), ca.SX.sym("T", nnz, STAGES + 2)
    combination = ca.mtimes(ca.SX(ca.Sparsity.triplet(n, nnz, list(nz_rows), list(range(nnz))),
                                  ca.vertcat(*[w_s[c] for c in nz_cols])), T_s)
    combine = ca.Function(f"{name}_homogeneous_combination", [w_s, T_s], [combination]).map(steps)
    S_end = ca.MX(tangent, S[:, -1])
    x_end = ca.Function(f"{name}_homogeneous_end", [w_s, T_s[:, 0]], [combination[:, 0]])
    res, ja, jb, jv = bc(x0, x_end(u, S[:, -1]), v, xa_known, xb_known, p)
    jac = ca.mtimes(ja, dx0) + ca.mtimes(jb, ca.densify(S_end)) + ca.mtimes(jv, dv)
    du = -ca.solve(jac, res)
    u_new = u + du
    # per step: the node after it, its 7 stage values and its first stage's rate
    held = _stack_rows(S, dV, dR)  # (nnz (1 + 7 + 1)) × steps
    XVR = combine(u_new, ca.reshape(held, nnz, (STAGES + 2) * steps))
    XVR = ca.reshape(XVR, n * (STAGES + 2), steps)
    X = XVR[:n, :]
    V = ca.reshape(XVR[n:n * (STAGES + 1), :], n, STAGES * steps)
    R = XVR[n * (STAGES + 1):, :]
    x0_new = x0 + ca.mtimes(dx0, du)
    v_new = v + ca.mtimes(dv, du) if nf else v
    nodes = ca.horzcat(x0_new, X)
    res = bc_all(x0_new, nodes[:, -1], v_new, xa_known, xb_known, p)
    return ca.Function(f"{name}_homogeneous_solve_N{steps}", [u, grid, K, xa_known, xb_known, p],
                       [u_new, res, nodes, V, ca.MX(1), R, v_new],
                       list(BLOCK_INPUTS), list(BLOCK_OUTPUTS))


@functools.lru_cache(maxsize=None)
def _curve_steps(name: str, fixed: tuple, shot: tuple, n_unknowns: int, margins: bool):
    """The RK6 steps of a curves stage split into the downstream curve (``fixed``, an initial-value
    problem) and the upstream one (``shot``), with ONE parametric part for both: what depends on the
    fields alone (the truncated stress T⁰ + r T¹ + r² T² needs T^k at every stage) is computed once,
    not once per curve.  With ``margins`` the nominal steps also return the curves' admissibility
    margins at their RK stages (the slopes and the margins share nearly everything).

    Returns (parametric (s, h, K, p) → q, ivp (x, q, s, h, K, p) → (x⁺, stage values, dx/ds[, margins]),
    nominal (the same for ``shot``), sensitivity (x, S, q, s, h, K, p) → (x⁺, S⁺)).
    """
    st = stage(name)
    nk = st.unknown.start
    s, h, p = ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", nk, STAGES)  # the fields at the RK stages: the curves do not couple
    m_rows = {j: st.margin_states.index(st.states[j]) for j in fixed + shot}

    def full(i, y, rows):
        states = [K[j, i] for j in range(nk)] + [ca.SX(0)] * (st.n_states - nk)
        for row, j in enumerate(rows):
            states[j] = y[row]
        return ca.vertcat(*states)

    def rk(x, rows):
        n = len(rows)
        values, rates, margin_values = [], [], []
        for i in range(STAGES):
            X = x + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rates) if a), ca.SX.zeros(n))
            values.append(X)
            state = full(i, X, rows)
            rates.append(st.rhs(s + float(TABLEAU_C[i]) * h, state, p)[list(rows)])
            if margins:
                margin_values.append(st.margins(s + float(TABLEAU_C[i]) * h, state, p)[[m_rows[j] for j in rows]])
        x_next = x + h * sum((float(b) * k for b, k in zip(TABLEAU_B, rates) if b), ca.SX.zeros(n))
        return x_next, ca.horzcat(*values), rates[0], (ca.horzcat(*margin_values) if margins else None)

    xd, xu = ca.SX.sym("x", len(fixed)), ca.SX.sym("x", len(shot))
    S = ca.SX.sym("S", len(shot), n_unknowns)
    ivp_out = [o for o in rk(xd, fixed) if o is not None]
    nominal_out = [o for o in rk(xu, shot) if o is not None]
    sens_out = [nominal_out[0], ca.jtimes(nominal_out[0], xu, S)]
    groups = (ivp_out, nominal_out, sens_out)
    everything = ca.cse(ca.vertcat(*[ca.vec(o) for group in groups for o in group]))
    flat, q, q_exprs = ca.extract_parametric(everything, ca.vertcat(s, h, ca.vec(K), p))
    q = ca.vertcat(*q) if q else ca.SX(0, 1)
    split, offset = [], 0
    for group in groups:
        parts = []
        for o in group:
            parts.append(ca.reshape(flat[offset:offset + o.numel()], o.shape))
            offset += o.numel()
        split.append(parts)
    tag = f"{name}_curves{'_m' if margins else ''}"
    parametric = ca.Function(f"{tag}_parametric", [s, h, K, p], [ca.cse(ca.vertcat(*q_exprs))])
    ivp = ca.Function(f"{tag}_rk_ivp", [xd, q, s, h, K, p], split[0])
    nominal = ca.Function(f"{tag}_rk", [xu, q, s, h, K, p], split[1])
    sensitivity = ca.Function(f"{tag}_rk_sens", [xu, S, q, s, h, K, p], split[2])
    return parametric, ivp, nominal, sensitivity


#: :func:`_curves_block_solver` with ``refine`` (the fine solve from the half-step solution): where its
#: first Newton step is at most this (relative to max(1, |u|)), the solution is the first sweep's
#: nodes, stage values and rates plus their tangents times the step (exact to O(step²), below
#: 1e-13), instead of a second sweep; else Newton as usual.
REFINE_STEP = 1e-7


@functools.lru_cache(maxsize=None)
def _curve_refine_step(name: str, fixed: tuple, shot: tuple):
    """One RK6 step of the downstream curves (``fixed``, from the top: no unknown) and of the upstream
    curve (``shot``, one state, one unknown) with the tangents of all the latter gives, in one step, so
    that the two latency-bound chains (an exp, a square root and a division per stage each) overlap:
    (x_fixed, x, S, s, h, K, p) → (x_fixed⁺, its stage values [n_fixed, 7], its dx/ds, its margins
    [n_fixed, 7]; x⁺, S⁺, stage values [1, 7], their tangents, dx/ds, its tangent, the margins at the
    stages [1, 7], their tangents)."""
    st = stage(name)
    nk = st.unknown.start
    if len(shot) != 1:
        raise RuntimeError(f"{name}: the refining solve is for one upstream curve")
    s, h, p = ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", nk, STAGES)
    xf, x, S = ca.SX.sym("x_fixed", len(fixed)), ca.SX.sym("x"), ca.SX.sym("S")
    m_rows = [st.margin_states.index(st.states[j]) for j in fixed + shot]

    def full(i, y):
        states = [K[j, i] for j in range(nk)] + [ca.SX(0)] * (st.n_states - nk)
        for row, j in enumerate(fixed + shot):
            states[j] = y[row]
        return ca.vertcat(*states)

    y = ca.vertcat(xf, x)
    n = y.numel()
    values, rates, margins = [], [], []
    for i in range(STAGES):
        Y = y + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rates) if a), ca.SX.zeros(n))
        values.append(Y)
        theta_s = s + float(TABLEAU_C[i]) * h
        rates.append(st.rhs(theta_s, full(i, Y), p)[list(fixed + shot)])
        margins.append(st.margins(theta_s, full(i, Y), p)[m_rows])
    y_next = y + h * sum((float(b) * k for b, k in zip(TABLEAU_B, rates) if b), ca.SX.zeros(n))
    V, M = ca.horzcat(*values), ca.horzcat(*margins)
    nf = len(fixed)
    # The upstream rows and their tangents along S (the downstream rows do not depend on x).
    upstream = ca.vertcat(y_next[nf], V[nf, :].T, rates[0][nf], M[nf, :].T)
    both = ca.cse(ca.vertcat(y_next[:nf], ca.vec(V[:nf, :]), rates[0][:nf], ca.vec(M[:nf, :]),
                             upstream, ca.jtimes(upstream, x, S)))
    parts, offset = [], 0
    for size in (nf, nf * STAGES, nf, nf * STAGES):
        parts.append(both[offset:offset + size])
        offset += size
    xfn, Vf, Rf, Mf = parts[0], ca.reshape(parts[1], nf, STAGES), parts[2], ca.reshape(parts[3], nf, STAGES)
    m = upstream.numel()
    tail = []
    for base in (offset, offset + m):
        tail.append((both[base], both[base + 1:base + 1 + STAGES].T, both[base + 1 + STAGES],
                     both[base + 2 + STAGES:base + m].T))
    (xn, Vu, Ru, Mu), (dxn, dVu, dRu, dMu) = tail
    return ca.Function(f"{name}_curves_refine_rk", [xf, x, S, s, h, K, p],
                       [xfn, Vf, Rf, Mf, xn, dxn, Vu, dVu, Ru, dRu, Mu, dMu])


@functools.lru_cache(maxsize=None)
def _curves_block_solver(name: str, steps: int, max_iterations: int, margins: bool, refine: bool = False):
    """The solve of a curves block (either family, any order: one shared parametric part,
    :func:`_curve_steps`), the outputs of :func:`_block_solver`; with ``margins`` an eighth, the
    curves' margins at every RK stage [n_curves, 7 steps] (margin_states order), and Newton on the
    upstream curves is not run where a downstream one is already inadmissible.  ``refine`` (with
    ``margins``; u0 the half-step solution): see :data:`REFINE_STEP`; the downstream curves then come
    from the same sweep (:func:`_curve_refine_step`)."""
    st = stage(name)
    initial_values, rows = _parametrisation(name)
    fixed, shot = _split(name, initial_values)
    m, nk = len(rows), st.unknown.start
    parametric, ivp, nominal, sensitivity = _curve_steps(name, fixed, shot, m, margins)
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = _block_inputs(m, nk, steps)
    block = tuple(range(nk, st.n_states))
    local = {j: i for i, j in enumerate(block)}

    def rows_of(matrix, indices):
        return matrix[[local[j] for j in indices], :]

    def assemble(fixed_part, shot_part):
        parts = {j: fixed_part[i, :] for i, j in enumerate(fixed)} | {j: shot_part[i, :] for i, j in enumerate(shot)}
        return ca.vertcat(*[parts[j] for j in block])

    if refine and (not margins or m != 1):
        raise RuntimeError(f"{name}: the refining solve needs the margins and one unknown")
    x0_all, v_all, dx0_all, dv_all = initial_values(u, xa_known, p)
    if refine:
        # The downstream curves and the upstream one with its tangent in one sweep (_curve_refine_step).
        step_r = _curve_refine_step(name, fixed, shot)
        X_fixed, V_fixed, R_fixed, M_fixed, Xr, Sr, Vr, dVr, Rr, dRr, Mr, dMr = step_r.mapaccum(
            f"{step_r.name()}_N{steps}", steps, [0, 1, 2], [0, 4, 5])(
            rows_of(x0_all, fixed), rows_of(x0_all, shot), rows_of(dx0_all, shot), s_grid, h_grid, K, P)
        ivp_out = (X_fixed, V_fixed, R_fixed, M_fixed)
    else:
        q = parametric.map(steps)(s_grid, h_grid, K, P)
        ivp_out = ivp.mapaccum(f"{ivp.name()}_N{steps}", steps, 1)(rows_of(x0_all, fixed), q, s_grid, h_grid, K, P)
        X_fixed, V_fixed, R_fixed = ivp_out[:3]
    nodes_fixed = ca.horzcat(rows_of(x0_all, fixed), X_fixed)
    xb_fixed = nodes_fixed[:, -1]
    sweep = sensitivity.mapaccum(f"{sensitivity.name()}_N{steps}", steps, 2)
    bc, bc_all = _bc_functions(name, rows)

    u_s, q_s, g_s, K_s = (ca.MX.sym("u", m), ca.MX.sym("q", parametric.size1_out(0), steps),
                          ca.MX.sym("grid", 1, steps + 1), ca.MX.sym("K", nk, STAGES * steps))
    xa_s, xb_s, xbf_s, p_s = (ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk),
                              ca.MX.sym("xb_fixed", len(fixed)), ca.MX.sym("p", N_PARAMETERS))
    newton_in = [u_s, q_s, g_s, K_s, xa_s, xb_s, xbf_s, p_s]
    x0, v, dx0, dv = initial_values(u_s, xa_s, p_s)
    X, S = sweep(rows_of(x0, shot), rows_of(dx0, shot), q_s, g_s[:, :steps], g_s[:, 1:] - g_s[:, :steps], K_s,
                 ca.repmat(p_s, 1, steps))
    res, ja, jb, jv = bc(x0, assemble(xbf_s, X[:, -1]), v, xa_s, xb_s, p_s)
    jac = ca.mtimes(ja, dx0) + ca.mtimes(jb, assemble(ca.MX(len(fixed), m), S[:, -m:])) + ca.mtimes(jv, dv)
    du = ca.solve(jac, res)
    size = ca.mmax(ca.fabs(du))
    # Where the downstream curve (from the top, independent of u) is already inadmissible, the
    # criterion is undefined whatever u: Newton on the upstream curve is not run (BREAKDOWN).
    admissible = ca.mmin(ivp_out[3]) > TOLERANCES["margin"] if margins else None
    tag = f"{name}_curves_N{steps}{'_r' if refine else ''}"
    if not refine:
        it_u, count = _newton_iterations(tag, newton_in, u_s - ca.fmin(1, MAX_STEP / size) * du, size,
                                         max_iterations, [u, q, grid, K, xa_known, xb_known, xb_fixed, p], admissible)
        x0, v, _, _ = initial_values(it_u, xa_known, p)
        shot_out = nominal.mapaccum(f"{nominal.name()}_N{steps}", steps, 1)(rows_of(x0, shot), q, s_grid, h_grid,
                                                                           K, P)
    else:
        adm_s = ca.MX.sym("admissible")
        sg_s, hg_s, P_s = g_s[:, :steps], g_s[:, 1:] - g_s[:, :steps], ca.repmat(p_s, 1, steps)
        # Newton as usual (the branch taken where the first step is large; its parametric part is
        # computed there only) ...
        it_s, count_s = _newton_iterations(tag, newton_in, u_s - ca.fmin(1, MAX_STEP / size) * du, size,
                                           max_iterations, newton_in, adm_s > 0)
        x0s = initial_values(it_s, xa_s, p_s)[0]
        usual = ca.Function(f"{tag}_usual", newton_in + [adm_s], [it_s, count_s] + list(nominal.mapaccum(
            f"{nominal.name()}_N{steps}", steps, 1)(rows_of(x0s, shot), q_s, sg_s, hg_s, K_s, P_s))[:4])
        # ... else the first sweep plus its tangents times the step.
        res1, ja1, jb1, jv1 = bc(x0_all, assemble(xb_fixed, Xr[:, -1]), v_all, xa_known, xb_known, p)
        du1 = ca.solve(ca.mtimes(ja1, dx0_all) + ca.mtimes(jb1, assemble(ca.MX(len(fixed), m), Sr[:, -1]))
                       + ca.mtimes(jv1, dv_all), res1)
        linear = [u - du1, ca.MX(1), Xr - Sr * du1, Vr - dVr * du1, Rr - dRr * du1, Mr - dMr * du1]
        small = ca.logic_and(ca.mmax(ca.fabs(du1)) / ca.fmax(1, ca.mmax(ca.fabs(u))) <= REFINE_STEP, admissible)
        branch_in = [u_s, g_s, K_s, xa_s, xb_s, xbf_s, p_s, adm_s]
        prev = [ca.MX.sym(f"l{i}", o.sparsity()) for i, o in enumerate(linear)]
        keep = ca.Function(f"{tag}_keep", branch_in + prev, prev)
        q_r = parametric.map(steps)(sg_s, hg_s, K_s, P_s)
        redo = ca.Function(f"{tag}_redo", branch_in + prev,
                           usual(u_s, q_r, g_s, K_s, xa_s, xb_s, xbf_s, p_s, adm_s))
        it_u, count, *shot_out = ca.Function.conditional(f"{tag}_refine", [keep], redo)(
            ca.logic_not(small), u, grid, K, xa_known, xb_known, xb_fixed, p, admissible, *linear)
        x0, v, _, _ = initial_values(it_u, xa_known, p)
    X, values, rates = shot_out[:3]
    nodes = assemble(nodes_fixed, ca.horzcat(rows_of(x0, shot), X))
    res = bc_all(x0, nodes[:, -1], v, xa_known, xb_known, p)
    outputs = [it_u, res, nodes, assemble(V_fixed, values), count, assemble(R_fixed, rates), v]
    names = list(BLOCK_OUTPUTS)
    if margins:
        order = {j: row for j, row in zip(fixed + shot, [ivp_out[3][i, :] for i in range(len(fixed))]
                                           + [shot_out[3][i, :] for i in range(len(shot))])}
        outputs.append(ca.vertcat(*[order[st.states.index(state)] for state in st.margin_states]))
        names.append("margins")
    return ca.Function(f"{name}_curves_solve_N{steps}_it{max_iterations}{'_m' if margins else ''}{'_r' if refine else ''}",
                       [u, grid, K, xa_known, xb_known, p], outputs,
                       list(BLOCK_INPUTS), names)


def _solver_of(name: str, steps: int, max_iterations: int, margins: bool = False, refine: bool = False):
    """The block solve of one stage (affine for the order-2 stress, the shared-parametric curve solver
    for the curves of every order, with their stage margins if ``margins``; ``refine``: from the
    half-step solution, :data:`REFINE_STEP`)."""
    if _linear(name):
        return _homogeneous_block_solver(name, steps) if _homogeneous(name) else _affine_block_solver(name, steps)
    if name.startswith("sizing"):
        return _curves_block_solver(name, steps, max_iterations, margins, refine)
    return _block_solver(name, steps, max_iterations)


def _unknown_names(chain):
    return tuple(("ln_" if state in _LOGARITHMIC else "") + f"{state}_theta1"
                 for name in chain for state in _shooting_unknowns(name))


def default_guess(p):
    """The shooting unknowns' start from the boundary values alone, for p (floats or CasADi).

    σ⁰(θ1) = 1 (ρ g a units); order 1 zero (linear: any start); the upstream curves of both
    orders from one e-fold below the insert's top.
    """
    ln_top = ca.log(p[A_SCALE] / ca.sin(p[THETA_W]))
    return ca.vertcat(0, 0, 0, ln_top - 1, ln_top - 1)


@functools.lru_cache(maxsize=None)
def _chain_solve(kind: str, steps: int, limits: str, margins: bool = False) -> ca.Function:
    """One block-by-block solve of the order-1 chain on a grid of ``steps`` steps: (u0 (all blocks), grid, p) →
    (u, residual, iterations, nodes, stage values, dx/ds, r*[, the curves' margins at their RK stages])."""
    solve = _chain_solve_from(kind, steps, limits, 1, 0, margins)
    u0, grid, p = ca.MX.sym("u0", solve.size1_in(0)), ca.MX.sym("grid", 1, steps + 1), ca.MX.sym("p", N_PARAMETERS)
    nothing = ca.MX(0, 1)
    out = solve(u0, grid, ca.MX(0, STAGES * steps), nothing, nothing, p)
    return ca.Function(f"{kind}_chain_N{steps}_{limits}{'_m' if margins else ''}", [u0, grid, p], out,
                       ["u0", "grid", "p"], solve.name_out())


def _stack_rows(*parts):
    """``ca.vertcat(*parts)`` of MX matrices with the same number of columns, as one nonzero assignment
    per part: CasADi stacks matrices of several columns by transposing each part and the result
    (three passes and two temporaries), which for the stage values of a chain [rows, 7 steps] costs
    about as much as a block's boundary conditions."""
    columns = {x.size2() for x in parts}
    if len(columns) != 1:
        raise RuntimeError(f"_stack_rows needs parts with one number of columns, got {sorted(columns)}")
    n = columns.pop()
    parts = [x for x in parts if x.size1() > 0]
    if not parts:
        return ca.MX(0, n)
    if len(parts) == 1 or n == 1:
        return ca.vertcat(*parts)
    out = ca.MX.zeros(sum(x.size1() for x in parts), n)
    row = 0
    for x in parts:
        out[row:row + x.size1(), :] = x
        row += x.size1()
    return out


def _field(packed, layout, name):
    """The entries of output ``name`` in a packed column (``layout``: name → (offset, size, shape))."""
    offset, size, _ = layout[name]
    return packed[offset:offset + size]


def _finite(*values):
    """1 if every entry is finite (NaN and inf compare false), as an MX scalar."""
    total = sum(ca.sum1(ca.vec(v)) for v in values)
    return ca.fabs(total) < math.inf


def uniform_grid(steps):
    return ca.DM(np.linspace(0.0, 1.0, steps + 1)).T


def _margin_checks(st, nodes, stage_margins, p):
    """The curves' admissibility from the fine solve alone (any order's chain, stage ``st``): (margins
    at the nodes, min_margin per curve over every node and RK stage — the stage margins come with the
    curves' last sweep, so a curve cannot leave its admissible range between nodes)."""
    margins = ca.horzcat(stage_margins[:, ::STAGES], st.margins(1, nodes[:, -1], p))
    every = ca.horzcat(stage_margins, margins[:, -1])
    return margins, ca.vertcat(*[ca.mmin(every[i, :]) for i in range(every.shape[0])])


def _attempt_checks(st, nodes, nodes_coarse, rates_ds, p):
    """What an attempt derives from its fine and coarse solves (any order's chain, stage ``st``).

    Returns (node_estimate [n_states]: each state's Richardson estimate, (fine − coarse)/15 at the
    coarse nodes; local_error [1, steps // 2]: what each coarse interval adds to it, which
    :func:`_regrade` equidistributes; rates: dx/dθ at the nodes (the steps' first stages, and the
    right-hand side at θ2)).
    """
    difference = nodes[:, ::2] - nodes_coarse
    node_estimate = ca.vertcat(*[ca.mmax(ca.fabs(difference[i, :])) for i in range(st.n_states)]) / ESTIMATE_DIVISOR
    growth = ca.fabs(difference[:, 1:] - difference[:, :-1])
    local_error = ca.vertcat(*[ca.mmax(growth[:, j]) for j in range(growth.shape[1])]).T / ESTIMATE_DIVISOR
    rates = ca.horzcat(rates_ds, st.rhs(1, nodes[:, -1], p)) / (2 * p[THETA_W])
    return node_estimate, local_error, rates


def _pack(outputs: dict):
    """(one packed column of the outputs, their layout: name → (offset, size, shape))."""
    layout, offset = {}, 0
    for name, value in outputs.items():
        layout[name] = (offset, value.numel(), value.shape if value.shape[1] > 1 else (value.shape[0],))
        offset += value.numel()
    return ca.vertcat(*[ca.vec(value) for value in outputs.values()]), layout


#: What an order-1 attempt hands to order 2 (``export=True``): the order-0/1 stress at the RK
#: stages of the fine and the coarse solve, and at the coarse nodes (the fine nodes are ``nodes``).
FIELD_EXPORTS = ("field_stages", "field_nodes_coarse", "field_stages_coarse")


@functools.lru_cache(maxsize=None)
def attempt_function(kind: str, steps: int, export: bool = False):
    """One attempt: the fine solve on ``grid``, the coarse one on every other node, estimates, checks.

    (u0, grid, p, tol = (rtol, atol)) → (packed column, layout); the layout is the
    :class:`FastSizingFunction` one (its Notes list the entries).  With ``export`` the packed column
    ends with :data:`FIELD_EXPORTS` (the order-2 path reuses the order-0/1 stress instead of
    solving it again); the entries before them, and their values, are those without.
    """
    ADMISSIBLE_MARGIN = TOLERANCES["margin"]  # the library's one threshold (tasks.characteristics uses it too)

    chain = stages_for(sizing_stage_name(kind, 1, monolithic=False))
    st = stage(chain[-1])
    n_u = sum(len(_shooting_unknowns(n)) for n in chain)
    u0, grid = ca.MX.sym("u0", n_u), ca.MX.sym("grid", 1, steps + 1)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    u_fine, res_fine, it_fine, nodes, all_stages, rates_ds, r_fine, stage_margins = _chain_solve(
        kind, steps, "fine", True)(u0, grid, p)
    margins, min_margin = _margin_checks(st, nodes, stage_margins, p)
    # The downstream curves start at the insert's top and do not depend on r* (initial-value problems,
    # integrated once): where one leaves its admissible range with the stress converged, the criterion
    # is undefined whatever Newton on r* did — BREAKDOWN, before that Newton's convergence, and no
    # homotopy can change it (docs/sizing.md, "Breakdown").  The fine solve decides it, and the
    # half-step solve (the error estimate of an answer there is none) is not run.
    n_stress = sum(stage(name).n_unknown for name in chain[:2])
    stress_converged = ca.logic_and(_finite(u_fine[:3], nodes[:n_stress, :]),
                                    ca.mmax(ca.fabs(res_fine[:n_stress])) <= RESIDUAL_TOLERANCE)
    downstream = ca.vertcat(*[min_margin[st.margin_states.index(f"ln_r_down{order}")] for order in (0, 1)])
    downstream_breakdown = ca.logic_and(stress_converged, ca.mmin(downstream) <= ADMISSIBLE_MARGIN)
    coarse_grid = grid[:, ::2]
    coarse_solve = _chain_solve(kind, steps // 2, "coarse")
    not_run = ca.Function(f"{coarse_solve.name()}_not_run", [u0, ca.MX.sym("grid", 1, steps // 2 + 1), p],
                          [ca.DM.zeros(coarse_solve.size_out(i)) if coarse_solve.name_out(i) == "iterations"
                           else ca.DM(np.full(coarse_solve.size_out(i), np.nan)) for i in range(coarse_solve.n_out())])
    coarse = ca.Function.conditional(f"{coarse_solve.name()}_unless_breakdown", [coarse_solve], not_run)
    u_coarse, res_coarse, it_coarse, nodes_coarse, stages_coarse, _, r_coarse = coarse(downstream_breakdown, u_fine,
                                                                                       coarse_grid, p)
    walls = [st.states.index(f"ln_r_down{order}") for order in (0, 1)]
    wall_coarse = nodes_coarse[walls, -1]
    node_estimate, local_error, rates = _attempt_checks(st, nodes, nodes_coarse, rates_ds, p)
    theta_w, a = p[THETA_W], p[A_SCALE]
    R_fine, _, ratio_fine = equations.insert_geometry(r_fine, theta_w, a)
    ratio_coarse = equations.insert_geometry(r_coarse, theta_w, a)[2]
    estimate = ca.fabs(ratio_fine - ratio_coarse) / ESTIMATE_DIVISOR
    # The curves' estimate: the largest |Δ ln r|/15 of either curve of an order anywhere along it,
    # times d(W/R)/d ln r* = (W/R) a / R — how far W/R would move if r* were off by that much.
    # Unlike the estimate of W/R itself, errors of the two curves cannot cancel in it.
    rows = {(order, family): st.states.index(f"ln_r_{short}{order}")
            for order in (0, 1) for family, short in (("downstream", "down"), ("upstream", "up"))}
    curve_estimate = ca.vertcat(*[ca.fmax(node_estimate[rows[(order, "downstream")]],
                                          node_estimate[rows[(order, "upstream")]]) for order in (0, 1)])
    curve_estimate = curve_estimate * ca.fabs(ratio_fine * a / R_fine)
    # The fine grid's values are returned: their error is what the estimates estimate (Richardson
    # extrapolation is usually better, but not on a grid whose half-step solve is pre-asymptotic).
    r_star, ratio = r_fine, ratio_fine
    wall_fine = nodes[walls, -1]
    # The checks, in the order of FAST_STATUS.
    finite = _finite(u_fine, u_coarse, nodes, nodes_coarse, min_margin, estimate, curve_estimate, r_star)
    residual = ca.fmax(ca.mmax(ca.fabs(res_fine)), ca.mmax(ca.fabs(res_coarse)))
    bound = tol[0] * ca.fabs(ratio) + tol[1]
    worst = ca.fmax(estimate, curve_estimate)
    status = ca.if_else(downstream_breakdown, BREAKDOWN,
             ca.if_else(ca.logic_not(finite), NON_FINITE,
             ca.if_else(ca.logic_not(residual <= RESIDUAL_TOLERANCE), NOT_CONVERGED,
             ca.if_else(ca.logic_not(ca.mmin(min_margin) > ADMISSIBLE_MARGIN), BREAKDOWN,
             ca.if_else(ca.logic_not(ca.fmin(ca.mmin(r_fine), ca.mmin(ratio_fine)) > 0), NO_INSERT,
             ca.if_else(ca.logic_not(ca.mmax(worst - bound) <= 0), ESTIMATE, OK))))))
    outputs = {"status": status, "downstream_breakdown": downstream_breakdown, "u_fine": u_fine, "u_coarse": u_coarse, "r_star_fine": r_fine,
               "r_star_coarse": r_coarse, "residual_fine": res_fine, "residual_coarse": res_coarse,
               "iterations": ca.vertcat(it_fine, it_coarse), "grid": grid.T, "nodes": nodes, "rates": rates,
               "margins": margins, "min_margin": min_margin, "wall_coarse": wall_coarse,
               "node_estimate": node_estimate, "local_error": local_error.T, "W_over_R_fine": ratio_fine,
               "W_over_R_coarse": ratio_coarse, "estimate": estimate, "curve_estimate": curve_estimate,
               "relative_estimate": worst / ca.fabs(ratio), "r_star": r_star,
               "r_wall": ca.exp(wall_fine), "W_over_R": ratio,
               "curves_r": ca.exp(nodes[[rows[key] for key in CURVE_KEYS], :]), "residual": residual}
    if export:
        outputs.update(dict(zip(FIELD_EXPORTS, (all_stages[:n_stress, :], nodes_coarse[:n_stress, :],
                                                stages_coarse[:n_stress, :]))))
    packed, layout = _pack(outputs)
    fn = ca.Function(f"{kind}_attempt_N{steps}{'_x' if export else ''}", [u0, grid, p, tol], [packed],
                     ["u0", "grid", "p", "tol"], ["packed"])
    return fn, layout


#: Density floor of the regraded grid, relative to its mean: no stretch gets steps longer than
#: 1/REGRADE_FLOOR times the mean step, so that errors the first attempt did not see stay small.
REGRADE_FLOOR = 0.3


@functools.lru_cache(maxsize=None)
def _regrade(steps: int) -> ca.Function:
    """(grid [1, steps + 1], local errors of its steps // 2 coarse intervals) → the regraded grid.

    With the h⁴ law the estimates assume (docs/sizing.md), the local error on an interval of length
    H is about C H⁵; the total, Σ C_j H_j⁵ with
    Σ 1/H = N fixed, is least where H ∝ C^(−1/5): the step density ρ ∝ C^(1/5) =
    e_j^(1/5) / H_j.  ρ is floored at REGRADE_FLOOR × its mean, made piecewise linear in s
    (node values: the larger of the two neighbouring intervals'), and the new nodes are where
    its integral reaches i/N of the total: the integral is piecewise quadratic, so each node is
    the root of a quadratic on its piece.  A continuous density gives neighbouring steps nearly
    equal lengths, which keeps the half-step (coarse) solve's h⁴ law, hence Richardson, valid.
    """
    m = steps // 2
    grid, errors = ca.MX.sym("grid", 1, steps + 1), ca.MX.sym("local_error", 1, m)
    nodes = grid[:, ::2]
    H = nodes[:, 1:] - nodes[:, :-1]
    rho = (errors + 1e-300) ** 0.2 / H
    rho = ca.fmax(rho, REGRADE_FLOOR * ca.sum2(rho * H))
    at_nodes = ca.horzcat(rho[:, :1], ca.fmax(rho[:, :-1], rho[:, 1:]), rho[:, -1:])  # [1, m + 1]
    r0, r1 = at_nodes[:, :-1], at_nodes[:, 1:]
    piece = H * (r0 + r1) / 2
    lower = ca.DM(np.tril(np.ones((m, m)), -1))
    start = ca.mtimes(lower, piece.T)  # integral up to each piece, [m, 1]
    total = ca.sum2(piece)
    targets = ca.DM(np.arange(steps + 1) / steps).T * total  # [1, steps + 1]
    c = ca.fmin(ca.fmax(ca.repmat(targets, m, 1) - ca.repmat(start, 1, steps + 1), 0), ca.repmat(piece.T, 1, steps + 1))
    slope = ca.repmat(((r1 - r0) / H).T, 1, steps + 1)
    r0m = ca.repmat(r0.T, 1, steps + 1)
    # ∫ρ over [s_j, s_j + x] = r0 x + slope x²/2 = c  ⇒  x = 2c / (r0 + √(r0² + 2 slope c)) (no cancellation).
    x = 2 * c / (r0m + ca.sqrt(ca.fmax(r0m ** 2 + 2 * slope * c, 0)))
    new = nodes[0, 0] + ca.sum1(x)
    new = ca.horzcat(nodes[:, :1], new[:, 1:steps], nodes[:, -1:])
    return ca.Function(f"regrade_N{steps}", [grid, errors], [new], ["grid", "local_error"], ["regraded"])


@functools.lru_cache(maxsize=None)
def _homotopy(kind: str) -> ca.Function:
    """p → the shooting unknowns at p, continued from the boundary-value guess through the wall
    frictions t·μ, t in CONTINUATION, on HOMOTOPY_STEPS uniform steps.  A step that does not
    converge keeps the previous solution (the attempt after it reports the status)."""
    chain = stages_for(sizing_stage_name(kind, 1, monolithic=False))
    n_u = sum(len(_shooting_unknowns(n)) for n in chain)
    solve = _chain_solve(kind, HOMOTOPY_STEPS, "homotopy")
    u, t, p = ca.MX.sym("u", n_u), ca.MX.sym("t"), ca.MX.sym("p", N_PARAMETERS)
    q = equations.scaled_friction(p, t)
    u_new, res, _, nodes, _, _, _ = solve(u, uniform_grid(HOMOTOPY_STEPS), q)
    ok = ca.logic_and(_finite(u_new, nodes), ca.mmax(ca.fabs(res)) <= 1e3 * RESIDUAL_TOLERANCE)
    step = ca.Function(f"{kind}_homotopy_step", [u, t, p], [ca.if_else(ok, u_new, u)])
    n = len(CONTINUATION)
    path = step.mapaccum(f"{kind}_homotopy_path", n, 1)
    pp = ca.MX.sym("p", N_PARAMETERS)
    # σ⁰(θ1) ranges over two decades across the designs (about 10 at δ ≈ 15°, 1 at δ ≈ 40°), and
    # order-0 Newton from a start far off can integrate into the stress singularity: the order-0
    # residual at θ2 is evaluated at SIGMA0_CANDIDATES (frictionless, where the homotopy starts)
    # and the best finite one starts the homotopy.
    n_c = len(SIGMA0_CANDIDATES)
    scan = _block_solver("order0", HOMOTOPY_STEPS, 0).map(n_c, [False, True, True, True, True, True], [False] * 7)
    frictionless = equations.scaled_friction(pp, 0)
    candidates = ca.DM(np.log(SIGMA0_CANDIDATES)).T
    residuals = scan(candidates, uniform_grid(HOMOTOPY_STEPS), ca.MX(0, STAGES * HOMOTOPY_STEPS), ca.MX(0, 1),
                     ca.MX(0, 1), frictionless)[1]
    miss = ca.fabs(residuals[-1, :])
    score = ca.if_else(miss < math.inf, miss, math.inf)  # NaN → inf
    best = score == ca.mmin(score)
    ln_sigma0 = ca.if_else(ca.mmin(score) < math.inf, ca.sum2(candidates * best) / ca.fmax(ca.sum2(best), 1), 0)
    start = default_guess(pp)
    us = path(ca.vertcat(ln_sigma0, start[1:]), ca.DM(CONTINUATION).T, ca.repmat(pp, 1, n))
    return ca.Function(f"{kind}_homotopy", [pp], [us[:, -1]], ["p"], ["u"])


def _halved(grid):
    """The grid [1, N + 1] with every step halved: [1, 2N + 1]."""
    halves = ca.vec(ca.vertcat(grid[:, :-1], (grid[:, :-1] + grid[:, 1:]) / 2)).T
    return ca.horzcat(halves, grid[:, -1:])


def _repacked_double(kind: str, steps: int, order: int = 1, export: bool = False, reuse: bool = False) -> ca.Function:
    """The attempt on 2·steps steps, (u0, grid [1, 2 steps + 1], p, tol[, A1]) → packed in the layout of
    ``steps``: the dense outputs at every other node (the grid it was made from), the local errors
    of pairs of its coarse intervals merged (the larger); :data:`FIELD_EXPORTS` NaN (the RK stages
    of 2·steps steps are not those of ``steps``).  Order 1 with ``export``: also the attempt's own
    packed column (2·steps, its stress exported: order 2 reuses it).  Order 2 with ``reuse``: the
    order-2 attempt reusing the order-0/1 stress of ``A1``, an order-1 attempt on 2·steps steps
    (:func:`attempt_function_order2`)."""
    if order == 1:
        small, layout = attempt_function(kind, steps, export)
        big, big_layout = attempt_function(kind, 2 * steps, export)
    else:
        small, layout = attempt_function_order(kind, order, steps, export=export)
        big, big_layout = attempt_function_order(kind, order, 2 * steps, reuse, export)
    inputs = [ca.MX.sym("u0", small.size1_in(0)), ca.MX.sym("grid", 1, 2 * steps + 1), ca.MX.sym("p", N_PARAMETERS),
              ca.MX.sym("tol", 2)] + ([ca.MX.sym("A1", big.size1_in(4))] if reuse else [])
    packed = big(*inputs)
    parts = []
    for name, (offset, size, shape) in layout.items():
        b_offset, b_size, b_shape = big_layout[name]
        value = packed[b_offset:b_offset + b_size]
        if name in FIELD_EXPORTS:
            value = ca.DM(np.full(size, np.nan))
        elif b_size != size:
            if name == "local_error":
                value = ca.fmax(value[0::2], value[1::2])
            else:  # a dense output: rows × nodes, column-major
                rows = b_shape[0] if len(b_shape) == 2 else 1
                value = ca.vec(ca.reshape(value, rows, b_size // rows)[:, ::2]) if rows > 1 else value[::2]
        parts.append(value)
    tag = ("" if order == 1 else f"_order{order}") + ("_x" if export else "") + ("_reuse" if reuse else "")
    outputs = [ca.vertcat(*parts)] + ([packed] if order == 1 and export else [])
    return ca.Function(f"{kind}_double_attempt{tag}_N{steps}", inputs, outputs)


def _until_doubled(kind: str, steps: int, export: bool, u0, grid0, p, tol):
    """The fast path up to its last step, on the symbols (u0, grid0, p, tol): (A, homotopy, regrades,
    double, keep, doubled) with A the column of the attempt reached (:func:`attempt_function`),
    ``double`` whether its estimates call for twice the steps, and the Functions (A, p, tol) → A
    (``keep``) and → the attempt on twice the steps, repacked (``doubled``; with ``export`` also
    its own column)."""
    attempt, layout = attempt_function(kind, steps, export)
    x = "_x" if export else ""
    n_out = attempt.size1_out(0)
    uniform = uniform_grid(steps)

    A_in, p_in, tol_in = ca.MX.sym("A", n_out), ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    keep = ca.Function(f"{kind}_keep_N{steps}{x}", [A_in, p_in, tol_in], [A_in])
    again = ca.Function(f"{kind}_homotopy_attempt_N{steps}{x}", [A_in, p_in, tol_in],
                        [attempt(_homotopy(kind)(p_in), uniform, p_in, tol_in)])
    after_homotopy = ca.Function.conditional(f"{kind}_after_homotopy_N{steps}{x}", [keep], again)
    regraded_grid = _regrade(steps)(_field(A_in, layout, "grid").T, _field(A_in, layout, "local_error").T)
    regraded = ca.Function(f"{kind}_regraded_attempt_N{steps}{x}", [A_in, p_in, tol_in],
                           [attempt(_field(A_in, layout, "u_fine"), regraded_grid, p_in, tol_in)])
    after_regrade = ca.Function.conditional(f"{kind}_after_regrade_N{steps}{x}", [keep], regraded)
    doubled = ca.Function(f"{kind}_doubled_attempt_N{steps}{x}", [A_in, p_in, tol_in],
                          _repacked_double(kind, steps, 1, export).call([_field(A_in, layout, "u_fine"),
                                                                         _halved(regraded_grid), p_in, tol_in]))
    A = attempt(u0, grid0, p, tol)
    status = _field(A, layout, "status")
    homotopy = ca.logic_and(ca.logic_or(ca.logic_or(status == NOT_CONVERGED, status == NON_FINITE), status == BREAKDOWN),
                            ca.logic_not(_field(A, layout, "downstream_breakdown")))
    A = after_homotopy(homotopy, A, p, tol)
    regrades = ca.MX(0)
    for _ in range(REGRADES):
        needed = _field(A, layout, "status") == ESTIMATE
        A = after_regrade(needed, A, p, tol)
        regrades = regrades + needed
    return A, homotopy, regrades, _field(A, layout, "status") == ESTIMATE, keep, doubled


def _counts(steps: int, homotopy, regrades, double) -> dict:
    """The fast path's counts after its attempts: ``homotopy``, ``regrades``, ``steps``, ``attempts``."""
    return {"homotopy": homotopy, "regrades": regrades + double, "steps": steps * (1 + double),
            "attempts": 1 + homotopy + regrades + double}


@functools.lru_cache(maxsize=None)
def fast_path_function(kind: str, steps: int):
    """The whole fast path as one Function: (u0, grid0, p, tol) → (packed, layout).

    An attempt on ``grid0`` from ``u0``; where Newton fails (or a curve leaves its admissible
    range), the homotopy and an attempt on the uniform grid; where the estimates are too large,
    up to REGRADES attempts on regraded grids, then one on twice the steps (the last regraded
    grid, each step halved).  The outputs are the last attempt's (:func:`attempt_function`), then
    ``homotopy`` (1 if it ran), ``regrades`` (how many grids were regraded), ``steps`` (of the
    answering attempt) and ``attempts``.
    """
    attempt, layout = attempt_function(kind, steps)
    u0, grid0 = ca.MX.sym("u0", attempt.size1_in(0)), ca.MX.sym("grid0", 1, steps + 1)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    A, homotopy, regrades, double, keep, doubled = _until_doubled(kind, steps, False, u0, grid0, p, tol)
    A = ca.Function.conditional(f"{kind}_after_double_N{steps}", [keep], doubled)(double, A, p, tol)
    extra = _counts(steps, homotopy, regrades, double)
    layout = dict(layout)
    for i, name in enumerate(extra):
        layout[name] = (attempt.size1_out(0) + i, 1, (1,))
    fn = ca.Function(f"hoppercas_fast_sizing_{kind}_N{steps}", [u0, grid0, p, tol], [ca.vertcat(A, *extra.values())],
                     ["u0", "grid0", "p", "tol"], ["packed"])
    return fn, layout


# ---------------------------------------------------------------------------
# Orders k >= 2: the blocks of order k on top of the order-(k - 1) answer (docs/expansion.md)
# ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _chain_solve_from(kind: str, steps: int, limits: str, order: int, first: int, margins: bool = False,
                      refine: bool = False) -> ca.Function:
    """The blocks ``_chain(kind, order)[first:]`` on a grid of ``steps`` steps, the blocks before them
    given: (u0 (those blocks), grid, K (the given blocks' RK stage values), xa_known, xb_known, p) →
    (u, residual, iterations, nodes, stage values, dx/ds, r*[, margins of the last block's curves at
    its RK stages]) of those blocks (``first = 0``: the whole chain, K empty); ``refine``: u0 is the
    half-step solution (:data:`REFINE_STEP`)."""
    chain = _chain(kind, order)
    nk = stage(chain[first]).unknown.start
    solvers = [_solver_of(name, steps, _iterations(name, limits), margins, refine) for name in chain[first:]]
    u0 = ca.MX.sym("u0", sum(len(_shooting_unknowns(n)) for n in chain[first:]))
    p, grid = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("grid", 1, steps + 1)
    K0, xa0, xb0 = ca.MX.sym("K", nk, STAGES * steps), ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk)
    K, xa_known, xb_known = K0, xa0, xb0
    offset, outs = 0, {key: [] for key in ("u", "residual", "iterations", "nodes", "stages", "rates_ds")}
    for name, solver in zip(chain[first:], solvers):
        m = len(_shooting_unknowns(name))
        u, res, nodes, values, count, rates, free, *stage_margins = solver(u0[offset:offset + m], grid, K, xa_known,
                                                                           xb_known, p)
        offset += m
        for key, value in zip(("u", "residual", "iterations", "nodes", "stages", "rates_ds"),
                              (u, res, count, nodes, values, rates)):
            outs[key].append(value)
        K = _stack_rows(K, values)
        xa_known, xb_known = ca.vertcat(xa_known, nodes[:, 0]), ca.vertcat(xb_known, nodes[:, -1])
    return ca.Function(f"{kind}_chain_order{order}_from{first}_N{steps}_{limits}{'_m' if margins else ''}"
                       f"{'_r' if refine else ''}",
                       [u0, grid, K0, xa0, xb0, p],
                       [_stack_rows(*outs[key]) for key in outs] + [free] + stage_margins,
                       list(BLOCK_INPUTS),
                       list(outs) + ["free"] + (["margins"] if margins else []))


def _fields(kind: str, k: int) -> dict:
    """What the order-k chain holds below its curves (the fields an order-(k + 1) attempt reuses):
    ``blocks`` (its stages but the last), ``states``, ``unknowns`` and ``rows`` (boundary rows) of
    those blocks, and ``chain`` (all its stages).  Order 1's curves are those of orders 0 and 1."""
    chain = _chain(kind, k)
    blocks = chain[:-1]
    return {"chain": chain, "blocks": blocks, "states": sum(stage(n).n_unknown for n in blocks),
            "unknowns": sum(len(_shooting_unknowns(n)) for n in blocks),
            "rows": sum(stage(n).bc.size1_out(0) for n in blocks)}


def previous_attempt(kind: str, k: int, steps: int):
    """The attempt of order k − 1 whose fields an order-k attempt reuses (its :data:`FIELD_EXPORTS`
    exported): (Function, layout)."""
    return attempt_function(kind, steps, True) if k == 2 else attempt_function_order(kind, k - 1, steps, export=True)


@functools.lru_cache(maxsize=None)
def attempt_function_order(kind: str, k: int, steps: int, reuse: bool = False, export: bool = False):
    """One attempt at order k >= 2: the chain order0 → order1 → velocity1 → order2 → … → order{k} →
    sizing_order{k}_<kind> on ``grid`` and on every other node of it, the estimates of W/R_k and its
    curves, and the checks.

    (u0, grid, p, tol) → (packed column, layout); with ``reuse``, (u0, grid, p, tol, A) where A is the
    packed column of the order-(k − 1) attempt on ``grid`` (:func:`previous_attempt`): its fields
    (nodes and RK stages, fine and coarse) are used instead of being solved again (the same numbers:
    the same RK6 solution on the same grid), so only the order-k velocity, stress and curve blocks
    are solved.  With ``export`` the column ends with :data:`FIELD_EXPORTS` (the order-(k + 1)
    attempt reuses them).  The status (:data:`FAST_STATUS`) is checked in this order: the
    inherited fields (the blocks of order k − 1) not finite or not converged; |ψ⁰| ≥ 45° at a node or RK
    stage of the fine solve (VELOCITY_SINGULAR: the velocity equations are singular there, and with
    them every stress of order >= 2); the downstream curve (from the top, independent of r*_k) not
    admissible at a node or RK stage (BREAKDOWN); anything else not finite; a boundary residual
    above :data:`RESIDUAL_TOLERANCE`; an order-k curve not admissible at a node or RK stage;
    r*_k ≤ 0 or W/R_k ≤ 0; the estimate above ``rtol·|W/R_k| + atol``.
    """
    ADMISSIBLE_MARGIN = TOLERANCES["margin"]

    chain = _chain(kind, k)
    st = stage(chain[-1])
    inherited = _fields(kind, k - 1)
    first = len(inherited["blocks"])
    n_in, n_u_in, n_rows_in = inherited["states"], inherited["unknowns"], inherited["rows"]
    n_u = sum(len(_shooting_unknowns(n)) for n in chain)
    u0, grid = ca.MX.sym("u0", n_u), ca.MX.sym("grid", 1, steps + 1)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    coarse_grid = grid[:, ::2]
    inputs = [u0, grid, p, tol]
    if not reuse:
        empty, nothing = ca.MX(0, STAGES * steps), ca.MX(0, 1)
        u_fine, res_fine, it_fine, nodes, all_stages, rates_ds, r_fine, stage_margins = _chain_solve_from(
            kind, steps, "fine", k, 0, True)(u0, grid, empty, nothing, nothing, p)
        u_coarse, res_coarse, it_coarse, nodes_coarse, stages_coarse, _, r_coarse = _chain_solve_from(
            kind, steps // 2, "coarse", k, 0)(u_fine, coarse_grid, ca.MX(0, STAGES * steps // 2), nothing, nothing, p)
    else:
        given, given_layout = previous_attempt(kind, k, steps)
        A_in = ca.MX.sym("A", given.size1_out(0))
        inputs.append(A_in)

        def one(name):
            offset, size, shape = given_layout[name]
            value = A_in[offset:offset + size]
            return ca.reshape(value, shape[0], shape[1]) if len(shape) == 2 else value

        nodes1, stages1 = one("nodes")[:n_in, :], one(FIELD_EXPORTS[0])
        nodes1c, stages1c = one(FIELD_EXPORTS[1]), one(FIELD_EXPORTS[2])
        iterations1 = one("iterations")  # fine, then coarse, per block of the order-(k - 1) chain
        n_blocks_in = len(inherited["chain"])
        # The half-step solve first, from the start (the fine grid's iteration limits): it costs half as
        # much per Newton iteration, and the fine solve from its solution then needs one (ln r*_k of the
        # two grids differs by their discretisation errors).  Where it does not converge, the order of
        # before: the fine solve from the start, the half-step one from its solution.
        rest0 = u0[n_u_in:]
        coarse_args = [coarse_grid, stages1c, nodes1c[:, 0], nodes1c[:, -1], p]
        first_coarse = _chain_solve_from(kind, steps // 2, "fine", k, first)(rest0, *coarse_args)
        coarse_ok = ca.logic_and(_finite(first_coarse[0], first_coarse[1]),
                                 ca.mmax(ca.fabs(first_coarse[1])) <= RESIDUAL_TOLERANCE)
        fine_start = ca.vertcat(rest0[:-1], ca.if_else(coarse_ok, first_coarse[0][-1], rest0[-1]))
        u_rest, res_rest, it_rest, nodes_rest, stages_rest, rates_rest, r_fine, stage_margins = _chain_solve_from(
            kind, steps, "fine", k, first, True, True)(fine_start, grid, stages1, nodes1[:, 0], nodes1[:, -1], p)
        u_fine = ca.vertcat(one("u_fine")[:n_u_in], u_rest)
        res_fine = ca.vertcat(one("residual_fine")[:n_rows_in], res_rest)
        it_fine = ca.vertcat(iterations1[:first], it_rest)
        nodes, all_stages = _stack_rows(nodes1, nodes_rest), _stack_rows(stages1, stages_rest)
        rates_ds = _stack_rows(one("rates")[:n_in, :steps] * (2 * p[THETA_W]), rates_rest)
        again = _chain_solve_from(kind, steps // 2, "coarse", k, first)
        symbols = [ca.MX.sym(f"a{i}", again.sparsity_in(i)) for i in range(again.n_in())]
        previous = [ca.MX.sym(f"c{i}", again.sparsity_out(i)) for i in range(again.n_out())]
        keep_coarse = ca.Function(f"{kind}_keep_coarse_order{k}_N{steps}", symbols + previous, previous)
        redo_coarse = ca.Function(f"{kind}_coarse_from_fine_order{k}_N{steps}", symbols + previous, again(*symbols))
        coarse = ca.Function.conditional(f"{kind}_coarse_order{k}_N{steps}", [keep_coarse], redo_coarse)(
            ca.logic_not(coarse_ok), u_rest, *coarse_args, *first_coarse)
        uc_rest, resc_rest, itc_rest, nodesc_rest, stagesc_rest, _, r_coarse = coarse
        u_coarse = ca.vertcat(one("u_coarse")[:n_u_in], uc_rest)
        res_coarse = ca.vertcat(one("residual_coarse")[:n_rows_in], resc_rest)
        it_coarse = ca.vertcat(iterations1[n_blocks_in:n_blocks_in + first], itc_rest)
        nodes_coarse = _stack_rows(nodes1c, nodesc_rest)
        stages_coarse = _stack_rows(stages1c, stagesc_rest)
    wall = st.states.index(f"ln_r_down{k}")
    rows = {"downstream": wall, "upstream": st.states.index(f"ln_r_up{k}")}
    margins, min_margin = _margin_checks(st, nodes, stage_margins, p)
    node_estimate, local_error, rates = _attempt_checks(st, nodes, nodes_coarse, rates_ds, p)
    # The velocity equations divide by T⁰_θθ − p⁰ = σ⁰ sin δ cos 2ψ⁰: |ψ⁰| must stay below 45° at
    # every point the RK steps evaluate them at (the nodes and the stages of the fine solve).
    psi = st.states.index("psi0")
    max_abs_psi0 = ca.fmax(ca.mmax(ca.fabs(nodes[psi, :])), ca.mmax(ca.fabs(all_stages[psi, :])))
    theta_w, a = p[THETA_W], p[A_SCALE]
    R_fine, _, ratio_fine = equations.insert_geometry(r_fine, theta_w, a)
    ratio_coarse = equations.insert_geometry(r_coarse, theta_w, a)[2]
    estimate = ca.fabs(ratio_fine - ratio_coarse) / ESTIMATE_DIVISOR
    curve_estimate = ca.fmax(node_estimate[rows["downstream"]], node_estimate[rows["upstream"]])
    curve_estimate = curve_estimate * ca.fabs(ratio_fine * a / R_fine)
    # The downstream curve starts at the insert's top and does not depend on r*_k (an initial-value
    # problem, integrated once): where it leaves its admissible range, order k is undefined
    # whatever Newton on r*_k did, so this is checked before that Newton's convergence.
    downstream_margin = min_margin[st.margin_states.index(f"ln_r_down{k}")]
    # The inherited fields (the blocks of order k - 1), then the rest.
    inherited_residual = ca.fmax(ca.mmax(ca.fabs(res_fine[:n_rows_in])), ca.mmax(ca.fabs(res_coarse[:n_rows_in])))
    inherited_finite = _finite(u_fine[:n_u_in], u_coarse[:n_u_in], nodes[:n_in, :], nodes_coarse[:n_in, :],
                               all_stages[:n_in, :])
    finite = _finite(u_fine, u_coarse, nodes, nodes_coarse, min_margin, estimate, curve_estimate, r_fine)
    residual = ca.fmax(ca.mmax(ca.fabs(res_fine)), ca.mmax(ca.fabs(res_coarse)))
    bound = tol[0] * ca.fabs(ratio_fine) + tol[1]
    worst = ca.fmax(estimate, curve_estimate)
    status = ca.if_else(ca.logic_not(inherited_finite), NON_FINITE,
             ca.if_else(ca.logic_not(inherited_residual <= RESIDUAL_TOLERANCE), NOT_CONVERGED,
             ca.if_else(ca.logic_not(max_abs_psi0 < math.pi / 4), VELOCITY_SINGULAR,
             ca.if_else(downstream_margin <= ADMISSIBLE_MARGIN, BREAKDOWN,
             ca.if_else(ca.logic_not(finite), NON_FINITE,
             ca.if_else(ca.logic_not(residual <= RESIDUAL_TOLERANCE), NOT_CONVERGED,
             ca.if_else(ca.logic_not(ca.mmin(min_margin) > ADMISSIBLE_MARGIN), BREAKDOWN,
             ca.if_else(ca.logic_not(ca.fmin(r_fine, ratio_fine) > 0), NO_INSERT,
             ca.if_else(ca.logic_not(worst - bound <= 0), ESTIMATE, OK)))))))))
    outputs = {"status": status, "u_fine": u_fine, "u_coarse": u_coarse, "r_star_fine": r_fine,
               "r_star_coarse": r_coarse, "residual_fine": res_fine, "residual_coarse": res_coarse,
               "iterations": ca.vertcat(it_fine, it_coarse), "grid": grid.T, "nodes": nodes, "rates": rates,
               "margins": margins, "min_margin": min_margin, "max_abs_psi0": max_abs_psi0,
               "wall_coarse": nodes_coarse[wall, -1], "node_estimate": node_estimate, "local_error": local_error.T,
               "W_over_R_fine": ratio_fine, "W_over_R_coarse": ratio_coarse, "estimate": estimate,
               "curve_estimate": curve_estimate, "relative_estimate": worst / ca.fabs(ratio_fine),
               "r_star": r_fine, "r_wall": ca.exp(nodes[wall, -1]), "W_over_R": ratio_fine,
               "curves_r": ca.exp(nodes[[rows["downstream"], rows["upstream"]], :]), "residual": residual}
    if export:
        n_out = _fields(kind, k)["states"]
        outputs.update(dict(zip(FIELD_EXPORTS, (all_stages[:n_out, :], nodes_coarse[:n_out, :],
                                                stages_coarse[:n_out, :]))))
    packed, layout = _pack(outputs)
    fn = ca.Function(f"{kind}_attempt_order{k}_N{steps}{'_reuse' if reuse else ''}{'_x' if export else ''}",
                     inputs, [packed], ["u0", "grid", "p", "tol"] + (["A"] if reuse else []), ["packed"])
    return fn, layout


def attempt_function_order2(kind: str, steps: int, reuse: bool = False):
    """:func:`attempt_function_order` at order 2."""
    return attempt_function_order(kind, 2, steps, reuse)


def _default_unknowns(chain: tuple, p):
    """The shooting unknowns of ``chain`` from the boundary values alone (:func:`default_guess`, for any
    chain): ln σ⁰(θ1) = 0, the linear blocks' zero (one step solves them from any start), every
    upstream curve from one e-fold below the insert's top."""
    ln_top = ca.log(p[A_SCALE] / ca.sin(p[THETA_W]))
    return ca.vertcat(*[ln_top - 1 if state.startswith("ln_r_up") else 0
                        for name in chain for state in _shooting_unknowns(name)])


def _warm_ln_r(u_prev, warm, p, answered):
    """ln r*_k's start: a neighbour's (``warm[0]``), moved as far as ln r*_(k−1) moved from the
    neighbour's (``warm[1]``) to this answer's (the last entry of ``u_prev``): r*_k − r*_(k−1) is a
    correction, and changes less than either (not moved where either ln r*_(k−1) is not finite);
    where the neighbour's is NaN, this answer's ln r*_(k−1)."""
    shift = ca.if_else(ca.logic_and(answered, _finite(warm[1])), u_prev[-1] - warm[1], 0)
    return ca.if_else(_finite(warm[0]), warm[0] + shift, u_prev[-1])


def _fields_converged(column, table, n_rows):
    """1 where an attempt's exported fields (its first ``n_rows`` boundary rows, fine and coarse) are
    finite and converged: an attempt of the next order may reuse them."""
    residual = ca.fmax(ca.mmax(ca.fabs(_field(column, table, "residual_fine")[:n_rows])),
                       ca.mmax(ca.fabs(_field(column, table, "residual_coarse")[:n_rows])))
    finite = _finite(*[_field(column, table, name) for name in FIELD_EXPORTS])
    return ca.logic_and(finite, residual <= RESIDUAL_TOLERANCE)


def _order2_first_attempt(kind: str, steps: int, doubled: bool, export: bool = False) -> ca.Function:
    """Order 2's first attempt after the order-1 answer: (A1, [A1_doubled,] warm, p, tol) →
    (its column (:func:`attempt_function_order` at order 2, the ``steps`` layout), which).

    A1 is the order-1 answer's column (the layout of ``attempt_function(kind, steps, export=True)``);
    with ``doubled`` that answer was found on twice the steps, and A1_doubled is that attempt's own
    column.  ``warm`` = (ln r*₂, ln r*₁) of a neighbour (:func:`_warm_ln_r`; where there is no
    order-1 answer, one e-fold below the insert's top).

    ``which`` says what order 2 starts from, on the order-1 answer's grid: 0, the order-0/1 stress
    solved again (where the order-1 answer's is not converged); 1, the order-1 answer's stress,
    reused; 2 (only with ``doubled``), the stress of the attempt on twice the steps, reused: order 2
    then needs the steps as well, as its W/R₂ contains the order-0/1 stress.
    """
    attempt = attempt_function_order(kind, 2, steps, export=export)[0]
    first, first_layout = attempt_function(kind, steps, True)
    big_fn, big_layout = attempt_function(kind, 2 * steps, True)
    A1 = ca.MX.sym("A1", first.size1_out(0))
    big = ca.MX.sym("A1_doubled", big_fn.size1_out(0))
    warm = ca.MX.sym("warm", 2)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    n_rows = _fields(kind, 1)["rows"]

    u1 = _field(A1, first_layout, "u_fine")
    answered = _finite(u1)
    u1 = ca.if_else(answered, u1, default_guess(p))  # whose ln r* is one e-fold below the insert's top
    # Velocities and the order-2 stress are linear: any start (zero) is solved by one step.
    start = ca.vertcat(u1[:3], ca.MX.zeros(4), _warm_ln_r(u1, warm, p, answered))
    given = big if doubled else A1
    s_in, g_in, column = ca.MX.sym("u0", 8), ca.MX.sym("grid", 1, steps + 1), ca.MX.sym("A1", given.numel())
    p_in, tol_in = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    inputs = [s_in, g_in, p_in, tol_in, column]
    tag = f"{'_doubled' if doubled else ''}_N{steps}{'_x' if export else ''}"
    solve_all = ca.Function(f"{kind}_order2_first_solved{tag}", inputs, [attempt(s_in, g_in, p_in, tol_in)])
    if doubled:
        reused = _repacked_double(kind, steps, 2, export, reuse=True)(s_in, _field(column, big_layout, "grid").T,
                                                                      p_in, tol_in, column)
        which = 2 * _fields_converged(big, big_layout, n_rows)
    else:
        reused = attempt_function_order(kind, 2, steps, True, export)[0](s_in, g_in, p_in, tol_in, column)
        which = _fields_converged(A1, first_layout, n_rows)
    reuse = ca.Function(f"{kind}_order2_first_reused{tag}", inputs, [reused])
    A2 = ca.Function.conditional(f"{kind}_order2_first{tag}", [solve_all], reuse)(
        which > 0, start, _field(A1, first_layout, "grid").T, p, tol, given)
    return ca.Function(f"{kind}_order2_first_attempt{tag}", [A1] + ([big] if doubled else []) + [warm, p, tol],
                       [A2, which])


def _order_first_attempt(kind: str, k: int, steps: int, export: bool) -> ca.Function:
    """Order k's first attempt (k >= 3) after the order-(k − 1) answer: (A, warm, p, tol) → (its column
    (:func:`attempt_function_order`, the ``steps`` layout), which), on the grid of A, the order-(k − 1)
    answer's column (:func:`previous_attempt`'s layout).  ``which`` = 1 where order k reuses A's
    fields (they are finite and converged: not after an answer on twice the steps, whose RK stages
    are not those of ``steps``), 0 where it solves the whole chain again.  ``warm`` as in
    :func:`_warm_ln_r`."""
    attempt = attempt_function_order(kind, k, steps, export=export)[0]
    given, given_layout = previous_attempt(kind, k, steps)
    inherited = _fields(kind, k - 1)
    chain = _chain(kind, k)
    A = ca.MX.sym("A", given.size1_out(0))
    warm = ca.MX.sym("warm", 2)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    u_prev = _field(A, given_layout, "u_fine")
    answered = _finite(u_prev)
    u_prev = ca.if_else(answered, u_prev, _default_unknowns(inherited["chain"], p))
    n_linear = sum(len(_shooting_unknowns(n)) for n in chain[len(inherited["blocks"]):-1])
    start = ca.vertcat(u_prev[:inherited["unknowns"]], ca.MX.zeros(n_linear), _warm_ln_r(u_prev, warm, p, answered))
    s_in, g_in, column = ca.MX.sym("u0", start.numel()), ca.MX.sym("grid", 1, steps + 1), ca.MX.sym("A", A.numel())
    p_in, tol_in = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    inputs = [s_in, g_in, p_in, tol_in, column]
    tag = f"order{k}_N{steps}{'_x' if export else ''}"
    solve_all = ca.Function(f"{kind}_{tag}_first_solved", inputs, [attempt(s_in, g_in, p_in, tol_in)])
    reuse = ca.Function(f"{kind}_{tag}_first_reused", inputs,
                        [attempt_function_order(kind, k, steps, True, export)[0](s_in, g_in, p_in, tol_in, column)])
    which = _fields_converged(A, given_layout, inherited["rows"])
    A_k = ca.Function.conditional(f"{kind}_{tag}_first", [solve_all], reuse)(
        which > 0, start, _field(A, given_layout, "grid").T, p, tol, A)
    return ca.Function(f"{kind}_{tag}_first_attempt", [A, warm, p, tol], [A_k, which])


def _refined(kind: str, k: int, steps: int, export: bool, A, below, p, tol):
    """Order k's refinement after its first attempt A (k >= 2): where its estimate is too large, up to
    REGRADES attempts on regraded grids (none where the order-(k − 1) answer was found on twice the
    steps: order k will need them too) and then one on twice the steps, as at order 1.  ``below`` =
    (local errors of the orders below on their grid [steps // 2], that grid [steps + 1], whether
    order k − 1 was answered on twice the steps), from :func:`_errors_below`.  A grid regraded
    from the orders below equidistributes the local errors of every order's states (the lower
    orders' curves are not in the order-k attempt), so that a warm start from this answer meets
    every order's tolerance there and can reuse the fields.  Returns (A, regrades, double)."""
    below_errors, below_grid, prev_double = below
    attempt, layout = attempt_function_order(kind, k, steps, export=export)
    n_out = attempt.size1_out(0)
    x = "_x" if export else ""
    A_in, e_in = ca.MX.sym("A", n_out), ca.MX.sym("local_error_below", steps // 2)
    p_in, tol_in = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    args = [A_in, e_in, p_in, tol_in]
    keep = ca.Function(f"{kind}_keep_order{k}_N{steps}{x}", args, [A_in])
    regraded_grid = _regrade(steps)(_field(A_in, layout, "grid").T,
                                    ca.fmax(_field(A_in, layout, "local_error"), e_in).T)
    regraded = ca.Function(f"{kind}_regraded_attempt_order{k}_N{steps}{x}", args,
                           [attempt(_field(A_in, layout, "u_fine"), regraded_grid, p_in, tol_in)])
    after_regrade = ca.Function.conditional(f"{kind}_after_regrade_order{k}_N{steps}{x}", [keep], regraded)
    doubled = ca.Function(f"{kind}_doubled_attempt_order{k}_N{steps}{x}", args,
                          [_repacked_double(kind, steps, k, export)(_field(A_in, layout, "u_fine"),
                                                                    _halved(regraded_grid), p_in, tol_in)])
    after_double = ca.Function.conditional(f"{kind}_after_double_order{k}_N{steps}{x}", [keep], doubled)

    def previous_errors(A):
        # The lower orders' local errors where A is on their grid on `steps` (the regrade a warm start
        # can begin on; not after a doubled order k - 1), else none.
        same = ca.mmax(ca.fabs(_field(A, layout, "grid") - below_grid)) == 0
        return ca.if_else(ca.logic_and(same, ca.logic_not(prev_double)), below_errors, 0)

    regrades = ca.MX(0)
    for _ in range(REGRADES):
        needed = ca.logic_and(_field(A, layout, "status") == ESTIMATE, ca.logic_not(prev_double))
        A = after_regrade(needed, A, previous_errors(A), p, tol)
        regrades = regrades + needed
    double = _field(A, layout, "status") == ESTIMATE
    A = after_double(double, A, previous_errors(A), p, tol)
    return A, regrades, double


def _errors_below(A, layout, twice, below=None):
    """What :func:`_refined` takes of the orders up to the one answered in A (its column, ``layout``):
    (their local errors on A's grid, the larger of each interval's, finite or zero; A's grid;
    ``twice``: A was answered on twice the steps).  ``below``: the same of the orders under A's,
    merged where they are on A's grid (the orders below A that were not refined on a grid of A's own)."""
    errors, grid = _field(A, layout, "local_error"), _field(A, layout, "grid")
    errors = ca.if_else(_finite(errors), errors, 0)
    if below is not None:
        same = ca.mmax(ca.fabs(grid - below[1])) == 0
        errors = ca.if_else(ca.logic_and(same, ca.logic_not(below[2])), ca.fmax(errors, below[0]), errors)
    return errors, grid, twice


def order_prefix(k: int) -> str:
    """The prefix of order k's outputs (k >= 2) in the packed column of the fast path."""
    return f"order{k}_"


#: The outputs of an order-2 attempt, prefixed in the packed column of the order-2 Function.
ORDER2_PREFIX = order_prefix(2)


@functools.lru_cache(maxsize=None)
def _fast_path_orders(kind: str, steps: int, K: int):
    """Orders 0 … K (K >= 2) as one Function: (u0 [5 + K − 1], grid0, p, tol) → (packed, layout).

    The order-1 fast path (as :func:`fast_path_function`, with its fields exported) runs first,
    unchanged, on ``u0[:5]`` and ``grid0``: its outputs are the first entries of the packed column,
    in the order-1 layout, and equal the order-1 Function's.  Then, order after order, k = 2 … K: a
    first attempt on the order-(k − 1) answer's grid, reusing its fields where they converged
    (:func:`_order2_first_attempt` — within the order-1 path's last step, where the column of an
    attempt on twice the steps is at hand — and :func:`_order_first_attempt`), from the start
    ``u0[5 + k − 2]`` (a neighbour's ln r*_k; NaN: none) moved with ``u0[5 + k − 3]`` (its ln r*_(k−1));
    then its refinement (:func:`_refined`).  Order k's outputs are prefixed with
    :func:`order_prefix`, then ``regrades``, ``steps``, ``attempts``, ``reused_stress`` (so prefixed).
    There is no homotopy above order 1: the stress and velocity blocks are linear, and the curves
    start from the order below.
    """
    first, first_layout = attempt_function(kind, steps, True)
    public_layout = fast_path_function(kind, steps)[1]
    n_first = first.size1_out(0)
    u0, grid0 = ca.MX.sym("u0", 5 + K - 1), ca.MX.sym("grid0", 1, steps + 1)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)

    A1, homotopy, regrades1, double1, _, doubled1 = _until_doubled(kind, steps, True, u0[:5], grid0, p, tol)
    # The order-1 path's last step, and order 2's first attempt after it.
    export = K > 2
    A_in, warm = ca.MX.sym("A1", n_first), ca.MX.sym("warm", 2)
    p_in, tol_in = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    step_inputs = [A_in, warm, p_in, tol_in]
    x = "_x" if export else ""
    single = ca.Function(f"{kind}_order1_kept_order2_first_N{steps}{x}", step_inputs,
                         [A_in, *_order2_first_attempt(kind, steps, False, export).call(step_inputs)])
    A_small, A_big = doubled1.call([A_in, p_in, tol_in])
    twice = ca.Function(f"{kind}_order1_doubled_order2_first_N{steps}{x}", step_inputs,
                        [A_small, *_order2_first_attempt(kind, steps, True, export).call(
                            [A_small, A_big, warm, p_in, tol_in])])
    A1, A, which = ca.Function.conditional(f"{kind}_order1_last_order2_first_N{steps}{x}", [single], twice).call(
        [double1, A1, ca.vertcat(u0[5], u0[4]), p, tol])
    counts1 = _counts(steps, homotopy, regrades1, double1)
    # The order-1 part in the order-1 layout (without the exported fields: the caller has no use for them).
    n_attempt1 = first_layout[FIELD_EXPORTS[0]][0]
    n_public = public_layout["attempts"][0] + 1
    combined = dict(public_layout)
    parts = [A1[:n_attempt1], *counts1.values()]
    offset = n_public
    prev, below = A1, _errors_below(A1, first_layout, double1)
    for k in range(2, K + 1):
        export = k < K
        layout = attempt_function_order(kind, k, steps, export=export)[1]
        if k > 2:
            A, which = _order_first_attempt(kind, k, steps, export)(prev, ca.vertcat(u0[5 + k - 2], u0[5 + k - 3]),
                                                                    p, tol)
        A, regrades, double = _refined(kind, k, steps, export, A, below, p, tol)
        # After a first attempt on twice the steps (which == 2), a "double" is a regrade on them: counted
        # as a refinement, the steps those of the answering attempt either way.
        twice = ca.logic_or(which == 2, double)
        extra = {"regrades": regrades + double, "steps": steps * (1 + twice), "attempts": 1 + regrades + double,
                 "reused_stress": ca.logic_and(which > 0, regrades + double == 0)}
        prefix = order_prefix(k)
        for name, (at, size, shape) in layout.items():
            combined[prefix + name] = (offset + at, size, shape)
        offset += A.numel()
        for name in extra:
            combined[prefix + name] = (offset, 1, (1,))
            offset += 1
        parts += [A, *extra.values()]
        prev, below = A, _errors_below(A, layout, twice, below)
    packed = ca.vertcat(*parts)
    fn = ca.Function(f"hoppercas_fast_sizing_{kind}_N{steps}_order{K}", [u0, grid0, p, tol], [packed],
                     ["u0", "grid0", "p", "tol"], ["packed"])
    return fn, combined


#: Orders 0 and 1 not answered (read-only: outcomes share it).
NAN2 = np.full(2, math.nan)
NAN2.flags.writeable = False

#: The outputs :meth:`FastSizing._outcome` (and :func:`_reason`) read, of every order.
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
    the fifth, its ln r*₁, or NaN; see :func:`_order2_first_attempt`) also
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
            return self._out.copy()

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
        chain = _chain(kind, k)
        out[k] = {"stage_names": chain, "unknown_names": _unknown_names(chain), "state_names": stage(chain[-1]).states}
    return out


_CACHE: dict = {}


def fast_sizing_function(kind: str = "stress", steps: int = DEFAULT_STEPS, compiled="auto",
                         order: int = 1) -> FastSizingFunction:
    """The fast path for ``kind`` characteristics on ``steps`` RK6 steps, orders 0..``order`` (1 …
    :data:`MAX_FAST_ORDER`), built once per setting."""
    _validate_steps(steps)
    if compiled not in (True, False, "auto"):
        raise ValueError(f"compiled must be one of (True, False, 'auto'), got {compiled!r}")
    _validate_order(order)
    sizing_stage_name(kind)
    key = (kind, steps, compiled, order)
    if key in _CACHE:
        return _CACHE[key]
    t0 = time.perf_counter()
    built = {}

    def build():
        # The graph and everything FastSizingFunction reads besides it: stored beside the compiled
        # library (hoppercas.codegen.cache.keyed_library), so a process with a warm cache builds no graph.
        fn, layout = fast_path_function(kind, steps) if order == 1 else _fast_path_orders(kind, steps, order)
        chain = stages_for(sizing_stage_name(kind, 1, monolithic=False))
        names = _unknown_names(chain) + tuple(f"ln_r_up{k}_theta1" for k in range(2, order + 1))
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
            (fn,), meta, is_compiled = lib.functions.values(), lib.metadata, True
    if fn is None:  # CasADi's VM (no compiler, or compiled=False)
        meta = build()[1]
        fn = built["function"]
    layout = {name: (offset, size, tuple(shape)) for name, (offset, size, shape) in meta["layout"].items()}
    result = FastSizingFunction(fn, layout, kind, tuple(meta["stage_names"]), tuple(meta["unknown_names"]), steps,
                                is_compiled, error, time.perf_counter() - t0, order, state_names=meta["state_names"],
                                higher={int(k): entry for k, entry in meta["higher"].items()})
    _CACHE[key] = result
    return result


def _validate_order(order):
    if isinstance(order, bool) or not isinstance(order, int) or order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")


def _validate_steps(steps):
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 8 or steps % 2:
        raise ValueError(f"steps must be an even integer >= 8, got {steps!r}")


# ---------------------------------------------------------------------------
# The Python face: one method, one frozen outcome
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class OrderOutcome:
    """The part of order k >= 2 of a :class:`FastOutcome` (``FastSizing(..., order=K)``, k <= K): its own status.

    Order k can be undefined where the orders below are answered (its curves break down, or |ψ⁰|
    reaches 45° and the velocities it needs are singular); it is then reported here, and the
    outcome's ``status`` (orders 0 and 1) is not affected.

    Attributes
    ----------
    order : int
        k.
    status : int
        :data:`FAST_STATUS` code of order k; 0 = W/R_k accepted; VELOCITY_SINGULAR (6) = undefined
        because |ψ⁰| ≥ 45° somewhere; BREAKDOWN / NO_INSERT = undefined by its curves.
    reason : str
    r_star, r_wall, W_over_R : float
        NaN unless ``status == 0``.
    estimate, relative_estimate : float
        Error estimate of W/R_k (the larger of the W/R_k and the curves' estimates, in W/R) and over |W/R_k|.
    unknowns : (n_u,) ndarray
        The order-k chain's shooting unknowns (``unknown_names``) of the answering attempt.
    grid, theta : (steps + 1,) ndarray
        s and θ (radians) of its nodes (the order-(k − 1) answer's grid unless order k refined it).
    nodes, rates : (n_states, steps + 1) ndarray
        States (``state_names``: the fields of orders 0..k, the order-k curves) and d/dθ at the nodes.
    curves_r : (2, steps + 1) ndarray
        r of the order-k downstream and upstream curves.
    iterations : dict
    steps, regrades, attempts : int
        RK6 steps of the answering order-k attempt, refinements and attempts at order k.
    residual : float
        The largest boundary residual of the order-k chain.
    min_margin : (2,) ndarray
        Smallest admissibility margin of each order-k curve over every node and RK stage.
    max_abs_psi0 : float
        max |ψ⁰| (radians) over the nodes and RK stages: < π/4 is required.
    reused_stress : bool
        True where the answering order-k attempt reused the fields of the order-(k − 1) answer (on
        its grid, or at order 2 on its grid of twice the steps); False where it solved them again.
    """

    status: int
    reason: str
    r_star: float
    r_wall: float
    W_over_R: float
    estimate: float
    relative_estimate: float
    unknowns: np.ndarray = field(repr=False)
    grid: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    nodes: np.ndarray = field(repr=False)
    rates: np.ndarray = field(repr=False)
    curves_r: np.ndarray = field(repr=False)
    iterations: dict = field(repr=False)
    steps: int = 0
    regrades: int = 0
    attempts: int = 1
    residual: float = math.nan
    min_margin: np.ndarray = field(default=None, repr=False)
    max_abs_psi0: float = math.nan
    reused_stress: bool = False
    state_names: tuple = field(default=(), repr=False)
    stage_names: tuple = field(default=(), repr=False)
    unknown_names: tuple = field(default=(), repr=False)
    order: int = 2

    @property
    def success(self) -> bool:
        return self.status == OK

    @property
    def status_name(self) -> str:
        return status_name(self.status)


#: The former name of :class:`OrderOutcome` (order 2 only).
OrderTwoOutcome = OrderOutcome


@dataclass(frozen=True)
class FastOutcome:
    """What one call of the fast path gives: a status and, where it is 0, the numbers.

    Attributes
    ----------
    status : int
        :data:`FAST_STATUS` code of orders 0 and 1; 0 = answer accepted.
    reason : str
        In words: what was accepted, or why not.
    r_star, r_wall, W_over_R : (order + 1,) ndarray
        Per order 0 … ``order``; orders 0 and 1 NaN unless ``status == 0``, order k >= 2 NaN unless
        ``higher[k - 2].status == 0``.
    estimates : (order + 1,) ndarray
        Error estimate of W/R per order (the larger of the W/R and the curves' estimates, in W/R).
    relative_estimates : (order + 1,) ndarray
        ``estimates / |W/R|``, what ``rtol`` is compared with.
    unknowns : (5,) ndarray
        The shooting unknowns of orders 0/1 of the answering attempt (``unknown_names[:5]``): a warm start.
    grid : (steps + 1,) ndarray
        s of the nodes of the answering attempt (θ = −θW + 2θW s); with ``unknowns`` a warm start.
    theta : (steps + 1,) ndarray
        The nodes in radians.
    nodes, rates : (8, steps + 1) ndarray
        States (``state_names``) and dstate/dθ at the nodes, for a FieldSolution.
    curves_r : (4, steps + 1) ndarray
        r of the curves in :data:`CURVE_KEYS` order.
    iterations : dict
        Newton iterations per grid and block, of the answering attempt.
    steps : int
        RK6 steps of the answering attempt (its error estimate solved again on half as many).
    homotopy : bool
        True if the homotopy in wall friction ran.
    regrades : int
        How many refinements ran (regraded grids, the last on twice the steps).
    attempts : int
    residual : float
        The largest boundary residual.
    min_margin : (4,) ndarray
        The smallest admissibility margin of each curve over every node and RK stage.
    boundary_residuals : (10,) ndarray
    order : int
        The highest order asked for (1 … :data:`MAX_FAST_ORDER`).
    higher : tuple of OrderOutcome
        Orders 2 … ``order``, each with its own status and reason (empty at order 1).
    """

    status: int
    reason: str
    r_star: np.ndarray = field(repr=False)
    r_wall: np.ndarray = field(repr=False)
    W_over_R: np.ndarray
    estimates: np.ndarray
    relative_estimates: np.ndarray
    unknowns: np.ndarray = field(repr=False)
    grid: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    nodes: np.ndarray = field(repr=False)
    rates: np.ndarray = field(repr=False)
    curves_r: np.ndarray = field(repr=False)
    iterations: dict = field(repr=False)
    steps: int = 0
    homotopy: bool = False
    regrades: int = 0
    attempts: int = 1
    residual: float = math.nan
    min_margin: np.ndarray = field(default=None, repr=False)
    boundary_residuals: np.ndarray = field(default=None, repr=False)
    kind: str = "stress"
    state_names: tuple = field(default=(), repr=False)
    stage_names: tuple = field(default=(), repr=False)
    unknown_names: tuple = field(default=(), repr=False)
    order: int = 1
    higher: tuple = ()

    @property
    def success(self) -> bool:
        """Orders 0 and 1 answered (each higher order has its own: ``higher[k - 2].success``)."""
        return self.status == OK

    @property
    def status_name(self) -> str:
        return status_name(self.status)

    @property
    def order2(self) -> OrderOutcome | None:
        """The order-2 part (None below order 2)."""
        return self.higher[0] if self.higher else None

    def at_order(self, k: int) -> OrderOutcome:
        """The part of order k (2 … ``order``)."""
        if isinstance(k, bool) or not isinstance(k, int) or not 2 <= k <= self.order:
            raise ValueError(f"k must be an integer in [2, {self.order}], got {k!r}")
        return self.higher[k - 2]

    @property
    def status_by_order(self) -> tuple:
        """:data:`FAST_STATUS` code per order 0 … ``order`` (orders 0 and 1 share one)."""
        return (self.status, self.status) + tuple(part.status for part in self.higher)

    @property
    def reason_by_order(self) -> tuple:
        return (self.reason, self.reason) + tuple(part.reason for part in self.higher)

    def curves(self) -> dict:
        """(order, "downstream"|"upstream") → (θ in degrees, r) of the curves (four, and two per order above 1)."""
        theta_deg = np.degrees(self.theta)
        curves = {key: (theta_deg, self.curves_r[i]) for i, key in enumerate(CURVE_KEYS)}
        for part in self.higher:
            theta_k = np.degrees(part.theta)
            curves.update({(part.order, family): (theta_k, part.curves_r[i])
                           for i, family in enumerate(("downstream", "upstream"))})
        return curves


class FastSizing:
    """The fast path of insert sizing: one compiled call → :class:`FastOutcome`.

    Parameters
    ----------
    kind : {"stress", "velocity"}
        The characteristics.
    settings : FixedStepShooting, optional
        Steps, tolerances, compilation (default: ``FixedStepShooting()``, 48 steps, rtol 1e-8,
        atol 1e-12).
    order : int
        The highest order of the expansion sized, 1 … :data:`MAX_FAST_ORDER`: 1 (orders 0 and 1,
        the default), K >= 2 also the sizes of orders 2 … K, each with its own status in
        ``FastOutcome.higher`` (docs/expansion.md, "The fast path above order 1").  Orders 0 and 1
        are the same numbers at every K from the same start and grid; a warm start from an
        outcome of order >= 2 begins on its order-2 grid (see :meth:`solve`), so along a sweep they
        can differ within their estimates.

    Examples
    --------
    >>> from hoppercas import Material, Hopper
    >>> from hoppercas.model.parameters import parameter_vector
    >>> fast = FastSizing("stress")
    >>> out = fast.solve(parameter_vector(Material(40, wall_friction=23), Hopper(35)))
    >>> out.status, out.status_name
    (0, 'OK')
    """

    def __init__(self, kind: str = "stress", settings: FixedStepShooting | None = None, order: int = 1):
        if settings is None:
            settings = FixedStepShooting()
        if not isinstance(settings, FixedStepShooting):
            raise ValueError(f"settings must be a FixedStepShooting or None, got {type(settings).__name__}")
        _validate_order(order)
        self.kind, self.settings, self.order = kind, settings, order
        self.function = fast_sizing_function(kind, settings.steps, settings.compiled, order)
        self.state_names = (self.function.state_names if self.function.state_names is not None
                            else stage(self.function.stage_names[-1]).states)
        self._keys = {k: _order_keys(k) for k in self.function.higher}

    @property
    def compiled(self) -> bool:
        return self.function.compiled

    @property
    def steps(self) -> int:
        return self.settings.steps

    def solve(self, p, guess=None) -> FastOutcome:
        """Size the insert for the parameter vector ``p`` (5,), from ``guess``.

        Parameters
        ----------
        p : array_like (5,)
            (δ, μ_insert, μ_hopper, θW, a), radians and coefficients
            (:func:`hoppercas.model.parameters.parameter_vector`).
        guess : FastOutcome or array_like or None
            A neighbouring outcome (its unknowns and grid; above order 1 also its ln r*_k, and the
            grid of its highest order answered on as many steps instead), the shooting unknowns
            alone (5, or 5 + order − 1: the ones after the fifth a neighbour's ln r*_k, which move
            with ln r*_(k−1) to this answer's), or None (the boundary-value guess; above order 1,
            r*_k starts from the answer of order k − 1).
        """
        p = np.asarray(p, dtype=float).ravel()
        if p.size != N_PARAMETERS or not np.isfinite(p).all():
            raise ValueError(f"p must hold {N_PARAMETERS} finite numbers {equations.PARAMETER_NAMES}, got {p!r}")
        grid = None
        n_u = len(self.function.unknown_names)
        if guess is None:
            u0 = self.function.default_guess(p)
        elif isinstance(guess, FastOutcome):
            u0 = guess.unknowns
            if guess.grid.size == self.steps + 1 and np.isfinite(guess.grid).all():
                grid = guess.grid
            if self.order >= 2:
                starts = [part.unknowns[-1] if part.success else math.nan for part in guess.higher]
                starts += [math.nan] * (self.order - 1 - len(starts))
                u0 = np.concatenate((u0, starts[:self.order - 1]))
                # Order 1 starts on the grid of the highest order answered on as many steps: where an
                # order refined the grid of the orders below, its regrade balanced every order's local
                # errors, and each order can then reuse the fields of the order below.
                for part in guess.higher[:self.order - 1]:
                    if part.success and part.steps == self.steps and part.grid.size == self.steps + 1:
                        grid = part.grid
        else:
            u0 = np.asarray(guess, dtype=float).ravel()
            if self.order >= 2 and u0.size == 5:
                u0 = np.append(u0, np.full(self.order - 1, math.nan))
            if u0.size != n_u:
                raise ValueError(f"guess must be a FastOutcome or {n_u} unknowns "
                                 f"{self.function.unknown_names}, got {u0.size} values")
        rtol, atol = self.settings.tolerances
        return self._outcome(self.function.outcome_values(u0, p, rtol, atol, grid), p, rtol, atol)

    def _outcome(self, out, p, rtol, atol) -> FastOutcome:
        """The outcome from the outputs of :meth:`FastSizingFunction.outcome_values` (one-entry ones as floats)."""
        status, steps, regrades = int(out["status"]), int(out["steps"]), int(out["regrades"])
        estimates = np.maximum(out["estimate"], out["curve_estimate"])
        relative = out["relative_estimate"]
        reason = _reason(status, out, "", rtol, atol, steps, regrades)
        if out["homotopy"]:
            reason += " (after the homotopy in wall friction)"
        ok = status == OK
        theta = -p[THETA_W] + 2 * p[THETA_W] * out["grid"]
        r_star, r_wall = (out["r_star"], out["r_wall"]) if ok else (NAN2, NAN2)
        W_over_R = out["W_over_R"] if ok else NAN2
        higher = ()
        if self.order >= 2:
            higher, below = [], theta
            for k in range(2, self.order + 1):
                part = self._order_k(k, out, p, rtol, atol, below)
                higher.append(part)
                below = part.theta
            higher = tuple(higher)
            by_order = np.empty((5, self.order + 1))
            by_order[:, :2] = r_star, r_wall, W_over_R, estimates, relative
            for part in higher:
                by_order[:, part.order] = (part.r_star, part.r_wall, part.W_over_R, part.estimate,
                                           part.relative_estimate)
            r_star, r_wall, W_over_R, estimates, relative = by_order
        fn = self.function
        return FastOutcome(
            status=status, reason=reason, r_star=r_star, r_wall=r_wall,
            W_over_R=W_over_R, estimates=estimates, relative_estimates=relative,
            unknowns=out["u_fine"], grid=out["grid"], theta=theta, nodes=out["nodes"], rates=out["rates"],
            curves_r=out["curves_r"], iterations=dict(zip(fn.iteration_names, out["iterations"].astype(int).tolist())),
            steps=steps, homotopy=bool(out["homotopy"]), regrades=regrades, attempts=int(out["attempts"]),
            residual=out["residual"], min_margin=out["min_margin"], boundary_residuals=out["residual_fine"],
            kind=self.kind, state_names=self.state_names, stage_names=fn.stage_names,
            unknown_names=fn.unknown_names, order=self.order, higher=higher)

    def _order_k(self, k, out, p, rtol, atol, theta_below) -> OrderOutcome:
        """The part of order k; ``theta_below`` the order-(k − 1) answer's nodes (radians), order k's
        where it reused those fields."""
        (status, steps, regrades, attempts, r_star, r_wall, W_over_R, estimate, curve_estimate, relative, unknowns,
         grid, nodes, rates, curves_r, iterations, residual, min_margin, max_abs_psi0, reused) = map(
            out.__getitem__, self._keys[k])
        status, steps, regrades, reused = int(status), int(steps), int(regrades), bool(reused)
        reason = _reason(status, out, order_prefix(k), rtol, atol, steps, regrades, order=k)
        ok = status == OK
        names = self.function.higher[k]
        return OrderOutcome(
            status=status, reason=reason, r_star=r_star if ok else math.nan, r_wall=r_wall if ok else math.nan,
            W_over_R=W_over_R if ok else math.nan, estimate=max(estimate, curve_estimate), relative_estimate=relative,
            unknowns=unknowns, grid=grid,
            theta=theta_below.copy() if reused else -p[THETA_W] + 2 * p[THETA_W] * grid,
            nodes=nodes, rates=rates, curves_r=curves_r,
            iterations=dict(zip(names["iteration_names"], iterations.astype(int).tolist())),
            steps=steps, regrades=regrades, attempts=int(attempts), residual=residual, min_margin=min_margin,
            max_abs_psi0=max_abs_psi0, reused_stress=reused, state_names=names["state_names"],
            stage_names=names["stage_names"], unknown_names=names["unknown_names"], order=k)


def _order_keys(k: int) -> tuple:
    """The outputs :meth:`FastSizing._order_k` reads for order k, in its order."""
    return tuple(order_prefix(k) + name for name in (
        "status", "steps", "regrades", "attempts", "r_star", "r_wall", "W_over_R", "estimate", "curve_estimate",
        "relative_estimate", "u_fine", "grid", "nodes", "rates", "curves_r", "iterations", "residual", "min_margin",
        "max_abs_psi0", "reused_stress"))


def _reason(status, out, prefix, rtol, atol, steps, regrades, order=None) -> str:
    """The reason of a status in words, from the outputs ``prefix + name`` of one order's attempt (a
    float where the output has one entry, :meth:`FastSizingFunction.outcome_values`)."""
    def get(name):
        return out[prefix + name]

    relative = get("relative_estimate")
    relative = relative if isinstance(relative, float) else float(relative.max())
    where = "" if order is None else f"order {order}: "
    if status == OK:
        return (f"{where}converged; curves admissible; fast path: {steps} RK6 steps, estimated W/R error "
                f"{relative:.2g} relative")
    if status == ESTIMATE:
        return (f"{where}error estimate {relative:.3g} x |W/R| > rtol {rtol:g} (atol {atol:g}) on "
                f"{steps} RK6 steps, after {regrades} refinements")
    if status == NOT_CONVERGED:
        return (f"{where}Newton did not converge: boundary residual {get('residual'):.3g} > "
                f"{RESIDUAL_TOLERANCE:g}")
    if status == BREAKDOWN:
        which = ("a downstream characteristic (from the insert's top)" if prefix + "downstream_breakdown" in out
                 and get("downstream_breakdown") else "a characteristic")
        return f"{where}{which} leaves its admissible range (margin {float(np.min(get('min_margin'))):.3g})"
    if status == NO_INSERT:
        return f"{where}no admissible insert: r* = {get('r_star_fine')}, W/R = {get('W_over_R_fine')}"
    if status == VELOCITY_SINGULAR:
        return (f"{where}undefined: |psi0| reaches {math.degrees(get('max_abs_psi0')):.4g} deg >= 45 deg "
                f"in the gap, where the velocity equations (3.12)-(3.14) are singular (a stagnant zone); the "
                f"order-{order} stress needs the velocities of the orders below")
    return where + FAST_STATUS[NON_FINITE][1]


