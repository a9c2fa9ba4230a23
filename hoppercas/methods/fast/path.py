"""The whole fast path as one CasADi Function: orders 0 and 1 (:func:`fast_path_function`), and orders 0 … K order after order (:func:`fast_path_orders`)."""

from __future__ import annotations

import functools

import casadi as ca

from hoppercas.model.stages import N_PARAMETERS
from hoppercas.methods.fast.attempt import FIELD_EXPORTS, attempt_function, attempt_function_order
from hoppercas.methods.fast.refinement import output_counts, errors_below, order2_first_attempt, order_first_attempt, refined_order, until_doubled

__all__ = ["fast_path_function", "order_prefix", "ORDER2_PREFIX"]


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
    A, homotopy, regrades, double, keep, doubled = until_doubled(kind, steps, False, u0, grid0, p, tol)
    A = ca.Function.conditional(f"{kind}_after_double_N{steps}", [keep], doubled)(double, A, p, tol)
    extra = output_counts(steps, homotopy, regrades, double)
    layout = dict(layout)
    for i, name in enumerate(extra):
        layout[name] = (attempt.size1_out(0) + i, 1, (1,))
    fn = ca.Function(f"hoppercas_fast_sizing_{kind}_N{steps}", [u0, grid0, p, tol], [ca.vertcat(A, *extra.values())],
                     ["u0", "grid0", "p", "tol"], ["packed"])
    return fn, layout


def order_prefix(k: int) -> str:
    """The prefix of order k's outputs (k >= 2) in the packed column of the fast path."""
    return f"order{k}_"


#: The outputs of an order-2 attempt, prefixed in the packed column of the order-2 Function.
ORDER2_PREFIX = order_prefix(2)


@functools.lru_cache(maxsize=None)
def fast_path_orders(kind: str, steps: int, K: int):
    """Orders 0 … K (K >= 2) as one Function: (u0 [5 + K − 1], grid0, p, tol) → (packed, layout).

    The order-1 fast path (as :func:`fast_path_function`, with its fields exported) runs first,
    unchanged, on ``u0[:5]`` and ``grid0``: its outputs are the first entries of the packed column,
    in the order-1 layout, and equal the order-1 Function's.  Then, order after order, k = 2 … K: a
    first attempt on the order-(k − 1) answer's grid, reusing its fields where they converged
    (:func:`order2_first_attempt` — within the order-1 path's last step, where the column of an
    attempt on twice the steps is at hand — and :func:`order_first_attempt`), from the start
    ``u0[5 + k − 2]`` (a neighbour's ln r*_k; NaN: none) moved with ``u0[5 + k − 3]`` (its ln r*_(k−1));
    then its refinement (:func:`refined_order`).  Order k's outputs are prefixed with
    :func:`order_prefix`, then ``regrades``, ``steps``, ``attempts``, ``reused_stress`` (so prefixed).
    There is no homotopy above order 1: the stress and velocity blocks are linear, and the curves
    start from the order below.
    """
    first, first_layout = attempt_function(kind, steps, True)
    public_layout = fast_path_function(kind, steps)[1]
    n_first = first.size1_out(0)
    u0, grid0 = ca.MX.sym("u0", 5 + K - 1), ca.MX.sym("grid0", 1, steps + 1)
    p, tol = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)

    A1, homotopy, regrades1, double1, _, doubled1 = until_doubled(kind, steps, True, u0[:5], grid0, p, tol)
    # The order-1 path's last step, and order 2's first attempt after it.
    export = K > 2
    A_in, warm = ca.MX.sym("A1", n_first), ca.MX.sym("warm", 2)
    p_in, tol_in = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("tol", 2)
    step_inputs = [A_in, warm, p_in, tol_in]
    x = "_x" if export else ""
    single = ca.Function(f"{kind}_order1_kept_order2_first_N{steps}{x}", step_inputs,
                         [A_in, *order2_first_attempt(kind, steps, False, export).call(step_inputs)])
    A_small, A_big = doubled1.call([A_in, p_in, tol_in])
    twice = ca.Function(f"{kind}_order1_doubled_order2_first_N{steps}{x}", step_inputs,
                        [A_small, *order2_first_attempt(kind, steps, True, export).call(
                            [A_small, A_big, warm, p_in, tol_in])])
    A1, A, which = ca.Function.conditional(f"{kind}_order1_last_order2_first_N{steps}{x}", [single], twice).call(
        [double1, A1, ca.vertcat(u0[5], u0[4]), p, tol])
    counts1 = output_counts(steps, homotopy, regrades1, double1)
    # The order-1 part in the order-1 layout (without the exported fields: the caller has no use for them).
    n_attempt1 = first_layout[FIELD_EXPORTS[0]][0]
    n_public = public_layout["attempts"][0] + 1
    combined = dict(public_layout)
    parts = [A1[:n_attempt1], *counts1.values()]
    offset = n_public
    prev, below = A1, errors_below(A1, first_layout, double1)
    for k in range(2, K + 1):
        export = k < K
        layout = attempt_function_order(kind, k, steps, export=export)[1]
        if k > 2:
            A, which = order_first_attempt(kind, k, steps, export)(prev, ca.vertcat(u0[5 + k - 2], u0[5 + k - 3]),
                                                                    p, tol)
        A, regrades, double = refined_order(kind, k, steps, export, A, below, p, tol)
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
        prev, below = A, errors_below(A, layout, twice, below)
    packed = ca.vertcat(*parts)
    fn = ca.Function(f"hoppercas_fast_sizing_{kind}_N{steps}_order{K}", [u0, grid0, p, tol], [packed],
                     ["u0", "grid0", "p", "tol"], ["packed"])
    return fn, combined
