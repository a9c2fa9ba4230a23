"""Insert sizing: every method against the shooting reference, geometry, scale invariance, verdicts.

Tolerances are relative (with an absolute floor far below any physical size): docs/tolerances.md.
"""

import math

import numpy as np
import pytest

from hoppercas import Hopper, Material, SolverError, Status
from hoppercas.ladder import METHODS
from hoppercas.tasks.characteristics import trace_characteristic
from hoppercas.tasks.sizing import SizingSolver, insert_geometry, size_insert
from hoppercas.testing import family, reference, rel_error

SIZING = [s for s in family("sizing") if s.expect == "converged"]


def _kind(scenario):
    return "velocity" if "size_velocity" in scenario.tasks else "stress"


def _ref(scenario):
    return reference(scenario, "size_velocity" if _kind(scenario) == "velocity" else "size")


@pytest.fixture(scope="module")
def solvers():
    return {(kind, m): SizingSolver(kind, m) for kind in ("stress", "velocity") for m in ("auto", "nlp", "fast")}


@pytest.mark.parametrize("method", ["auto", "nlp", "fast"])
@pytest.mark.parametrize("scenario", SIZING, ids=lambda s: s.name)
def test_every_method_matches_shooting(solvers, scenario, method):
    """Relative agreement with the shooting reference at rtol 1e-12, or (fast alone) an explicit hand-on."""
    ref = _ref(scenario)
    assert ref.success, ref.message
    res = solvers[(_kind(scenario), method)].solve(*scenario.build())
    if method == "fast" and res.status in (Status.RECHECK_FAILED, Status.NOT_CONVERGED):
        assert res.answered_by == "" and res.r_star_order1 is None  # it says so, with no number
        return
    assert res.success, res.message
    assert res.answered_by == res.method and res.attempts[-1].status is Status.OK
    tol = scenario.tolerances["W_over_R"]
    for key in ("W_over_R_order0", "W_over_R_order1", "r_wall_order1", "r_star_order1"):
        assert rel_error(getattr(res, key), getattr(ref, key)) <= tol, (key, getattr(res, key), getattr(ref, key))


@pytest.mark.parametrize("scenario", SIZING[:3], ids=lambda s: s.name)
def test_characteristics_meet_on_the_wall(scenario):
    """Re-trace both curves of the reference from its r*: they reach the wall at the same r_w."""
    ref = _ref(scenario)
    for order in (0, 1):
        down = trace_characteristic(ref.fields, ref.r_top, "downstream", order, _kind(scenario))
        up = trace_characteristic(ref.fields, getattr(ref, f"r_star_order{order}"), "upstream", order,
                                  _kind(scenario))
        assert down.r_wall == pytest.approx(up.r_wall, rel=1e-9)
        assert down.r_wall == pytest.approx(getattr(ref, f"r_wall_order{order}"), rel=1e-9)


def test_geometry_of_the_insert():
    ref = _ref(SIZING[0])
    h = ref.hopper
    s = math.sin(h.theta_w_rad)
    assert ref.R_order1 + ref.r_star_order1 * s == pytest.approx(h.a, rel=1e-15)
    assert ref.W_order1 == pytest.approx(2 * ref.r_star_order1 * s, rel=1e-15)
    assert ref.W_over_R_order1 == pytest.approx(2 * ref.r_star_order1 * s / (h.a - ref.r_star_order1 * s))
    assert insert_geometry(ref.r_star_order0, h.theta_w_rad, h.a)[2] == ref.W_over_R_order0
    assert 0 < ref.r_star_order1 < ref.r_wall_order1 < ref.r_top == h.r_top


def test_scale_a_is_only_a_length():
    """r*/a and W/R do not depend on a (docs/notation.md)."""
    scaled = [s for s in SIZING if s.name == "size_scaled_a"][0]
    base = Material(**scaled.material), Hopper(scaled.hopper["half_angle"])
    r1, r2 = size_insert(*base, method="shooting"), _ref(scaled)
    a = scaled.hopper["a"]
    assert r2.r_star_order1 / a == pytest.approx(r1.r_star_order1, rel=1e-9)
    assert r2.W_over_R_order1 == pytest.approx(r1.W_over_R_order1, rel=1e-9)
    assert r2.W_over_R_order0 == pytest.approx(r1.W_over_R_order0, rel=1e-9)


def test_correction_asks_for_larger_inserts_and_wr_falls_with_half_angle():
    """The paper's findings: W/R with correction is smaller; W/R decreases as θW increases."""
    for delta in (30, 40):
        refs = [_ref(s) for s in SIZING if s.name.startswith(f"fig47_delta{delta}_")]
        assert all(r.W_over_R_order1 < r.W_over_R_order0 for r in refs)
        assert np.all(np.diff([r.W_over_R_order0 for r in refs]) < 0)
        assert np.all(np.diff([r.W_over_R_order1 for r in refs]) < 0)


def test_velocity_characteristics_ask_for_bigger_inserts():
    s = [x for x in SIZING if x.name == "size_velocity"][0]
    assert _ref(s).W_over_R_order0 < size_insert(*s.build(), method="shooting").W_over_R_order0 / 2


@pytest.mark.parametrize("method", METHODS)
def test_order1_breakdown_keeps_order0_and_says_why(method):
    """Every method: BREAKDOWN with the order-0 size (equal to shooting's), never a corrected number."""
    s = [x for x in family("sizing") if x.expect == "order1_undefined"][0]
    ref = _ref(s)
    res = size_insert(*s.build(), method=method)
    assert res.status is Status.BREAKDOWN and ref.status is Status.BREAKDOWN
    assert res.r_star_order1 is None and res.W_over_R_order1 is None
    if method != "fast-only":  # the fast path alone reports the breakdown without an order-0 number
        assert rel_error(res.W_over_R_order0, ref.W_over_R_order0) <= 1e-8
        assert "admissible range" in res.message
    if method == "fast-only":  # check=True raises on any failed result, the same code for every method
        with pytest.raises(SolverError):
            size_insert(*s.build(), method=method, check=True)


@pytest.mark.parametrize("method", ["auto", "nlp", "shooting"])
def test_velocity_sizing_in_a_stagnant_zone_fails_explicitly(method):
    s = family("special")[1]
    res = size_insert(*s.build(), characteristics="velocity", method=method)
    assert res.status is Status.VELOCITY_SINGULAR and "velocity characteristics are undefined" in res.message
    assert res.as_dict()["W_over_R_order0"] is None


@pytest.mark.parametrize("method", ["auto", "shooting"])
def test_no_stress_solution(method):
    res = size_insert(*family("special")[2].build(), method=method)
    assert res.status is Status.NO_SOLUTION and res.answered_by == "shooting"


@pytest.mark.parametrize("method", ["auto", "nlp", "fast"])
def test_warm_start_from_neighbour(solvers, method):
    """A result seeds the next solve through its typed fields; the answer is the cold one's."""
    solver = solvers[("stress", method)]
    m, h = Material(40, mu=0.2), Hopper(30)
    first = solver.solve(m, h)
    second = solver.solve(Material(40, mu=0.21), h, initial_guess=first)
    cold = solver.solve(Material(40, mu=0.21), h)
    assert second.success and cold.success
    assert rel_error(second.W_over_R_order1, cold.W_over_R_order1) <= 1e-8


def test_warm_start_across_methods():
    m, h = Material(40, mu=0.2), Hopper(30)
    ref = size_insert(Material(40, mu=0.21), h, method="shooting")
    for seed_method in ("shooting", "nlp", "fast"):
        seed = size_insert(m, h, method=seed_method)
        for method in ("fast", "nlp"):
            res = size_insert(Material(40, mu=0.21), h, method=method, initial_guess=seed)
            assert res.success and rel_error(res.W_over_R_order1, ref.W_over_R_order1) <= 1e-8, (seed_method, method)


def test_bad_arguments():
    m, h = Material(40, mu=0.2), Hopper(30)
    with pytest.raises(ValueError, match="characteristics must be"):
        size_insert(m, h, characteristics="strain")
    with pytest.raises(ValueError, match="method must be"):
        size_insert(m, h, method="bisection")
    with pytest.raises(ValueError, match="initial_guess must be"):
        SizingSolver("stress").solve(m, h, initial_guess=1.0)
    with pytest.raises(ValueError, match="material must be"):
        SizingSolver("stress").solve(None, h)
    with pytest.raises(ValueError, match="hopper must be"):
        size_insert(m, "30")


def test_auto_answers_the_hard_case_through_the_ladder():
    """δ = 45°, μ = 0.2, θW = 40°: where the fast path's estimate rejects its answer, the next rungs
    answer, the trail says so, and the answer is the reference's."""
    m, h = Material(45, mu=0.2), Hopper(40)
    ref = size_insert(m, h, method="shooting")
    res = size_insert(m, h)
    assert res.success, res.message
    assert [a.method for a in res.attempts][-1] == res.answered_by
    assert rel_error(res.W_over_R_order1, ref.W_over_R_order1) <= 1e-8


def test_solve_time_excludes_building():
    res = size_insert(Material(40, wall_friction=23), Hopper(35))
    again = size_insert(Material(40, wall_friction=23), Hopper(35))
    assert again.build_time_s == 0.0 and again.solve_time_s > 0
    assert res.as_dict()["answered_by"] == res.answered_by and res.as_dict()["attempts"]


def test_fast_result_passes_the_independent_recheck():
    """Both curves, re-traced by CVODES through the shooting reference's stress fields from the fast
    path's r* and the insert's top, meet on the wall at the fast path's r_w."""
    import dataclasses

    from hoppercas.verification import recheck_sizing

    m, h = Material(40, mu=0.2), Hopper(30)
    res = size_insert(m, h, method="fast")
    stress = size_insert(m, h, method="shooting").fields
    ok, worst, message = recheck_sizing(dataclasses.replace(res, fields=stress))
    assert ok, message
    assert worst <= 1e-8


def test_every_method_starts_from_the_stage_s_own_guess():
    """One boundary-value guess per stage (model.stages.initial_guess): the fast path's shooting unknowns
    (ln σ⁰, w, z, ln r_up0, ln r_up1 at θ1) are its values at θ1."""
    import math

    import numpy as np

    from hoppercas.methods.fast import default_guess
    from hoppercas.model.parameters import parameter_vector
    from hoppercas.model.stages import initial_guess, sizing_stage_name, stage

    p = parameter_vector(Material(40, mu=0.3), Hopper(25, a=1.7))
    st = stage(sizing_stage_name("stress", 1, monolithic=True))
    values, free = initial_guess(st, [0.0], p)
    at = dict(zip(st.states[st.unknown], values[:, 0]))
    expected = [math.log(at["sigma0"]), at["w"], at["z"], at["ln_r_up0"], at["ln_r_up1"]]
    np.testing.assert_allclose(np.asarray(default_guess(p), dtype=float).ravel(), expected, rtol=1e-15)
    assert at["psi0"] == pytest.approx(-math.degrees(0) - Material(40, mu=0.3).psi_w_insert)
    assert free == pytest.approx(Hopper(25, a=1.7).r_top / math.e)


def test_each_ipopt_try_is_an_attempt_of_the_trail():
    """The NLP rung's tries are the ladder's steps (hoppercas.ladder.SIZING_NLP_STEPS): each one tried is
    in the trail with its own status, reason and time; the fast rung declines this design."""
    import dataclasses

    from hoppercas.ladder import LADDERS

    untimed = dataclasses.replace(LADDERS["nlp"], budget_s=None)
    res = size_insert(Material(30, wall_friction=29.2), Hopper(20), method=untimed)
    assert res.success and res.answered_by == "nlp", res.message
    assert [a.settings.rsplit(", ", 1)[-1] for a in res.attempts] == ["one NLP of both orders"]


def test_the_reference_tightens_its_tolerance_as_declared_steps(monkeypatch):
    """Where Newton stalls at CVODES' noise floor, the ladder runs the reference's next step (rtol tenfold
    tighter, to RTOL_TIGHTEST) and records it; any other failure ends the rung."""
    from types import SimpleNamespace

    from hoppercas.methods import shooting

    rtols = []

    def scripted(material, hopper, task, rtol):
        rtols.append(rtol)
        why = "order0 Newton did not converge (max |residual| = 1e-9)" if rtol > 2e-14 else "the stresses failed"
        return SimpleNamespace(success=False, status=Status.NOT_CONVERGED, message=why)

    monkeypatch.setattr(shooting, "solve_shooting", scripted)
    res = size_insert(Material(41, mu=0.2), Hopper(33), method="shooting")
    assert rtols == pytest.approx([1e-12, 1e-13, 1e-14]) and res.status is Status.NOT_CONVERGED
    assert [a.settings for a in res.attempts][1:] == [
        f"CVODES shooting, rtol = {r:g}, tightened: CVODES' noise above the boundary tolerance" for r in (1e-13, 1e-14)]
    rtols.clear()
    monkeypatch.setattr(shooting, "solve_shooting", lambda m, h, task, rtol: rtols.append(rtol) or SimpleNamespace(
        success=False, status=Status.NOT_CONVERGED, message="the stresses failed"))
    res = size_insert(Material(41, mu=0.2), Hopper(33), method="shooting")
    assert rtols == [1e-12] and len(res.attempts) == 1
