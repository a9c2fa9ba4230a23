"""Characteristics: order-0 closed forms, tracing, explicit breakdown."""

import math

import numpy as np
import pytest

from hoppercas.status import Status
from hoppercas import testing as problems
from hoppercas import Hopper, Material, solve_shooting
from hoppercas.tasks.characteristics import trace_characteristic


@pytest.fixture(scope="module")
def fields():
    return problems.reference(problems.family("fig41")[4], "order1")  # delta 30, theta_W 40, mu 0.2


def _simpson(y, x):
    h = (x[-1] - x[0]) / (len(x) - 1)
    return h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())


@pytest.mark.parametrize("family", ["downstream", "upstream"])
def test_order0_stress_characteristic_is_a_quadrature(fields, family):
    """At order 0, ln r(θ2) − ln r(θ1) = ∓∫ tan(ε ± ψ⁰) dθ (4.6); independent of the start."""
    m = fields.material
    eps = math.pi / 4 - m.delta_rad / 2
    th = np.linspace(-fields.hopper.half_angle, fields.hopper.half_angle, 2001)
    psi = fields.psi0(th)
    integrand = -np.tan(eps + psi) if family == "downstream" else np.tan(eps - psi)
    expected = _simpson(integrand, np.radians(th))
    for r0 in (0.3, 1.5):
        curve = trace_characteristic(fields, r0, family, order=0)
        assert curve.success, curve.message
        assert math.log(curve.r_wall / r0) == pytest.approx(expected, abs=1e-9)


def test_order0_velocity_characteristic_is_4_5(fields):
    th = np.linspace(-fields.hopper.half_angle, fields.hopper.half_angle, 2001)
    expected = _simpson(-np.tan(math.pi / 4 + fields.psi0(th)), np.radians(th))
    curve = trace_characteristic(fields, 1.0, "downstream", order=0, kind="velocity")
    assert math.log(curve.r_wall) == pytest.approx(expected, abs=1e-9)


def test_order1_curve_tends_to_order0_as_r_shrinks(fields):
    """The correction is O(r/a): the gap between orders shrinks linearly with the start radius."""
    gaps = []
    for r0 in (1e-2, 1e-3):
        c0 = trace_characteristic(fields, r0, "downstream", order=0)
        c1 = trace_characteristic(fields, r0, "downstream", order=1)
        gaps.append(abs(math.log(c1.r_wall / c0.r_wall)))
    assert gaps[0] / gaps[1] == pytest.approx(10, rel=0.05)


def test_downstream_goes_down_upstream_goes_up(fields):
    down = trace_characteristic(fields, 1.0, "downstream")
    up = trace_characteristic(fields, 1.0, "upstream")
    assert down.r_wall < 1.0 < up.r_wall
    assert down.theta_deg[0] == pytest.approx(-40) and down.theta_deg[-1] == pytest.approx(40)


def test_breakdown_is_explicit():
    """δ = 45°, θW = 40°: from the insert top (r/a = 1.56) the order-1 upstream curve turns radial."""
    sol = solve_shooting(Material(45, mu=0.2), Hopper(40), "order1")
    r_top = 1 / math.sin(math.radians(40))
    curve = trace_characteristic(sol, r_top, "upstream", order=1)
    assert curve.status is Status.BREAKDOWN and not curve.success
    assert "leaves its admissible range" in curve.message and "undefined" in curve.message
    with pytest.raises(ValueError, match="did not reach the hopper wall"):
        curve.r_wall
    assert trace_characteristic(sol, r_top, "upstream", order=0).success


def test_velocity_characteristics_fail_in_a_stagnant_zone():
    sol = problems.reference(problems.family("special")[1], "order1")
    curve = trace_characteristic(sol, 1.0, "downstream", order=0, kind="velocity")
    assert curve.status is Status.BREAKDOWN and "45 deg" in curve.message


def test_bad_arguments(fields):
    with pytest.raises(ValueError, match="r_start must be"):
        trace_characteristic(fields, -1.0)
    with pytest.raises(ValueError, match="family must be"):
        trace_characteristic(fields, 1.0, "sideways")
    with pytest.raises(ValueError, match="kind must be"):
        trace_characteristic(fields, 1.0, kind="shear")
    with pytest.raises(ValueError, match="order must be"):
        trace_characteristic(fields, 1.0, order=2)
    order0_only = problems.reference(problems.family("fig41")[4], "order0")
    with pytest.raises(ValueError, match="needs the order-1 stress fields"):
        trace_characteristic(order0_only, 1.0, order=1)
