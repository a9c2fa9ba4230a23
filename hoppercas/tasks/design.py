"""Design problems on top of the sizing NLP: free design variables, user constraints, an objective.

The sizing NLP (one multiple-shooting problem with r* free, :mod:`hoppercas.tasks.sizing`)
becomes the equality constraints of a CasADi ``Opti`` problem whose extra variables are
the chosen design variables (θW, a).  Named quantities — ``r_star``, ``R``, ``W``,
``W_over_R``, ``r_wall`` (each at order 0 or 1), ``theta_w`` (degrees) and ``a`` — are
CasADi expressions; constraints and the objective are written with them::

    prob = DesignProblem(Material(40, mu=0.2), Hopper(30), free={"theta_w": (15, 40), "a": (0.2, 10)})
    prob.subject_to(prob.R >= 0.5)
    prob.subject_to(prob.W >= 0.4)
    prob.minimize(prob.a)
    result = prob.solve()

The optimum is re-checked independently: the sizing problem is solved again at the
optimal design (fixed θW, a) and must reproduce the design's r*, and every user
constraint must hold.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas._quiet import quiet_stderr
from hoppercas.errors import SolverError
from hoppercas.model.parameters import Hopper, Material, require_problem
from hoppercas.ladder import design_start_ladder
from hoppercas.status import Status, StatusResult
from hoppercas.tolerances import TOLERANCES
from hoppercas.tasks.sizing import insert_geometry, sizing_solver
from hoppercas.model.stages import sizing_stage_name, stage
from hoppercas.methods.transcription import MultipleShooting

__all__ = ["DesignProblem", "DesignResult", "DESIGN_VARIABLES", "QUANTITIES", "DEFAULT_BUDGET_S"]

DESIGN_VARIABLES = ("theta_w", "a")
QUANTITIES = ("r_star", "R", "W", "W_over_R", "r_wall")
_RECHECK_TOLERANCE = TOLERANCES["design_constraint"]
#: Seconds IPOPT may run in a design solve, unless ``budget_s`` says otherwise.
DEFAULT_BUDGET_S = 30.0
#: IPOPT's return statuses of a converged run.
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT's failing return statuses → (Status, the likely cause, in words).
_IPOPT_FAILURES = {
    "Infeasible_Problem_Detected": (Status.NOT_CONVERGED, "no design satisfies the constraints near the start: "
                                    "they are contradictory (e.g. W >= 0.4 and W <= 0.3) or cannot be met within "
                                    "the free variables' bounds"),
    "Restoration_Failed": (Status.NOT_CONVERGED, "IPOPT could not find a feasible point: a constraint is probably "
                           "unreachable within the free variables' bounds (e.g. R >= 1e6 with a <= 10)"),
    "Invalid_Number_Detected": (Status.INVALID_INPUT, "the objective or a constraint evaluates to NaN or inf "
                                "(check the expressions given to minimize() and subject_to())"),
    "Maximum_Iterations_Exceeded": (Status.NOT_CONVERGED, "IPOPT's iteration limit was reached"),
    "Maximum_CpuTime_Exceeded": (Status.NOT_CONVERGED, "IPOPT's CPU-time limit was reached"),
    "Maximum_WallTime_Exceeded": (Status.NOT_CONVERGED, "the budget ran out"),
    "Search_Direction_Becomes_Too_Small": (Status.NOT_CONVERGED, "IPOPT's steps became too small"),
    "Diverging_Iterates": (Status.NOT_CONVERGED, "IPOPT's iterates diverged: the objective is probably unbounded "
                           "within the bounds"),
    "Error_In_Step_Computation": (Status.NOT_CONVERGED, "IPOPT could not compute a step"),
    "Invalid_Option": (Status.INVALID_INPUT, "an IPOPT option has an invalid value (ipopt_options)"),
}
_UNKNOWN_OPTION = re.compile(r"No such IPOPT option: (\S+)")


@dataclass(frozen=True)
class DesignResult(StatusResult):
    """Outcome of a design NLP.

    Attributes
    ----------
    status : Status
        OK (optimum found and re-checked); NOT_CONVERGED (IPOPT gave up: infeasible or unreachable
        constraints, its restoration failed, the budget ran out; the message names IPOPT's return
        status and the likely cause); INVALID_INPUT (an unknown IPOPT option, or an objective or
        constraint that evaluates to NaN or inf); RECHECK_FAILED (the independent re-check rejected it).
    message : str
    values : dict
        Every named quantity at the optimum: ``theta_w`` (deg), ``a``, and ``r_star``, ``R``, ``W``,
        ``W_over_R``, ``r_wall`` with suffixes ``_order0`` and ``_order1``; empty unless IPOPT
        converged to a point within the free variables' bounds (never values outside them).
    objective : float
    hopper : Hopper
        The optimal geometry.
    recheck_r_star_gap : float or None
        The re-check's largest |r*(re-check) − r*(optimum)| over orders 0 and 1, in units of a: the
        sizing re-solved at the optimal design by the shooting reference against the design NLP's r*.
        None where the re-check did not compare them (IPOPT failed, or the re-check's sizing did).
    max_user_violation : float or None
        The largest violation of a user constraint at the optimum, in the constraints' own units
        (0 when all hold or none was given); None where the re-check did not compare the r*.
    diagnostics : dict
        Free-form extras: IPOPT status, iterations, times, the re-check's sizing result.
    """

    status: Status
    message: str
    values: dict
    objective: float
    hopper: Hopper | None
    recheck_r_star_gap: float | None = None
    max_user_violation: float | None = None
    diagnostics: dict = field(default_factory=dict, repr=False)


class DesignProblem:
    """A design NLP over the sizing problem.

    Parameters
    ----------
    material : Material
        Fixed material (sweep it by building one problem per material).
    hopper : Hopper
        The starting design (and the fixed values of variables that are not free).
    free : dict, optional
        Design variables to free, name → (lower, upper): ``"theta_w"`` in degrees, ``"a"``.
        r* (both orders) is always free: it is the sizing unknown.
    characteristics : {"stress", "velocity"}
    order : {0, 1}
        Order of the shortcut properties ``r_star``, ``R``, ``W``, ``W_over_R``, ``r_wall``
        (default 1: with the correction); :meth:`quantity` reaches both.
    transcription : MultipleShooting, optional
    """

    def __init__(self, material: Material, hopper: Hopper, *, free: dict | None = None,
                 characteristics: str = "stress", order: int = 1, transcription: MultipleShooting | None = None):
        from hoppercas.methods.ipopt import DEFAULT_TRANSCRIPTION

        require_problem(material, hopper)
        if order not in (0, 1):
            raise ValueError(f"order must be 0 or 1, got {order!r}")
        free = dict(free or {})
        for name, bounds in free.items():
            if name not in DESIGN_VARIABLES:
                raise ValueError(f"free design variables must be among {DESIGN_VARIABLES}, got {name!r}")
            if not (isinstance(bounds, (tuple, list)) and len(bounds) == 2 and bounds[0] < bounds[1]):
                raise ValueError(f"free[{name!r}] must be a (lower, upper) pair with lower < upper, got {bounds!r}")
            for b in bounds:  # the bounds must be valid geometry values themselves
                if name == "theta_w":
                    Hopper(b, a=hopper.a)
                else:
                    Hopper(hopper.half_angle, a=b)
        self.material, self.hopper, self.free = material, hopper, free
        self.characteristics, self.order = characteristics, order
        self.transcription = transcription or DEFAULT_TRANSCRIPTION
        self._stage_name = sizing_stage_name(characteristics, 1, monolithic=True)
        self._tr = self.transcription.transcribe(stage(self._stage_name))
        self._opti = ca.Opti()
        self._x = self._opti.variable(self._tr.n_x)
        self._vars = {}
        theta_w = math.radians(hopper.half_angle)
        a = hopper.a
        if "theta_w" in free:
            theta_w = self._vars["theta_w"] = self._opti.variable()
            lo, hi = free["theta_w"]
            self._opti.subject_to(self._opti.bounded(math.radians(lo), theta_w, math.radians(hi)))
        if "a" in free:
            a = self._vars["a"] = self._opti.variable()
            lo, hi = free["a"]
            self._opti.subject_to(self._opti.bounded(lo, a, hi))
        # The material is an Opti parameter: one built problem serves many materials (solve(material=...)).
        self._material = self._opti.parameter(3)  # (delta in rad, insert mu, hopper mu)
        self._p = ca.vertcat(self._material, theta_w, a)
        self._solver_options = None
        g = ca.Function("sizing_g", [self._tr.nlp["x"], self._tr.nlp["p"]], [self._tr.nlp["g"]])
        self._opti.subject_to(g(self._x, self._p) == 0)
        self._theta_w, self._a = theta_w, a
        self._objective = None
        self._user_constraints = []
        self._q = self._quantities()

    # -- named quantities ---------------------------------------------------

    def _quantities(self):
        q = {"theta_w": self._theta_w * 180 / math.pi, "a": self._a}
        names = self._tr.stage.states[self._tr.stage.unknown]
        last = self._tr.unknown_index()[:, -1]
        for order in (0, 1):
            r_star = self._x[int(self._tr.free_index()[order])]
            R, W, ratio = insert_geometry(r_star, self._theta_w, self._a)
            q.update({f"r_star_order{order}": r_star, f"R_order{order}": R, f"W_order{order}": W,
                      f"W_over_R_order{order}": ratio,
                      f"r_wall_order{order}": ca.exp(self._x[int(last[names.index(f"ln_r_down{order}")])])})
        return q

    def quantity(self, name: str, order: int | None = None):
        """The CasADi expression of a named quantity (``theta_w`` in degrees)."""
        if name in DESIGN_VARIABLES:
            return self._q[name]
        if name not in QUANTITIES:
            raise ValueError(f"quantity must be one of {QUANTITIES + DESIGN_VARIABLES}, got {name!r}")
        order = self.order if order is None else order
        if order not in (0, 1):
            raise ValueError(f"order must be 0 or 1, got {order!r}")
        return self._q[f"{name}_order{order}"]

    r_star = property(lambda self: self.quantity("r_star"), doc="r* (order of the problem)")
    R = property(lambda self: self.quantity("R"), doc="insert base radius R = a − r* sin θW")
    W = property(lambda self: self.quantity("W"), doc="gap W = 2 r* sin θW")
    W_over_R = property(lambda self: self.quantity("W_over_R"), doc="W/R")
    r_wall = property(lambda self: self.quantity("r_wall"), doc="where the characteristics meet the wall")
    theta_w = property(lambda self: self.quantity("theta_w"), doc="hopper half angle, degrees")
    a = property(lambda self: self.quantity("a"), doc="scale a")

    # -- the problem --------------------------------------------------------

    def subject_to(self, constraint):
        """Add a constraint written with the named quantities, e.g. ``prob.R >= 0.5``."""
        if not isinstance(constraint, ca.MX):
            raise ValueError("a constraint must be a CasADi relation of the problem's quantities, "
                             f"e.g. prob.R >= 0.5; got {type(constraint).__name__}")
        self._opti.subject_to(constraint)
        self._user_constraints.append(constraint)

    def minimize(self, expr):
        """Set the objective (a scalar expression of the named quantities)."""
        self._objective = expr
        self._opti.minimize(expr)

    def maximize(self, expr):
        self.minimize(-expr)

    def solve(self, material: Material | None = None, *, check: bool = False, ipopt_options: dict | None = None,
              method="auto", budget_s: float = DEFAULT_BUDGET_S) -> DesignResult:
        """Solve with IPOPT from the sizing solution of the starting design, then re-check.

        Parameters
        ----------
        material : Material, optional
            The bulk solid (default: the problem's).  The material is a parameter of the built NLP, so
            one problem serves a sweep of materials without rebuilding.
        check : bool
            Raise :class:`SolverError` (carrying the result) unless ``success``.
        ipopt_options : dict, optional
            IPOPT options (without the ``ipopt.`` prefix), e.g. ``{"hessian_approximation": "exact"}``.
        method : {"auto", "fast", "nlp"} or Ladder
            How the sizing at the starting design (the Opti's warm start) is found; its fields are
            resampled onto the design's grid.  Where they lack a state of the sizing stage (the
            shooting reference carries only the stresses), the sizing NLP on the design's own grid
            gives the start instead.
        budget_s : float
            Seconds IPOPT may run (its ``max_wall_time``; a constant, so that the built solver is
            reused); the start's sizing and the re-check come on top.  Default :data:`DEFAULT_BUDGET_S`.

        Returns
        -------
        DesignResult
            ``success=False`` with a status and a message naming the cause where IPOPT fails; no
            CasADi error escapes.
        """
        if self._objective is None:
            raise ValueError("set an objective with minimize() or maximize() before solve()")
        if isinstance(budget_s, bool) or not isinstance(budget_s, (int, float)) or not budget_s > 0 \
                or math.isnan(budget_s):
            raise ValueError(f"budget_s must be a positive number of seconds, got {budget_s!r}")
        if ipopt_options is not None and not isinstance(ipopt_options, dict):
            raise ValueError(f"ipopt_options must be a dict of IPOPT options, got {type(ipopt_options).__name__}")
        material = self.material if material is None else material
        require_problem(material, self.hopper)
        start = self._start_design()
        t0 = time.perf_counter()
        # The start: a sizing at the starting design, its states resampled at the Opti's nodes.
        names = stage(self._stage_name).states
        sizing = sizing_solver(self.characteristics, method).solve(material, start)
        if sizing.r_star_order1 is not None and not all(sizing.fields.has(n) for n in names):
            sizing = sizing_solver(self.characteristics, design_start_ladder(self.transcription)).solve(material, start)
        if sizing.r_star_order1 is None:
            return self._fail(Status.NOT_CONVERGED, f"the sizing problem at the starting design failed: "
                                                    f"{sizing.message}", {})
        nodes = np.linspace(-start.half_angle, start.half_angle, self._tr.n_nodes)
        x0 = self._tr.pack_unknowns(sizing.fields.state(nodes, names), [sizing.r_star_order0, sizing.r_star_order1])
        opti = self._opti
        opti.set_value(self._material, [material.delta_rad, float(material.insert_mu), float(material.mu)])
        opti.set_initial(self._x, x0)
        for name, var in self._vars.items():
            opti.set_initial(var, math.radians(start.half_angle) if name == "theta_w" else start.a)
        # Quasi-Newton: beyond the square sizing system only the few design variables are free, and
        # the exact Hessian of the RK4 graph costs seconds to generate (docs/performance.md).
        # bound_relax_factor 0: the answer lies inside the bounds the user gave, not 1e-8 outside them
        ipopt = {"print_level": 0, "sb": "yes", "tol": 1e-10, "max_iter": 500, "bound_relax_factor": 0.0,
                 "hessian_approximation": "limited-memory", **(ipopt_options or {}),
                 "max_wall_time": float(min(budget_s, (ipopt_options or {}).get("max_wall_time", math.inf)))}
        opts = {"ipopt": ipopt,
                "print_time": False, "expand": self.transcription.expandable, "error_on_fail": False}
        if opts != self._solver_options:  # set once: Opti then reuses its built solver for every material
            opti.solver("ipopt", opts)
            self._solver_options = opts
        error = None
        try:
            with quiet_stderr():
                out = opti.solve_limited()
        except RuntimeError as exc:  # CasADi's own errors (an unknown option, a failed evaluation)
            error, out = str(exc), None
            self._solver_options = None  # rebuild the solver at the next call
        diag = {"build_and_guess_s": time.perf_counter() - t0}
        try:  # after a failed solve too: IPOPT's return status says why
            stats = opti.stats()
        except RuntimeError:  # no solver ran (e.g. an unknown option)
            stats = {}
        diag.update(ipopt_status=stats.get("return_status"), iterations=stats.get("iter_count"),
                    solve_time_s=time.perf_counter() - t0, budget_s=budget_s)
        if error is not None or diag["ipopt_status"] not in _CONVERGED:
            result = self._ipopt_failure(diag, error, budget_s)
        else:
            values = {k: float(out.value(v)) for k, v in self._q.items()}
            objective = float(out.value(self._objective))
            result = self._recheck(material, values, objective, _hopper_or_none(values), diag, out)
        if check and not result.success:
            raise SolverError(f"design: {result.message}", result)
        return result

    def _ipopt_failure(self, diag, error, budget_s) -> DesignResult:
        """The result of an IPOPT run that did not converge: a status and the cause, no values."""
        if error is not None and diag["ipopt_status"] not in _IPOPT_FAILURES:
            option = _UNKNOWN_OPTION.search(error)
            if option:
                return self._fail(Status.INVALID_INPUT, f"ipopt_options: no such IPOPT option {option.group(1)!r}",
                                  diag)
            diag["error"] = error
            return self._fail(Status.NOT_CONVERGED, f"IPOPT stopped with an error: {error.strip().splitlines()[-1]}",
                              diag)
        name = diag["ipopt_status"]
        status, cause = _IPOPT_FAILURES.get(name, (Status.NOT_CONVERGED, "IPOPT did not converge"))
        if name == "Maximum_WallTime_Exceeded":
            cause = f"the budget of {budget_s:g} s ran out (budget_s=)"
        return self._fail(status, f"{cause} (IPOPT: {name}, {diag['iterations']} iterations)", diag)

    def _within_bounds(self, values) -> bool:
        for name, (lo, hi) in self.free.items():
            if not lo <= values[name] <= hi:
                return False
        return True

    def _start_design(self):
        theta = self.hopper.half_angle
        a = self.hopper.a
        if "theta_w" in self.free:
            theta = min(max(theta, self.free["theta_w"][0]), self.free["theta_w"][1])
        if "a" in self.free:
            a = min(max(a, self.free["a"][0]), self.free["a"][1])
        return Hopper(theta, a=a)

    def _recheck(self, material, values, objective, hopper, diag, out):
        """Independent re-check: re-size at the optimal design; user constraints must hold."""
        if hopper is None or not all(np.isfinite(v) for v in values.values()) or not self._within_bounds(values):
            return self._fail(Status.NOT_CONVERGED, f"IPOPT returned '{diag['ipopt_status']}' with non-finite values "
                                                    f"or values outside the free variables' bounds", diag)
        # Independent: the shooting reference, not the NLP that produced the optimum.
        check = sizing_solver(self.characteristics, "shooting").solve(material, hopper)
        diag["recheck"] = check
        if check.r_star_order1 is None:
            return self._fail(Status.RECHECK_FAILED, f"re-check failed: sizing at the optimum: {check.message}", diag, values,
                              objective, hopper)
        gaps = [abs(check.r_star_order0 - values["r_star_order0"]),
                abs(check.r_star_order1 - values["r_star_order1"])]
        worst_user = 0.0
        for c in self._user_constraints:
            worst_user = max(worst_user, _violation(out, c))
        recheck = {"recheck_r_star_gap": max(gaps), "max_user_violation": worst_user}
        if max(gaps) > _RECHECK_TOLERANCE or worst_user > _RECHECK_TOLERANCE:
            return self._fail(Status.RECHECK_FAILED, f"re-check failed: r* gap {max(gaps):.3g}, user-constraint violation "
                                 f"{worst_user:.3g} (tolerance {_RECHECK_TOLERANCE:g})",
                              diag, values, objective, hopper, **recheck)
        return DesignResult(status=Status.OK, message="optimum found; re-checked by an independent sizing solve",
                            values=values, objective=objective, hopper=hopper, diagnostics=diag, **recheck)

    def _fail(self, status, message, diag, values=None, objective=math.nan, hopper=None, *,
              recheck_r_star_gap=None, max_user_violation=None):
        return DesignResult(status=status, message=message, values=values or {}, objective=objective,
                            hopper=hopper, recheck_r_star_gap=recheck_r_star_gap,
                            max_user_violation=max_user_violation, diagnostics=diag)


def _violation(out, constraint) -> float:
    """How far a relation `lhs <= rhs`, `lhs >= rhs` or `lhs == rhs` is violated at the solution."""
    dep = constraint.dep(0), constraint.dep(1)
    lhs, rhs = (np.asarray(out.value(d), dtype=float) for d in dep)
    if constraint.is_op(ca.OP_LE):
        return float(np.max(np.maximum(lhs - rhs, 0)))
    if constraint.is_op(ca.OP_LT):
        return float(np.max(np.maximum(lhs - rhs, 0)))
    return float(np.max(np.abs(lhs - rhs)))


def _hopper_or_none(values):
    try:
        return Hopper(values["theta_w"], a=values["a"])
    except ValueError:
        return None
