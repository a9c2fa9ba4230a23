"""The edge designs (problems/edge.toml): the default method answers wherever the shooting
reference does, with the same value (relative 1e-8), and gives the reference's status elsewhere."""

import pytest

from hoppercas import size_insert
from hoppercas.testing import family, reference, rel_error

EDGE = family("edge")


@pytest.mark.slow
@pytest.mark.parametrize("scenario", EDGE, ids=lambda s: s.name)
def test_auto_agrees_with_the_reference(scenario):
    kind = "velocity" if "size_velocity" in scenario.tasks else "stress"
    m, h = scenario.build()
    ref = reference(scenario, "size_velocity" if kind == "velocity" else "size")  # cached: shared with the test below
    res = size_insert(m, h, characteristics=kind)
    assert res.status is ref.status, (res.status.name, res.message, ref.status.name, ref.message)
    for key in ("W_over_R_order0", "W_over_R_order1"):
        a, b = getattr(res, key), getattr(ref, key)
        assert (a is None) == (b is None), key
        if a is not None:
            assert rel_error(a, b) <= 1e-8, (key, a, b)


def _phi_near_delta():
    """The designs of edge.toml and hard.toml with Φ within 0.05° of δ, each once (several cases share one)."""
    seen, out = set(), []
    for scenario in family("edge") + family("hard"):
        m = scenario.material
        key = (m["delta"], m.get("wall_friction"), scenario.hopper["half_angle"])
        if "wall_friction" in m and m["delta"] - m["wall_friction"] <= 0.05 + 1e-12 and key not in seen:
            seen.add(key)
            out.append(scenario)
    return out


PHI_NEAR_DELTA = _phi_near_delta()


def test_the_phi_near_delta_designs_are_found():
    assert len(PHI_NEAR_DELTA) == 4, [s.name for s in PHI_NEAR_DELTA]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", PHI_NEAR_DELTA, ids=lambda s: s.name)
def test_nlp_alone_agrees_with_shooting_near_phi_equal_delta(scenario):
    """IPOPT by itself (graded nodes, no shooting warm start) gives shooting's status and values."""
    import numpy as np

    from hoppercas import Status, solve
    from hoppercas.methods.shooting import solve_shooting
    from hoppercas.verification import recheck_fields, recheck_sizing

    m, h = scenario.build()
    res = size_insert(m, h, method="nlp")
    ref = reference(scenario, "size")
    assert res.status is ref.status is Status.OK, (res.status.name, res.message, ref.status.name)
    assert res.answered_by == "nlp"
    for key in ("W_over_R_order0", "W_over_R_order1", "r_wall_order1"):
        assert rel_error(getattr(res, key), getattr(ref, key)) <= 1e-8, (key, getattr(res, key), getattr(ref, key))
    ok, _, why = recheck_sizing(res)
    assert ok, why

    fields = solve(m, h, method="nlp")
    assert fields.status is Status.VELOCITY_SINGULAR and fields.answered_by == "nlp", fields.message
    assert fields.stages == ("order0", "order1")
    ok, _, why = recheck_fields(fields)
    assert ok, why
    # At rtol 1e-12 the reference's own w at these walls is off by up to 8e-8 relative (docs/nlp.md):
    # the fields are compared with shooting at rtol 1e-14.
    tight = solve_shooting(m, h, "order1", rtol=1e-14)
    theta = np.linspace(-h.half_angle, h.half_angle, 41)
    names = ("sigma0", "psi0", "w", "z")
    a, b = fields.state(theta, names), tight.state(theta, names)
    assert (np.abs(a - b) / np.maximum(1.0, np.abs(b))).max() <= 1e-8


#: Designs IPOPT alone used to give up on (NOT_CONVERGED) where shooting answers (docs/nlp.md, "Wide hoppers
#: and velocity characteristics"): the wide hoppers by the continuation in θW and, where the corrected
#: curve leaves the insert wall almost radially, order 1 re-solved from order 0; the velocity sizings by the
#: friction continuation; each then answered by the CVODES rung from the carried iterate.
NLP_CONTINUED = [s for s in EDGE if s.name in (
    "edge_d49.58_phi20.68_tw51.58", "edge_d57.34_phi17.56_tw50.36", "edge_d40.25_phi33.71_tw58.33",
    "edge_velocity_d40_phi32.438_tw30", "edge_velocity_d43.87_phi33.92_tw20.75")]


def test_the_continued_designs_are_found():
    assert len(NLP_CONTINUED) == 5, [s.name for s in NLP_CONTINUED]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", NLP_CONTINUED, ids=lambda s: s.name)
def test_nlp_alone_agrees_with_shooting_after_continuation(scenario):
    """IPOPT by itself (no shooting warm start) gives shooting's status and values; these designs are hard
    for it: the first try from the boundary-value guess fails, and a continuation or the CVODES rung
    answers."""
    from hoppercas import Status
    from hoppercas.verification import recheck_sizing

    task = "size_velocity" if "size_velocity" in scenario.tasks else "size"
    m, h = scenario.build()
    res = size_insert(m, h, method="nlp", characteristics="velocity" if task == "size_velocity" else "stress")
    ref = reference(scenario, task)
    assert res.status is ref.status is Status.OK, (res.status.name, res.message, ref.status.name)
    assert res.answered_by == "nlp"
    assert res.attempts[0].status is not Status.OK, [a.settings for a in res.attempts]
    assert any("continued" in a.settings or "cvodes" in a.settings for a in res.attempts if a.status is Status.OK)
    for key in ("W_over_R_order0", "W_over_R_order1", "r_wall_order1"):
        assert rel_error(getattr(res, key), getattr(ref, key)) <= 1e-8, (key, getattr(res, key), getattr(ref, key))
    ok, _, why = recheck_sizing(res)
    assert ok, why
