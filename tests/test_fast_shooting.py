"""Block-by-block fixed-step shooting (hoppercas.methods.fast): settings, discretisation, estimate."""

import math

import numpy as np
import pytest

from hoppercas import Hopper, Material
from hoppercas.model.equations import psi_wall
from hoppercas.methods.fast import (MAX_ITERATIONS, RESIDUAL_TOLERANCE, FixedStepShooting,
                                     fast_sizing_function)
from hoppercas.codegen.cache import compiler_available
from hoppercas.model.parameters import parameter_vector
from hoppercas.tasks.sizing import SizingSolver, insert_geometry, size_insert
from hoppercas.methods.transcription import MultipleShooting

TYPICAL = Material(40, mu=0.2), Hopper(30)


@pytest.mark.parametrize("kwargs, message", [
    ({"steps": 63}, "steps must be an even integer >= 8, got 63"),
    ({"steps": 6}, "steps must be an even integer >= 8, got 6"),
    ({"steps": True}, "steps must be an even integer >= 8, got True"),
    ({"refine_steps": 33}, "refine_steps must be an even integer >= 8, got 33"),
    ({"steps": 64, "refine_steps": 64}, "refine_steps must exceed steps (64), got 64"),
    ({"tolerance": float("nan")}, "tolerance must be a finite number > 0, got nan"),
    ({"tolerance": 0}, "tolerance must be a finite number > 0, got 0"),
    ({"compiled": "yes"}, "compiled must be one of (True, False, 'auto'), got 'yes'"),
])
def test_settings_are_validated(kwargs, message):
    with pytest.raises(ValueError) as err:
        FixedStepShooting(**kwargs)
    assert str(err.value) == message


def test_bad_kind_and_bad_option_are_refused():
    with pytest.raises(ValueError, match="characteristics must be one of"):
        fast_sizing_function("strain", 64, compiled=False)
    with pytest.raises(ValueError, match="fast_shooting must be a FixedStepShooting or None, got int"):
        SizingSolver("stress", fast_shooting=64)


@pytest.fixture(scope="module")
def vm16():
    return fast_sizing_function("stress", 16, compiled=False)


def _solve(fast, material, hopper, u0=None):
    p = parameter_vector(material, hopper)
    return fast.evaluate(fast.default_guess(p) if u0 is None else u0, p), p


def test_block_by_block_rk4_is_the_multiple_shooting_discretisation(vm16):
    """RK4 on a block-triangular system has block-triangular stages: integrating block by block
    with the earlier blocks' stage values gives the same discrete solution as the 8-state NLP on the
    same 16 steps (4 intervals x 4 substeps), to the solvers' tolerances."""
    out, _ = _solve(vm16, *TYPICAL)
    nlp = SizingSolver("stress", MultipleShooting(N=4, substeps=4), nonlinear_solver="condensed", compiled=False,
                       recheck_tolerance=None, fallback=None).solve(*TYPICAL)
    assert nlp.method == "nlp"
    assert out["r_star_fine"] == pytest.approx([nlp.r_star_order0, nlp.r_star_order1], abs=1e-11, rel=0)
    states = nlp.diagnostics["field_solution"].states  # 17 nodes, the same states in the same order
    assert np.max(np.abs(out["nodes"] - states)) <= 1e-10


def test_newton_converges_within_its_iteration_limits():
    """On the fast path's 64 steps: from the default guess, within the limits; the coarse solve
    (32 steps) from the fine solution takes one step per block."""
    out, _ = _solve(fast_sizing_function("stress", 64, compiled=False), *TYPICAL)
    assert max(np.max(np.abs(out["residual_fine"])), np.max(np.abs(out["residual_coarse"]))) <= RESIDUAL_TOLERANCE
    fine, coarse = out["iterations"][:3], out["iterations"][3:]
    limits = MAX_ITERATIONS["fine"]
    assert all(1 <= it <= limit for it, limit in zip(fine, (limits["order0"], limits["order1"], limits["sizing"])))
    assert list(coarse) == [1, 1, 1]  # from the fine solution, one step each (MAX_ITERATIONS)
    assert fine[1] == 1  # order 1 is linear: one Newton step


def test_richardson_estimates_against_the_true_error():
    """Order 0: (fine - coarse)/15 is the fine grid's W/R error within 25 % (RK4's h^4 law), and the
    extrapolated value is at least 10x more accurate.  Order 1: the W/R estimate alone is not
    reliable (the two curves' errors partly cancel: on 32 steps it is 2.7x the error, and
    docs/sizing.md has a design where it is 35x too small), so the curves' own estimate, which
    cannot cancel, must bound the error of the value returned (the extrapolated one)."""
    ref = size_insert(*TYPICAL, method="shooting")
    exact = np.array([ref.W_over_R_order0, ref.W_over_R_order1])
    hopper = TYPICAL[1]
    for steps in (32, 64, 80):
        fast = fast_sizing_function("stress", steps, compiled=False)
        out, _ = _solve(fast, *TYPICAL)
        fine = insert_geometry(out["r_star_fine"], hopper.theta_w_rad, hopper.a)[2]
        coarse = insert_geometry(out["r_star_coarse"], hopper.theta_w_rad, hopper.a)[2]
        estimate, error = (fine - coarse) / 15, exact - fine
        assert abs(error[0] - estimate[0]) <= 0.25 * abs(error[0]), (steps, error, estimate)
        extrapolated = insert_geometry(out["r_star_fine"] + (out["r_star_fine"] - out["r_star_coarse"]) / 15,
                                       hopper.theta_w_rad, hopper.a)[2]
        assert abs(exact[0] - extrapolated[0]) <= 0.1 * abs(error[0])
        curves = out["curve_estimate"]
        # (for order 0 the curves' estimate is the W/R estimate, so the fine error is within 25 % of it)
        assert np.all(np.abs(error) <= 1.25 * curves), (steps, error, curves)
        assert np.all(np.abs(exact - extrapolated) <= curves), (steps, exact - extrapolated, curves)


def test_margins_and_dense_output_are_those_of_the_stage(vm16):
    from hoppercas.model.equations import mapped
    from hoppercas.model.stages import stage

    out, p = _solve(vm16, *TYPICAL)
    st = stage(vm16.stage_names[-1])
    s = np.linspace(0, 1, 17)[None, :]
    assert np.max(np.abs(mapped(st.margins, 17)(s, out["nodes"], p).full() - out["margins"])) <= 1e-14
    rates = mapped(st.rhs, 17)(s, out["nodes"], p).full() / (2 * p[3])
    assert np.max(np.abs(rates - out["rates"])) <= 1e-12
    assert np.all(out["min_margin"] <= out["margins"].min(axis=1) + 1e-15)  # the stages include the nodes
    assert np.all(out["min_margin"] > 0)


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_compiled_and_vm_agree():
    vm = fast_sizing_function("stress", 16, compiled=False)
    compiled = fast_sizing_function("stress", 16, compiled=True)
    assert compiled.compiled and not vm.compiled
    a, _ = _solve(vm, *TYPICAL)
    b, _ = _solve(compiled, *TYPICAL)
    for name in ("u_fine", "u_coarse", "nodes", "margins", "wall_coarse"):
        assert np.max(np.abs(a[name] - b[name])) <= 1e-12, name


def test_shooting_unknowns_and_default_guess(vm16):
    """Newton iterates on ln sigma0, w, z and ln r_up at theta1; the theta1 conditions fix the rest
    (psi0, ln r_down = ln r_top, r* = r_up) by construction, and hold to round-off."""
    p = parameter_vector(*TYPICAL)
    u = vm16.default_guess(p)
    ln_top = math.log(1 / math.sin(math.radians(30)))
    assert vm16.unknown_names == ("ln_sigma0_theta1", "w_theta1", "z_theta1", "ln_r_up0_theta1", "ln_r_up1_theta1")
    assert u == pytest.approx([0, 0, 0, ln_top - 1, ln_top - 1])
    out, _ = _solve(vm16, *TYPICAL)
    names = ("sigma0", "psi0", "w", "z", "ln_r_down0", "ln_r_up0", "ln_r_down1", "ln_r_up1")
    xa = dict(zip(names, out["nodes"][:, 0]))
    assert xa["psi0"] == pytest.approx(-float(psi_wall(p[0], p[1])), abs=1e-15)
    assert xa["ln_r_down0"] == xa["ln_r_down1"] == pytest.approx(ln_top, abs=1e-15)
    assert np.exp([xa["ln_r_up0"], xa["ln_r_up1"]]) == pytest.approx(out["r_star_fine"], rel=1e-15)
    assert np.max(np.abs(out["residual_fine"])) <= RESIDUAL_TOLERANCE  # all ten rows, the fixed ones too


def test_why_the_curves_estimate_is_needed():
    """docs/sizing.md's counterexample (delta 40, mu 0.5, theta_W 40, 128 steps): the order-1 W/R
    estimate is 35x too small, because the two curves' errors partly cancel in W/R; the curves'
    own estimate is not fooled, and rejects the solve."""
    import problems

    scenario = [s for s in problems.family("design_grid") if s.name == "grid_delta40_mu0.5_tw40"][0]
    material, hopper = scenario.build()
    exact = problems.reference(scenario, "size").W_over_R_order1
    out, _ = _solve(fast_sizing_function("stress", 128, compiled=False), material, hopper)
    error = abs(out["W_over_R_fine"][1] - exact)
    assert out["estimate"][1] < 1e-9 < 3e-8 < error
    assert out["curve_estimate"][1] > max(error, 1e-8)  # bounds the error, and exceeds the tolerance
