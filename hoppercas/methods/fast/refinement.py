"""What follows an attempt whose estimates are too large, or whose Newton failed: the regraded grid, the homotopy in wall friction, twice the steps; and each order's first attempt on the grid of the order below."""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.stages import N_PARAMETERS, sizing_stage_name, stages_for
from hoppercas.methods.fast.codes import BREAKDOWN, ESTIMATE, NON_FINITE, NOT_CONVERGED
from hoppercas.methods.fast.settings import CONTINUATION, HOMOTOPY_STEPS, REGRADES, REGRADE_FLOOR, RESIDUAL_TOLERANCE, SIGMA0_CANDIDATES
from hoppercas.methods.fast.scheme import STAGES
from hoppercas.methods.fast.columns import packed_field, all_finite, uniform_grid
from hoppercas.methods.fast.unknowns import stage_chain, default_unknowns, shooting_unknowns, default_guess
from hoppercas.methods.fast.newton import block_solver
from hoppercas.methods.fast.chain import chain_solve
from hoppercas.methods.fast.attempt import FIELD_EXPORTS, attempt_fields, attempt_function, attempt_function_order, previous_attempt

__all__ = []

#: Added to the local errors before their fifth root: an interval without error (exactly zero) keeps a
#: finite density (the floor REGRADE_FLOOR then gives it steps), a guard, not a tolerance.
_ERROR_FLOOR = 1e-300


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
    rho = (errors + _ERROR_FLOOR) ** 0.2 / H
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
    n_u = sum(len(shooting_unknowns(n)) for n in chain)
    solve = chain_solve(kind, HOMOTOPY_STEPS, "homotopy")
    u, t, p = ca.MX.sym("u", n_u), ca.MX.sym("t"), ca.MX.sym("p", N_PARAMETERS)
    q = equations.scaled_friction(p, t)
    u_new, res, _, nodes, _, _, _ = solve(u, uniform_grid(HOMOTOPY_STEPS), q)
    ok = ca.logic_and(all_finite(u_new, nodes), ca.mmax(ca.fabs(res)) <= 1e3 * RESIDUAL_TOLERANCE)
    step = ca.Function(f"{kind}_homotopy_step", [u, t, p], [ca.if_else(ok, u_new, u)])
    n = len(CONTINUATION)
    path = step.mapaccum(f"{kind}_homotopy_path", n, 1)
    pp = ca.MX.sym("p", N_PARAMETERS)
    # σ⁰(θ1) ranges over two decades across the designs (about 10 at δ ≈ 15°, 1 at δ ≈ 40°), and
    # order-0 Newton from a start far off can integrate into the stress singularity: the order-0
    # residual at θ2 is evaluated at SIGMA0_CANDIDATES (frictionless, where the homotopy starts)
    # and the best finite one starts the homotopy.
    n_c = len(SIGMA0_CANDIDATES)
    scan = block_solver("order0", HOMOTOPY_STEPS, 0).map(n_c, [False, True, True, True, True, True], [False] * 7)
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


def until_doubled(kind: str, steps: int, export: bool, u0, grid0, p, tol):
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
    regraded_grid = _regrade(steps)(packed_field(A_in, layout, "grid").T, packed_field(A_in, layout, "local_error").T)
    regraded = ca.Function(f"{kind}_regraded_attempt_N{steps}{x}", [A_in, p_in, tol_in],
                           [attempt(packed_field(A_in, layout, "u_fine"), regraded_grid, p_in, tol_in)])
    after_regrade = ca.Function.conditional(f"{kind}_after_regrade_N{steps}{x}", [keep], regraded)
    doubled = ca.Function(f"{kind}_doubled_attempt_N{steps}{x}", [A_in, p_in, tol_in],
                          _repacked_double(kind, steps, 1, export).call([packed_field(A_in, layout, "u_fine"),
                                                                         _halved(regraded_grid), p_in, tol_in]))
    A = attempt(u0, grid0, p, tol)
    status = packed_field(A, layout, "status")
    homotopy = ca.logic_and(ca.logic_or(ca.logic_or(status == NOT_CONVERGED, status == NON_FINITE), status == BREAKDOWN),
                            ca.logic_not(packed_field(A, layout, "downstream_breakdown")))
    A = after_homotopy(homotopy, A, p, tol)
    regrades = ca.MX(0)
    for _ in range(REGRADES):
        needed = packed_field(A, layout, "status") == ESTIMATE
        A = after_regrade(needed, A, p, tol)
        regrades = regrades + needed
    return A, homotopy, regrades, packed_field(A, layout, "status") == ESTIMATE, keep, doubled


def output_counts(steps: int, homotopy, regrades, double) -> dict:
    """The fast path's counts after its attempts: ``homotopy``, ``regrades``, ``steps``, ``attempts``."""
    return {"homotopy": homotopy, "regrades": regrades + double, "steps": steps * (1 + double),
            "attempts": 1 + homotopy + regrades + double}


def _warm_ln_r(u_prev, warm, p, answered):
    """ln r*_k's start: a neighbour's (``warm[0]``), moved as far as ln r*_(k−1) moved from the
    neighbour's (``warm[1]``) to this answer's (the last entry of ``u_prev``): r*_k − r*_(k−1) is a
    correction, and changes less than either (not moved where either ln r*_(k−1) is not finite);
    where the neighbour's is NaN, this answer's ln r*_(k−1)."""
    shift = ca.if_else(ca.logic_and(answered, all_finite(warm[1])), u_prev[-1] - warm[1], 0)
    return ca.if_else(all_finite(warm[0]), warm[0] + shift, u_prev[-1])


def _fields_converged(column, table, n_rows):
    """1 where an attempt's exported fields (its first ``n_rows`` boundary rows, fine and coarse) are
    finite and converged: an attempt of the next order may reuse them."""
    residual = ca.fmax(ca.mmax(ca.fabs(packed_field(column, table, "residual_fine")[:n_rows])),
                       ca.mmax(ca.fabs(packed_field(column, table, "residual_coarse")[:n_rows])))
    finite = all_finite(*[packed_field(column, table, name) for name in FIELD_EXPORTS])
    return ca.logic_and(finite, residual <= RESIDUAL_TOLERANCE)


def order2_first_attempt(kind: str, steps: int, doubled: bool, export: bool = False) -> ca.Function:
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
    n_rows = attempt_fields(kind, 1)["rows"]

    u1 = packed_field(A1, first_layout, "u_fine")
    answered = all_finite(u1)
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
        reused = _repacked_double(kind, steps, 2, export, reuse=True)(s_in, packed_field(column, big_layout, "grid").T,
                                                                      p_in, tol_in, column)
        which = 2 * _fields_converged(big, big_layout, n_rows)
    else:
        reused = attempt_function_order(kind, 2, steps, True, export)[0](s_in, g_in, p_in, tol_in, column)
        which = _fields_converged(A1, first_layout, n_rows)
    reuse = ca.Function(f"{kind}_order2_first_reused{tag}", inputs, [reused])
    A2 = ca.Function.conditional(f"{kind}_order2_first{tag}", [solve_all], reuse)(
        which > 0, start, packed_field(A1, first_layout, "grid").T, p, tol, given)
    return ca.Function(f"{kind}order2_first_attempt{tag}", [A1] + ([big] if doubled else []) + [warm, p, tol],
                       [A2, which])


def order_first_attempt(kind: str, k: int, steps: int, export: bool) -> ca.Function:
    """Order k's first attempt (k >= 3) after the order-(k − 1) answer: (A, warm, p, tol) → (its column
    (:func:`attempt_function_order`, the ``steps`` layout), which), on the grid of A, the order-(k − 1)
    answer's column (:func:`previous_attempt`'s layout).  ``which`` = 1 where order k reuses A's
    fields (they are finite and converged: not after an answer on twice the steps, whose RK stages
    are not those of ``steps``), 0 where it solves the whole chain again.  ``warm`` as in
    :func:`_warm_ln_r`."""
    attempt = attempt_function_order(kind, k, steps, export=export)[0]
    given, given_layout = previous_attempt(kind, k, steps)
    inherited = attempt_fields(kind, k - 1)
    chain = stage_chain(kind, k)
    A = ca.MX.sym("A", given.size1_out(0))
    warm = ca.MX.sym("warm", 2)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    u_prev = packed_field(A, given_layout, "u_fine")
    answered = all_finite(u_prev)
    u_prev = ca.if_else(answered, u_prev, default_unknowns(inherited["chain"], p))
    n_linear = sum(len(shooting_unknowns(n)) for n in chain[len(inherited["blocks"]):-1])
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
        which > 0, start, packed_field(A, given_layout, "grid").T, p, tol, A)
    return ca.Function(f"{kind}_{tag}_first_attempt", [A, warm, p, tol], [A_k, which])


def refined_order(kind: str, k: int, steps: int, export: bool, A, below, p, tol):
    """Order k's refinement after its first attempt A (k >= 2): where its estimate is too large, up to
    REGRADES attempts on regraded grids (none where the order-(k − 1) answer was found on twice the
    steps: order k will need them too) and then one on twice the steps, as at order 1.  ``below`` =
    (local errors of the orders below on their grid [steps // 2], that grid [steps + 1], whether
    order k − 1 was answered on twice the steps), from :func:`errors_below`.  A grid regraded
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
    regraded_grid = _regrade(steps)(packed_field(A_in, layout, "grid").T,
                                    ca.fmax(packed_field(A_in, layout, "local_error"), e_in).T)
    regraded = ca.Function(f"{kind}_regraded_attempt_order{k}_N{steps}{x}", args,
                           [attempt(packed_field(A_in, layout, "u_fine"), regraded_grid, p_in, tol_in)])
    after_regrade = ca.Function.conditional(f"{kind}_after_regrade_order{k}_N{steps}{x}", [keep], regraded)
    doubled = ca.Function(f"{kind}_doubled_attempt_order{k}_N{steps}{x}", args,
                          [_repacked_double(kind, steps, k, export)(packed_field(A_in, layout, "u_fine"),
                                                                    _halved(regraded_grid), p_in, tol_in)])
    after_double = ca.Function.conditional(f"{kind}_after_double_order{k}_N{steps}{x}", [keep], doubled)

    def previous_errors(A):
        # The lower orders' local errors where A is on their grid on `steps` (the regrade a warm start
        # can begin on; not after a doubled order k - 1), else none.
        same = ca.mmax(ca.fabs(packed_field(A, layout, "grid") - below_grid)) == 0
        return ca.if_else(ca.logic_and(same, ca.logic_not(prev_double)), below_errors, 0)

    regrades = ca.MX(0)
    for _ in range(REGRADES):
        needed = ca.logic_and(packed_field(A, layout, "status") == ESTIMATE, ca.logic_not(prev_double))
        A = after_regrade(needed, A, previous_errors(A), p, tol)
        regrades = regrades + needed
    double = packed_field(A, layout, "status") == ESTIMATE
    A = after_double(double, A, previous_errors(A), p, tol)
    return A, regrades, double


def errors_below(A, layout, twice, below=None):
    """What :func:`refined_order` takes of the orders up to the one answered in A (its column, ``layout``):
    (their local errors on A's grid, the larger of each interval's, finite or zero; A's grid;
    ``twice``: A was answered on twice the steps).  ``below``: the same of the orders under A's,
    merged where they are on A's grid (the orders below A that were not refined on a grid of A's own)."""
    errors, grid = packed_field(A, layout, "local_error"), packed_field(A, layout, "grid")
    errors = ca.if_else(all_finite(errors), errors, 0)
    if below is not None:
        same = ca.mmax(ca.fabs(grid - below[1])) == 0
        errors = ca.if_else(ca.logic_and(same, ca.logic_not(below[2])), ca.fmax(errors, below[0]), errors)
    return errors, grid, twice
