"""The fixed-step scheme: Butcher's seven-stage Runge-Kutta method of order 6, one RK step of any block, and the hoisting of what a step needs that does not depend on its states."""

from __future__ import annotations

from fractions import Fraction as _F

import casadi as ca

__all__ = ["TABLEAU_C", "TABLEAU_A", "TABLEAU_B", "ORDER", "STAGES", "ESTIMATE_DIVISOR"]


#: The fixed-step scheme: Butcher's seven-stage Runge-Kutta method of order 6 (Butcher 1964; the
#: order conditions are checked numerically in tests/methods/test_fast_shooting.py).  Its global error is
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
#: (y_N − y_{N/2})/63 is well below the true error).
ESTIMATE_DIVISOR = 2 ** 4 - 1


def rk_stages(st, own: tuple, known: tuple, x, s, h, K, p):
    """One explicit RK step (the TABLEAU_*) of the states ``own`` of stage ``st`` from s to s + h, the
    ``known`` ones' RK stage values given as the columns of K: (x after the step, stage values, rates)."""
    n = len(own)

    def f(i, y):
        full = [ca.SX(0)] * st.n_states  # states neither own nor known do not enter (see split_unknowns)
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


def hoist_parametric(outputs, s, h, K, p):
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
