"""Jenike's radial stress field in a bare conical hopper, as CasADi SX expressions.

Spherical coordinates (r, θ, φ) centred on the hopper apex, r upwards along the
axis, θ from the upward axis (the hopper wall is θ = θW), gravity along −z, so the
material flows towards the apex.  Stresses are **compressive positive** (soil
mechanics, as in :mod:`hoppercas.model.equations`); ρ = g = 1.

* Similarity field T = r t(θ) (units ρ g r).
* Coulomb yield in the meridional plane with the Sokolovskii variables of the
  paper: t_rr = σ(1 − sin δ cos 2ψ), t_rθ = −σ sin δ sin 2ψ,
  t_θθ = σ(1 + sin δ cos 2ψ) (ψ is the angle from e_θ to the major principal
  direction; ψ = 0 on the axis, where the major principal stress is horizontal).
* Haar–von Kármán closure: the hoop stress is the major principal stress,
  t_φφ = σ(1 + sin δ).  (The paper's order-0 planar system instead has
  T⁰φφ = p = σ; the two problems are different, see docs/massflow.md.)
* Equilibrium in spherical coordinates, coded in stress components; the ODE
  right-hand side dx/dθ, x = (σ, ψ), follows by CasADi's chain rule and a 2×2
  solve, as in :mod:`hoppercas.model.equations`.  The axisymmetric terms (the
  hoop stress and the cot θ terms) carry a weight ``axisymmetric``; with weight 0
  the equations are the paper's order-0 planar equations (3.5).
* θ = 0 is a regular singular point: the regular solution is started from its
  series (:func:`series_start`) at a small θ0.

The stage (:func:`cone_stage`) uses the 5-entry parameter vector of the rest of the
project, so that :class:`~hoppercas.methods.transcription.MultipleShooting` and the
shooting tools take it unchanged: ``p = (delta, unused, mu_wall, theta_w, theta0)``.
Slot 1 (the insert's friction) is unused — there is no insert; slot 4, the wedge
offset ``a`` of the insert problem, is 0 for a bare cone and carries θ0 instead.
"""

from __future__ import annotations

import casadi as ca

from hoppercas.model import equations
# The chain-rule and Cramer helpers of the insert equations: the same derivation route.
from hoppercas.model.equations import solve_affine, total_derivative
from hoppercas.model.stages import Stage

__all__ = ["CONE_STATES", "CONE_PARAMETER_NAMES", "SERIES_EPSILON", "stress", "equilibrium", "cone_rhs",
           "series_coefficients", "series_start", "start_angle", "theta_of_s", "cone_stage", "functions"]

CONE_STATES = ("sigma", "psi")
CONE_PARAMETER_NAMES = ("delta", "unused", "mu_wall", "theta_w", "theta0")
#: The series start is taken at θ0 = SERIES_EPSILON / ψ1: the series is one in ψ1 θ.
SERIES_EPSILON = 1e-2
#: Largest θ0 (radians) when ψ1 is small.
THETA0_MAX = 1e-2
#: A division guard for ψ1 = 0 (θ0 is then THETA0_MAX), not a tolerance.
_PSI1_FLOOR = 1e-12


def stress(x, delta):
    """t = (t_rr, t_rθ, t_θθ, t_φφ) from x = (σ, ψ): Coulomb yield and the Haar–von Kármán hoop stress."""
    sigma, psi = x[0], x[1]
    tau = sigma * ca.sin(delta)
    return ca.vertcat(sigma - tau * ca.cos(2 * psi), -tau * ca.sin(2 * psi), sigma + tau * ca.cos(2 * psi),
                      sigma + tau)


def equilibrium(theta, t, dt, axisymmetric=1.0):
    """Radial and meridional equilibrium for T = r t(θ), ρ g = 1; dt = dt/dθ.

    Planar part (identical to the paper's order-0 equations) plus ``axisymmetric`` times
    the terms from the hoop curvature of spherical coordinates:

        r:  2t_rr + t_rθ' − t_θθ + cos θ + k (t_rr − t_φφ + t_rθ cot θ)       = 0
        θ:  t_θθ' + 3t_rθ − sin θ        + k (t_rθ + (t_θθ − t_φφ) cot θ)     = 0
    """
    cot = ca.cos(theta) / ca.sin(theta)
    k = axisymmetric
    return ca.vertcat(
        2 * t[0] + dt[1] - t[2] + ca.cos(theta) + k * (t[0] - t[3] + t[1] * cot),
        dt[2] + 3 * t[1] - ca.sin(theta) + k * (t[1] + (t[2] - t[3]) * cot),
    )


def cone_rhs(theta, x, delta, axisymmetric=1.0):
    """dx/dθ of the cone system, x = (σ, ψ) (``axisymmetric`` = 0: the planar equations)."""
    dx = ca.SX.sym("dx", 2)
    t = stress(x, delta)
    residual = equilibrium(theta, t, total_derivative(t, theta, [(x, dx)]), axisymmetric)
    return solve_affine(residual, dx)


def series_coefficients(sigma_axis, delta):
    """(ψ1, σ2, ψ3) of σ = σ0 + σ2 θ² + O(θ⁴), ψ = ψ1 θ + ψ3 θ³ + O(θ⁵) about the axis.

    Derived in docs/massflow.md (§3) with S = sin δ, σ0 = ``sigma_axis``:
    ψ1 = (1 + σ0(1 − 5S)) / (4Sσ0),
    σ2 = (1 + 2Sσ0 ψ1 (3ψ1 + 4)) / (2(1 + S)),
    ψ3 = (σ2(1 − 5S − 8Sψ1) + Sσ0(16/3 ψ1³ + 8ψ1² + 2/3 ψ1) − 1/2) / (8Sσ0).
    """
    S = ca.sin(delta)
    s0 = sigma_axis
    psi1 = (1 + s0 * (1 - 5 * S)) / (4 * S * s0)
    sigma2 = (1 + 2 * S * s0 * psi1 * (3 * psi1 + 4)) / (2 * (1 + S))
    psi3 = (sigma2 * (1 - 5 * S - 8 * S * psi1) + S * s0 * (16.0 / 3 * psi1**3 + 8 * psi1**2 + 2.0 / 3 * psi1)
            - 0.5) / (8 * S * s0)
    return psi1, sigma2, psi3


def series_start(sigma_axis, theta, delta):
    """(σ, ψ) at small θ on the regular solution with σ(0) = ``sigma_axis`` (ψ(0) = 0)."""
    psi1, sigma2, psi3 = series_coefficients(sigma_axis, delta)
    return ca.vertcat(sigma_axis + sigma2 * theta**2, psi1 * theta + psi3 * theta**3)


def start_angle(sigma_axis, delta):
    """θ0 = min(ε/|ψ1|, THETA0_MAX): small against the scale 1/ψ1 of the axis layer (floats)."""
    psi1 = float(series_coefficients(sigma_axis, delta)[0])
    return min(SERIES_EPSILON / max(abs(psi1), _PSI1_FLOOR), THETA0_MAX)


def theta_of_s(s, theta0, theta_w):
    """θ = θ0 (θW/θ0)^s: logarithmic in θ, so the cot θ terms are resolved near the axis."""
    return theta0 * ca.exp(s * ca.log(theta_w / theta0))


def _stage_rhs(s, x, p):
    """dx/ds on s ∈ [0, 1] (θ from :func:`theta_of_s`, dθ/ds = θ ln(θW/θ0))."""
    delta, theta_w, theta0 = p[0], p[3], p[4]
    theta = theta_of_s(s, theta0, theta_w)
    # The Function is called (not the builder): its θ argument here is an expression.
    return theta * ca.log(theta_w / theta0) * functions()["rhs"](theta, x, delta)


def _stage_bc(xa, xb, p, v):
    """Series start at θ0 from σ(0) = v[0], and ψ(θW) = ψ_w(δ, μ_wall)."""
    delta, mu, theta0 = p[0], p[2], p[4]
    return ca.vertcat(xa - series_start(v[0], theta0, delta), xb[1] - equations.psi_wall(delta, mu))


_STAGE: dict = {}


def cone_stage() -> Stage:
    """The cone as a :class:`~hoppercas.model.stages.Stage` (built once).

    States (σ, ψ) on s ∈ [0, 1]; one free scalar, σ(0) ("sigma_axis"); bc rows:
    the two series-start conditions at θ0, then ψ(θW) = ψ_w.  With θW given (p[3])
    the system is square; the mass-flow limit makes θW a decision variable.
    """
    if not _STAGE:
        s = ca.SX.sym("s")
        p = ca.SX.sym("p", len(CONE_PARAMETER_NAMES))
        x, xa, xb = ca.SX.sym("x", 2), ca.SX.sym("xa", 2), ca.SX.sym("xb", 2)
        v = ca.SX.sym("v", 1)
        _STAGE["cone"] = Stage(
            name="cone", states=CONE_STATES, unknown=slice(0, 2), free=("sigma_axis",), requires=None,
            rhs=ca.Function("cone_rhs", [s, x, p], [ca.cse(_stage_rhs(s, x, p))], ["s", "x", "p"], ["dx_ds"]),
            bc=ca.Function("cone_bc", [xa, xb, p, v], [_stage_bc(xa, xb, p, v)], ["xa", "xb", "p", "v"],
                           ["residual"]))
    return _STAGE["cone"]


_FUNCTIONS: dict = {}


def functions() -> dict:
    """Named CasADi Functions: ``rhs`` and ``rhs_planar`` (θ, x, delta) → dx/dθ,
    ``series`` (sigma_axis, θ, delta) → x, ``stress`` (x, delta) → t."""
    if not _FUNCTIONS:
        theta, delta, s0 = ca.SX.sym("theta"), ca.SX.sym("delta"), ca.SX.sym("sigma_axis")
        x = ca.SX.sym("x", 2)
        _FUNCTIONS.update(
            rhs=ca.Function("cone_dx", [theta, x, delta], [cone_rhs(theta, x, delta)], ["theta", "x", "delta"],
                            ["dx"]),
            rhs_planar=ca.Function("cone_dx_planar", [theta, x, delta], [cone_rhs(theta, x, delta, 0.0)],
                                   ["theta", "x", "delta"], ["dx"]),
            series=ca.Function("cone_series", [s0, theta, delta], [series_start(s0, theta, delta)],
                               ["sigma_axis", "theta", "delta"], ["x"]),
            stress=ca.Function("cone_stress", [x, delta], [stress(x, delta)], ["x", "delta"], ["t"]),
        )
    return _FUNCTIONS
