"""Insert sizing by Johanson's criterion: r*, R, W and W/R at order 0 and with the first-order correction.

Geometry (docs/notation.md): the insert's top is at r_top = a / sin θW on the insert wall θ1;
the downstream characteristic from the top meets the hopper wall at r_w; r* is the
distance along θ1 of the insert's bottom edge for which the upstream characteristic
from (r*, θ1) meets the hopper wall at the same r_w.  Then R = a − r* sin θW,
W = 2 r* sin θW and W/R = 2 r* sin θW / (a − r* sin θW) (:mod:`hoppercas.model.geometry`).  A
:class:`SizingResult` holds its orders as a sequence, ``result.orders[k]`` (:class:`OrderSizing`).

The methods (one rung each of the fallback ladder, :mod:`hoppercas.ladder`):

* ``"fast"`` — block-by-block shooting on fixed RK4 steps, compiled (:mod:`hoppercas.methods.fast`):
  accepted only where its Richardson error estimates are within the relative tolerance;
* ``"nlp"`` — one multiple-shooting NLP (IPOPT) whose unknowns are the order-0 and order-1 stress
  states and ln r of both characteristics of both orders on the grid, and the free scalars r*₀,
  r*₁; constraints: continuity, the stress BCs, ``r_down(θ1) = r_top``, ``r_up(θ1) = r*``,
  ``r_down(θ2) = r_up(θ2)``;
* ``"shooting"`` — the reference: shooting stresses, then Newton on r* with CVODES.

Every answer's curves are re-checked for admissibility; where the first-order curves leave
their admissible range, the order-0 answer is still given and the status is ``BREAKDOWN``.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import replace

import numpy as np

from hoppercas.errors import SolverError
from hoppercas.ladder import EXPANSION_LADDERS, LADDER_BUDGET, Ladder, StepOutcome, ladder_for
from hoppercas.methods import deadline, shooting
from hoppercas.methods.fast import AS_STATUS, ORDERS as FAST_ORDERS, FastSizing, FixedStepShooting
from hoppercas.methods.integrate import IntegrationFailure
from hoppercas.methods.ipopt import FieldSolver, IpoptNLP, near_singular_wall
from hoppercas.model import equations, geometry
from hoppercas.model.geometry import insert_geometry
from hoppercas.model.parameters import Hopper, Material, parameter_vector, require_problem
from hoppercas.model.stages import initial_guess, sizing_stage_name, stage
from hoppercas.results import FieldSolution, OrderSizing
from hoppercas.status import Status
from hoppercas.model.expansion import MAX_ORDER
from hoppercas.tasks.characteristics import (ADMISSIBLE_MARGIN, describe_breakdown, trace_characteristic,
                                             velocity_characteristics_undefined)
from hoppercas.tasks.expansion import ExpansionSizing, judge_series, size_by_order
from hoppercas.tasks.sizing_result import SIZE_KEYS, FastWarmStart, SizingResult
from hoppercas.model.equations import THETA_W

__all__ = ["SIZE_KEYS", "SizingResult", "OrderSizing", "SizingSolver", "size_insert", "prebuild", "insert_geometry",
           "FastWarmStart"]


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
        s = geometry.s_of_theta(np.asarray(theta), p[THETA_W])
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


def _assemble(method, kind, material, hopper, states, st, theta, free_by_order, fields, failure=None,
              diagnostics=None):
    """SizingResult from dense states of a sizing stage (either method).

    ``failure``: (status, why) of the order-1 problem when only order 0 was solved.
    """
    p = parameter_vector(material, hopper)
    orders = sorted(free_by_order)
    curves, bad = _check_curves(states, st, theta, p, kind, orders)
    values = {}
    for order in (0, 1):
        ok = order in free_by_order and bad.get(order) is None
        values[f"r_star_order{order}"] = float(free_by_order[order]) if ok else None
        values[f"r_wall_order{order}"] = float(curves[(order, "downstream")][1][-1]) if ok else None
    if values["r_star_order0"] is None:
        status, message = (Status.BREAKDOWN, bad[0]) if bad.get(0) else (failure or (Status.NOT_CONVERGED,
                                                                                    "order 0 not solved"))
    elif values["r_star_order1"] is None:
        if bad.get(1):
            status, message = Status.BREAKDOWN, f"order 0 found; with correction: {bad[1]}"
        else:
            status, message = failure or (Status.NOT_CONVERGED, "order 1 not solved")
            message = f"order 0 found; with correction: {message}"
    else:
        status, message = Status.OK, "converged; curves admissible"
    return SizingResult(method=method, characteristics=kind, status=status, message=message, material=material,
                        hopper=hopper, curves=curves, fields=fields, diagnostics=diagnostics or {}, **values)


def _failed(method, kind, material, hopper, status, message, fields=None, last_iterate=None):
    return SizingResult(method=method, characteristics=kind, status=status, message=message, material=material,
                        hopper=hopper, fields=fields, last_iterate=last_iterate)


# ---------------------------------------------------------------------------
# The fast rung
# ---------------------------------------------------------------------------

class _FastRung:
    """The fast path for one characteristics kind (:class:`~hoppercas.methods.fast.FastSizing`), one per
    settings, built on first use: one compiled call with refinement and homotopy inside."""

    def __init__(self, kind):
        self.kind = kind
        self.name = sizing_stage_name(kind, 1, monolithic=False)
        self._solvers = {}
        self.build_time_s = 0.0  # spent loading compiled functions, excluded from solve times

    @property
    def compiled(self) -> bool:
        return any(fast.compiled for fast in self._solvers.values())

    def _built(self, options, order):
        key = (options, order)
        if key not in self._solvers:
            t0 = time.perf_counter()
            with deadline.building():
                fast = FastSizing(self.kind, options, order=order)
                # One warm-up call, counted as building: the first call of a freshly loaded library pays
                # its page faults and allocations, many times a later call's time (docs/performance.md).
                fast.solve(parameter_vector(Material(40.0, mu=0.2), Hopper(30.0)))
            self._solvers[key] = fast
            self.build_time_s += time.perf_counter() - t0
        return self._solvers[key]

    @staticmethod
    def _expansion(out, kind, material, hopper):
        """Orders 0 … K of an outcome of order K >= 2 as an ExpansionSizing, or None where orders 0 and 1
        are not answered.  Orders 0 and 1 are the order-1 fast path's, exactly; an order the fast path
        does not answer is None, with its reason, and the first such order's status is the status
        (:func:`size_insert` then asks the reference, except under ``fast-only``)."""
        if not out.success:
            return None
        K = out.order
        statuses = [AS_STATUS[part.status] for part in out.higher]
        failed = [part for part, status in zip(out.higher, statuses) if status is not Status.OK]

        def defined(values):
            return tuple(None if not math.isfinite(x) else float(x) for x in values.tolist())

        r_star, r_wall, W_over_R = defined(out.r_star), defined(out.r_wall), defined(out.W_over_R)
        error, ratios, verdict = judge_series(W_over_R, K)
        reasons = (None, None) + tuple(None if part.success else part.reason for part in out.higher)
        # W/R as the compiled path computed it; R and W from r* (the geometry)
        orders = tuple(OrderSizing.of(k, r_star[k], r_wall[k], hopper, status, reasons[k], W_over_R=W_over_R[k])
                       for k, status in enumerate((Status.OK, Status.OK, *statuses)))
        return ExpansionSizing(method="fast", characteristics=kind, order=K,
                               status=AS_STATUS[failed[0].status] if failed else Status.OK,
                               message=failed[0].reason if failed else out.higher[-1].reason,
                               material=material, hopper=hopper, orders=orders,
                               stress_term_ratio_by_order=(None,) * (K + 1),
                               expansion_error_W_over_R=error, correction_ratios=ratios, verdict=verdict,
                               diagnostics={"relative_estimates": tuple(out.relative_estimates.tolist()),
                                            "status_by_order": tuple(int(AS_STATUS[s]) for s in out.status_by_order)})

    def solve(self, options: FixedStepShooting, material, hopper, guess, order: int = 1):
        """Orders 0 and 1 as a SizingResult; with ``order`` K >= 2 one call of the order-K fast path, whose
        orders 0 … K are the result's ``expansion``."""
        fast = self._built(options, order)
        out = fast.solve(parameter_vector(material, hopper), _fast_guess(guess))
        status = AS_STATUS[out.status]
        if status is not Status.OK:
            return _failed("fast", self.kind, material, hopper, status, out.reason)
        fields = FieldSolution(method="fast", status=Status.OK, message="converged", material=material,
                               hopper=hopper, stages=out.stage_names, theta=out.theta, states=out.nodes,
                               rates=out.rates, state_names=out.state_names,
                               bc_residuals={"all": out.boundary_residuals}, free={self.name: out.r_star[:2]})
        diag = {"steps": out.steps, "relative_estimates": out.relative_estimates[:2], "homotopy": out.homotopy,
                "regrades": out.regrades, "iterations": out.iterations, "compiled": fast.compiled}
        return SizingResult(method="fast", characteristics=self.kind, status=Status.OK, message=out.reason,
                            material=material, hopper=hopper, r_star_order0=float(out.r_star[0]),
                            r_star_order1=float(out.r_star[1]), r_wall_order0=float(out.r_wall[0]),
                            r_wall_order1=float(out.r_wall[1]), curves=out.curves(), fields=fields,
                            warm_start=FastWarmStart(out), diagnostics=diag,
                            expansion=self._expansion(out, self.kind, material, hopper) if order >= 2 else None)


def _fast_guess(guess):
    """The fast path's start from a neighbouring SizingResult (any method): its outcome, its unknowns, or None."""
    if not isinstance(guess, SizingResult) or guess.r_star_order1 is None or guess.r_star_order0 is None:
        return None
    if guess.warm_start is not None:
        return guess.warm_start.outcome
    fields = guess.fields
    names = ("sigma0", "w", "z")
    if fields is None or not all(fields.has(n) for n in names):
        return None
    sigma0, w, z = fields.states[[fields.state_names.index(n) for n in names], 0]
    if not sigma0 > 0:
        return None
    return np.array([math.log(sigma0), w, z, math.log(guess.r_star_order0), math.log(guess.r_star_order1)])


# ---------------------------------------------------------------------------
# The NLP rung
# ---------------------------------------------------------------------------

class _NlpRung:
    """The sizing NLP (r* free) for one kind; one FieldSolver per IpoptNLP option set, built on first use."""

    def __init__(self, kind):
        self.kind = kind
        self._solvers = {}
        self.build_time_s = 0.0

    def _solver(self, task, options):
        key = (task, options)
        if key not in self._solvers:
            t0 = time.perf_counter()
            self._solvers[key] = FieldSolver(task, options)
            self.build_time_s += time.perf_counter() - t0
        return self._solvers[key]

    def step(self, step, options: IpoptNLP, material, hopper, guess, so_far):
        """One step of the NLP rung (:data:`hoppercas.ladder.SIZING_NLP_STEPS`, run by the ladder in that
        order): a result, a :class:`~hoppercas.ladder.StepOutcome`, or None where the step does not apply
        to what the rung reached so far (``so_far``)."""
        fields_guess = guess.fields if isinstance(guess, SizingResult) else guess
        if isinstance(guess, SizingResult) and guess.last_iterate is not None:
            fields_guess = guess.last_iterate
        start = _fields_or_none(fields_guess)
        if step.name == "monolithic":
            name = sizing_stage_name(self.kind, 1, monolithic=True)
            # Near a singular wall (Φ → δ) the one NLP of all eight states does not converge on RK4 steps
            # (it spends its whole iteration limit at δ = 40°, Φ = 39.99°) and the staged chain answers or hands on a
            # better iterate: it goes first, chosen from the design (docs/nlp.md, "Near Φ = δ").  A partial
            # start (the stresses a failed staged chain reached) seeds the staged chain too.
            if (so_far is not None or near_singular_wall(material)
                    or not (start is None or all(start.has(n) for n in stage(name).states))):
                return None
            checked = self._velocity_check(options, material, hopper, fields_guess)
            if checked is not None:
                return checked
            sol = self._solver(name, options).solve(material, hopper, initial_guess=start)
            return self._from_solution(sol, name, material, hopper, (0, 1))
        if step.name == "staged":
            # The one NLP failed (or was passed over): the staged chain (the stresses first, then the
            # curves through them) is better conditioned where the fields are steep at a wall (Φ → δ).
            if so_far is None:
                checked = self._velocity_check(options, material, hopper, fields_guess)
                if checked is not None:
                    return checked
            staged = sizing_stage_name(self.kind, 1, monolithic=False)
            sol = self._solver(staged, options).solve(material, hopper, initial_guess=start)
            result = self._from_solution(sol, staged, material, hopper, (0, 1))
            if result.r_star_order0 is not None or result.status is Status.BREAKDOWN:
                return result
            # the rung goes on from whichever iterate came closer (the smaller constraint violation);
            # where not even the chain's first stage, the order-0 stress, was solved, the order-0 sizing,
            # which contains that stress, is not tried (it would fail too, at the same cost)
            closer = so_far if so_far is not None and _violation(so_far.last_iterate) < _violation(
                result.last_iterate) else result
            return StepOutcome(result, closer, last=not sol.stages)
        if step.name in ("order0", "order0-staged"):
            # The corrected problem failed as a whole: the order-0 problem alone (the one NLP, then, where
            # that fails, the staged chain), so that the order-0 size is given and the next rung decides
            # about order 1.
            if so_far is None or so_far.r_star_order0 is not None:
                return None
            name0 = sizing_stage_name(self.kind, 0, monolithic=step.name == "order0")
            sol0 = self._solver(name0, options).solve(material, hopper, initial_guess=start)
            order0 = self._from_solution(sol0, name0, material, hopper, (0,), failure=(so_far.status, so_far.message))
            if order0.r_star_order0 is not None:
                return StepOutcome(order0, replace(order0, last_iterate=so_far.last_iterate))
            # (no order-0 size: the rung ends with the corrected problem's failure; the staged order-0
            # chain only where the one order-0 NLP did not converge)
            return StepOutcome(order0, so_far, last=sol0.success or step.name == "order0-staged")
        if step.name == "seeded":
            if so_far is None or so_far.r_star_order0 is None:
                return None
            # Do the corrected curves break down?  Traced through this method's own stress fields, as the
            # reference traces through its own.
            stress = self._solver("order1", options).solve(material, hopper, initial_guess=start)
            if not stress.success:
                return StepOutcome(_failed("nlp", self.kind, material, hopper, stress.status,
                                           f"the stress fields for order 1: {stress.message}"), so_far, last=True)
            why = _explain(stress, self.kind, 1, so_far.r_star_order0)
            if why:
                return replace(so_far, status=Status.BREAKDOWN, message=f"order 0 found; with correction: {why}")
            # The corrected curves do not break down: solve order 1 again from order 0 (its curves and r*
            # as the order-1 ones, as the reference's Newton starts).  From the stage's own guess (r* =
            # r_top / e) IPOPT can settle on a spurious discrete solution whose upstream curve crosses a
            # turning point between RK4 steps (edge_d49.58…: r*₁ 0.47 against 0.043).
            sol0 = so_far.fields
            name0 = next(n for n in (sizing_stage_name(self.kind, 0, monolithic=True),
                                     sizing_stage_name(self.kind, 0, monolithic=False)) if n in sol0.free)
            seeded = self._seeded_order1(options, material, hopper, sol0, name0, stress)
            if seeded is None:
                return None
            if seeded.status is Status.OK:
                return seeded
            # the next rung starts from this iterate (on the right branch)
            return StepOutcome(seeded, replace(so_far, last_iterate=seeded.last_iterate)
                               if seeded.last_iterate is not None else so_far)
        raise ValueError(f"unknown step of the sizing NLP rung: {step.name!r}")

    def _velocity_check(self, options, material, hopper, fields_guess):
        """For velocity characteristics, (4.4) needs |ψ⁰| < 45° everywhere: a cheap stress solve says so
        before the big NLP (a result that ends the rung), else None.  It starts from the guess's stresses
        where there are any: a continuation's steps must reach this solve too."""
        if self.kind != "velocity":
            return None
        stress = self._solver("order1", options).solve(material, hopper, initial_guess=_stress_start(fields_guess))
        if not stress.success:
            return StepOutcome(_failed("nlp", self.kind, material, hopper, stress.status, stress.message), last=True)
        undefined = velocity_characteristics_undefined(stress)
        if undefined:
            return _failed("nlp", self.kind, material, hopper, Status.VELOCITY_SINGULAR, undefined, stress)
        return None

    def _seeded_order1(self, options, material, hopper, sol0, name0, stress):
        """The corrected sizing (one NLP) started from the order-0 sizing ``sol0`` and the stresses
        ``stress``: order-1 curves and r*₁ as the order-0 ones.  None where they lack a state."""
        name = sizing_stage_name(self.kind, 1, monolithic=True)
        names = stage(name).states
        degrees = np.degrees(sol0.theta)
        rows = []
        for n in names:
            source = n[:-1] + "0" if n.startswith("ln_r_") and n.endswith("1") else n
            if sol0.has(source):
                rows.append(sol0.state(degrees, (source,))[0])
            elif stress.has(source):
                rows.append(stress.state(degrees, (source,))[0])
            else:
                return None
        r_star0 = float(sol0.free[name0][0])
        seed = FieldSolution(method="nlp", status=Status.OK, message="seeded from order 0", material=material,
                             hopper=hopper, stages=("seed",), theta=sol0.theta, states=np.vstack(rows),
                             rates=np.zeros((len(rows), sol0.theta.size)), state_names=names,
                             free={name: np.array([r_star0, r_star0])})
        sol = self._solver(name, options).solve(material, hopper, initial_guess=seed)
        return self._from_solution(sol, name, material, hopper, (0, 1))

    def _from_solution(self, sol: FieldSolution, name, material, hopper, orders, failure=None):
        if not sol.success:
            return _failed("nlp", self.kind, material, hopper, sol.status, sol.message, last_iterate=sol.last_iterate)
        free = dict(zip(orders, sol.free[name]))
        result = _assemble("nlp", self.kind, material, hopper, sol.states, stage(name), sol.theta, free, sol,
                           failure=failure, diagnostics={"iterations": sol.diagnostics.get("iterations")})
        return result


def _violation(iterate):
    """Largest constraint violation of a failed NLP's last iterate (inf if there is none)."""
    return iterate.diagnostics.get("max_violation", math.inf) if iterate is not None else math.inf


def _stress_start(guess):
    """A FieldSolution with the order-0 and order-1 stresses (a start for the stress solve), else None."""
    fields = _fields_or_none(guess)
    if fields is None or not fields.stages or not all(fields.has(n) for n in ("sigma0", "psi0", "w", "z")):
        return None
    return fields


def _fields_or_none(guess):
    return guess if isinstance(guess, FieldSolution) else None


# ---------------------------------------------------------------------------
# The shooting rung (the reference)
# ---------------------------------------------------------------------------

def _size_shooting(material, hopper, kind, options: shooting.Shooting):
    """One step of the reference (:func:`hoppercas.ladder.shooting_steps`, which the ladder tries after a
    step only where that one met CVODES' noise floor), at the step's tolerance."""
    try:
        return _size_shooting_at(material, hopper, kind, options.rtol)
    except shooting.OutOfTime as exc:
        return _failed("shooting", kind, material, hopper, Status.NOT_CONVERGED, f"out of time: {exc}")


def _size_shooting_at(material, hopper, kind, rtol):
    stress = shooting.solve_shooting(material, hopper, "order1", rtol=rtol)
    if not stress.success:
        return _failed("shooting", kind, material, hopper, stress.status, stress.message, stress)
    undefined = velocity_characteristics_undefined(stress) if kind == "velocity" else ""
    if undefined:
        return _failed("shooting", kind, material, hopper, Status.VELOCITY_SINGULAR, undefined, stress)
    p = parameter_vector(material, hopper)
    ln_top = math.log(hopper.r_top)
    # Order 0: Newton on r*0 with the order-0 fields integrated alongside.
    name0 = sizing_stage_name(kind, 0, monolithic=False)
    values, free = initial_guess(stage(name0), [0.0], p)  # the stage's own start, at θ1
    guess0 = np.concatenate([values[:, 0], free])
    try:
        states0, free0, _, fail0 = shooting.newton_stage(name0, stress.states[:2, 0], p, rtol, guess=guess0)
    except IntegrationFailure as exc:
        states0, free0, fail0 = None, None, (Status.NOT_CONVERGED, f"order-0 characteristics: {exc}")
    if states0 is None or fail0 is not None:
        why = _explain(stress, kind, 0, hopper.r_top) if states0 is None or fail0 is not None else None
        if why:
            return _failed("shooting", kind, material, hopper, Status.BREAKDOWN, why, stress)
        return _failed("shooting", kind, material, hopper, Status.NOT_CONVERGED,
                       fail0[1] if fail0 else "order-0 characteristics failed", stress)
    theta = np.linspace(-hopper.theta_w_rad, hopper.theta_w_rad, states0.shape[1])
    # Order 1: both orders in one Newton (order-0 values as the start).
    name1 = sizing_stage_name(kind, 1, monolithic=False)
    ln_star0 = math.log(free0[0])
    guess1 = [ln_top, ln_star0, ln_top, ln_star0, free0[0], free0[0]]
    try:
        states1, free1, _, fail1 = shooting.newton_stage(name1, stress.states[:4, 0], p, rtol, guess=guess1)
    except IntegrationFailure as exc:
        states1, free1, fail1 = None, None, (Status.NOT_CONVERGED, f"the initial-value problem failed: {exc}")
    if states1 is not None and fail1 is None:
        return _assemble("shooting", kind, material, hopper, states1, stage(name1), theta,
                         {0: free1[0], 1: free1[1]}, stress)
    # The corrected problem failed: report order 0, and whether the order-1 curves break down.
    r_star0 = float(free0[0])
    why = _explain(stress, kind, 1, r_star0)
    failure = (Status.BREAKDOWN, why) if why else fail1
    return _assemble("shooting", kind, material, hopper, states0, stage(name0), theta, {0: free0[0]}, stress,
                     failure=failure)


def _explain(stress, kind, order, r_up):
    """Trace the curves of ``order`` (from the top, and upstream from ``r_up``): where they break down, or None."""
    for family, r0 in (("downstream", stress.hopper.r_top), ("upstream", r_up)):
        curve = trace_characteristic(stress, r0, family, order, kind)
        if not curve.success:
            return curve.message
    return None


# ---------------------------------------------------------------------------
# The task: one solver object, one public function
# ---------------------------------------------------------------------------

class SizingSolver:
    """Insert sizing by a ladder of methods, built lazily (each rung's solver on first use) and reused.

    Parameters
    ----------
    characteristics : {"stress", "velocity"}
    method : {"auto", "fast", "nlp", "shooting", "fast-only"} or Ladder
        ``"auto"`` (default): the fast path, then IPOPT on RK4 multiple shooting, then IPOPT on
        CVODES intervals, then the shooting reference (:mod:`hoppercas.ladder`).

    Examples
    --------
    >>> solver = SizingSolver("stress")                       # doctest: +SKIP
    >>> res = solver.solve(Material(40, mu=0.2), Hopper(30))
    >>> solver.solve(Material(40, mu=0.21), Hopper(30), initial_guess=res).W_over_R_order1
    """

    def __init__(self, characteristics: str = "stress", method="auto"):
        sizing_stage_name(characteristics)  # validates the kind
        self.characteristics = characteristics
        self.ladder: Ladder = ladder_for(method)
        self._fast = _FastRung(characteristics)
        self._nlp = _NlpRung(characteristics)
        self._lock = threading.Lock()

    @property
    def fast_compiled(self) -> bool:
        """True if this solver's fast path has been built and runs compiled C (False: not built, or CasADi's VM)."""
        return self._fast.compiled

    @property
    def build_time_s(self) -> float:
        """Seconds spent so far building the rungs' solvers (not counted in ``solve_time_s``)."""
        return self._fast.build_time_s + self._nlp.build_time_s

    def _solve_rung(self, rung, material, hopper, guess, order=1, step=None, so_far=None):
        """One rung, or one step of it (the ladder runs the steps, :data:`hoppercas.ladder.TASK_STEPS`)."""
        options = rung.options if step is None else step.options_of(rung)
        try:
            if rung.method == "fast":
                return self._fast.solve(options, material, hopper, guess, order)
            if rung.method == "nlp":
                if step is None:
                    raise ValueError("the sizing NLP rung runs by its steps (hoppercas.ladder.SIZING_NLP_STEPS)")
                return self._nlp.step(step, options, material, hopper, guess, so_far)
            if step is not None and step.name == "singular-wall":
                return (_size_shooting(material, hopper, self.characteristics, options)
                        if near_singular_wall(material) else None)
            return _size_shooting(material, hopper, self.characteristics, options)
        except deadline.OutOfTime as exc:  # any CVODES call of a rung (its curves' tracing included)
            return _failed(rung.method, self.characteristics, material, hopper, Status.NOT_CONVERGED,
                           f"out of time: {exc}")

    def solve(self, material: Material, hopper: Hopper, *, initial_guess: SizingResult | None = None,
              check: bool = False, order: int = 1, budget=LADDER_BUDGET, past_budget: bool | None = None
              ) -> SizingResult:
        """Size the insert for ``material`` and ``hopper``.

        Parameters
        ----------
        initial_guess : SizingResult, optional
            A neighbouring answer (any method): warm-starts the first rung.
        budget, past_budget : optional
            The time budget and whether the reference may finish past it, instead of the ladder's
            (:func:`size_insert`).
        check : bool
            Raise :class:`SolverError` (carrying the result) unless both orders were found.
        order : {1, 2}
            2: the fast rung sizes order 2 in the same compiled call (``expansion`` of the result where
            it answers order 2; None otherwise, and from the other rungs).
        """
        require_problem(material, hopper)
        if initial_guess is not None and not isinstance(initial_guess, SizingResult):
            raise ValueError(f"initial_guess must be a SizingResult or None, got {type(initial_guess).__name__}")
        if isinstance(order, bool) or order not in FAST_ORDERS:
            raise ValueError(f"order must be one of {FAST_ORDERS}, got {order!r}")

        def solve_rung(rung, material, hopper, guess, step=None, so_far=None):
            return self._solve_rung(rung, material, hopper, guess, order, step, so_far)

        def timings(result):
            building = deadline.built_s() - built
            return {"solve_time_s": time.perf_counter() - t0 - building, "build_time_s": building}

        with self._lock:
            built = deadline.built_s()
            t0 = time.perf_counter()
            result = self.ladder.climb(solve_rung, material, hopper, initial_guess, finish=timings, budget_s=budget,
                                       past_budget=past_budget, task="size")
        if check and not result.success:
            raise SolverError(f"sizing ({self.characteristics}): {result.message}", result)
        return result


_SOLVERS: dict = {}


def prebuild(kinds=("stress", "velocity"), orders=(1, 2), settings: FixedStepShooting | None = None) -> list:
    """Compile (or load) the fast path of every kind and order up front (``hoppercas build``).

    Returns ``[(kind, order, compiled, seconds)]``.
    """
    settings = FixedStepShooting() if settings is None else settings
    done = []
    for kind in kinds:
        for order in orders:
            t0 = time.perf_counter()
            fast = FastSizing(kind, settings, order=order)
            done.append((kind, order, fast.compiled, time.perf_counter() - t0))
    return done


def sizing_solver(characteristics: str = "stress", method="auto") -> SizingSolver:
    """The process-wide cached :class:`SizingSolver` for these settings (built on first use)."""
    # A method name is its own key (hashing a Ladder, a tree of frozen dataclasses, costs more than a
    # fast-path call's Python part); a Ladder object, validated, is the key otherwise.
    key = (characteristics, method if isinstance(method, str) else ladder_for(method))
    solver = _SOLVERS.get(key)
    if solver is None:
        solver = _SOLVERS[key] = SizingSolver(characteristics, method)
    return solver


def size_insert(material: Material, hopper: Hopper, *, characteristics: str = "stress", method="auto",
                order: int = 1, initial_guess: SizingResult | None = None, check: bool = False,
                budget=LADDER_BUDGET, past_budget: bool | None = None) -> SizingResult:
    """Size the insert by the characteristics criterion, with and without the first-order correction.

    Parameters
    ----------
    material, hopper : Material, Hopper
    characteristics : {"stress", "velocity"}
        Johanson's criterion uses stress characteristics; velocity is the variant the
        paper reports as asking for much larger inserts.
    method : {"auto", "fast", "nlp", "shooting", "fast-only"} or Ladder
        See :class:`SizingSolver`; a cached solver per setting is reused.
    order : int
        1 (default): without and with the first-order correction.  K >= 2 adds the expansion to
        order K and with it the error bar of the corrected W/R: orders 2 … K by the fast path where
        the ladder has it and it answers every order, otherwise by
        :func:`hoppercas.tasks.expansion.size_by_order` through :data:`hoppercas.ladder.EXPANSION_LADDERS`
        (IPOPT for ``method="nlp"``, else shooting);
        under ``method="fast-only"`` by the fast path alone, an order it does not answer reported
        with its status and reason in ``result.expansion``.
    initial_guess : SizingResult, optional
    check : bool
        Raise :class:`SolverError` unless both orders were found.
    budget : float or None, optional
        Seconds (building excluded): a deadline for every rung of the ladder
        (:mod:`hoppercas.ladder`, rule 4); None: none, the methods' own iteration and step limits
        alone.  Default: the ladder's, ``auto`` :data:`~hoppercas.ladder.AUTO_BUDGET_S` (the
        reference finishing past it), the other methods none.
    past_budget : bool, optional
        Let the reference finish past ``budget`` (it alone proves NO_SOLUTION); default: the
        ladder's (``auto``: True) where ``budget`` is not given, else False, a budget that holds.

    Returns
    -------
    SizingResult
    """
    require_problem(material, hopper)
    if characteristics not in equations.CHARACTERISTIC_KINDS:
        raise ValueError(f"characteristics must be one of {equations.CHARACTERISTIC_KINDS}, got {characteristics!r}")
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= MAX_ORDER:
        raise ValueError(f"order must be an integer in [1, {MAX_ORDER}], got {order!r}")
    solver = sizing_solver(characteristics, method)
    # Orders 2 … K by the fast rung come with orders 0 and 1 from one compiled call (result.expansion).
    if past_budget is None and budget != LADDER_BUDGET:
        past_budget = False
    result = solver.solve(material, hopper, initial_guess=initial_guess, check=check,
                          order=order if order in FAST_ORDERS else 1, budget=budget, past_budget=past_budget)
    fast_only = all(rung.method == "fast" for rung in solver.ladder.rungs)
    if order >= 2 and not fast_only and (result.expansion is None or not result.expansion.success):
        # Orders >= 2 not answered by the fast path (or not by it alone): IPOPT or the reference.
        t0 = time.perf_counter()
        ladder = EXPANSION_LADDERS[method if isinstance(method, str) else "shooting"]

        def by_order(rung, material, hopper, guess, step=None, so_far=None):
            options = rung.options if step is None else step.options_of(rung)
            if rung.method == "nlp":
                return size_by_order(material, hopper, order, characteristics, method="nlp",
                                     transcription=options.transcription)
            return size_by_order(material, hopper, order, characteristics, method="shooting", rtol=options.rtol)

        expansion = ladder.climb(by_order, material, hopper, task="expansion")
        expansion = replace(expansion, diagnostics={**expansion.diagnostics, "solve_time_s": time.perf_counter() - t0})
        result = replace(result, expansion=expansion)
    return result

