"""The fast path (hoppercas.methods.fast): settings, scheme, discretisation, estimates, status, homotopy."""

import math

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


@pytest.mark.parametrize("kwargs", [{"steps": 63}, {"steps": 6}, {"steps": True}, {"rtol": float("nan")},
                                    {"atol": -1.0}, {"tolerance": 0}, {"compiled": "yes"}])
def test_settings_are_validated(kwargs):
    """Each bad option is refused by a ValueError that names it and the value received."""
    (name, value), = kwargs.items()
    with pytest.raises(ValueError) as err:
        FixedStepShooting(**kwargs)
    message = str(err.value)
    assert message.startswith(f"{name} must") and (repr(value) in message or str(value) in message), message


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
    for k, x in enumerate(_rk_all_states("sizing_stress", get["nodes"][:, 0], grid, p)):
        assert np.max(np.abs(x - get["nodes"][:, k + 1])) <= 1e-12
    assert get["residual"][0] <= RESIDUAL_TOLERANCE


def _rk_all_states(stage_name, x0, grid, p):
    """The nodes after each step of the fast path's RK6 scheme on ``grid``, integrating every state of
    the stage at once (numpy, not the block-by-block CasADi code under test)."""
    from hoppercas.model.stages import stage

    st = stage(stage_name)
    x = np.array(x0, dtype=float)
    for k in range(len(grid) - 1):
        s, h = grid[k], grid[k + 1] - grid[k]
        ks = []
        for a, c in zip(F.TABLEAU_A, F.TABLEAU_C):
            xi = x + h * sum((float(ai) * ki for ai, ki in zip(a, ks)), np.zeros(st.n_states))
            ks.append(np.asarray(st.rhs(s + float(c) * h, xi, p)).ravel())
        x = x + h * sum(float(b) * ki for b, ki in zip(F.TABLEAU_B, ks))
        yield x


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


def test_psi_w_45_is_answered_from_the_boundary_value_guess():
    """delta 30, mu 0.5 (psi_w = 45 deg), theta_W 40: the plain order-0 Newton integrates into the stress
    singularity from the boundary-value guess (it needed the homotopy in friction); the safeguarded one
    (settings.SAFEGUARD_ORDER0) answers in the first attempts, W/R as the reference's."""
    fast = FastSizing("stress")
    material, hopper = Material(30, mu=0.5), Hopper(40)
    out = fast.solve(parameter_vector(material, hopper))
    ref = size_insert(material, hopper, method="shooting")
    assert out.status == 0 and not out.homotopy, out.reason
    assert out.W_over_R[1] == pytest.approx(ref.W_over_R_order1, rel=1e-8)


def test_statuses_breakdown_and_nan(fast):
    """The order-1 breakdown design gives BREAKDOWN; a NaN start, after the homotopy, still answers
    (the homotopy starts from the boundary values); the numbers are NaN where status != 0."""
    breakdown = [s for s in problems.family("sizing") if s.expect == "order1_undefined"][0]
    out = fast.solve(parameter_vector(*breakdown.build()))
    assert out.status_name == "BREAKDOWN" and np.all(np.isnan(out.W_over_R)), out.reason
    out = fast.solve(parameter_vector(*TYPICAL), np.full(5, np.nan))
    assert out.status == 0 and out.homotopy


@pytest.mark.parametrize("scenario", [s for s in problems.family("edge") if "downstream_breakdown" in s.name],
                         ids=lambda s: s.name)
def test_downstream_breakdown_is_breakdown(fast, scenario):
    """Where the order-1 downstream curve from the insert's top turns radial (the reference says so),
    the fast path says BREAKDOWN in its first attempt, without the homotopy, and names that curve."""
    material, hopper = scenario.build()
    ref = size_insert(material, hopper, method="shooting")
    assert ref.status.name == "BREAKDOWN" and "order-1 downstream" in ref.message, ref.message
    out = fast.solve(parameter_vector(material, hopper))
    assert out.status_name == "BREAKDOWN" and not out.homotopy and out.attempts == 1, out.reason
    assert "downstream characteristic" in out.reason and np.all(np.isnan(out.W_over_R))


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


# ---------------------------------------------------------------------------
# Order 2 (docs/expansion.md, "The fast path at order 2")
# ---------------------------------------------------------------------------

#: Below this, a difference from size_by_order(order=2, method="shooting") is the reference's own
#: error (its CVODES at rtol 1e-12 through five stages: measured 1.4e-10 relative at delta 50,
#: theta_W 15 against the same reference at rtol 1e-14, which agrees with 384 RK6 steps to 9e-13).
ORDER2_REFERENCE_FLOOR = 2e-10


def _design(name):
    return next(s for family in ("sizing", "design_grid") for s in problems.family(family) if s.name == name)


@pytest.fixture(scope="module")
def fast2():
    return FastSizing("stress", order=2)


def test_order_is_validated():
    for bad in (0, F.MAX_FAST_ORDER + 1, 2.0, True):
        with pytest.raises(ValueError, match=r"order must be one of \(1, 2, 3, .*\), got"):
            FastSizing("stress", order=bad)
    assert FAST_STATUS[F.VELOCITY_SINGULAR][0] == "VELOCITY_SINGULAR"
    from hoppercas.status import Status

    assert F.AS_STATUS[F.VELOCITY_SINGULAR] is Status.VELOCITY_SINGULAR


def test_order2_blocks_are_the_discretisation_of_the_12_state_system():
    """The order-2 chain (order0, order1, velocity1, order2, order-2 curves) solved block by block on
    a graded grid is the RK6 solution of all 12 states at once, and its boundary residuals vanish."""
    attempt, layout = F.attempt_function_order2("stress", 16)
    p = parameter_vector(*TYPICAL)
    grid = np.linspace(0, 1, 17) ** 1.3
    ln_top = math.log(p[4] / math.sin(p[3]))
    u0 = np.concatenate([np.asarray(F.default_guess(p)).ravel()[:3], np.zeros(4), [ln_top - 1]])
    out = np.asarray(attempt(u0, grid, p, [1e-8, 1e-12])).ravel()
    get = {k: out[o:o + s].reshape(sh, order="F") for k, (o, s, sh) in layout.items()}
    assert get["nodes"].shape[0] == 12
    for k, x in enumerate(_rk_all_states("sizing_order2_stress", get["nodes"][:, 0], grid, p)):
        assert np.max(np.abs(x - get["nodes"][:, k + 1]) / np.maximum(1, np.abs(x))) <= 1e-12
    assert get["residual"][0] <= RESIDUAL_TOLERANCE
    assert get["iterations"][2] == 1 and get["iterations"][3] == 1  # the linear blocks: one step


@pytest.mark.parametrize("material, hopper", [TYPICAL, (Material(45, mu=0.2), Hopper(40)),
                                              (Material(30, mu=0.5), Hopper(40))])
def test_order2_function_keeps_the_order1_numbers(fast, fast2, material, hopper):
    """Orders 0 and 1 of the order-2 Function are the order-1 Function's (typical; refined; homotopy)."""
    p = parameter_vector(material, hopper)
    one, two = fast.solve(p), fast2.solve(p)
    assert two.status == one.status == 0 and two.order == 2 and two.order2 is not None
    for name in ("W_over_R", "r_star", "r_wall", "estimates", "relative_estimates"):
        a, b = getattr(one, name), getattr(two, name)[:2]
        assert np.all(np.abs(a - b) <= 1e-12 * np.abs(a)), name
    assert np.array_equal(one.grid, two.grid) and np.max(np.abs(one.nodes - two.nodes)) <= 1e-12
    assert (one.steps, one.regrades, one.homotopy) == (two.steps, two.regrades, two.homotopy)


@pytest.mark.parametrize("name", ["fig47_delta40_tw30", "fig47_delta40_tw40", "grid_delta50_mu0.1_tw30"])
def test_order2_agrees_with_size_by_order_within_its_estimate(fast2, name):
    from hoppercas.tasks.expansion import size_by_order

    material, hopper = _design(name).build()
    out = fast2.solve(parameter_vector(material, hopper))
    ref = size_by_order(material, hopper, order=2, method="shooting")
    exact = ref.W_over_R_by_order[2]
    assert out.order2.success and out.status_by_order == (0, 0, 0), out.order2.reason
    assert out.W_over_R.shape == out.r_star.shape == out.r_wall.shape == out.estimates.shape == (3,)
    error = abs(out.W_over_R[2] - exact)
    assert error <= max(out.estimates[2], ORDER2_REFERENCE_FLOOR * exact) and error <= 1e-8 * exact
    assert out.r_star[2] == pytest.approx(ref.r_star_by_order[2], rel=1e-8)
    assert out.r_wall[2] == pytest.approx(ref.r_wall_by_order[2], rel=1e-8)
    assert out.relative_estimates[2] <= 1e-8


def test_order2_reference_floor_is_the_references_own_error(fast2):
    """Where fast and size_by_order differ by more than the fast estimate (delta 50, theta_W 15), the
    reference at rtol 1e-14 agrees with the fast path within its estimate: the difference was the
    reference's."""
    from hoppercas.tasks.expansion import size_by_order

    material, hopper = _design("grid_delta50_mu0.1_tw15").build()
    out = fast2.solve(parameter_vector(material, hopper))
    tight = size_by_order(material, hopper, 2, rtol=1e-14).W_over_R_by_order[2]
    assert out.order2.success
    assert abs(out.W_over_R[2] - tight) <= max(out.estimates[2], 1e-12 * tight)


def test_order2_undefined_where_velocities_are_singular(fast2):
    """delta 30, mu 0.5 (psi_w = 45 deg): orders 0 and 1 are answered, order 2 is undefined and says why."""
    material, hopper = _design("grid_delta30_mu0.5_tw15").build()
    out = fast2.solve(parameter_vector(material, hopper))
    assert out.success and np.all(np.isfinite(out.W_over_R[:2])), out.reason
    assert out.order2.status_name == "VELOCITY_SINGULAR" and math.isnan(out.W_over_R[2])
    assert out.order2.max_abs_psi0 >= math.pi / 4 and "45 deg" in out.order2.reason
    assert out.status_by_order == (0, 0, F.VELOCITY_SINGULAR)
    # a warm start from it begins on its order-1 grid (there is no order-2 one), ln r*2 from order 1's
    warm = fast2.solve(parameter_vector(material, hopper), out)
    plain = fast2.function.evaluate(np.append(out.unknowns, math.nan), parameter_vector(material, hopper),
                                    grid=out.grid)
    assert warm.status_by_order == out.status_by_order and np.array_equal(warm.W_over_R[:2], plain["W_over_R"])


def test_order2_undefined_where_its_downstream_curve_breaks_down(fast2):
    """Where the reference finds the order-2 downstream curve inadmissible, the fast path says BREAKDOWN
    for order 2 and still answers orders 0 and 1."""
    material, hopper = _design("grid_delta30_mu0.1_tw15").build()
    out = fast2.solve(parameter_vector(material, hopper))
    assert out.success and out.order2.status_name == "BREAKDOWN", out.order2.reason
    assert out.order2.min_margin[0] <= 1e-6 and math.isnan(out.W_over_R[2])
    assert "order 2" in out.reason_by_order[2]


def test_order2_warm_start(fast2):
    out = fast2.solve(parameter_vector(*TYPICAL))
    warm = fast2.solve(parameter_vector(Material(40, mu=0.21), Hopper(30)), out)
    assert out.order2.reused_stress and warm.order2.reused_stress  # on order 1's grid, with its stress
    assert warm.order2.success and warm.order2.iterations["fine sizing_order2_stress"] <= \
        out.order2.iterations["fine sizing_order2_stress"]
    with pytest.raises(ValueError, match="guess must be a FastOutcome or 6 unknowns"):
        fast2.solve(parameter_vector(*TYPICAL), np.zeros(4))


def test_order2_start_moves_with_order1(fast2):
    """ln r*₂ starts from the given one moved by as much as ln r*₁ moved from its given start: with both
    starts off by the same 0.01, the order-2 start is that of the answer, and the half-step Newton on
    the order-2 curves takes one iteration (from ln r*₂ off by 0.01 alone it takes more)."""
    p = parameter_vector(*TYPICAL)
    out = fast2.solve(p)
    u = np.append(out.unknowns, out.order2.unknowns[-1])
    both, alone = u.copy(), u.copy()
    both[4] += 0.01
    both[5] += 0.01
    alone[5] += 0.01
    moved, plain = fast2.solve(p, both), fast2.solve(p, alone)
    assert moved.order2.success and plain.order2.success
    assert moved.order2.iterations["coarse sizing_order2_stress"] == 1
    assert plain.order2.iterations["coarse sizing_order2_stress"] >= 2
    assert abs(moved.W_over_R[2] - out.W_over_R[2]) <= out.estimates[2]


def test_order2_warm_start_on_its_own_refined_grid(fast2):
    """Where order 2 refined the order-1 answer's grid, its regrade balanced the local errors of both
    orders' states: a warm start from that outcome begins order 1 on it, which meets its tolerance
    there at the first attempt, and order 2 reuses its stress (one attempt each, nothing solved
    again), within the estimates of the cold answers."""
    p = parameter_vector(*_design("grid_delta40_mu0.3_tw40").build())
    cold = fast2.solve(p)
    assert cold.order2.success and cold.order2.regrades == 1, cold.order2.reason  # measured: one regrade
    assert not cold.order2.reused_stress and not np.array_equal(cold.order2.grid, cold.grid)
    warm = fast2.solve(p, cold)
    assert warm.success and warm.attempts == 1 and np.array_equal(warm.grid, cold.order2.grid)
    assert warm.order2.success and warm.order2.attempts == 1 and warm.order2.reused_stress
    assert np.array_equal(warm.order2.grid, cold.order2.grid)
    for k in range(3):
        assert abs(warm.W_over_R[k] - cold.W_over_R[k]) <= cold.estimates[k] + warm.estimates[k], k
    # orders 0-1 are those of order 1 alone from the same start on the same grid
    alone = FastSizing("stress").function.evaluate(cold.unknowns, p, grid=cold.order2.grid)
    assert np.array_equal(warm.W_over_R[:2], alone["W_over_R"])
    with pytest.raises(ValueError, match="grid must have 49 entries, got 3"):
        fast2.function.evaluate(warm.unknowns.tolist() + [math.nan], p, grid=np.zeros(3))


def test_outcome_values_are_the_evaluated_outputs(fast2):
    """What FastSizing reads (one-entry outputs as floats, the others as arrays) equals evaluate's outputs."""
    p = parameter_vector(*TYPICAL)
    u0 = fast2.function.default_guess(p)
    arrays = fast2.function.evaluate(u0, p, outcome_only=True)
    values = fast2.function.outcome_values(u0, p, F.DEFAULT_RTOL, F.DEFAULT_ATOL)
    assert set(values) == set(arrays)
    for name, array in arrays.items():
        if array.size == 1:
            assert isinstance(values[name], float) and values[name] == array[0], name
        else:
            assert np.array_equal(values[name], array, equal_nan=True), name


def test_order2_after_a_doubled_order1_reuses_its_stress_on_twice_the_steps():
    """Where order 1 needed twice the steps, order 2 starts there, on order 1's grid, with its order-0/1
    stress (one attempt, nothing solved again), and answers within 1e-8 of 96 steps; the order-0/1
    numbers are those of order 1 alone."""
    N = 16
    settings = FixedStepShooting(steps=N)
    fast = FastSizing("stress", settings, order=2)
    p = parameter_vector(*_design("grid_delta40_mu0.1_tw30").build())
    out = fast.solve(p)
    assert out.success and out.steps == 2 * N  # measured: order 1 answered on 32 steps
    two = out.order2
    assert two.success and two.steps == 2 * N and two.attempts == 1 and two.regrades == 0, two.reason
    assert two.reused_stress
    assert np.array_equal(two.grid, out.grid)  # order 1's grid (every other node of its 32 steps)
    values = fast.function.evaluate(fast.function.default_guess(p), p)
    assert values["order2_reused_stress"][0] == 1 and values["order2_steps"][0] == 2 * N
    alone = FastSizing("stress", settings).solve(p)
    assert np.array_equal(out.W_over_R[:2], alone.W_over_R) and np.array_equal(out.unknowns, alone.unknowns)
    fine = FastSizing("stress", FixedStepShooting(steps=96), order=2).solve(p).order2
    assert abs(two.W_over_R - fine.W_over_R) <= 1e-8 * fine.W_over_R


def test_order2_warm_start_from_a_solver_of_other_steps(fast2):
    """An outcome of 48 steps whose orders were answered on twice them is a guess for a 96-step solver:
    its 49-node grid is not used there (the first attempt starts on the uniform grid: the numbers
    are those of the Function from the guess's unknowns on it), and the answer is the cold one's
    within the estimates."""
    p = parameter_vector(*_design("grid_delta40_mu0.5_tw40").build())
    guess = fast2.solve(p)
    assert guess.steps == guess.order2.steps == 2 * fast2.steps  # measured
    fine = FastSizing("stress", FixedStepShooting(steps=2 * fast2.steps), order=2)
    warm, cold = fine.solve(p, guess), fine.solve(p)
    assert warm.order2.success and cold.order2.success
    uniform = fine.function.evaluate(np.append(guess.unknowns, guess.order2.unknowns[-1]), p)
    assert np.array_equal(warm.W_over_R, np.append(uniform["W_over_R"], uniform["order2_W_over_R"]))
    assert abs(warm.W_over_R[2] - cold.W_over_R[2]) <= warm.estimates[2] + cold.estimates[2]


def test_order2_on_twice_the_steps_refines_there(fast2):
    """Where order 1 needed twice the steps, order 2 starts on its twice-the-steps grid with its stress;
    where that first attempt's estimate is too large (a tighter rtol), the next attempt is on twice
    the steps again, regraded, with the stress solved again."""
    fn = fast2.function
    p = parameter_vector(*_design("grid_delta50_mu0.5_tw30").build())
    u = fn.default_guess(p)
    plain = fn.evaluate(u, p)
    assert plain["steps"][0] == 2 * fast2.steps and plain["order2_reused_stress"][0] == 1  # measured
    assert plain["order2_attempts"][0] == 1 and plain["order2_steps"][0] == 2 * fast2.steps
    tight = fn.evaluate(u, p, rtol=3e-9)
    assert tight["order2_status"][0] == 0 and tight["order2_steps"][0] == 2 * fast2.steps
    assert tight["order2_attempts"][0] == 2 and tight["order2_regrades"][0] == 1
    assert tight["order2_reused_stress"][0] == 0 and tight["order2_relative_estimate"][0] <= 3e-9
    # orders 0 and 1 are those of the order-1 Function at the same tolerance
    alone = FastSizing("stress").function.evaluate(u[:5], p, rtol=3e-9)
    assert np.array_equal(tight["W_over_R"], alone["W_over_R"]) and tight["steps"][0] == alone["steps"][0]


def test_order2_velocity_characteristics():
    """The velocity characteristics at order 2 (VM, 48 steps) agree with size_by_order within the estimate."""
    from hoppercas.tasks.expansion import size_by_order

    fast = FastSizing("velocity", FixedStepShooting(compiled=False), order=2)
    out = fast.solve(parameter_vector(*TYPICAL))
    ref = size_by_order(*TYPICAL, order=2, characteristics="velocity")
    exact = np.array(ref.W_over_R_by_order)
    assert out.status_by_order == (0, 0, 0), out.order2.reason
    assert np.all(np.abs(out.W_over_R - exact) <= np.maximum(out.estimates, ORDER2_REFERENCE_FLOOR * exact))


@pytest.mark.slow
def test_order2_compiled_and_vm_agree():
    from hoppercas.codegen.cache import compiler_available

    if not compiler_available():
        pytest.skip("no C compiler")
    vm = FastSizing("stress", FixedStepShooting(steps=16, compiled=False, tolerance=1.0), order=2)
    compiled = FastSizing("stress", FixedStepShooting(steps=16, compiled=True, tolerance=1.0), order=2)
    p = parameter_vector(*TYPICAL)
    a, b = vm.solve(p), compiled.solve(p)
    assert compiled.compiled and not vm.compiled
    assert np.max(np.abs(a.order2.nodes - b.order2.nodes)) <= 1e-12
    assert np.max(np.abs(a.W_over_R - b.W_over_R)) <= 1e-12


@pytest.mark.slow
def test_order2_errors_are_within_their_estimates_on_every_sizing_design(fast2):
    """Every sizing design of problems/ (sizing and design_grid), against size_by_order(order=2,
    method="shooting"): where the reference has W/R_2, the fast path answers within its estimate
    (floor: the reference's own error) and within 1e-8 relative, or says its estimate is above the
    tolerance; where the reference has none, the fast path does not answer order 2.  Warm from the
    outcome of a neighbour 0.2 deg off in wall friction (whose order-2 grid order 1 then starts on)
    likewise, and orders 0-1 there within their estimates too."""
    from hoppercas.bench_fast import neighbour
    from hoppercas.tasks.expansion import size_by_order

    designs = [s for name in ("sizing", "design_grid") for s in problems.family(name) if "size" in s.tasks]
    answered = defined = warm_answered = 0
    for scenario in designs:
        material, hopper = scenario.build()
        ref = size_by_order(material, hopper, order=2, method="shooting")
        p = parameter_vector(material, hopper)
        out = fast2.solve(p)
        warm = fast2.solve(p, fast2.solve(parameter_vector(neighbour(material), hopper)))
        assert warm.success == out.success, scenario.name
        for k in (0, 1):
            if warm.success:
                value = ref.W_over_R_by_order[k]
                error = abs(warm.W_over_R[k] - value)
                assert error <= max(warm.estimates[k], ORDER2_REFERENCE_FLOOR * value), (scenario.name, k, error)
        exact = ref.W_over_R_by_order[2]
        if exact is None:
            assert out.order2.status != 0 and warm.order2.status != 0, scenario.name
            continue
        defined += 1
        if warm.order2.success:
            warm_answered += 1
            error = abs(warm.W_over_R[2] - exact)
            assert error <= max(warm.estimates[2], ORDER2_REFERENCE_FLOOR * exact) and error <= 1e-8 * exact, \
                (scenario.name, "warm", error, warm.estimates)
        if out.order2.status == F.ESTIMATE:
            continue
        assert out.order2.success, (scenario.name, out.order2.reason)
        answered += 1
        error = abs(out.W_over_R[2] - exact)
        assert error <= max(out.estimates[2], ORDER2_REFERENCE_FLOOR * exact), (scenario.name, error, out.estimates)
        assert error <= 1e-8 * exact
    assert answered >= defined - 1  # measured: one design (delta 50, mu 0.5, theta_W 40) says ESTIMATE
    assert warm_answered >= defined - 1
