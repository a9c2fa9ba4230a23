"""The reference solver: staged single shooting, the paper's method.

Each stage integrates its block (with the blocks it depends on) from the
insert wall θ1 to the hopper wall θ2 with CVODES and adjusts the unknown
initial values by Newton's method until the boundary conditions hold:

* order 0: the one unknown σ⁰(θ1) (ψ⁰(θ1) = −ψ_w fixes the other), found by a
  bracketing search that survives initial-value problems which fail for part
  of the σ⁰(θ1) range, then a safeguarded Newton iteration in the bracket;
* order 1: (w, z)(θ1) — a linear problem, Newton converges in one step;
* velocity: (v_r⁰, v_r¹, v_θ¹, flux⁰)(θ1) — linear as well.

Everything is built from the CasADi Functions of :mod:`hoppercas.model.stages` (and
through them :mod:`hoppercas.model.equations`); integrators are built once per
(stage, tolerance, grid) and take the parameters as ``p``.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hoppercas.model import equations, geometry
from hoppercas.errors import SolverError
from hoppercas.model.parameters import Hopper, Material, parameter_vector, require_problem
from hoppercas.results import FieldSolution, velocity_singularity
from hoppercas.status import Status
from hoppercas.tolerances import TOLERANCES
from hoppercas.model.stages import initial_guess, stage, stages_for
from hoppercas.methods import deadline
from hoppercas.methods.integrate import (DEFAULT_NODES, DEFAULT_RTOL, IntegrationFailure, OutOfTime, call_integrator,
                                         cvodes_options, locate_failure, stage_dae, validate_tolerance)
from hoppercas.model.equations import DELTA, MU_INSERT, THETA_W

__all__ = ["solve_shooting", "newton_stage", "assemble_fields", "Shooting", "DEFAULT_RTOL", "DEFAULT_NODES",
           "BC_TOLERANCE", "IntegrationFailure", "OutOfTime"]

#: A converged shooting solution must meet every boundary condition to this.
BC_TOLERANCE = TOLERANCES["shooting_bc"]
#: Where the reference tightens CVODES to (tenfold steps; 1.5: the steps' rounding) before it gives up.
RTOL_TIGHTEST = TOLERANCES["cvodes_rtol_tightest"]
#: The order-0 search's range of σ⁰(θ1) (ρ g a units), beyond which no solution is taken to exist: σ⁰(θ1)
#: ranges from about 1 to 12 on the designs of problems/, so these are many decades outside it.
SIGMA0_RANGE = (1e-12, 1e12)
#: The order-0 bracket [lo, hi] in σ⁰(θ1) is exhausted where hi / lo − 1 falls to this (rounding of σ⁰).
BRACKET_RTOL = 1e-13
#: The order-0 Newton inside the bracket stops at rounding level: |ψ⁰(θ2) − ψ_w| (radians) at most
#: ROUNDING_RESIDUAL, or the bracket narrower than ROUNDING_WIDTH times its upper end.
ROUNDING_RESIDUAL, ROUNDING_WIDTH = 1e-14, 1e-15
#: A stage's Newton has converged where its largest residual is at most this times max(1, |u|): the
#: rounding level of the map u → residual (its BC tolerance is BC_TOLERANCE, far above).
NEWTON_ROUNDING = 1e-13


@dataclass(frozen=True)
class Shooting:
    """Options of the ``"shooting"`` method, the reference: CVODES + Newton, the paper's method.

    Parameters
    ----------
    rtol : float
        CVODES relative tolerance (absolute: a tenth of it), in (0, 1e-3].
    nodes : int
        Dense-output nodes of the returned fields, >= 17.
    """

    rtol: float = DEFAULT_RTOL
    nodes: int = DEFAULT_NODES

    def __post_init__(self):
        validate_tolerance(self.rtol)
        if isinstance(self.nodes, bool) or not isinstance(self.nodes, int) or self.nodes < 17:
            raise ValueError(f"nodes must be an integer >= 17, got {self.nodes!r}")

    def describe(self) -> str:
        return f"CVODES shooting, rtol = {self.rtol:g}"
_TASKS = ("order0", "order1", "velocity")


@functools.lru_cache(maxsize=None)
@deadline.builder
def _newton_function(stage_name: str, rtol: float, nodes: int) -> ca.Function:
    """(u, known, p) → (bc residual, d residual / du, states on the node grid) for one stage.

    ``u`` holds the stage's unknown states at θ1, then its free scalars (r* of sizing).

    The residual is taken from the very trajectory that is returned as the
    dense output, so the fields meet the boundary conditions to the Newton
    tolerance, not merely to the integration tolerance.
    """
    st = stage(stage_name)
    grid = np.linspace(0.0, 1.0, nodes)
    F = ca.integrator(f"{stage_name}_shoot", "cvodes", stage_dae(st), 0.0, grid[1:], cvodes_options(rtol))
    u = ca.MX.sym("u", st.n_unknown + st.n_free)  # unknown initial states, then the free scalars
    known = ca.MX.sym("known", st.unknown.start)
    p = ca.MX.sym("p", len(equations.PARAMETER_NAMES))
    xa = ca.vertcat(known, u[:st.n_unknown])
    xs = ca.horzcat(xa, F(x0=xa, p=p)["xf"])
    res = st.bc(xa, xs[:, -1], p, u[st.n_unknown:])
    return ca.Function(f"{stage_name}_newton", [u, known, p], [res, ca.jacobian(res, u), xs],
                       ["u", "known", "p"], ["residual", "jacobian", "states"])


def _order0(p, rtol, nodes, max_iter=200):
    """Find σ⁰(θ1) with ψ⁰(θ2) = ψ_w(hopper), given ψ⁰(θ1) = −ψ_w(insert).

    Returns ``(states or None, evaluations, failure or None)``; ``failure`` is
    a (status, message) pair.
    """
    fn = _newton_function("order0", rtol, nodes)
    psi1 = equations.psi_wall(p[DELTA], p[MU_INSERT])
    evaluations = 0
    last = {}

    def residual(sig):
        nonlocal evaluations
        evaluations += 1
        try:
            res, jac, xs = call_integrator(lambda: fn([sig, -psi1], [], p))
        except IntegrationFailure:
            return None, None
        last[sig] = xs
        return float(res[1, 0]), float(jac[1, 0])

    # Phase 1: a point with R < 0 (σ⁰(θ1) large enough) and a lower point where
    # R ≥ 0 or the IVP fails.  R decreased with σ⁰(θ1) in every case examined;
    # the phases below rely only on the bracket, not on monotonicity.
    factor = 4.0
    sig = 1.0
    R, dR = residual(sig)
    lo = hi = None  # (σ, R, dR); R is None where the IVP failed
    if R is not None and R < 0:
        hi = (sig, R, dR)
        while lo is None:
            sig /= factor
            if sig < SIGMA0_RANGE[0]:
                return None, evaluations, (Status.NO_SOLUTION, f"psi0(theta2) - psi_w stays negative down to sigma0(theta1) = "
                                               f"{sig:.3g}: no order-0 solution")
            R, dR = residual(sig)
            if R is None or R >= 0:
                lo = (sig, R, dR)
            else:
                hi = (sig, R, dR)
    else:
        lo = (sig, R, dR)
        while hi is None:
            sig *= factor
            if sig > SIGMA0_RANGE[1]:
                what = ("the initial-value problem fails" if lo[1] is None
                        else f"psi0(theta2) - psi_w stays positive ({lo[1]:.3g} rad)")
                return None, evaluations, (Status.NO_SOLUTION, f"{what} for all sigma0(theta1) up to {sig:.3g}: "
                                              f"no order-0 solution for these parameters")
            R, dR = residual(sig)
            if R is not None and R < 0:
                hi = (sig, R, dR)
            else:
                lo = (sig, R, dR)
    # Phase 2: while the lower end is a failure, bisect (in log σ) towards the
    # edge of the failing range, looking for R ≥ 0.
    while lo[1] is None:
        if hi[0] / lo[0] - 1 < BRACKET_RTOL:
            why = locate_failure("order0", [lo[0], -psi1], p, rtol)
            return None, evaluations, (
                Status.NO_SOLUTION, f"no order-0 solution for these parameters: for sigma0(theta1) >= {hi[0]:.10g} the "
                   f"hopper-wall condition is missed (psi0(theta2) - psi_w = {math.degrees(hi[1]):.4g} deg < 0), "
                   f"and for smaller sigma0(theta1) the initial-value problem fails: {why}")
        mid = math.sqrt(lo[0] * hi[0])
        R, dR = residual(mid)
        if R is None or R >= 0:
            lo = (mid, R, dR)
        else:
            hi = (mid, R, dR)
    # Phase 3: safeguarded Newton inside the bracket [a (R ≥ 0), b (R < 0)].
    a, b = lo[0], hi[0]
    x, R, dR = lo if abs(lo[1]) < abs(hi[1]) else hi
    for _ in range(max_iter):
        if abs(R) <= ROUNDING_RESIDUAL or (b - a) <= ROUNDING_WIDTH * b:
            return last[x], evaluations, None
        x_new = x - R / dR if dR != 0 else math.inf
        if not (a < x_new < b):
            x_new = 0.5 * (a + b)
        R_new, dR_new = residual(x_new)
        if R_new is None:
            return None, evaluations, (Status.NOT_CONVERGED, f"the order-0 IVP failed at sigma0(theta1) = {x_new:.10g} inside "
                                          f"the bracket [{a:.10g}, {b:.10g}]")
        if R_new >= 0:
            a = x_new
        else:
            b = x_new
        x, R, dR = x_new, R_new, dR_new
    return last[x], evaluations, (Status.NOT_CONVERGED, f"order-0 Newton did not converge in {max_iter} iterations "
                                     f"(|R| = {abs(R):.3g})")


def newton_stage(name, known, p, rtol=DEFAULT_RTOL, nodes=DEFAULT_NODES, guess=None, max_iter=30):
    """Newton's method on one stage's unknown initial values and free scalars.

    Used for the stages after order 0 (order 1 and velocity are linear; the
    sizing characteristics nearly so).  Returns ``(states, free, iterations,
    failure or None)``; states of shape (n, nodes).
    """
    st = stage(name)
    fn = _newton_function(name, rtol, nodes)
    u = np.zeros(st.n_unknown + st.n_free) if guess is None else np.array(guess, dtype=float)
    previous = math.inf
    xs, u_prev, step = None, None, None
    for it in range(1, max_iter + 1):
        try:
            res, jac, xs_new = call_integrator(lambda: fn(u, known, p))
        except IntegrationFailure:
            if step is None:
                raise
            step = 0.5 * step  # backtrack along the last Newton direction
            u = u_prev - step
            continue
        xs = xs_new
        worst = float(np.max(np.abs(res)))
        scale = max(1.0, float(np.max(np.abs(u))))
        # Converged, or stalled at the integrator's noise floor well inside the BC tolerance
        # (adaptive steps make the map u → residual smooth only to about rtol).
        if worst <= NEWTON_ROUNDING * scale or (worst > 0.5 * previous and worst <= 0.1 * BC_TOLERANCE * scale):
            return xs, u[st.n_unknown:], it, None
        previous = worst
        step = np.linalg.solve(jac, res.ravel())
        u_prev = u
        u = u - step
    return xs, u[st.n_unknown:], max_iter, (Status.NOT_CONVERGED, f"{name} Newton did not converge (max |residual| = {worst:.3g})")


def solve_shooting(material: Material, hopper: Hopper, task: str = "velocity", *,
                   rtol: float = DEFAULT_RTOL, nodes: int = DEFAULT_NODES, check: bool = False) -> FieldSolution:
    """Solve the staged system by shooting from the insert wall, once, at ``rtol``.

    Where CVODES' noise exceeds the boundary tolerance the re-check fails (``RECHECK_FAILED``); the
    tasks' ladders then try again tighter (:func:`hoppercas.ladder.shooting_steps`).

    Parameters
    ----------
    material, hopper : Material, Hopper
    task : {"order0", "order1", "velocity"}
        The last stage to solve; the stages before it are solved first.
        ``"order1"`` gives the stresses only (no velocity equations are built).
    rtol : float
        CVODES relative tolerance (absolute tolerance rtol/10), default ``TOLERANCES["cvodes_rtol"]``.
    nodes : int
        Nodes of the dense output used by the interpolants, ≥ 17.
    check : bool
        If true, raise :class:`SolverError` instead of returning a failed result.

    Returns
    -------
    FieldSolution
        ``method == "shooting"``; diagnostics hold iterations and the solve time.
        If a later stage fails (e.g. the velocities in a stagnant zone), the
        earlier stages' fields are kept and ``status``/``message`` say why.
    """
    require_problem(material, hopper)
    if task not in _TASKS:
        raise ValueError(f"task must be one of {_TASKS}, got {task!r}")
    rtol = validate_tolerance(rtol)
    if isinstance(nodes, bool) or not isinstance(nodes, int) or nodes < 17:
        raise ValueError(f"nodes must be an integer >= 17, got {nodes!r}")

    t_start = time.perf_counter()
    try:
        # One try at rtol: where CVODES' noise exceeds the BC tolerance (near the existence limits
        # ψ⁰(θ2) is extremely sensitive to σ⁰(θ1)) the re-check fails, and the ladder's steps try
        # again tighter (hoppercas.ladder.shooting_steps), each recorded as an attempt.
        result = _solve(material, hopper, task, rtol, nodes)
    except OutOfTime as exc:
        result = assemble_fields(material, hopper, [], None, parameter_vector(material, hopper),
                                 (Status.NOT_CONVERGED, f"out of time: {exc}"), {"rtol": rtol, "nodes": nodes})
    result.diagnostics["solve_time_s"] = time.perf_counter() - t_start
    if check and not result.success:
        raise SolverError(f"shooting: {result.message}", result)
    return result


def _solve(material, hopper, task, rtol, nodes):
    p = parameter_vector(material, hopper)
    diagnostics = {"rtol": rtol, "nodes": nodes, "iterations": {}}
    singular = material.wall_on_stress_singularity
    if singular:
        return assemble_fields(material, hopper, [], None, p, (Status.NO_SOLUTION, singular), diagnostics)
    states, failure, solved = None, None, []
    for name in stages_for(task):
        if name == "order0":
            new_states, its, failure = _order0(p, rtol, nodes)
        else:
            theta_w = math.degrees(float(p[THETA_W]))
            failure = (velocity_singularity(states[1], np.linspace(-theta_w, theta_w, states.shape[1]))
                       if name == "velocity" else None)
            if failure is not None:
                break
            try:
                values, free = initial_guess(stage(name), [0.0], p)  # the stage's own start, at θ1
                new_states, _, its, failure = newton_stage(name, states[:, 0], p, rtol, nodes,
                                                           np.concatenate([values[:, 0], free]))
            except IntegrationFailure as exc:
                failure = (Status.NOT_CONVERGED, f"{name}: the initial-value problem failed: {exc}")
                break
        diagnostics["iterations"][name] = its
        if new_states is None:
            break
        states = new_states
        solved.append(name)
        if failure is not None:
            break
    return assemble_fields(material, hopper, solved, states, p, failure, diagnostics)


def assemble_fields(material, hopper, solved, states, p, failure, diagnostics):
    """The FieldSolution of shooting states of the stages ``solved`` (rates from the ODE, BC residuals,
    and the re-check: every boundary residual within :data:`BC_TOLERANCE`)."""
    common = dict(method="shooting", material=material, hopper=hopper, diagnostics=diagnostics)
    if not solved:
        status, message = failure
        return FieldSolution(status=status, message=message, stages=(), theta=np.zeros(0),
                             states=np.zeros((0, 0)), rates=np.zeros((0, 0)), **common)
    last = stage(solved[-1])
    nodes = states.shape[1]
    s_nodes = np.linspace(0.0, 1.0, nodes)
    theta_w = float(p[THETA_W])
    theta = geometry.theta_of_s(s_nodes, theta_w)
    rates = equations.mapped(last.rhs, nodes)(s_nodes[None, :], states, p).full() / geometry.dtheta_ds(theta_w)
    bc = {}
    for name in solved:
        n = stage(name).n_states
        bc[name] = stage(name).bc(states[:n, 0], states[:n, -1], p, []).full().ravel()
    status, message = (Status.OK, "converged") if failure is None else failure
    worst = max(float(np.max(np.abs(v))) for v in bc.values())
    if status is Status.OK and not (np.all(np.isfinite(states)) and np.all(np.isfinite(rates)) and worst <= BC_TOLERANCE):
        status, message = Status.RECHECK_FAILED, f"re-check failed: max boundary residual {worst:.3g} > {BC_TOLERANCE:g}"
    return FieldSolution(status=status, message=message, stages=tuple(solved), theta=theta, states=states,
                         rates=rates, state_names=last.states, bc_residuals=bc, **common)
