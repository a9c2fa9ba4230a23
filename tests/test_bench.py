"""The benchmark runs and its rows say what they claim (no timing is asserted here)."""

import json
import math

import numpy as np
import pytest

from hoppercas.bench import BenchRow, format_table, format_targets, plot_pareto, rows_json, run_bench, targets

KEYS = {"task", "method", "settings", "build_s", "solve_s", "error_W_over_R", "error_fields"}


@pytest.fixture(scope="module")
def rows():
    return run_bench(quick=True, repeats=1)


@pytest.mark.slow
def test_rows_and_json(rows, tmp_path):
    data = json.loads(rows_json(rows))
    assert all(KEYS <= set(r) for r in data)
    methods = {r["method"] for r in data}
    assert {"shooting", "auto", "fast", "nlp", "scipy solve_ivp+brentq", "scipy solve_bvp", "compiled C"} <= methods
    assert "reference: shooting, CVODES rtol 1e-12" in format_table(rows)
    out = plot_pareto(rows, tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 10_000 and out


@pytest.mark.slow
def test_accuracy_claims(rows):
    by = {(r.task, r.method, r.settings): r for r in rows if not r.note.startswith("fast path")}
    fast = [r for r in rows if r.note.startswith("fast path") and r.case == "typical"][0]
    assert fast.error_W_over_R is not None and fast.error_W_over_R <= 1e-8
    assert "target" in format_targets(rows) and len(targets(rows)) >= 8
    default = by[("size", "nlp", "rk4 N=30 M=8")]
    assert default.error_W_over_R <= 1e-8
    dist = [r for r in rows if r.task == "distribution"][0].extra
    assert dist["counted"] > 0 and 0 <= dist["share"] <= 1 and not dist["dishonest"]
    peers = [r for r in rows if r.method.startswith("scipy")]
    assert all(r.error_W_over_R is not None and r.error_W_over_R < 1e-6 for r in peers), peers
    sweep = [r for r in rows if r.task == "sweep100_mu"][0]
    assert sweep.error_W_over_R <= 1e-8 and math.isfinite(sweep.solve_s)
    compiled = [r for r in rows if r.method == "compiled C"]
    assert compiled and compiled[0].error_W_over_R is not None and compiled[0].error_W_over_R <= 1e-8


def _row(method, solve_s, error, note=""):
    return BenchRow("size", method, "-", "typical", 0.0, solve_s, error, None, note)


def test_speedup_is_only_claimed_against_a_peer_at_least_as_inaccurate():
    fast = _row("auto", 1e-3, 1e-9, "fast path (method='auto')")
    sweep = BenchRow("sweep100_mu", "auto", "-", "typical", 0.0, 0.5, 2e-9, None)
    peers = [_row("scipy solve_ivp+brentq", 0.2, 1e-10), _row("scipy solve_ivp+brentq", 0.1, 3e-9),
             _row("scipy solve_ivp+brentq", 0.04, 1e-6)]
    speed, ratio, swept = targets([fast, sweep] + peers)[:3]
    assert speed["met"] and swept["met"]
    # the fastest peer at an error >= 1e-9 is the 0.04 s one: 40x, short of 50x
    assert "40x" in ratio["measured"] and not ratio["met"]
    speed, ratio, _ = targets([fast, sweep, peers[0]])[:3]  # scipy more accurate at every setting: no claim
    assert not ratio["met"] and "no scipy" in ratio["measured"]
    slow = _row("auto", 20e-3, 1e-9, "fast path (method='auto')")
    assert not targets([slow, sweep] + peers)[0]["met"]


@pytest.mark.parametrize("name", ["order0", "order1", "trace_stress0_down", "trace_stress1_up",
                                  "sizing_stress_monolithic"])
def test_peer_rhs_in_python_is_the_casadi_rhs(name):
    """The scipy peer's plain-Python right-hand side is the same equations, to round-off."""
    import numpy as np

    from hoppercas.bench import python_function
    from hoppercas.model.stages import stage

    st = stage(name)
    f = python_function(st.rhs)
    rng = np.random.default_rng(3)
    for _ in range(20):
        s, x = rng.uniform(0, 1), rng.uniform(-0.5, 1.5, st.n_states)
        x[0] = rng.uniform(0.5, 2.0)  # sigma0 > 0
        p = [math.radians(rng.uniform(25, 50)), 0.2, 0.3, math.radians(rng.uniform(15, 40)), 1.0]
        np.testing.assert_allclose(f((s,), x.tolist(), p), st.rhs(s, x, p).full().ravel(), rtol=1e-13, atol=1e-13)


def test_python_function_refuses_what_it_cannot_translate():
    import casadi as ca

    from hoppercas.bench import python_function

    x = ca.MX.sym("x")
    with pytest.raises(ValueError, match="SX Function"):
        python_function(ca.Function("mx_f", [x], [2 * x]))
    y = ca.SX.sym("y")
    with pytest.raises(ValueError, match="not translated"):
        python_function(ca.Function("erf_f", [y], [ca.erf(y)]))


def test_distribution_and_failure_targets_are_judged_from_their_rows():
    d = {"share": 0.96, "median_s": 0.29e-3, "p95_s": 1.2e-3, "worst_s": 1.5e-3, "worst_error": 2e-9, "counted": 80}
    rows = [BenchRow("distribution", "fast", "-", "set", 0.0, 0.0, None, None, extra=d),
            BenchRow("size_failure", "auto", "case", "hard", 0.0, 2.5, None, None, "BREAKDOWN")]
    verdicts = {t["target"].split(" (")[0]: t["met"] for t in targets(rows)}
    assert verdicts["share answered by the fast path alone >= 0.95"]
    assert not verdicts["p95 warm sizing <= 0.001"] and verdicts["median warm sizing <= 0.0003"]
    assert not verdicts["a failing design reported in <= 2 s warm"]


def test_order2_cost_targets_are_judged_from_their_row():
    def setting(median, worst, above, again=0):
        return {"order1_s": np.ones(3), "order2_s": np.ones(3), "ratio": np.ones(3), "median_ratio": median,
                "worst_ratio": worst, "worst_design": "d", "above": above, "above_solved_again": again}

    cost = {"designs": ["a", "b", "c"], "apart": [],
            "settings": {"FastSizing cold": setting(1.8, 1.9, 0), "FastSizing warm": setting(1.95, 2.3, 3, 1),
                         "size_insert warm": setting(1.99, 2.1, 1)}}
    verdicts = {t["target"].split(" (")[0]: t for t in targets([BenchRow("order2_cost", "fast", "-", "set", 0.0, 0.0,
                                                                          None, None, extra=cost)])}
    assert verdicts["an order-2 sizing within 2x of an order-1 one, at the median"]["met"]
    per_design = verdicts["... for every design"]
    assert not per_design["met"] and "worst 2.30x (FastSizing warm, d)" in per_design["measured"]
    assert "FastSizing warm 3 (1 with the order-0/1 stress solved again)" in per_design["measured"]
    cost["settings"]["size_insert warm"]["median_ratio"] = 2.01
    assert not targets([BenchRow("order2_cost", "fast", "-", "set", 0.0, 0.0, None, None, extra=cost)])[0]["met"]


def test_timed_alternates_blocks_of_calls():
    """Several functions: each called `repeats` times, in blocks of TIMING_BLOCK in turn; the minimum
    time and the last value of each."""
    from hoppercas.bench_fast import TIMING_BLOCK, timed

    calls = []
    out = timed(lambda: calls.append("a") or 1, lambda: calls.append("b") or 2, repeats=TIMING_BLOCK + 2)
    assert calls == ["a"] * TIMING_BLOCK + ["b"] * TIMING_BLOCK + ["a", "a", "b", "b"]
    assert [value for _, value in out] == [1, 2] and all(0 <= best < 1 for best, _ in out)
    calls.clear()
    assert len(timed(lambda: calls.append("a"), repeats=3)) == 1 and calls == ["a"] * 3


def test_order2_cost_measures_every_answered_design():
    """One repeat over problems/: the designs timed are those whose order 2 the fast path answers, each
    setting has a ratio per design, and the rest are listed apart with their order-2 status (no time
    is asserted: the bench judges them)."""
    from hoppercas.bench_fast import ORDER2_SETTINGS, format_order2_cost, order2_cost

    cost = order2_cost(repeats=1)
    assert len(cost["designs"]) >= 25 and cost["apart"]
    assert all("order 2 " in name for name in cost["apart"])
    for key in ORDER2_SETTINGS:
        s = cost["settings"][key]
        assert s["ratio"].shape == (len(cost["designs"]),) and np.all(np.isfinite(s["ratio"]) & (s["ratio"] > 0))
        assert np.array_equal(s["ratio"], s["order2_s"] / s["order1_s"])  # (times themselves are not asserted)
        assert s["above"] == int(np.sum(s["ratio"] > 2)) and s["worst_design"] in cost["designs"]
        assert s["reused"].shape == s["ratio"].shape and s["reused"].dtype == bool
        assert s["above_solved_again"] == int(np.sum((s["ratio"] > 2) & ~s["reused"]))
        if s["reused"].any():
            assert s["worst_reused_ratio"] == np.max(s["ratio"][s["reused"]])
        else:
            assert math.isnan(s["worst_reused_ratio"])
    # most designs answer order 2 on order 1's stress; the cold grid_delta40_mu0.3_tw40 regrades (stress solved again)
    assert np.mean(cost["settings"]["FastSizing warm"]["reused"]) > 0.8
    assert not cost["settings"]["FastSizing cold"]["reused"][cost["designs"].index("grid_delta40_mu0.3_tw40")]
    assert format_order2_cost(cost).splitlines()[0].startswith("setting")
