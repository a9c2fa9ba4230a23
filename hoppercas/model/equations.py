"""The equations, once: CasADi SX expressions every solver in hoppercas uses.

Nothing here solves anything.  The module holds

* the closure of the expansion T = r T⁰ + r² T¹, v = v⁰/r + v¹ (3.1): the
  stress components T⁰, T¹ from the state variables (σ⁰, ψ⁰, w, z) — yield
  condition (2.8) and flow rule (2.9) order by order;
* the equilibrium equations (2.6), (2.7) expanded to order r⁰ and r¹, written
  in stress *components*; the ODE right-hand sides (3.5) and rows 3–4 of
  (3.15) are obtained from them by CasADi's chain rule and a 2×2 solve, so the
  Sokolovskii algebra is never typed by hand;
* the velocity equations (3.12), (3.14) and the first-order flow rule derived
  from (2.10) (the printed (3.13) is wrong, see docs/derivation.md);
* boundary residuals (3.16)–(3.18) and the flux normalisation of v_r⁰;
* the full equations (2.6)–(2.11) as lists of terms, for the residual test;
* the characteristic slopes (4.4)–(4.6).

Units: ρ = g = 1 (stresses are in units of ρ g × length).  All angles are
radians.  The numeric parameter vector is ``p = (delta, mu_insert, mu_hopper,
theta_w, a)`` (:data:`PARAMETER_NAMES`).
"""

from __future__ import annotations

import math

import casadi as ca

__all__ = [
    "PARAMETER_NAMES",
    "DELTA",
    "MU_INSERT",
    "MU_HOPPER",
    "THETA_W",
    "A_SCALE",
    "scaled_friction",
    "ORDER0_STATES",
    "ORDER1_STATES",
    "VELOCITY_STATES",
    "psi_wall",
    "stress_order0",
    "sigma1",
    "stress_order1",
    "order0_rhs",
    "order1_rhs",
    "velocity_rhs",
    "order0_bc",
    "order1_bc",
    "velocity_bc",
    "full_equation_terms",
    "truncated_stress",
    "characteristic_slopes",
    "r_top",
    "insert_geometry",
    "characteristic_slopes_of",
    "characteristic_slopes_of_deviator",
    "FULL_EQUATIONS",
    "functions",
]

PARAMETER_NAMES = ("delta", "mu_insert", "mu_hopper", "theta_w", "a")
ORDER0_STATES = ("sigma0", "psi0")
ORDER1_STATES = ("w", "z")
#: ``flux0`` is the running integral of v_r⁰ over θ, used to normalise v_r⁰.
VELOCITY_STATES = ("v_r0", "v_r1", "v_theta1", "flux0")
FULL_EQUATIONS = ("2.6", "2.7", "2.8", "2.9", "2.10", "2.11")


#: Positions in ``p`` by name (one source: :data:`PARAMETER_NAMES`); code indexes ``p[THETA_W]``, never ``p[THETA_W]``.
DELTA, MU_INSERT, MU_HOPPER, THETA_W, A_SCALE = (PARAMETER_NAMES.index(n) for n in PARAMETER_NAMES)


def unpack_parameters(p):
    """Split ``p`` (length 5) into (delta, mu_insert, mu_hopper, theta_w, a)."""
    return tuple(p[i] for i in range(len(PARAMETER_NAMES)))


def scaled_friction(p, factor):
    """``p`` with both wall friction coefficients multiplied by ``factor`` (floats or CasADi)."""
    return ca.vertcat(*[p[i] * factor if i in (MU_INSERT, MU_HOPPER) else p[i] for i in range(len(PARAMETER_NAMES))])


def psi_wall(delta, mu):
    """ψ_w of (3.6): the wall value of ψ⁰ for internal friction δ and wall friction μ.

    Works on floats and on CasADi symbols.  This is the root of the order-0
    wall condition T_rθ = μ T_θθ with the smaller ψ; it needs atan μ ≤ δ.
    """
    phi = ca.atan(mu)
    return 0.5 * (phi + ca.asin(ca.sin(phi) / ca.sin(delta)))


# ---------------------------------------------------------------------------
# Closure: stress components from the state variables
# ---------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------
# Equilibrium (2.6), (2.7) order by order, in stress components
# ---------------------------------------------------------------------------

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


def total_derivative(expr, theta, states_and_rates):
    """d(expr)/dθ by the chain rule; states_and_rates = [(x, dx/dθ), ...]."""
    d = ca.jacobian(expr, theta)
    for x, dx in states_and_rates:
        d = d + ca.mtimes(ca.jacobian(expr, x), dx)
    return d


def solve_affine2(residual, unknown):
    """Solve residual(unknown) = 0 for a 2-vector on which it depends affinely (Cramer)."""
    A = ca.jacobian(residual, unknown)
    b = ca.substitute(residual, unknown, ca.DM.zeros(2))
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return ca.vertcat(A[1, 1] * b[0] - A[0, 1] * b[1], A[0, 0] * b[1] - A[1, 0] * b[0]) / (-det)


def order0_rhs(theta, x0, p):
    """dx0/dθ of the order-0 stress system (3.5); x0 = (σ⁰, ψ⁰)."""
    delta = p[DELTA]
    dx0 = ca.SX.sym("dx0", 2)
    T0 = stress_order0(x0, delta)
    residual = _equilibrium_order0(theta, T0, total_derivative(T0, theta, [(x0, dx0)]))
    return solve_affine2(residual, dx0)


def order1_rhs(theta, x0, x1, p):
    """dx1/dθ of the order-1 stress system (rows 3–4 of (3.15)); x1 = (w, z)."""
    delta, a = p[DELTA], p[A_SCALE]
    dx0 = order0_rhs(theta, x0, p)
    dx1 = ca.SX.sym("dx1", 2)
    T0 = stress_order0(x0, delta)
    T1 = stress_order1(theta, x0, x1, delta, a)
    dT1 = total_derivative(T1, theta, [(x0, dx0), (x1, dx1)])
    return solve_affine2(_equilibrium_order1(theta, T0, T1, dT1, a), dx1)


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


# ---------------------------------------------------------------------------
# Boundary conditions
# ---------------------------------------------------------------------------

def order0_bc(x0a, x0b, p):
    """(3.16): ψ⁰(θ1) = −ψ_w(insert), ψ⁰(θ2) = +ψ_w(hopper)."""
    delta, mu1, mu2 = p[DELTA], p[MU_INSERT], p[MU_HOPPER]
    return ca.vertcat(x0a[1] + psi_wall(delta, mu1), x0b[1] - psi_wall(delta, mu2))


def wall_traction(theta, T, mu, side):
    """(2.12) residual: T_rθ − μ T_θθ on the insert (side −1), T_rθ + μ T_θθ on the hopper (+1)."""
    return T[1] + side * mu * T[2]


def order1_bc(x0a, x1a, x0b, x1b, p):
    """(3.17): T¹rθ = μ T¹θθ at θ1 and T¹rθ = −μ T¹θθ at θ2."""
    delta, mu1, mu2, theta_w, a = unpack_parameters(p)
    T1a = stress_order1(-theta_w, x0a, x1a, delta, a)
    T1b = stress_order1(theta_w, x0b, x1b, delta, a)
    return ca.vertcat(wall_traction(-theta_w, T1a, mu1, -1), wall_traction(theta_w, T1b, mu2, +1))


def velocity_bc(xva, xvb):
    """(3.18) v_θ¹ = 0 on both walls, plus flux⁰(θ1) = 0 and flux⁰(θ2) = −1 (the normalisation of docs/notation.md)."""
    return ca.vertcat(xva[2], xvb[2], xva[3], xvb[3] + 1)


# ---------------------------------------------------------------------------
# The full equations (2.6)–(2.11), term by term (for the residual test)
# ---------------------------------------------------------------------------

def full_equation_terms(r, theta, x0, x1, xv, p, with_order1=True):
    """Terms of (2.6)–(2.11) for the truncated fields at (r, θ).

    The fields are T = r T⁰ + r² T¹ and v = v⁰/r + v¹ (order 0 alone when
    ``with_order1`` is False); θ-derivatives follow the coded ODEs.  The flow
    rule ratios (2.9), (2.10) are cross-multiplied.  Each equation's terms
    sum to zero for an exact solution.  Returns a dict name → SX column.
    """
    delta, _, _, _, a = unpack_parameters(p)
    dx0 = order0_rhs(theta, x0, p)
    rates = [(x0, dx0)]
    T = r * stress_order0(x0, delta)
    v_r = xv[0] / r
    v_theta = ca.SX(0)
    if with_order1:
        rates += [(x1, order1_rhs(theta, x0, x1, p)), (xv, velocity_rhs(theta, x0, x1, xv, p))]
        T = T + r**2 * stress_order1(theta, x0, x1, delta, a)
        v_r = v_r + xv[1]
        v_theta = xv[2]
    else:
        rates += [(xv, ca.vertcat(2 * flow_rule_ratio(theta, x0, x1, p)[0] * xv[0], 0, 0, xv[0]))]
    Trr, Trt, Ttt, Tpp = T[0], T[1], T[2], T[3]
    mean = _mean(T)

    def d_theta(e):
        return total_derivative(e, theta, rates)

    def d_r(e):
        return ca.jacobian(e, r)

    s, c = ca.sin(theta), ca.cos(theta)
    h = a + r * s
    return {
        "2.6": ca.vertcat(d_r(Trr), d_theta(Trt) / r, Trr / r, s / h * Trr, c / h * Trt, -Ttt / r, -s / h * Tpp, c),
        "2.7": ca.vertcat(d_r(Trt), d_theta(Ttt) / r, 2 * Trt / r, s / h * Trt, c / h * Ttt, -c / h * Tpp, -s),
        "2.8": ca.vertcat((Trr - mean) ** 2, (Ttt - mean) ** 2, (Tpp - mean) ** 2, 2 * Trt**2,
                          -2 * ca.sin(delta) ** 2 * mean**2),
        "2.9": ca.vertcat(s / h * v_r * (Ttt - mean), c / h * v_theta * (Ttt - mean),
                          -d_theta(v_theta) / r * (Tpp - mean), -v_r / r * (Tpp - mean)),
        "2.10": ca.vertcat(0.5 * d_r(v_theta) * (Ttt - mean), 0.5 * d_theta(v_r) / r * (Ttt - mean),
                           -0.5 * v_theta / r * (Ttt - mean), -d_theta(v_theta) / r * Trt, -v_r / r * Trt),
        "2.11": ca.vertcat(d_r(v_r), d_theta(v_theta) / r, v_r / r, s / h * v_r, c / h * v_theta),
    }


# ---------------------------------------------------------------------------
# Characteristics (Section 4.3, docs/notation.md)
# ---------------------------------------------------------------------------

CHARACTERISTIC_KINDS = ("stress", "velocity")
FAMILIES = ("downstream", "upstream")


def truncated_stress(r, theta, x0, x1, p, order):
    """T = r T⁰ (order 0) or r T⁰ + r² T¹ (order 1) at (r, θ), components (rr, rθ, θθ, φφ)."""
    delta, a = p[DELTA], p[A_SCALE]
    T = r * stress_order0(x0, delta)
    if order == 1:
        T = T + r**2 * stress_order1(theta, x0, x1, delta, a)
    return T


def r_top(theta_w_rad, a):
    """Distance from O of the insert's top (its vertex, on the axis) along θ1: a / sin θW (floats or CasADi)."""
    if isinstance(theta_w_rad, (ca.SX, ca.MX, ca.DM)) or isinstance(a, (ca.SX, ca.MX, ca.DM)):
        return a / ca.sin(theta_w_rad)
    return float(a) / math.sin(float(theta_w_rad))


def insert_geometry(r_star, theta_w_rad, a):
    """(R, W, W/R) of the insert whose bottom edge is at r* on θ1: floats or CasADi expressions.

    R = a − r* sin θW (base radius), W = 2 r* sin θW (horizontal gap to the wall).
    """
    s = ca.sin(theta_w_rad)
    R = a - r_star * s
    W = 2 * r_star * s
    return R, W, W / R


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
    if kind == "stress":
        # ψ depends on T only up to a positive factor: use T/r = T⁰ + r T¹ (r > 0), so the
        # order-0 slopes do not depend on r at all.
        S = stress_order0(x0, p[DELTA])
        if order == 1:
            S = S + r * stress_order1(theta, x0, x1, p[DELTA], p[A_SCALE])
        return characteristic_slopes_of(S, p[DELTA], kind)
    return characteristic_slopes_of(truncated_stress(r, theta, x0, x1, p, order), p[DELTA], kind)


def characteristic_slopes_of(S, delta, kind):
    """The slopes and margins of :func:`characteristic_slopes` from a stress S at the point.

    S (components rr, rθ, θθ, φφ) may be the stress or any positive multiple of it (T/r, say):
    both kinds of slope and margin are invariant under that scaling.  Used for the truncated
    stress of any order (:mod:`hoppercas.model.expansion`).
    """
    if kind == "stress":
        return characteristic_slopes_of_deviator(-(S[0] - S[2]) / 2, -S[1], delta)  # τ cos 2ψ, τ sin 2ψ
    T = S
    D = T[2] - _mean(T)
    root = ca.sqrt(T[1] ** 2 + D**2)
    margin = D / (ca.fabs(T[1]) + ca.fabs(D) + ca.fabs(_mean(T)))
    return (T[1] - root) / D, (T[1] + root) / D, margin, margin


def characteristic_slopes_of_deviator(X, Y, delta):
    """The stress characteristics' slopes and margins of :func:`characteristic_slopes_of` from
    X = τ cos 2ψ = −(S_rr − S_θθ)/2 and Y = τ sin 2ψ = −S_rθ of a stress S (or a positive multiple)
    at the point: all they depend on.  The expansion of order ≥ 2 gives X and Y directly from its
    states (:func:`hoppercas.model.expansion.truncated_scaled_deviator`), without σ^k, which cancels.
    """
    eps = ca.pi / 4 - delta / 2
    # tan ψ = Y / (τ + X) (|ψ| < π/2), so tan(ε ± ψ) is algebraic in T: the integrators'
    # inner loop then needs one square root per curve instead of atan2 and tan.
    R = ca.sqrt(X**2 + Y**2)  # τ
    c = X + R  # 2τ cos²ψ
    t_eps = ca.tan(eps)
    # cos ψ = c/q and sin ψ = Y/q with q = √(2τc): the margins cos(ε ± ψ) without atan2 and cos.
    q = ca.sqrt(2 * R * c)
    cos_e, sin_e = ca.cos(eps), ca.sin(eps)
    return (-(t_eps * c + Y) / (c - t_eps * Y), (t_eps * c - Y) / (c + t_eps * Y),
            (cos_e * c - sin_e * Y) / q, (cos_e * c + sin_e * Y) / q)


# ---------------------------------------------------------------------------
# CasADi Functions with named inputs and outputs (built once, cached)
# ---------------------------------------------------------------------------

_FUNCTIONS: dict[str, ca.Function] = {}


def _build_functions() -> dict[str, ca.Function]:
    theta = ca.SX.sym("theta")
    r = ca.SX.sym("r")
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    x0 = ca.SX.sym("x0", 2)
    x1 = ca.SX.sym("x1", 2)
    xv = ca.SX.sym("xv", 4)
    x0b, x1b, xvb = ca.SX.sym("x0b", 2), ca.SX.sym("x1b", 2), ca.SX.sym("xvb", 4)
    delta, a = p[DELTA], p[A_SCALE]
    fns = {
        "order0_rhs": ca.Function("order0_rhs", [theta, x0, p], [order0_rhs(theta, x0, p)],
                                  ["theta", "x0", "p"], ["dx0"]),
        "order1_rhs": ca.Function("order1_rhs", [theta, x0, x1, p], [order1_rhs(theta, x0, x1, p)],
                                  ["theta", "x0", "x1", "p"], ["dx1"]),
        "velocity_rhs": ca.Function("velocity_rhs", [theta, x0, x1, xv, p],
                                    [velocity_rhs(theta, x0, x1, xv, p)],
                                    ["theta", "x0", "x1", "xv", "p"], ["dxv"]),
        "stress": ca.Function("stress", [theta, x0, x1, p],
                              [stress_order0(x0, delta), stress_order1(theta, x0, x1, delta, a),
                               sigma1(theta, x0, x1, delta, a)],
                              ["theta", "x0", "x1", "p"], ["T0", "T1", "sigma1"]),
        "order0_bc": ca.Function("order0_bc", [x0, x0b, p], [order0_bc(x0, x0b, p)],
                                 ["x0a", "x0b", "p"], ["residual"]),
        "order1_bc": ca.Function("order1_bc", [x0, x1, x0b, x1b, p], [order1_bc(x0, x1, x0b, x1b, p)],
                                 ["x0a", "x1a", "x0b", "x1b", "p"], ["residual"]),
        "velocity_bc": ca.Function("velocity_bc", [xv, xvb], [velocity_bc(xv, xvb)],
                                   ["xva", "xvb"], ["residual"]),
    }
    lnr = ca.SX.sym("ln_r")
    for kind in CHARACTERISTIC_KINDS:
        for order in (0, 1):
            fns[f"characteristic_{kind}_order{order}"] = ca.Function(
                f"characteristic_{kind}_order{order}", [lnr, theta, x0, x1, p],
                list(characteristic_slopes(ca.exp(lnr), theta, x0, x1, p, kind, order)),
                ["ln_r", "theta", "x0", "x1", "p"], ["down", "up", "margin_down", "margin_up"])
    for with_order1, tag in ((False, "order0"), (True, "order01")):
        terms = full_equation_terms(r, theta, x0, x1, xv, p, with_order1)
        fns[f"full_terms_{tag}"] = ca.Function(
            f"full_terms_{tag}", [r, theta, x0, x1, xv, p], [terms[k] for k in FULL_EQUATIONS],
            ["r", "theta", "x0", "x1", "xv", "p"], [f"eq{k.replace('.', '_')}" for k in FULL_EQUATIONS])
    return fns


_MAPPED: dict = {}


def mapped(fn: ca.Function, n: int) -> ca.Function:
    """``fn.map(n)``, built once per (function, n): numeric callers evaluate on many points."""
    key = (fn.name(), n)
    if key not in _MAPPED:
        _MAPPED[key] = fn.map(n)
    return _MAPPED[key]


def functions() -> dict[str, ca.Function]:
    """The named CasADi Functions of this module (built on first use)."""
    if not _FUNCTIONS:
        _FUNCTIONS.update(_build_functions())
    return _FUNCTIONS
