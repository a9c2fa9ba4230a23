"""Orders 0 and 1 by name: CasADi Functions in the stages' state layout, taken from the one generic
derivation (:mod:`hoppercas.model.expansion`), and the characteristic slopes of the truncated stress
of order 0 or 1.

x0 = (σ⁰, ψ⁰), x1 = (w, z), xv = (v_r⁰, v_r¹, v_θ¹, flux⁰); angles in radians, stresses in units of
ρ g × length.  Nothing is derived here: every expression is the derivation's, renamed.
"""

from __future__ import annotations

import casadi as ca

from hoppercas.model import expansion
from hoppercas.model.equations import (CHARACTERISTIC_KINDS, DELTA, FULL_EQUATIONS, PARAMETER_NAMES,
                                       characteristic_slopes_of, order0_bc, velocity_bc)

__all__ = ["functions", "characteristic_slopes"]


def characteristic_slopes(r, theta, x0, x1, p, kind, order):
    """d ln r / dθ of the downstream and upstream characteristics, and their admissibility margins.

    Stress (4.6), ε = π/4 − δ/2: downstream −tan(ε + ψ), upstream +tan(ε − ψ), with ψ
    the principal-direction angle of the truncated stress (τ cos 2ψ = −(Trr − Tθθ)/2,
    τ sin 2ψ = −Trθ, τ ≥ 0).  The margins are cos(ε + ψ) and cos(ε − ψ): a curve is
    admissible while they stay positive (at order 0 this is |ψ⁰| < π/4 + δ/2, i.e.
    away from the stress singularity (3.20)).

    Velocity (4.4): downstream k − √(k² + 1), upstream k + √(k² + 1), k = Trθ/(Tθθ − p),
    written as (Trθ ∓ √(Trθ² + D²))/D with D = Tθθ − p; both margins are D/|T|
    (admissible while positive, i.e. away from ψ = ±45°, (3.21)).

    Returns
    -------
    (down, up, margin_down, margin_up) : SX scalars
    """
    if kind not in CHARACTERISTIC_KINDS:
        raise ValueError(f"kind must be one of {CHARACTERISTIC_KINDS}, got {kind!r}")
    if order not in (0, 1):
        raise ValueError(f"order must be 0 or 1, got {order!r}")
    # Both kinds of slope depend on T only up to a positive factor: use T/r = T⁰ + r T¹ (r > 0), so
    # the order-0 slopes do not depend on r at all.
    S = expansion.truncated_scaled_stress(order, r, theta, {("stress", 0): x0, ("stress", 1): x1}, p)
    return characteristic_slopes_of(S, p[DELTA], kind)


# ---------------------------------------------------------------------------
# CasADi Functions with named inputs and outputs (built once, cached)
# ---------------------------------------------------------------------------

_FUNCTIONS: dict[str, ca.Function] = {}


def _build_functions() -> dict[str, ca.Function]:
    """Orders 0 and 1 by name, every one taken from the generic derivation
    (:mod:`hoppercas.model.expansion`), with this module's state layout: x0 = (σ⁰, ψ⁰), x1 = (w, z),
    xv = (v_r⁰, v_r¹, v_θ¹, flux⁰)."""
    theta, r, lnr = ca.SX.sym("theta"), ca.SX.sym("r"), ca.SX.sym("ln_r")
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    x0, x1, xv = ca.SX.sym("x0", 2), ca.SX.sym("x1", 2), ca.SX.sym("xv", 4)
    x0b, x1b, xvb = ca.SX.sym("x0b", 2), ca.SX.sym("x1b", 2), ca.SX.sym("xvb", 4)
    s0, s1 = expansion.functions("stress", 0), expansion.functions("stress", 1)
    xv0, xv1 = ca.vertcat(xv[0], xv[3]), ca.vertcat(xv[1], xv[2])  # (v_r⁰, flux⁰), (v_r¹, v_θ¹)
    dv0 = expansion.functions("velocity", 0)["rhs"](theta, x0, xv0, p)
    dv1 = expansion.functions("velocity", 1)["rhs"](theta, x0, x1, xv0, xv1, p)
    closure1 = s1["closure"](theta, x0, x1, p)

    def blocks(xa0, xa1):
        return {("stress", 0): xa0, ("stress", 1): xa1}

    fns = {
        "order0_rhs": ca.Function("order0_rhs", [theta, x0, p], [s0["rhs"](theta, x0, p)], ["theta", "x0", "p"],
                                  ["dx0"]),
        "order1_rhs": ca.Function("order1_rhs", [theta, x0, x1, p], [s1["rhs"](theta, x0, x1, p)],
                                  ["theta", "x0", "x1", "p"], ["dx1"]),
        "velocity_rhs": ca.Function("velocity_rhs", [theta, x0, x1, xv, p],
                                    [ca.vertcat(dv0[0], dv1[0], dv1[1], dv0[1])],
                                    ["theta", "x0", "x1", "xv", "p"], ["dxv"]),
        "stress": ca.Function("stress", [theta, x0, x1, p], [s0["closure"](theta, x0, p)[0], closure1[0], closure1[1]],
                              ["theta", "x0", "x1", "p"], ["T0", "T1", "sigma1"]),
        "order0_bc": ca.Function("order0_bc", [x0, x0b, p], [order0_bc(x0, x0b, p)],
                                 ["x0a", "x0b", "p"], ["residual"]),
        "order1_bc": ca.Function("order1_bc", [x0, x1, x0b, x1b, p],
                                 [expansion.order_bc("stress", 1, blocks(x0, x1), blocks(x0b, x1b), p)],
                                 ["x0a", "x1a", "x0b", "x1b", "p"], ["residual"]),
        "velocity_bc": ca.Function("velocity_bc", [xv, xvb], [velocity_bc(xv, xvb)],
                                   ["xva", "xvb"], ["residual"]),
    }
    for kind in CHARACTERISTIC_KINDS:
        for order in (0, 1):
            fns[f"characteristic_{kind}_order{order}"] = ca.Function(
                f"characteristic_{kind}_order{order}", [lnr, theta, x0, x1, p],
                list(characteristic_slopes(ca.exp(lnr), theta, x0, x1, p, kind, order)),
                ["ln_r", "theta", "x0", "x1", "p"], ["down", "up", "margin_down", "margin_up"])
    for K, tag, states in ((0, "order0", [x0, xv0]), (1, "order01", [x0, x1, xv0, xv1])):
        terms = expansion.full_terms_function(K)(r, theta, *states, p)
        fns[f"full_terms_{tag}"] = ca.Function(
            f"full_terms_{tag}", [r, theta, x0, x1, xv, p], list(terms),
            ["r", "theta", "x0", "x1", "xv", "p"], [f"eq{k.replace('.', '_')}" for k in FULL_EQUATIONS])
    return fns



def functions() -> dict[str, ca.Function]:
    """The named CasADi Functions of this module (built on first use)."""
    if not _FUNCTIONS:
        _FUNCTIONS.update(_build_functions())
    return _FUNCTIONS
