"""The residual-order test of docs/notation.md: the arbiter of every derived equation.

The truncated fields are put into the full equations (2.6)–(2.11) at fixed θ
and r from 1e-1 to 1e-3; each relative residual's log-log slope must match the
table in docs/notation.md within ±0.2, or be at round-off where the equation holds exactly.
"""

import numpy as np
import pytest

from hoppercas import testing as problems
from hoppercas.verification import expansion_residuals, fitted_slopes

R = np.logspace(-1, -3, 9)
SLOPE_TOLERANCE = 0.2
ROUND_OFF = 1e-13
# docs/notation.md table: None means "satisfied exactly" (round-off).
EXPECTED = {
    False: {"2.6": 1, "2.7": 1, "2.8": None, "2.9": 0, "2.10": None, "2.11": 1},
    True: {"2.6": 2, "2.7": 2, "2.8": 2, "2.9": 1, "2.10": 2, "2.11": 2},
}
SCENARIOS = [problems.family("fig41")[4], problems.family("delta40")[2], problems.family("special")[0]]


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.name)
@pytest.mark.parametrize("with_order1", [False, True], ids=["order0", "order0+1"])
@pytest.mark.parametrize("theta_fraction", [-0.6, 0.25])
def test_residual_order(scenario, with_order1, theta_fraction):
    sol = problems.reference(scenario)
    assert sol.success, sol.message
    theta = theta_fraction * scenario.hopper["half_angle"]
    res = expansion_residuals(sol, theta, R, with_order1)
    slopes = fitted_slopes(R, res)
    for eq, expected in EXPECTED[with_order1].items():
        if expected is None:
            assert np.max(res[eq]) <= ROUND_OFF, (eq, res[eq])
        else:
            assert abs(slopes[eq] - expected) <= SLOPE_TOLERANCE, (eq, slopes[eq], res[eq])
            if expected > 0:
                assert np.max(res[eq]) > 1e3 * ROUND_OFF, "a slope fitted to round-off proves nothing"


def test_residual_test_catches_the_misprinted_T1phiphi():
    """With the Appendix's T¹φφ (1/3 instead of 3/2) the test fails: (2.9) drops to slope 0, (2.8) to 1.
    The misprinted fields are the hand-derived oracle's (tests/oracle_order01.py), put into the library's
    one statement of the full equations; the correct oracle passes the same test."""
    import oracle_order01

    scenario = SCENARIOS[1]
    good = problems.reference(scenario)
    oracle = oracle_order01.functions()
    theta = 0.25 * scenario.hopper["half_angle"]
    slopes = fitted_slopes(R, expansion_residuals(good, theta, R, True, terms=oracle["full_terms_order01_misprinted"]))
    assert abs(slopes["2.9"]) < 0.2
    assert abs(slopes["2.8"] - 1) < 0.2
    right = fitted_slopes(R, expansion_residuals(good, theta, R, True, terms=oracle["full_terms_order01"]))
    assert abs(right["2.9"] - 1) < 0.2 and abs(right["2.8"] - 2) < 0.2


def test_field_recheck_sees_every_node_and_no_interpolation():
    """recheck_fields re-integrates from the solution's own nodes: it passes a right answer on any
    node grid, and fails one with a single node off by 1e-6 (relative), wherever that node is."""
    import dataclasses

    from hoppercas import Hopper, Material, solve
    from hoppercas.verification import recheck_fields

    sol = solve(Material(40, wall_friction=23), Hopper(35), method="nlp")
    ok, worst, why = recheck_fields(sol)
    assert ok and worst < 1e-9, why
    for k in (1, sol.theta.size // 2, sol.theta.size - 2):  # 1: not the end of any of the 32 pieces
        bad = sol.states.copy()
        bad[0, k] *= 1 + 1e-6
        ok, worst, why = recheck_fields(dataclasses.replace(sol, states=bad))
        assert not ok and worst > 1e-7, (k, why)
