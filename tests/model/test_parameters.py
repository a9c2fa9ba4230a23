"""One test per validation rule of Material and Hopper."""

import math

import numpy as np
import pytest

from hoppercas import Hopper, Material
from hoppercas.model.equations import psi_wall


def test_angle_and_mu_are_equivalent():
    by_angle = Material(40, wall_friction=23)
    by_mu = Material(40, mu=math.tan(math.radians(23)))
    assert by_mu.wall_friction == pytest.approx(23, abs=1e-12)
    assert by_angle.mu == pytest.approx(by_mu.mu, rel=1e-14)


def test_insert_defaults_to_hopper_friction():
    m = Material(30, mu=0.2)
    assert m.insert_mu == pytest.approx(0.2, rel=1e-14)
    m2 = Material(30, mu=0.2, insert_wall_friction=5)
    assert m2.insert_wall_friction == 5 and m2.mu == pytest.approx(0.2)


@pytest.mark.parametrize("delta", [0, -1, 90, 120])
def test_delta_out_of_range(delta):
    with pytest.raises(ValueError, match=r"delta must lie in \(0, 90\) deg"):
        Material(delta, wall_friction=0)


def test_wall_friction_above_internal_friction():
    with pytest.raises(ValueError, match=r"wall_friction must lie in \[0, 30\] deg, got 30.5"):
        Material(30, wall_friction=30.5)


def test_mu_above_tan_delta():
    with pytest.raises(ValueError, match=r"mu must lie in \[0, tan\(delta\)\]"):
        Material(30, mu=0.6)


def test_negative_mu():
    with pytest.raises(ValueError, match="mu must be >= 0, got -0.1"):
        Material(30, mu=-0.1)


def test_negative_wall_friction_angle():
    with pytest.raises(ValueError, match=r"wall_friction must lie in \[0, 30\] deg, got -1"):
        Material(30, wall_friction=-1)


def test_angle_and_mu_both_given():
    with pytest.raises(ValueError, match="not both"):
        Material(30, wall_friction=10, mu=0.1)


def test_wall_friction_missing():
    with pytest.raises(ValueError, match="wall_friction .* or mu is required"):
        Material(30)


def test_insert_friction_validated_too():
    with pytest.raises(ValueError, match="insert_mu must lie in"):
        Material(30, mu=0.1, insert_mu=1.0)
    with pytest.raises(ValueError, match="insert_wall_friction must lie in"):
        Material(30, mu=0.1, insert_wall_friction=31)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", ["delta", "wall_friction", "mu", "half_angle", "a"])
def test_non_finite(name, bad):
    with pytest.raises(ValueError, match=f"{name} must be finite"):
        if name == "delta":
            Material(bad, wall_friction=0)
        elif name == "wall_friction":
            Material(30, wall_friction=bad)
        elif name == "mu":
            Material(30, mu=bad)
        elif name == "half_angle":
            Hopper(bad)
        else:
            Hopper(30, a=bad)


@pytest.mark.parametrize("bad", ["30", None, True, [30], 1j])
def test_wrong_type(bad):
    with pytest.raises(ValueError, match="delta must be a real number"):
        Material(bad, wall_friction=0)
    with pytest.raises(ValueError, match="half_angle must be a real number"):
        Hopper(bad)


def test_numpy_scalars_accepted():
    m = Material(np.float64(30), mu=np.float32(0.2))
    assert isinstance(m.delta, float)


@pytest.mark.parametrize("half_angle", [0, 90, -5, 100, 1e-9, 0.999, 89.001])
def test_half_angle_out_of_range(half_angle):
    with pytest.raises(ValueError, match=r"^half_angle must lie in \[1, 89\] deg \(the range the solvers answer "
                                         r"reliably\), got "):
        Hopper(half_angle)


@pytest.mark.parametrize("a", [1e300, 1e6 * (1 + 1e-12), 9.99e-5, 1e-9])
def test_a_out_of_the_supported_range(a):
    with pytest.raises(ValueError, match=r"^a must lie in \[0\.0001, 1e\+06\] \(the range the solvers answer "
                                         r"reliably\), got "):
        Hopper(35, a=a)


def test_supported_range_ends_are_included():
    for half_angle, a in ((1.0, 1e-4), (89.0, 1e6), (1, 1), (89, 1)):
        h = Hopper(half_angle, a=a)
        assert (h.half_angle, h.a) == (float(half_angle), float(a))


def test_supported_ranges_have_one_source():
    from hoppercas.model import parameters
    from hoppercas.tasks import sweep

    assert sweep.SUPPORTED_RANGES is parameters.SUPPORTED_RANGES
    assert sweep.check_supported is parameters.check_supported
    assert parameters.SUPPORTED_RANGES == {"half_angle": (1.0, 89.0, " deg"), "a": (1e-4, 1e6, "")}


def test_replace_checks_the_supported_range():
    import dataclasses

    with pytest.raises(ValueError, match="^a must lie in"):
        dataclasses.replace(Hopper(30), a=1e9)


@pytest.mark.parametrize("a", [0, -1])
def test_a_positive(a):
    with pytest.raises(ValueError, match="a must be > 0"):
        Hopper(30, a=a)


def test_frozen():
    m = Material(30, mu=0.2)
    with pytest.raises(AttributeError):
        m.delta = 31


@pytest.mark.parametrize("delta,phi", [(30, 0), (30, 11.3), (40, 23), (40, 39.9)])
def test_psi_w_closed_form_matches_the_wall_condition(delta, phi):
    """(3.6) is the root of T_rθ = μ T_θθ with T from (3.2): sin δ sin 2ψ = μ (1 + sin δ cos 2ψ)."""
    d, mu = math.radians(delta), math.tan(math.radians(phi))
    psi = psi_wall(d, mu)
    assert math.sin(d) * math.sin(2 * psi) == pytest.approx(mu * (1 + math.sin(d) * math.cos(2 * psi)), abs=1e-14)
    assert Material(delta, wall_friction=phi).psi_w_hopper == pytest.approx(psi, abs=0)


def test_psi_w_reaches_stress_singularity_at_phi_equal_delta():
    d = math.radians(30)
    psi = psi_wall(d, math.tan(d))
    assert math.cos(2 * psi) + math.sin(d) == pytest.approx(0, abs=1e-14)
