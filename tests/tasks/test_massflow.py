"""Jenike's mass-flow limit of a bare cone (hoppercas.model.cone, hoppercas.tasks.massflow)."""

from __future__ import annotations

import json
import math
import os

import casadi as ca
import numpy as np
import pytest

from hoppercas.status import Status
from hoppercas.cli import main
from hoppercas.model import cone, named
from hoppercas.model.parameters import Material
from hoppercas.tasks import massflow as mf
from hoppercas.tasks.massflow import closed_form_deg, mass_flow_limit, mass_flow_verdict

#: NLP (RK4, 40 x 8 steps in ln θ) against shooting (CVODES 1e-12): measured ≤ 2.5e-7 over the docs grid.
AGREEMENT_RTOL = 1e-6


@pytest.fixture(scope="module")
def limit_40_20():
    return mass_flow_limit(40, 20, method="shooting")


# --- the equations ------------------------------------------------------------------------------

def test_planar_limit_is_the_papers_order0_system():
    """Without the hoop/cot θ terms the cone equations are (3.5): same θ, same ψ, no hoop closure left."""
    rng = np.random.default_rng(7)
    planar = cone.functions()["rhs_planar"]
    order0 = named.functions()["order0_rhs"]
    for _ in range(50):
        theta, delta = rng.uniform(-1.2, 1.2), rng.uniform(0.2, 1.3)
        x = [rng.uniform(0.05, 5.0), rng.uniform(-0.7, 0.7)]
        p = [delta, rng.uniform(0, 0.5), rng.uniform(0, 0.5), rng.uniform(0.1, 1), rng.uniform(0.5, 2)]
        a = np.array(planar(theta, x, delta)).ravel()
        b = np.array(order0(theta, x, p)).ravel()
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_documented_explicit_rhs():
    """The explicit 2x2 system in docs/massflow.md (§2) equals the chain-rule right-hand side."""
    rng = np.random.default_rng(3)
    rhs = cone.functions()["rhs"]
    for _ in range(20):
        th, d = rng.uniform(0.05, 1.4), rng.uniform(0.3, 1.2)
        sig, psi = rng.uniform(0.05, 3), rng.uniform(-0.6, 0.6)
        S, c2, s2, cot = math.sin(d), math.cos(2 * psi), math.sin(2 * psi), 1 / math.tan(th)
        A = np.array([[-S * s2, -2 * S * sig * c2], [1 + S * c2, -2 * S * sig * s2]])
        b = -np.array([sig * (1 - S - 4 * S * c2) - sig * S * s2 * cot + math.cos(th),
                       -4 * sig * S * s2 - sig * S * (1 - c2) * cot - math.sin(th)])
        np.testing.assert_allclose(np.array(rhs(th, [sig, psi], d)).ravel(), np.linalg.solve(A, b), rtol=1e-10)


def test_series_start_orders():
    """The series (ψ1, σ2, ψ3) leaves equilibrium residuals O(θ⁴) (radial) and O(θ³) (meridional)."""
    d, s0 = math.radians(40), 0.0237
    psi1, sigma2, psi3 = (float(c) for c in cone.series_coefficients(s0, d))
    th, X, DX = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("dx", 2)
    T = cone.stress(X, d)
    E = ca.Function("E", [th, X, DX], [cone.equilibrium(th, T, ca.mtimes(ca.jacobian(T, X), DX))])

    def residual(t):
        x = np.array(cone.functions()["series"](s0, t, d)).ravel()
        return np.abs(np.array(E(t, x, [2 * sigma2 * t, psi1 + 3 * psi3 * t**2])).ravel())

    r1, r2 = residual(4e-3), residual(2e-3)
    assert r1[0] / r2[0] > 14  # 2⁴ = 16
    assert r1[1] / r2[1] > 7   # 2³ = 8


def test_uniform_direction_field_solves_the_cone_equations():
    """ψ = χ − θ, σ = sin θ /(2 sin δ sin 2χ), cos 2χ = −(1 − sin δ)/(2 sin δ): the branch end (docs §5)."""
    rhs = cone.functions()["rhs"]
    for delta_deg in (35, 50, 70):
        d = math.radians(delta_deg)
        S = math.sin(d)
        chi = 0.5 * math.acos(-(1 - S) / (2 * S))
        for th in (0.1, 0.3, 0.6):
            x = [math.sin(th) / (2 * S * math.sin(2 * chi)), chi - th]
            np.testing.assert_allclose(np.array(rhs(th, x, d)).ravel(),
                                       [math.cos(th) / (2 * S * math.sin(2 * chi)), -1.0], rtol=1e-10, atol=1e-12)


# --- the limit ----------------------------------------------------------------------------------

@pytest.mark.parametrize("delta, phi", [(40, 20), (30, 10), (60, 10), (50, 30)])
def test_nlp_and_shooting_agree(delta, phi):
    s = mass_flow_limit(delta, phi, method="shooting")
    n = mass_flow_limit(delta, phi, method="nlp")
    assert s.success and n.success and s.limit == n.limit == "fold"
    assert abs(n.theta_max_deg - s.theta_max_deg) <= AGREEMENT_RTOL * s.theta_max_deg
    assert abs(n.sigma_axis - s.sigma_axis) <= 1e-4 * s.sigma_axis


def test_known_value_and_fold_conditions(limit_40_20):
    r = limit_40_20
    assert r.success and r.limit == "fold"
    assert 25 < r.theta_max_deg < 30  # Jenike's conical chart, δ = 40°, Φ_w = 20°: roughly 25–30°
    assert abs(r.fold_slope_rad) <= 1e-9  # dθW/d ln σ(0) = 0
    assert r.fold_curvature_rad < 0 and r.wall_psi_slope < 0
    # the field meets both boundary conditions and stays off the stress singularity
    assert abs(r.psi_deg[0]) < 1.0 and abs(r.psi_deg[-1] - r.psi_w_deg) < 1e-8
    assert np.all(np.cos(2 * np.radians(r.psi_deg)) + math.sin(math.radians(40)) > 0)
    assert r.theta_deg[-1] == pytest.approx(r.theta_max_deg, rel=1e-12)


def test_two_fields_below_the_limit_none_above(limit_40_20):
    """At θW = θ_max − 0.05° two σ(0) give ψ(θW) = ψ_w; at θ_max + 0.05° none does."""
    m = Material(40, wall_friction=20)
    theta0 = cone.start_angle(limit_40_20.sigma_axis, m.delta_rad)
    q = np.array([m.delta_rad, m.mu, theta0])
    z_star = math.log(limit_40_20.sigma_axis)

    def root(theta_w, z):
        for _ in range(40):
            r, J, _ = mf.fold_residual(theta_w, z, q)
            z -= r[0] / J[0, 1]
        return z, abs(r[0])

    below = math.radians(limit_40_20.theta_max_deg - 0.05)
    (z1, r1), (z2, r2) = root(below, z_star - 0.4), root(below, z_star + 0.4)
    assert r1 < 1e-12 and r2 < 1e-12 and z1 < z_star < z2
    above = math.radians(limit_40_20.theta_max_deg + 0.05)
    gaps = [mf.fold_residual(above, z, q)[0][0] for z in z_star + np.linspace(-1.5, 1.5, 31)]
    assert max(gaps) < 0  # ψ(θW) < ψ_w for every start value: no field reaches the wall condition


def test_stage_boundary_conditions_hold_at_the_limit(limit_40_20):
    """The cone Stage's bc (series start at θ0, ψ(θW) = ψ_w) vanishes on the shooting field at the limit."""
    st = cone.cone_stage()
    r = limit_40_20
    assert r.theta0_deg == pytest.approx(r.theta_deg[0], rel=1e-14)
    theta0 = math.radians(r.theta0_deg)
    p = [math.radians(40), 0.0, math.tan(math.radians(20)), math.radians(r.theta_max_deg), theta0]
    xa = [r.sigma[0], math.radians(r.psi_deg[0])]
    xb = [r.sigma[-1], math.radians(r.psi_deg[-1])]
    assert np.max(np.abs(np.array(st.bc(xa, xb, p, [r.sigma_axis])))) < 1e-12
    assert st.n_unknown + st.n_free == 3 and st.bc.size1_out(0) == 3  # 2 states + σ(0): square at fixed θW


def test_series_start_angle_does_not_matter(monkeypatch, limit_40_20):
    monkeypatch.setattr(cone, "SERIES_EPSILON", 2e-3)
    r = mass_flow_limit(40, 20, method="shooting")
    assert r.theta_max_deg == pytest.approx(limit_40_20.theta_max_deg, rel=1e-9)
    assert r.theta0_deg < 0.5 * limit_40_20.theta0_deg


def test_trend_and_closed_form_difference():
    """θ_max falls with Φ_w and (at fixed Φ_w ≤ 15°) with δ; 0 ≤ θ_max − θ_c ≤ 1.2° (docs table)."""
    grid = {(d, f): mass_flow_limit(d, f) for d in (40, 50, 60) for f in (5, 15, 25)}
    assert all(r.success for r in grid.values())
    for d in (40, 50, 60):
        t = [grid[d, f].theta_max_deg for f in (5, 15, 25)]
        assert t[0] > t[1] > t[2]
    for f in (5, 15):  # at Φ_w = 25° the δ-dependence is flat and not monotone (docs table)
        t = [grid[d, f].theta_max_deg for d in (40, 50, 60)]
        assert t[0] > t[1] > t[2]
    for r in grid.values():
        assert -1e-9 <= r.theta_max_deg - r.closed_form_deg <= 1.2


def test_branch_end_is_the_closed_form():
    """Where the branch has no fold above it, θ_max = θ_c, checked by CVODES at σ(0) = 1e-7 σ_hi."""
    r = mass_flow_limit(70, 30, method="shooting")
    assert r.success and r.limit == "branch_end"
    assert r.theta_max_deg == pytest.approx(r.closed_form_deg, rel=1e-14)
    assert r.branch_end_deg == pytest.approx(r.closed_form_deg, rel=1e-8)
    assert r.fold_slope_rad is None and r.fold_curvature_rad is None and r.wall_psi_slope < 0
    m = Material(40, wall_friction=20)
    theta, _ = mf.branch_angle(m, 1e-6 * mf.sigma_upper(math.sin(m.delta_rad)), math.radians(27.0))
    assert math.degrees(theta) == pytest.approx(closed_form_deg(40, 20), rel=1e-8)


def test_no_solution_and_singular_wall():
    r = mass_flow_limit(60, 50)
    assert r.status is Status.NO_SOLUTION and r.theta_max_deg is None and r.mass_flow is None
    r = mass_flow_limit(40, 40)
    assert r.status is Status.NO_SOLUTION and "singularity" in r.message


def test_verdict(limit_40_20):
    m = Material(40, wall_friction=20)
    assert mass_flow_verdict(m, 20) is True
    assert mass_flow_verdict(m, 30) is False
    assert mass_flow_limit(40, 20, half_angle=27).mass_flow is True
    assert mass_flow_verdict(Material(60, wall_friction=50), 10) is None


@pytest.mark.parametrize("kwargs, name", [
    ({"delta": 95, "wall_friction": 10}, "delta"),
    ({"delta": 40, "wall_friction": 45}, "wall_friction"),
    ({"delta": 40, "mu": -1}, "mu"),
    ({"delta": 40}, "wall_friction"),
    ({"delta": 40, "wall_friction": 10, "method": "magic"}, "method"),
    ({"delta": 40, "wall_friction": 10, "half_angle": 0}, "half_angle"),
])
def test_invalid_input(kwargs, name):
    with pytest.raises(ValueError, match=name):
        mass_flow_limit(**kwargs)


def test_result_is_frozen(limit_40_20):
    with pytest.raises(AttributeError):
        limit_40_20.theta_max_deg = 1.0
    with pytest.raises(ValueError):
        limit_40_20.psi_deg[0] = 1.0
    t = limit_40_20.stresses()
    np.testing.assert_allclose(t["t_phiphi"], limit_40_20.sigma * (1 + math.sin(math.radians(40))))


# --- CLI ----------------------------------------------------------------------------------------

def test_cli_json(capsys):
    assert main(["massflow", "--delta", "40", "--wall-friction", "20", "--half-angle", "25", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("theta_max_deg", "closed_form_deg", "mass_flow", "status", "method", "solve_time_s",
                "theta0_deg", "fold_slope_rad", "fold_curvature_rad", "wall_psi_slope", "branch_end_deg"):
        assert key in out
    assert out["mass_flow"] is True and out["status"] == 0
    assert out["theta_max_deg"] == pytest.approx(27.1506422, rel=1e-7)


def test_cli_exit_codes(capsys, tmp_path):
    assert main(["massflow", "--delta", "95", "--wall-friction", "20"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "delta" in err
    assert main(["massflow", "--delta", "60", "--wall-friction", "50", "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["mass_flow"] is None
    (tmp_path / "file").write_text("x")
    assert main(["massflow", "--chart", str(tmp_path / "file" / "c.png")]) == 2  # a file where a folder is
    assert main(["massflow", "--delta", "40", "--wall-friction", "20", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status_name"] == "OK" and out["answered_by"] == "shooting"
    assert [a["method"] for a in out["attempts"]] == ["shooting"] and out["attempts"][0]["status"] == 0
    assert main(["massflow", "--delta", "40", "--mu", "0.3"]) == 0


def test_chart_function(tmp_path):
    from hoppercas.plotting import plot_mass_flow_chart

    out = plot_mass_flow_chart(str(tmp_path / "chart.png"), deltas=(40,), step=10.0)
    assert os.path.getsize(out) > 1000


def test_cli_chart(tmp_path, monkeypatch):
    """The command draws the chart atomically (here on a coarse grid: the full chart takes a minute)."""
    import functools

    import hoppercas.plotting as plotting

    monkeypatch.setattr(plotting, "plot_mass_flow_chart",
                        functools.partial(plotting.plot_mass_flow_chart, deltas=(40,), step=10.0))
    out = tmp_path / "chart.png"
    assert main(["massflow", "--chart", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".massflow-")]
