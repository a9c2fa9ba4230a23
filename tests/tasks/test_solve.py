"""The fields: IPOPT multiple shooting against the shooting reference, the fields ladder, reuse,
warm starts, honest failures.  Field tolerances are relative to max(1, |x|) (docs/tolerances.md)."""

import numpy as np
import pytest

from hoppercas import Hopper, Material, SolverError, Status, solve
from hoppercas import testing as problems
from hoppercas.ladder import METHODS
from hoppercas.methods.ipopt import DEFAULT_TRANSCRIPTION, FieldSolver, IpoptNLP, NLPWarmStart
from hoppercas.methods.transcription import MultipleShooting

FIELD_TOLERANCE = 1e-8
CONVERGED = [s for s in problems.all_scenarios() if s.expect == "converged" and "fields" in s.tasks]


@pytest.fixture(scope="module")
def staged():
    return FieldSolver("velocity")


def _grid(h):
    return np.linspace(-h.half_angle, h.half_angle, 41)


def _field_error(sol, ref, h):
    """Largest |x − x_ref| / max(1, |x_ref|) over the output grid, per state."""
    a, b = sol.state(_grid(h)), ref.state(_grid(h), sol.state_names)
    return (np.abs(a - b) / np.maximum(1.0, np.abs(b))).max(axis=1)


@pytest.mark.parametrize("scenario", CONVERGED, ids=lambda s: s.name)
def test_nlp_method_matches_shooting(scenario):
    """IPOPT alone (with the ladder's friction continuation where a cold start fails)."""
    m, h = scenario.build()
    sol = solve(m, h, method="nlp")
    ref = problems.reference(scenario)
    assert sol.success, sol.message
    assert sol.method == "nlp" and sol.stages == ("order0", "order1", "velocity")
    err = _field_error(sol, ref, h)
    assert err.max() <= min(FIELD_TOLERANCE, scenario.tolerances["fields"]), dict(zip(sol.state_names, err))
    assert sol.max_bc_residual <= 1e-10


@pytest.mark.parametrize("method", ["auto", "nlp", "shooting"])
def test_every_method_of_the_ladder_matches_shooting(method):
    scenario = problems.family("delta40")[2]
    m, h = scenario.build()
    sol = solve(m, h, method=method)
    assert sol.success and sol.answered_by == sol.method and sol.attempts, sol.message
    assert _field_error(sol, problems.reference(scenario), h).max() <= FIELD_TOLERANCE


def test_fast_is_refused_for_fields():
    with pytest.raises(ValueError, match="sizing only"):
        solve(Material(40, mu=0.2), Hopper(30), method="fast")
    assert "fast" in METHODS


def test_output_grid_lies_on_dense_nodes():
    """The 41-point output grid coincides with dense-output points, so no interpolation error enters."""
    assert (DEFAULT_TRANSCRIPTION.N * DEFAULT_TRANSCRIPTION.substeps) % 40 == 0


def test_monolithic_matches_staged(staged):
    scenario = problems.family("delta40")[2]
    m, h = scenario.build()
    mono = FieldSolver("velocity", monolithic=True).solve(m, h)
    assert mono.success, mono.message
    assert mono.stages == ("order0", "order1", "velocity")
    np.testing.assert_allclose(mono.state(_grid(h)), staged.solve(m, h).state(_grid(h)), rtol=1e-9, atol=1e-10)


def test_stress_task_builds_no_velocity_nlp():
    solver = FieldSolver("order1", IpoptNLP(MultipleShooting(N=6, substeps=2), recheck=False))
    assert solver.chain == ("order0", "order1")
    sol = solver.solve(Material(30, mu=0.2), Hopper(40))
    assert sol.success and not sol.has("v_r0")


def test_one_solver_serves_a_sweep_and_typed_warm_starts_cut_iterations():
    solver = FieldSolver("order0")
    cold = [solver.solve(Material(30, mu=mu), Hopper(40)) for mu in (0.20, 0.21)]
    warm = solver.solve(Material(30, mu=0.21), Hopper(40), initial_guess=cold[0])
    assert all(s.success for s in cold + [warm])
    assert isinstance(cold[0].warm_start, NLPWarmStart)
    assert warm.iterations["order0"] < cold[1].iterations["order0"]
    np.testing.assert_allclose(warm.states, cold[1].states, rtol=1e-9, atol=1e-10)


def test_a_shooting_solution_seeds_the_nlp():
    m, h = Material(40, wall_friction=23), Hopper(35)
    seed = solve(m, h, "order1", method="shooting")
    sol = FieldSolver("order1").solve(m, h, initial_guess=seed)
    assert sol.success and sol.iterations["order0"] <= 5


@pytest.mark.slow
def test_convergence_order_rk4():
    """As N grows the NLP fields converge to shooting at RK4's order 4 (fitted slope)."""
    scenario = problems.family("fig41")[2]
    m, h = scenario.build()
    ref = problems.reference(scenario)
    Ns = (5, 10, 20)
    errors = []
    for N in Ns:
        # the discretisation itself is measured: no re-check
        sol = FieldSolver("order1", IpoptNLP(MultipleShooting(N=N, substeps=1), recheck=False)).solve(m, h)
        assert sol.success, sol.message
        th = np.degrees(sol.theta)
        errors.append(np.max(np.abs(sol.states - ref.state(th, sol.state_names))))
    slope = np.polyfit(np.log(Ns), np.log(errors), 1)[0]
    assert -4.5 < slope < -3.5, (errors, slope)


def test_coarse_grid_is_rejected_by_the_recheck_then_the_ladder_answers():
    scenario = problems.family("fig41")[3]
    m, h = scenario.build()
    ref = problems.reference(scenario)
    plain = FieldSolver("order1", IpoptNLP(MultipleShooting(N=4, substeps=1))).solve(m, h)
    assert plain.status is Status.RECHECK_FAILED and "too coarse" in plain.message
    assert plain.recheck_defect["order0"] > 1e-8
    assert plain.last_iterate is not None and plain.last_iterate.has("sigma0")
    from hoppercas.ladder import Ladder, Rung
    from hoppercas.methods.ipopt import CVODES_TRANSCRIPTION

    ladder = Ladder((Rung("nlp", IpoptNLP(MultipleShooting(N=4, substeps=1))), Rung("nlp", IpoptNLP(CVODES_TRANSCRIPTION))))
    rescued = solve(m, h, "order1", method=ladder)
    assert rescued.success and [a.status for a in rescued.attempts] == [Status.RECHECK_FAILED, Status.OK]
    assert _field_error(rescued, ref, h).max() <= FIELD_TOLERANCE


def test_cvodes_transcription_is_accurate_at_coarse_N():
    scenario = problems.family("fig41")[3]
    m, h = scenario.build()
    sol = FieldSolver("order1", IpoptNLP(MultipleShooting(N=4, integrator="cvodes", substeps=1))).solve(m, h)
    assert sol.success, sol.message
    ref = problems.reference(scenario).state(np.degrees(sol.theta), sol.state_names)  # at the 5 nodes
    assert np.max(np.abs(sol.states - ref) / np.maximum(1.0, np.abs(ref))) <= FIELD_TOLERANCE


def test_failure_is_explicit_and_keeps_the_last_iterate():
    solver = FieldSolver("order0", IpoptNLP(MultipleShooting(N=8, substeps=2), max_iter=1))
    m, h = Material(40, wall_friction=23), Hopper(35)
    sol = solver.solve(m, h)
    assert not sol.success and sol.status is Status.NOT_CONVERGED
    assert "re-check" in sol.message and "IPOPT returned" in sol.message
    assert sol.stages == ()
    assert sol.last_iterate.states.shape[0] == 2
    with pytest.raises(SolverError) as info:
        solve(m, h, "order0", method=_one_rung(solver.options), check=True)
    assert info.value.result is not None and not info.value.result.success


def _one_rung(options):
    from hoppercas.ladder import Ladder, Rung

    return Ladder((Rung("nlp", options),))


@pytest.mark.parametrize("method", ["auto", "nlp", "shooting"])
def test_stagnant_case_returns_stresses_and_says_why(method):
    scenario = problems.family("special")[1]
    sol = solve(*scenario.build(), method=method)
    assert sol.status is Status.VELOCITY_SINGULAR and "singular" in sol.message
    assert sol.stages == ("order0", "order1")
    h = scenario.build()[1]
    assert _field_error(sol, problems.reference(scenario, "order1"), h).max() <= 1e-7


@pytest.mark.parametrize("method", ["auto", "nlp", "shooting"])
def test_no_solution_is_the_same_verdict_from_the_ladder(method):
    sol = solve(*problems.family("special")[2].build(), "order0", method=method)
    assert not sol.success and sol.stages == () and sol.status is Status.NO_SOLUTION
    assert "no order-0 solution" in sol.message and sol.answered_by == "shooting"


def test_nlp_hands_non_existence_to_the_reference():
    """IPOPT cannot prove non-existence (it says it did not converge); method="nlp" ends with the
    reference, which does: the same verdict as every other method."""
    sol = solve(*problems.family("special")[2].build(), "order0", method="nlp")
    assert sol.status is Status.NO_SOLUTION and sol.answered_by == "shooting"
    assert [(a.method, a.status) for a in sol.attempts][0] == ("nlp", Status.NOT_CONVERGED)


def test_bad_arguments():
    with pytest.raises(ValueError, match="task must be one of"):
        FieldSolver("stress")
    with pytest.raises(ValueError, match="monolithic"):
        FieldSolver("order1", monolithic=True)
    with pytest.raises(ValueError, match="transcription must be"):
        IpoptNLP(transcription="rk4")
    with pytest.raises(ValueError, match="max_iter"):
        IpoptNLP(max_iter=0)
    solver = FieldSolver("order0", IpoptNLP(MultipleShooting(N=4, substeps=1)))
    with pytest.raises(ValueError, match="initial_guess must be"):
        solver.solve(Material(30, mu=0.1), Hopper(40), initial_guess=np.zeros(3))
    with pytest.raises(ValueError, match="method must be"):
        solve(Material(30, mu=0.1), Hopper(40), method="ipopt")


def test_the_fields_reference_tightens_its_tolerance_as_recorded_steps(monkeypatch):
    """One shooting solve is one try; where its re-check fails at CVODES' noise floor the ladder runs
    the next step, tenfold tighter, and records each (no retry inside the solve); any other failure
    ends the rung."""
    from hoppercas.methods.shooting import DEFAULT_RTOL, assemble_fields
    from hoppercas.model.parameters import parameter_vector
    from hoppercas.tasks import fields

    rtols, statuses = [], []

    def scripted(material, hopper, task, rtol, nodes):
        rtols.append(rtol)
        status = statuses[min(len(rtols), len(statuses)) - 1]
        return assemble_fields(material, hopper, [], None, parameter_vector(material, hopper),
                               (status, f"scripted {status.name}"), {"rtol": rtol, "nodes": nodes})

    monkeypatch.setattr(fields, "solve_shooting", scripted)
    statuses[:] = [Status.RECHECK_FAILED, Status.RECHECK_FAILED, Status.NO_SOLUTION]
    res = fields.FieldTask("order1", method="shooting").solve(Material(41, mu=0.2), Hopper(33))
    assert rtols == pytest.approx([DEFAULT_RTOL, DEFAULT_RTOL / 10, DEFAULT_RTOL / 100])
    assert res.status is Status.NO_SOLUTION and [a.status for a in res.attempts] == statuses
    assert all("tightened" in a.settings for a in res.attempts[1:])
    rtols.clear()
    statuses[:] = [Status.NO_SOLUTION]
    res = fields.FieldTask("order1", method="shooting").solve(Material(41, mu=0.2), Hopper(33))
    assert rtols == [DEFAULT_RTOL] and len(res.attempts) == 1
