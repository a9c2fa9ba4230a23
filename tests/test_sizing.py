"""Insert sizing: the one NLP against the shooting reference, geometry, scale invariance, failures."""

import math

import numpy as np
import pytest

import problems
from hoppercas import Hopper, Material, SolverError
from hoppercas.characteristics import trace_characteristic
from hoppercas.sizing import SizingSolver, insert_geometry, size_insert
from hoppercas.solve import FieldSolver
from hoppercas.stages import sizing_stage_name
from hoppercas.transcription import MultipleShooting

SIZING = [s for s in problems.family("sizing") if s.expect == "converged"]


def _kind(scenario):
    return "velocity" if "size_velocity" in scenario.tasks else "stress"


def _ref(scenario):
    return problems.reference(scenario, "size_velocity" if _kind(scenario) == "velocity" else "size")


@pytest.fixture(scope="module")
def solvers():
    return {"stress": SizingSolver("stress"), "velocity": SizingSolver("velocity")}


@pytest.mark.parametrize("scenario", SIZING, ids=lambda s: s.name)
def test_nlp_matches_shooting(solvers, scenario):
    ref = _ref(scenario)
    assert ref.success, ref.message
    res = solvers[_kind(scenario)].solve(*scenario.build())
    assert res.success, res.message
    assert res.method == "nlp" and ref.method == "shooting"
    tol = scenario.tolerances["W_over_R"]
    assert res.W_over_R_order0 == pytest.approx(ref.W_over_R_order0, abs=tol)
    assert res.W_over_R_order1 == pytest.approx(ref.W_over_R_order1, abs=tol)
    assert res.r_wall_order1 == pytest.approx(ref.r_wall_order1, abs=tol)


@pytest.mark.parametrize("scenario", SIZING[:3], ids=lambda s: s.name)
def test_characteristics_meet_on_the_wall(scenario):
    """Re-trace both curves of the reference from its r*: they reach the wall at the same r_w."""
    ref = _ref(scenario)
    fields = ref.diagnostics["field_solution"]
    for order in (0, 1):
        down = trace_characteristic(fields, ref.r_top, "downstream", order, _kind(scenario))
        up = trace_characteristic(fields, getattr(ref, f"r_star_order{order}"), "upstream", order, _kind(scenario))
        assert down.r_wall == pytest.approx(up.r_wall, abs=1e-9)
        assert down.r_wall == pytest.approx(getattr(ref, f"r_wall_order{order}"), abs=1e-9)


def test_geometry_of_the_insert():
    ref = _ref(SIZING[0])
    h = ref.hopper
    s = math.sin(h.theta_w_rad)
    assert ref.R_order1 + ref.r_star_order1 * s == pytest.approx(h.a, abs=1e-15)
    assert ref.W_order1 == pytest.approx(2 * ref.r_star_order1 * s, abs=1e-15)
    assert ref.W_over_R_order1 == pytest.approx(2 * ref.r_star_order1 * s / (h.a - ref.r_star_order1 * s))
    assert insert_geometry(ref.r_star_order0, h.theta_w_rad, h.a)[2] == ref.W_over_R_order0
    assert 0 < ref.r_star_order1 < ref.r_wall_order1 < ref.r_top


def test_scale_a_is_only_a_length():
    """r*/a and W/R do not depend on a (NOTES)."""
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
        fam = [s for s in SIZING if s.name.startswith(f"fig47_delta{delta}_")]
        refs = [_ref(s) for s in fam]
        assert all(r.W_over_R_order1 < r.W_over_R_order0 for r in refs)
        assert np.all(np.diff([r.W_over_R_order0 for r in refs]) < 0)
        assert np.all(np.diff([r.W_over_R_order1 for r in refs]) < 0)


def test_velocity_characteristics_ask_for_bigger_inserts():
    s = [x for x in SIZING if x.name == "size_velocity"][0]
    stress = size_insert(*s.build(), method="shooting")
    velocity = _ref(s)
    assert velocity.W_over_R_order0 < stress.W_over_R_order0 / 2


@pytest.mark.parametrize("method", ["shooting", "nlp", "fast"])
def test_order1_breakdown_keeps_order0_and_says_why(solvers, method):
    from hoppercas.sizing import FAST_SIZING

    s = [x for x in problems.family("sizing") if x.expect == "order1_undefined"][0]
    if method == "shooting":
        res = _ref(s)
    else:  # the fast path evaluates the margins inside its compiled dense output
        res = (SizingSolver("stress", **FAST_SIZING) if method == "fast" else solvers["stress"]).solve(*s.build())
        method = "nlp"
    assert res.status == 3 and not res.success
    assert res.r_star_order1 is None and res.W_over_R_order1 is None
    assert res.r_star_order0 is not None
    assert "order 0 found" in res.message
    if method == "shooting":
        assert "admissible range" in res.message
    assert res.W_over_R_order0 == pytest.approx(_ref(s).W_over_R_order0, abs=1e-8)
    with pytest.raises(SolverError):
        size_insert(*s.build(), method=method, check=True)


def test_velocity_sizing_in_a_stagnant_zone_fails_explicitly():
    s = problems.family("special")[1]
    for method in ("shooting", "nlp"):
        res = size_insert(*s.build(), characteristics="velocity", method=method)
        assert res.status == 3 and "velocity characteristics are undefined" in res.message
        assert res.as_dict()["W_over_R_order0"] is None


def test_no_stress_solution():
    res = size_insert(*problems.family("special")[2].build(), method="shooting")
    assert res.status == 2 and "no order-0 solution" in res.message


def test_warm_start_from_neighbour(solvers):
    m, h = Material(40, mu=0.2), Hopper(30)
    first = solvers["stress"].solve(m, h)
    second = solvers["stress"].solve(Material(40, mu=0.21), h, initial_guess=first)
    cold = solvers["stress"].solve(Material(40, mu=0.21), h)
    assert second.W_over_R_order1 == pytest.approx(cold.W_over_R_order1, abs=1e-10)
    it = second.diagnostics["nlp"]["iterations"]
    assert sum(it.values()) < sum(cold.diagnostics["nlp"]["iterations"].values())


def test_bad_arguments():
    m, h = Material(40, mu=0.2), Hopper(30)
    with pytest.raises(ValueError, match="characteristics must be"):
        size_insert(m, h, characteristics="strain")
    with pytest.raises(ValueError, match="method must be"):
        size_insert(m, h, method="bisection")
    with pytest.raises(ValueError, match="initial_guess must be"):
        SizingSolver("stress").solve(m, h, initial_guess=1.0)


@pytest.mark.slow
def test_near_breakdown_accuracy_as_documented():
    """docs/sizing.md: δ = 45°, μ = 0.2, θW = 40° is the worst case for the RK4 default.

    The default's independent re-check rejects it (interval defects > 1e-8) and the CVODES
    fallback answers to 1e-10; without a fallback the failure is explicit.
    """
    m, h = Material(45, mu=0.2), Hopper(40)
    ref = size_insert(m, h, method="shooting")
    res = SizingSolver("stress").solve(m, h)
    assert res.success and "fallback" in res.message
    assert res.diagnostics["nlp"]["fallback"]["reason"].count("re-check failed") == 1
    assert abs(res.W_over_R_order1 - ref.W_over_R_order1) <= 1e-10
    no_fallback = FieldSolver(sizing_stage_name("stress"), fallback=None).solve(m, h)
    assert no_fallback.status == 4 and "too coarse" in no_fallback.message
    assert no_fallback.stages == ()
    fine = SizingSolver("stress", MultipleShooting(N=60, substeps=8)).solve(m, h)
    assert fine.success
    assert abs(fine.W_over_R_order1 - ref.W_over_R_order1) <= 1e-8


@pytest.mark.slow
def test_fast_path_checks_itself():
    """FAST_SIZING: accurate on a typical design; on the hard case its step-doubling re-check rejects
    the coarse grid and the fallbacks answer (never a silently coarse number)."""
    from hoppercas.sizing import FAST_SIZING

    solver = SizingSolver("stress", **FAST_SIZING)
    typical = Material(40, mu=0.2), Hopper(30)
    res = solver.solve(*typical)
    assert res.success and "fallback" not in res.message
    assert res.W_over_R_order1 == pytest.approx(size_insert(*typical, method="shooting").W_over_R_order1, abs=1e-8)
    hard = Material(45, mu=0.2), Hopper(40)
    res = solver.solve(*hard)
    assert res.success and "fallback" in res.message
    assert res.W_over_R_order1 == pytest.approx(size_insert(*hard, method="shooting").W_over_R_order1, abs=1e-10)


GRID = problems.family("design_grid")


@pytest.fixture(scope="module")
def fast_solver():
    from hoppercas.sizing import FAST_SIZING

    return SizingSolver("stress", **FAST_SIZING)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", GRID, ids=lambda s: s.name)
def test_fast_path_meets_its_accuracy_claim_across_the_design_grid(fast_solver, scenario):
    """FAST_SIZING (sizing.py): what its own error estimate accepts is within 2x the estimate (above a
    1e-10 floor) and 4e-9 of shooting; what it rejects, or where Newton fails, the fallback answers
    (within 1e-8)."""
    from hoppercas.sizing import FAST_SIZING

    res = fast_solver.solve(*scenario.build())
    ref = _ref(scenario)
    assert res.status == ref.status, (res.message, ref.message)
    sol = res.diagnostics["field_solution"]
    fell_back = "fallback" in sol.diagnostics
    orders = (0, 1) if ref.success else (0,)
    errors = [abs(getattr(res, f"W_over_R_order{o}") - getattr(ref, f"W_over_R_order{o}")) for o in orders]
    if fell_back or not ref.success:
        assert max(errors) <= 1e-8
    else:
        estimate = sol.diagnostics["recheck_defect"][sol.stages[0]]
        assert estimate <= FAST_SIZING["recheck_tolerance"]
        assert max(errors) <= 2 * max(estimate, 1e-10) and max(errors) <= 4e-9, (errors, estimate)


@pytest.mark.slow
def test_fast_path_refines_a_high_friction_design(fast_solver):
    """The README's design (delta 40, phi 23, theta_W 35): rejected on 20x8, answered on the refined grid."""
    scenario = [s for s in problems.family("delta40") if s.name == "delta40_phi23"][0]
    res = fast_solver.solve(*scenario.build())
    sol = res.diagnostics["field_solution"]
    assert res.success and "refined grid" in res.message and "fallback" not in sol.diagnostics
    assert "reaches 6.6" in sol.diagnostics["refined"]["reason"]  # the first grid's estimate, docs/sizing.md
    ref = size_insert(*scenario.build(), method="shooting")
    for order in (0, 1):
        assert abs(getattr(res, f"W_over_R_order{order}") - getattr(ref, f"W_over_R_order{order}")) <= 4e-9
