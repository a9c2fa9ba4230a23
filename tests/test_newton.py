"""The condensed Newton solver: same solution as CasADi's rootfinder on the same residual, honest reports."""

import os
import tempfile

import casadi as ca
import numpy as np
import pytest

import problems
from hoppercas import Hopper, Material
from hoppercas.codegen.cache import compile_functions, compiler_available
from hoppercas.methods.newton import CondensedNewton
from hoppercas.model.parameters import parameter_vector
from hoppercas.methods.ipopt import FieldSolver
from hoppercas.model.stages import sizing_stage_name, stage
from hoppercas.methods.transcription import MultipleShooting

needs_cc = pytest.mark.skipif(not compiler_available(), reason="no C compiler")
METHOD = MultipleShooting(N=12, substeps=4)
TYPICAL = Material(40, mu=0.2), Hopper(30)


def _problem(name, material, hopper, method=METHOD):
    """x0 (boundary-value guess, or a solved neighbour), p and the rootfinder's solution for one stage."""
    solver = FieldSolver(name, method, nonlinear_solver="newton",
                         recheck_tolerance=None, fallback=None)
    neighbour = solver.solve(Material(material.delta, mu=material.mu - 0.01), hopper)
    assert neighbour.success, neighbour.message
    built = solver._built[solver.chain[-1]]
    tr = built.transcription
    p = parameter_vector(material, hopper)
    known = neighbour.states[:tr.stage.unknown.start, ::method.substeps]
    # the previous stage's states must be those of *this* design: solve it first
    if known.size:
        previous = FieldSolver(solver.chain[-2], method, nonlinear_solver="newton", recheck_tolerance=None,
                               fallback=None).solve(material, hopper)
        known = previous.states[:, ::method.substeps]
    guess, free, _ = solver._guess(tr, p, known, neighbour)
    args = (tr.pack_unknowns(guess, free), tr.pack_parameters(p, known))
    return args, built.solver(*args).full().ravel(), tr


@pytest.mark.parametrize("name", ["order0", "order1", sizing_stage_name("stress")])
def test_matches_casadi_rootfinder_on_the_same_residual(name):
    (x0, p), reference, tr = _problem(name, *TYPICAL)
    newton = CondensedNewton(METHOD, stage(name), compiled=False)
    x, report = newton.solve(x0, p)
    assert report.success and report.residual_norm <= 1e-12, report
    np.testing.assert_allclose(x, reference, rtol=0, atol=1e-11)
    # the residual is the transcription's own, evaluated independently of the solver
    g = tr.dense(x, p)[1].full()
    assert np.max(np.abs(g)) <= 1e-12
    assert report.jacobians <= report.iterations  # chord steps re-use the Jacobian


@needs_cc
def test_compiled_equals_virtual_machine():
    name = sizing_stage_name("stress")
    (x0, p), _, _ = _problem(name, *TYPICAL)
    vm = CondensedNewton(METHOD, stage(name), compiled=False)
    compiled = CondensedNewton(METHOD, stage(name), compiled=True)
    assert compiled.compiled and not vm.compiled
    x_vm, r_vm = vm.solve(x0, p)
    x_c, r_c = compiled.solve(x0, p)
    assert r_vm.success and r_c.success
    np.testing.assert_allclose(x_c, x_vm, rtol=0, atol=1e-12)
    for a, b in zip(compiled.dense(x_c, p), vm.dense(x_vm, p)):
        np.testing.assert_allclose(a.full(), b.full(), rtol=0, atol=1e-11)
    again = CondensedNewton(METHOD, stage(name), compiled=True)
    assert again.cached  # the library was compiled once and is re-used from the disk cache


def test_failures_are_reported_not_raised():
    name = "order0"
    (x0, p), _, _ = _problem(name, *TYPICAL)
    newton = CondensedNewton(METHOD, stage(name), max_iter=1, compiled=False)
    far = x0.copy()
    far[0::2] *= 3.0  # sigma0 three times too large everywhere
    x, report = newton.solve(far, p)
    assert report.status == "max_iter" and not report.success and report.residual_norm > 1e-12
    nan = x0.copy()
    nan[3] = np.nan
    _, report = newton.solve(nan, p)
    assert report.status == "not finite" and not report.success


def test_bad_arguments():
    st = stage("order0")
    with pytest.raises(ValueError, match="rk4"):
        CondensedNewton(MultipleShooting(N=4, integrator="cvodes"), st)
    with pytest.raises(ValueError, match="compiled"):
        CondensedNewton(METHOD, st, compiled="yes")
    with pytest.raises(ValueError, match="max_iter"):
        CondensedNewton(METHOD, st, max_iter=0)
    with pytest.raises(ValueError, match="abstol"):
        CondensedNewton(METHOD, st, abstol=float("nan"))
    with pytest.raises(ValueError, match="rk4"):
        FieldSolver("order0", MultipleShooting(N=4, integrator="collocation"), nonlinear_solver="condensed")


def test_missing_compiler(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(RuntimeError, match="no C compiler"):
        CondensedNewton(METHOD, stage("order0"), compiled=True)
    auto = CondensedNewton(METHOD, stage("order0"), compiled="auto")
    assert not auto.compiled and "no C compiler" in auto.compile_error
    # the field solver still solves (in CasADi's VM) and says why it did not compile
    sol = FieldSolver("order0", METHOD, nonlinear_solver="condensed", recheck_tolerance=None).solve(*TYPICAL)
    assert sol.success and "no C compiler" in sol.diagnostics["compiled"]["order0"]


def test_cache_directory_falls_back_when_unwritable(tmp_path, monkeypatch):
    from hoppercas.codegen.cache import cache_directory

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("HOPPERCAS_CACHE_DIR", str(blocker / "cache"))  # cannot be created
    monkeypatch.setenv("HOME", str(blocker))
    path = cache_directory()
    assert path.startswith(tempfile.gettempdir()) and os.access(path, os.W_OK)
    monkeypatch.setenv("HOPPERCAS_CACHE_DIR", str(tmp_path / "ok"))
    assert cache_directory() == str(tmp_path / "ok")


@needs_cc
def test_disk_cache_is_keyed_by_the_source(tmp_path, monkeypatch):
    monkeypatch.setenv("HOPPERCAS_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x")
    first = compile_functions([ca.Function("hc_test_f", [x], [2 * x])], "hc_test")
    assert not first.cached and float(first.functions["hc_test_f"](3.0)) == 6.0
    assert compile_functions([ca.Function("hc_test_f", [x], [2 * x])], "hc_test").cached
    changed = compile_functions([ca.Function("hc_test_f", [x], [3 * x])], "hc_test")
    assert not changed.cached and float(changed.functions["hc_test_f"](3.0)) == 9.0


@pytest.mark.parametrize("scenario", problems.family("delta40")[:3], ids=lambda s: s.name)
def test_field_solver_with_condensed_newton_matches_shooting(scenario):
    m, h = scenario.build()
    sol = FieldSolver("order1", nonlinear_solver="condensed").solve(m, h)
    ref = problems.reference(scenario)
    assert sol.success, sol.message
    th = np.linspace(-h.half_angle, h.half_angle, 41)
    names = ("sigma0", "psi0", "w", "z")
    assert np.max(np.abs(sol.state(th, names) - ref.state(th, names))) <= 1e-8


def test_dense_margins_are_the_characteristics_margins():
    """The margins the solver evaluates with its dense output are those of characteristics.curve_margin."""
    from hoppercas.tasks.characteristics import curve_margin

    name = sizing_stage_name("stress")
    (x0, p), _, tr = _problem(name, *TYPICAL)
    newton = CondensedNewton(METHOD, stage(name), compiled=False)
    x, _ = newton.solve(x0, p)
    states, _, _, margins = (m.full() for m in newton.dense(x, p))
    names = list(tr.stage.states)
    assert tr.stage.margin_states == ("ln_r_down0", "ln_r_up0", "ln_r_down1", "ln_r_up1")
    theta = -p[3] + 2 * p[3] * tr.s_dense
    for row, curve in enumerate(tr.stage.margin_states):
        family, order = ("downstream" if "down" in curve else "upstream"), int(curve[-1])
        x1 = states[2:4] if order == 1 else np.zeros((2, theta.size))
        expected = curve_margin("stress", family, order, theta, states[names.index(curve)], states[0:2], x1, p[:5])
        np.testing.assert_allclose(margins[row], expected, rtol=0, atol=1e-13)
    assert np.all(margins > 0)


def test_error_estimate_is_the_step_to_the_finer_grid():
    """The defect-correction estimate predicts x(2M substeps) − x(M substeps) to first order."""
    name = sizing_stage_name("stress")
    (x0, p), _, _ = _problem(name, *TYPICAL)
    coarse = CondensedNewton(METHOD, stage(name), compiled=False)
    fine = CondensedNewton(MultipleShooting(N=METHOD.N, substeps=2 * METHOD.substeps), stage(name), compiled=False)
    x_coarse, report = coarse.solve(x0, p)
    x_fine, fine_report = fine.solve(x_coarse, p)
    assert report.success and fine_report.success
    estimate = coarse.error_estimate(x_coarse, p, report)
    actual = x_fine - x_coarse
    assert np.max(np.abs(actual)) > 1e-9  # the grids do differ: a meaningful comparison
    np.testing.assert_allclose(estimate, actual, rtol=0, atol=0.02 * np.max(np.abs(actual)))
    with pytest.raises(ValueError, match="linearisation"):
        coarse.error_estimate(x_coarse, p, type(report)("converged", 0, 0, 0.0))


def test_estimate_recheck_needs_the_condensed_solver():
    with pytest.raises(ValueError, match="condensed"):
        FieldSolver("order0", METHOD, recheck_method="estimate")


def test_rejected_grid_is_refined_before_falling_back():
    coarse, fine = MultipleShooting(N=6, substeps=2), MultipleShooting(N=30, substeps=8)
    solver = FieldSolver("order1", coarse, nonlinear_solver="condensed", recheck_method="estimate",
                         recheck_tolerance=1e-9, refine=fine, fallback=None, compiled=False)
    sol = solver.solve(*TYPICAL)
    assert sol.success and "refined grid" in sol.message, sol.message
    assert sol.diagnostics["refined"]["to"] == fine and sol.diagnostics["transcription"] == fine
    assert sol.diagnostics["recheck_defect"]["order1"] <= 1e-9
    # without the finer grid, the coarse one is rejected explicitly (status 4, no silent answer)
    bare = FieldSolver("order1", coarse, nonlinear_solver="condensed", recheck_method="estimate",
                       recheck_tolerance=1e-9, fallback=None, compiled=False).solve(*TYPICAL)
    assert bare.status == 4 and "re-check failed" in bare.message
    with pytest.raises(ValueError, match="refine"):
        FieldSolver("order0", METHOD, refine="fine")
    with pytest.raises(ValueError, match="refine"):
        FieldSolver("order0", METHOD, nonlinear_solver="condensed", refine=MultipleShooting(N=4, integrator="cvodes"))
