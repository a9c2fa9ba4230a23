"""The time budget on real solvers: a deadline inside each rung, building never charged to it.

The budget's own test uses a design and a budget far apart (a design that takes seconds, a budget of
a fraction of one), so its outcome does not depend on the machine's load.
"""

import json
import subprocess
import sys

import pytest

from hoppercas import Hopper, Material, Status, size_insert

#: A design the fast path declines and IPOPT on RK4 nodes answers (docs/ladder.md, "Every rung earns its place").
RK4_DESIGN = (Material(19.48, wall_friction=18.98), Hopper(37.27))
#: Φ 0.01° below δ: no method answers it in less than several seconds.
SLOW_DESIGN = (Material(40, wall_friction=39.99), Hopper(30))

_TRAIL = """
import json, sys
from hoppercas import Hopper, Material, size_insert
designs = json.loads(sys.argv[1])
trails = []
for delta, phi, half_angle in designs:
    res = size_insert(Material(delta, wall_friction=phi), Hopper(half_angle))
    trails.append([[a.method, a.settings, int(a.status), a.reason] for a in res.attempts])
print(json.dumps(trails))
"""


def _trails(designs):
    out = subprocess.run([sys.executable, "-c", _TRAIL, json.dumps(designs)], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout)


@pytest.mark.slow
def test_the_trail_is_the_same_in_a_fresh_process_and_a_warm_one():
    """Building (the NLPs, integrators, the fast path loaded) is not charged to the rungs or the budget:
    the same design takes the same path first in a fresh process and after other designs."""
    design = [19.48, 18.98, 37.27]
    first = _trails([design])[0]
    # after a design the fast path answers and one an IPOPT rung answers (its NLPs built)
    warm = _trails([[40, 23, 35], [30, 29.5, 30], design])[-1]
    assert first == warm
    assert [a[0] for a in first][:2] == ["fast", "nlp"] and first[-1][2] == int(Status.OK)


def test_a_budget_holds_and_the_attempt_says_it_ran_out():
    budget = 0.3
    res = size_insert(*SLOW_DESIGN, budget=budget)  # past_budget=False: the reference stops at the budget too
    assert res.status is Status.NOT_CONVERGED and res.answered_by == ""
    assert "out of time" in res.attempts[-1].reason, [a.reason for a in res.attempts]
    assert any("not started" in a.reason for a in res.attempts)
    assert res.solve_time_s < budget + 2.0  # the design alone takes several seconds


def test_the_reference_runs_past_a_budget_only_where_allowed():
    res = size_insert(Material(5, wall_friction=2), Hopper(30), budget=0.05, past_budget=True)
    assert res.status is Status.NO_SOLUTION and res.answered_by == "shooting"
    assert "as the caller allows" in res.attempts[-1].reason


def test_budget_validation():
    with pytest.raises(ValueError, match="budget"):
        size_insert(*RK4_DESIGN, budget=-1.0)
    with pytest.raises(ValueError, match="past_budget"):
        size_insert(*RK4_DESIGN, budget=1.0, past_budget="yes")


def test_a_rung_that_runs_out_of_time_inside_reports_it(monkeypatch):
    """The deadline may pass inside any CVODES call of a rung (a curve's tracing, say): the rung then
    reports NOT_CONVERGED "out of time" in its attempt and the ladder goes on; nothing is raised."""
    from hoppercas.methods import deadline
    from hoppercas.methods.fast import FastSizing

    def out_of_time(*args, **kwargs):
        raise deadline.OutOfTime("the time budget ran out before this integration")

    monkeypatch.setattr(FastSizing, "solve", out_of_time)
    res = size_insert(Material(40, wall_friction=23), Hopper(35), method="fast")
    assert res.status is Status.OK and res.answered_by == "shooting"
    assert res.attempts[0].method == "fast" and res.attempts[0].status is Status.NOT_CONVERGED
    assert "out of time" in res.attempts[0].reason
