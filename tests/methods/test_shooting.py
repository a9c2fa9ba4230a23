"""The shooting reference: boundary conditions, symmetry, failures that say why."""


import numpy as np
import pytest

from hoppercas import testing as problems
from hoppercas.status import Status
from hoppercas import Hopper, Material, SolverError, solve_shooting
from hoppercas.methods.shooting import BC_TOLERANCE, DEFAULT_NODES

CONVERGED = [s for s in problems.all_scenarios() if s.expect == "converged" and "fields" in s.tasks]


@pytest.mark.parametrize("scenario", CONVERGED, ids=lambda s: s.name)
def test_boundary_conditions_hold(scenario):
    sol = problems.reference(scenario)
    assert sol.success, sol.message
    assert sol.stages == ("order0", "order1", "velocity")
    for name, res in sol.bc_residuals.items():
        assert np.max(np.abs(res)) <= 1e-9, (name, res)
    assert BC_TOLERANCE <= 1e-9


@pytest.mark.parametrize("scenario", [s for s in CONVERGED if "insert_wall_friction" not in s.material],
                         ids=lambda s: s.name)
def test_order0_symmetry_with_equal_walls(scenario):
    """Equal wall frictions: ψ⁰ odd and σ⁰ even in θ."""
    sol = problems.reference(scenario)
    th = np.linspace(0, scenario.hopper["half_angle"], 9)
    np.testing.assert_allclose(sol.psi0(th), -sol.psi0(-th), atol=1e-8)
    np.testing.assert_allclose(sol.sigma0(th), sol.sigma0(-th), rtol=1e-8)


def test_wall_values_and_normalisation():
    sol = problems.reference(problems.family("delta40")[2])
    m, h = problems.family("delta40")[2].build()
    assert sol.psi0(-h.half_angle) == pytest.approx(-m.psi_w_insert, abs=1e-9)
    assert sol.psi0(h.half_angle) == pytest.approx(m.psi_w_hopper, abs=1e-9)
    assert sol.v_theta1(-h.half_angle) == pytest.approx(0, abs=1e-9)
    assert sol.v_theta1(h.half_angle) == pytest.approx(0, abs=1e-9)
    # ∫ v_r0 dθ = −1 (trapezoid on a fine grid of the interpolant)
    th = np.linspace(-h.half_angle, h.half_angle, 4001)
    assert np.trapezoid(sol.v_r0(th), np.radians(th)) == pytest.approx(-1, abs=1e-6)


def test_traction_condition_2_12_on_the_full_truncated_stress():
    """T_rθ = ±μ T_θθ holds at both walls for T = r T⁰ + r² T¹ at any r (orders separately)."""
    scenario = problems.family("special")[0]  # unequal wall frictions, a = 2
    sol = problems.reference(scenario)
    m, h = scenario.build()
    st = sol.stress([-h.half_angle, h.half_angle])
    for T in (st["T0"], st["T1"]):
        assert T[1, 0] - m.insert_mu * T[2, 0] == pytest.approx(0, abs=1e-9)
        assert T[1, 1] + m.mu * T[2, 1] == pytest.approx(0, abs=1e-9)


def test_unequal_walls_break_the_symmetry():
    sol = problems.reference(problems.family("special")[0])
    assert abs(sol.psi0(10.0) + sol.psi0(-10.0)) > 1e-3


def test_stress_only_task_builds_no_velocity():
    m, h = Material(40, wall_friction=23), Hopper(35)
    sol = solve_shooting(m, h, "order1")
    assert sol.success and sol.stages == ("order0", "order1")
    assert not sol.has("v_r0")
    with pytest.raises(ValueError, match="not solved for"):
        sol.v_r0(0.0)


def test_stagnant_case_keeps_stresses_and_says_why():
    scenario = problems.family("special")[1]
    sol = problems.reference(scenario)
    assert sol.status is Status.VELOCITY_SINGULAR and not sol.success
    assert "singular" in sol.message and "45 deg" in sol.message
    assert sol.stages == ("order0", "order1")
    assert np.max(np.abs(sol.bc_residuals["order0"])) <= 1e-9


def test_no_order0_solution_is_reported():
    sol = problems.reference(problems.family("special")[2])
    assert sol.status is Status.NO_SOLUTION and not sol.success
    assert "no order-0 solution" in sol.message
    assert sol.stages == ()
    with pytest.raises(SolverError, match="no order-0 solution"):
        solve_shooting(*problems.family("special")[2].build(), check=True)


def test_wall_friction_near_delta_still_solves_stresses():
    """Φ within 0.1° of δ: the order-0 IVP fails for part of the σ⁰(θ1) range, the search still finds the root."""
    sol = solve_shooting(Material(30, wall_friction=29.9), Hopper(30), "order1")
    assert sol.success, sol.message
    assert sol.max_bc_residual <= 1e-9
    assert sol.iterations["order0"] > 5


def test_interpolant_rejects_out_of_range_theta():
    sol = problems.reference(problems.family("delta40")[0])
    with pytest.raises(ValueError, match="theta must lie between the walls"):
        sol.sigma0(36.0)


def test_interpolant_is_fourth_order_and_accurate_at_default_nodes():
    """Hermite interpolant at the midpoints of its grid vs a solve with nodes on those midpoints."""
    m, h = Material(40, wall_friction=23), Hopper(35)
    errors = {}
    for nodes in (65, 129, DEFAULT_NODES):
        coarse = solve_shooting(m, h, nodes=nodes)
        fine = solve_shooting(m, h, nodes=2 * nodes - 1)
        between = np.degrees(fine.theta[1::2])
        errors[nodes] = np.max(np.abs(coarse.state(between) - fine.states[:, 1::2]))
    assert 3.5 < np.log2(errors[65] / errors[129]) < 4.5
    assert errors[DEFAULT_NODES] <= 2e-9


def test_bad_arguments():
    m, h = Material(30, mu=0.2), Hopper(40)
    with pytest.raises(ValueError, match="task must be one of"):
        solve_shooting(m, h, "order2")
    with pytest.raises(ValueError, match="rtol must be"):
        solve_shooting(m, h, rtol=0.1)
    with pytest.raises(ValueError, match="nodes must be"):
        solve_shooting(m, h, nodes=3)
    with pytest.raises(ValueError, match="material must be"):
        solve_shooting({"delta": 30}, h)
