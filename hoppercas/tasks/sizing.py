"""Insert sizing by Johanson's criterion: r*, R, W and W/R at order 0 and with the first-order correction.

Geometry (NOTES.md): the insert's top is at r_top = a / sin θW on the insert wall θ1;
the downstream characteristic from the top meets the hopper wall at r_w; r* is the
distance along θ1 of the insert's bottom edge for which the upstream characteristic
from (r*, θ1) meets the hopper wall at the same r_w.  Then R = a − r* sin θW,
W = 2 r* sin θW and W/R = 2 r* sin θW / (a − r* sin θW).

Two methods:

* ``"nlp"`` — one multiple-shooting NLP (IPOPT) whose unknowns are the order-0 and
  order-1 stress states and ln r of both characteristics of both orders on the
  grid, and the free scalars r*₀, r*₁; constraints: continuity, the stress BCs,
  ``r_down(θ1) = r_top``, ``r_up(θ1) = r*``, ``r_down(θ2) = r_up(θ2)``.
* ``"shooting"`` — the reference: shooting stresses, then Newton on r* with CVODES.

``SizingSolver(fast_shooting=...)`` (and :data:`FAST_SIZING`) first tries block-by-block
shooting on fixed RK4 steps, compiled (:mod:`hoppercas.methods.fast`), and uses its answer
only where its own error estimates accept it; otherwise the NLP answers.

Either way the curves are re-checked for admissibility on a dense grid; if the
first-order curves leave their admissible range the order-0 answer is still
given and ``status``/``message`` say why the corrected one is not.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from hoppercas.model import equations
from hoppercas.tasks.characteristics import ADMISSIBLE_MARGIN, describe_breakdown
from hoppercas.model.equations import insert_geometry
from hoppercas.errors import SolverError
from hoppercas.methods.fast import FixedStepShooting
from hoppercas.model.parameters import Hopper, Material, parameter_vector
from hoppercas.results import FieldSolution
from hoppercas.model.stages import sizing_stage_name, stage
from hoppercas.methods.transcription import MultipleShooting

__all__ = ["SizingResult", "SizingSolver", "size_insert", "sizing_solver", "insert_geometry", "METHODS",
           "FAST_SIZING", "CONDENSED_SIZING"]

METHODS = ("nlp", "shooting")
#: The condensed-Newton NLP path: 160 RK4 steps and the condensed Newton solver
#: (:mod:`hoppercas.methods.newton`, compiled to C when a compiler is found) on the square sizing system.
#: It is re-checked by its global error estimate, with r* judged in units of W/R. Over the 39
#: sizing designs of problems/ the true W/R error was at most 1.6x that estimate
#: (``examples/condensed_path_error_study.py``, docs/sizing.md), so accepting estimates <= 2e-9 keeps
#: W/R within about 3e-9. Where the estimate is larger (steep curves, high friction), the same
#: method on twice the intervals tries next (estimates about 16x smaller); where that is rejected
#: too, or Newton does not converge, the default transcription (IPOPT, then its CVODES fallback)
#: answers instead.
CONDENSED_SIZING = {"transcription": MultipleShooting(N=20, substeps=8), "nonlinear_solver": "condensed",
                    "recheck_method": "estimate", "recheck_tolerance": 2e-9,
                    "refine": MultipleShooting(N=40, substeps=8), "fallback": MultipleShooting(N=30, substeps=8)}
#: The fast path (:class:`hoppercas.methods.fast.FastSizing`, one compiled call): block-by-block
#: shooting on 48 RK6 steps, refined on regraded grids, a homotopy in wall friction where Newton
#: fails, its Richardson estimates accepted up to 1e-8 |W/R| (docs/sizing.md,
#: ``examples/fast_path_distribution.py``). What it does not answer goes to :data:`CONDENSED_SIZING`.
FAST_SIZING = {"fast_shooting": FixedStepShooting(), **CONDENSED_SIZING}


@dataclass(frozen=True)
class SizingResult:
    """Insert size by the criterion, without (order 0) and with (order 1) the correction.

    Attributes
    ----------
    method : {"nlp", "shooting", "fast-shooting"}
        "fast-shooting": answered by the fast path (``SizingSolver(fast_shooting=...)``).
    characteristics : {"stress", "velocity"}
    status : int
        0 both orders found; 3 the order-1 curve left its admissible range (order 0 still given);
        1 not converged; 2 no order-0 stress solution.
    message : str
    material, hopper : Material, Hopper
    r_star_order0, r_star_order1 : float or None
        Distance of the insert's bottom edge from O along θ1 (None where undefined).
    r_wall_order0, r_wall_order1 : float or None
        Where the downstream characteristic from the insert's top meets the hopper wall.
    curves : dict
        ``(order, "downstream"|"upstream") → (theta_deg, r)`` arrays for plotting.
    diagnostics : dict
    """

    method: str
    characteristics: str
    status: int
    message: str
    material: Material
    hopper: Hopper
    r_star_order0: float | None = None
    r_star_order1: float | None = None
    r_wall_order0: float | None = None
    r_wall_order1: float | None = None
    curves: dict = field(default_factory=dict, repr=False)
    diagnostics: dict = field(default_factory=dict, repr=False)

    @property
    def success(self) -> bool:
        return self.status == 0

    @property
    def r_top(self) -> float:
        return self.hopper.a / math.sin(self.hopper.theta_w_rad)

    def _derived(self, order, what):
        r_star = self.r_star_order0 if order == 0 else self.r_star_order1
        if r_star is None:
            return None
        R, W, ratio = insert_geometry(r_star, self.hopper.theta_w_rad, self.hopper.a)
        return {"R": R, "W": W, "W_over_R": ratio}[what]

    @property
    def R_order0(self):
        """Insert base radius R = a − r* sin θW without correction."""
        return self._derived(0, "R")

    @property
    def R_order1(self):
        return self._derived(1, "R")

    @property
    def W_order0(self):
        """Horizontal gap W = 2 r* sin θW between the insert's bottom edge and the wall."""
        return self._derived(0, "W")

    @property
    def W_order1(self):
        return self._derived(1, "W")

    @property
    def W_over_R_order0(self):
        return self._derived(0, "W_over_R")

    @property
    def W_over_R_order1(self):
        return self._derived(1, "W_over_R")

    def as_dict(self) -> dict:
        """The CLI's JSON keys."""
        out = {}
        for order in (0, 1):
            for key in ("r_star", "W_over_R", "R", "W", "r_wall"):
                out[f"{key}_order{order}"] = getattr(self, f"{key}_order{order}")
        solve_time = self.diagnostics.get("solve_time_s")
        out.update(status=self.status, success=self.success, message=self.message, method=self.method,
                   characteristics=self.characteristics, solve_time_s=solve_time)
        return out


# ---------------------------------------------------------------------------
# Shared post-processing: curves and the admissibility re-check
# ---------------------------------------------------------------------------

def _check_curves(states, st, theta, p, kind, orders, margins=None):
    """Curves (order, family) → (θ°, r) and the first admissibility failure per order (or None).

    ``states``: dense states of the sizing stage ``st`` at ``theta``; ``margins``: its
    ``Stage.margins`` there, if the solver already evaluated them.
    """
    curves, failures = {}, {}
    families = (("downstream", "down"), ("upstream", "up"))
    curve_names = [f"ln_r_{short}{order}" for order in orders for _, short in families]
    ln_r = states[[st.states.index(n) for n in curve_names]]
    if margins is None:
        s = (np.asarray(theta) + p[3]) / (2 * p[3])
        margins = equations.mapped(st.margins, s.size)(s[None, :], states, p).full()
    margins = margins[[st.margin_states.index(n) for n in curve_names]]
    theta_deg = np.degrees(theta)
    for i, (order, (family, _)) in enumerate((o, f) for o in orders for f in families):
        if i % 2 == 0:
            failures[order] = None
        if not np.all(np.isfinite(ln_r[i])):
            failures[order] = failures[order] or f"the order-{order} {family} curve is not finite"
            continue
        bad = ~(margins[i] > ADMISSIBLE_MARGIN)
        if np.any(bad):
            k = int(np.argmax(bad))
            failures[order] = failures[order] or describe_breakdown(
                kind, family, order, theta_deg[k], math.exp(ln_r[i, k]))
        curves[(order, family)] = (theta_deg, np.exp(ln_r[i]))
    return curves, failures


def _assemble(method, kind, material, hopper, states, st, theta, free_by_order, diag, failure=None,
              margins=None):
    """SizingResult from dense states of a sizing stage (either method)."""
    p = parameter_vector(material, hopper)
    orders = sorted(free_by_order)
    curves, bad = _check_curves(states, st, theta, p, kind, orders, margins)
    values = {}
    for order in (0, 1):
        ok = order in free_by_order and bad.get(order) is None
        values[f"r_star_order{order}"] = float(free_by_order[order]) if ok else None
        values[f"r_wall_order{order}"] = float(curves[(order, "downstream")][1][-1]) if ok else None
    if values["r_star_order0"] is None:
        status, message = 3, bad.get(0) or (failure or (1, "order 0 not solved"))[1]
    elif values["r_star_order1"] is None:
        status = 3
        message = f"order 0 found; with correction: {bad.get(1) or (failure[1] if failure else 'not solved')}"
    else:
        status, message = 0, "converged; curves admissible"
    return SizingResult(method=method, characteristics=kind, status=status, message=message, material=material,
                        hopper=hopper, curves=curves, diagnostics=diag, **values)


def _failed(method, kind, material, hopper, status, message, diag):
    return SizingResult(method=method, characteristics=kind, status=status, message=message, material=material,
                        hopper=hopper, diagnostics=diag)


# ---------------------------------------------------------------------------
# The NLP
# ---------------------------------------------------------------------------

class SizingSolver:
    """Reusable sizing NLP: one IPOPT problem with r* free, for any material and geometry.

    Parameters
    ----------
    characteristics : {"stress", "velocity"}
    transcription : MultipleShooting, optional
        Default: the field NLPs' default.
    ipopt_options : dict, optional
    fast_shooting : FixedStepShooting, optional
        Try block-by-block shooting on fixed RK4 steps first (:mod:`hoppercas.methods.fast`);
        where it does not converge, a curve leaves its admissible range, or its error estimate
        exceeds its tolerance, the NLP answers instead (``diagnostics["fast_shooting_rejected"]``
        says why).
    **field_solver_options
        Passed to :class:`~hoppercas.methods.ipopt.FieldSolver`: ``nonlinear_solver="newton"`` (the fast
        path for the square sizing system), ``recheck_tolerance``, ``fallback``.
    """

    def __init__(self, characteristics: str = "stress", transcription: MultipleShooting | None = None, *,
                 ipopt_options: dict | None = None, fast_shooting: FixedStepShooting | None = None,
                 **field_solver_options):
        from hoppercas.methods.ipopt import FieldSolver

        if fast_shooting is not None and not isinstance(fast_shooting, FixedStepShooting):
            raise ValueError(f"fast_shooting must be a FixedStepShooting or None, got {type(fast_shooting).__name__}")
        self.characteristics = characteristics
        self._name = sizing_stage_name(characteristics, 1, monolithic=True)  # validates the kind
        self.fast_shooting = fast_shooting
        self._fast = {}  # steps → FastSizingFunction, built on first use
        self._options = dict(transcription=transcription, ipopt_options=ipopt_options, **field_solver_options)
        self._full = FieldSolver(self._name, transcription, ipopt_options=ipopt_options, **field_solver_options)
        self._order0 = None  # built only if the corrected problem fails
        self._stress = None  # built only to explain a failure

    def _stress_solver(self):
        from hoppercas.methods.ipopt import FieldSolver

        if self._stress is None:
            self._stress = FieldSolver("order1", self._options["transcription"])
        return self._stress

    @property
    def field_solver(self):
        """The underlying :class:`~hoppercas.methods.ipopt.FieldSolver` of the one sizing NLP."""
        return self._full

    def solve(self, material: Material, hopper: Hopper, *, initial_guess: SizingResult | None = None,
              check: bool = False) -> SizingResult:
        """Size the insert for ``material`` and ``hopper``; ``initial_guess`` a neighbouring result."""
        if initial_guess is not None and not isinstance(initial_guess, SizingResult):
            raise ValueError(f"initial_guess must be a SizingResult or None, got {type(initial_guess).__name__}")
        guess = initial_guess.diagnostics.get("field_solution") if initial_guess is not None else None
        t0 = time.perf_counter()
        rejected = None
        if self.fast_shooting is not None:
            result, rejected = self._solve_fast(material, hopper, initial_guess, t0)
            if result is not None:
                return result
        result = self._solve_nlp(material, hopper, guess, t0)
        if rejected is not None:
            result.diagnostics["fast_shooting_rejected"] = rejected
        if check and not result.success:
            raise SolverError(f"sizing ({self.characteristics}, nlp): {result.message}", result)
        return result

    def _solve_nlp(self, material, hopper, guess, t0):
        from hoppercas.methods.ipopt import FieldSolver

        if self.characteristics == "velocity":
            # (4.4) needs |ψ⁰| < 45° everywhere; a cheap stress solve says so before the big NLP.
            stress = self._stress_solver().solve(material, hopper)
            undefined = _velocity_characteristics_undefined("velocity", stress) if stress.success else ""
            if undefined or not stress.success:
                return _failed("nlp", "velocity", material, hopper, 3 if undefined else stress.status,
                               undefined or stress.message, {"solve_time_s": time.perf_counter() - t0})
        sol = self._full.solve(material, hopper, initial_guess=guess)
        result = self._from_solution(sol, self._name, material, hopper, (0, 1), time.perf_counter() - t0)
        if result.r_star_order0 is None and result.status != 2:
            # The corrected problem failed as a whole (not converged, or its curves ran into the
            # singular region so that an integration failed): solve the order-0 problem alone.
            name0 = sizing_stage_name(self.characteristics, 0, monolithic=True)
            if self._order0 is None:
                self._order0 = FieldSolver(name0, **self._options)
            sol0 = self._order0.solve(material, hopper)
            why = result.message
            result = self._from_solution(sol0, name0, material, hopper, (0,), time.perf_counter() - t0)
            if result.r_star_order0 is not None:
                result = _replace_message(result, 3, f"order 0 found; with correction the NLP failed: {why}")
        return result

    def _solve_fast(self, material, hopper, initial_guess, t0):
        """(SizingResult, None) from the fast path, or (None, why it was rejected)."""
        from hoppercas.methods.fast import FastSizing

        settings = self.fast_shooting
        if settings.steps not in self._fast:
            self._fast[settings.steps] = FastSizing(self.characteristics, settings)
        fast = self._fast[settings.steps]
        outcome = fast.solve(parameter_vector(material, hopper), _fast_guess(initial_guess))
        if not outcome.success:
            return None, outcome.reason
        return _fast_attempt(outcome, fast, self._name, material, hopper, t0), None

    def _from_solution(self, sol: FieldSolution, name, material, hopper, orders, elapsed):
        diag = {"solve_time_s": elapsed, "field_solution": sol, "nlp": sol.diagnostics}
        if not sol.success:
            status = sol.status if sol.status in (2, 3) else 1
            return _failed("nlp", self.characteristics, material, hopper, status, sol.message, diag)
        free = dict(zip(orders, sol.diagnostics["free"][name]))
        result = _assemble("nlp", self.characteristics, material, hopper, sol.states, stage(name), sol.theta,
                           free, diag, margins=sol.diagnostics.get("margins", {}).get(name))
        if "refined" in sol.diagnostics and result.success:
            to = sol.diagnostics["refined"]["to"]
            result = _replace_message(result, 0, f"{result.message}; solved on the refined grid ({to.integrator}, "
                                                 f"N = {to.N}) because the first one failed the re-check")
        if "fallback" in sol.diagnostics and result.success:
            fb = sol.diagnostics["fallback"]["to"]
            result = _replace_message(result, 0, f"{result.message}; solved with the fallback transcription "
                                                 f"({fb.integrator}, N = {fb.N}) because the default failed the "
                                                 f"re-check")
        return result


def _fast_attempt(outcome, fast, name, material, hopper, t0):
    """The SizingResult of an accepted :class:`~hoppercas.methods.fast.FastOutcome`."""
    fast_diag = {"outcome": outcome, "unknowns": outcome.unknowns, "unknown_names": outcome.unknown_names,
                 "steps": outcome.steps, "error_estimate_W_over_R": outcome.estimates,
                 "curve_error_estimate": outcome.estimates, "relative_estimate": outcome.relative_estimates,
                 "residual": outcome.residual, "compiled": fast.compiled, "homotopy": outcome.homotopy,
                 "regrades": outcome.regrades, "iterations": outcome.iterations}
    fields = FieldSolution(method="fast-shooting", status=0, message="converged", material=material, hopper=hopper,
                           stages=outcome.stage_names, theta=outcome.theta, states=outcome.nodes, rates=outcome.rates,
                           state_names=outcome.state_names, bc_residuals={"all": outcome.boundary_residuals},
                           diagnostics={"free": {name: outcome.r_star}, **fast_diag})
    diag = {"solve_time_s": time.perf_counter() - t0, "field_solution": fields, "fast_shooting": fast_diag}
    r_star, r_wall = outcome.r_star, outcome.r_wall
    return SizingResult(method="fast-shooting", characteristics=outcome.kind, status=0, message=outcome.reason,
                        material=material, hopper=hopper, r_star_order0=float(r_star[0]),
                        r_star_order1=float(r_star[1]), r_wall_order0=float(r_wall[0]),
                        r_wall_order1=float(r_wall[1]), curves=outcome.curves(), diagnostics=diag)


def _replace_message(result, status, message):
    return replace(result, status=status, message=message)


def _fast_guess(initial_guess):
    """Newton's start for the fast path from a neighbouring SizingResult (either path), or None."""
    if initial_guess is None or initial_guess.r_star_order1 is None:
        return None
    fast = initial_guess.diagnostics.get("fast_shooting")
    if fast is not None:
        return fast.get("outcome", fast["unknowns"])
    fields = initial_guess.diagnostics.get("field_solution")
    names = ("sigma0", "w", "z")
    if fields is None or not all(fields.has(n) for n in names):
        return None
    sigma0, w, z = fields.states[[fields.state_names.index(n) for n in names], 0]
    if not sigma0 > 0:
        return None
    return np.array([math.log(sigma0), w, z, math.log(initial_guess.r_star_order0),
                     math.log(initial_guess.r_star_order1)])


# ---------------------------------------------------------------------------
# The shooting reference
# ---------------------------------------------------------------------------

def _size_shooting(material, hopper, kind, rtol=None):
    from hoppercas.methods import shooting

    rtol = shooting.DEFAULT_RTOL if rtol is None else rtol
    t0 = time.perf_counter()
    stress = shooting.solve_shooting(material, hopper, "order1", rtol=rtol)
    diag = {"field_solution": stress}
    if not stress.success:
        diag["solve_time_s"] = time.perf_counter() - t0
        return _failed("shooting", kind, material, hopper, stress.status, stress.message, diag)
    undefined = _velocity_characteristics_undefined(kind, stress)
    if undefined:
        diag["solve_time_s"] = time.perf_counter() - t0
        return _failed("shooting", kind, material, hopper, 3, undefined, diag)
    p = parameter_vector(material, hopper)
    ln_top = math.log(hopper.a / math.sin(hopper.theta_w_rad))
    # Order 0: Newton on r*0 with the order-0 fields integrated alongside.
    name0 = sizing_stage_name(kind, 0, monolithic=False)
    guess0 = [ln_top, ln_top - 1.0, math.exp(ln_top - 1.0)]
    try:
        states0, free0, it0, fail0 = shooting.newton_stage(name0, stress.states[:2, 0], p, rtol, guess=guess0)
    except shooting.IntegrationFailure as exc:
        states0, free0, fail0 = None, None, (3, f"order-0 characteristics: {exc}")
    if states0 is None or fail0 is not None:
        diag["solve_time_s"] = time.perf_counter() - t0
        return _failed("shooting", kind, material, hopper, 3 if states0 is None else fail0[0],
                       fail0[1] if fail0 else "order-0 characteristics failed", diag)
    theta = np.linspace(-hopper.theta_w_rad, hopper.theta_w_rad, states0.shape[1])
    # Order 1: both orders in one Newton (order-0 values as the start).
    name1 = sizing_stage_name(kind, 1, monolithic=False)
    ln_star0 = math.log(free0[0])
    guess1 = [ln_top, ln_star0, ln_top, ln_star0, free0[0], free0[0]]
    try:
        states1, free1, it1, fail1 = shooting.newton_stage(name1, stress.states[:4, 0], p, rtol, guess=guess1)
    except shooting.IntegrationFailure as exc:
        states1, free1, fail1 = None, None, (3, f"the initial-value problem failed: {exc}")
    diag["solve_time_s"] = time.perf_counter() - t0
    if states1 is not None and fail1 is None:
        st = stage(name1)
        return _assemble("shooting", kind, material, hopper, states1, st, theta,
                         {0: free1[0], 1: free1[1]}, diag)
    # The corrected problem failed: report order 0 and why order 1 is undefined.
    st0 = stage(name0)
    result = _assemble("shooting", kind, material, hopper, states0, st0, theta, {0: free0[0]}, diag,
                       failure=fail1)
    if result.r_star_order0 is not None:
        why = _explain_order1(stress, kind, result.r_star_order0) or fail1[1]
        result = _replace_message(result, 3, f"order 0 found; with correction: {why}")
    return result


def _velocity_characteristics_undefined(kind, stress: FieldSolution):
    """Message if velocity characteristics cannot exist (|ψ⁰| reaches 45°: (4.4) singular), else ''."""
    if kind != "velocity":
        return ""
    psi = stress.states[stress.state_names.index("psi0")]
    over = np.abs(psi) >= math.pi / 4
    if not np.any(over):
        return ""
    theta = np.degrees(stress.theta[over])
    return (f"velocity characteristics are undefined: |psi0| >= 45 deg for theta in [{theta.min():.4g}, "
            f"{theta.max():.4g}] deg (a stagnant zone, (3.21)); use stress characteristics")


def _explain_order1(stress, kind, r_star0):
    """Trace the order-1 curves (from the top, and upstream from r*0) to say where they break down."""
    from hoppercas.tasks.characteristics import trace_characteristic

    r_top = stress.hopper.a / math.sin(stress.hopper.theta_w_rad)
    for family, r0 in (("downstream", r_top), ("upstream", r_star0)):
        curve = trace_characteristic(stress, r0, family, 1, kind)
        if not curve.success:
            return curve.message
    return None


# ---------------------------------------------------------------------------
# One public function
# ---------------------------------------------------------------------------

_SOLVERS: dict = {}


def size_insert(material: Material, hopper: Hopper, *, characteristics: str = "stress", method: str = "nlp",
                transcription: MultipleShooting | None = None, check: bool = False) -> SizingResult:
    """Size the insert by the characteristics criterion, with and without the first-order correction.

    Parameters
    ----------
    material, hopper : Material, Hopper
    characteristics : {"stress", "velocity"}
        Johanson's criterion uses stress characteristics; velocity is the variant the
        paper reports as asking for much larger inserts.
    method : {"nlp", "shooting"}
    transcription : MultipleShooting, optional
        For ``method="nlp"`` (a cached :class:`SizingSolver` per setting).
    check : bool
        Raise :class:`SolverError` unless both orders were found.

    Returns
    -------
    SizingResult
    """
    if not isinstance(material, Material):
        raise ValueError(f"material must be a hoppercas.Material, got {type(material).__name__}")
    if not isinstance(hopper, Hopper):
        raise ValueError(f"hopper must be a hoppercas.Hopper, got {type(hopper).__name__}")
    if characteristics not in equations.CHARACTERISTIC_KINDS:
        raise ValueError(f"characteristics must be one of {equations.CHARACTERISTIC_KINDS}, got {characteristics!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method == "shooting":
        result = _size_shooting(material, hopper, characteristics)
        if check and not result.success:
            raise SolverError(f"sizing ({characteristics}, shooting): {result.message}", result)
        return result
    return sizing_solver(characteristics, transcription).solve(material, hopper, check=check)


def sizing_solver(characteristics: str = "stress", transcription: MultipleShooting | None = None) -> SizingSolver:
    """The process-wide cached :class:`SizingSolver` for these settings (built on first use)."""
    key = (characteristics, transcription)
    if key not in _SOLVERS:
        _SOLVERS[key] = SizingSolver(characteristics, transcription)
    return _SOLVERS[key]
