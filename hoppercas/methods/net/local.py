"""The full stress equations (2.6)–(2.8) with a hoop-stress closure, and the characteristic net's local step.

Everything here is a CasADi SX expression built from :func:`hoppercas.model.expansion.equation_terms`
(the one statement of (2.6)–(2.11)) evaluated at a numeric point (r, θ): no equation is typed again.
docs/fullfield.md derives what is coded.

* Unknowns u = (σ, ψ): T_rr = σ − τ cos 2ψ, T_rθ = −τ sin 2ψ, T_θθ = σ + τ cos 2ψ (σ the in-plane mean
  stress, ψ the principal-direction angle of the paper's (3.2)).
* Closure T_φφ − p = χ (T_θθ − p) with χ = c_χ r sin θ / a (``c_chi`` = 0: T_φφ = p; 1: the
  curvature closure, which is (2.9) through order 1).  Then T_φφ = σ + d, d = 3χ τ cos 2ψ / (2 + χ),
  and τ is the positive root of (2.8), a quadratic in τ (coefficients read off the coded terms).
* (2.6), (2.7) times r, with ρ = ln r: E = A u_ρ + B u_θ + c = 0 (A, B, c by CasADi's jacobian).
  Characteristics d ρ/dθ = κ with det(A − κ B) = 0 (κ₋ < κ₊), and along each the compatibility
  relation g·du + h dθ = 0 with g = l B, h = l c, l the left null vector of A − κ B.

The parameter vector of this module is ``P = (delta, mu_insert, mu_hopper, theta_w, inv_a, c_chi)``
(radians; inv_a = 1/a, 0 for the planar wedge a → ∞).  A node is the column (θ, ρ, σ, ψ).
"""

from __future__ import annotations

import casadi as ca

from hoppercas.model import equations
from hoppercas.model.expansion import equation_terms

__all__ = ["NET_PARAMETER_NAMES", "N_P", "stress", "equilibrium", "coefficients", "functions", "row_function",
           "march_function", "CORRECTOR_ITERATIONS", "WALL_NEWTON_ITERATIONS"]

NET_PARAMETER_NAMES = ("delta", "mu_insert", "mu_hopper", "theta_w", "inv_a", "c_chi")
N_P = len(NET_PARAMETER_NAMES)
DELTA, MU_INSERT, MU_HOPPER, THETA_W, INV_A, C_CHI = range(N_P)
#: Corrector passes of the local step after the Euler predictor (each re-averages the coefficients at the
#: new node; the fixed point converges at a rate O(h), so three passes leave an O(h⁵) local error, below
#: the method's O(h³)).
CORRECTOR_ITERATIONS = 3
#: Newton iterations for ψ on a wall (exact in one for c_χ = 0, where the root is ψ_w of (3.6)).
WALL_NEWTON_ITERATIONS = 3


def _chi(r, theta, P):
    return P[C_CHI] * r * ca.sin(theta) * P[INV_A]


def _closure(sigma, psi, tau, chi):
    """(T (4), p, D (3)) from σ, ψ, τ and the hoop closure χ."""
    c2, s2 = ca.cos(2 * psi), ca.sin(2 * psi)
    d = 3 * chi * tau * c2 / (2 + chi)
    T = [sigma - tau * c2, -tau * s2, sigma + tau * c2, sigma + d]
    return T, sigma + d / 3, [-tau * c2 - d / 3, tau * c2 - d / 3, 2 * d / 3]


def _terms(r, theta, T, p, D, dT_dr, dT_dtheta, P):
    """The coded terms of (2.6)–(2.8) at the numeric point (r, θ) (velocities zero: unused)."""
    inv_a = P[INV_A]
    h_inv = inv_a / (1 + r * ca.sin(theta) * inv_a)  # 1/(a + r sin θ), 0 for a → ∞
    zero = ca.SX(0)
    return equation_terms(theta, 1 / r, ca.sin(theta) * h_inv, ca.cos(theta) * h_inv, T, p, D, dT_dr, dT_dtheta,
                          (zero, zero), (zero, zero), (zero, zero), P[DELTA])


def tau_of(sigma, psi, r, theta, P):
    """τ (SX) from the yield condition (2.8) under the closure: the positive root of a quadratic in τ."""
    t = ca.SX.sym("tau_")
    T, p, D = _closure(sigma, psi, t, _chi(r, theta, P))
    four = [ca.SX(0)] * 4
    q = equations.sum_terms(_terms(r, theta, T, p, D, four, four, P)["2.8"])
    C = ca.substitute(q, t, 0)
    B = ca.substitute(ca.jacobian(q, t), t, 0)
    A = ca.substitute(ca.hessian(q, t)[0], t, 0) / 2
    return (-B + ca.sqrt(B**2 - 4 * A * C)) / (2 * A)


def stress(u, r, theta, P):
    """T = (T_rr, T_rθ, T_θθ, T_φφ) (SX 4-list), p and D at (r, θ) for u = (σ, ψ)."""
    tau = tau_of(u[0], u[1], r, theta, P)
    return _closure(u[0], u[1], tau, _chi(r, theta, P))


def equilibrium(rho, theta, u, du_drho, du_dtheta, P, source=None):
    """E = r × ((2.6), (2.7)) (SX 2-vector) for u(ρ, θ), ρ = ln r; ``source`` (2,) is added to E."""
    r = ca.exp(rho)
    T, p, D = stress(u, r, theta, P)
    Tv = ca.vertcat(*T)
    J = ca.jacobian(Tv, u)
    dT_dr = J @ (du_drho / r) + ca.jacobian(Tv, rho) / r
    dT_dt = J @ du_dtheta + ca.jacobian(Tv, theta)
    terms = _terms(r, theta, T, p, D, [dT_dr[i] for i in range(4)], [dT_dt[i] for i in range(4)], P)
    E = r * ca.vertcat(equations.sum_terms(terms["2.6"]), equations.sum_terms(terms["2.7"]))
    return E if source is None else E + source


def coefficients(rho, theta, u, P, source=None):
    """(κ₋, κ₊, g₋ (2), h₋, g₊ (2), h₊): slopes dρ/dθ and compatibility relations g·du + h dθ = 0."""
    ur, ut = ca.SX.sym("u_rho", 2), ca.SX.sym("u_theta", 2)
    E = equilibrium(rho, theta, u, ur, ut, P, source)
    A = ca.substitute(ca.jacobian(E, ur), ca.vertcat(ur, ut), ca.DM.zeros(4))
    B = ca.substitute(ca.jacobian(E, ut), ca.vertcat(ur, ut), ca.DM.zeros(4))
    c = ca.substitute(E, ca.vertcat(ur, ut), ca.DM.zeros(4))
    a2 = B[0, 0] * B[1, 1] - B[0, 1] * B[1, 0]
    a1 = -(A[0, 0] * B[1, 1] + A[1, 1] * B[0, 0] - A[0, 1] * B[1, 0] - A[1, 0] * B[0, 1])
    a0 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    mid = -a1 / (2 * a2)
    half = ca.sqrt(a1**2 - 4 * a2 * a0) / (2 * ca.fabs(a2))
    out = []
    for kappa in (mid - half, mid + half):
        M = A - kappa * B
        l = ca.horzcat(M[1, 0], -M[0, 0])
        norm = ca.sqrt(l[0] ** 2 + l[1] ** 2)
        l = l / norm
        g = l @ B
        h = l @ c
        out.append((kappa, g, h))
    (km, gm, hm), (kp, gp, hp) = out
    return km, kp, gm.T, hm, gp.T, hp


def _wall_psi(r, theta, P, mu, side, psi_start):
    """ψ on a wall from (2.12) T_rθ + side μ T_θθ = 0 (homogeneous in σ: solved at σ = 1), Newton."""
    psi = psi_start
    for _ in range(WALL_NEWTON_ITERATIONS):
        x = ca.SX.sym("psi_")
        T, _, _ = stress(ca.vertcat(1, x), r, theta, P)
        f = equations.wall_traction(theta, T, mu, side)
        df = ca.jacobian(f, x)
        psi = ca.substitute(x - f / df, x, psi)
    return psi


def _solve2(M, b):
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    return ca.vertcat(M[1, 1] * b[0] - M[0, 1] * b[1], M[0, 0] * b[1] - M[1, 0] * b[0]) / det


_FUNCTIONS: dict = {}


def functions(with_source: bool = False) -> dict:
    """Named SX Functions: ``coef`` (ρ, θ, u, P[, s]) → coefficients; ``slopes`` (ρ, θ, u, P[, s]) →
    (κ₋, κ₊); ``interior`` (L, U, P) → node;
    ``insert`` (U, P) → node on θ1; ``hopper`` (L, P) → node on θ2; ``stress`` (ρ, θ, u, P) → T (4),
    ``residual`` (ρ, θ, u, u_ρ, u_θ, P) → E (2).  With ``with_source`` every Function takes the
    manufactured-solution source's parameters ``S`` (6,) after P (see :func:`manufactured_source`)."""
    key = bool(with_source)
    if key in _FUNCTIONS:
        return _FUNCTIONS[key]
    rho, theta = ca.SX.sym("rho"), ca.SX.sym("theta")
    u = ca.SX.sym("u", 2)
    P = ca.SX.sym("P", N_P)
    S = ca.SX.sym("S", 6) if with_source else None
    extra = [S] if with_source else []

    def src(rho_, theta_):
        return manufactured_source(rho_, theta_, P, S) if with_source else None

    ur, ut = ca.SX.sym("u_rho", 2), ca.SX.sym("u_theta", 2)
    coef = ca.Function("net_coef", [rho, theta, u, P] + extra,
                       list(coefficients(rho, theta, u, P, src(rho, theta))),
                       ["rho", "theta", "u", "P"] + ["S"] * with_source, ["km", "kp", "gm", "hm", "gp", "hp"])
    km_, kp_ = coefficients(rho, theta, u, P, src(rho, theta))[:2]
    T, _, _ = stress(u, ca.exp(rho), theta, P)
    fns = {"coef": coef,
           "slopes": ca.Function("net_slopes" + "_s" * with_source, [rho, theta, u, P] + extra,
                                 [ca.vertcat(km_, kp_)], ["rho", "theta", "u", "P"] + ["S"] * with_source,
                                 ["k"]),
           "stress": ca.Function("net_stress", [rho, theta, u, P], [ca.vertcat(*T)], ["rho", "theta", "u", "P"],
                                 ["T"]),
           "residual": ca.Function("net_residual", [rho, theta, u, ur, ut, P] + extra,
                                   [equilibrium(rho, theta, u, ur, ut, P, src(rho, theta))])}

    def c_at(node):
        return coef(node[1], node[0], node[2:4], P, *extra)

    # -- interior node: L on the − characteristic (left), U on the + characteristic (right) ---------
    L, U = ca.SX.sym("L", 4), ca.SX.sym("U", 4)
    cL, cU = c_at(L), c_at(U)
    km, kp, gm, hm, gp, hp = cL[0], cU[1], cL[2], cL[3], cU[4], cU[5]
    X = None
    for it in range(CORRECTOR_ITERATIONS + 1):
        if X is not None:
            cX = c_at(X)
            km, kp = (cL[0] + cX[0]) / 2, (cU[1] + cX[1]) / 2
            gm, hm, gp, hp = (cL[2] + cX[2]) / 2, (cL[3] + cX[3]) / 2, (cU[4] + cX[4]) / 2, (cU[5] + cX[5]) / 2
        th = (U[1] - L[1] + km * L[0] - kp * U[0]) / (km - kp)
        rh = L[1] + km * (th - L[0])
        M = ca.vertcat(gm.T, gp.T)
        b = ca.vertcat(gm.T @ L[2:4] - hm * (th - L[0]), gp.T @ U[2:4] - hp * (th - U[0]))
        X = ca.vertcat(th, rh, _solve2(M, b))
    fns["interior"] = ca.Function("net_interior", [L, U, P] + extra, [X], ["L", "U", "P"] + ["S"] * with_source,
                                  ["X"])

    # -- wall nodes ---------------------------------------------------------------------------------
    for name, side, mu_i, fam in (("insert", -1, MU_INSERT, "+"), ("hopper", +1, MU_HOPPER, "-")):
        Q = ca.SX.sym("Q", 4)
        cQ = c_at(Q)
        th = side * P[THETA_W]
        psi0 = side * equations.psi_wall(P[DELTA], P[mu_i])
        k_, g_, h_ = (cQ[1], cQ[4], cQ[5]) if fam == "+" else (cQ[0], cQ[2], cQ[3])
        X = None
        for it in range(CORRECTOR_ITERATIONS + 1):
            if X is not None:
                cX = c_at(X)
                if fam == "+":
                    k_, g_, h_ = (cQ[1] + cX[1]) / 2, (cQ[4] + cX[4]) / 2, (cQ[5] + cX[5]) / 2
                else:
                    k_, g_, h_ = (cQ[0] + cX[0]) / 2, (cQ[2] + cX[2]) / 2, (cQ[3] + cX[3]) / 2
            rh = Q[1] + k_ * (th - Q[0])
            psi = _wall_psi(ca.exp(rh), th, P, P[mu_i], side, psi0)
            sig = Q[2] - (g_[1] * (psi - Q[3]) + h_ * (th - Q[0])) / g_[0]
            X = ca.vertcat(th, rh, sig, psi)
        fns[name] = ca.Function(f"net_{name}", [Q, P] + extra, [X], ["Q", "P"] + ["S"] * with_source, ["X"])
        fns[f"{name}_psi"] = ca.Function(f"net_{name}_psi", [rho, P], [_wall_psi(ca.exp(rho), th, P, P[mu_i], side,
                                                                                 psi0)], ["rho", "P"], ["psi"])
    _FUNCTIONS[key] = fns
    return fns


def manufactured_source(rho, theta, P, S):
    """−E(u*) for the manufactured field u* = (σ*, ψ*) with parameters S (6,):

    σ* = r (S0 + S1 θ + S2 sin ρ), ψ* = ψ_lin(θ) + S3 sin(π (θ − θ1)/(2θW)) cos(S4 ρ) + 0·S5, where ψ_lin
    joins the walls' ψ_w of (3.6) linearly (so (2.12) holds on both walls for c_χ = 0).  Adding it to E
    makes u* an exact solution of the forced equations.
    """
    th1, tw = -P[THETA_W], P[THETA_W]
    r = ca.exp(rho)
    pw1 = -equations.psi_wall(P[DELTA], P[MU_INSERT])
    pw2 = equations.psi_wall(P[DELTA], P[MU_HOPPER])
    sig = r * (S[0] + S[1] * theta + S[2] * ca.sin(rho))
    psi = pw1 + (pw2 - pw1) * (theta - th1) / (2 * tw) + S[3] * ca.sin(ca.pi * (theta - th1) / (2 * tw)) \
        * ca.cos(S[4] * rho) + 0 * S[5]
    u = ca.vertcat(sig, psi)
    us, urs, uts = ca.SX.sym("us", 2), ca.SX.sym("urs", 2), ca.SX.sym("uts", 2)
    E = equilibrium(rho, theta, us, urs, uts, P)
    E = ca.substitute(E, ca.vertcat(us, urs, uts), ca.vertcat(u, ca.jacobian(u, rho), ca.jacobian(u, theta)))
    return -E


def manufactured_field(rho, theta, P, S):
    """u* (numeric) of :func:`manufactured_source`."""
    import math

    th1, tw = -P[THETA_W], P[THETA_W]
    pw1 = -float(equations.psi_wall(P[DELTA], P[MU_INSERT]))
    pw2 = float(equations.psi_wall(P[DELTA], P[MU_HOPPER]))
    import numpy as np

    r = np.exp(rho)
    sig = r * (S[0] + S[1] * theta + S[2] * np.sin(rho))
    psi = pw1 + (pw2 - pw1) * (theta - th1) / (2 * tw) + S[3] * np.sin(math.pi * (theta - th1) / (2 * tw)) \
        * np.cos(S[4] * rho)
    return sig, psi


_ROWS: dict = {}


def row_function(N: int, with_source: bool = False) -> ca.Function:
    """One − characteristic of the net from the one above: (row (4, N+1), P[, S]) → row (4, N+1).

    Node 0 on the insert wall (from the row above's node 1 along its + characteristic), nodes 1 … N−1
    interior (L: this row's node to the left, U: the row above's node to the right), node N on the
    hopper wall (from this row's node N−1 along the − characteristic).
    """
    key = (N, bool(with_source))
    if key in _ROWS:
        return _ROWS[key]
    f = functions(with_source)
    prev = ca.MX.sym("prev", 4, N + 1)
    P = ca.MX.sym("P", N_P)
    extra = [ca.MX.sym("S", 6)] if with_source else []
    cols = [f["insert"](prev[:, 1], P, *extra)]
    for i in range(1, N):
        cols.append(f["interior"](cols[-1], prev[:, i + 1], P, *extra))
    cols.append(f["hopper"](cols[-1], P, *extra))
    row = ca.horzcat(*cols)
    fn = ca.Function(f"net_row{N}", [prev, P] + extra, [row], ["prev", "P"] + ["S"] * with_source, ["row"])
    _ROWS[key] = fn
    return fn


_MARCH: dict = {}


def march_function(N: int, rows: int, with_source: bool = False) -> ca.Function:
    """``rows`` rows of the net at once: (row (4, N+1), P[, S]) → rows (4, (N+1) rows) (mapaccum)."""
    key = (N, rows, bool(with_source))
    if key not in _MARCH:
        _MARCH[key] = row_function(N, with_source).mapaccum(f"net_march{N}_{rows}", rows, [0], [0])
    return _MARCH[key]
