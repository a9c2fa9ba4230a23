"""Jenike's mass-flow limit of a bare conical hopper: the largest half angle θ_max(δ, Φ_w).

The radial stress field of :mod:`hoppercas.model.cone` exists for half angles up to a fold
θ_max.  From the axis the regular solutions form a one-parameter family (the start value
σ(0)); on each, ψ rises from 0, peaks and falls, and the wall angle θW(σ(0)) is where ψ
falls through the wall value ψ_w.  θ_max is the maximum of θW over σ(0)
(docs/massflow.md).  Two independent routes:

* ``"shooting"``: a coarse scan over σ(0) (fixed-step RK4 in ln θ) brackets the maximum;
  then Newton on the fold system ψ(θW; σ0) = ψ_w, ∂ψ(θW; σ0)/∂σ0 = 0, integrated by
  CVODES together with its variational equation (so dθW/dσ0 = 0 holds at the answer).
* ``"nlp"``: IPOPT maximises θW subject to the multiple-shooting transcription of the
  cone stage (θW and σ(0) are decision variables), then an independent CVODES re-check.
* ``"auto"``: shooting (cheaper: ~5 Newton steps on one 4-state ODE) with its checks;
  the NLP if it fails.

The routes are the rungs of :data:`hoppercas.ladder.MASSFLOW_LADDERS`, climbed by the one policy
(:class:`hoppercas.ladder.Ladder`); each try is an attempt of the result's trail.

Statuses are the library's :class:`~hoppercas.status.Status`: OK, NOT_CONVERGED (including an
integration failure), NO_SOLUTION (no radial field, or Φ_w = δ), RECHECK_FAILED.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas._quiet import quiet_stderr
from hoppercas.ladder import MASSFLOW_LADDERS, MASSFLOW_TRANSCRIPTION
from hoppercas.methods.transcription import MultipleShooting
from hoppercas.model import cone, equations
from hoppercas.model.parameters import Hopper, Material
from hoppercas.status import Attempt, Status, StatusResult
from hoppercas.tolerances import TOLERANCES

__all__ = ["MassFlowLimit", "mass_flow_limit", "mass_flow_verdict", "closed_form_deg", "METHODS",
           "NLP_TRANSCRIPTION", "RTOL"]

METHODS = ("auto", "nlp", "shooting")
#: The NLP's grid: 40 intervals × 8 RK4 steps in s (ln θ); its θ_max error within the answer tolerance
#: (declared with the ladders, :data:`hoppercas.ladder.MASSFLOW_TRANSCRIPTION`).
NLP_TRANSCRIPTION = MASSFLOW_TRANSCRIPTION
#: CVODES tolerance of the shooting reference and of the NLP's re-check (``TOLERANCES["cvodes_rtol"]``).
RTOL = TOLERANCES["cvodes_rtol"]
#: Output points (in s) of the shooting field at the limit.
FIELD_POINTS = 161
#: The NLP's answer must satisfy ψ(θW) = ψ_w to this when re-integrated by CVODES (its RK4 error is ~1e-9):
#: ``TOLERANCES["massflow_recheck"]``.
RECHECK_TOLERANCE = TOLERANCES["massflow_recheck"]
#: |dθW/d ln σ0| (radians) accepted as "on the fold" by the shooting (``TOLERANCES["massflow_fold"]``) and
#: by the NLP's RK4 grid (``TOLERANCES["massflow_fold_nlp"]``).
FOLD_TOLERANCE, FOLD_TOLERANCE_NLP = TOLERANCES["massflow_fold"], TOLERANCES["massflow_fold_nlp"]

#: The methods' outcome names as the library's Status ("singular": an integration failure).
_STATUS = {"ok": Status.OK, "not_converged": Status.NOT_CONVERGED, "no_solution": Status.NO_SOLUTION,
           "singular": Status.NOT_CONVERGED, "recheck_failed": Status.RECHECK_FAILED}


def _status(name: str) -> Status:
    """The :class:`~hoppercas.status.Status` of an outcome name."""
    return _STATUS[name]


@dataclass(frozen=True)
class MassFlowLimit(StatusResult):
    """θ_max(δ, Φ_w) and the radial stress field there.

    Attributes
    ----------
    delta, wall_friction : float
        Internal and wall friction angles, degrees.
    theta_max_deg : float or None
        The mass-flow limit (largest half angle with a radial stress field), degrees; None on failure.
    closed_form_deg : float or None
        θ_c = 90° − ½ arccos((1 − sin δ)/(2 sin δ)) − ψ_w (an approximation); None for sin δ < 1/3.
    status : Status
        OK, NOT_CONVERGED (an integration failure included), NO_SOLUTION, RECHECK_FAILED.
    message : str
    method : str
        "shooting" or "nlp": the method that produced the answer.
    solve_time_s : float
        Wall time of this call (all attempts), seconds.
    psi_w_deg : float
        Wall value of ψ, degrees.
    sigma_axis : float or None
        σ(0) of the field at the limit, in units of ρ g r.
    theta_deg, sigma, psi_deg : numpy.ndarray
        The field at the limit from the axis to the wall (θ0 … θ_max): θ in degrees, σ in units of
        ρ g r, ψ in degrees (read-only; empty on failure).
    half_angle : float or None
        The hopper half angle asked about (degrees), if any.
    mass_flow : bool or None
        ``half_angle <= theta_max_deg`` (no design margin); None without a half angle or a limit.
    limit : {"fold", "branch_end"} or None
        "fold": θ_max is the maximum of θW(σ(0)), two fields meet there; "branch_end": θ_max is the
        σ(0) → 0 end of the branch, θ_c exactly (a supremum, not attained).
    theta0_deg : float or None
        θ0, the angle where the field at the limit starts from the axis series (``theta_deg[0]``),
        degrees; None on failure.
    fold_slope_rad : float or None
        dθW/d ln σ(0) at the fold, radians (per unit of ln σ(0)): zero at a fold, within the
        method's fold tolerance.  None unless ``limit == "fold"``.
    fold_curvature_rad : float or None
        d²θW/d(ln σ(0))² at the fold, radians: negative at the maximum.  None unless
        ``limit == "fold"``.
    wall_psi_slope : float or None
        ψ'(θW) = dψ/dθ of the field at the limit, at the wall (dimensionless): negative on the
        falling branch, the radial field's.  None on failure.
    branch_end_deg : float or None
        θW of the branch end, where the field with σ(0) = 10⁻⁷ σ_hi meets the wall condition
        (CVODES and Newton in θW), degrees: θ_c to within the branch-end tolerance.  Filled wherever
        the branch end was checked, whichever limit is returned; None where θ_c is undefined or
        not verified.
    diagnostics : dict
        Free-form extras: the methods' outcomes, the scan's bracket, iteration counts, notes.
    answered_by : str
        The method whose answer this is ("shooting", "nlp"; "" on failure).
    attempts : tuple of Attempt
        Every method tried, in order, with its status, reason and time.
    """

    delta: float
    wall_friction: float
    theta_max_deg: float | None
    closed_form_deg: float | None
    status: Status
    message: str
    method: str
    solve_time_s: float
    psi_w_deg: float
    sigma_axis: float | None = None
    theta_deg: np.ndarray = field(default_factory=lambda: _frozen([]), repr=False)
    sigma: np.ndarray = field(default_factory=lambda: _frozen([]), repr=False)
    psi_deg: np.ndarray = field(default_factory=lambda: _frozen([]), repr=False)
    half_angle: float | None = None
    mass_flow: bool | None = None
    limit: str | None = None
    theta0_deg: float | None = None
    fold_slope_rad: float | None = None
    fold_curvature_rad: float | None = None
    wall_psi_slope: float | None = None
    branch_end_deg: float | None = None
    diagnostics: dict = field(default_factory=dict, repr=False)
    answered_by: str = ""
    attempts: tuple = ()

    def stresses(self) -> dict:
        """t_rr, t_rθ, t_θθ, t_φφ of the field at the limit (units ρ g r), arrays like ``theta_deg``."""
        if not self.sigma.size:
            return {}
        t = np.array(cone.functions()["stress"].map(self.sigma.size)(
            np.vstack([self.sigma, np.radians(self.psi_deg)]), math.radians(self.delta)))
        return {k: t[i] for i, k in enumerate(("t_rr", "t_rtheta", "t_thetatheta", "t_phiphi"))}

    def as_dict(self) -> dict:
        """JSON-ready summary (no field arrays)."""
        return {"delta": self.delta, "wall_friction": self.wall_friction, "theta_max_deg": self.theta_max_deg,
                "closed_form_deg": self.closed_form_deg, "half_angle": self.half_angle, "mass_flow": self.mass_flow,
                "psi_w_deg": self.psi_w_deg, "limit": self.limit, "sigma_axis": self.sigma_axis,
                "theta0_deg": self.theta0_deg, "fold_slope_rad": self.fold_slope_rad,
                "fold_curvature_rad": self.fold_curvature_rad, "wall_psi_slope": self.wall_psi_slope,
                "branch_end_deg": self.branch_end_deg, "status": int(self.status),
                "status_name": self.status.name, "success": self.success, "message": self.message,
                "method": self.method, "answered_by": self.answered_by,
                "attempts": [a.as_dict() for a in self.attempts], "solve_time_s": self.solve_time_s}


def _frozen(values) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


def closed_form_deg(delta: float, wall_friction: float) -> float | None:
    """θ_c = 90° − ½ arccos((1 − sin δ)/(2 sin δ)) − ψ_w in degrees (None when sin δ < 1/3)."""
    m = Material(delta, wall_friction=wall_friction)
    S = math.sin(m.delta_rad)
    arg = (1 - S) / (2 * S)
    if arg > 1:
        return None
    return 90.0 - 0.5 * math.degrees(math.acos(arg)) - math.degrees(m.psi_w_hopper)


# ---------------------------------------------------------------------------
# Coarse scan over σ(0): brackets the maximum for both methods
# ---------------------------------------------------------------------------

#: Scan: σ(0) candidates (geometric) and RK4 steps in ln θ up to THETA_SCAN_END.
SCAN_CANDIDATES = 64
SCAN_STEPS = 240
#: The scanned σ(0) as fractions of sigma_upper (geometric): down to where the crossing angle has reached
#: the closed form's branch end, up to just below the pole.
SCAN_SIGMA_RANGE = (1e-6, 0.98)
THETA_SCAN_END = math.radians(89.0)
#: An IVP is abandoned where cos 2ψ + sin δ (the determinant's factor, the stress singularity) falls below this.
SINGULAR_MARGIN = 1e-3


#: sigma_upper's guard against its pole at 5S = 1 (S = sin δ; a division guard, not a tolerance).
_POLE_GUARD = 1e-9


def sigma_upper(S: float) -> float:
    """Largest useful σ(0): above 1/(5S − 1) the series slope ψ1 is ≤ 0 and ψ never rises to ψ_w."""
    return 1.0 / (5 * S - 1) if 5 * S > 1 + _POLE_GUARD else 1e3


@functools.lru_cache(maxsize=None)
def _scan_function(n: int, steps: int = SCAN_STEPS) -> ca.Function:
    """(x0[2, n], u0[1, n], h[1, n], δ) → states after each of ``steps`` RK4 steps in u = ln θ, (2, n·steps).

    One call for the whole scan (``mapaccum``); an IVP that meets the singularity turns
    NaN or crosses the margin, which the caller detects afterwards.
    """
    x, u, h, delta = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("h"), ca.SX.sym("delta")
    rhs = cone.functions()["rhs"]

    def g(uu, xx):  # dx/du = θ dx/dθ
        return ca.exp(uu) * rhs(ca.exp(uu), xx, delta)

    k1 = g(u, x)
    k2 = g(u + h / 2, x + h / 2 * k1)
    k3 = g(u + h / 2, x + h / 2 * k2)
    k4 = g(u + h, x + h * k3)
    step = ca.Function("cone_scan_step", [ca.vertcat(x, u), h, delta],
                       [ca.vertcat(x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), u + h)])
    acc = step.map(n).mapaccum("cone_scan", steps)
    return acc


def _scan(delta_rad: float, psi_w: float, sigmas: np.ndarray):
    """For each σ(0): θ where ψ first falls through ψ_w (NaN if it never does).

    Fixed-step RK4 in u = ln θ from θ0 = :func:`~hoppercas.model.cone.start_angle` to 89°;
    only a bracket for the refinement, not an answer.
    """
    n = sigmas.size
    theta0 = np.array([cone.start_angle(s, delta_rad) for s in sigmas])
    x0 = np.array(cone.functions()["series"].map(n)(sigmas, theta0, delta_rad))
    u0 = np.log(theta0)
    h = (math.log(THETA_SCAN_END) - u0) / SCAN_STEPS
    out = np.array(_scan_function(n)(np.vstack([x0, u0]), np.tile(h, SCAN_STEPS)[None, :], delta_rad))  # (3, n·steps)
    traj = np.concatenate([np.vstack([x0, u0])[:, None, :], out.reshape(3, SCAN_STEPS, n)], axis=1)
    sig, psi, u = traj[0], traj[1], traj[2]  # (steps + 1, n)
    S = math.sin(delta_rad)
    with np.errstate(invalid="ignore"):
        good = np.isfinite(sig) & np.isfinite(psi) & (sig > 0) & (np.cos(2 * psi) + S > SINGULAR_MARGIN)
    alive = np.cumprod(good, axis=0).astype(bool)  # dead from the first bad step on
    was_above = np.maximum.accumulate(np.where(alive, psi > psi_w, False), axis=0)
    fall = alive[1:] & was_above[:-1] & (psi[1:] <= psi_w)
    crossing = np.full(n, np.nan)
    for j in np.flatnonzero(fall.any(axis=0)):
        k = int(np.argmax(fall[:, j]))
        w = (psi[k, j] - psi_w) / (psi[k, j] - psi[k + 1, j])
        crossing[j] = math.exp(u[k, j] + w * (u[k + 1, j] - u[k, j]))
    return crossing, theta0


def _bracket(material: Material):
    """(σ(0), θW, θ0) near the maximum of the scanned crossing angle, or None if no candidate crosses."""
    delta, psi_w = material.delta_rad, material.psi_w_hopper
    hi = sigma_upper(math.sin(delta))
    sigmas = hi * np.geomspace(*SCAN_SIGMA_RANGE, SCAN_CANDIDATES)
    crossing, theta0 = _scan(delta, psi_w, sigmas)
    if not np.any(np.isfinite(crossing)):
        return None
    i = int(np.nanargmax(np.where(np.arange(crossing.size) > 0, crossing, np.nan)))  # interior best
    if not np.isfinite(crossing[i]):
        return None
    sigma, theta = sigmas[i], crossing[i]
    if 0 < i < sigmas.size - 1 and np.all(np.isfinite(crossing[i - 1:i + 2])):
        # Vertex of the parabola through the three best points (in ln σ).
        y = crossing[i - 1:i + 2]
        q = np.log(sigmas[i - 1:i + 2])
        denom = y[0] - 2 * y[1] + y[2]
        if denom < 0:
            step = 0.5 * (q[1] - q[0]) * (y[0] - y[2]) / denom
            sigma = float(np.exp(q[1] + np.clip(step, q[0] - q[1], q[2] - q[1])))
    return float(sigma), float(theta), cone.start_angle(sigma, delta)


# ---------------------------------------------------------------------------
# Shooting: Newton on the fold system with CVODES and the variational equation
# ---------------------------------------------------------------------------

def _cvodes_options(rtol: float) -> dict:
    return {"abstol": rtol * 0.1, "reltol": rtol, "max_num_steps": 50000, "linear_multistep_method": "adams",
            "disable_internal_warnings": True, "show_eval_warnings": False}


@functools.lru_cache(maxsize=None)
def _fold_function(rtol: float = RTOL, points: int = FIELD_POINTS) -> ca.Function:
    """(θW, ζ = ln σ0, q = (δ, μ, θ0)) → (fold residual, its Jacobian in (θW, ζ), states).

    Residual: [ψ(θW) − ψ_w, ∂ψ(θW)/∂ζ] (θ0 fixed).  ζ instead of σ0 keeps both rows O(1): the
    series slope ψ1 ∝ 1/σ0, and σ0 at the limit ranges over decades.  The states are
    (σ, ψ, ∂σ/∂ζ, ∂ψ/∂ζ) at ``points`` equidistant s (θ = θ0 (θW/θ0)^s).
    """
    st = cone.cone_stage()
    s = ca.SX.sym("s")
    x = ca.SX.sym("x", 4)
    p = ca.SX.sym("p", len(cone.CONE_PARAMETER_NAMES))
    f = st.rhs(s, x[:2], p)
    ode = ca.vertcat(f, ca.mtimes(ca.jacobian(f, x[:2]), x[2:]))  # the variational equation in ζ
    grid = np.linspace(0.0, 1.0, points)
    F = ca.integrator("cone_fold", "cvodes", {"t": s, "x": x, "p": p, "ode": ode}, 0.0, grid[1:],
                      _cvodes_options(rtol))
    theta_w, zeta = ca.MX.sym("theta_w"), ca.MX.sym("zeta")
    q = ca.MX.sym("q", 3)
    start = cone.series_start(ca.exp(zeta), q[2], q[0])
    x0 = ca.vertcat(start, ca.jacobian(start, zeta))
    xs = F(x0=x0, p=ca.vertcat(q[0], 0, q[1], theta_w, q[2]))["xf"]
    res = ca.vertcat(xs[1, -1] - equations.psi_wall(q[0], q[1]), xs[3, -1])
    u = ca.vertcat(theta_w, zeta)
    return ca.Function("cone_fold_newton", [theta_w, zeta, q], [res, ca.jacobian(res, u), ca.horzcat(x0, xs)],
                       ["theta_w", "zeta", "q"], ["residual", "jacobian", "states"])


class _IntegrationError(RuntimeError):
    pass


def fold_residual(theta_w, zeta, q):
    """``_fold_function`` as numpy arrays; CVODES failures become _IntegrationError."""
    try:
        with quiet_stderr():
            r, J, X = _fold_function()(theta_w, zeta, q)
    except RuntimeError as exc:  # CVODES failures surface as RuntimeError
        raise _IntegrationError(str(exc).splitlines()[-1] if str(exc) else "integration failed") from None
    r, J, X = np.array(r).ravel(), np.array(J), np.array(X)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J)) and np.all(np.isfinite(X))):
        raise _IntegrationError("non-finite values in the integration")
    return r, J, X


#: The fold Newton in (θW, ln σ0) stops at rounding level: a step of at most FOLD_STEP[0] + FOLD_STEP[1] |u|
#: componentwise, or a residual norm at most FOLD_ROUNDING (CVODES at RTOL resolves no more).
FOLD_STEP = (1e-14, 1e-12)
FOLD_ROUNDING = 1e-13
#: :func:`branch_angle`'s Newton in θW stops at a step of at most BRANCH_STEP[0] + BRANCH_STEP[1] |θW|
#: (CVODES' noise in θW is about 1e-11 relative at tiny σ(0)).
BRANCH_STEP = (1e-13, 1e-10)


def _damped_step(u, du, r, q, theta0, halvings: int = 12):
    """(t, (u, r, J, X)) for the first t = 1, 1/2, … keeping θW in (θ0, 90°) and reducing |r|."""
    t = 1.0
    for _ in range(halvings):
        cand = u + t * du
        if theta0 < cand[0] < math.pi / 2:
            try:
                rc, Jc, Xc = fold_residual(cand[0], cand[1], q)
            except _IntegrationError:
                rc = None
            if rc is not None and (np.linalg.norm(rc) < (1 - 1e-4 * t) * np.linalg.norm(r)
                                   or np.linalg.norm(rc) <= FOLD_ROUNDING):  # or already at rounding level
                return t, (cand, rc, Jc, Xc)
        t *= 0.5
    return None


def _fold_checks(r, J):
    """(dθW/dζ, d²θW/dζ² at the fold, ψ'(θW)), radians, from the residual and Jacobian in (θW, ζ)."""
    dpsi_dtheta = J[0, 0]  # ∂ψ(θW)/∂θW = ψ'(θW), θ0 fixed
    return -r[1] / dpsi_dtheta, -J[1, 1] / dpsi_dtheta, dpsi_dtheta


def _shooting(material: Material, bracket, max_iter: int = 25):
    """Newton on (θW, ln σ0) from the bracket; returns a dict (status name, message, values, field)."""
    sigma0, theta_w, theta0 = bracket
    delta, mu = material.delta_rad, material.mu
    u = np.array([theta_w, math.log(sigma0)])
    iterations = 0
    for _ in range(2):  # a second pass if σ0 moved so far that θ0 is no longer small against 1/ψ1
        q = np.array([delta, mu, theta0])
        try:
            r, J, X = fold_residual(u[0], u[1], q)
            for iterations in range(iterations + 1, iterations + max_iter + 1):
                du = -np.linalg.solve(J, r)
                step = _damped_step(u, du, r, q, theta0)
                if step is None:
                    return {"status": "not_converged", "message": "fold Newton: no step reduces the residual",
                            "iterations": iterations}
                t, (u, r, J, X) = step
                if np.all(np.abs(t * du) <= FOLD_STEP[0] + FOLD_STEP[1] * np.abs(u)):
                    break
            else:
                return {"status": "not_converged", "message": f"fold Newton did not converge in {max_iter} steps",
                        "iterations": iterations}
        except np.linalg.LinAlgError:
            return {"status": "not_converged", "message": "singular fold Jacobian", "iterations": iterations}
        except _IntegrationError as exc:
            return {"status": "singular", "message": f"integration failed: {exc}", "iterations": iterations}
        new_theta0 = cone.start_angle(math.exp(u[1]), delta)
        if abs(math.log(new_theta0 / theta0)) < math.log(2):
            break
        theta0 = new_theta0
    slope, curvature, dpsi = _fold_checks(r, J)
    out = {"theta_w": float(u[0]), "sigma0": math.exp(u[1]), "theta0": theta0, "iterations": iterations,
           "states": X, "fold_slope": float(slope), "fold_curvature": float(curvature),
           "wall_psi_slope": float(dpsi), "bc_residual": float(abs(r[0]))}
    problem = _fold_problem(out, FOLD_TOLERANCE)
    out.update(status="recheck_failed" if problem else "ok", message=problem or "converged on the fold")
    return out


def _fold_problem(out, fold_tolerance):
    """Why a converged point is not a fold maximum of θW(σ0), or None."""
    if not out["bc_residual"] <= RECHECK_TOLERANCE:
        return f"wall condition not met: |psi(thetaW) - psi_w| = {out['bc_residual']:.2e}"
    if not out["wall_psi_slope"] < 0:
        return "psi does not fall through psi_w at the wall (not the radial-field branch)"
    if not abs(out["fold_slope"]) <= fold_tolerance:
        return f"not on the fold: |d thetaW / d ln sigma0| = {abs(out['fold_slope']):.2e}"
    if not out["fold_curvature"] < 0:
        return "the stationary point is a minimum of thetaW over sigma0, not the maximum"
    return None


def branch_angle(material: Material, sigma_axis: float, theta_guess: float, max_iter: int = 30):
    """θW (radians) where the regular field with σ(0) = ``sigma_axis`` has ψ = ψ_w, by Newton in θW
    from ``theta_guess`` (CVODES); with ψ'(θW).  Raises RuntimeError if it fails."""
    q = np.array([material.delta_rad, material.mu, cone.start_angle(sigma_axis, material.delta_rad)])
    theta, zeta = float(theta_guess), math.log(sigma_axis)
    for _ in range(max_iter):
        r, J, _ = fold_residual(theta, zeta, q)
        step = -r[0] / J[0, 0]
        theta += step
        if abs(step) <= BRANCH_STEP[0] + BRANCH_STEP[1] * abs(theta):
            r, J, _ = fold_residual(theta, zeta, q)
            return theta, float(J[0, 0])
    raise RuntimeError(f"Newton in thetaW did not converge for sigma(0) = {sigma_axis:g}")


# ---------------------------------------------------------------------------
# NLP: maximise θW over the multiple-shooting transcription of the cone stage
# ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _nlp_solver(transcription: MultipleShooting = NLP_TRANSCRIPTION):
    """IPOPT on: max θW s.t. the stage's continuity and boundary conditions; w = (σ0, θW, nodes)."""
    st = cone.cone_stage()
    N, M = transcription.N, transcription.substeps
    interval = transcription.interval(st)
    # Scaled unknowns: ζ = ln σ0 (σ0 ranges over decades; the series slope ψ1 ∝ 1/σ0) and the node σ
    # in units of the guess σ_ref, so that every unknown is O(1) for IPOPT.
    zeta, theta_w = ca.MX.sym("zeta"), ca.MX.sym("theta_w")
    Y = ca.MX.sym("Y", 2, N + 1)
    q = ca.MX.sym("q", 4)  # δ, μ, θ0, σ_ref
    X = ca.vertcat(q[3] * Y[0, :], Y[1, :])
    pm = ca.vertcat(q[0], 0, q[1], theta_w, q[2])
    s_nodes = np.linspace(0.0, 1.0, N + 1)
    dense = interval.map(N)(X[:, :N], ca.DM(s_nodes[:N]).T, ca.repmat(pm, 1, N))
    ends = dense[:, [M * (j + 1) - 1 for j in range(N)]]
    defects = ca.vertcat((ends[0, :] - X[0, 1:]) / q[3], ends[1, :] - X[1, 1:])
    bc = st.bc(X[:, 0], X[:, N], pm, ca.exp(zeta))
    g = ca.vertcat(bc[0] / q[3], bc[1:], ca.vec(defects))
    w = ca.vertcat(zeta, theta_w, ca.vec(Y))
    # No inequality constraints: barrier terms on many nodes swamp the unit objective gradient at
    # IPOPT's initial barrier parameter and drove early tries off the solution curve.
    opts = {"expand": False, "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
            "ipopt.tol": TOLERANCES["ipopt_tol"], "ipopt.constr_viol_tol": TOLERANCES["ipopt_tol"],
            "ipopt.max_iter": 200}
    solver = ca.nlpsol("cone_mass_flow", "ipopt", {"x": w, "p": q, "f": -theta_w, "g": g}, opts)
    return solver, interval, s_nodes, int(g.numel())


def _nlp(material: Material, bracket, transcription: MultipleShooting = NLP_TRANSCRIPTION):
    """IPOPT from the bracket (nodes integrated by the stage's RK4 from the guess), then a CVODES re-check."""
    solver, interval, s_nodes, n_g = _nlp_solver(transcription)
    sigma0, theta_w, theta0 = bracket
    delta, mu = material.delta_rad, material.mu
    p = [delta, 0.0, mu, theta_w, theta0]
    x = np.array(cone.functions()["series"](sigma0, theta0, delta)).ravel()
    nodes = [x]
    for s0 in s_nodes[:-1]:
        x = np.array(interval(x, s0, p))[:, -1]
        nodes.append(x)
    nodes = np.array(nodes).T
    if not np.all(np.isfinite(nodes)):
        return {"status": "singular", "message": "the initial guess could not be integrated", "iterations": 0}
    scaled = np.vstack([nodes[0] / sigma0, nodes[1]])
    w0 = np.concatenate([[math.log(sigma0), theta_w], scaled.T.ravel()])
    lbx = np.full(w0.size, -np.inf)
    ubx = np.full(w0.size, np.inf)
    lbx[1], ubx[1] = 1.05 * theta0, math.pi / 2
    with quiet_stderr():
        sol = solver(x0=w0, p=[delta, mu, theta0, sigma0], lbg=np.zeros(n_g), ubg=np.zeros(n_g), lbx=lbx, ubx=ubx)
    stats = solver.stats()
    w = np.array(sol["x"]).ravel()
    out = {"iterations": int(stats.get("iter_count", -1)), "ipopt_status": stats.get("return_status"),
           "theta0": theta0}
    if not stats.get("success"):
        name = "no_solution" if stats.get("return_status") == "Infeasible_Problem_Detected" else "not_converged"
        out.update(status=name, message=f"IPOPT: {stats.get('return_status')}")
        return out
    sig0, tw = math.exp(float(w[0])), float(w[1])
    Y = w[2:].reshape(-1, 2).T
    out.update(theta_w=tw, sigma0=sig0, nodes=np.vstack([sigma0 * Y[0], Y[1]]))
    try:  # independent re-check: CVODES from the NLP's σ0 to its θW, and the fold quantities there
        r, J, X = fold_residual(tw, math.log(sig0), np.array([delta, mu, theta0]))
    except _IntegrationError as exc:
        out.update(status="recheck_failed", message=f"re-check integration failed: {exc}")
        return out
    slope, curvature, dpsi = _fold_checks(r, J)
    out.update(states=X, fold_slope=float(slope), fold_curvature=float(curvature), wall_psi_slope=float(dpsi),
               bc_residual=float(abs(r[0])))
    problem = _fold_problem(out, FOLD_TOLERANCE_NLP)
    out.update(status="recheck_failed" if problem else "ok",
               message=problem or "IPOPT optimum re-checked by CVODES")
    return out


# ---------------------------------------------------------------------------
# Public interface
# ---------------------------------------------------------------------------

def _material(delta, wall_friction, mu) -> Material:
    if isinstance(delta, Material):
        if wall_friction is not None or mu is not None:
            raise ValueError("give wall_friction or mu only with delta as a number, not with a Material")
        return delta
    return Material(delta, wall_friction=wall_friction, mu=mu)


def _field(out):
    """(θ deg, σ, ψ deg) from a method's output: CVODES states where present, else the NLP's nodes."""
    X = out["states"] if "states" in out else out["nodes"]
    s = np.linspace(0.0, 1.0, X.shape[1])
    theta = out["theta0"] * np.exp(s * math.log(out["theta_w"] / out["theta0"]))
    return np.degrees(theta), X[0], np.degrees(X[1])


#: σ(0)/σ_hi at which the branch end is checked against the closed form.
BRANCH_END_SIGMA = 1e-7
#: The branch end must match θ_c to this (relative) at BRANCH_END_SIGMA (it does, well within):
#: ``TOLERANCES["massflow_branch_end"]``.
BRANCH_END_RTOL = TOLERANCES["massflow_branch_end"]
#: Height (radians) of a fold above θ_c that the scan cannot resolve (above its RK4 noise; docs/massflow.md §6).
SCAN_RESOLUTION = 1e-4


def _branch_end(material: Material):
    """The σ(0) → 0 end of the branch: θ_c (exact, the uniform-direction field), checked by CVODES.

    Returns a method-like output dict (status "ok" and the field at σ(0) = BRANCH_END_SIGMA·σ_hi),
    or None when θ_c is undefined (sin δ < 1/3) or not positive.
    """
    theta_c = closed_form_deg(material.delta, material.wall_friction)
    S = math.sin(material.delta_rad)
    # The uniform-direction field has cos 2χ = −(1 − S)/(2S): off the singularity cos 2ψ = −S only for
    # S > 1/2 (δ > 30°); at and below δ = 30° the σ(0) → 0 end is not this field.
    if theta_c is None or theta_c <= 0 or -(1 - S) / (2 * S) + S <= 0.05:
        return None
    theta_c = math.radians(theta_c)
    sigma = BRANCH_END_SIGMA * sigma_upper(math.sin(material.delta_rad))
    try:
        theta, dpsi = branch_angle(material, sigma, theta_c)
    except (RuntimeError, np.linalg.LinAlgError):
        return None
    if not abs(theta - theta_c) <= BRANCH_END_RTOL * theta_c or not dpsi < 0:
        return None
    theta0 = cone.start_angle(sigma, material.delta_rad)
    _, _, X = fold_residual(theta_c, math.log(sigma), np.array([material.delta_rad, material.mu, theta0]))
    return {"status": "ok", "theta_w": theta_c, "sigma0": sigma, "theta0": theta0, "states": X,
            "branch_end_deg": math.degrees(theta), "wall_psi_slope": dpsi,
            "message": "no fold above the branch end: theta_max = theta_c, the supremum approached as "
                       "sigma(0) -> 0 (not attained)"}


@dataclass(frozen=True)
class _FoldTry:
    """One rung's outcome on the fold (what the ladder climbs): its status, message and the method's output."""

    status: Status
    message: str
    method: str
    out: dict = field(default_factory=dict, repr=False)
    answered_by: str = ""
    attempts: tuple = ()


def mass_flow_limit(delta, wall_friction=None, *, mu=None, method: str = "auto",
                    half_angle=None) -> MassFlowLimit:
    """Jenike's mass-flow limit θ_max of a conical hopper for internal friction δ and wall friction Φ_w.

    θ_max is the supremum of the half angles with a radial stress field: the fold maximum of the
    branch θW(σ(0)) (``limit == "fold"``, two fields meet there) or, where the branch has no
    maximum above it, its σ(0) → 0 end θ_c (``limit == "branch_end"``, see docs/massflow.md).

    Parameters
    ----------
    delta : float or Material
        Angle of internal friction, degrees, in (0, 90); or a :class:`Material` (then no
        ``wall_friction``/``mu``).
    wall_friction, mu : float, optional
        Wall friction as the angle Φ_w in degrees (0 ≤ Φ_w ≤ δ) or as μ = tan Φ_w; exactly one.
    method : {"auto", "nlp", "shooting"}
        How the fold is found. "auto": shooting, then the NLP if the shooting's checks fail.
    half_angle : float, optional
        A hopper half angle (degrees, in (0, 90)): sets ``mass_flow``.

    Returns
    -------
    MassFlowLimit

    Raises
    ------
    ValueError
        Invalid input (the message names the parameter).
    """
    t_start = time.perf_counter()
    material = _material(delta, wall_friction, mu)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    hopper = Hopper(half_angle) if half_angle is not None else None
    common = {"delta": material.delta, "wall_friction": material.wall_friction,
              "closed_form_deg": closed_form_deg(material.delta, material.wall_friction),
              "psi_w_deg": math.degrees(material.psi_w_hopper), "half_angle": hopper.half_angle if hopper else None}
    ladder = MASSFLOW_LADDERS[method]
    first = ladder.rungs[0].method

    trail = []

    def failed(status, message, diag=None, name=first, branch_end_deg=None):
        return MassFlowLimit(theta_max_deg=None, status=_status(status), message=message, method=name,
                             solve_time_s=time.perf_counter() - t_start, branch_end_deg=branch_end_deg,
                             diagnostics=diag or {}, attempts=tuple(trail), **common)

    if math.cos(2 * material.psi_w_hopper) + math.sin(material.delta_rad) <= SINGULAR_MARGIN:
        return failed("no_solution", "the wall value psi_w lies on the stress singularity cos 2psi + sin delta = 0 "
                                  "(wall friction equal to internal friction)")
    bracket = _bracket(material)
    end = _branch_end(material)
    if bracket is None and end is None:
        return failed("no_solution", "no radial stress field: no start value sigma(0) on the axis gives "
                                     "psi = psi_w on a wall below 89 deg")
    attempts, fold, name = {}, None, first
    if bracket is not None:
        def solve_rung(rung, _material, _hopper, _guess, step=None, so_far=None):
            out = _shooting(material, bracket) if rung.method == "shooting" else _nlp(
                material, bracket, rung.options.transcription)
            attempts[rung.method] = {k: out.get(k) for k in ("status", "message", "iterations", "theta_w")}
            return _FoldTry(_status(out["status"]), out["message"], rung.method, out)

        climbed = ladder.climb(solve_rung, material, hopper, task="massflow")
        trail.extend(climbed.attempts)
        name = climbed.method
        fold = climbed.out if climbed.status is Status.OK else None
    branch_end = None if end is None else end["branch_end_deg"]
    diag = {"attempts": attempts, "bracket": None if bracket is None else
            {"sigma0": bracket[0], "theta_w_deg": math.degrees(bracket[1]), "theta0": bracket[2]}}
    if fold is not None and (end is None or fold["theta_w"] >= end["theta_w"]):
        chosen, limit = fold, "fold"
        diag.update({k: fold.get(k) for k in ("iterations", "ipopt_status", "bc_residual")})
    elif end is not None and (fold is not None or bracket is None
                              or bracket[1] <= end["theta_w"] + SCAN_RESOLUTION):
        chosen, limit = end, "branch_end"
        trail.append(Attempt("shooting", "the closed form theta_c, checked by CVODES + Newton near sigma(0) = 0",
                             Status.OK, end["message"], 0.0))
        if fold is None and bracket is not None:
            diag["note"] = (f"no fold resolved; the scan's maximum is within {SCAN_RESOLUTION:g} rad of "
                            f"theta_c, the value returned")
    else:
        last = attempts[name]
        return failed(last["status"], f"the fold was not found ({name}): {last['message']}", diag, name,
                      branch_end)
    theta_max = math.degrees(chosen["theta_w"])
    th, sig, psi = _field(chosen)
    on_fold = limit == "fold"
    return MassFlowLimit(
        theta_max_deg=theta_max, status=_status("ok"), message=chosen["message"], method=name,
        solve_time_s=time.perf_counter() - t_start, sigma_axis=chosen["sigma0"], theta_deg=_frozen(th),
        sigma=_frozen(sig), psi_deg=_frozen(psi), limit=limit, theta0_deg=math.degrees(chosen["theta0"]),
        fold_slope_rad=chosen["fold_slope"] if on_fold else None,
        fold_curvature_rad=chosen["fold_curvature"] if on_fold else None,
        wall_psi_slope=float(chosen["wall_psi_slope"]), branch_end_deg=branch_end,
        mass_flow=None if hopper is None else bool(hopper.half_angle <= theta_max), diagnostics=diag,
        answered_by="shooting" if limit == "branch_end" else name, attempts=tuple(trail), **common)


def mass_flow_verdict(material: Material, half_angle, *, method: str = "auto") -> bool | None:
    """True if a conical hopper of ``half_angle`` (degrees) is within Jenike's mass-flow limit for
    ``material`` (half_angle ≤ θ_max, no design margin), False if not, None if no limit could be computed."""
    if not isinstance(material, Material):
        raise ValueError(f"material must be a hoppercas Material, got {type(material).__name__}")
    return mass_flow_limit(material, method=method, half_angle=half_angle).mass_flow
