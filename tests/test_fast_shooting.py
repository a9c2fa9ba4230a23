"""The fast path (hoppercas.methods.fast): settings, scheme, discretisation, estimates, status, homotopy."""


import numpy as np
import pytest

from hoppercas import testing as problems
from hoppercas import Hopper, Material
from hoppercas.methods import fast as F
from hoppercas.methods.fast import (FAST_STATUS, RESIDUAL_TOLERANCE, FastOutcome, FastSizing, FixedStepShooting,
                                     fast_sizing_function, status_name)
from hoppercas.model.parameters import parameter_vector
from hoppercas.ladder import Rung
from hoppercas.tasks.sizing import size_insert

TYPICAL = Material(40, mu=0.2), Hopper(30)


@pytest.mark.parametrize("kwargs, message", [
    ({"steps": 63}, "steps must be an even integer >= 8, got 63"),
    ({"steps": 6}, "steps must be an even integer >= 8, got 6"),
    ({"steps": True}, "steps must be an even integer >= 8, got True"),
    ({"rtol": float("nan")}, "rtol must be a finite number >= 0, got nan"),
    ({"atol": -1.0}, "atol must be a finite number >= 0, got -1.0"),
    ({"tolerance": 0}, "tolerance must be a finite number > 0, got 0"),
    ({"compiled": "yes"}, "compiled must be one of (True, False, 'auto'), got 'yes'"),
])
def test_settings_are_validated(kwargs, message):
    with pytest.raises(ValueError) as err:
        FixedStepShooting(**kwargs)
    assert str(err.value) == message


def test_bad_kind_bad_option_and_bad_p_are_refused():
    with pytest.raises(ValueError, match="characteristics must be one of"):
        fast_sizing_function("strain", 16, compiled=False)
    with pytest.raises(ValueError, match="options of a 'fast' rung must be a FixedStepShooting, got int"):
        Rung("fast", 64)
    with pytest.raises(ValueError, match="p must hold 5 finite numbers"):
        FastSizing("stress").solve([1.0, 2.0])


def test_the_scheme_has_order_six():
    """Butcher's tableau (TABLEAU_*) integrates y'' = -sin y + 0.3 cos(3s) y' with error ~ h^6."""
    def rk(n):
        h, y, s = 1.0 / n, np.array([1.0, 0.5]), 0.0
        f = lambda s, y: np.array([y[1], -np.sin(y[0]) + 0.3 * np.cos(3 * s) * y[1]])
        for _ in range(n):
            k = []
            for a, c in zip(F.TABLEAU_A, F.TABLEAU_C):
                k.append(f(s + float(c) * h, y + h * sum((float(ai) * ki for ai, ki in zip(a, k)), np.zeros(2))))
            y = y + h * sum(float(b) * ki for b, ki in zip(F.TABLEAU_B, k))
            s += h
        return y
    ref = rk(2048)
    e = [np.max(np.abs(rk(n) - ref)) for n in (16, 32)]
    assert 55 < e[0] / e[1] < 72  # 2^6 = 64


def test_status_table_is_one_place():
    assert [FAST_STATUS[c][0] for c in range(6)] == ["OK", "NOT_CONVERGED", "BREAKDOWN", "NO_INSERT", "ESTIMATE",
                                                      "NON_FINITE"]
    assert status_name(4) == "ESTIMATE"
    from hoppercas.codegen.export import FAST_STATUS as exported

    assert exported is FAST_STATUS


@pytest.fixture(scope="module")
def fast():
    return FastSizing("stress")


def test_block_by_block_is_the_discretisation_on_any_grid():
    """The shooting solution on a graded grid is the RK6 solution of the whole 8-state system on
    it: integrate the 8 states at once with the same steps from the solution's initial values and
    land on its nodes (to round-off), and its boundary residuals vanish."""
    attempt, layout = F.attempt_function("stress", 16)
    p = parameter_vector(*TYPICAL)
    grid = np.linspace(0, 1, 17) ** 1.3  # graded
    out = np.asarray(attempt(F.default_guess(p), grid, p, [1e-8, 1e-12])).ravel()
    get = {k: out[o:o + s].reshape(sh, order="F") for k, (o, s, sh) in layout.items()}
    from hoppercas.model.stages import stage

    st = stage("sizing_stress")
    x = get["nodes"][:, 0].copy()
    for k in range(16):
        s, h = grid[k], grid[k + 1] - grid[k]
        ks = []
        for a, c in zip(F.TABLEAU_A, F.TABLEAU_C):
            xi = x + h * sum((float(ai) * ki for ai, ki in zip(a, ks)), np.zeros(8))
            ks.append(np.asarray(st.rhs(s + float(c) * h, xi, p)).ravel())
        x = x + h * sum(float(b) * ki for b, ki in zip(F.TABLEAU_B, ks))
        assert np.max(np.abs(x - get["nodes"][:, k + 1])) <= 1e-12
    assert get["residual"][0] <= RESIDUAL_TOLERANCE


def test_typical_answer_within_its_estimate(fast):
    """Status 0 on 48 steps, no refinement; the error against shooting is within the estimate."""
    out = fast.solve(parameter_vector(*TYPICAL))
    ref = size_insert(*TYPICAL, method="shooting")
    exact = np.array([ref.W_over_R_order0, ref.W_over_R_order1])
    assert out.status == 0 and out.steps == 48 and out.regrades == 0 and not out.homotopy, out.reason
    assert np.all(np.abs(out.W_over_R - exact) <= np.maximum(out.estimates, 1e-10 * exact))
    assert np.all(out.relative_estimates <= 1e-8)
    assert out.r_wall == pytest.approx([ref.r_wall_order0, ref.r_wall_order1], rel=1e-8)
    warm = fast.solve(parameter_vector(Material(40, mu=0.21), Hopper(30)), out)
    assert warm.success and warm.iterations["fine order0"] < out.iterations["fine order0"]


def test_hard_case_is_answered_after_refinement(fast):
    """delta 45, mu 0.2, theta_W 40 (a steep order-1 curve): the uniform grid's estimate is too large;
    regrading and then twice the steps bring it below 1e-8 |W/R|, and the error is within it."""
    material, hopper = Material(45, mu=0.2), Hopper(40)
    out = fast.solve(parameter_vector(material, hopper))
    ref = size_insert(material, hopper, method="shooting")
    exact = np.array([ref.W_over_R_order0, ref.W_over_R_order1])
    assert out.status == 0 and out.regrades >= 1, out.reason
    assert np.all(np.abs(out.W_over_R - exact) <= np.maximum(out.estimates, 1e-10 * exact))
    assert np.max(np.abs(out.W_over_R - exact) / exact) <= 1e-8
    assert np.min(np.diff(out.grid)) < 0.5 / 48  # graded


def test_homotopy_reaches_psi_w_45():
    """delta 30, mu 0.5 (psi_w = 45 deg), theta_W 40: the cold Newton fails; the homotopy in friction
    inside the compiled call reaches the design."""
    fast = FastSizing("stress")
    material, hopper = Material(30, mu=0.5), Hopper(40)
    out = fast.solve(parameter_vector(material, hopper))
    ref = size_insert(material, hopper, method="shooting")
    assert out.status == 0 and out.homotopy, out.reason
    assert out.W_over_R[1] == pytest.approx(ref.W_over_R_order1, rel=1e-8)


def test_statuses_breakdown_and_nan(fast):
    """The order-1 breakdown design gives BREAKDOWN; a NaN start, after the homotopy, still answers
    (the homotopy starts from the boundary values); the numbers are NaN where status != 0."""
    breakdown = [s for s in problems.family("sizing") if s.expect == "order1_undefined"][0]
    out = fast.solve(parameter_vector(*breakdown.build()))
    assert out.status_name == "BREAKDOWN" and np.all(np.isnan(out.W_over_R)), out.reason
    out = fast.solve(parameter_vector(*TYPICAL), np.full(5, np.nan))
    assert out.status == 0 and out.homotopy


def test_outcome_is_frozen(fast):
    out = fast.solve(parameter_vector(*TYPICAL))
    assert isinstance(out, FastOutcome)
    with pytest.raises(AttributeError):
        out.status = 1


def test_compiled_and_vm_agree():
    from hoppercas.codegen.cache import compiler_available

    if not compiler_available():
        pytest.skip("no C compiler")
    vm = FastSizing("stress", FixedStepShooting(steps=16, compiled=False, tolerance=1.0))
    compiled = FastSizing("stress", FixedStepShooting(steps=16, compiled=True, tolerance=1.0))
    p = parameter_vector(*TYPICAL)
    a, b = vm.solve(p), compiled.solve(p)
    assert compiled.compiled and not vm.compiled
    assert np.max(np.abs(a.nodes - b.nodes)) <= 1e-12 and np.max(np.abs(a.W_over_R - b.W_over_R)) <= 1e-12


@pytest.mark.slow
def test_accepted_errors_are_within_their_estimates_on_every_sizing_design(fast):
    """Every sizing design of problems/ (sizing and design_grid): where the fast path answers, its
    W/R is within its estimate of shooting (rtol 1e-12; below 1e-10 |W/R| is the reference's own
    accuracy) and within 1e-8 relative; where shooting says the corrected curves break down, it does not answer."""
    designs = [s for name in ("sizing", "design_grid") for s in problems.family(name) if "size" in s.tasks]
    answered = 0
    for scenario in designs:
        material, hopper = scenario.build()
        ref = problems.reference(scenario, "size")
        out = fast.solve(parameter_vector(material, hopper))
        if not ref.success:
            assert out.status != 0, scenario.name
            continue
        if out.success:
            answered += 1
            exact = np.array([ref.W_over_R_order0, ref.W_over_R_order1])
            error = np.abs(out.W_over_R - exact)
            assert np.all(error <= np.maximum(out.estimates, 1e-10 * exact)), (scenario.name, error, out.estimates)
            assert np.max(error / exact) <= 1e-8
    assert answered == sum(1 for s in designs if problems.reference(s, "size").success)
