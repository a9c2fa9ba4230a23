"""The order-0 and order-1 equations derived by hand, as printed in the paper's appendix (with its
misprints corrected, docs/derivation.md): an independent oracle for the generic derivation of
:mod:`hoppercas.model.expansion`, which the library uses for every order.  Test code only.

Units ρ = g = 1, angles in radians, ``p = (delta, mu_insert, mu_hopper, theta_w, a)``.
"""

import casadi as ca

from hoppercas.model.equations import (A_SCALE, DELTA, solve_affine,
                                       total_derivative, unpack_parameters, wall_traction)
from hoppercas.model.expansion import equation_terms


def stress_order0(x0, delta):
    """T⁰ = (T⁰rr, T⁰rθ, T⁰θθ, T⁰φφ) from x0 = (σ⁰, ψ⁰).

    (3.2) with τ⁰ = σ⁰ sin δ (yield (2.8) at order r²) and T⁰φφ = p⁰ = σ⁰
    ((2.9) at order r: its left side is O(r)).
    """
    sigma0, psi0 = x0[0], x0[1]
    tau0 = sigma0 * ca.sin(delta)
    return ca.vertcat(
        sigma0 - tau0 * ca.cos(2 * psi0),
        -tau0 * ca.sin(2 * psi0),
        sigma0 + tau0 * ca.cos(2 * psi0),
        sigma0,
    )


def excess_phiphi1(theta, x0, delta, a):
    """T¹φφ − p¹ from (2.9) at order r²: (sin θ / a)(T⁰θθ − p⁰)."""
    sigma0, psi0 = x0[0], x0[1]
    return ca.sin(theta) / a * sigma0 * ca.sin(delta) * ca.cos(2 * psi0)


def sigma1(theta, x0, x1, delta, a):
    """σ¹ from (3.8): the yield condition (2.8) at order r³.

    With T¹φφ − p¹ = 2/3 (T¹φφ − σ¹) this gives
    σ¹ = (w cos 2ψ⁰ + z sin 2ψ⁰)/sin δ − (sin θ / 2a) σ⁰ sin δ cos 2ψ⁰.
    """
    psi0 = x0[1]
    w, z = x1[0], x1[1]
    p1_minus_sigma1 = 0.5 * excess_phiphi1(theta, x0, delta, a)
    return (w * ca.cos(2 * psi0) + z * ca.sin(2 * psi0)) / ca.sin(delta) - p1_minus_sigma1


def stress_order1(theta, x0, x1, delta, a):
    """T¹ = (T¹rr, T¹rθ, T¹θθ, T¹φφ) from x0 = (σ⁰, ψ⁰), x1 = (w, z).

    T¹rr = σ¹ − w, T¹rθ = −z, T¹θθ = σ¹ + w, and from (2.9)
    T¹φφ = p¹ + (sin θ/a) σ⁰ sin δ cos 2ψ⁰ = σ¹ + (3 sin θ / 2a) σ⁰ sin δ cos 2ψ⁰
    (the Appendix prints 1/3 instead of 3/2: a misprint).
    """
    w, z = x1[0], x1[1]
    s1 = sigma1(theta, x0, x1, delta, a)
    return ca.vertcat(s1 - w, -z, s1 + w, s1 + 1.5 * excess_phiphi1(theta, x0, delta, a))


def _mean(T):
    return (T[0] + T[2] + T[3]) / 3



def _equilibrium_order0(theta, T0, dT0):
    """(2.6), (2.7) at order r⁰ with ρg = 1; dT0 = dT⁰/dθ."""
    return ca.vertcat(
        2 * T0[0] + dT0[1] - T0[2] + ca.cos(theta),
        dT0[2] + 3 * T0[1] - ca.sin(theta),
    )


def _equilibrium_order1(theta, T0, T1, dT1, a):
    """(2.6), (2.7) at order r¹ (curvature terms s/(a + r s) expanded to 1/a)."""
    s, c = ca.sin(theta), ca.cos(theta)
    return ca.vertcat(
        3 * T1[0] + dT1[1] - T1[2] + s / a * (T0[0] - T0[3]) + c / a * T0[1],
        dT1[2] + 4 * T1[1] + s / a * T0[1] + c / a * (T0[2] - T0[3]),
    )



def order0_rhs(theta, x0, p):
    """dx0/dθ of the order-0 stress system (3.5); x0 = (σ⁰, ψ⁰)."""
    delta = p[DELTA]
    dx0 = ca.SX.sym("dx0", 2)
    T0 = stress_order0(x0, delta)
    residual = _equilibrium_order0(theta, T0, total_derivative(T0, theta, [(x0, dx0)]))
    return solve_affine(residual, dx0)


def order1_rhs(theta, x0, x1, p):
    """dx1/dθ of the order-1 stress system (rows 3–4 of (3.15)); x1 = (w, z)."""
    delta, a = p[DELTA], p[A_SCALE]
    dx0 = order0_rhs(theta, x0, p)
    dx1 = ca.SX.sym("dx1", 2)
    T0 = stress_order0(x0, delta)
    T1 = stress_order1(theta, x0, x1, delta, a)
    dT1 = total_derivative(T1, theta, [(x0, dx0), (x1, dx1)])
    return solve_affine(_equilibrium_order1(theta, T0, T1, dT1, a), dx1)


def flow_rule_ratio(theta, x0, x1, p):
    """k⁰, k¹ in T_rθ/(T_θθ − p) = k⁰ + r k¹ + O(r²)."""
    delta, a = p[DELTA], p[A_SCALE]
    T0 = stress_order0(x0, delta)
    T1 = stress_order1(theta, x0, x1, delta, a)
    d0 = T0[2] - _mean(T0)
    k0 = T0[1] / d0
    k1 = T1[1] / d0 - T0[1] * (T1[2] - _mean(T1)) / d0**2
    return k0, k1


def velocity_rhs(theta, x0, x1, xv, p):
    """dxv/dθ of the velocity system; xv = (v_r⁰, v_r¹, v_θ¹, flux⁰).

    (2.10) at order r⁻²:  v_r⁰' = 2 k⁰ v_r⁰                (= (3.12), k⁰ = −tan 2ψ⁰)
    (2.11) at order r⁻¹:  v_θ¹' = −v_r¹ − (sin θ/a) v_r⁰   (= (3.14))
    (2.10) at order r⁻¹:  v_r¹' = v_θ¹ + 2 k⁰ (v_θ¹' + v_r¹) + 2 k¹ v_r⁰   (replaces (3.13))
    flux⁰' = v_r⁰.
    """
    a = p[A_SCALE]
    k0, k1 = flow_rule_ratio(theta, x0, x1, p)
    v_r0, v_r1, v_theta1 = xv[0], xv[1], xv[2]
    dv_theta1 = -v_r1 - ca.sin(theta) / a * v_r0
    dv_r1 = v_theta1 + 2 * k0 * (dv_theta1 + v_r1) + 2 * k1 * v_r0
    return ca.vertcat(2 * k0 * v_r0, dv_r1, dv_theta1, v_r0)



def order1_bc(x0a, x1a, x0b, x1b, p):
    """(3.17): T¹rθ = μ T¹θθ at θ1 and T¹rθ = −μ T¹θθ at θ2."""
    delta, mu1, mu2, theta_w, a = unpack_parameters(p)
    T1a = stress_order1(-theta_w, x0a, x1a, delta, a)
    T1b = stress_order1(theta_w, x0b, x1b, delta, a)
    return ca.vertcat(wall_traction(-theta_w, T1a, mu1, -1), wall_traction(theta_w, T1b, mu2, +1))


def full_equation_terms(r, theta, x0, x1, xv, p, with_order1=True, phiphi_factor=1.5):
    """Terms of (2.6)–(2.11) (the library's one statement, :func:`hoppercas.model.expansion.equation_terms`)
    for the hand-derived truncated fields T = r T⁰ + r² T¹, v = v⁰/r + v¹ at numeric (r, θ):
    dict name → SX column.  ``phiphi_factor`` is the coefficient of (sin θ / a) σ⁰ sin δ cos 2ψ⁰ in
    T¹φφ − σ¹ (3/2; the appendix prints 1/3, a misprint the residual test must catch)."""
    delta, _, _, _, a = unpack_parameters(p)
    dx0 = order0_rhs(theta, x0, p)
    rates = [(x0, dx0)]
    T = r * stress_order0(x0, delta)
    v_r, v_theta = xv[0] / r, ca.SX(0)
    if with_order1:
        rates += [(x1, order1_rhs(theta, x0, x1, p)), (xv, velocity_rhs(theta, x0, x1, xv, p))]
        T1 = stress_order1(theta, x0, x1, delta, a)
        T1 = ca.vertcat(T1[0], T1[1], T1[2], sigma1(theta, x0, x1, delta, a)
                        + phiphi_factor * excess_phiphi1(theta, x0, delta, a))
        T = T + r**2 * T1
        v_r, v_theta = v_r + xv[1], xv[2]
    else:
        rates += [(xv, ca.vertcat(2 * flow_rule_ratio(theta, x0, x1, p)[0] * xv[0], 0, 0, xv[0]))]
    mean = _mean(T)

    def d_theta(e):
        return total_derivative(e, theta, rates)

    def d_r(e):
        return ca.jacobian(e, r)

    h = a + r * ca.sin(theta)
    terms = equation_terms(theta, 1 / r, ca.sin(theta) / h, ca.cos(theta) / h, [T[i] for i in range(4)], mean,
                           [T[0] - mean, T[2] - mean, T[3] - mean], [d_r(T[i]) for i in range(4)],
                           [d_theta(T[i]) for i in range(4)], [v_r, v_theta], [d_r(v_r), d_r(v_theta)],
                           [d_theta(v_r), d_theta(v_theta)], delta)
    return {name: ca.vertcat(*t) for name, t in terms.items()}


def functions() -> dict:
    """The oracle's equations as CasADi Functions, named and shaped as the library's
    (:func:`hoppercas.model.named.functions`)."""
    theta, r = ca.SX.sym("theta"), ca.SX.sym("r")
    p = ca.SX.sym("p", 5)
    x0, x1, xv = ca.SX.sym("x0", 2), ca.SX.sym("x1", 2), ca.SX.sym("xv", 4)
    x0b, x1b = ca.SX.sym("x0b", 2), ca.SX.sym("x1b", 2)
    delta, a = p[DELTA], p[A_SCALE]
    fns = {
        "order0_rhs": ca.Function("order0_rhs", [theta, x0, p], [order0_rhs(theta, x0, p)]),
        "order1_rhs": ca.Function("order1_rhs", [theta, x0, x1, p], [order1_rhs(theta, x0, x1, p)]),
        "velocity_rhs": ca.Function("velocity_rhs", [theta, x0, x1, xv, p], [velocity_rhs(theta, x0, x1, xv, p)]),
        "stress": ca.Function("stress", [theta, x0, x1, p], [stress_order0(x0, delta),
                                                              stress_order1(theta, x0, x1, delta, a),
                                                              sigma1(theta, x0, x1, delta, a)]),
        "order1_bc": ca.Function("order1_bc", [x0, x1, x0b, x1b, p], [order1_bc(x0, x1, x0b, x1b, p)]),
    }
    for with_order1, tag in ((False, "order0"), (True, "order01")):
        for factor, suffix in ((1.5, ""), (1 / 3, "_misprinted")):
            terms = full_equation_terms(r, theta, x0, x1, xv, p, with_order1, factor)
            fns[f"full_terms_{tag}{suffix}"] = ca.Function(f"full_terms_{tag}{suffix}", [r, theta, x0, x1, xv, p],
                                                          [terms[k] for k in ("2.6", "2.7", "2.8", "2.9", "2.10",
                                                                              "2.11")])
    return fns
