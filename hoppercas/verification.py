"""Independent checks of a solution against the full equations (2.6)–(2.11).

The truncated expansion T = r T⁰ + r² T¹, v = v⁰/r + v¹ is put into the full
equations at a fixed θ and shrinking r; each equation's relative residual
|Σ terms| / max |term| must fall off at the order docs/notation.md gives.  This is the
arbiter of every derived equation (:mod:`hoppercas.model.expansion`).
"""

from __future__ import annotations

import numpy as np

from hoppercas.model import equations, geometry, named
from hoppercas.model.stages import trace_stage_name
from hoppercas.model.parameters import parameter_vector
from hoppercas.results import FieldSolution
from hoppercas.tolerances import TOLERANCES

__all__ = ["expansion_residuals", "fitted_slopes", "recheck_fields", "recheck_sizing", "RECHECK_TOLERANCE"]

#: Independent re-check tolerance: interval defects relative to max(1, |x|), the BCs, and the re-traced
#: curves' ln r on the wall (``TOLERANCES["recheck"]``).
RECHECK_TOLERANCE = TOLERANCES["recheck"]
#: Residuals exactly zero (round-off) are floored at this before their logarithm is taken (a guard).
_LOG_FLOOR = 1e-300


def expansion_residuals(solution: FieldSolution, theta_deg: float, r_values, with_order1: bool = True,
                        terms=None) -> dict:
    """Relative residuals of (2.6)–(2.11) for the truncated fields.

    Parameters
    ----------
    solution : FieldSolution
        Must contain the velocity stage (all seven fields).
    theta_deg : float
        Interior angle, degrees.
    r_values : (k,) array_like
        Distances from O (same length unit as ``a``).
    with_order1 : bool
        Use order 0 + 1 fields (True) or order-0 fields alone.
    terms : casadi.Function, optional
        (r, θ, x0, x1, xv, p) → the terms of each equation: another derivation's fields to test
        (default: the library's, ``named.functions()["full_terms_order01"]`` or ``"..._order0"``).

    Returns
    -------
    dict
        Equation label ("2.6", …) → (k,) array of |Σ terms| / max |term|.
    """
    if not solution.has("v_r0"):
        raise ValueError("expansion_residuals needs a solution that includes the velocity stage")
    x = solution.state([theta_deg])[:, 0]
    fn = terms if terms is not None else named.functions()["full_terms_order01" if with_order1 else
                                                               "full_terms_order0"]
    p = parameter_vector(solution.material, solution.hopper)
    out = {name: [] for name in equations.FULL_EQUATIONS}
    for r in np.asarray(r_values, dtype=float):
        terms = fn(r, np.radians(theta_deg), x[0:2], x[2:4], x[4:8], p)
        for name, t in zip(equations.FULL_EQUATIONS, terms):
            t = t.full().ravel()
            out[name].append(abs(t.sum()) / np.max(np.abs(t)))
    return {k: np.array(v) for k, v in out.items()}


def fitted_slopes(r_values, residuals: dict) -> dict:
    """Least-squares slope of log(residual) against log(r) for each equation."""
    logr = np.log(np.asarray(r_values, dtype=float))
    return {k: float(np.polyfit(logr, np.log(np.maximum(v, _LOG_FLOOR)), 1)[0]) for k, v in residuals.items()}


def recheck_fields(solution: FieldSolution, intervals: int = 32, tolerance: float = RECHECK_TOLERANCE):
    """Independent re-check of any solver's fields: CVODES (``TOLERANCES["cvodes_rtol"]``) from node to node, and the BCs.

    The pieces end at about ``intervals`` + 1 of the solution's own nodes, spread evenly over its
    node index (all of them where it has fewer): each piece is re-integrated from the solution's own
    state there, so the check is well conditioned even where a single shot across the gap is not, and
    no interpolation error enters it (near Φ = δ the fields are steep at a wall, where a solver grades
    its nodes; interpolated states at equally spaced angles were off by 2.6e-8 there while the nodes
    were right).  Defects are relative to max(1, |x|) (:func:`~hoppercas.methods.integrate.interval_defects`).
    Returns ``(ok, worst, message)``.
    """
    from hoppercas.methods.integrate import IntegrationFailure, interval_defects
    from hoppercas.model.stages import stage

    if not solution.stages:
        return False, float("inf"), "no fields to check"
    # the largest field stage whose states the solution holds (a sizing solution holds order1's)
    name = next(n for n in ("velocity", "order1", "order0") if all(solution.has(k) for k in stage(n).states))
    names = stage(name).states
    theta = np.asarray(solution.theta, dtype=float)
    states = solution.states[[solution.state_names.index(k) for k in names]]
    theta_w = solution.hopper.theta_w_rad
    s_all = geometry.s_of_theta(theta, theta_w)
    picked = np.unique(np.round(np.linspace(0, theta.size - 1, min(intervals, theta.size - 1) + 1)).astype(int))
    p = parameter_vector(solution.material, solution.hopper)
    try:
        # the pieces (what accumulates over 1/intervals of the gap), and every node interval (so that
        # no node escapes the check)
        pieces = float(np.max(interval_defects(name, states[:, picked], p, s_nodes=s_all[picked])))
        each = float(np.max(interval_defects(name, states, p, s_nodes=s_all)))
    except IntegrationFailure as exc:
        return False, float("inf"), f"re-integration failed: {exc}"
    bc = max(float(np.max(np.abs(v))) for v in solution.bc_residuals.values())
    worst = max(pieces, each, bc)
    ok = bool(np.isfinite(worst) and worst <= tolerance)
    return ok, worst, (f"max defect {pieces:.3g} over {picked.size - 1} pieces and {each:.3g} over the "
                       f"{theta.size - 1} node intervals, max BC residual {bc:.3g} (tolerance {tolerance:g})")


def _trace_piecewise(fields: FieldSolution, r0, family, order, kind):
    """ln r(θ2) of a characteristic from (r0, θ1), re-integrated by CVODES piece by piece.

    The pieces are the solution's own node intervals: on each, the stresses restart from the
    solution's node values (no interpolation, which near Φ = δ is less accurate than the nodes),
    so the trace is as well conditioned as a multiple-shooting solve (a single shot across the gap
    is not, near Φ = δ).
    """
    from hoppercas.methods.integrate import call_integrator, chunk_integrator

    name = trace_stage_name(kind, order, "down" if family == "downstream" else "up")
    names = ("sigma0", "psi0", "w", "z")[:4 if order == 1 else 2]
    stress = fields.states[[fields.state_names.index(n) for n in names]]
    theta_w = fields.hopper.theta_w_rad
    s_nodes = geometry.s_of_theta(np.asarray(fields.theta), theta_w)
    F = chunk_integrator(name, TOLERANCES["cvodes_rtol"])
    p = parameter_vector(fields.material, fields.hopper)
    ln_r = float(np.log(r0))
    for j in range(s_nodes.size - 1):
        pj = np.concatenate([p, [s_nodes[j], s_nodes[j + 1] - s_nodes[j]]])
        x0 = np.concatenate([stress[:, j], [ln_r]])
        ln_r = float(call_integrator(lambda: F(x0=x0, p=pj)["xf"])[0][-1, 0])
    return ln_r


def recheck_sizing(result, tolerance: float = RECHECK_TOLERANCE):
    """Independent re-check of a sizing result: its stress fields, then both curves re-traced.

    The stress fields the result was computed with (``result.fields``) are
    re-checked by :func:`recheck_fields`; then the downstream curve from the insert top and the
    upstream curve from the result's r* are re-integrated by CVODES (piecewise, see
    :func:`_trace_piecewise`) and must meet on the hopper wall, at the result's r_w, within
    ``tolerance`` in ln r.  Returns ``(ok, worst, message)`` for the orders the result claims.
    """
    from hoppercas.methods.integrate import IntegrationFailure

    fields = result.fields
    if fields is None or not fields.stages:
        return False, float("inf"), "the result carries no stress fields to check"
    ok, worst, why = recheck_fields(fields, tolerance=tolerance)
    if not ok:
        return False, worst, f"stress fields: {why}"
    notes = [f"stress fields: {why}"]
    for order, size in enumerate(result.orders[:2]):  # the orders the result's own fields answer
        r_star = size.r_star
        if r_star is None:
            continue
        try:
            down = _trace_piecewise(fields, result.r_top, "downstream", order, result.characteristics)
            up = _trace_piecewise(fields, r_star, "upstream", order, result.characteristics)
        except IntegrationFailure as exc:
            return False, float("inf"), f"order {order}: re-tracing failed: {exc}"
        gap = abs(down - up)
        wall = abs(down - np.log(size.r_wall))
        worst = max(worst, gap, wall)
        notes.append(f"order {order}: curves meet within {gap:.3g}, r_w within {wall:.3g}")
    return bool(worst <= tolerance), worst, "; ".join(notes) + f" (tolerance {tolerance:g})"
