"""The one fallback policy: which method answers, and what happens when it fails.

A :class:`Ladder` is an ordered tuple of :class:`Rung` (a method and its options).  Every task
(fields, sizing, stagnant zone, sweeps, atlases) climbs a ladder through :meth:`Ladder.climb`,
which applies the policy below and records every try as an :class:`~hoppercas.status.Attempt`:

1. A rung's answer (``Status.OK``, which each method grants only after its own independent
   re-check) ends the climb.
2. A rung that gave up (``NOT_CONVERGED``, ``RECHECK_FAILED``) hands on to the next rung, warm-started
   from what it reached.  A rung marked ``continuation`` that does not converge from the
   boundary-value guess is first continued in wall friction (:data:`FRICTION_SCHEDULE`, from
   frictionless walls, each step warm-started from the last; a failed step is halved).  A rung
   with ``half_angle_from`` is then continued in the hopper half-angle θW, from a hopper of that
   half-angle opened (or closed) to θW, on the same schedule (:func:`_continue`, one routine for both:
   a step rejected only by its re-check still seeds the next, a physical verdict on the way ends it).
   Inside a rung, its :class:`Step` s (the rung's own, else the task's, :data:`TASK_STEPS`: the insert
   sizing's IPOPT formulations, :data:`SIZING_NLP_STEPS`, the reference's tightened tolerances,
   :func:`shooting_steps`) run in their declared order, each one tried recorded as an attempt; a step
   that does not apply to what the rung reached is passed over; they end at an answer, a physical
   verdict, a step that says no later one applies (:class:`StepOutcome`), or the running deadline.
3. A physical verdict (no order-0 solution, breakdown of the corrected characteristics) is
   confirmed by the last rung, the reference, before it is reported: where methods disagree, the
   reference decides.  ``VELOCITY_SINGULAR`` is final at once: it is read off order-0 fields that
   passed their re-check.
4. A time budget (``budget_s``, None: none) is a deadline passed into each rung
   (:mod:`hoppercas.methods.deadline`): IPOPT stops at it, the reference starts no integration past
   it, a continuation no step.  The rungs before the reference end ``reserve_s`` before it (the time
   kept for the reference); no rung or step is started that would end past its deadline (a rung is
   expected to take as long as the longest try so far — a rung's try from the guess or a continuation,
   with all its steps — a continuation's step as long as the last).  A rung that runs
   out, or is not started, says so in its attempt.  The reference stops at the budget too, unless
   ``past_budget`` lets it finish (its attempt then says by how much it ran past).  Building solvers
   is never charged: it moves the deadline by as long, and attempts' times exclude it.

Before all of it: a design with a wall on the stress singularity (Φ = δ; ``Material.wall_on_stress_singularity``)
has no order-0 solution, a fact of the equations known before any solve; the climb starts at the
reference, which says so at once.

:data:`LADDERS` names the ladders of ``method="auto" | "fast" | "nlp" | "shooting" | "fast-only"``.
Each of the first four ends with the shooting reference, so that they return the same status for the
same design (an answer where one exists): ``fast`` and ``nlp`` answer by their own method where it
can, and the reference answers, or confirms the physical verdict, where it cannot.  ``fast-only``
is the fast path alone, for throughput (atlases, the bench): where it declines it says so
(``NOT_CONVERGED`` / ``RECHECK_FAILED``) and nothing else answers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from hoppercas.methods import deadline
from hoppercas.methods.fast import FixedStepShooting
from hoppercas.methods.ipopt import GRADED_CVODES_TRANSCRIPTION, GRADED_TRANSCRIPTION, IpoptNLP
from hoppercas.methods.shooting import RTOL_TIGHTEST, Shooting
from hoppercas.methods.transcription import MultipleShooting
from hoppercas.model.parameters import Hopper
from hoppercas.status import Attempt, Status

__all__ = ["Step", "StepOutcome", "Rung", "Ladder", "LADDERS", "TASK_STEPS", "SIZING_NLP_STEPS", "steps_of", "shooting_steps", "field_shooting_steps", "at_noise_floor", "MASSFLOW_LADDERS", "EXPANSION_LADDERS", "design_start_ladder", "METHODS", "ANSWER_METHODS", "FAST_METHODS", "AUTO_BUDGET_S",
           "AUTO_RESERVE_S", "LADDER_BUDGET",
           "FRICTION_SCHEDULE", "HALF_ANGLE_FROM", "ladder_for"]

#: The method names, with one meaning everywhere (README "Methods").
METHODS = ("auto", "fast", "nlp", "shooting", "fast-only")
#: The methods that end with the reference: one status per design (``fast-only`` may decline).
ANSWER_METHODS = ("auto", "fast", "nlp", "shooting")
#: The methods that exist for insert sizing only (they start with the fast path).
FAST_METHODS = ("fast", "fast-only")
_OPTIONS = {"fast": FixedStepShooting, "nlp": IpoptNLP, "shooting": Shooting}
#: Fractions of the wall friction of the friction continuation (then halved steps where one fails).
FRICTION_SCHEDULE = (0.0, 0.25, 0.5, 0.75, 1.0)
_MAX_HALVINGS = 4
#: The hopper half-angle (degrees) the nlp ladder's half-angle continuation starts from: where IPOPT
#: converges from the boundary-value guess on the designs of problems/ (docs/nlp.md, "Wide hoppers").
HALF_ANGLE_FROM = 30.0
#: ``auto``'s time budget, seconds (``size_insert(..., budget=...)``, ``--budget``): a deadline for every
#: rung, building excluded (room for IPOPT on CVODES intervals, the rung that answers the Φ → δ designs;
#: docs/performance.md).
AUTO_BUDGET_S = 3.0
#: The part of ``auto``'s budget kept for the reference (more than its proof of NO_SOLUTION takes warm).
AUTO_RESERVE_S = 0.5
#: ``Ladder.climb(..., budget_s=LADDER_BUDGET)``: the ladder's own budget.
LADDER_BUDGET = "ladder"


@dataclass(frozen=True)
class Step:
    """One try of a rung: a formulation of the task (``name``, which the task's solve interprets) and,
    optionally, options of its own (``options``: instead of the rung's, e.g. a tighter tolerance).

    ``what`` says in words what the step solves (its attempt's settings: the rung's options, then it).
    ``after``, if given, is a predicate on the rung's result so far: the step is tried only where it
    holds (the rung's first step tried always runs), else passed over, as a step that does not apply.
    """

    name: str
    what: str = ""
    options: object = None
    after: object = None

    def options_of(self, rung):
        """The options this step solves with: its own, else the rung's."""
        return rung.options if self.options is None else self.options

    def describe(self, rung) -> str:
        text = self.options_of(rung).describe()
        return f"{text}, {self.what}" if self.what else text


@dataclass(frozen=True)
class StepOutcome:
    """What a step returns where its own outcome and what the rung carries on differ.

    ``result``: what this step found (its status and message are its attempt's); ``carried``: the rung's
    result so far where it is not ``result`` (e.g. an earlier step's iterate that came closer);
    ``last``: no later step of the rung applies to it (the rung ends with the carried result).
    A task's step may also return a plain result (``StepOutcome(result)``), or None: the step does not
    apply to what the rung reached so far (not tried, not recorded).
    """

    result: object
    carried: object = None
    last: bool = False


@dataclass(frozen=True)
class Rung:
    """One method of a ladder.

    Parameters
    ----------
    method : {"fast", "nlp", "shooting"}
    options : FixedStepShooting, IpoptNLP or Shooting
        The method's options (its frozen, validated options class).
    continuation : bool
        Continue in wall friction when a cold start does not converge.
    half_angle_from : float, optional
        Where that fails too, continue in the hopper half-angle from this angle (degrees, in (0, 90)).
    steps : tuple of Step, optional
        The rung's tries in order (module docstring, rule 2); None: the task's declared steps
        (:data:`TASK_STEPS`, :func:`steps_of`), one try where the task declares none.
    """

    method: str
    options: object
    continuation: bool = False
    half_angle_from: float | None = None
    steps: tuple | None = None

    def __post_init__(self):
        if self.method not in _OPTIONS:
            raise ValueError(f"rung method must be one of {tuple(_OPTIONS)}, got {self.method!r}")
        if not isinstance(self.options, _OPTIONS[self.method]):
            raise ValueError(f"options of a {self.method!r} rung must be a {_OPTIONS[self.method].__name__}, "
                             f"got {type(self.options).__name__}")
        angle = self.half_angle_from
        if angle is not None and not (isinstance(angle, (int, float)) and not isinstance(angle, bool)
                                      and 0 < angle < 90):
            raise ValueError(f"half_angle_from must be None or an angle in (0, 90) degrees, got {angle!r}")
        if self.steps is not None and not (isinstance(self.steps, tuple) and self.steps
                                           and all(isinstance(step, Step) for step in self.steps)):
            raise ValueError(f"steps must be None or a non-empty tuple of Step, got {self.steps!r}")
        for step in self.steps or ():
            if step.options is not None and not isinstance(step.options, _OPTIONS[self.method]):
                raise ValueError(f"options of a step of a {self.method!r} rung must be a "
                                 f"{_OPTIONS[self.method].__name__}, got {type(step.options).__name__}")

    def describe(self) -> str:
        return self.options.describe()


@dataclass(frozen=True)
class Ladder:
    """An ordered fallback policy (module docstring).

    Parameters
    ----------
    rungs : tuple of Rung
        Tried in order; the last one is the reference that confirms physical verdicts.
    budget_s : float or None
        The time budget in seconds (building excluded), a deadline for every rung; None or
        ``math.inf``: none (each method's own iteration and step limits alone).
    reserve_s : float
        Of the budget, the seconds kept for the last rung, the reference (>= 0).
    past_budget : bool
        Let the reference finish past the budget (it alone proves NO_SOLUTION, and answers where the
        other rungs did not); its attempt says by how much.  False: it stops at the budget too.
    """

    rungs: tuple
    budget_s: float | None = None
    reserve_s: float = 0.0
    past_budget: bool = False

    def __post_init__(self):
        if not self.rungs or not all(isinstance(r, Rung) for r in self.rungs):
            raise ValueError("rungs must be a non-empty tuple of Rung")
        _validate_budget(self.budget_s)
        if isinstance(self.reserve_s, bool) or not (isinstance(self.reserve_s, (int, float)) and self.reserve_s >= 0):
            raise ValueError(f"reserve_s must be a number >= 0, got {self.reserve_s!r}")
        if not isinstance(self.past_budget, bool):
            raise ValueError(f"past_budget must be True or False, got {self.past_budget!r}")

    def climb(self, solve, material, hopper, initial_guess=None, finish=None, budget_s=LADDER_BUDGET,
              past_budget=None, task=None):
        """Climb the ladder for one design.

        Parameters
        ----------
        solve : callable
            ``solve(rung, material, hopper, guess) -> result``: the task's solve by one rung; the
            result has ``status``, ``message`` and, on failure, may carry ``last_iterate``.  For a rung
            with steps (:func:`steps_of`) it is called once per step as ``solve(rung, material, hopper,
            guess, step=step, so_far=result)`` (``so_far``: the rung's result so far, None at its first
            step) and returns a result, a :class:`StepOutcome`, or None (the step does not apply).
        initial_guess : result, optional
            A neighbouring answer (typed warm start), passed to the first rung.
        finish : callable, optional
            ``finish(result) -> dict`` of more fields to set on the reported result (the task's
            timings), in the same copy as ``answered_by`` and ``attempts``.
        budget_s : float or None, optional
            This climb's time budget instead of the ladder's (None: none).
        past_budget : bool, optional
            Instead of the ladder's ``past_budget``.
        task : str, optional
            The task whose declared steps the rungs take (:data:`TASK_STEPS`; None: none).

        Returns
        -------
        The answering (or the reporting) rung's result, with ``answered_by`` and ``attempts`` set.
        """
        budget = self.budget_s if budget_s == LADDER_BUDGET else _validate_budget(budget_s)
        budget = math.inf if budget is None else float(budget)
        past = self.past_budget if past_budget is None else past_budget
        if not isinstance(past, bool):
            raise ValueError(f"past_budget must be None, True or False, got {past_budget!r}")
        with deadline.within(deadline.now() + budget):
            return self._climb(solve, material, hopper, initial_guess, finish, budget, past, task)

    def _climb(self, solve, material, hopper, initial_guess, finish, budget, past_budget, task=None):
        attempts, verdict, last = [], None, None
        spans = []  # each rung's tries (the one from the guess, a continuation) as wholes, building excluded
        rungs = list(self.rungs)
        reference = len(rungs) - 1
        reserve = min(self.reserve_s, budget) if budget < math.inf else 0.0
        # A wall on the stress singularity (Φ = δ) has no order-0 solution, known before any solve:
        # the reference says so at once (rule 0).
        i = reference if getattr(material, "wall_on_stress_singularity", "") else 0
        while i < len(rungs):
            rung = rungs[i]
            last_rung = i == reference
            # (a rung is expected to take about as long as the longest try so far: one that would end
            # past its deadline is not started)
            if (spans and not last_rung
                    and deadline.time_left() - reserve < max(spans)):
                for skipped in rungs[i:-1]:
                    attempts.append(Attempt(skipped.method, skipped.describe(), Status.NOT_CONVERGED,
                                            f"not started: it would end past the time budget of {budget:g} s", 0.0))
                i = reference  # the reference still decides
                continue
            guess = initial_guess if last is None else _warm(last, initial_guess)
            if last_rung:
                within = math.inf if past_budget else deadline.now() + deadline.time_left()
            else:
                within = deadline.now() + deadline.time_left() - reserve
            with deadline.within(within):
                result, tried, took = self._run_rung(solve, rung, steps_of(task, rung), material, hopper, guess,
                                                     initial_guess, budget)
                out_of_time = deadline.expired()
            spans.extend(took)
            if budget < math.inf and out_of_time and result.status in (Status.NOT_CONVERGED, Status.RECHECK_FAILED):
                tried[-1] = replace(tried[-1], reason=f"{tried[-1].reason}; out of time: the time budget of "
                                                      f"{budget:g} s ran out")
            over = -deadline.time_left()
            if last_rung and past_budget and over > 0:
                tried[-1] = replace(tried[-1], reason=f"{tried[-1].reason} (ran {over:.2g} s past the time budget of "
                                                      f"{budget:g} s, as the caller allows: the reference alone "
                                                      f"proves NO_SOLUTION and answers where the other rungs did not)")
            attempts.extend(tried)
            if result.status is Status.OK or result.status is Status.VELOCITY_SINGULAR:
                return _finish(result, rung.method, attempts, finish)
            if result.status.physical:
                verdict = result
                if i < reference:
                    i = reference  # the reference confirms (or overrules) a physical verdict
                    last = result
                    continue
            last = result
            i += 1
        if verdict is not None:  # a physical verdict: reported by the method that found it
            return _finish(verdict, verdict.method, attempts, finish)
        return _finish(last, "", attempts, finish)

    @staticmethod
    def _run_rung(solve, rung, steps, material, hopper, guess, initial_guess, budget):
        """One rung (its steps, its continuations): (result, its attempts, the seconds of each whole try:
        the one from the guess and each continuation); times exclude building."""
        t0, b0 = deadline.now(), deadline.built_s()

        def elapsed():
            return (deadline.now() - t0) - (deadline.built_s() - b0)

        def solve_steps(rung, material, hopper, guess):  # one whole try: every step, as the ladder runs them
            return _run_steps(solve, rung, steps, material, hopper, guess)[0]

        result, tried = _run_steps(solve, rung, steps, material, hopper, guess)
        took = [elapsed()]
        if (rung.continuation and initial_guess is None and result.status is Status.NOT_CONVERGED
                and float(material.mu) + float(material.insert_mu) > 0):
            cold_s = took[0]
            tried = [replace(a, reason=f"{a.reason} (from the boundary-value guess)") for a in tried]
            t0, b0 = deadline.now(), deadline.built_s()
            result = _continue_in_friction(solve_steps, rung, material, hopper, result, cold_s)
            took.append(elapsed())
            tried.append(Attempt(rung.method, f"{rung.describe()}, continued in wall friction",
                                 result.status, result.message, took[-1]))
            if (result.status is Status.NOT_CONVERGED and rung.half_angle_from is not None
                    and hopper.half_angle != rung.half_angle_from):
                t0, b0 = deadline.now(), deadline.built_s()
                result = _continue_in_half_angle(solve_steps, rung, material, hopper, result, cold_s)
                took.append(elapsed())
                tried.append(Attempt(rung.method, f"{rung.describe()}, continued in the half-angle from "
                                     f"{rung.half_angle_from:g} deg", result.status, result.message, took[-1]))
        return result, tried, took


def _run_steps(solve, rung, steps, material, hopper, guess):
    """A rung's steps in their declared order (rule 2): (the rung's result, one attempt per step tried).

    Each step sees the rung's result so far; a step that does not apply (None) is passed over.  The
    steps end at an answer or a physical verdict, where a step says no later one applies, or at the
    running deadline (no step is started past it).
    """
    if not steps:
        t0, b0 = deadline.now(), deadline.built_s()
        result = solve(rung, material, hopper, guess)
        return result, [Attempt(rung.method, rung.describe(), result.status, result.message,
                                (deadline.now() - t0) - (deadline.built_s() - b0))]
    carried, tried = None, []
    for step in steps:
        if tried and deadline.expired():
            break  # (no step is started past the deadline: the rung ends with what it reached)
        if carried is not None and step.after is not None and not step.after(carried):
            continue  # (the step applies only after a result its predicate accepts)
        t0, b0 = deadline.now(), deadline.built_s()
        out = solve(rung, material, hopper, guess, step=step, so_far=carried)
        if out is None:
            continue
        if not isinstance(out, StepOutcome):
            out = StepOutcome(out)
        tried.append(Attempt(rung.method, step.describe(rung), out.result.status, out.result.message,
                             (deadline.now() - t0) - (deadline.built_s() - b0)))
        carried = out.result if out.carried is None else out.carried
        if out.last or carried.status is Status.OK or carried.status.physical:
            break
    if carried is None:
        raise ValueError(f"no step of the {rung.method!r} rung applies: {[s.name for s in steps]}")
    return carried, tried


def _validate_budget(budget):
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, float))
                               or not budget > 0):
        raise ValueError(f"budget must be None or a number of seconds > 0, got {budget!r}")
    return budget


def _warm(previous, initial_guess):
    """The next rung's start: what the failed rung reached, else the caller's guess."""
    reached = getattr(previous, "last_iterate", None)
    return reached if reached is not None else initial_guess


def _finish(result, answered_by, attempts, finish=None):
    more = finish(result) if finish is not None else {}
    return replace(result, answered_by=answered_by, attempts=tuple(attempts), **more)


def _continue_in_friction(solve, rung, material, hopper, failed, expected_s=0.0):
    """Solve at frictionless walls, then step the friction up to its value (:func:`_continue`)."""
    return _continue(solve, rung, lambda t: (material.with_friction_scaled(t), hopper), failed, "wall friction",
                     "failed at frictionless walls", lambda t: f"reached {t:.3g} of the wall friction",
                     carry=(Status.RECHECK_FAILED,), expected_s=expected_s)


def _continue_in_half_angle(solve, rung, material, hopper, failed, expected_s=0.0):
    """Solve in a hopper of half-angle ``rung.half_angle_from``, then open (or close) it to θW (:func:`_continue`).

    Wide hoppers (θW ≥ 50°) and some narrow ones fail from the boundary-value guess while the same
    material converges at 30° (docs/nlp.md, "Wide hoppers"); the guess is carried over in the
    normalised angle, so each step starts from the previous hopper's fields.
    """
    start, end = float(rung.half_angle_from), float(hopper.half_angle)

    def at(t):
        return material, Hopper(start + t * (end - start), hopper.a)

    return _continue(solve, rung, at, failed, f"the half-angle from {start:g} deg",
                     f"failed at {start:g} deg", lambda t: f"reached {start + t * (end - start):.4g} deg",
                     carry=(Status.RECHECK_FAILED, Status.BREAKDOWN), expected_s=expected_s)


def _continue(solve, rung, at, failed, what, failed_at_start, reached_at, carry=(), expected_s=0.0):
    """Step a parameter along :data:`FRICTION_SCHEDULE` (t = 0: the easy problem ``at(0)``, t = 1: the
    design), each step warm-started from the last, a failed step halved up to ``_MAX_HALVINGS`` times
    (not one with a physical verdict: it stops there).

    ``carry``: statuses of a step that still count as reached (with an iterate or fields, the next
    step's start).  ``RECHECK_FAILED``: IPOPT converged and only the discretisation is too coarse (RK4
    steps in the widest hoppers, defects 1.3e-8 … 1.9e-8 at θW 55°–58°; velocity fields as ψ_w → 45°,
    1.2e-8 … 3e-8); at t = 1 that result hands its iterate on to the ladder's next rung.  ``BREAKDOWN``
    (the half-angle only): the path may cross a band of hoppers where the corrected curves break down
    (shooting confirms it) while they are admissible again at θW; its fields still seed the next step.
    No step is started that would end past the running deadline (:mod:`hoppercas.methods.deadline`: the
    ladder's budget), a step taking about as long as the last (the first: ``expected_s``, the failed
    try's; building excluded).
    Returns the result at t = 1, or ``failed`` (with how far it got in its message) if it stalls.
    """
    fractions = list(FRICTION_SCHEDULE)
    reached, guess, halvings, ran = None, None, 0, 0
    out_of_time = False
    while fractions:
        if expected_s > deadline.time_left():
            out_of_time = True
            break
        t = fractions[0]
        t0, b0 = deadline.now(), deadline.built_s()
        result = solve(rung, *at(t), guess)
        expected_s, ran = (deadline.now() - t0) - (deadline.built_s() - b0), ran + 1
        carried = (result.status in carry and (getattr(result, "last_iterate", None) is not None
                                               or getattr(result, "fields", None) is not None))
        if result.status is Status.OK or carried:
            reached, guess = t, result
            fractions.pop(0)
            continue
        if reached is None or halvings >= _MAX_HALVINGS or result.status.physical:
            break  # (a physical verdict on the way blocks the path: shorter steps would end there too)
        halvings += 1
        fractions.insert(0, 0.5 * (reached + t))
    if reached == 1.0:
        return guess
    if out_of_time and not ran:
        where = "not started: it would end past the time budget"
    else:
        where = failed_at_start if reached is None else reached_at(reached)
        if out_of_time:
            where += ", then stopped: the next step would end past the time budget"
    return replace(failed, message=f"{failed.message}; continuation in {what} {where}")


#: The steps of an IPOPT rung of insert sizing (rule 2), in order; each applies only where the ones
#: before it reached no order-0 size and no physical verdict (the task, :mod:`hoppercas.tasks.sizing`,
#: states each step's condition): the one NLP of both orders (passed over near a singular wall, Φ → δ,
#: where it does not converge on RK4 steps); the staged chain (the stresses first, then the curves through
#: them; better conditioned where the fields are steep at a wall); the order-0 sizing alone (the one NLP,
#: then staged); and, with order 0 found, the corrected curves traced through the rung's own stresses (a
#: breakdown?) and order 1 re-solved from order 0 (docs/nlp.md).
SIZING_NLP_STEPS = (Step("monolithic", "one NLP of both orders"),
                    Step("staged", "staged chain: the stresses, then the curves"),
                    Step("order0", "order 0 alone"),
                    Step("order0-staged", "order 0 alone, staged"),
                    Step("seeded", "order 1 re-solved from order 0"))


def shooting_steps(options: Shooting, singular_wall: bool = True) -> tuple:
    """The reference's steps: near a singular wall at ``RTOL_TIGHTEST`` at once (``singular_wall``, insert
    sizing); else at the rung's tolerance, then, where CVODES' noise exceeds the boundary tolerance
    (Newton on r* stalls at the noise floor, or the fields' re-check fails: steep fields near Φ = δ
    and the existence limits, where ψ⁰(θ2) is extremely sensitive to σ⁰(θ1)), tightened tenfold
    down to ``RTOL_TIGHTEST`` (twice from the default), rather than the check loosened."""
    steps, rtol = [Step("rtol", "at the rung's tolerance", after=at_noise_floor)], options.rtol
    if singular_wall and rtol > 1.5 * RTOL_TIGHTEST:
        # Near a singular wall (Φ → δ, D_w < NEAR_SINGULAR_D) CVODES at the default tolerance leaves the
        # order-1 curves about 1e-8 apart (the independent re-check sees it), at 1e-14 well within: there
        # the reference starts at its tightest tolerance (a step that applies to those designs alone).
        steps.insert(0, Step("singular-wall", "at the tightest tolerance: a wall near the stress singularity",
                             replace(options, rtol=RTOL_TIGHTEST), after=at_noise_floor))
    while rtol > 1.5 * RTOL_TIGHTEST:  # 1.5: the tenfold steps' rounding
        rtol /= 10
        steps.append(Step("tightened", "tightened: CVODES' noise above the boundary tolerance",
                          replace(options, rtol=rtol), after=at_noise_floor))
    return tuple(steps)


def field_shooting_steps(options: Shooting) -> tuple:
    """The reference's steps for the fields (and the expansion's orders): :func:`shooting_steps` without
    the singular-wall step."""
    return shooting_steps(options, singular_wall=False)


def at_noise_floor(result) -> bool:
    """Whether the reference's ``result`` met CVODES' noise floor (its re-check failed, or Newton did not
    converge): the next of :func:`shooting_steps`, tighter, applies after it (their ``after``)."""
    return result.status is Status.RECHECK_FAILED or (result.status is Status.NOT_CONVERGED
                                                      and "Newton did not converge" in result.message)


#: The steps each task declares for a method's rungs (a tuple, or a function of the rung's options);
#: a rung's own ``steps`` override them; a method without an entry is one try.
TASK_STEPS = {"size": {"nlp": SIZING_NLP_STEPS, "shooting": shooting_steps},
              "fields": {"shooting": field_shooting_steps}, "expansion": {"shooting": field_shooting_steps}}


def steps_of(task, rung: Rung) -> tuple:
    """The steps ``rung`` takes in ``task`` (``()``: one try, ``solve`` called without a step)."""
    if rung.steps is not None:
        return rung.steps
    declared = TASK_STEPS.get(task, {}).get(rung.method, ())
    return declared(rung.options) if callable(declared) else declared


#: auto's RK4 rung: IPOPT's iteration limit per stage (a work limit, the same on any machine), with a
#: clear margin above the iterations of every stage of this rung that converged on the sizing designs of
#: problems/ and the random designs (docs/performance.md, where the counts are).
AUTO_RK4_ITERATIONS = 80
#: auto's CVODES rung: IPOPT's iteration limit per stage (a work limit, the same on any machine).
AUTO_CVODES_ITERATIONS = 30


def _default_ladders():
    fast = Rung("fast", FixedStepShooting())
    # (no wall-time limits: IPOPT's iterations bound a solve, and under a budget its deadline)
    nlp = Rung("nlp", IpoptNLP(GRADED_TRANSCRIPTION), continuation=True, half_angle_from=HALF_ANGLE_FROM)
    nlp_cvodes = Rung("nlp", IpoptNLP(GRADED_CVODES_TRANSCRIPTION))
    shooting = Rung("shooting", Shooting())
    # auto: the same graded IPOPT rungs, without the half-angle continuation (the reference answers
    # those designs), within AUTO_BUDGET_S, of which the reference keeps AUTO_RESERVE_S; the reference
    # finishes past it (one status per design: only it proves NO_SOLUTION).
    # Both IPOPT rungs have work limits, no wall-time limits (only the budget's deadline), so that
    # which rung answers does not depend on the machine's load.  The RK4 rung's, AUTO_RK4_ITERATIONS,
    # lets the solves that converge there finish and ends a failing one (a design without a solution,
    # a monolithic NLP that will not converge) before IPOPT's default limit, so that it hands on
    # sooner.  The CVODES rung answers the Φ → δ designs warm from the RK4 rung's iterate within a few
    # iterations where it answers at all, so AUTO_CVODES_ITERATIONS end a failing solve long before
    # IPOPT's default limit (docs/ladder.md).
    auto_nlp = Rung("nlp", IpoptNLP(GRADED_TRANSCRIPTION, max_iter=AUTO_RK4_ITERATIONS), continuation=True)
    auto_cvodes = Rung("nlp", IpoptNLP(GRADED_CVODES_TRANSCRIPTION, max_iter=AUTO_CVODES_ITERATIONS))
    return {"auto": Ladder((fast, auto_nlp, auto_cvodes, shooting), budget_s=AUTO_BUDGET_S, reserve_s=AUTO_RESERVE_S,
                           past_budget=True),
            "fast": Ladder((fast, shooting)),
            "nlp": Ladder((nlp, nlp_cvodes, shooting)),
            "shooting": Ladder((shooting,)),
            "fast-only": Ladder((fast,))}


#: The ladders behind the method names.  ``auto``: the fast path, IPOPT on RK4 multiple shooting,
#: IPOPT on CVODES intervals, the shooting reference; ``fast`` and ``nlp``: their rungs, then the
#: reference; ``fast-only``: the fast path alone.
LADDERS = _default_ladders()


#: Jenike's mass-flow limit (:func:`hoppercas.tasks.massflow.mass_flow_limit`): its own two routes to the
#: fold of θW(σ(0)), one step each (:data:`TASK_STEPS` ``"massflow"``).  The NLP's grid: 40 intervals × 8
#: RK4 steps in s (ln θ), its θ_max error within the answer tolerance (docs/massflow.md); the shooting's CVODES
#: at the reference's rtol.
MASSFLOW_TRANSCRIPTION = MultipleShooting(N=40, integrator="rk4", substeps=8)


def _massflow_ladders():
    fold = Rung("shooting", Shooting())
    nlp = Rung("nlp", IpoptNLP(MASSFLOW_TRANSCRIPTION))
    # auto: the shooting first (about 5 Newton steps on one 4-state ODE, against an NLP of 40 intervals);
    # IPOPT where its checks fail.  Neither proves more than the other here, so no reference is kept last.
    return {"auto": Ladder((fold, nlp)), "shooting": Ladder((fold,)), "nlp": Ladder((nlp,))}


#: The ladders of ``mass_flow_limit(..., method="auto" | "shooting" | "nlp")``.
MASSFLOW_LADDERS = _massflow_ladders()
TASK_STEPS["massflow"] = {
    "shooting": (Step("fold", "an RK4 scan over sigma(0) brackets the maximum, then Newton on the fold"),),
    "nlp": (Step("fold", "IPOPT maximises the wall angle over sigma(0) from the scan's bracket, then a CVODES "
                         "re-check"),)}


#: The expansion's NLP (:func:`hoppercas.tasks.expansion.size_by_order`, ``method="nlp"``): CVODES on 10
#: intervals (the RK4 transcription takes far longer to build at K ≥ 2; docs/performance.md).
EXPANSION_TRANSCRIPTION = MultipleShooting(N=10, integrator="cvodes", substeps=8)


def _expansion_ladders():
    reference = Ladder((Rung("shooting", Shooting()),))
    return {"auto": reference, "fast": reference, "shooting": reference,
            "nlp": Ladder((Rung("nlp", IpoptNLP(EXPANSION_TRANSCRIPTION)),))}


#: Orders 2 … K of ``size_insert(..., order=K)`` where the fast rung did not answer them (or is not in the
#: ladder), by the sizing's method name: the expansion by shooting, for ``nlp`` by its NLP alone; a
#: Ladder passed as ``method`` takes the reference's; ``fast-only`` none (the fast path's orders alone).
EXPANSION_LADDERS = _expansion_ladders()


def design_start_ladder(transcription) -> Ladder:
    """The ladder of a design problem's start (:meth:`hoppercas.tasks.design.DesignProblem.solve`) where
    the sizing by the caller's method lacks a state of the design's sizing stage (the reference carries only
    the stresses): the sizing NLP on the design's own grid, ``transcription``, alone and without a budget."""
    return Ladder((Rung("nlp", IpoptNLP(transcription)),), budget_s=math.inf)


def ladder_for(method, *, fast_available: bool = True) -> Ladder:
    """The :class:`Ladder` for a method name (or a Ladder itself), validated.

    ``fast_available=False`` (tasks without a fast path: fields, the stagnant zone) drops the fast
    rung from ``auto`` and refuses ``method="fast"`` and ``"fast-only"`` (and a Ladder with a fast rung).
    """
    if isinstance(method, Ladder):
        if not fast_available and any(r.method == "fast" for r in method.rungs):
            raise ValueError("method: a Ladder with a 'fast' rung is for insert sizing only (this task has no fast "
                             "path); drop that rung")
        return method
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS} or a hoppercas.ladder.Ladder, got {method!r}")
    if not fast_available:
        if method in FAST_METHODS:
            raise ValueError(f"method={method!r} is available for insert sizing only; use 'auto', 'nlp' or 'shooting'")
        if method == "auto":
            return replace(LADDERS["auto"], rungs=tuple(r for r in LADDERS["auto"].rungs if r.method != "fast"))
    return LADDERS[method]


def _step_text(step) -> str:
    """A step in the table: what it solves, and its own tolerance where it has one."""
    text = step.what or step.name
    rtol = getattr(step.options, "rtol", None)
    return text if rtol is None else f"{text} (rtol = {rtol:g})"


def ladder_tables() -> str:
    """The ladders every task climbs, as the Markdown table of docs/ladder.md ("The ladders"), generated
    from :data:`LADDERS`, :data:`MASSFLOW_LADDERS` and :data:`TASK_STEPS` (a test keeps the doc equal to it)."""
    lines = ["| task | method | # | rung: method, options | its steps, in order | continuation | budget |",
             "|---|---|---|---|---|---|---|"]
    tasks = [("size", "insert sizing", {m: LADDERS[m] for m in METHODS}),
             ("fields", "fields, stagnant zone", {m: ladder_for(m, fast_available=False) for m in ANSWER_METHODS
                                                  if m not in FAST_METHODS}),
             ("expansion", "orders ≥ 2 of insert sizing (where the fast rung did not answer them)",
              EXPANSION_LADDERS),
             ("massflow", "mass-flow limit", MASSFLOW_LADDERS)]
    for task, title, ladders in tasks:
        for name, ladder in ladders.items():
            if ladder.budget_s is None:
                budget = "none"
            else:
                budget = f"{ladder.budget_s:g} s, {ladder.reserve_s:g} s kept for the reference"
                budget += ", which may finish past it" if ladder.past_budget else ""
            for i, rung in enumerate(ladder.rungs):
                steps = " → ".join(_step_text(step) for step in steps_of(task, rung)) or "one try"
                cont = ("wall friction" if rung.continuation else "") + (
                    f", then the half-angle from {rung.half_angle_from:g}°" if rung.half_angle_from is not None else "")
                lines.append(f"| {title if i == 0 else ''} | {f'`{name}`' if i == 0 else ''} | {i + 1} | "
                             f"{rung.method}: {rung.describe()} | {steps} | {cont or '—'} | "
                             f"{budget if i == 0 else ''} |")
            title = ""
    return "\n".join(lines) + "\n"
