"""The top curve's Heun steps with a series datum, as one compiled CasADi Function.

The top curve (docs/fullfield.md §4) is the − characteristic from (r_c, θ1) through the datum: dρ/dθ = κ₋,
ψ the datum's (plus a stated additive correction), σ from the − compatibility relation, Heun's method
in θ.  With a datum whose stress at a fixed θ is a polynomial in r, T_q(r, θ_i) = Σ_k C_qk(θ_i) r^(k+1)
(the closure series, :class:`hoppercas.methods.net.series.SeriesField`), a step needs no lookup in r, so
a few steps at once are one CasADi call (``mapaccum``): :func:`series_top_steps`.  Other data use the same
arithmetic step by step in Python (``hoppercas.tasks.fullfield.field``).
"""

from __future__ import annotations

import casadi as ca

from hoppercas.methods.net import local

__all__ = ["series_top_steps", "POWERS", "step_inputs"]

#: Powers r^1 … r^POWERS of the datum's polynomial for series orders 0 … POWERS − 1 (higher coefficients
#: zero); a higher order K has its own Function with K + 1 powers.
POWERS = 5


def step_inputs(powers: int = POWERS) -> int:
    """Rows of a step's input column: θ_i, θ_(i+1), C (3 × powers: T_rr, T_rθ, T_θθ at θ_(i+1),
    column-major), the additive ψ correction at θ_(i+1)."""
    return 3 + 3 * powers

_STEPS: dict = {}


def _psi_datum(rho, C, add):
    r = ca.exp(rho)
    powers = ca.vertcat(*[r ** (k + 1) for k in range(C.shape[1])])
    T = C @ powers  # (3,)
    return 0.5 * ca.atan2(-T[1], -0.5 * (T[0] - T[2])) + add


def series_top_steps(chunk: int, powers: int = POWERS) -> ca.Function:
    """``chunk`` Heun steps of the top curve: (x (3: ρ, σ, ψ at node i), step inputs (:func:`step_inputs`,
    chunk), P (6, chunk)) → (x at the nodes i + 1 …, (4, chunk): κ₊ − κ₋ at the step's start, g (2) and h
    of the averaged − compatibility relation)."""
    key = (chunk, powers)
    if key not in _STEPS:
        x, col, P = ca.MX.sym("x", 3), ca.MX.sym("col", step_inputs(powers)), ca.MX.sym("P", local.N_P)
        coef = local.functions()["coef"]
        th0, th1 = col[0], col[1]
        C = ca.reshape(col[2:2 + 3 * powers], 3, powers)
        add = col[2 + 3 * powers]
        rho, sig, psi = x[0], x[1], x[2]
        d = th1 - th0
        km0, kp0, g0, h0 = coef(rho, th0, ca.vertcat(sig, psi), P)[:4]
        rp = rho + d * km0
        pp = _psi_datum(rp, C, add)
        u = ca.vertcat(sig - (g0[1] * (pp - psi) + h0 * d) / g0[0], pp)
        km1, _, g1, h1 = coef(rp, th1, u, P)[:4]
        km, g, h = (km0 + km1) / 2, (g0 + g1) / 2, (h0 + h1) / 2
        rho1 = rho + d * km
        psi1 = _psi_datum(rho1, C, add)
        sig1 = sig - (g[1] * (psi1 - psi) + h * d) / g[0]
        step = ca.Function(f"net_top_step{powers}", [x, col, P],
                           [ca.vertcat(rho1, sig1, psi1), ca.vertcat(kp0 - km0, g, h)])
        _STEPS[key] = step.mapaccum(f"net_top_steps{chunk}" + (f"_{powers}" if powers != POWERS else ""), chunk,
                                    [0], [0])
    return _STEPS[key]
