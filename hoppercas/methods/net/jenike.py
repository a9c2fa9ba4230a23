"""Jenike's radial stress field of the bare conical hopper, as a top datum for the net.

The cone equations are :mod:`hoppercas.model.cone`'s (spherical coordinates about the hopper's apex,
Haar–von Kármán hoop stress); the radial field is the *falling* crossing of ψ(θW) = ψ_w
(docs/massflow.md §5) where the scan over σ(0) finds one, else the rising one (below the angle where the
two join, the field continues there), on a fixed RK4 grid in ln θ and bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas.model import cone, equations

__all__ = ["JenikeField", "solve_jenike"]

STEPS = 400
SCAN = np.exp(np.linspace(math.log(1e-3), math.log(1e3), 121))


@dataclass(frozen=True)
class JenikeField:
    """t(Θ) = (t_RR, t_RΘ, t_ΘΘ, t_φφ) on a grid of Θ (radians), T = R t(Θ) about the hopper apex."""

    theta: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    sigma_axis: float = math.nan

    def stress_at(self, R, Theta):
        """T (4, m) in the spherical frame at distance R from the apex and angle Θ from the axis."""
        Theta = np.clip(Theta, self.theta[0], self.theta[-1])
        t = np.vstack([np.interp(Theta, self.theta, row) for row in self.t])
        return t * R[None, :]


_F: dict = {}


def _sweep():
    if not _F:
        s, x, d, th0, tw = ca.SX.sym("s"), ca.SX.sym("x", 2), ca.SX.sym("d"), ca.SX.sym("t0"), ca.SX.sym("tw")
        rhs = cone.functions()["rhs"]
        L = ca.log(tw / th0)

        def f(s_, x_):
            th = th0 * ca.exp(s_ * L)
            return th * L * rhs(th, x_, d)

        h = 1.0 / STEPS
        k1 = f(s, x)
        k2 = f(s + h / 2, x + h / 2 * k1)
        k3 = f(s + h / 2, x + h / 2 * k2)
        k4 = f(s + h, x + h * k3)
        step = ca.Function("cone_rk4", [x, s, d, th0, tw], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        _F["sweep"] = step.mapaccum("cone_sweep", STEPS, [0], [0])
    return _F["sweep"]


def _run(sigma_axis, delta, theta_w):
    th0 = cone.start_angle(sigma_axis, delta)
    x0 = cone.functions()["series"](sigma_axis, th0, delta).full().ravel()
    grid = np.arange(STEPS) / STEPS
    with np.errstate(all="ignore"):
        xs = _sweep()(x0, grid[None, :], delta, th0, theta_w).full()
    thetas = th0 * np.exp(np.arange(STEPS + 1) / STEPS * math.log(theta_w / th0))
    return thetas, np.hstack([x0[:, None], xs])


def solve_jenike(delta: float, mu_wall: float, theta_w: float) -> JenikeField | None:
    """Jenike's radial field for δ, μ (hopper wall) and half angle θW (radians); None where it does not
    exist (θW above the mass-flow limit)."""
    psi_w = float(equations.psi_wall(delta, mu_wall))
    vals = []
    for s0 in SCAN:
        _, xs = _run(float(s0), delta, theta_w)
        vals.append(xs[1, -1] - psi_w if np.all(np.isfinite(xs)) else math.nan)
    vals = np.array(vals)
    roots = []
    for i in range(len(SCAN) - 1):
        fa, fb = vals[i], vals[i + 1]
        if not (np.isfinite(fa) and np.isfinite(fb)) or fa * fb > 0:
            continue
        a, b = math.log(SCAN[i]), math.log(SCAN[i + 1])
        for _ in range(60):
            m = 0.5 * (a + b)
            _, xs = _run(math.exp(m), delta, theta_w)
            fm = xs[1, -1] - psi_w
            if not np.isfinite(fm):
                break
            if fa * fm <= 0:
                b, fb = m, fm
            else:
                a, fa = m, fm
            if b - a < 1e-13:
                break
        thetas, xs = _run(math.exp(0.5 * (a + b)), delta, theta_w)
        if np.all(np.isfinite(xs)):
            dpsi = float(cone.functions()["rhs"](thetas[-1], xs[:, -1], delta)[1])
            roots.append((dpsi >= 0, math.exp(0.5 * (a + b)), thetas, xs))
    if not roots:
        return None
    # the falling crossing where there is one (docs/massflow.md §5); below the angle where the branches
    # join (the peak of ψ at ψ_w) the field continues on the rising crossing
    _, s0, thetas, xs = sorted(roots, key=lambda t: t[0])[0]
    t = equations.mapped(cone.functions()["stress"], xs.shape[1])(xs, delta).full()
    return JenikeField(theta=thetas, t=t, sigma_axis=s0)
