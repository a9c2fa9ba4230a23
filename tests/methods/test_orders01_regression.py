"""Orders 0 and 1 after their stages were taken from the generic derivation: the same numbers as the
hand-derived stages gave, within 1e-12 relative, on every sizing scenario of problems/.

``tests/data/orders01_before.json`` was recorded by the library at the commit it names, whose order-0/1
stages were the hand-derived ones (now the oracle ``tests/oracle_order01.py``): the fast path's W/R of
orders 0 and 1 from the boundary-value guess, and the shooting reference's.  Bit-for-bit is not
expected: the generic right-hand sides are the same functions with other rounding (about 1e-15).
"""

import json
import math
from pathlib import Path

import pytest

from hoppercas import Status
from hoppercas import testing as problems
from hoppercas.methods.fast import AS_STATUS, FastSizing
from hoppercas.model.parameters import parameter_vector
from hoppercas.tasks.sizing import size_insert

BEFORE = json.loads((Path(__file__).parents[1] / "data" / "orders01_before.json").read_text())["rows"]
SCENARIOS = [s for s in problems.all_scenarios() if s.name in BEFORE]
RTOL = 1e-12
#: Well-conditioned designs whose shooting reference is compared too (near Φ = δ the reference's own
#: Newton path, hence its status, can turn on round-off).
SHOOTING = ("fig47_delta30_tw20", "fig47_delta40_tw30", "size_scaled_a")


def test_every_sizing_scenario_is_recorded():
    assert len(SCENARIOS) == len(BEFORE) >= 50


#: The fast path's declines (it gave up: the ladder hands on), as against an answer or a physical verdict.
DECLINES = (Status.NOT_CONVERGED, Status.RECHECK_FAILED)
#: Designs the recorded fast path declined and the safeguarded order-0 Newton answers (settings.SAFEGUARD_ORDER0):
#: checked against the recorded shooting reference instead.
NOW_ANSWERED = ("edge_d44.28_phi33.53_tw51.92",)


def test_fast_path_orders_0_and_1_unchanged():
    """Every recorded answer within 1e-12; every recorded physical verdict the same; a recorded decline a
    decline (for any detail: not converged, non-finite, an estimate too large), or, for NOW_ANSWERED, an
    answer within 1e-8 of the recorded shooting reference."""
    fast = FastSizing("stress")
    compared = 0
    for scenario in SCENARIOS:
        before = BEFORE[scenario.name]
        out = fast.solve(parameter_vector(*scenario.build()))
        now, then = AS_STATUS[int(out.status)], AS_STATUS[before["fast_status"]]
        if scenario.name in NOW_ANSWERED:
            assert then in DECLINES and now is Status.OK, (scenario.name, out.reason)
            for value, ref in zip(out.W_over_R, before["shooting_W_over_R"]):
                assert abs(value - ref) <= 1e-8 * abs(ref), (scenario.name, value, ref)
            continue
        assert now is then or (now in DECLINES and then in DECLINES), (scenario.name, out.reason)
        for value, ref in zip(out.W_over_R, before["fast_W_over_R"]):
            if math.isfinite(ref):
                compared += 1
                assert abs(value - ref) <= RTOL * abs(ref), (scenario.name, value, ref)
    assert compared >= 60


@pytest.mark.parametrize("name", SHOOTING)
def test_shooting_orders_0_and_1_unchanged(name):
    scenario = next(s for s in SCENARIOS if s.name == name)
    before = BEFORE[name]
    ref = size_insert(*scenario.build(), method="shooting")
    assert int(ref.status) == before["shooting_status"] == 0
    for now, then in zip((ref.W_over_R_order0, ref.W_over_R_order1), before["shooting_W_over_R"]):
        assert abs(now - then) <= RTOL * abs(then), (name, now, then)
