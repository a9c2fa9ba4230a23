"""Stagnant zones: θ* where ψ⁰ reaches 45°, Fig. 4.4's trends, the stiff cases near Φ = δ."""

import math

import numpy as np
import pytest

from hoppercas.status import Status

from hoppercas import Hopper, Material
from hoppercas.tasks.stagnant import stagnant_zone

HOPPER = Hopper(30)  # Fig. 4.4


@pytest.mark.parametrize("delta,phi", [(30, 15), (40, 25), (22.5, 14)])
def test_no_stagnant_zone_below_45(delta, phi):
    res = stagnant_zone(Material(delta, wall_friction=phi), HOPPER)
    assert res.success and res.psi_w_deg < 45
    assert res.has_stagnant_zone is False and res.theta_star_deg == 30


@pytest.mark.parametrize("delta,phi", [(30, 27), (40, 36), (40, 39), (22.5, 21)])
def test_theta_star_is_where_psi0_is_45(delta, phi):
    res = stagnant_zone(Material(delta, wall_friction=phi), HOPPER)
    assert res.success and res.has_stagnant_zone
    assert 0 < res.theta_star_deg < 30
    assert res.fields.psi0(res.theta_star_deg) == pytest.approx(math.pi / 4, abs=1e-10)


def test_stagnant_zone_exactly_when_psi_w_exceeds_45():
    for delta in (25, 35):
        for phi in np.linspace(0.3 * delta, delta - 0.5, 7):
            res = stagnant_zone(Material(delta, wall_friction=float(phi)), HOPPER)
            assert res.has_stagnant_zone == (res.psi_w_deg > 45), (delta, phi)


def _critical_friction(delta, steps=8):
    """The wall friction angle (deg) where a stagnant zone appears, by bisection of the solver's own
    verdict over [δ/2, δ − 1°] (to (δ/2) / 2^steps; the verdict is monotone in Φ: Fig. 4.4), by the default
    method (its answers are re-checked; the reference's agreement is tested below)."""
    def has(phi):
        return stagnant_zone(Material(delta, wall_friction=phi), HOPPER).has_stagnant_zone

    lo, hi = 0.5 * delta, delta - 1.0
    assert not has(lo) and has(hi)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if has(mid) else (mid, hi)
    return hi


@pytest.mark.slow
def test_paper_trends():
    """Width of the stagnant part grows with wall friction; the critical friction grows with δ."""
    thetas = [stagnant_zone(Material(40, wall_friction=phi), HOPPER, method="shooting").theta_star_deg
              for phi in (34, 36, 38, 39.5)]
    assert np.all(np.diff(thetas) < 0)
    critical = [_critical_friction(delta) for delta in (22.5, 30, 40)]
    assert np.all(np.diff(critical) > 0)


@pytest.mark.parametrize("delta", [22.5, 30, 40])
def test_stiff_end_of_each_curve(delta):
    """Φ within 0.01° of δ: the order-0 problem is stiff; shooting still solves it."""
    res = stagnant_zone(Material(delta, wall_friction=delta - 0.01), HOPPER)
    assert res.success, res.message
    assert res.fields.max_bc_residual <= 1e-9
    assert 0 < res.theta_star_deg < 30


def test_wall_friction_equal_to_delta_has_no_solution():
    res = stagnant_zone(Material(30, wall_friction=30), HOPPER)
    assert res.status is Status.NO_SOLUTION and "stress singularity" in res.message and res.theta_star_deg is None


@pytest.mark.parametrize("delta,phi", [(30, 27), (40, 36), (30, 29.99)])
def test_auto_agrees_with_shooting(delta, phi):
    m = Material(delta, wall_friction=phi)
    a, b = stagnant_zone(m, HOPPER, method="shooting"), stagnant_zone(m, HOPPER)
    assert b.success, b.message
    assert b.theta_star_deg == pytest.approx(a.theta_star_deg, abs=1e-6)


def test_nlp_at_the_stiff_end_is_right_or_fails_explicitly():
    m = Material(40, wall_friction=39.99)
    res = stagnant_zone(m, HOPPER, method="nlp")
    if res.success:
        assert res.theta_star_deg == pytest.approx(stagnant_zone(m, HOPPER).theta_star_deg, abs=1e-6)
    else:
        assert res.status in (Status.NOT_CONVERGED, Status.RECHECK_FAILED) and res.theta_star_deg is None
        assert "order0" in res.message
