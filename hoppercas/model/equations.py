"""What every order shares: parameters, wall conditions, characteristic slopes and geometry.

Nothing here solves anything, and no order's equations are typed here: every order's right-hand
sides, closures and the full equations (2.6)–(2.11) come from the one generic derivation in
:mod:`hoppercas.model.expansion` (the hand-derived order-0/1 forms of the paper's appendix are a
test oracle, ``tests/oracle_order01.py``).  The module holds

* the parameter vector ``p = (delta, mu_insert, mu_hopper, theta_w, a)`` (:data:`PARAMETER_NAMES`)
  and its positions;
* the wall value ψ_w of (3.6), the order-0 condition (3.16), the friction condition (2.12) and the
  velocity conditions (3.18) with the flux normalisation of v_r⁰;
* the characteristic slopes (4.4)–(4.6) of a stress at a point;
* the insert's geometry (r_top, R, W, W/R from r*) re-exported from :mod:`hoppercas.model.geometry`,
  where it is stated;
* :func:`mapped`, a Function mapped over many points, built once.

Orders 0 and 1 as named CasADi Functions, taken from the generic derivation, are in
:mod:`hoppercas.model.named` (which imports the derivation; this module does not).

Units: ρ = g = 1 (stresses are in units of ρ g × length).  All angles are radians.
"""

from __future__ import annotations

import casadi as ca

from hoppercas.model.geometry import insert_geometry, r_top  # noqa: F401 (re-exported)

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
    "wall_determinant",
    "NEAR_SINGULAR_D",
    "order0_bc",
    "velocity_bc",
    "wall_traction",
    "total_derivative",
    "solve_affine",
    "sum_terms",
    "r_top",
    "insert_geometry",
    "characteristic_slopes_of",
    "characteristic_slopes_of_deviator",
    "FULL_EQUATIONS",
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


#: D_w below which a design is "near the stress singularity" (Φ → δ): the designs of problems/ have
#: D_w ≤ 0.05 there and ≥ 0.2 elsewhere.  Where D_w is this small the fields have a wall layer that
#: the fast path's fixed steps do not resolve (it declines), and the NLP rung starts with its staged
#: chain (docs/nlp.md, docs/sizing.md "Near Φ = δ").
NEAR_SINGULAR_D = 0.1


def wall_determinant(delta, mu_insert, mu_hopper):
    """D_w = min over both walls of D = cos 2ψ_w + sin δ, the determinant factor of (3.5) at the wall
    values ψ_w of (3.6): zero on the stress singularity (3.20), small as Φ → δ.  Floats or CasADi."""
    d_insert = ca.cos(2 * psi_wall(delta, mu_insert)) + ca.sin(delta)
    d_hopper = ca.cos(2 * psi_wall(delta, mu_hopper)) + ca.sin(delta)
    return ca.fmin(d_insert, d_hopper)


def _mean(T):
    return (T[0] + T[2] + T[3]) / 3


# ---------------------------------------------------------------------------
# Chain rule and 2x2 affine solves (the derivations' tools)
# ---------------------------------------------------------------------------

def total_derivative(expr, theta, states_and_rates):
    """d(expr)/dθ by the chain rule; states_and_rates = [(x, dx/dθ), ...]."""
    d = ca.jacobian(expr, theta)
    for x, dx in states_and_rates:
        d = d + ca.mtimes(ca.jacobian(expr, x), dx)
    return d


def solve_affine(residual, unknown):
    """Solve residual(unknown) = 0 for 1 or 2 unknowns on which it depends affinely (Cramer's rule)."""
    A = ca.jacobian(residual, unknown)
    b = ca.substitute(residual, unknown, ca.DM.zeros(unknown.numel()))
    if unknown.numel() == 1:
        return -b / A
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return ca.vertcat(A[1, 1] * b[0] - A[0, 1] * b[1], A[0, 0] * b[1] - A[1, 0] * b[0]) / (-det)


def sum_terms(terms):
    """terms[0] + terms[1] + … in that order (the terms of one equation, as its statement lists them)."""
    total = terms[0]
    for term in terms[1:]:
        total = total + term
    return total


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


def velocity_bc(xva, xvb):
    """(3.18) v_θ¹ = 0 on both walls, plus flux⁰(θ1) = 0 and flux⁰(θ2) = −1 (the normalisation of docs/notation.md)."""
    return ca.vertcat(xva[2], xvb[2], xva[3], xvb[3] + 1)


# ---------------------------------------------------------------------------
# Characteristics (Section 4.3, docs/notation.md)
# ---------------------------------------------------------------------------

CHARACTERISTIC_KINDS = ("stress", "velocity")
FAMILIES = ("downstream", "upstream")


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


_MAPPED: dict = {}


def mapped(fn: ca.Function, n: int) -> ca.Function:
    """``fn.map(n)``, built once per (function, n): numeric callers evaluate on many points."""
    key = (fn.name(), n)
    if key not in _MAPPED:
        _MAPPED[key] = fn.map(n)
    return _MAPPED[key]
