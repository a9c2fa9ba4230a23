"""Insert sizing: the one NLP against the shooting reference, geometry, scale invariance, failures."""

import math

import numpy as np
import pytest

import problems
from hoppercas import Hopper, Material, SolverError
from hoppercas.tasks.characteristics import trace_characteristic
from hoppercas.tasks.sizing import SizingSolver, insert_geometry, size_insert
from hoppercas.methods.ipopt import FieldSolver
from hoppercas.model.stages import sizing_stage_name
from hoppercas.methods.transcription import MultipleShooting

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
    from hoppercas.tasks.sizing import FAST_SIZING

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
def test_condensed_path_checks_itself():
    """CONDENSED_SIZING: accurate on a typical design; on the hard case its re-check rejects the
    coarse grid and the fallbacks answer (never a silently coarse number)."""
    from hoppercas.tasks.sizing import CONDENSED_SIZING

    solver = SizingSolver("stress", **CONDENSED_SIZING)
    typical = Material(40, mu=0.2), Hopper(30)
    res = solver.solve(*typical)
    assert res.success and "fallback" not in res.message
    assert res.W_over_R_order1 == pytest.approx(size_insert(*typical, method="shooting").W_over_R_order1, abs=1e-8)
    hard = Material(45, mu=0.2), Hopper(40)
    res = solver.solve(*hard)
    assert res.success and "fallback" in res.message
    assert res.W_over_R_order1 == pytest.approx(size_insert(*hard, method="shooting").W_over_R_order1, abs=1e-10)


def test_fast_path_answers_the_typical_case_and_hands_the_hard_one_on():
    """FAST_SIZING: block-by-block shooting answers the typical design; on the hard case (steep
    corrected curves) its estimates stay above the tolerance on both grids, and the condensed path
    with its fallback answers instead, as accurately."""
    from hoppercas.tasks.sizing import FAST_SIZING

    solver = SizingSolver("stress", **FAST_SIZING)
    settings = FAST_SIZING["fast_shooting"]
    typical = Material(40, mu=0.2), Hopper(30)
    res = solver.solve(*typical)
    fast = res.diagnostics["fast_shooting"]
    assert res.success and res.method == "fast-shooting" and fast["steps"] == settings.steps, res.message
    ref = size_insert(*typical, method="shooting")
    for order in (0, 1):
        err = abs(getattr(res, f"W_over_R_order{order}") - getattr(ref, f"W_over_R_order{order}"))
        # the claim: the returned (extrapolated) value is within the estimates (docs/sizing.md)
        bound = max(fast["error_estimate_W_over_R"][order], fast["curve_error_estimate"][order])
        assert err <= bound, (order, err, fast)
        assert abs(getattr(res, f"r_wall_order{order}") - getattr(ref, f"r_wall_order{order}")) <= 1e-9
    hard = Material(45, mu=0.2), Hopper(40)
    res = solver.solve(*hard)
    why = res.diagnostics["fast_shooting_rejected"]
    assert res.success and res.method == "nlp", res.message
    assert f"on {settings.steps} RK4 steps" in why and f"on {settings.refine_steps} RK4 steps" in why, why
    assert res.W_over_R_order1 == pytest.approx(size_insert(*hard, method="shooting").W_over_R_order1, abs=1e-9)


def test_fast_path_result_passes_the_independent_recheck():
    """Its fields and both curves, re-traced by CVODES, agree with the fast path's r* and r_w."""
    from hoppercas.tasks.sizing import FAST_SIZING
    from hoppercas.verification import recheck_sizing

    res = SizingSolver("stress", **FAST_SIZING).solve(Material(40, mu=0.2), Hopper(30))
    ok, worst, message = recheck_sizing(res)
    assert ok, message
    assert worst <= 1e-8


def test_fast_path_rejections_fall_back_and_say_why():
    """A rejected fast solve is never returned: the NLP answers, and diagnostics say what was rejected."""
    from dataclasses import replace

    from hoppercas.methods.fast import FixedStepShooting
    from hoppercas.tasks.sizing import CONDENSED_SIZING, FAST_SIZING

    design = Material(40, mu=0.2), Hopper(30)
    ref = size_insert(*design, method="shooting")
    # An estimate above the tolerance on both grids (16 and 32 steps, estimates about 1e-6 and 6e-8).
    strict = SizingSolver("stress", fast_shooting=FixedStepShooting(steps=16, refine_steps=32, tolerance=1e-9),
                          **CONDENSED_SIZING)
    res = strict.solve(*design)
    why = res.diagnostics["fast_shooting_rejected"]
    assert res.success and res.method == "nlp" and why.count("error estimate of W/R") == 2, why
    assert res.W_over_R_order1 == pytest.approx(ref.W_over_R_order1, abs=1e-8)
    # A start from which Newton cannot even integrate: no refinement is tried, the NLP answers.
    solver = SizingSolver("stress", **FAST_SIZING)
    good = solver.solve(*design)
    broken = replace(good, diagnostics={"fast_shooting": {"unknowns": np.full(5, np.nan)}})
    res = solver.solve(*design, initial_guess=broken)
    assert res.success and res.method == "nlp"
    assert res.diagnostics["fast_shooting_rejected"] == "not finite (an integration ran into a singularity)"
    assert res.W_over_R_order1 == pytest.approx(ref.W_over_R_order1, abs=1e-8)


def test_fast_path_continues_in_friction_where_the_cold_newton_fails(fast_solver):
    """delta 40, mu 0.5, theta_W 15: Newton does not converge from the boundary-value guess; the
    solutions at 0, 1/4, 1/2, 3/4 of the friction lead it there (answered on the refined grid, within
    its estimates). A curve leaving its admissible range is not retried that way."""
    from hoppercas.tasks.sizing import FRICTION_CONTINUATION

    assert FRICTION_CONTINUATION == (0.0, 0.25, 0.5, 0.75)
    scenario = [s for s in GRID if s.name == "grid_delta40_mu0.5_tw15"][0]
    res = fast_solver.solve(*scenario.build())
    assert res.method == "fast-shooting" and "Newton did not converge" in res.message
    assert "continued in friction" in res.message
    ref = _ref(scenario)
    fast = res.diagnostics["fast_shooting"]
    bound = np.maximum(fast["error_estimate_W_over_R"], fast["curve_error_estimate"])
    for order in (0, 1):
        assert abs(getattr(res, f"W_over_R_order{order}") - getattr(ref, f"W_over_R_order{order}")) <= bound[order]
    breakdown = [x for x in problems.family("sizing") if x.expect == "order1_undefined"][0]
    why = fast_solver.solve(*breakdown.build()).diagnostics["fast_shooting_rejected"]
    assert why.startswith("a characteristic leaves its admissible range") and "continued" not in why


def test_fast_path_warm_start_from_either_path_needs_fewer_iterations():
    from hoppercas.tasks.sizing import CONDENSED_SIZING, FAST_SIZING

    solver = SizingSolver("stress", **FAST_SIZING)
    cold = solver.solve(Material(40, mu=0.2), Hopper(30)).diagnostics["fast_shooting"]["iterations"]
    for neighbour in (solver.solve(Material(40, mu=0.21), Hopper(30)),
                      SizingSolver("stress", **CONDENSED_SIZING).solve(Material(40, mu=0.21), Hopper(30))):
        warm = solver.solve(Material(40, mu=0.2), Hopper(30), initial_guess=neighbour)
        its = warm.diagnostics["fast_shooting"]["iterations"]
        assert warm.success and its["fine order0"] < cold["fine order0"] and its["fine sizing_stress"] <= 3, its


def test_fast_path_velocity_characteristics():
    """Velocity characteristics: answered by the fast path on a typical design; in a stagnant zone
    (|psi0| >= 45 deg) it is rejected and the NLP path's explanation is returned."""
    from hoppercas.tasks.sizing import FAST_SIZING

    solver = SizingSolver("velocity", **FAST_SIZING)
    design = Material(40, mu=0.2), Hopper(30)
    res = solver.solve(*design)
    ref = size_insert(*design, characteristics="velocity", method="shooting")
    assert res.success and res.method == "fast-shooting", res.message
    assert res.W_over_R_order1 == pytest.approx(ref.W_over_R_order1, abs=1e-8)
    stagnant = solver.solve(*problems.family("special")[1].build())
    assert stagnant.status == 3 and "velocity characteristics are undefined" in stagnant.message
    assert stagnant.diagnostics["fast_shooting_rejected"]  # (4.4) is singular there: Newton fails


GRID = problems.family("design_grid")


@pytest.fixture(scope="module")
def fast_solver():
    from hoppercas.tasks.sizing import FAST_SIZING

    return SizingSolver("stress", **FAST_SIZING)


@pytest.fixture(scope="module")
def condensed_solver():
    from hoppercas.tasks.sizing import CONDENSED_SIZING

    return SizingSolver("stress", **CONDENSED_SIZING)


@pytest.mark.parametrize("scenario", GRID, ids=lambda s: s.name)
def test_fast_path_meets_its_accuracy_claim_across_the_design_grid(fast_solver, scenario):
    """FAST_SIZING (sizing.py): what the fast path accepts is within its error estimates (of W/R and
    of the curves) of shooting, and they are within its tolerance; what it rejects, the condensed
    path answers (within 1e-8)."""
    res = fast_solver.solve(*scenario.build())
    ref = _ref(scenario)
    assert res.status == ref.status, (res.message, ref.message)
    orders = (0, 1) if ref.success else (0,)
    errors = [abs(getattr(res, f"W_over_R_order{o}") - getattr(ref, f"W_over_R_order{o}")) for o in orders]
    if res.method == "fast-shooting":
        fast = res.diagnostics["fast_shooting"]
        bound = np.maximum(fast["error_estimate_W_over_R"], fast["curve_error_estimate"])
        assert max(bound) <= fast_solver.fast_shooting.tolerance
        assert all(e <= max(bound[o], 1e-11) for e, o in zip(errors, orders)), (errors, bound)
    else:
        assert "fast_shooting_rejected" in res.diagnostics
        assert max(errors) <= 1e-8


def test_design_grid_exercises_every_outcome_of_the_fast_path(fast_solver):
    """Over the sizing designs of problems/ (cold), docs/sizing.md's counts: answered on the first grid,
    on the refined one, or handed to the condensed path (so the accuracy test above covers all three)."""
    from collections import Counter

    settings = fast_solver.fast_shooting
    designs = [s for name in ("sizing", "design_grid") for s in problems.family(name) if "size" in s.tasks]
    outcomes = Counter()
    for scenario in designs:
        res = fast_solver.solve(*scenario.build())
        outcomes[res.diagnostics["fast_shooting"]["steps"] if res.method == "fast-shooting" else "handed on"] += 1
    assert outcomes == {settings.steps: 18, settings.refine_steps: 11, "handed on": 10}, outcomes


@pytest.mark.slow
@pytest.mark.parametrize("scenario", GRID, ids=lambda s: s.name)
def test_condensed_path_meets_its_accuracy_claim_across_the_design_grid(condensed_solver, scenario):
    """CONDENSED_SIZING (sizing.py): what its own error estimate accepts is within 2x the estimate
    (above a 1e-10 floor) and 4e-9 of shooting; what it rejects, or where Newton fails, the fallback
    answers (within 1e-8)."""
    from hoppercas.tasks.sizing import CONDENSED_SIZING

    res = condensed_solver.solve(*scenario.build())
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
        assert estimate <= CONDENSED_SIZING["recheck_tolerance"]
        assert max(errors) <= 2 * max(estimate, 1e-10) and max(errors) <= 4e-9, (errors, estimate)


@pytest.mark.slow
def test_condensed_path_refines_a_high_friction_design(condensed_solver):
    """The README's design (delta 40, phi 23, theta_W 35): rejected on 20x8, answered on the refined grid."""
    scenario = [s for s in problems.family("delta40") if s.name == "delta40_phi23"][0]
    res = condensed_solver.solve(*scenario.build())
    sol = res.diagnostics["field_solution"]
    assert res.success and "refined grid" in res.message and "fallback" not in sol.diagnostics
    assert "reaches 6.6" in sol.diagnostics["refined"]["reason"]  # the first grid's estimate, docs/sizing.md
    ref = size_insert(*scenario.build(), method="shooting")
    for order in (0, 1):
        assert abs(getattr(res, f"W_over_R_order{order}") - getattr(ref, f"W_over_R_order{order}")) <= 4e-9


def test_readme_fast_path_example(fast_solver):
    """The README's fast-path snippet: the values it shows, and that they are shooting's to 1e-8."""
    res = fast_solver.solve(Material(40, mu=0.2), Hopper(30))
    assert res.method == "fast-shooting" and res.W_over_R_order1 == pytest.approx(0.9167762691513206, abs=1e-12)
    assert res.message.endswith("fast path: 80 RK4 steps, Richardson-extrapolated, estimated W/R error 6.4e-09")
    nxt = fast_solver.solve(Material(40, mu=0.21), Hopper(30), initial_guess=res)
    assert nxt.W_over_R_order1 == pytest.approx(0.9071633567485203, abs=1e-12)
    for r, mu in ((res, 0.2), (nxt, 0.21)):
        assert r.W_over_R_order1 == pytest.approx(size_insert(Material(40, mu=mu), Hopper(30),
                                                              method="shooting").W_over_R_order1, abs=1e-8)
