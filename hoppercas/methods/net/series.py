"""The expansion T = Σ r^(k+1) T^k(θ) under a hoop-stress closure, to any order, and its solution.

The closure T_φφ − p = χ (T_θθ − p), χ = c_χ r sin θ / a, replaces the flow rule (2.9): at order
r^(k+1) it gives e_k = T^k_φφ − p^k = c_χ (sin θ / a) (T^(k−1)_θθ − p^(k−1)) (e_0 = 0).  With c_χ = 1
this is (2.9) through order 1 (docs/fullfield.md); c_χ = 0 gives T_φφ = p at every order.  The rest
is the derivation of :mod:`hoppercas.model.expansion` (its :class:`~hoppercas.model.expansion.Series`
arithmetic on :func:`~hoppercas.model.expansion.equation_terms`): σ^k from (2.8) at r^(k+2), the rates of
(w_k, z_k) (of (σ⁰, ψ⁰) at k = 0) from (2.6), (2.7) at r^k.  No velocities enter.

:func:`solve_series` solves the stacked boundary-value problem (3.16), (2.12) order by order on a
fixed RK4 grid (shooting: a secant on σ⁰(θ1), then one linear solve per order).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas.methods.net.fastcall import Buffered, compiled
from hoppercas.model import equations
from hoppercas.model.expansion import Series, equation_terms
from hoppercas.model.equations import A_SCALE, DELTA, MU_HOPPER, MU_INSERT, THETA_W
from hoppercas.results import hermite_interpolate

__all__ = ["closure_series_functions", "solve_series", "SeriesField", "RK4_STEPS"]

#: RK4 steps over the gap for the series' coefficients (error ~ (2θW/steps)⁴: 1e-9 relative at θW 35°).
RK4_STEPS = 240


class _ClosureDerivation:
    def __init__(self, c_chi: float):
        self.c_chi = float(c_chi)
        self.theta = ca.SX.sym("theta")
        self.p = ca.SX.sym("p", len(equations.PARAMETER_NAMES))
        self.x, self.rate, self.T, self.pm, self.D, self.dT = {}, {}, {}, {}, {}, {}
        self.done = -1

    def sym(self, k):
        if k not in self.x:
            self.x[k] = ca.SX.sym(f"x{k}", 2)
        return self.x[k]

    def d_theta(self, expr, extra=()):
        syms = [self.x[j] for j in self.rate] + [s for s, _ in extra]
        rates = [self.rate[j] for j in self.rate] + [r for _, r in extra]
        d = ca.jacobian(expr, self.theta)
        if syms:
            d = d + ca.jtimes(expr, ca.vertcat(*syms), ca.vertcat(*rates))
        return d

    def _terms(self, k, cap, Tk, pk, Dk, dTk=None):
        T = [Series(1, [self.T[j][i] for j in range(k)] + [Tk[i]], cap) for i in range(4)]
        D = [Series(1, [self.D[j][i] for j in range(k)] + [Dk[i]], cap) for i in range(3)]
        p = Series(1, [self.pm[j] for j in range(k)] + [pk], cap)
        if dTk is None:
            dT = [Series(1, [], cap)] * 4
        else:
            dT = [Series(1, [self.dT[j][i] for j in range(k)] + [dTk[i]], cap) for i in range(4)]
        zero = Series(-1, [0] * (k + 1), cap)
        theta, a = self.theta, self.p[A_SCALE]
        inv_h = Series(0, [a, ca.sin(theta)] + [0] * cap, cap).inverse()
        return equation_terms(theta, Series.power(-1, cap), inv_h * ca.sin(theta), inv_h * ca.cos(theta), T, p, D,
                              [t.d_r() for t in T], dT, [zero, zero], [zero, zero], [zero, zero], self.p[DELTA])

    def derive(self, k):
        if k <= self.done:
            return
        self.derive(k - 1) if k > 0 else None
        cap = k + 3
        xk = self.sym(k)
        if k == 0:
            tau = ca.SX.sym("tau0")
            sig = xk[0]
            e_k = ca.SX(0)
        else:
            sig = ca.SX.sym(f"sigma{k}")
            e_k = self.c_chi * ca.sin(self.theta) / self.p[A_SCALE] * self.D[k - 1][1]

        def closure(sigma_, w, z):
            return ([sigma_ - w, -z, sigma_ + w, sigma_ + 1.5 * e_k], sigma_ + 0.5 * e_k,
                    [-w - 0.5 * e_k, w - 0.5 * e_k, e_k])

        if k == 0:
            w, z = tau * ca.cos(2 * xk[1]), tau * ca.sin(2 * xk[1])
        else:
            w, z = xk[0], xk[1]
        Tk, pk, Dk = closure(sig, w, z)
        c8 = equations.sum_terms(self._terms(k, cap, Tk, pk, Dk)["2.8"]).coeff(2 + k)
        if k == 0:
            q = ca.substitute(c8, sig, 1)
            A = ca.substitute(ca.hessian(q, tau)[0], tau, 0) / 2
            tau_k = sig * ca.sqrt(-ca.substitute(q, tau, 0) / A)
            w, z = tau_k * ca.cos(2 * xk[1]), tau_k * ca.sin(2 * xk[1])
            sigma_k = sig
        else:
            sigma_k = equations.solve_affine(c8, sig)
        Tk, pk, Dk = closure(sigma_k, w, z)
        dxk = ca.SX.sym(f"dx{k}", 2)
        dTk = [self.d_theta(t, [(xk, dxk)]) for t in Tk]
        terms = self._terms(k, cap, Tk, pk, Dk, dTk)
        res = ca.vertcat(equations.sum_terms(terms["2.6"]).coeff(k), equations.sum_terms(terms["2.7"]).coeff(k))
        self.rate[k] = equations.solve_affine(res, dxk)
        self.T[k], self.pm[k], self.D[k] = Tk, pk, Dk
        self.dT[k] = [self.d_theta(t) for t in Tk]
        self.done = k


_FUNCTIONS: dict = {}


def closure_series_functions(K: int, c_chi: float) -> dict:
    """CasADi Functions of the closure series to order K: ``rhs`` (θ, X (2K+2), p) → dX/dθ and
    ``T`` (θ, X, p) → T^k (4, K+1), X = (σ⁰, ψ⁰, w₁, z₁, …, w_K, z_K), p the project's 5-vector."""
    key = (int(K), float(c_chi))
    if key in _FUNCTIONS:
        return _FUNCTIONS[key]
    d = _DERIVATIONS.setdefault(float(c_chi), _ClosureDerivation(c_chi))
    d.derive(K)
    X = ca.vertcat(*[d.sym(k) for k in range(K + 1)])
    rate = ca.vertcat(*[d.rate[k] for k in range(K + 1)])
    T = ca.horzcat(*[ca.vertcat(*d.T[k]) for k in range(K + 1)])
    out = {"rhs": ca.Function(f"closure{c_chi:g}_rhs{K}", [d.theta, X, d.p], [ca.cse(rate)]),
           "T": ca.Function(f"closure{c_chi:g}_T{K}", [d.theta, X, d.p], [T])}
    # one RK4 sweep over the gap, 2 columns at once (the shooting's two trial starts)
    n = RK4_STEPS
    x0 = ca.MX.sym("x0", X.numel())
    p = ca.MX.sym("p", 5)
    th, h = ca.MX.sym("th"), ca.MX.sym("h")
    f = out["rhs"]
    k1 = f(th, x0, p)
    k2 = f(th + h / 2, x0 + h / 2 * k1, p)
    k3 = f(th + h / 2, x0 + h / 2 * k2, p)
    k4 = f(th + h, x0 + h * k3, p)
    step = ca.Function("rk4", [x0, th, h, p], [x0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    acc = ca.Function("rk4acc", [x0, th, h, p], [step(x0, th, h, p)]).mapaccum(
        f"closure{c_chi:g}_sweep{K}".replace(".", "_"), n, [0], [0])
    out["sweep"] = acc
    _FUNCTIONS[key] = out
    return out


_DERIVATIONS: dict = {}


@dataclass(frozen=True)
class SeriesField:
    """The closure series' coefficients on the RK4 grid, with Hermite interpolants.

    Attributes
    ----------
    order : int
    c_chi : float
    theta : (n+1,) ndarray, radians
    X, dX : (2K+2, n+1) ndarrays: states and their θ-rates
    p : (5,) ndarray, the project's parameter vector
    bc_residual : float
        Largest boundary residual (3.16), (2.12) at θ2 over the orders.
    T_nodes : (4, K+1, n+1) ndarray or None
        T^k at the nodes (:meth:`coefficients` there), computed by :func:`solve_series`.
    """

    order: int
    c_chi: float
    theta: np.ndarray = field(repr=False)
    X: np.ndarray = field(repr=False)
    dX: np.ndarray = field(repr=False)
    p: np.ndarray = field(repr=False)
    bc_residual: float = math.nan
    T_nodes: np.ndarray | None = field(default=None, repr=False, compare=False)

    def coefficients(self, theta):
        """T^k (4, K+1, m) at θ (radians, (m,))."""
        theta = np.clip(np.atleast_1d(np.asarray(theta, dtype=float)), self.theta[0], self.theta[-1])
        x = hermite_interpolate(self.theta, self.X, self.dX, theta)
        fn = equations.mapped(closure_series_functions(self.order, self.c_chi)["T"], theta.size)
        T = fn(theta[None, :], x, self.p).full()  # (4, (K+1) m), blocks of K+1 per point
        return T.reshape(4, theta.size, self.order + 1).transpose(0, 2, 1)

    @functools.cached_property
    def table(self):
        """Cubic splines of T^k(θ) (4 (K+1) rows) through the RK4 nodes: evaluated without CasADi."""
        from scipy.interpolate import CubicSpline

        C = self.coefficients(self.theta) if self.T_nodes is None else self.T_nodes  # (4, K+1, n+1)
        return CubicSpline(self.theta, C.reshape(-1, self.theta.size), axis=1)

    def stress(self, r, theta, order=None):
        """T = Σ_{k ≤ order} r^(k+1) T^k at points (r, θ) ((m,) each): (4, m).  T^k from cubic splines
        through the RK4 nodes (error O(h⁴), h = 2θW / RK4_STEPS)."""
        K = self.order if order is None else order
        r = np.atleast_1d(np.asarray(r, dtype=float))
        theta = np.clip(np.atleast_1d(np.asarray(theta, dtype=float)), self.theta[0], self.theta[-1])
        C = self.table(theta).reshape(4, self.order + 1, theta.size)
        powers = r[None, :] ** (np.arange(K + 1)[:, None] + 1)  # (K+1, m)
        return np.einsum("ikm,km->im", C[:, :K + 1, :], powers)


_NUMERIC: dict = {}


def _numeric(K: int, c_chi: float):
    """Compiled, buffered numeric Functions of order K: the RK4 sweep (its inputs mapped over the steps),
    T at one point, and T and the rates on the n + 1 nodes of the sweep."""
    key = (int(K), float(c_chi))
    if key not in _NUMERIC:
        fns = closure_series_functions(K, c_chi)
        tag = f"{c_chi:g}".replace(".", "_")
        nodes = RK4_STEPS + 1
        _NUMERIC[key] = {
            "sweep": Buffered(compiled(fns["sweep"])),
            "T": Buffered(compiled(fns["T"])),
            "T_nodes": Buffered(compiled(fns["T"].map(f"closure{tag}_T{K}_nodes", "serial", nodes, [2], []))),
            "rhs_nodes": Buffered(compiled(fns["rhs"].map(f"closure{tag}_rhs{K}_nodes", "serial", nodes, [2], []))),
        }
    return _NUMERIC[key]


def solve_series(p, K: int, c_chi: float, sigma0_start: float, *, max_iter: int = 30) -> SeriesField:
    """Solve the closure series to order K for the project's parameter vector ``p``.

    ``sigma0_start``: a start for σ⁰(θ1) (the order-0 problem is closure-independent).  Raises
    ``RuntimeError`` if the order-0 secant does not converge.  The trial sweeps of order k integrate
    orders 0 … k only (the equations of order k involve no higher order).
    """
    p = np.asarray(p, dtype=float)
    tw = float(p[THETA_W])
    n = RK4_STEPS
    h = 2 * tw / n
    grid = -tw + h * np.arange(n)
    steps_h, steps_p = np.full(n, h), np.repeat(p[:, None], n, axis=1)
    delta, mu1, mu2 = float(p[DELTA]), float(p[MU_INSERT]), float(p[MU_HOPPER])
    psi1 = -float(equations.psi_wall(delta, mu1))
    psi2 = float(equations.psi_wall(delta, mu2))
    nx = 2 * K + 2

    def run(x0, k=K):
        """States of orders 0 … k on the n + 1 nodes from x0 (their first 2k + 2 entries)."""
        x0 = np.asarray(x0[:2 * k + 2], dtype=float)
        xs = _numeric(k, c_chi)["sweep"](x0, grid, steps_h, steps_p)[0]
        return np.hstack([x0.reshape(-1, 1), xs])

    # order 0: secant on σ⁰(θ1) so that ψ⁰(θ2) = ψ_w (3.16)
    x0 = np.zeros(nx)
    x0[1] = psi1

    def f0(s):
        x0[0] = s
        xs = run(x0, 0)
        return xs[1, -1] - psi2

    a, fa = sigma0_start, f0(sigma0_start)
    b = sigma0_start * 1.001
    fb = f0(b)
    for _ in range(max_iter):
        if not (math.isfinite(fa) and math.isfinite(fb)) or fb == fa:
            break
        c = b - fb * (b - a) / (fb - fa)
        a, fa, b, fb = b, fb, c, f0(c)
        if abs(fb) < 1e-13:
            break
    if not abs(fb) < 1e-10:
        raise RuntimeError(f"the order-0 series did not converge (psi0 residual {fb:.3g} at theta2)")
    x0[0] = b
    # orders 1 … K: the wall traction at θ1 is affine in (w_k, z_k); one free scalar per order, fixed at θ2.
    resid_max = abs(fb)
    for k in range(1, K + 1):
        Tk_of = _numeric(k, c_chi)["T"]

        def traction(x, theta, mu, side):
            Tk = Tk_of(theta, x[:2 * k + 2], p)[0][:, k]
            return Tk[1] + side * mu * Tk[2]

        xa = x0.copy()
        xa[2 * k:2 * k + 2] = 0
        g0 = traction(xa, -tw, mu1, -1)
        xa[2 * k] = 1
        gw = traction(xa, -tw, mu1, -1) - g0
        xa[2 * k] = 0
        xa[2 * k + 1] = 1
        gz = traction(xa, -tw, mu1, -1) - g0
        norm = math.hypot(gw, gz)
        base = -g0 / norm**2 * np.array([gw, gz])
        direction = np.array([-gz, gw]) / norm
        ends = []
        for t in (0.0, 1.0):
            xa = x0.copy()
            xa[2 * k:2 * k + 2] = base + t * direction
            ends.append(traction(run(xa, k)[:, -1], tw, mu2, +1))
        t = -ends[0] / (ends[1] - ends[0])
        x0[2 * k:2 * k + 2] = base + t * direction
    xs = run(x0)
    num = _numeric(K, c_chi)
    nodes = np.append(grid, tw)
    dX = num["rhs_nodes"](nodes, xs, p)[0]
    T_nodes = num["T_nodes"](nodes, xs, p)[0].reshape(4, n + 1, K + 1).transpose(0, 2, 1)
    for k in range(1, K + 1):
        Tk = T_nodes[:, k, -1]
        resid_max = max(resid_max, abs(Tk[1] + mu2 * Tk[2]) / max(1e-300, np.max(np.abs(Tk))))
    return SeriesField(order=K, c_chi=float(c_chi), theta=nodes, X=xs, dX=dX, p=p, bc_residual=float(resid_max),
                       T_nodes=T_nodes)
