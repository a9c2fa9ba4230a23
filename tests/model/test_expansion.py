"""The expansion to any order: orders 0/1 equal the hand-derived oracle's, residual orders to K = 3, sizing and fields by order."""

import math
import time

import numpy as np
import pytest

from hoppercas.status import Status
from hoppercas import testing as problems
from hoppercas.model import expansion, named
import oracle_order01 as oracle
from hoppercas.model.parameters import Hopper, Material, parameter_vector
from hoppercas.tasks import expansion as tasks
from hoppercas.tasks.sizing import size_insert

SCENARIOS = [problems.family("fig41")[4], problems.family("delta40")[2], problems.family("special")[0]]
K = 3


def _random_points(n=20, seed=1):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        theta_w = math.radians(rng.uniform(10, 45))
        p = [math.radians(rng.uniform(25, 50)), rng.uniform(0, 0.4), rng.uniform(0, 0.4), theta_w, rng.uniform(0.5, 3)]
        yield (rng.uniform(-theta_w, theta_w), [rng.uniform(0.2, 3), rng.uniform(-0.6, 0.6)], rng.normal(size=2),
               rng.normal(size=4), p)


def _close(a, b, rtol=1e-12):
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * max(1.0, float(np.max(np.abs(b)))))


# ---------------------------------------------------------------------------
# 1. Orders 0 and 1 of the generic derivation are the hand-derived equations (the oracle)
# ---------------------------------------------------------------------------

def test_generic_orders_0_and_1_equal_the_hand_derived_ones():
    fn = oracle.functions()
    s0, s1 = expansion.functions("stress", 0), expansion.functions("stress", 1)
    v0, v1 = expansion.functions("velocity", 0), expansion.functions("velocity", 1)
    for theta, x0, x1, xv, p in _random_points():
        _close(s0["rhs"](theta, x0, p), fn["order0_rhs"](theta, x0, p))
        _close(s1["rhs"](theta, x0, x1, p), fn["order1_rhs"](theta, x0, x1, p))
        T0, T1, sigma1 = fn["stress"](theta, x0, x1, p)
        _close(s0["closure"](theta, x0, p)[0], T0)
        _close(s1["closure"](theta, x0, x1, p)[0], T1)
        _close(s1["closure"](theta, x0, x1, p)[1], sigma1)
        today = fn["velocity_rhs"](theta, x0, x1, xv, p).full().ravel()  # (v_r0, v_r1, v_theta1, flux0)'
        u0, u1 = [xv[0], xv[3]], xv[1:3]
        _close(v0["rhs"](theta, x0, u0, p), today[[0, 3]])
        _close(v1["rhs"](theta, x0, x1, u0, u1, p), today[[1, 2]])


def test_generic_order1_wall_condition_is_the_hand_derived_one():
    import casadi as ca

    for theta, x0, x1, _, p in _random_points(5):
        xa = {("stress", 0): ca.DM(x0), ("stress", 1): ca.DM(x1)}
        xb = {("stress", 0): ca.DM(x0[::-1]), ("stress", 1): ca.DM(x1[::-1])}
        _close(expansion.order_bc("stress", 1, xa, xb, p), oracle.order1_bc(x0, x1, x0[::-1], x1[::-1], p))


def test_the_named_order_0_1_functions_are_the_oracle_s():
    """named.functions() (what the stages, the curves and the residual test use) against the
    hand-derived oracle, every Function of it, including the full equations' terms."""
    mine, theirs = named.functions(), oracle.functions()
    for theta, x0, x1, xv, p in _random_points(8):
        for name, args in (("order0_rhs", (theta, x0, p)), ("order1_rhs", (theta, x0, x1, p)),
                           ("velocity_rhs", (theta, x0, x1, xv, p)), ("stress", (theta, x0, x1, p)),
                           ("order1_bc", (x0, x1, x0[::-1], x1[::-1], p)),
                           ("full_terms_order0", (0.2, theta, x0, x1, xv, p)),
                           ("full_terms_order01", (0.2, theta, x0, x1, xv, p))):
            a, b = mine[name](*args), theirs[name](*args)
            for u, v in zip(a if isinstance(a, (list, tuple)) else [a], b if isinstance(b, (list, tuple)) else [b]):
                _close(u, v)


def test_order_k_stress_depends_on_velocities_only_through_ratios():
    """(2.9) is homogeneous in v: scaling every velocity by λ leaves T² and T³ unchanged."""
    rng = np.random.default_rng(3)
    for k in (2, 3):
        closure = expansion.functions("stress", k)["closure"]
        blocks = expansion.dependencies("stress", k)
        theta, p = 0.2, [math.radians(40), 0.2, 0.3, math.radians(30), 1.5]
        x = [rng.normal(size=2) for _ in blocks]
        x[0] = np.array([1.2, 0.3])
        scaled = [xi * 3.7 if kind == "velocity" else xi for xi, (kind, _) in zip(x, blocks)]
        _close(closure(theta, *scaled, p)[0], closure(theta, *x, p)[0], rtol=1e-12)


def test_stress_1_needs_no_velocity_and_stress_2_needs_velocity_1():
    assert expansion.dependencies("stress", 1) == (("stress", 0), ("stress", 1))
    assert ("velocity", 1) in expansion.dependencies("stress", 2)
    assert ("velocity", 2) not in expansion.dependencies("stress", 2)


# ---------------------------------------------------------------------------
# 2. Residual-order proof: orders 0..k put into (2.6)–(2.11), coded here independently
# ---------------------------------------------------------------------------

R = np.logspace(-1, -3, 9)
SLOPE_TOLERANCE = 0.2
ROUND_OFF = 1e-13
THETA_FRACTIONS = np.linspace(-0.85, 0.85, 9)


def expected_slope(eq, k):
    """With orders 0..k the first unbalanced power is k + 1 above each equation's leading one,
    except (2.9) (its leading term vanishes, T⁰φφ = p⁰: one less); (2.8), (2.10) are exact at k = 0."""
    if k == 0 and eq in ("2.8", "2.10"):
        return None
    return k if eq == "2.9" else k + 1


def _full_residuals(T, dT, v, dv, theta, p, r_values):
    """|Σ terms| and max |term| of (2.6)–(2.11) for T = Σ r^(j+1) T^j, v = Σ r^(j−1) v^j.

    Written out from the paper's equations in numpy, independently of hoppercas.model.expansion.
    """
    delta, a = p[0], p[4]
    s, c = math.sin(theta), math.cos(theta)
    n = np.arange(T.shape[1])
    out = {}
    for r in r_values:
        Tf, Tr, Tt = T @ r ** (n + 1.0), T @ ((n + 1) * r ** n), dT @ r ** (n + 1.0)
        vf, vr, vt = v @ r ** (n - 1.0), v @ ((n - 1) * r ** (n - 2.0)), dv @ r ** (n - 1.0)
        Trr, Trt, Ttt, Tpp = Tf
        P = (Trr + Ttt + Tpp) / 3
        h = a + r * s
        terms = {
            "2.6": [Tr[0], Tt[1] / r, Trr / r, s / h * Trr, c / h * Trt, -Ttt / r, -s / h * Tpp, c],
            "2.7": [Tr[1], Tt[2] / r, 2 * Trt / r, s / h * Trt, c / h * Ttt, -c / h * Tpp, -s],
            "2.8": [(Trr - P) ** 2, (Ttt - P) ** 2, (Tpp - P) ** 2, 2 * Trt ** 2, -2 * math.sin(delta) ** 2 * P ** 2],
            "2.9": [s / h * vf[0] * (Ttt - P), c / h * vf[1] * (Ttt - P), -vt[1] / r * (Tpp - P),
                    -vf[0] / r * (Tpp - P)],
            "2.10": [0.5 * vr[1] * (Ttt - P), 0.5 * vt[0] / r * (Ttt - P), -0.5 * vf[1] / r * (Ttt - P),
                     -vt[1] / r * Trt, -vf[0] / r * Trt],
            "2.11": [vr[0], vt[1] / r, vf[0] / r, s / h * vf[0], c / h * vf[1]],
        }
        for eq, t in terms.items():
            t = np.array(t)
            out.setdefault(eq, []).append((abs(t.sum()), np.max(np.abs(t))))
    return {eq: np.array(v) for eq, v in out.items()}


@pytest.fixture(scope="module")
def solutions():
    out = {}
    for sc in SCENARIOS:
        material, hopper = sc.build()
        sol = tasks.solve_fields(material, hopper, K)
        assert sol.success, sol.message
        out[sc.name] = sol
    return out


def _gap_residuals(sol, k, K_sol=K, r_values=R):
    """Relative residual on the gap: max over θ of |Σ terms| / max over θ of max |term|, per r."""
    p = parameter_vector(sol.material, sol.hopper)
    fn = expansion.coefficients_function(K_sol)
    blocks = expansion.block_sequence(K_sol)
    num, den = {}, {}
    for f in THETA_FRACTIONS:
        theta_deg = f * sol.hopper.half_angle
        x = sol.state([theta_deg])[:, 0]
        T, dT, v, dv = (o.full()[:, :k + 1] for o in fn(math.radians(theta_deg), *[x[2 * i:2 * i + 2]
                                                                                   for i in range(len(blocks))], p))
        for eq, vals in _full_residuals(T, dT, v, dv, math.radians(theta_deg), p, r_values).items():
            num[eq] = np.maximum(num.get(eq, 0), vals[:, 0])
            den[eq] = np.maximum(den.get(eq, 0), vals[:, 1])
    return {eq: num[eq] / den[eq] for eq in num}


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.name)
@pytest.mark.parametrize("k", range(K + 1))
def test_residual_slopes_rise_by_one_per_order(solutions, scenario, k):
    res = _gap_residuals(solutions[scenario.name], k)
    logr = np.log(R)
    for eq, values in res.items():
        expected = expected_slope(eq, k)
        if expected is None:
            assert np.max(values) <= ROUND_OFF, (eq, values)
            continue
        slope = float(np.polyfit(logr, np.log(values), 1)[0])
        assert abs(slope - expected) <= SLOPE_TOLERANCE, (eq, k, slope, values)
        if expected > 0:
            # not fitted to round-off: well above it, and still on the line at the three smallest r
            assert np.max(values) > 1e3 * ROUND_OFF, (eq, values)
            tail = float(np.polyfit(logr[-3:], np.log(values[-3:]), 1)[0])
            assert abs(tail - expected) <= SLOPE_TOLERANCE, (eq, k, tail, values)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.name)
def test_residual_slopes_at_order_4(scenario):
    """Order 4 too, on r from 1e-1 to 10^-2.5: below that its residual (~r^5) reaches round-off."""
    sol = tasks.solve_fields(*scenario.build(), 4)
    r_values = np.logspace(-1, -2.5, 9)
    for eq, values in _gap_residuals(sol, 4, 4, r_values).items():
        slope = float(np.polyfit(np.log(r_values), np.log(values), 1)[0])
        assert abs(slope - expected_slope(eq, 4)) <= SLOPE_TOLERANCE, (eq, slope, values)


def test_residual_test_catches_a_wrong_order2_closure(solutions):
    """Perturbing T² by 1 % breaks the slope of (2.6) at k = 2: the test can fail."""
    sol = solutions[SCENARIOS[1].name]
    p = parameter_vector(sol.material, sol.hopper)
    fn = expansion.coefficients_function(K)
    theta_deg = 0.25 * sol.hopper.half_angle
    x = sol.state([theta_deg])[:, 0]
    T, dT, v, dv = (o.full()[:, :3] for o in fn(math.radians(theta_deg), *[x[2 * i:2 * i + 2] for i in range(8)], p))
    T[:, 2] *= 1.01
    vals = _full_residuals(T, dT, v, dv, math.radians(theta_deg), p, R)["2.6"]
    slope = float(np.polyfit(np.log(R), np.log(vals[:, 0] / vals[:, 1]), 1)[0])
    assert abs(slope - 2) < 0.2


def test_higher_velocity_orders_carry_no_extra_flux(solutions):
    """∫ (a v_r^k + sin θ v_r^(k−1)) dθ = 0 for k ≥ 1: the flux through r = const does not depend on r."""
    for sol in solutions.values():
        theta = sol.theta
        a = sol.hopper.a
        rows = lambda k: sol.states[sol.state_names.index(f"v_r{k}")]  # noqa: E731
        for k in range(1, K + 1):
            integrand = a * rows(k) + np.sin(theta) * rows(k - 1)
            weights = np.full(theta.size, 2.0)
            weights[1:-1:2], weights[0], weights[-1] = 4.0, 1.0, 1.0  # Simpson on the 321 nodes
            extra = float(weights @ integrand) * (theta[1] - theta[0]) / 3
            assert abs(extra) <= 1e-9 * float(np.max(np.abs(a * rows(k)))), (k, extra)


# ---------------------------------------------------------------------------
# 3. Fields of every order, by shooting and by the NLP
# ---------------------------------------------------------------------------

def test_fields_by_order_shapes_and_orders_0_1_equal_today_s(solutions):
    material, hopper = SCENARIOS[0].build()
    out = tasks.fields_by_order(material, hopper, order=K, points=41)
    assert out["status"] == 0 and len(out["theta_deg"]) == 41
    for key in ("T_rr", "T_rtheta", "T_thetatheta", "T_phiphi", "v_r", "v_theta"):
        assert len(out[key]) == K + 1 and all(len(row) == 41 for row in out[key])
    from hoppercas.methods.shooting import solve_shooting

    today = solve_shooting(material, hopper, "velocity")
    st = today.stress(np.array(out["theta_deg"]))
    for i, key in enumerate(("T_rr", "T_rtheta", "T_thetatheta", "T_phiphi")):
        _close(out[key][0], st["T0"][i], rtol=1e-9)
        _close(out[key][1], st["T1"][i], rtol=1e-9)
    _close(out["v_r"][0], today.v_r0(np.array(out["theta_deg"])), rtol=1e-9)
    _close(out["v_r"][1], today.v_r1(np.array(out["theta_deg"])), rtol=1e-9)
    _close(out["v_theta"][1], today.v_theta1(np.array(out["theta_deg"])), rtol=1e-9)
    assert np.all(np.array(out["v_theta"][0]) == 0)
    # the wall conditions of every order: T^k_rθ = μ T^k_θθ on the insert, v_θ^k = 0 on both walls
    mu = SCENARIOS[0].material["mu"]
    for k in range(K + 1):
        assert abs(out["T_rtheta"][k][0] - mu * out["T_thetatheta"][k][0]) <= 1e-9 * abs(out["T_thetatheta"][k][0])
        assert abs(out["v_theta"][k][-1]) <= 1e-9


def test_fields_by_order_4001_points_cost_no_extra_solve():
    material, hopper = SCENARIOS[2].build()
    tasks.fields_by_order(material, hopper, order=K, points=41)  # builds what is needed
    t0 = time.perf_counter()
    small = tasks.fields_by_order(material, hopper, order=K, points=41)
    t_small = time.perf_counter() - t0
    t0 = time.perf_counter()
    big = tasks.fields_by_order(material, hopper, order=K, points=4001)
    t_big = time.perf_counter() - t0
    assert len(big["T_rr"][3]) == 4001
    assert t_big < 3 * t_small + 0.5, (t_small, t_big)
    _close(big["T_rr"][3][::100], small["T_rr"][3], rtol=1e-12)


def test_nlp_stage_chain_agrees_with_shooting(solutions):
    sc = SCENARIOS[2]
    material, hopper = sc.build()
    nlp = tasks.solve_fields(material, hopper, 2, method="nlp")
    assert nlp.success, nlp.message
    ref = solutions[sc.name]
    theta = np.linspace(-hopper.half_angle, hopper.half_angle, 11)
    a, b = nlp.state(theta), ref.state(theta, nlp.state_names)
    scale = np.maximum(1.0, np.max(np.abs(b), axis=1, keepdims=True))
    assert np.max(np.abs(a - b) / scale) <= 1e-8


# ---------------------------------------------------------------------------
# 4. Sizing by order
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sized():
    return {sc.name: tasks.size_by_order(*sc.build(), order=K) for sc in SCENARIOS}


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.name)
def test_orders_0_and_1_are_size_insert_s(sized, scenario):
    ref = size_insert(*scenario.build(), method="shooting")
    got = sized[scenario.name]
    for k, value in enumerate((ref.W_over_R_order0, ref.W_over_R_order1)):
        assert abs(got.W_over_R_by_order[k] - value) <= 1e-9 * abs(value)
    assert abs(got.r_star_by_order[1] - ref.r_star_order1) <= 1e-9 * ref.r_star_order1
    assert abs(got.r_wall_by_order[1] - ref.r_wall_order1) <= 1e-9 * ref.r_wall_order1


def test_undefined_orders_say_why_and_give_no_number(sized):
    got = sized[SCENARIOS[0].name]  # delta = 30, mu = 0.2, thetaW = 40: order 2's curve turns radial at the top
    assert got.W_over_R_by_order[2] is None and got.r_star_by_order[2] is None
    assert "order-2 downstream stress characteristic" in got.reasons_by_order[2]
    assert got.reasons_by_order[0] is None and got.reasons_by_order[1] is None
    assert got.status is Status.BREAKDOWN and got.verdict == "undefined"
    assert got.expansion_error_W_over_R == pytest.approx(abs(got.W_over_R_by_order[1] - got.W_over_R_by_order[0]))


def test_as_dict_has_the_cli_keys(sized):
    got = sized[SCENARIOS[2].name]
    d = got.as_dict()
    for key in ("W_over_R_by_order", "expansion_error_W_over_R", "expansion_verdict", "reasons_by_order",
                "correction_ratios", "stress_term_ratio_by_order", "r_star_by_order"):
        assert key in d
    assert d["W_over_R_by_order"] == list(got.W_over_R_by_order)
    assert len(d["correction_ratios"]) == K - 1
    assert d["stress_term_ratio_by_order"][0] == pytest.approx(1.0)
    import json

    json.dumps(d)


def test_velocities_singular_make_orders_from_2_undefined():
    sc = problems.family("special")[1]  # psi_w beyond 45 deg: a stagnant zone
    got = tasks.size_by_order(*sc.build(), order=2)
    assert got.W_over_R_by_order[2] is None
    assert "singular" in got.reasons_by_order[2]
    assert got.verdict == "undefined"


def test_nlp_sizing_agrees_with_shooting(sized):
    sc = SCENARIOS[2]
    got = tasks.size_by_order(*sc.build(), order=K, method="nlp")
    ref = sized[sc.name]
    assert got.method == "nlp"
    for a, b in zip(got.W_over_R_by_order, ref.W_over_R_by_order):
        assert abs(a - b) <= 1e-8 * abs(b)
    assert got.verdict == ref.verdict


@pytest.mark.parametrize("W_over_R,verdict,ratios", [
    ((1.0, 0.8, 0.75, 0.74), "converging", (0.25, 0.2)),
    ((1.0, 0.8, 0.75, 0.9), "not converging", (0.25, 3.0)),
    ((1.0, 0.8, 0.75, None), "not converging", (0.25, None)),
    ((1.0, 0.8, None, None), "undefined", (None, None)),
])
def test_verdict_rule(W_over_R, verdict, ratios):
    error, got_ratios, got_verdict = tasks.judge_series(W_over_R, 3)
    assert got_verdict == verdict
    np.testing.assert_allclose([r if r is not None else np.nan for r in got_ratios],
                               [r if r is not None else np.nan for r in ratios], rtol=1e-12)


@pytest.mark.parametrize("kwargs,name", [({"order": -1}, "order"), ({"order": 7}, "order"), ({"order": 1.0}, "order"),
                                         ({"method": "fast"}, "method"), ({"characteristics": "x"}, "characteristics")])
def test_invalid_arguments_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        tasks.size_by_order(Material(30, mu=0.2), Hopper(30), **kwargs)


def test_invalid_points_name_the_parameter():
    with pytest.raises(ValueError, match="points"):
        tasks.fields_by_order(Material(30, mu=0.2), Hopper(30), points=1)


def test_velocity_characteristics_orders_0_and_1_are_size_insert_s():
    material, hopper = Material(35.0, mu=0.2), Hopper(20.0)
    got = tasks.size_by_order(material, hopper, order=1, characteristics="velocity")
    ref = size_insert(material, hopper, characteristics="velocity", method="shooting")
    for k, value in enumerate((ref.W_over_R_order0, ref.W_over_R_order1)):
        assert abs(got.W_over_R_by_order[k] - value) <= 1e-9 * abs(value)
