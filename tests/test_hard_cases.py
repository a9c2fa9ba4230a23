"""Hard cases × every method: a converged result passes the independent re-check, or the failure is explicit."""

import math

import numpy as np
import pytest

from hoppercas import testing as problems
from hoppercas.methods.shooting import solve_shooting
from hoppercas.tasks.sizing import size_insert
from hoppercas.methods.ipopt import FieldSolver
from hoppercas.verification import recheck_fields, recheck_sizing

HARD = problems.family("hard")
FIELD_METHODS = ("shooting", "staged NLP", "monolithic NLP")


@pytest.fixture(scope="module")
def solvers():
    return {"staged NLP": FieldSolver("velocity"), "monolithic NLP": FieldSolver("velocity", monolithic=True)}


def _explicit_failure(result):
    assert result.status in (1, 2, 3, 4) and not result.success
    assert isinstance(result.message, str) and len(result.message) > 20


@pytest.mark.slow
@pytest.mark.parametrize("method", FIELD_METHODS)
@pytest.mark.parametrize("scenario", HARD, ids=lambda s: s.name)
def test_fields(solvers, scenario, method):
    m, h = scenario.build()
    res = solve_shooting(m, h) if method == "shooting" else solvers[method].solve(m, h)
    if res.stages:  # whatever is returned as solved must be right
        assert np.all(np.isfinite(res.states))
        ok, worst, why = recheck_fields(res)
        assert ok, why
    if not res.success:
        _explicit_failure(res)
    else:
        assert res.stages == ("order0", "order1", "velocity")


@pytest.mark.slow
@pytest.mark.parametrize("method", ("nlp", "shooting"))
@pytest.mark.parametrize("scenario", HARD, ids=lambda s: s.name)
def test_sizing(scenario, method):
    m, h = scenario.build()
    res = size_insert(m, h, method=method)
    values = [res.r_star_order0, res.r_star_order1, res.W_over_R_order0, res.W_over_R_order1]
    assert all(v is None or math.isfinite(v) for v in values)
    if res.r_star_order0 is not None:
        ok, worst, why = recheck_sizing(res)
        assert ok, why
    if not res.success:
        _explicit_failure(res)
        assert res.r_star_order1 is None
