"""Block-by-block shooting with fixed-step RK4, compiled to C: the fast path of insert sizing.

The sizing system is block-triangular (:mod:`hoppercas.model.stages`): order-0 stress, then
order-1 stress, then the characteristics.  The stages of an RK4 step of a block-triangular
system are block-triangular too, so the RK4 solution of the whole system is computed block by
block, each block integrated with the RK4 stage values of the blocks before it as inputs.
That is exactly the discretisation of the multiple-shooting NLP on the same steps, at a
fraction of the work: no block re-integrates the ones before it, and states that neither
depend on the unknowns nor couple to those that do (the downstream curves) are integrated once.
What the steps need that depends only on known quantities (sin θ, the known blocks' stresses,
tan ε, ...) is computed once per block solve (``casadi.extract_parametric``), not once per
Newton iteration.

Newton's method iterates on the shooting unknowns of each block (:data:`SHOOTING_UNKNOWNS`);
every other initial value and free scalar (r*) follows from a boundary condition at θ1 that is
affine in it, solved symbolically from ``Stage.bc``, so only the conditions at θ2 are left — the
paper's shooting method.  The Jacobian is that of the discrete map (the RK4 steps
differentiated in SX).  A block stops iterating once its Newton step is below
:data:`STEP_TOLERANCE` (a CasADi conditional, so the remaining iterations cost nothing); the
returned residuals of every boundary row say whether it converged.

Error estimates and extrapolation: the whole solve is repeated on half the steps, from the fine
solution.  RK4's global error is C h⁴ + O(h⁵), so for any output y, ``(y_N − y_{N/2}) / 15``
estimates the fine solution's error, and ``y_N + (y_N − y_{N/2}) / 15`` (Richardson
extrapolation) is returned for r* and r_w.  Two estimates are returned in units of W/R: of W/R
itself, and of the curves (their largest discrepancy anywhere, which the two curves' errors
cannot cancel in, unlike W/R's); docs/sizing.md shows why the second is needed.
:class:`FixedStepShooting` accepts a solve only where both are below its tolerance.

Both solves, all Newton iterations, the dense output, the curves' margins (at every node and RK4
stage) and the estimates are one CasADi Function, compiled once through :mod:`hoppercas.codegen.cache`
(or evaluated in CasADi's VM without a compiler) and called through CasADi's buffer interface.
The RK4 steps are ``mapaccum`` loops, so the C code is small and compiles in seconds.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.stages import N_PARAMETERS, sizing_stage_name, stage, stages_for

__all__ = ["FixedStepShooting", "FastSizingFunction", "fast_sizing_function", "default_guess", "SHOOTING_UNKNOWNS",
           "CURVE_KEYS", "STEP_TOLERANCE", "RESIDUAL_TOLERANCE", "MAX_ITERATIONS"]

#: A block stops iterating after a Newton step of max-norm at most this (relative to max(1, |u|)):
#: Newton's convergence is quadratic, so what is left after such a step is of the order of its
#: square; the residuals returned (:data:`RESIDUAL_TOLERANCE`) say whether that was so.
STEP_TOLERANCE = 1e-6
#: The boundary residuals of every block must end below this, else the solve has not converged.
RESIDUAL_TOLERANCE = 1e-10
#: Newton iterations allowed per block on the fine grid and on the coarse one.  Order 1 is
#: linear: one step solves it.  The others converge in 3–4 steps from a neighbouring design
#: and in 4–7 from the default guess; the coarse solve starts from the fine solution, which is
#: within the discretisation error (about 1e-8) of its own, so one step is all it needs.
MAX_ITERATIONS = {"fine": {"order0": 10, "order1": 1, "sizing": 10},
                  "coarse": {"order0": 3, "order1": 1, "sizing": 3}}


@dataclass(frozen=True)
class FixedStepShooting:
    """Settings of the fast path: block-by-block shooting on ``steps`` RK4 steps, extrapolated.

    Parameters
    ----------
    steps : int
        RK4 steps on the fine grid (even, >= 8); the error estimate solves again on ``steps // 2``.
    refine_steps : int or None
        Where only the error estimate rejects the solve, try once more on this many steps
        (even, > ``steps``), from the rejected solution.  The estimate falls as steps⁻⁴.
    tolerance : float
        Largest accepted error estimate, of W/R and of the curves in units of W/R (either order),
        see the module docstring.
    compiled : {True, False, "auto"}
        Compile to C (True: required; "auto": if a compiler is found).
    """

    steps: int = 80
    refine_steps: int | None = None
    tolerance: float = 1e-8
    compiled: object = "auto"

    def __post_init__(self):
        for name in ("steps", "refine_steps"):
            value = getattr(self, name)
            if value is None and name == "refine_steps":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 8 or value % 2:
                raise ValueError(f"{name} must be an even integer >= 8, got {value!r}")
        if self.refine_steps is not None and self.refine_steps <= self.steps:
            raise ValueError(f"refine_steps must exceed steps ({self.steps}), got {self.refine_steps}")
        if not (isinstance(self.tolerance, (int, float)) and math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"tolerance must be a finite number > 0, got {self.tolerance!r}")
        if self.compiled not in (True, False, "auto"):
            raise ValueError(f"compiled must be one of (True, False, 'auto'), got {self.compiled!r}")

    def describe(self) -> str:
        refine = f", refined to {self.refine_steps}" if self.refine_steps else ""
        return f"fixed-step RK4 shooting, {self.steps} steps{refine}, estimate tolerance {self.tolerance:g} (relative)"


# ---------------------------------------------------------------------------
# One block: RK4 steps with the known blocks' stage values as inputs
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class _Block:
    name: str                 # the stage it belongs to
    own: tuple                # the stage's states integrated here (indices into Stage.states)
    known: tuple              # the states its equations need: RK4 stage values given as inputs
    parametric: ca.Function   # map: (s, K, p) → q, what the steps need that does not depend on x
    nominal: ca.Function      # mapaccum: (x, q, s, K, p) → (x after each step, stage values, dx/ds at each start)
    sensitivity: ca.Function | None  # mapaccum: (x, S, q, s, K, p) → (x, S after each step); None for an IVP


def _block(name: str, steps: int, own: tuple, known: tuple, n_unknowns: int) -> _Block:
    """RK4 on ``steps`` steps of the states ``own`` of stage ``name``, the ``known`` ones' stage values as inputs.

    The equations of ``own`` must not involve states outside ``own`` and ``known``.
    """
    st = stage(name)
    n, h = len(own), 1.0 / steps
    x, s, p = ca.SX.sym("x", n), ca.SX.sym("s"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", len(known), 4)  # the known states at the four RK4 stages of this step

    def f(i, c, y):
        full = [ca.SX(0)] * st.n_states  # states neither own nor known do not enter (see _split)
        for row, j in enumerate(known):
            full[j] = K[row, i]
        for row, j in enumerate(own):
            full[j] = y[row]
        return st.rhs(s + c * h, ca.vertcat(*full), p)[list(own)]

    k1 = f(0, 0.0, x)
    X2 = x + h / 2 * k1
    k2 = f(1, 0.5, X2)
    X3 = x + h / 2 * k2
    k3 = f(2, 0.5, X3)
    X4 = x + h * k3
    k4 = f(3, 1.0, X4)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    tag = f"{name}_{'_'.join(st.states[i] for i in own)}"
    outputs = [x_next, ca.horzcat(x, X2, X3, X4), k1]
    if n_unknowns:
        # The derivative of the discrete step (not of the ODE): Newton then solves the RK4 equations
        # exactly.  Forward directional derivatives, or the Jacobian (its structural zeros: the
        # curves do not couple) times S, whichever takes fewer operations.
        S = ca.SX.sym("S", n, n_unknowns)
        tangent = min((ca.jtimes(x_next, x, S), ca.mtimes(ca.jacobian(x_next, x), S)),
                      key=lambda e: ca.Function("count", [x, S, s, K, p], [e]).n_instructions())
        outputs.append(tangent)
    # Everything that depends on s, K and p only (sin θ, the known blocks' stresses, tan ε, ...)
    # is computed once per solve of the block, not once per Newton iteration: q.
    flat, q, q_exprs = ca.extract_parametric(ca.vertcat(*[ca.vec(o) for o in outputs]),
                                             ca.vertcat(s, ca.vec(K), p))
    q = ca.vertcat(*q) if q else ca.SX(0, 1)
    parts, offset = [], 0
    for o in outputs:
        parts.append(ca.reshape(flat[offset:offset + o.numel()], o.shape))
        offset += o.numel()
    parametric = ca.Function(f"{tag}_parametric", [s, K, p], [ca.cse(ca.vertcat(*q_exprs)) if q_exprs else ca.SX(0, 1)])
    step = ca.Function(f"{tag}_rk4", [x, q, s, K, p], parts[:3])
    sensitivity = None
    if n_unknowns:
        step_s = ca.Function(f"{tag}_rk4_sens", [x, S, q, s, K, p], [parts[0], parts[3]])
        sensitivity = step_s.mapaccum(f"{tag}_rk4_sens_N{steps}", steps, 2)
    return _Block(name=name, own=own, known=known, parametric=parametric.map(steps),
                  nominal=step.mapaccum(f"{tag}_rk4_N{steps}", steps, 1), sensitivity=sensitivity)


#: The shooting unknowns of each block: the initial values Newton iterates on.  Every other
#: initial value and free scalar follows from the block's boundary conditions at θ1, each of
#: which is affine in one of them (ψ⁰(θ1) = −ψ_w; ln r_down(θ1) = ln r_top; r* = exp(ln r_up(θ1))),
#: so Newton solves only the conditions at θ2 — the paper's shooting formulation.  σ⁰(θ1) > 0 is
#: iterated on as its logarithm.  Order 1 keeps both initial values unknown: solving its θ1
#: condition for z(θ1) divides by 1 + μ sin 2ψ⁰(θ1)/sin δ, which vanishes where ψ_w = 45°.
SHOOTING_UNKNOWNS = {"order0": ("sigma0",), "order1": ("w", "z"), "sizing": ("ln_r_up0", "ln_r_up1")}
_LOGARITHMIC = ("sigma0",)


def _shooting_unknowns(name):
    return SHOOTING_UNKNOWNS["sizing" if name.startswith("sizing") else name]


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


def _block_solver(name: str, steps: int, max_iterations: int):
    """The solve of one stage's unknown block on ``steps`` RK4 steps, as a Function.

    (u0, K, xa_known, xb_known, p) → (u, residual, nodes, stage values, iterations, dx/ds, free),
    where K, xa_known, xb_known hold the states before the block (stage order) and nodes,
    stage values and dx/ds the block's states in stage order.
    """
    st = stage(name)
    initial_values, rows = _parametrisation(name)
    fixed, shot = _split(name, initial_values)
    m, nk, nf = len(rows), st.unknown.start, st.n_free
    s_grid = ca.DM(np.arange(steps) / steps).T
    u = ca.MX.sym("u", m)
    K = ca.MX.sym("K", nk, 4 * steps)
    xa_known, xb_known = ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk)
    p = ca.MX.sym("p", N_PARAMETERS)
    P = ca.repmat(p, 1, steps)
    block = tuple(range(nk, st.n_states))
    local = {j: i for i, j in enumerate(block)}  # stage index → row of the block

    def rows_of(matrix, indices):
        return matrix[[local[j] for j in indices], :]

    # The fixed states: integrated once, from initial values that do not depend on u.
    x0_all = initial_values(u, xa_known, p)[0]
    if fixed:
        ivp = _block(name, steps, fixed, tuple(range(nk)), 0)
        X_fixed, V_fixed, R_fixed = ivp.nominal(rows_of(x0_all, fixed), ivp.parametric(s_grid, K, P), s_grid, K, P)
        K_shot = _restack(ivp, K, V_fixed)
        nodes_fixed = ca.horzcat(rows_of(x0_all, fixed), X_fixed)
    else:
        K_shot = K
    shooting = _block(name, steps, shot, tuple(j for j in range(st.n_states) if j not in shot), m)

    # The block's boundary residual and its Jacobians, in SX.
    sa, sb = ca.SX.sym("xa", len(block)), ca.SX.sym("xb", len(block))
    ska, skb = ca.SX.sym("xa_known", nk), ca.SX.sym("xb_known", nk)
    sv, sp = ca.SX.sym("v", nf), ca.SX.sym("p", N_PARAMETERS)
    r_all = st.bc(ca.vertcat(ska, sa), ca.vertcat(skb, sb), sp, sv)
    r = r_all[list(rows)]
    bc = ca.Function(f"{name}_bc_jac", [sa, sb, sv, ska, skb, sp],
                     [r, ca.jacobian(r, sa), ca.jacobian(r, sb), ca.jacobian(r, sv)])
    bc_all = ca.Function(f"{name}_bc", [sa, sb, sv, ska, skb, sp], [r_all])

    def assemble(fixed_part, shot_part):
        """Rows of the block in stage order from the fixed and the shot states' rows."""
        parts = {j: fixed_part[i, :] for i, j in enumerate(fixed)} | {j: shot_part[i, :] for i, j in enumerate(shot)}
        return ca.vertcat(*[parts[j] for j in block])

    xb_fixed = nodes_fixed[:, -1] if fixed else ca.MX(0, 1)

    # One Newton step on the conditions left (at θ2), through the RK4 steps' sensitivities.
    q = shooting.parametric(s_grid, K_shot, P)
    u_s, K_s = ca.MX.sym("u", m), ca.MX.sym("K", len(shooting.known), 4 * steps)
    q_s = ca.MX.sym("q", q.shape[0], q.shape[1])
    xa_s, xb_s, xbf_s, p_s = (ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk),
                              ca.MX.sym("xb_fixed", len(fixed)), ca.MX.sym("p", N_PARAMETERS))
    newton_in = [u_s, q_s, K_s, xa_s, xb_s, xbf_s, p_s]
    x0, v, dx0, dv = initial_values(u_s, xa_s, p_s)
    X, S = shooting.sensitivity(rows_of(x0, shot), rows_of(dx0, shot), q_s, s_grid, K_s, ca.repmat(p_s, 1, steps))
    xb = assemble(xbf_s, X[:, -1])
    Sb = assemble(ca.MX(len(fixed), m), S[:, -m:])
    res, ja, jb, jv = bc(x0, xb, v, xa_s, xb_s, p_s)
    jac = ca.mtimes(ja, dx0) + ca.mtimes(jb, Sb) + ca.mtimes(jv, dv)
    du = ca.solve(jac, res)
    scale = ca.fmax(1, ca.mmax(ca.fabs(u_s)))
    step = ca.Function(f"{name}_newton_step", newton_in, [u_s - du, ca.mmax(ca.fabs(du)) / scale])
    stay = ca.Function(f"{name}_converged", newton_in, [u_s, ca.MX(0)])
    iterate = ca.Function.conditional(f"{name}_newton_iteration", [stay], step)
    # Unrolled iterations: iteration i runs (conditional index 1 = default = step) unless the
    # previous step was already below STEP_TOLERANCE (index 0 = stay).
    it_u, last, count = u, ca.MX(math.inf), ca.MX(0)
    for _ in range(max_iterations):
        go = last > STEP_TOLERANCE
        it_u, last = iterate(go, it_u, q, K_shot, xa_known, xb_known, xb_fixed, p)
        count = count + go
    x0, v, _, _ = initial_values(it_u, xa_known, p)
    X, values, rates = shooting.nominal(rows_of(x0, shot), q, s_grid, K_shot, P)
    nodes_shot = ca.horzcat(rows_of(x0, shot), X)
    if fixed:
        nodes, values, rates = (assemble(nodes_fixed, nodes_shot), assemble(V_fixed, values),
                                assemble(R_fixed, rates))
    else:
        nodes = nodes_shot
    # Every boundary row, those fixed by construction included: the caller's convergence check.
    res = bc_all(x0, nodes[:, -1], v, xa_known, xb_known, p)
    return ca.Function(f"{name}_solve_N{steps}", [u, K, xa_known, xb_known, p],
                       [it_u, res, nodes, values, count, rates, v],
                       ["u0", "K", "xa_known", "xb_known", "p"],
                       ["u", "residual", "nodes", "stages", "iterations", "rates_ds", "free"])


def _restack(ivp: _Block, K, V_fixed):
    """K for the shot states: the stage values of every state but them, in stage order."""
    st = stage(ivp.name)
    nk = st.unknown.start
    rows = {j: K[j, :] for j in range(nk)} | {j: V_fixed[i, :] for i, j in enumerate(ivp.own)}
    return ca.vertcat(*[rows[j] for j in sorted(rows)])


def _staged_solve(kind: str, steps: int, grid: str):
    """MX graph of one block-by-block solve on ``steps`` steps: (u0 (all blocks), p) → outputs."""
    chain = stages_for(sizing_stage_name(kind, 1, monolithic=False))
    limits = MAX_ITERATIONS[grid]
    solvers = [_block_solver(name, steps, limits["sizing" if name.startswith("sizing") else name]) for name in chain]
    u0, p = ca.MX.sym("u0", sum(len(_shooting_unknowns(n)) for n in chain)), ca.MX.sym("p", N_PARAMETERS)
    K = ca.MX(0, 4 * steps)
    xa_known, xb_known = ca.MX(0, 1), ca.MX(0, 1)
    offset, us, residuals, iterations, node_rows, rate_rows = 0, [], [], [], [], []
    for name, solver in zip(chain, solvers):
        m = len(_shooting_unknowns(name))
        u, res, nodes, values, count, rates, free = solver(u0[offset:offset + m], K, xa_known, xb_known, p)
        offset += m
        us.append(u)
        residuals.append(res)
        iterations.append(count)
        node_rows.append(nodes)
        rate_rows.append(rates)
        K = ca.vertcat(K, values)
        xa_known, xb_known = ca.vertcat(xa_known, nodes[:, 0]), ca.vertcat(xb_known, nodes[:, -1])
    return (chain, u0, p, ca.vertcat(*us), ca.vertcat(*residuals), ca.vertcat(*iterations), ca.vertcat(*node_rows),
            K, ca.vertcat(*rate_rows), free)


# ---------------------------------------------------------------------------
# The fast sizing Function: fine solve, coarse solve, dense output
# ---------------------------------------------------------------------------

class FastSizingFunction:
    """The fast-sizing Function of one setting, evaluated without Python-side conversions.

    Parameters
    ----------
    function : casadi.Function
        (u0 [n_u], p [5]) → one packed column, read by :meth:`evaluate` through ``layout``;
        u: the shooting unknowns (:data:`SHOOTING_UNKNOWNS`).
    layout : dict
        Output name → (offset, size, shape) in the packed column.
    kind : {"stress", "velocity"}
        The characteristics.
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
    The outputs are ``u_fine``, ``u_coarse`` [n_u]; ``r_star_fine``, ``r_star_coarse`` [2];
    ``residual_fine``, ``residual_coarse`` [10] (every boundary residual of every block);
    ``iterations`` [2 × blocks]; ``nodes``, ``rates`` (d/dθ) [8, steps + 1] in the sizing
    stage's state order; ``margins`` [4, steps + 1] and ``min_margin`` [4] (over every node and
    RK4 stage); ``wall_coarse`` [2] (ln r of
    the order-0 and order-1 downstream curves on the hopper wall, coarse grid);
    ``node_estimate`` [8] (every state's Richardson estimate, max over the coarse nodes);
    ``W_over_R_fine``, ``W_over_R_coarse``, ``estimate`` (|fine − coarse|/15), ``curve_estimate``
    (of the curves, in W/R), ``r_star`` and ``r_wall`` (extrapolated) [2, one per order];
    ``curves_r`` [4, steps + 1] (r of the curves in :data:`CURVE_KEYS` order); ``summary`` [7]:
    the largest fine and coarse boundary residuals, the smallest margin, a sum of every unknown
    and node value (not finite if any of them is not), min(r*, W/R), the largest estimate of W/R
    and of the curves.

    :meth:`evaluate` calls the Function through CasADi's buffer interface (about 0.3 µs
    instead of about 30 µs of argument and result conversion per call), under a lock, since
    the buffers are shared.
    """

    def __init__(self, function, layout, kind, stage_names, unknown_names, steps, compiled, compile_error,
                 build_time_s):
        self.function, self.layout, self.kind = function, layout, kind
        self.stage_names, self.unknown_names, self.steps = stage_names, unknown_names, steps
        self.compiled, self.compile_error, self.build_time_s = compiled, compile_error, build_time_s
        self._u0 = np.zeros(function.size1_in(0))
        self._p = np.zeros(N_PARAMETERS)
        self._out = np.zeros(function.size1_out(0))
        self._buffer, self._call = function.buffer()
        self._buffer.set_arg(0, memoryview(self._u0))
        self._buffer.set_arg(1, memoryview(self._p))
        self._buffer.set_res(0, memoryview(self._out))
        self._lock = threading.Lock()
        #: Normalised angle of the nodes, (steps + 1,); θ = θ1 + s (θ2 − θ1).
        self.s_nodes = np.linspace(0.0, 1.0, steps + 1)
        self.iteration_names = tuple(f"{grid} {name}" for grid in ("fine", "coarse") for name in stage_names)

    def evaluate(self, u0, p) -> dict:
        """The outputs (see Notes) for the start ``u0`` [n_u] and parameters ``p`` [5], as numpy arrays."""
        if np.size(u0) != self._u0.size or np.size(p) != N_PARAMETERS:
            raise ValueError(f"u0 must have {self._u0.size} entries {self.unknown_names} and p {N_PARAMETERS}, "
                             f"got {np.size(u0)} and {np.size(p)}")
        with self._lock:
            self._u0[:] = np.ravel(u0)
            self._p[:] = np.ravel(p)
            self._call()
            out = self._out.copy()
        return {name: out[offset:offset + size].reshape(shape, order="F")
                for name, (offset, size, shape) in self.layout.items()}

    def default_guess(self, p) -> np.ndarray:
        """Newton's starting point from the boundary values alone (no solution needed), shape (n_u,)."""
        return np.asarray(default_guess(np.asarray(p, dtype=float).ravel()), dtype=float).ravel()


def default_guess(p):
    """The shooting unknowns' start from the boundary values alone, for p (floats or CasADi).

    σ⁰(θ1) = 1 (ρ g a units); order 1 zero (linear: any start); the upstream curves of both
    orders from one e-fold below the insert's top.
    """
    ln_top = ca.log(p[4] / ca.sin(p[3]))
    return ca.vertcat(0, 0, 0, ln_top - 1, ln_top - 1)


def _hoisted_map(fn: ca.Function, n: int) -> ca.Function:
    """``fn(s, x, p)`` at n points, (s [1, n], X [., n], p [5]) → [., n], with what depends on p alone
    (tan ε, sin δ, ...) computed once instead of at every point."""
    s, x, p = ca.SX.sym("s"), ca.SX.sym("x", fn.size1_in(1)), ca.SX.sym("p", N_PARAMETERS)
    expr, q, q_exprs = ca.extract_parametric(fn(s, x, p), p)
    if not q:
        return ca.Function(f"{fn.name()}_on_{n}", [s, x, p], [fn(s, x, p)]).map(n, [False, False, True], [False])
    q = ca.vertcat(*q)
    at_point = ca.Function(f"{fn.name()}_q", [s, x, q, p], [expr]).map(n, [False, False, True, True], [False])
    S, X, P = ca.MX.sym("s", 1, n), ca.MX.sym("x", x.numel(), n), ca.MX.sym("p", N_PARAMETERS)
    hoisted = ca.Function(f"{fn.name()}_parametric", [p], [ca.cse(ca.vertcat(*q_exprs))])
    return ca.Function(f"{fn.name()}_on_{n}", [S, X, P], [at_point(S, X, hoisted(P), P)])


def _unknown_names(chain):
    return tuple(("ln_" if state in _LOGARITHMIC else "") + f"{state}_theta1"
                 for name in chain for state in _shooting_unknowns(name))


#: The curves, in the order of the ``curves_r`` output.
CURVE_KEYS = ((0, "downstream"), (0, "upstream"), (1, "downstream"), (1, "upstream"))

_CACHE: dict = {}


def fast_sizing_function(kind: str = "stress", steps: int = 80, compiled="auto") -> FastSizingFunction:
    """The fast-sizing Function for ``kind`` characteristics on ``steps`` RK4 steps (built once per setting)."""
    FixedStepShooting(steps=steps, compiled=compiled)  # validates
    sizing_stage_name(kind)
    key = (kind, steps, compiled)
    if key in _CACHE:
        return _CACHE[key]
    t0 = time.perf_counter()
    chain, u0, p, u_fine, res_fine, it_fine, nodes, all_stages, rates_ds, r_fine = _staged_solve(kind, steps, "fine")
    coarse = _staged_solve(kind, steps // 2, "coarse")
    st = stage(chain[-1])
    walls = [st.states.index(f"ln_r_down{order}") for order in (0, 1)]
    coarse_fn = ca.Function("coarse", [coarse[1], coarse[2]], [coarse[3], coarse[4], coarse[5], coarse[6], coarse[9]])
    u_coarse, res_coarse, it_coarse, nodes_coarse, r_coarse = coarse_fn(u_fine, p)
    wall_coarse = nodes_coarse[walls, -1]
    # Every state's Richardson estimate, max over the coarse nodes (every other fine node).
    difference = ca.fabs(nodes[:, ::2] - nodes_coarse)
    node_estimate = ca.vertcat(*[ca.mmax(difference[i, :]) for i in range(st.n_states)]) / 15
    s_nodes = ca.DM(np.arange(steps + 1) / steps).T
    # dx/dθ at the nodes: the RK4 steps' first stages, and the right-hand side at θ2.
    rates = ca.horzcat(rates_ds, st.rhs(1, nodes[:, -1], p)) / (2 * p[3])
    margins = _hoisted_map(st.margins, steps + 1)(s_nodes, nodes, p)
    # The margins at every RK4 stage, so that a curve cannot leave its admissible range between nodes.
    stage_s = ca.DM((np.arange(steps)[:, None] + np.array([0.0, 0.5, 0.5, 1.0])[None, :]).ravel() / steps).T
    stage_margins = _hoisted_map(st.margins, 4 * steps)(stage_s, all_stages, p)
    every = ca.horzcat(stage_margins, margins)  # RK4 stage values do not include the last node
    min_margin = ca.vertcat(*[ca.mmin(every[i, :]) for i in range(every.shape[0])])
    # What the user gets, all from the same compiled call (sizing.py only checks and packages):
    # W/R of both grids, the Richardson estimates, and the extrapolated r*, r_w.
    theta_w, a = p[3], p[4]
    ratio_fine = equations.insert_geometry(r_fine, theta_w, a)[2]
    ratio_coarse = equations.insert_geometry(r_coarse, theta_w, a)[2]
    estimate = ca.fabs(ratio_fine - ratio_coarse) / 15
    # The curves' estimate: the largest |Δ ln r|/15 of either curve of an order anywhere along it,
    # times d(W/R)/d ln r* = (W/R) a / R — how far W/R would move if r* were off by that much.
    # Unlike the estimate of W/R itself, errors of the two curves cannot cancel in it.
    R_fine = equations.insert_geometry(r_fine, theta_w, a)[0]
    rows = {(order, family): st.states.index(f"ln_r_{short}{order}")
            for order in (0, 1) for family, short in (("downstream", "down"), ("upstream", "up"))}
    curve_estimate = ca.vertcat(*[ca.fmax(node_estimate[rows[(order, "downstream")]],
                                          node_estimate[rows[(order, "upstream")]]) for order in (0, 1)])
    curve_estimate = curve_estimate * ca.fabs(ratio_fine * a / R_fine)
    wall_fine = nodes[walls, -1]
    outputs = {"u_fine": u_fine, "u_coarse": u_coarse, "r_star_fine": r_fine, "r_star_coarse": r_coarse,
               "residual_fine": res_fine, "residual_coarse": res_coarse,
               "iterations": ca.vertcat(it_fine, it_coarse), "nodes": nodes, "rates": rates, "margins": margins,
               "min_margin": min_margin, "wall_coarse": wall_coarse, "node_estimate": node_estimate,
               "W_over_R_fine": ratio_fine, "W_over_R_coarse": ratio_coarse, "estimate": estimate,
               "curve_estimate": curve_estimate, "r_star": r_fine + (r_fine - r_coarse) / 15,
               "r_wall": ca.exp(wall_fine + (wall_fine - wall_coarse) / 15),
               "curves_r": ca.exp(nodes[[rows[key] for key in CURVE_KEYS], :]),
               # What the caller checks first, as scalars: NaN or inf anywhere makes the last one non-finite.
               "summary": ca.vertcat(ca.mmax(ca.fabs(res_fine)), ca.mmax(ca.fabs(res_coarse)), ca.mmin(min_margin),
                                     ca.sum1(u_fine) + ca.sum1(u_coarse) + ca.sum1(ca.vec(nodes)),
                                     ca.fmin(ca.mmin(r_fine), ca.mmin(ratio_fine)),
                                     ca.mmax(estimate), ca.mmax(curve_estimate))}
    layout, offset = {}, 0
    for name, value in outputs.items():
        layout[name] = (offset, value.numel(), value.shape if value.shape[1] > 1 else (value.shape[0],))
        offset += value.numel()
    # One packed output: a single result buffer (column-major, as CasADi stores matrices).
    fn = ca.Function(f"hoppercas_fast_sizing_{kind}_N{steps}", [u0, p],
                     [ca.vertcat(*[ca.vec(value) for value in outputs.values()])], ["u0", "p"], ["packed"])
    is_compiled, error = False, None
    if compiled:
        from hoppercas.codegen.cache import compile_functions

        try:
            lib = compile_functions([fn], fn.name())
        except RuntimeError as exc:
            if compiled is True:
                raise
            error = str(exc).splitlines()[0]
        else:
            fn, is_compiled = lib.functions[fn.name()], True
    result = FastSizingFunction(fn, layout, kind, chain, _unknown_names(chain), steps, is_compiled, error,
                                time.perf_counter() - t0)
    _CACHE[key] = result
    return result
