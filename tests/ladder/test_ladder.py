"""The fallback policy of hoppercas.ladder, on scripted rungs (no solver runs): every rule of its docstring.

Budgets run on a clock of steps (:data:`hoppercas.methods.deadline.clock` replaced): a scripted rung
advances it by its cost, so no outcome here depends on the machine's load.
"""

import dataclasses
import math

import pytest

from hoppercas import Hopper, Material, Status
from hoppercas.ladder import ANSWER_METHODS, LADDERS, FRICTION_SCHEDULE, Ladder, Rung, ladder_for
from hoppercas.methods import deadline
from hoppercas.methods.fast import FixedStepShooting
from hoppercas.methods.ipopt import IpoptNLP
from hoppercas.methods.shooting import Shooting

M, H = Material(40, mu=0.2), Hopper(30)


@dataclasses.dataclass(frozen=True)
class Outcome:
    status: Status
    message: str
    method: str = ""
    answered_by: str = ""
    attempts: tuple = ()
    last_iterate: object = None


def _ladder(*methods, continuation=(), budget_s=None, **kwargs):
    options = {"fast": FixedStepShooting(), "nlp": IpoptNLP(), "shooting": Shooting()}
    return Ladder(tuple(Rung(m, options[m], i in continuation) for i, m in enumerate(methods)), budget_s, **kwargs)


class StepClock:
    """A clock that moves only when a scripted rung says it worked (``advance``)."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def advance(self, units):
        self.t += units


@pytest.fixture(autouse=True)
def clock(monkeypatch):
    steps = StepClock()
    monkeypatch.setattr(deadline, "clock", steps)
    return steps


def _script(outcomes, calls, cost=0.0, build=0.0, seen=None):
    """solve() that returns the scripted status of each rung in turn (by the rung's method), after
    ``build`` units of building and ``cost`` units of work on the step clock; ``seen`` collects
    (method, time left) at each start."""

    def solve(rung, material, hopper, guess):
        calls.append((rung.method, float(material.mu), guess))
        if seen is not None:
            seen.append((rung.method, deadline.time_left()))
        with deadline.building():
            deadline.clock.advance(build)
        deadline.clock.advance(cost)
        status = outcomes[rung.method]
        status = status(material) if callable(status) else status
        return Outcome(status, f"{rung.method} says {status.name}", method=rung.method,
                       last_iterate=f"iterate of {rung.method}")

    return solve


def test_the_first_answer_ends_the_climb():
    calls = []
    res = _ladder("fast", "nlp", "shooting").climb(_script({"fast": Status.OK, "nlp": Status.OK,
                                                            "shooting": Status.OK}, calls), M, H)
    assert res.answered_by == "fast" and [c[0] for c in calls] == ["fast"] and len(res.attempts) == 1


def test_a_rung_that_gives_up_hands_on_warm_started_from_what_it_reached():
    calls = []
    res = _ladder("fast", "nlp", "shooting").climb(
        _script({"fast": Status.RECHECK_FAILED, "nlp": Status.NOT_CONVERGED, "shooting": Status.OK}, calls), M, H)
    assert res.status is Status.OK and res.answered_by == "shooting"
    assert [a.status for a in res.attempts] == [Status.RECHECK_FAILED, Status.NOT_CONVERGED, Status.OK]
    assert calls[1][2] == "iterate of fast" and calls[2][2] == "iterate of nlp"


def test_a_cold_rung_that_does_not_converge_is_continued_in_wall_friction():
    calls = []
    outcomes = {"nlp": lambda m: Status.OK if float(m.mu) < 0.2 - 1e-12 else Status.NOT_CONVERGED,
                "shooting": Status.OK}
    res = _ladder("nlp", "shooting", continuation=(0,)).climb(_script(outcomes, calls), M, H)
    frictions = [mu for method, mu, _ in calls if method == "nlp"]
    assert frictions[0] == pytest.approx(0.2)  # from the boundary-value guess first
    assert frictions[1:len(FRICTION_SCHEDULE)] == pytest.approx([0.2 * t for t in FRICTION_SCHEDULE[:-1]])
    assert "continuation in wall friction reached" in res.attempts[1].reason
    assert res.answered_by == "shooting"  # the continuation stalled short of the friction: handed on


def test_where_the_friction_continuation_fails_a_rung_is_continued_in_the_half_angle():
    """From half_angle_from to θW on the friction schedule; a re-check-rejected step is carried on, and at
    θW that RECHECK_FAILED result hands its iterate to the next rung."""
    calls, angles = [], []

    def solve(rung, material, hopper, guess):
        calls.append((rung.method, guess))
        if rung.method == "shooting":
            return Outcome(Status.OK, "shooting says OK", method="shooting")
        angles.append(hopper.half_angle)
        status = (Status.NOT_CONVERGED if hopper.half_angle > 50.0 and guess is None else
                  Status.RECHECK_FAILED if hopper.half_angle > 52.0 else Status.OK)
        return Outcome(status, f"nlp at {hopper.half_angle:g}", method="nlp", last_iterate=f"iterate at {hopper.half_angle:g}")

    ladder = Ladder((Rung("nlp", IpoptNLP(), True, half_angle_from=30.0), Rung("shooting", Shooting())), 60.0)
    res = ladder.climb(solve, M, Hopper(58.0))
    assert res.answered_by == "shooting" and calls[-1][1] == "iterate at 58"
    assert angles[-len(FRICTION_SCHEDULE):] == pytest.approx([30 + 28 * t for t in FRICTION_SCHEDULE])
    assert "continued in the half-angle from 30 deg" in res.attempts[2].settings
    assert res.attempts[2].status is Status.RECHECK_FAILED
    with pytest.raises(ValueError, match="half_angle_from"):
        Rung("nlp", IpoptNLP(), half_angle_from=90.0)


def test_a_physical_verdict_is_confirmed_by_the_reference_which_may_overrule_it():
    calls = []
    res = _ladder("fast", "nlp", "shooting").climb(
        _script({"fast": Status.BREAKDOWN, "nlp": Status.OK, "shooting": Status.BREAKDOWN}, calls), M, H)
    assert [c[0] for c in calls] == ["fast", "shooting"] and res.status is Status.BREAKDOWN
    assert res.answered_by == "shooting"
    calls = []
    res = _ladder("fast", "nlp", "shooting").climb(
        _script({"fast": Status.NO_SOLUTION, "nlp": Status.OK, "shooting": Status.OK}, calls), M, H)
    assert res.status is Status.OK and res.answered_by == "shooting"  # the methods disagreed: the reference decides


def test_velocity_singular_is_final_at_once():
    calls = []
    res = _ladder("nlp", "shooting").climb(_script({"nlp": Status.VELOCITY_SINGULAR, "shooting": Status.OK},
                                                   calls), M, H)
    assert [c[0] for c in calls] == ["nlp"] and res.status is Status.VELOCITY_SINGULAR


def test_after_the_budget_only_the_reference_runs():
    calls = []
    res = _ladder("fast", "nlp", "nlp", "shooting", budget_s=1.0).climb(
        _script({"fast": Status.NOT_CONVERGED, "nlp": Status.NOT_CONVERGED, "shooting": Status.NO_SOLUTION},
                calls, cost=2.0), M, H)
    assert [c[0] for c in calls] == ["fast", "shooting"] and res.status is Status.NO_SOLUTION
    skipped = [a for a in res.attempts if "not started" in a.reason]
    assert len(skipped) == 2 and all(a.method == "nlp" for a in skipped)
    assert "out of time: the time budget of 1 s ran out" in res.attempts[0].reason


def test_a_rung_or_step_that_would_end_past_the_budget_is_not_started():
    """Each try is expected to take as long as the longest so far: with tries of 2 and a budget of 3,
    the second rung (2 + 2 > 3) and the continuation's first step are not started."""
    calls = []
    res = _ladder("nlp", "nlp", "shooting", continuation=(0,), budget_s=3.0).climb(
        _script({"nlp": Status.NOT_CONVERGED, "shooting": Status.NO_SOLUTION}, calls, cost=2.0), M, H)
    assert [c[0] for c in calls] == ["nlp", "shooting"] and res.status is Status.NO_SOLUTION
    assert "continuation in wall friction not started" in res.attempts[1].reason
    assert "would end past the time budget" in res.attempts[2].reason


def test_a_continuation_stops_where_its_next_step_would_end_past_the_budget():
    calls = []
    outcomes = {"nlp": lambda m: Status.OK if float(m.mu) < 0.2 - 1e-12 else Status.NOT_CONVERGED,
                "shooting": Status.OK}
    res = _ladder("nlp", "shooting", continuation=(0,), budget_s=2.5).climb(_script(outcomes, calls, cost=0.6), M, H)
    steps = [c for c in calls if c[0] == "nlp"][1:]
    assert 1 <= len(steps) < len(FRICTION_SCHEDULE) and res.answered_by == "shooting"
    assert "then stopped: the next step would end past the time budget" in res.attempts[1].reason


def test_building_is_not_charged_to_the_budget_or_the_trail():
    """A fresh process builds (here 10 units per rung), a warm one does not: the same trail and times."""
    trails = []
    for build in (10.0, 0.0):
        res = _ladder("fast", "nlp", "shooting", budget_s=3.0).climb(
            _script({"fast": Status.NOT_CONVERGED, "nlp": Status.NOT_CONVERGED, "shooting": Status.OK}, [],
                    cost=1.0, build=build), M, H)
        trails.append([(a.method, a.status, a.reason, a.time_s) for a in res.attempts])
    assert trails[0] == trails[1] and [t[3] for t in trails[0]] == [1.0, 1.0, 1.0]


def test_the_budget_is_a_deadline_inside_each_rung_and_the_reference_keeps_its_reserve():
    seen = []
    res = _ladder("fast", "nlp", "shooting", budget_s=4.0, reserve_s=1.0).climb(
        _script({"fast": Status.NOT_CONVERGED, "nlp": Status.NOT_CONVERGED, "shooting": Status.OK}, [], cost=1.0,
                seen=seen), M, H)
    assert seen == [("fast", 3.0), ("nlp", 2.0), ("shooting", 2.0)] and res.answered_by == "shooting"
    # without a budget, no deadline anywhere
    seen.clear()
    _ladder("fast", "shooting").climb(_script({"fast": Status.NOT_CONVERGED, "shooting": Status.OK}, [], cost=5.0,
                                              seen=seen), M, H)
    assert seen == [("fast", math.inf), ("shooting", math.inf)]


@pytest.mark.parametrize("past", [False, True])
def test_the_reference_runs_past_the_budget_only_where_the_caller_allows_it(past):
    seen = []
    res = _ladder("nlp", "shooting", budget_s=1.0, past_budget=past).climb(
        _script({"nlp": Status.NOT_CONVERGED, "shooting": Status.NO_SOLUTION}, [], cost=0.8, seen=seen), M, H)
    assert seen[1] == ("shooting", math.inf if past else pytest.approx(0.2))
    assert ("ran 0.6 s past the time budget of 1 s, as the caller allows" in res.attempts[-1].reason) is past
    # the caller's choice per climb
    again = _ladder("nlp", "shooting", budget_s=1.0).climb(
        _script({"nlp": Status.NOT_CONVERGED, "shooting": Status.NO_SOLUTION}, [], cost=0.8), M, H,
        past_budget=past, budget_s=1.0)
    assert ("as the caller allows" in again.attempts[-1].reason) is past


@pytest.mark.parametrize("task", ["size", "fields"])
def test_phi_equal_delta_goes_to_the_reference_at_once(task):
    """Φ = δ puts ψ_w on the stress singularity: no order-0 solution, known before any solve."""
    from hoppercas import size_insert, solve

    m = Material(30, wall_friction=30)
    assert "stress singularity" in m.wall_on_stress_singularity and not Material(30, wall_friction=29.9).wall_on_stress_singularity
    res = size_insert(m, Hopper(30)) if task == "size" else solve(m, Hopper(30))
    assert res.status is Status.NO_SOLUTION and "stress singularity" in res.message
    assert [a.method for a in res.attempts] == ["shooting"]


def test_nobody_answers():
    res = _ladder("nlp").climb(_script({"nlp": Status.NOT_CONVERGED}, []), M, H)
    assert res.status is Status.NOT_CONVERGED and res.answered_by == ""


def test_method_names_and_validation():
    assert set(LADDERS) == {"auto", "fast", "nlp", "shooting", "fast-only"}
    assert [r.method for r in LADDERS["auto"].rungs] == ["fast", "nlp", "nlp", "shooting"]
    # every answer method ends with the reference (one status per design); fast-only is the fast path alone
    assert [r.method for r in LADDERS["fast"].rungs] == ["fast", "shooting"]
    assert [r.method for r in LADDERS["nlp"].rungs] == ["nlp", "nlp", "shooting"]
    assert [r.method for r in LADDERS["fast-only"].rungs] == ["fast"]
    assert set(ANSWER_METHODS) == set(LADDERS) - {"fast-only"}
    assert all(LADDERS[m].rungs[-1].method == "shooting" for m in ANSWER_METHODS)
    assert [r.method for r in ladder_for("auto", fast_available=False).rungs] == ["nlp", "nlp", "shooting"]
    for method in ("fast", "fast-only", LADDERS["auto"]):
        with pytest.raises(ValueError, match="sizing only"):
            ladder_for(method, fast_available=False)
    with pytest.raises(ValueError, match="method must be"):
        ladder_for("quick")
    with pytest.raises(ValueError, match="options of a .nlp. rung must be"):
        Rung("nlp", Shooting())
    with pytest.raises(ValueError, match="non-empty"):
        Ladder(())


# ---------------------------------------------------------------------------
# A rung's steps: each try of a rung is the ladder's, in the declared order, recorded in the trail
# ---------------------------------------------------------------------------

from hoppercas.ladder import SIZING_NLP_STEPS, TASK_STEPS, Step, StepOutcome, shooting_steps, steps_of  # noqa: E402


def _stepped(script, calls):
    """solve() for stepped rungs: ``script[step.name](so_far)`` gives the step's return value."""

    def solve(rung, material, hopper, guess, step=None, so_far=None):
        calls.append((rung.method, step.name if step else None, so_far))
        deadline.clock.advance(1.0)
        if step is None:
            return Outcome(Status.OK, f"{rung.method} says OK", method=rung.method)
        return script[step.name](so_far)

    return solve


def _says(status, what, **kwargs):
    return Outcome(status, what, method="nlp", **kwargs)


STEPS = (Step("a", "first try"), Step("b", "second try"), Step("c", "third try"))


def test_a_rungs_steps_run_in_order_each_recorded_until_one_answers():
    calls = []
    script = {"a": lambda so_far: _says(Status.NOT_CONVERGED, "a failed"),
              "b": lambda so_far: None,  # does not apply: passed over, not recorded
              "c": lambda so_far: _says(Status.OK, f"c answered after {so_far.message}")}
    ladder = Ladder((Rung("nlp", IpoptNLP(), steps=STEPS), Rung("shooting", Shooting())))
    res = ladder.climb(_stepped(script, calls), M, H)
    assert [c[1] for c in calls] == ["a", "b", "c"] and res.answered_by == "nlp"
    assert [(a.settings.split(", ")[-1], a.status, a.reason) for a in res.attempts] == [
        ("first try", Status.NOT_CONVERGED, "a failed"), ("third try", Status.OK, "c answered after a failed")]
    assert [a.time_s for a in res.attempts] == [1.0, 1.0]  # each step's own time


def test_a_step_may_carry_an_earlier_result_and_end_the_rung():
    """StepOutcome: the attempt says what the step found; the rung carries on ``carried`` (to the next
    step and, at its end, to the ladder, whose next rung starts from its iterate); ``last`` ends the steps."""
    calls = []
    first = _says(Status.NOT_CONVERGED, "a came closer", last_iterate="a's iterate")
    script = {"a": lambda so_far: first,
              "b": lambda so_far: StepOutcome(_says(Status.NOT_CONVERGED, "b failed"), so_far, last=True),
              "c": lambda so_far: pytest.fail("not reached")}
    ladder = Ladder((Rung("nlp", IpoptNLP(), steps=STEPS), Rung("shooting", Shooting())))
    res = ladder.climb(_stepped(script, calls), M, H)
    assert [c[1] for c in calls] == ["a", "b", None] and calls[1][2] is first
    assert calls[2][0] == "shooting" and res.answered_by == "shooting"
    assert [a.reason for a in res.attempts][:2] == ["a came closer", "b failed"]


def test_a_physical_verdict_of_a_step_ends_the_steps_and_goes_to_the_reference():
    calls = []
    script = {"a": lambda so_far: _says(Status.BREAKDOWN, "a: the corrected curves break down"),
              "b": lambda so_far: pytest.fail("not reached"), "c": lambda so_far: pytest.fail("not reached")}
    ladder = Ladder((Rung("nlp", IpoptNLP(), steps=STEPS), Rung("nlp", IpoptNLP()), Rung("shooting", Shooting())))
    res = ladder.climb(_stepped(script, calls), M, H)
    assert [c[:2] for c in calls] == [("nlp", "a"), ("shooting", None)] and res.answered_by == "shooting"


def test_no_step_is_started_past_the_deadline():
    calls = []
    script = {name: (lambda so_far: _says(Status.NOT_CONVERGED, "failed")) for name in "abc"}
    ladder = Ladder((Rung("nlp", IpoptNLP(), steps=STEPS), Rung("shooting", Shooting())), budget_s=1.5)
    res = ladder.climb(_stepped(script, calls), M, H)
    assert [c[:2] for c in calls] == [("nlp", "a"), ("nlp", "b"), ("shooting", None)]
    assert "out of time" in res.attempts[1].reason


def test_a_continuation_runs_every_step_at_each_of_its_steps_as_one_attempt():
    calls = []

    def solve(rung, material, hopper, guess, step=None, so_far=None):
        calls.append((step.name if step else None, float(material.mu)))
        if rung.method == "shooting":
            return Outcome(Status.OK, "shooting says OK", method="shooting")
        ok = step.name == "b" and float(material.mu) < 0.2 - 1e-12
        return _says(Status.OK if ok else Status.NOT_CONVERGED, f"{step.name} at {float(material.mu):g}")

    ladder = Ladder((Rung("nlp", IpoptNLP(), continuation=True, steps=STEPS[:2]), Rung("shooting", Shooting())))
    res = ladder.climb(solve, M, H)
    assert [c[0] for c in calls[:4]] == ["a", "b", "a", "b"]  # the cold try, then frictionless walls
    assert [a.settings.split(", ")[-1] for a in res.attempts][:3] == ["first try", "second try",
                                                                      "continued in wall friction"]
    assert [a.method for a in res.attempts] == ["nlp", "nlp", "nlp", "shooting"]
    assert all("(from the boundary-value guess)" in a.reason for a in res.attempts[:2])
    assert res.answered_by == "shooting"


def test_the_tasks_declare_their_steps():
    """Insert sizing: the IPOPT rungs take SIZING_NLP_STEPS, the reference its tolerance, then tightened
    tenfold to RTOL_TIGHTEST; the fields' and the expansion's reference the same without the singular-wall
    step, their IPOPT rungs none; a rung's own steps override them."""
    from hoppercas.methods.shooting import DEFAULT_RTOL, RTOL_TIGHTEST

    nlp, ref = LADDERS["auto"].rungs[1], LADDERS["auto"].rungs[-1]
    assert steps_of("size", nlp) is SIZING_NLP_STEPS
    assert [s.name for s in SIZING_NLP_STEPS] == ["monolithic", "staged", "order0", "order0-staged", "seeded"]
    steps = steps_of("size", ref)
    rtols = [s.options_of(ref).rtol for s in steps]
    # first, near a singular wall only, at the tightest tolerance; then the rung's, tightened tenfold
    assert steps[0].name == "singular-wall" and [s.name for s in steps[1:]] == ["rtol", "tightened", "tightened"]
    assert rtols == pytest.approx([RTOL_TIGHTEST, DEFAULT_RTOL, DEFAULT_RTOL / 10, DEFAULT_RTOL / 100])
    assert rtols[-1] == pytest.approx(RTOL_TIGHTEST)
    assert [s.options.rtol for s in shooting_steps(Shooting(rtol=1e-13))[2:]] == pytest.approx([1e-14])
    assert [s.name for s in shooting_steps(Shooting(rtol=RTOL_TIGHTEST))] == ["rtol"]
    assert steps_of("fields", nlp) == () and steps_of(None, ref) == ()
    assert set(TASK_STEPS) == {"size", "massflow", "fields", "expansion"}
    # the fields and the expansion's orders: the rung's tolerance, then tightened (no singular-wall step)
    for task in ("fields", "expansion"):
        assert [s.name for s in steps_of(task, ref)] == ["rtol", "tightened", "tightened"], task
        assert [s.options_of(ref).rtol for s in steps_of(task, ref)] == pytest.approx(rtols[1:]), task
    own = Rung("nlp", IpoptNLP(), steps=(Step("staged"),))
    assert steps_of("size", own) == (Step("staged"),)
    with pytest.raises(ValueError, match="steps"):
        Rung("nlp", IpoptNLP(), steps=("staged",))
    with pytest.raises(ValueError, match="options of a step"):
        Rung("nlp", IpoptNLP(), steps=(Step("x", options=Shooting()),))


def test_the_doc_lists_exactly_the_ladders_the_code_declares():
    """docs/ladder.md, "The ladders": the table between its markers is ladder_tables() (every rung of
    LADDERS, of the fields' and the mass-flow limit's ladders, with the steps of TASK_STEPS)."""
    import pathlib

    from hoppercas.ladder import EXPANSION_LADDERS, MASSFLOW_LADDERS, ladder_tables

    doc = (pathlib.Path(__file__).parents[2] / "docs" / "ladder.md").read_text()
    table = doc.split("<!-- ladders:begin -->\n", 1)[1].split("<!-- ladders:end -->", 1)[0]
    assert table == ladder_tables(), "docs/ladder.md is stale: paste hoppercas.ladder.ladder_tables() there"
    rows = [r for r in table.splitlines()[2:]]
    declared = sum(len(l.rungs) for ladders in (LADDERS, MASSFLOW_LADDERS, EXPANSION_LADDERS)
                   for l in ladders.values()) \
        + sum(len(ladder_for(m, fast_available=False).rungs) for m in ("auto", "nlp", "shooting"))
    assert len(rows) == declared


def test_the_doc_s_auto_ladder_is_the_code_s():
    """docs/ladder.md spells out ``auto`` in Python (its rungs' options and limits, its budget): that code
    builds LADDERS["auto"] exactly, so the doc cannot keep a limit the code has dropped."""
    import pathlib
    import re

    doc = (pathlib.Path(__file__).parents[2] / "docs" / "ladder.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", doc, re.S) if "AUTO = Ladder(" in b)
    namespace = {}
    exec(block, namespace)
    assert namespace["AUTO"] == LADDERS["auto"]
    assert all(r.options.max_wall_time_s is None for r in LADDERS["auto"].rungs if r.method == "nlp")
