"""The insert's geometry (hoppercas.model.geometry) against formulas written out independently here,
on floats, arrays and CasADi expressions, and its uses: every place that needs r_top, θ(s), R, W or
W/R reads this module."""

import math

import casadi as ca
import numpy as np
import pytest

from hoppercas.model import equations, geometry, named, stages
from hoppercas.model.parameters import Hopper, Material, parameter_vector

ANGLES_DEG = (1.0, 12.5, 30.0, 45.0, 60.0, 89.0)


def _meridian_point(r, theta, a):
    """(distance from the axis, height above O) of (r, θ): docs/notation.md's definition of the frame."""
    return a + r * math.sin(theta), r * math.cos(theta)


@pytest.mark.parametrize("theta_w_deg", ANGLES_DEG)
@pytest.mark.parametrize("a", (1e-4, 0.37, 1.0, 2.5, 1e6))
def test_r_top_is_where_the_insert_wall_meets_the_axis(theta_w_deg, a):
    tw = math.radians(theta_w_deg)
    r = geometry.r_top(tw, a)
    x, z = _meridian_point(r, -tw, a)
    assert abs(x) <= 1e-12 * a and z > 0  # on the axis, above O
    assert r == pytest.approx(math.hypot(a, a / math.tan(tw)), rel=1e-14)  # O to the apex, by Pythagoras


@pytest.mark.parametrize("theta_w_deg", ANGLES_DEG)
def test_theta_of_s_maps_the_gap_and_its_inverse_undoes_it(theta_w_deg):
    tw = math.radians(theta_w_deg)
    assert geometry.theta_of_s(0.0, tw) == -tw and geometry.theta_of_s(1.0, tw) == tw
    assert geometry.theta_of_s(0.5, tw) == 0.0
    s = np.linspace(0.0, 1.0, 101)
    theta = geometry.theta_of_s(s, tw)
    assert np.allclose(theta, np.linspace(-tw, tw, 101), rtol=0, atol=1e-15)
    assert np.allclose(geometry.s_of_theta(theta, tw), s, rtol=0, atol=1e-15)
    # dθ/ds by a central difference of θ(s): exact for an affine map
    h = 1e-3
    assert (geometry.theta_of_s(0.3 + h, tw) - geometry.theta_of_s(0.3 - h, tw)) / (2 * h) == \
        pytest.approx(geometry.dtheta_ds(tw), rel=1e-12)
    assert geometry.dtheta_ds(tw) == tw - (-tw)


@pytest.mark.parametrize("theta_w_deg", ANGLES_DEG)
@pytest.mark.parametrize("fraction", (0.05, 0.3, 0.7, 0.95))
def test_insert_geometry_from_the_bottom_edge(theta_w_deg, fraction):
    """R and W from the bottom edge's position in the meridian plane (not from the formulas coded)."""
    a, tw = 1.7, math.radians(theta_w_deg)
    r_star = fraction * a / math.sin(tw)
    x_edge, z_edge = _meridian_point(r_star, -tw, a)  # bottom edge of the insert, on θ1
    x_wall = a + (z_edge / math.cos(tw)) * math.sin(tw)  # the hopper wall θ2 at the same height
    R, W, ratio = geometry.insert_geometry(r_star, tw, a)
    assert R == pytest.approx(x_edge, rel=1e-13)
    assert W == pytest.approx(x_wall - x_edge, rel=1e-13)
    assert ratio == pytest.approx(W / R, rel=1e-15) and ratio == geometry.w_over_r(r_star, tw, a)
    assert geometry.base_radius(r_star, tw, a) == R
    # W/R at fixed r*/a does not depend on a
    assert geometry.w_over_r(r_star * 3.0, tw, a * 3.0) == pytest.approx(ratio, rel=1e-14)
    # d(W/R)/d ln r* by a central difference
    h = 1e-6
    numeric = (geometry.w_over_r(r_star * math.exp(h), tw, a)
               - geometry.w_over_r(r_star * math.exp(-h), tw, a)) / (2 * h)
    assert geometry.w_over_r_log_derivative(ratio, R, a) == pytest.approx(numeric, rel=1e-7)


def test_the_same_bits_on_floats_arrays_and_casadi():
    """The compiled fast path and the Python post-processing compute the same numbers."""
    tw, a, r_star = math.radians(37.3), 1.3, 0.41
    sx_tw, sx_a, sx_r = ca.SX.sym("tw"), ca.SX.sym("a"), ca.SX.sym("r")
    f = ca.Function("g", [sx_r, sx_tw, sx_a], [*geometry.insert_geometry(sx_r, sx_tw, sx_a),
                                                 geometry.r_top(sx_tw, sx_a)])
    values = [float(v) for v in f(r_star, tw, a)]
    assert values == [*geometry.insert_geometry(r_star, tw, a), geometry.r_top(tw, a)]
    arrays = geometry.insert_geometry(np.array([r_star, 2 * r_star]), tw, a)
    assert [float(v[0]) for v in arrays] == values[:3]
    assert float(geometry.r_top(np.array([tw]), a)[0]) == geometry.r_top(tw, a)
    s = ca.SX.sym("s")
    theta = ca.Function("t", [s, sx_tw], [geometry.theta_of_s(s, sx_tw)])
    assert float(theta(0.37, tw)) == geometry.theta_of_s(0.37, tw)


def test_one_definition_used_everywhere():
    """The re-exports and adapters are the module's functions, and the results read them."""
    assert equations.r_top is geometry.r_top and equations.insert_geometry is geometry.insert_geometry
    h = Hopper(33.0, a=2.0)
    assert h.r_top == geometry.r_top(h.theta_w_rad, h.a)
    p = parameter_vector(Material(40, mu=0.2), h)
    assert stages.r_top(p) == geometry.r_top(p[equations.THETA_W], p[equations.A_SCALE])
    from hoppercas.tasks.sizing import insert_geometry
    assert insert_geometry is geometry.insert_geometry


def test_the_stages_integrate_in_the_stretched_angle():
    """A stage's right-hand side in s is dθ/ds times the one in θ, at θ(s)."""
    p = parameter_vector(Material(40, mu=0.2), Hopper(30))
    st = stages.stage("order0")
    fn = named.functions()["order0_rhs"]
    x = [1.3, 0.1]
    for s in (0.0, 0.25, 0.8):
        theta = geometry.theta_of_s(s, p[equations.THETA_W])
        expected = geometry.dtheta_ds(p[equations.THETA_W]) * fn(theta, x, p).full().ravel()
        assert np.allclose(st.rhs(s, x, p).full().ravel(), expected, rtol=1e-14, atol=0)
