"""IPOPT multiple-shooting solves against the shooting reference, reuse, warm starts, honest failures."""

import numpy as np
import pytest

import problems
from hoppercas import Hopper, Material, SolverError
from hoppercas.methods.ipopt import DEFAULT_TRANSCRIPTION, FieldSolver, solve_nlp
from hoppercas.methods.transcription import MultipleShooting

FIELD_TOLERANCE = 1e-8  # issue: default settings agree with shooting to <= 1e-8 on the output grid
CONVERGED = [s for s in problems.all_scenarios() if s.expect == "converged" and "fields" in s.tasks]


@pytest.fixture(scope="module")
def staged():
    return FieldSolver("velocity")


def _grid(h):
    return np.linspace(-h.half_angle, h.half_angle, 41)


@pytest.mark.parametrize("scenario", CONVERGED, ids=lambda s: s.name)
def test_default_settings_match_shooting(staged, scenario):
    m, h = scenario.build()
    sol = staged.solve(m, h)
    ref = problems.reference(scenario)
    assert sol.success, sol.message
    assert sol.method == "nlp" and sol.stages == ("order0", "order1", "velocity")
    err = np.abs(sol.state(_grid(h)) - ref.state(_grid(h)))
    assert err.max() <= min(FIELD_TOLERANCE, scenario.tolerances["fields"]), dict(zip(sol.state_names, err.max(1)))
    assert sol.max_bc_residual <= 1e-10
    assert all(v <= 1e-9 for v in sol.diagnostics["max_violation"].values())


def test_output_grid_lies_on_dense_nodes():
    """The 41-point output grid coincides with dense-output points, so no interpolation error enters."""
    assert (DEFAULT_TRANSCRIPTION.N * DEFAULT_TRANSCRIPTION.substeps) % 40 == 0


def test_monolithic_matches_staged(staged):
    scenario = problems.family("delta40")[2]
    m, h = scenario.build()
    mono = FieldSolver("velocity", monolithic=True).solve(m, h)
    assert mono.success, mono.message
    assert mono.stages == ("order0", "order1", "velocity")
    np.testing.assert_allclose(mono.state(_grid(h)), staged.solve(m, h).state(_grid(h)), atol=1e-10)


def test_stress_task_builds_no_velocity_nlp():
    solver = FieldSolver("order1", MultipleShooting(N=6, substeps=2))
    assert set(solver._built) == {"order0", "order1"}
    sol = solver.solve(Material(30, mu=0.2), Hopper(40))
    assert sol.success and not sol.has("v_r0")


def test_one_solver_serves_a_sweep_and_warm_starts_cut_iterations():
    solver = FieldSolver("order0")
    cold = [solver.solve(Material(30, mu=mu), Hopper(40)) for mu in (0.20, 0.21)]
    warm = solver.solve(Material(30, mu=0.21), Hopper(40), initial_guess=cold[0])
    assert all(s.success for s in cold + [warm])
    assert warm.diagnostics["iterations"]["order0"] < cold[1].diagnostics["iterations"]["order0"]
    np.testing.assert_allclose(warm.states, cold[1].states, atol=1e-10)


@pytest.mark.slow
def test_convergence_order_rk4():
    """As N grows the NLP fields converge to shooting at RK4's order 4 (fitted slope)."""
    scenario = problems.family("fig41")[2]
    m, h = scenario.build()
    ref = problems.reference(scenario)
    Ns = (5, 10, 20)
    errors = []
    for N in Ns:
        # the discretisation itself is measured: no re-check, no fallback
        sol = FieldSolver("order1", MultipleShooting(N=N, substeps=1), recheck_tolerance=None,
                          fallback=None).solve(m, h)
        assert sol.success, sol.message
        th = np.degrees(sol.theta)
        errors.append(np.max(np.abs(sol.states - ref.state(th, sol.state_names))))
    slope = np.polyfit(np.log(Ns), np.log(errors), 1)[0]
    assert -4.5 < slope < -3.5, (errors, slope)


def test_coarse_grid_is_rejected_by_the_recheck_then_the_fallback_answers():
    scenario = problems.family("fig41")[3]
    m, h = scenario.build()
    ref = problems.reference(scenario)
    plain = FieldSolver("order1", MultipleShooting(N=4, substeps=1), fallback=None).solve(m, h)
    assert plain.status == 4 and "too coarse" in plain.message
    assert plain.diagnostics["recheck_defect"]["order0"] > 1e-8
    rescued = FieldSolver("order1", MultipleShooting(N=4, substeps=1)).solve(m, h)
    assert rescued.success and "fallback" in rescued.message
    assert np.max(np.abs(rescued.states - ref.state(np.degrees(rescued.theta), rescued.state_names))) <= 1e-8


def test_cvodes_transcription_is_accurate_at_coarse_N():
    scenario = problems.family("fig41")[3]
    m, h = scenario.build()
    sol = FieldSolver("order1", MultipleShooting(N=4, integrator="cvodes", substeps=1)).solve(m, h)
    ref = problems.reference(scenario)
    assert sol.success, sol.message
    assert np.max(np.abs(sol.states - ref.state(np.degrees(sol.theta), sol.state_names))) <= 1e-8


def test_failure_is_explicit_and_keeps_the_last_iterate():
    solver = FieldSolver("order0", MultipleShooting(N=8, substeps=2), ipopt_options={"max_iter": 1})
    m, h = Material(40, wall_friction=23), Hopper(35)
    sol = solver.solve(m, h)
    assert not sol.success and sol.status == 1
    assert "re-check" in sol.message and "IPOPT returned" in sol.message
    assert sol.stages == ()
    assert sol.diagnostics["last_iterate"]["states"].shape[0] == 2
    with pytest.raises(SolverError) as info:
        solver.solve(m, h, check=True)
    assert info.value.result is not None and not info.value.result.success


def test_stagnant_case_returns_stresses_and_says_why():
    scenario = problems.family("special")[1]
    sol = solve_nlp(*scenario.build())
    assert sol.status == 3 and "singular" in sol.message
    assert sol.stages == ("order0", "order1")
    ref = problems.reference(scenario, "order1")
    h = scenario.build()[1]
    assert np.max(np.abs(sol.state(_grid(h)) - ref.state(_grid(h)))) <= 1e-7


def test_no_solution_fails_explicitly_and_says_none_exists():
    sol = solve_nlp(*problems.family("special")[2].build(), "order0")
    assert not sol.success and sol.stages == () and sol.status == 2
    assert "no order-0 solution" in sol.message and "NLP did not converge" in sol.message


def test_nlp_failure_where_a_solution_exists_says_so():
    solver = FieldSolver("order0", MultipleShooting(N=8, substeps=2), ipopt_options={"max_iter": 2})
    sol = solver.solve(Material(40, wall_friction=28), Hopper(35))
    assert sol.status == 1 and "does exist" in sol.message and "initial_guess" in sol.message


def test_bad_arguments():
    with pytest.raises(ValueError, match="task must be one of"):
        FieldSolver("stress")
    with pytest.raises(ValueError, match="monolithic"):
        FieldSolver("order1", monolithic=True)
    with pytest.raises(ValueError, match="transcription must be"):
        FieldSolver("order0", transcription="rk4")
    solver = FieldSolver("order0", MultipleShooting(N=4, substeps=1))
    with pytest.raises(ValueError, match="initial_guess must be"):
        solver.solve(Material(30, mu=0.1), Hopper(40), initial_guess=np.zeros(3))
