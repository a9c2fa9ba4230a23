"""One attempt: the chain of an order on a grid and on every other node of it, the Richardson estimates, the checks in the order of the status codes, and one packed column."""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from hoppercas.model import geometry
from hoppercas.model.equations import A_SCALE, THETA_W
from hoppercas.model.stages import N_PARAMETERS, sizing_stage_name, stage, stages_for
from hoppercas.tolerances import TOLERANCES
from hoppercas.methods.fast.codes import BREAKDOWN, ESTIMATE, NON_FINITE, NOT_CONVERGED, NO_INSERT, OK, VELOCITY_SINGULAR
from hoppercas.methods.fast.settings import CURVE_KEYS, RESIDUAL_TOLERANCE
from hoppercas.methods.fast.scheme import ESTIMATE_DIVISOR, STAGES
from hoppercas.methods.fast.columns import all_finite, pack_outputs, stack_rows
from hoppercas.methods.fast.unknowns import stage_chain, shooting_unknowns
from hoppercas.methods.fast.chain import chain_solve, chain_solve_from

__all__ = ["FIELD_EXPORTS", "attempt_function", "previous_attempt", "attempt_function_order", "attempt_function_order2"]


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
    rates = ca.horzcat(rates_ds, st.rhs(1, nodes[:, -1], p)) / geometry.dtheta_ds(p[THETA_W])
    return node_estimate, local_error, rates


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
    n_u = sum(len(shooting_unknowns(n)) for n in chain)
    u0, grid = ca.MX.sym("u0", n_u), ca.MX.sym("grid", 1, steps + 1)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    u_fine, res_fine, it_fine, nodes, all_stages, rates_ds, r_fine, stage_margins = chain_solve(
        kind, steps, "fine", True)(u0, grid, p)
    margins, min_margin = _margin_checks(st, nodes, stage_margins, p)
    # The downstream curves start at the insert's top and do not depend on r* (initial-value problems,
    # integrated once): where one leaves its admissible range with the stress converged, the criterion
    # is undefined whatever Newton on r* did — BREAKDOWN, before that Newton's convergence, and no
    # homotopy can change it (docs/sizing.md, "Breakdown").  The fine solve decides it, and the
    # half-step solve (the error estimate of an answer there is none) is not run.
    n_stress = sum(stage(name).n_unknown for name in chain[:2])
    stress_converged = ca.logic_and(all_finite(u_fine[:3], nodes[:n_stress, :]),
                                    ca.mmax(ca.fabs(res_fine[:n_stress])) <= RESIDUAL_TOLERANCE)
    downstream = ca.vertcat(*[min_margin[st.margin_states.index(f"ln_r_down{order}")] for order in (0, 1)])
    downstream_breakdown = ca.logic_and(stress_converged, ca.mmin(downstream) <= ADMISSIBLE_MARGIN)
    coarse_grid = grid[:, ::2]
    coarse_solve = chain_solve(kind, steps // 2, "coarse")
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
    R_fine, _, ratio_fine = geometry.insert_geometry(r_fine, theta_w, a)
    ratio_coarse = geometry.w_over_r(r_coarse, theta_w, a)
    estimate = ca.fabs(ratio_fine - ratio_coarse) / ESTIMATE_DIVISOR
    # The curves' estimate: the largest |Δ ln r|/15 of either curve of an order anywhere along it,
    # times d(W/R)/d ln r* = (W/R) a / R — how far W/R would move if r* were off by that much.
    # Unlike the estimate of W/R itself, errors of the two curves cannot cancel in it.
    rows = {(order, family): st.states.index(f"ln_r_{short}{order}")
            for order in (0, 1) for family, short in (("downstream", "down"), ("upstream", "up"))}
    curve_estimate = ca.vertcat(*[ca.fmax(node_estimate[rows[(order, "downstream")]],
                                          node_estimate[rows[(order, "upstream")]]) for order in (0, 1)])
    curve_estimate = curve_estimate * ca.fabs(geometry.w_over_r_log_derivative(ratio_fine, R_fine, a))
    # The fine grid's values are returned: their error is what the estimates estimate (Richardson
    # extrapolation is usually better, but not on a grid whose half-step solve is pre-asymptotic).
    r_star, ratio = r_fine, ratio_fine
    wall_fine = nodes[walls, -1]
    # The checks, in the order of FAST_STATUS.
    finite = all_finite(u_fine, u_coarse, nodes, nodes_coarse, min_margin, estimate, curve_estimate, r_star)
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
    packed, layout = pack_outputs(outputs)
    fn = ca.Function(f"{kind}_attempt_N{steps}{'_x' if export else ''}", [u0, grid, p, tol], [packed],
                     ["u0", "grid", "p", "tol"], ["packed"])
    return fn, layout


def attempt_fields(kind: str, k: int) -> dict:
    """What the order-k chain holds below its curves (the fields an order-(k + 1) attempt reuses):
    ``blocks`` (its stages but the last), ``states``, ``unknowns`` and ``rows`` (boundary rows) of
    those blocks, and ``chain`` (all its stages).  Order 1's curves are those of orders 0 and 1."""
    chain = stage_chain(kind, k)
    blocks = chain[:-1]
    return {"chain": chain, "blocks": blocks, "states": sum(stage(n).n_unknown for n in blocks),
            "unknowns": sum(len(shooting_unknowns(n)) for n in blocks),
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
    attempt reuses them).  The status (:data:`FAST_STATUS`) is checked in this order: |ψ⁰| ≥ 45° at a
    node or RK stage of the fine solve, with the order-0 stresses finite and converged
    (VELOCITY_SINGULAR: the velocity equations are singular there, and with them every stress of
    order >= 2); the inherited fields (the blocks of order k − 1) not finite or not converged; |ψ⁰| ≥ 45°
    (where order 0 did not converge); the downstream curve (from the top, independent of r*_k) not
    admissible at a node or RK stage (BREAKDOWN); anything else not finite; a boundary residual
    above :data:`RESIDUAL_TOLERANCE`; an order-k curve not admissible at a node or RK stage;
    r*_k ≤ 0 or W/R_k ≤ 0; the estimate above ``rtol·|W/R_k| + atol``.
    """
    ADMISSIBLE_MARGIN = TOLERANCES["margin"]

    chain = stage_chain(kind, k)
    st = stage(chain[-1])
    inherited = attempt_fields(kind, k - 1)
    first = len(inherited["blocks"])
    n_in, n_u_in, n_rows_in = inherited["states"], inherited["unknowns"], inherited["rows"]
    n_u = sum(len(shooting_unknowns(n)) for n in chain)
    u0, grid = ca.MX.sym("u0", n_u), ca.MX.sym("grid", 1, steps + 1)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    coarse_grid = grid[:, ::2]
    inputs = [u0, grid, p, tol]
    if not reuse:
        empty, nothing = ca.MX(0, STAGES * steps), ca.MX(0, 1)
        u_fine, res_fine, it_fine, nodes, all_stages, rates_ds, r_fine, stage_margins = chain_solve_from(
            kind, steps, "fine", k, 0, True)(u0, grid, empty, nothing, nothing, p)
        u_coarse, res_coarse, it_coarse, nodes_coarse, stages_coarse, _, r_coarse = chain_solve_from(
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
        first_coarse = chain_solve_from(kind, steps // 2, "fine", k, first)(rest0, *coarse_args)
        coarse_ok = ca.logic_and(all_finite(first_coarse[0], first_coarse[1]),
                                 ca.mmax(ca.fabs(first_coarse[1])) <= RESIDUAL_TOLERANCE)
        fine_start = ca.vertcat(rest0[:-1], ca.if_else(coarse_ok, first_coarse[0][-1], rest0[-1]))
        u_rest, res_rest, it_rest, nodes_rest, stages_rest, rates_rest, r_fine, stage_margins = chain_solve_from(
            kind, steps, "fine", k, first, True, True)(fine_start, grid, stages1, nodes1[:, 0], nodes1[:, -1], p)
        u_fine = ca.vertcat(one("u_fine")[:n_u_in], u_rest)
        res_fine = ca.vertcat(one("residual_fine")[:n_rows_in], res_rest)
        it_fine = ca.vertcat(iterations1[:first], it_rest)
        nodes, all_stages = stack_rows(nodes1, nodes_rest), stack_rows(stages1, stages_rest)
        rates_ds = stack_rows(one("rates")[:n_in, :steps] * geometry.dtheta_ds(p[THETA_W]), rates_rest)
        again = chain_solve_from(kind, steps // 2, "coarse", k, first)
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
        nodes_coarse = stack_rows(nodes1c, nodesc_rest)
        stages_coarse = stack_rows(stages1c, stagesc_rest)
    wall = st.states.index(f"ln_r_down{k}")
    rows = {"downstream": wall, "upstream": st.states.index(f"ln_r_up{k}")}
    margins, min_margin = _margin_checks(st, nodes, stage_margins, p)
    node_estimate, local_error, rates = _attempt_checks(st, nodes, nodes_coarse, rates_ds, p)
    # The velocity equations divide by T⁰_θθ − p⁰ = σ⁰ sin δ cos 2ψ⁰: |ψ⁰| must stay below 45° at
    # every point the RK steps evaluate them at (the nodes and the stages of the fine solve).
    psi = st.states.index("psi0")
    max_abs_psi0 = ca.fmax(ca.mmax(ca.fabs(nodes[psi, :])), ca.mmax(ca.fabs(all_stages[psi, :])))
    theta_w, a = p[THETA_W], p[A_SCALE]
    R_fine, _, ratio_fine = geometry.insert_geometry(r_fine, theta_w, a)
    ratio_coarse = geometry.w_over_r(r_coarse, theta_w, a)
    estimate = ca.fabs(ratio_fine - ratio_coarse) / ESTIMATE_DIVISOR
    curve_estimate = ca.fmax(node_estimate[rows["downstream"]], node_estimate[rows["upstream"]])
    curve_estimate = curve_estimate * ca.fabs(geometry.w_over_r_log_derivative(ratio_fine, R_fine, a))
    # The downstream curve starts at the insert's top and does not depend on r*_k (an initial-value
    # problem, integrated once): where it leaves its admissible range, order k is undefined
    # whatever Newton on r*_k did, so this is checked before that Newton's convergence.
    downstream_margin = min_margin[st.margin_states.index(f"ln_r_down{k}")]
    # The inherited fields (the blocks of order k - 1), then the rest.
    inherited_residual = ca.fmax(ca.mmax(ca.fabs(res_fine[:n_rows_in])), ca.mmax(ca.fabs(res_coarse[:n_rows_in])))
    inherited_finite = all_finite(u_fine[:n_u_in], u_coarse[:n_u_in], nodes[:n_in, :], nodes_coarse[:n_in, :],
                               all_stages[:n_in, :])
    finite = all_finite(u_fine, u_coarse, nodes, nodes_coarse, min_margin, estimate, curve_estimate, r_fine)
    residual = ca.fmax(ca.mmax(ca.fabs(res_fine)), ca.mmax(ca.fabs(res_coarse)))
    bound = tol[0] * ca.fabs(ratio_fine) + tol[1]
    worst = ca.fmax(estimate, curve_estimate)
    # |ψ⁰| ≥ 45° is a fact of the order-0 stresses alone: where they are finite and converged it is the
    # verdict, whatever the velocity blocks inherited (solved through the singularity) came to.
    n_0 = len(shooting_unknowns(chain[0]))
    order0_ok = ca.logic_and(all_finite(nodes[psi, :], all_stages[psi, :]),
                             ca.fmax(ca.mmax(ca.fabs(res_fine[:n_0])), ca.mmax(ca.fabs(res_coarse[:n_0])))
                             <= RESIDUAL_TOLERANCE)
    status = ca.if_else(ca.logic_and(order0_ok, ca.logic_not(max_abs_psi0 < math.pi / 4)), VELOCITY_SINGULAR,
             ca.if_else(ca.logic_not(inherited_finite), NON_FINITE,
             ca.if_else(ca.logic_not(inherited_residual <= RESIDUAL_TOLERANCE), NOT_CONVERGED,
             ca.if_else(ca.logic_not(max_abs_psi0 < math.pi / 4), VELOCITY_SINGULAR,
             ca.if_else(downstream_margin <= ADMISSIBLE_MARGIN, BREAKDOWN,
             ca.if_else(ca.logic_not(finite), NON_FINITE,
             ca.if_else(ca.logic_not(residual <= RESIDUAL_TOLERANCE), NOT_CONVERGED,
             ca.if_else(ca.logic_not(ca.mmin(min_margin) > ADMISSIBLE_MARGIN), BREAKDOWN,
             ca.if_else(ca.logic_not(ca.fmin(r_fine, ratio_fine) > 0), NO_INSERT,
             ca.if_else(ca.logic_not(worst - bound <= 0), ESTIMATE, OK))))))))))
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
        n_out = attempt_fields(kind, k)["states"]
        outputs.update(dict(zip(FIELD_EXPORTS, (all_stages[:n_out, :], nodes_coarse[:n_out, :],
                                                stages_coarse[:n_out, :]))))
    packed, layout = pack_outputs(outputs)
    fn = ca.Function(f"{kind}_attempt_order{k}_N{steps}{'_reuse' if reuse else ''}{'_x' if export else ''}",
                     inputs, [packed], ["u0", "grid", "p", "tol"] + (["A"] if reuse else []), ["packed"])
    return fn, layout


def attempt_function_order2(kind: str, steps: int, reuse: bool = False):
    """:func:`attempt_function_order` at order 2."""
    return attempt_function_order(kind, 2, steps, reuse)
