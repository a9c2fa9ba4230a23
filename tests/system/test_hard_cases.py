"""Hard cases × every method: the declared outcome (problems/hard.toml), the same physics giving the
same status from every method; every answer passes the independent re-check and equals shooting's.

Every method ends with the reference (hoppercas.ladder), so every one must give the declared
status; only ``fast-only`` (the fast path alone, for throughput) may give up (NOT_CONVERGED,
RECHECK_FAILED), and then it must say why.

``auto`` runs without its time budget here (``budget_s=None``: the methods' own iteration and step
limits alone), so that no outcome depends on the machine's load.
"""

import dataclasses
import math

import numpy as np
import pytest

from hoppercas import Status, size_insert, solve
from hoppercas.ladder import ANSWER_METHODS, ladder_for
from hoppercas.testing import family, reference, rel_error
from hoppercas.verification import recheck_fields, recheck_sizing

HARD = family("hard")
GAVE_UP = (Status.NOT_CONVERGED, Status.RECHECK_FAILED)


def check_outcome(result, expected: Status, method: str, reference=None):
    """The suite's verdict on one result (raises AssertionError): the declared status, or an explicit
    give-up of a single method; an answer must pass the re-check and equal the reference's."""
    if result.status is not expected:
        assert method not in ANSWER_METHODS and result.status in GAVE_UP, (
            f"{method}: {result.status.name} where {expected.name} is declared: {result.message}")
        assert len(result.message) > 20
    numbers = [getattr(result, k, None) for k in ("r_star_order0", "r_star_order1")]
    assert all(v is None or math.isfinite(v) for v in numbers)
    if result.status is Status.OK and reference is not None and hasattr(result, "W_over_R_order1"):
        for key in ("W_over_R_order0", "W_over_R_order1"):
            assert rel_error(getattr(result, key), getattr(reference, key)) <= 1e-8, key


def _expected(scenario, task):
    return Status[scenario.expect[task]]


def _untimed(method, task):
    """``method``, with ``auto`` as its ladder without a time budget (its rungs' work limits alone), for
    fields without its fast rung."""
    if method != "auto":
        return method
    return dataclasses.replace(ladder_for("auto", fast_available=task == "size"), budget_s=None)


@pytest.mark.slow
@pytest.mark.parametrize("method", ("auto", "nlp", "shooting"))
@pytest.mark.parametrize("scenario", HARD, ids=lambda s: s.name)
def test_fields(scenario, method):
    res = solve(*scenario.build(), method=_untimed(method, "fields"))
    check_outcome(res, _expected(scenario, "fields"), method)
    if res.stages:  # whatever is returned as solved must be right
        assert np.all(np.isfinite(res.states))
        ok, worst, why = recheck_fields(res)
        assert ok, why


@pytest.mark.slow
@pytest.mark.parametrize("method", ("auto", "fast", "fast-only", "shooting"))
@pytest.mark.parametrize("scenario", HARD, ids=lambda s: s.name)
def test_sizing(scenario, method):
    m, h = scenario.build()
    res = size_insert(m, h, method=_untimed(method, "size"))
    ref = reference(scenario, "size")  # the shooting reference, once per process
    check_outcome(res, _expected(scenario, "size"), method, ref)
    if res.r_star_order0 is not None and res.method != "fast":
        ok, worst, why = recheck_sizing(res)
        assert ok, why


def test_the_suite_fails_when_a_solver_fails_everywhere():
    """Put in a solver that gives up on every design: the verdict function rejects it for the ladder
    and the reference wherever an answer or a physical status is declared."""
    from hoppercas.tasks.sizing import SizingResult

    for scenario in HARD:
        for task in ("fields", "size"):
            expected = _expected(scenario, task)
            failed = SizingResult(method="broken", characteristics="stress", status=Status.NOT_CONVERGED,
                                  message="a solver that fails everywhere: it never converges",
                                  material=scenario.build()[0], hopper=scenario.build()[1])
            for method in ("auto", "fast", "nlp", "shooting"):
                with pytest.raises(AssertionError):
                    check_outcome(failed, expected, method)


def test_the_suite_rejects_a_wrong_number():
    from dataclasses import replace

    scenario = [s for s in HARD if s.name == "hard_mu_zero"][0]
    ref = size_insert(*scenario.build(), method="shooting")
    wrong = replace(ref, r_star_order1=ref.r_star_order1 * (1 + 1e-6))
    with pytest.raises(AssertionError):
        check_outcome(wrong, Status.OK, "auto", ref)
