"""The full stress field by a characteristic net: verifications that can fail (docs/fullfield.md)."""

import functools
import json
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from hoppercas import Hopper, Material, size_insert
from hoppercas.cli import main
from hoppercas.methods.net import local
from hoppercas.methods.net.march import march, regrid_function, regrid_reference
from hoppercas.methods.net.series import solve_series
from hoppercas.model.parameters import parameter_vector
from hoppercas.status import Status
from hoppercas.tasks import fullfield as F
from hoppercas.tasks.fullfield.data import datum, in_plane
from hoppercas.tasks.fullfield.field import net_parameters, net_slopes, top_curve
from hoppercas.tasks.fullfield.sizing import size_one

PAPER = (Material(40, wall_friction=23), Hopper(35))
CONVERGING = (Material(30, mu=0.2), Hopper(20))


def _order(errors):
    return [math.log2(a / b) for a, b in zip(errors[:-1], errors[1:])]


def _top_from_field(field, P, N, refine=4, coef=None, extra=()):
    """Nodes on the − characteristic of an exact field u(ρ, θ) from ρ = 0 on θ1 (Heun, fine steps)."""
    coef = coef or local.functions()["coef"]
    tw = P[local.THETA_W]
    M = refine * N
    th = np.linspace(-tw, tw, M + 1)
    rho = np.zeros(M + 1)

    def km(r, t):
        s, p = field(r, t)
        return float(coef(r, t, [s, p], P, *extra)[0])

    for i in range(M):
        h = th[i + 1] - th[i]
        k1 = km(rho[i], th[i])
        rho[i + 1] = rho[i] + h * (k1 + km(rho[i] + h * k1, th[i + 1])) / 2
    idx = np.arange(0, M + 1, refine)
    s, p = field(rho[idx], th[idx])
    return np.vstack([th[idx], rho[idx], s, p])


@pytest.mark.parametrize("regrid", [False, True])
def test_planar_limit_is_the_radial_field_at_second_order(regrid):
    """a → ∞, χ = 0: T = r T⁰(θ) solves the equations exactly; the net converges to it at order 2."""
    m, h = PAPER
    p = parameter_vector(m, h)
    series = solve_series(p, 0, 0.0, 0.87)
    P = np.array([p[0], p[1], p[2], p[3], 0.0, 0.0])

    def exact(rho, th):
        T = series.stress(np.exp(np.atleast_1d(rho)), np.atleast_1d(np.clip(th, -p[3], p[3])))
        return in_plane(T)

    errors = []
    for N in (16, 32, 64):
        net = march(_top_from_field(exact, P, N), P, -1.2, regrid=regrid)
        assert net.ok, net.message
        s, q = exact(net.rho.ravel(), net.theta.ravel())
        errors.append(max(np.max(np.abs(net.sigma.ravel() / s - 1)), np.max(np.abs(net.psi.ravel() - q))))
    orders = _order(errors)
    assert all(1.7 < o < 2.4 for o in orders), (errors, orders)


def test_manufactured_solution_converges_at_second_order():
    """(2.6), (2.7) with a source that makes a chosen smooth field exact (a = 1, χ = 0): order 2."""
    tw, d, mu = math.radians(35), math.radians(40), math.tan(math.radians(23))
    P = np.array([d, mu, mu, tw, 1.0, 0.0])
    S = np.array([1.0, 0.2, 0.1, 0.1, 1.0, 0.0])
    coef = local.functions(True)["coef"]

    def exact(rho, th):
        return local.manufactured_field(rho, th, P, S)

    errors = []
    for N in (8, 16, 32):
        net = march(_top_from_field(exact, P, N, coef=coef, extra=(S,)), P, -1.0, source=S, regrid=False)
        assert net.ok, net.message
        s, q = exact(net.rho, np.clip(net.theta, -tw, tw))
        errors.append(max(np.max(np.abs(net.sigma / s - 1)), np.max(np.abs(net.psi - q))))
    orders = _order(errors)
    assert all(1.8 < o < 2.3 for o in orders), (errors, orders)


def test_planar_characteristics_are_the_slip_lines():
    """With χ = 0 the full system's characteristics are the slip lines (4.6); with χ = r sin θ / a they
    differ by O(r/a)."""
    d, tw = math.radians(40), math.radians(35)
    eps = math.pi / 4 - d / 2
    u = [0.7, 0.3]
    for c_chi, tol in ((0.0, 1e-12), (1.0, None)):
        P = np.array([d, 0.4, 0.4, tw, 1.0, c_chi])
        diffs = []
        for rho in (math.log(0.2), math.log(0.1)):
            k = net_slopes(np.array([rho]), np.array([0.2]), np.array([u[0]]), np.array([u[1]]), P)
            diffs.append(max(abs(k[0][0] + math.tan(eps + u[1])), abs(k[1][0] - math.tan(eps - u[1]))))
        if tol is not None:
            assert max(diffs) < tol
        else:
            assert 1.7 < diffs[0] / diffs[1] < 2.3  # O(r/a): halves with r


def test_closure_series_is_the_project_series_through_order1():
    """χ = r sin θ / a reproduces (2.9) through order 1: W/R of orders 0, 1 equal size_insert's; χ = 0
    does not at order 1 (its T¹φφ = p¹)."""
    m, h = PAPER
    ref = size_insert(m, h).W_over_R_by_order
    got = [F.series_W_over_R(m, h, k) for k in (0, 1)]
    assert got == pytest.approx(ref[:2], rel=1e-7)
    assert F.series_W_over_R(m, h, 1, closure="mean") == pytest.approx(0.4787, abs=1e-3)


def _wall_deviation(K, rc, N, frac=0.4):
    m, h = CONVERGING
    ff = F.solve_full(m, h, top=F.TopDatum("series", K), N=N, r_c=rc / h.r_top, r_end=rc * frac * 0.8)
    assert ff.success, ff.message
    n = ff.net
    rho = n.rho[:, -1][::-1]
    ratio = (n.sigma[:, -1] / n.r[:, -1])[::-1]
    s_net = float(CubicSpline(rho, ratio)(math.log(rc * frac)))
    s_ser = float(ff.datum(np.array([rc * frac]), np.array([n.theta[0, -1]]))[0][0]) / (rc * frac)
    return s_net / s_ser - 1


@pytest.mark.parametrize("K", [0, 1])
def test_series_limit_deviation_falls_like_rc_to_the_K_plus_1(K):
    """Series data of order K at r_c: the net's deviation from the series at r = 0.4 r_c (hopper wall,
    Richardson-extrapolated over N = 16, 32) falls like r_c^(K+1)."""
    devs = []
    for rc in (0.4, 0.2, 0.1):
        a, b = _wall_deviation(K, rc, 16), _wall_deviation(K, rc, 32)
        devs.append(abs((4 * b - a) / 3))
    slope = np.polyfit(np.log([0.4, 0.2, 0.1]), np.log(devs), 1)[0]
    assert abs(slope - (K + 1)) < 0.3, (devs, slope)


def test_series_limit_order2_falls_like_rc_cubed():
    """As above for K = 2 (finer nets, N = 32, 64, and r_c = 0.8 … 0.2: the deviation is small)."""
    rcs = (0.8, 0.4, 0.2)
    devs = [abs((4 * _wall_deviation(2, rc, 64) - _wall_deviation(2, rc, 32)) / 3) for rc in rcs]
    slope = np.polyfit(np.log(rcs), np.log(devs), 1)[0]
    assert abs(slope - 3) < 0.3, (devs, slope)


#: |W/R_full − W/R_K| against |W/R_(K+1) − W/R_K| + 3 × grid at δ 30°, μ 0.2, θW 20°, r_c = 0.9 r_top, N = 12
#: and 24 (docs/fullfield.md §7): within for K = 2, 3, 6, 7, 8; outside for K = 1, 4, 5.
_AGREES = (2, 3, 6, 7, 8)
_DISAGREES = (1, 4, 5)


@pytest.mark.parametrize("K", [*_AGREES, *(pytest.param(k, marks=pytest.mark.xfail(
    strict=True, reason="the full field with low-order series data is outside the series' next correction "
                        "(docs/fullfield.md §7)")) for k in _DISAGREES)])
def test_converging_case_agrees_with_the_series_within_its_truncation(K):
    """δ 30°, μ 0.2, θW 20°, top curve at 0.9 r_top (over 40 % of Johanson's curves in the net): the
    full-field W/R with series-K data is within the series' truncation, estimated by the next order's
    change |W/R_(K+1) − W/R_K| (the project's error bar of W/R_K, docs/expansion.md), plus 3 × the grid
    estimate (same closure).  One rule for every K; it holds for K = 2, 3, 6, 7, 8 and not for K = 1, 4, 5
    (strict xfail: a change in either direction fails the suite)."""
    m, h = CONVERGING
    res = size_one(m, h, F.TopDatum("series", K), "curvature", 0.9, 12)
    assert res.status is Status.OK, res.message
    assert res.net_share["slip"] > 0.3
    series = F.series_W_over_R(m, h, K)
    truncation = abs(F.series_W_over_R(m, h, K + 1) - series)
    assert abs(res.W_over_R["slip"] - series) <= truncation + 3 * res.grid_error["slip"]


def test_converging_case_full_field_and_series_approach_each_other():
    """The gap between the full field with series-K data and the series of order K closes as K grows:
    over 3 % at K = 1, 2, under 1 % at K = 6, 7, 8."""
    m, h = CONVERGING
    gap = {K: abs(size_one(m, h, F.TopDatum("series", K), "curvature", 0.9, 12).W_over_R["slip"]
                  / F.series_W_over_R(m, h, K) - 1) for K in (1, 2, 6, 7, 8)}
    assert min(gap[1], gap[2]) > 0.03 and max(gap[6], gap[7], gap[8]) < 0.01, gap


def test_compiled_regridding_equals_the_scipy_reference():
    """The march's compiled regridding (casadi.low, a Thomas solve of the not-a-knot spline) gives SciPy's
    CubicSpline regridding to rounding, on rows of a net moved off uniform μ."""
    m, h = PAPER
    ff = F.solve_full(m, h, N=16, r_c=0.5)
    fn = regrid_function(16)
    worst = 0.0
    for j in range(1, ff.net.rows, 3):
        row = np.vstack([ff.net.theta[j], ff.net.rho[j], ff.net.sigma[j], ff.net.psi[j]])
        row[0, 1:-1] += 0.2 * np.diff(row[0])[1:] * np.sin(np.arange(1, 16))
        worst = max(worst, np.max(np.abs(fn(row, ff.net.P).full() - regrid_reference(row, ff.net.P))))
    assert worst < 1e-12


@pytest.mark.parametrize("top", [F.TopDatum("series", 2), F.TopDatum("perturbed", 3, 0.05, 2),
                                 F.TopDatum("series", 6)])
def test_compiled_top_curve_equals_the_python_steps(top):
    """A series datum's top curve in compiled chunks equals the step-by-step loop that serves other data."""
    m, h = PAPER
    data, P = datum(top, m, h, 1.0), net_parameters(m, h, 1.0)
    a = top_curve(data, P, 0.7 * h.r_top, h.theta_w_rad, 12)
    b = top_curve(data, P, 0.7 * h.r_top, h.theta_w_rad, 12, compiled_steps=False)
    assert np.max(np.abs(a - b)) < 1e-12


def test_solve_full_result_and_invalid_input():
    m, h = PAPER
    ff = F.solve_full(m, h, N=8, r_c=0.4)
    assert ff.success and ff.answered_by == "net" and ff.net.rows > 3
    assert ff.attempts[0].method == "net"
    s, p = ff.field([0.3, 0.3], [0.0, 10.0])
    assert np.all(np.isfinite(s)) and np.all(s > 0)
    T = ff.stress([0.3], [0.0])
    assert T.shape == (4, 1)
    with pytest.raises(ValueError, match="closure"):
        F.solve_full(m, h, closure="bogus")
    with pytest.raises(ValueError, match="r_c"):
        F.solve_full(m, h, r_c=1.2)
    with pytest.raises(ValueError, match="N must"):
        F.solve_full(m, h, N=2)
    with pytest.raises(ValueError, match="top kind"):
        F.TopDatum("nothing")


def test_cli_full_json(capsys):
    code = main(["full", "--delta", "40", "--wall-friction", "23", "--half-angle", "35", "--N", "8", "--json",
                 "--no-exponents", "--tops", "series1,series2"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("status", "status_name", "answered_by", "attempts", "W_over_R", "W_over_R_net", "grid_error",
                "spread_percent", "verdict", "by_top", "exponents", "mode_exponents"):
        assert key in out
    assert out["mode_exponents"] is None  # --no-exponents
    assert [t["top"] for t in out["by_top"]] == ["series1", "series2"]
    assert all(0 <= t["net_share"]["slip"] <= 1 for t in out["by_top"])
    assert main(["full", "--delta", "40", "--wall-friction", "23", "--half-angle", "35", "--rc", "1.5"]) == 2
    assert "r_c" in capsys.readouterr().err


def test_jenike_datum_meets_the_hopper_wall_condition():
    """On the hopper wall e_r is e_R (the wall is a ray from O and from the hopper's apex), so the rotated
    Jenike field has ψ = ψ_w of (3.6) there; and its radial field satisfies the cone's wall condition."""
    m, h = Material(30, mu=0.2), Hopper(10)
    jenike = datum(F.TopDatum("jenike"), m, h, 1.0)
    _, psi = jenike(np.array([0.5, 2.0]), np.array([h.theta2, h.theta2]))
    assert psi == pytest.approx([m.psi_w_hopper] * 2, abs=1e-6)


def test_size_full_reports_exponents_verdict_and_no_solution():
    m, h = PAPER
    res = F.size_full(m, h, tops=(F.TopDatum("series", 2), F.TopDatum("series", 1)), N=8)
    assert res.order == "full" and res.success, res.message
    assert set(res.exponents) == {"smooth", "oscillating"} and all(np.isfinite(list(res.exponents.values())))
    modes = res.mode_exponents  # on N = 8 and 16, K = 2 ψ modes and the σ level
    assert modes.success, modes.message
    assert (modes.N, modes.coarse.N, modes.fine.N, modes.fine.modes) == (8, 8, 16, 2)
    assert modes.growth == modes.fine.growth[0] and len(modes.fine.eigen[0]) == 3
    assert res.as_dict()["mode_exponents"]["growth"] == modes.growth
    assert res.spread_percent is not None and res.verdict
    assert res.R is not None and res.W == pytest.approx(2 * res.r_star * math.sin(h.theta_w_rad))
    ref = res.by_datum[0]
    assert ref.r_net_end < min(ref.r_star.values())  # the field reaches below the insert's edge
    assert ref.field.stress([ref.r_star["slip"]], [0.0]).shape == (4, 1)
    none = F.size_full(Material(30, wall_friction=30), Hopper(20), N=8)
    assert none.status is Status.NO_SOLUTION and none.W_over_R is None


# -- the homogeneous modes of the linearised march (docs/fullfield.md §9) --------------------------------

@functools.lru_cache(maxsize=None)
def _mode_estimate(case):
    m, h, rc = {"paper": (*PAPER, 0.7), "converging": (*CONVERGING, 0.9)}[case]
    return F.estimate_modes(m, h, F.TopDatum("series", 2), "curvature", rc, 16)


@pytest.mark.parametrize("case", ["paper", "converging"])
def test_mode_exponents_converge_between_N_and_2N(case):
    """The leading growing and decaying exponents (0.9 → 0.6 r_c) on N = 16 and 32 agree to 5 % (relative)."""
    est = _mode_estimate(case)
    assert est.success, est.message
    assert est.fine.modes == est.coarse.modes == 6
    for fine, coarse in ((est.growth, est.growth_coarse), (est.decay, est.decay_coarse)):
        assert abs(fine - coarse) <= 0.05 * abs(fine), (fine, coarse)
    assert est.grid_error["growth"] == pytest.approx(abs(est.growth - est.growth_coarse))


#: The leading exponents on N = 32 as docs/fullfield.md §9 gives them (series-2 data, r_c 0.7 / 0.9 r_top).
_DOCUMENTED_MODES = {"paper": (-2.30, 4.17), "converging": (-0.95, 2.60)}


@pytest.mark.parametrize("case", ["paper", "converging"])
def test_leading_mode_exponents_are_the_documented_ones(case):
    """Going down a top perturbation grows (the leading λ < 0) at the rate the docs state; the least
    growing of the measured modes decays (λ > 0)."""
    est = _mode_estimate(case)
    growth, decay = _DOCUMENTED_MODES[case]
    assert est.growth == pytest.approx(growth, abs=0.03)
    assert est.decay == pytest.approx(decay, abs=0.05)
    assert est.growth < 0 < est.decay


def _planar_mode_equation(m, h, steps=400):
    """b(θ2; λ) of the linearised equations about the planar radial field (a → ∞, χ = 0) for a mode
    δσ = r^(1+λ) a(θ), δψ = r^λ b(θ) from a(θ1) = 1, b(θ1) = 0 (RK4): its zeros are the modes' exponents
    (δψ = 0 on both walls, where ψ is fixed)."""
    import casadi as ca

    p = parameter_vector(m, h)
    series = solve_series(p, 0, 0.0, 0.87)
    P = np.array([p[0], p[1], p[2], p[3], 0.0, 0.0])
    rho, th = ca.SX.sym("rho"), ca.SX.sym("th")
    u, ur, ut, Ps = ca.SX.sym("u", 2), ca.SX.sym("ur", 2), ca.SX.sym("ut", 2), ca.SX.sym("P", 6)
    E = local.functions()["residual"](rho, th, u, ur, ut, Ps)
    lin = ca.Function("planar_modes_lin", [rho, th, u, ur, ut, Ps],
                      [E, ca.jacobian(E, u), ca.jacobian(E, ur), ca.jacobian(E, ut)])
    thg = np.linspace(-p[3], p[3], 2 * steps + 1)
    n = thg.size
    s, q = in_plane(series.stress(np.ones(n), thg))
    fn = lin.map(n)
    u0, u0r = np.vstack([s, q]), np.vstack([s, np.zeros(n)])

    def mats(u0t):
        out = fn(np.zeros((1, n)), thg[None, :], u0, u0r, u0t, P)
        return [np.asarray(out[0]).T] + [np.asarray(o).reshape(2, n, 2).transpose(1, 0, 2) for o in out[1:]]

    E0, _, _, B = mats(np.zeros((2, n)))
    u0t = -np.linalg.solve(B, E0[:, :, None])[:, :, 0].T
    _, Eu, A, B = mats(u0t)
    M0 = -np.linalg.solve(B, Eu + A @ np.diag([1.0, 0.0]))
    M1 = -np.linalg.solve(B, A)

    def b_end(lam):
        y = np.array([1.0, 0.0], dtype=complex)
        hs = 2 * (thg[1] - thg[0])
        for k in range(0, n - 2, 2):
            Ms = [M0[i] + lam * M1[i] for i in (k, k + 1, k + 2)]
            k1 = Ms[0] @ y
            k2 = Ms[1] @ (y + hs / 2 * k1)
            k3 = Ms[1] @ (y + hs / 2 * k2)
            k4 = Ms[2] @ (y + hs * k3)
            y = y + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y[1]

    return b_end


def test_planar_mode_exponents_are_the_linearised_equations_modes():
    """The planar limit (a → ∞, χ = 0) about the exact radial field T = r T⁰ (δ 30°, μ 0.2, θW 20°): the net
    is self-similar and the linearised equations have modes r^λ φ(θ), their λ the zeros of a shooting
    function in θ.  The net's leading growing and decaying exponents (N = 16) are such zeros to 0.02, the
    growing one complex (an oscillating mode pair), the decaying one real; the Eulerian change of ψ on the
    walls (fixed there) is zero."""
    from scipy.optimize import brentq

    from hoppercas.tasks.fullfield.data import SeriesDatum
    from hoppercas.tasks.fullfield.modes import mode_exponents, propagator

    m, h = CONVERGING
    p = parameter_vector(m, h)
    P = np.array([p[0], p[1], p[2], p[3], 0.0, 0.0])
    data = SeriesDatum(solve_series(p, 0, 0.0, 0.87), 0)
    me = mode_exponents(data, P, 1.0, h.theta_w_rad, 16, windows=((0.9, 0.6),))
    assert me.success, me.message
    grow = min(me.eigen[0], key=lambda z: z.real)
    decay = max(me.eigen[0], key=lambda z: z.real)
    f = _planar_mode_equation(m, h)
    z0, z1 = grow, grow + 1e-3
    f0, f1 = f(z0), f(z1)
    for _ in range(30):  # secant from the net's value to the nearest zero
        z0, z1, f0 = z1, z1 - f1 * (z1 - z0) / (f1 - f0), f1
        f1 = f(z1)
        if abs(z1 - z0) < 1e-10:
            break
    assert abs(f1) < 1e-8 and abs(z1.imag) > 1 and abs(z1 - grow) < 0.02, (z1, grow)
    real = brentq(lambda x: f(x).real, decay.real - 0.3, decay.real + 0.3, xtol=1e-10)
    assert abs(decay.imag) < 1e-9 and abs(real - me.decay[0]) < 0.02, (real, me.decay)
    _, _, X = propagator(data, P, 1.0, h.theta_w_rad, 16, r_stop=0.5)
    walls = X[1:-1][:, [17, 33]]  # δψ at the insert and hopper nodes
    assert np.max(np.abs(walls)) < 1e-8
