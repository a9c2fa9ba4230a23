"""The equations module against the paper where the paper is right, and where it is not."""

import math

import numpy as np
import pytest

from hoppercas.model import named


@pytest.fixture(scope="module")
def fn():
    return named.functions()


def _p(delta=30.0, mu=0.2, theta_w=40.0, a=1.0):
    return [math.radians(delta), mu, mu, math.radians(theta_w), a]


STATES = [(1.3, 0.2, 0.3, -0.2, 0.1), (0.7, -0.4, -0.1, 0.5, -0.3), (2.0, 0.05, 0.0, 0.0, 0.5)]


@pytest.mark.parametrize("sigma0,psi0,w,z,theta", STATES)
@pytest.mark.parametrize("delta,a", [(30.0, 1.0), (40.0, 2.5)])
def test_order0_rhs_is_paper_3_5(fn, sigma0, psi0, w, z, theta, delta, a):
    p = _p(delta, a=a)
    sd = math.sin(p[0])
    c2, s2 = math.cos(2 * psi0), math.sin(2 * psi0)
    M = np.array([[-sd * s2, -2 * sigma0 * sd * c2], [1 + sd * c2, -2 * sigma0 * sd * s2]])
    rhs = np.array([-math.cos(theta) - sigma0 * (1 - 3 * sd * c2), math.sin(theta) + 3 * sigma0 * sd * s2])
    got = fn["order0_rhs"](theta, [sigma0, psi0], p).full().ravel()
    np.testing.assert_allclose(got, np.linalg.solve(M, rhs), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("sigma0,psi0,w,z,theta", STATES)
@pytest.mark.parametrize("delta,a", [(30.0, 1.0), (40.0, 2.5)])
def test_order1_rhs_is_appendix_rows_3_4(fn, sigma0, psi0, w, z, theta, delta, a):
    """Rows 3-4 of (3.15) with the Appendix's coefficients (u, v read as w, z) agree with our derivation."""
    p = _p(delta, a=a)
    sd = math.sin(p[0])
    c2, s2 = math.cos(2 * psi0), math.sin(2 * psi0)
    st, ct = math.sin(theta), math.cos(theta)
    A, B, C, D = -sd * s2, -2 * sigma0 * sd * c2, 1 + sd * c2, -2 * sigma0 * sd * s2
    E, F = sd, -sd**2 / (2 * a) * st * c2
    G = -2 * w * s2 + 2 * z * c2 + sd**2 / a * sigma0 * st * s2
    H, I = c2 + sd, s2
    K, L = sigma0 * (1 - 3 * sd * c2), -3 * sigma0 * sd * s2
    Mc = w * (4 * sd - 2 * c2) - 2 * z * s2 + sigma0 / a * sd**2 * (math.sin(theta + 2 * psi0) + st * c2)
    N = -sd**2 / (2 * a) * sigma0 * ct * c2 - 4 * z * sd + sigma0 / a * sd**2 * math.cos(theta + 2 * psi0)
    M4 = np.array([[A, B, 0, 0], [C, D, 0, 0], [0, 0, 0, E], [F, G, H, I]])
    rhs = np.array([-ct - K, st - L, -Mc, -N])
    got = fn["order1_rhs"](theta, [sigma0, psi0], [w, z], p).full().ravel()
    np.testing.assert_allclose(got, np.linalg.solve(M4, rhs)[2:], rtol=1e-12, atol=1e-12)


def test_T1_phiphi_differs_from_the_appendix_misprint(fn):
    """T¹φφ = σ¹ + (3 sinθ / 2a) σ⁰ sinδ cos2ψ⁰ from (2.9), not the Appendix's 1/3."""
    sigma0, psi0, w, z, theta = STATES[0]
    p = _p()
    T0, T1, s1 = fn["stress"](theta, [sigma0, psi0], [w, z], p)
    T1 = T1.full().ravel()
    excess = math.sin(theta) * sigma0 * math.sin(p[0]) * math.cos(2 * psi0)
    assert T1[3] == pytest.approx(float(s1) + 1.5 * excess, abs=1e-14)
    assert abs(T1[3] - (float(s1) + excess / 3)) > 1e-3
    # (3.7): p¹ = σ¹ + (sinθ/2a) σ⁰ sinδ cos2ψ⁰
    assert (T1[0] + T1[2] + T1[3]) / 3 == pytest.approx(float(s1) + 0.5 * excess, abs=1e-14)


def test_sigma1_matches_notes(fn):
    sigma0, psi0, w, z, theta = STATES[1]
    p = _p(40, a=2.0)
    sd = math.sin(p[0])
    expected = (w * math.cos(2 * psi0) + z * math.sin(2 * psi0)) / sd \
        - math.sin(theta) / (2 * 2.0) * sigma0 * sd * math.cos(2 * psi0)
    assert float(fn["stress"](theta, [sigma0, psi0], [w, z], p)[2]) == pytest.approx(expected, abs=1e-14)


def test_velocity_rhs_first_order_flow_rule_is_not_printed_3_13(fn):
    """Our v_r¹' carries the −2z/(σ⁰ sinδ cos2ψ⁰) term that the printed (3.13) lacks."""
    sigma0, psi0, w, z, theta = STATES[0]
    p = _p()
    xv = [0.8, 0.1, 0.05, 0.0]
    got = fn["velocity_rhs"](theta, [sigma0, psi0], [w, z], xv, p).full().ravel()
    sd, c2, s2, t2 = math.sin(p[0]), math.cos(2 * psi0), math.sin(2 * psi0), math.tan(2 * psi0)
    v_r0, v_r1, v_t1 = xv[:3]
    dvt1 = -v_r1 - math.sin(theta) * v_r0
    assert got[0] == pytest.approx(-2 * t2 * v_r0, abs=1e-14)  # (3.12)
    assert got[2] == pytest.approx(dvt1, abs=1e-14)  # (3.14)
    printed = v_t1 - 2 * t2 * (dvt1 + v_r1) - s2 / (sigma0 * sd * c2**2) * (
        2 * w + math.sin(theta) * sigma0 * sd * c2) * v_r0
    assert abs(got[1] - printed) > 1e-2
    q = 0.5 * math.sin(theta) * sigma0 * sd * c2
    k1 = -z / (sigma0 * sd * c2) + s2 * (w - q) / (sigma0 * sd * c2**2)
    assert got[1] == pytest.approx(v_t1 - 2 * t2 * (dvt1 + v_r1) + 2 * k1 * v_r0, abs=1e-13)
    assert got[3] == v_r0


def test_order0_singularity_is_3_20(fn):
    """The order-0 system blows up where cos 2ψ⁰ + sin δ = 0."""
    delta = math.radians(30)
    psi_sing = 0.5 * math.acos(-math.sin(delta))
    p = _p(30)
    near = [np.abs(fn["order0_rhs"](0.1, [1.0, psi_sing - eps], p).full()).max() for eps in (1e-3, 1e-5)]
    assert near[1] > 50 * near[0]


def test_stress_characteristic_slopes_equal_the_trigonometric_form(fn):
    """The algebraic slopes (docs/derivation.md §6) equal −tan(ε + ψ), tan(ε − ψ) with ψ from atan2 of T."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        delta, theta, a = math.radians(rng.uniform(20, 50)), math.radians(rng.uniform(-40, 40)), rng.uniform(0.5, 2)
        x0 = [rng.uniform(0.5, 3), math.radians(rng.uniform(-40, 40))]
        x1 = list(rng.uniform(-2, 2, 2))
        r = rng.uniform(0.05, 1.5)
        p = [delta, 0.2, 0.2, math.radians(30), a]
        eps = math.pi / 4 - delta / 2
        for order in (0, 1):
            T0, T1, _ = (np.asarray(v.full()).ravel() for v in fn["stress"](theta, x0, x1, p))
            T = r * T0 + (r**2 * T1 if order == 1 else 0)
            psi = 0.5 * math.atan2(-T[1], -(T[0] - T[2]) / 2)
            if min(math.cos(eps + psi), math.cos(eps - psi)) < 0.05:
                continue  # near a vertical slope: both forms are large and ill-conditioned
            down, up, m_down, m_up = (float(v) for v in fn[f"characteristic_stress_order{order}"](
                math.log(r), theta, x0, x1, p))
            assert down == pytest.approx(-math.tan(eps + psi), rel=1e-12, abs=1e-12)
            assert up == pytest.approx(math.tan(eps - psi), rel=1e-12, abs=1e-12)
            assert (m_down, m_up) == pytest.approx((math.cos(eps + psi), math.cos(eps - psi)), abs=1e-14)


def test_stress_characteristic_margins_equal_the_trigonometric_form_on_both_sides_of_zero(fn):
    """The algebraic margins (docs/derivation.md §6) are cos(ε ± ψ), also where a curve is inadmissible (< 0)."""
    rng = np.random.default_rng(11)
    signs = set()
    for _ in range(200):
        delta, theta = math.radians(rng.uniform(20, 50)), math.radians(rng.uniform(-40, 40))
        x0 = [rng.uniform(0.5, 3), math.radians(rng.uniform(-89, 89))]
        p = [delta, 0.2, 0.2, math.radians(30), 1.0]
        eps = math.pi / 4 - delta / 2
        T0 = np.asarray(fn["stress"](theta, x0, [0, 0], p)[0].full()).ravel()
        psi = 0.5 * math.atan2(-T0[1], -(T0[0] - T0[2]) / 2)
        _, _, m_down, m_up = (float(v) for v in fn["characteristic_stress_order0"](0.0, theta, x0, [0, 0], p))
        assert (m_down, m_up) == pytest.approx((math.cos(eps + psi), math.cos(eps - psi)), abs=1e-13)
        signs.update((m_down > 0, m_up > 0))
    assert signs == {True, False}  # both admissible and inadmissible points were tested
