"""The benchmark runs and its rows say what they claim (no timing is asserted here)."""

import json
import math

import numpy as np
import pytest

from hoppercas.bench import BenchRow, format_table, format_targets, plot_pareto, rows_json, run_bench, targets

KEYS = {"task", "method", "settings", "build_s", "solve_s", "error_W_over_R", "error_fields"}


@pytest.fixture(scope="module")
def rows():
    # the fresh-process row and the fast path's distribution (its shooting references over 46 designs)
    # have their own tests
    return run_bench(quick=True, repeats=1, fresh=False, distribution=False)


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
    assert "target" in format_targets(rows) and len(targets(rows)) >= 3
    default = by[("size", "nlp", "rk4 N=30 M=8")]
    assert default.error_W_over_R <= 1e-8
    peers = [r for r in rows if r.method.startswith("scipy")]
    assert all(r.error_W_over_R is not None and r.error_W_over_R < 1e-6 for r in peers), peers
    sweep = [r for r in rows if r.task == "sweep100_mu"][0]
    assert sweep.error_W_over_R <= 1e-8 and math.isfinite(sweep.solve_s)
    compiled = [r for r in rows if r.method == "compiled C"]
    assert compiled and compiled[0].error_W_over_R is not None and compiled[0].error_W_over_R <= 1e-8


def test_fast_distribution_on_three_designs():
    """The fast path's distribution (the bench's "distribution" row, hoppercas.bench_fast.bench_rows): every
    design against its shooting reference, the error within the estimate, the share and times judged."""
    from hoppercas.bench_fast import bench_rows, designs

    chosen = [d for d in designs(0) if d[0] in ("fig47_delta30_tw20", "fig48_delta40_mu0.5", "size_order1_breakdown")]
    dist = bench_rows(repeats=1, design_list=chosen)
    assert [r["name"] for r in dist["rows"]] == [d[0] for d in chosen]
    assert dist["counted"] == 2 and dist["answered"] == 2 and dist["share"] == 1 and not dist["dishonest"]
    assert dist["worst_error"] <= 1e-8 and 0 < dist["median_s"] <= dist["worst_s"]
    breakdown = dist["rows"][-1]
    assert not breakdown["counted"] and breakdown["status_name"] == "BREAKDOWN" and breakdown["error"] is None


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


def test_hard_designs_are_seeded_and_hold_the_near_delta_ones():
    from hoppercas.bench_hard import hard_designs, problem_designs

    designs = hard_designs(n_random=12, near_delta=3, seed=5, problems=False)
    assert [n for n, *_ in designs] == [n for n, *_ in hard_designs(n_random=12, near_delta=3, seed=5, problems=False)]
    near = [(m, h) for name, m, h in designs if name.startswith("near")]
    assert len(designs) == 12 and len(near) == 3
    assert all(0.01 <= m.delta - m.wall_friction <= 0.2 for m, _ in near)
    assert all(20 <= m.delta <= 55 and 0 <= m.wall_friction <= m.delta and 10 <= h.half_angle <= 50
               for _, m, h in designs)
    problems = problem_designs()
    names = {n for n, *_ in problems}
    assert len(problems) >= 40 and {"hard_small_delta", "grid_delta40_mu0.3_tw40"} <= names
    assert len({(repr(m), repr(h)) for _, m, h in problems}) == len(problems)  # each design once
    with pytest.raises(ValueError, match="near_delta"):
        hard_designs(n_random=2, near_delta=3)


def test_hard_distribution_rows_targets_and_report_on_three_designs():
    """Three designs (a typical one, one without a solution (Phi = delta), one 0.5 deg from it, which a rung after the
    fast path answers): the rows, the summary, the targets and the list of designs the fast path did not
    answer (no time is asserted)."""
    from hoppercas.bench_hard import (format_hard, hard_distribution, hard_markdown, hard_targets, not_fast_rows,
                                      summarize)
    from hoppercas.model.parameters import Hopper, Material

    designs = [("typical", Material(40, mu=0.2), Hopper(30)), ("none", Material(30, wall_friction=30), Hopper(30)),
               ("near", Material(30, wall_friction=29.5), Hopper(30))]
    d = hard_distribution(designs, repeats=1)
    by = {r["name"]: r for r in d["rows"]}
    assert d["designs"] == 3 and set(by) == {"typical", "none", "near"}
    assert by["typical"]["status"] == "OK" and by["typical"]["answered_by"] == "fast"
    assert by["typical"]["error"] is not None and by["typical"]["error"] <= 1e-8
    assert by["none"]["status"] == by["none"]["reference"] == "NO_SOLUTION" and by["none"]["error"] is None
    assert all(r["cpu_s"] >= 0 and r["agrees"] for r in d["rows"])
    assert d["solvable"] == 2 and d["statuses"]["NO_SOLUTION"] == 1 and sum(d["statuses"].values()) == 3
    assert d["fast_share"] == d["fast_answered"] / 2
    assert d["worst_cpu_s"] == max(r["cpu_s"] for r in d["rows"]) >= d["p99_cpu_s"] >= d["median_cpu_s"]
    rest = not_fast_rows(d)
    assert "none" in [r["name"] for r in rest] and "typical" not in [r["name"] for r in rest]
    text, md = format_hard(d), hard_markdown(d)
    assert all(r["name"] in text and f"`{r['name']}`" in md for r in rest)
    verdicts = [t["met"] for t in hard_targets(d)]
    assert len(verdicts) == 3
    # the verdicts follow the numbers
    slow = summarize([{**r, "cpu_s": 1.5} for r in d["rows"]])
    assert not hard_targets(slow)[0]["met"] and "1.500 s" in hard_targets(slow)[0]["measured"]
    off = summarize([{**r, "answered_by": "nlp"} if r["name"] == "typical" else r for r in d["rows"]])
    assert off["fast_share"] <= 0.5 and not hard_targets(off)[1]["met"]


def test_fresh_process_cpu_row_and_target():
    """The fresh-process CPU of a cheap command (``--help``), one run: the difference of the medians;
    the target's verdict follows it (no time is asserted)."""
    from hoppercas.bench_hard import fresh_process_cpu, fresh_targets, format_fresh

    d = fresh_process_cpu(repeats=1, command=("--help",))
    assert d["command"] == "hoppercas --help" and len(d["command_cpu_s"]) == len(d["import_cpu_s"]) == 1
    assert d["cpu_s"] == d["command_median_s"] - d["import_median_s"] and d["import_median_s"] > 0
    assert "hoppercas --help" in format_fresh(d)
    [t] = fresh_targets({**d, "cpu_s": 0.5, "met": False})
    assert not t["met"] and "0.500 s" in t["measured"] and "<= 0.3 s" in t["target"]


def test_markdown_report_has_its_header_and_keeps_the_prose_around_its_markers(tmp_path):
    from hoppercas.bench import format_targets, write_markdown
    from hoppercas.bench_hard import summarize
    from hoppercas.bench_report import BEGIN, END, BenchRun, machine_info

    rows_in = [{"name": "a", "delta": 40.0, "phi": 23.0, "theta_w": 35.0, "a": 1.0, "status": "OK",
                "answered_by": "fast", "reference": "OK", "cpu_s": 2e-4, "calls": 3, "error": 1e-11, "agrees": True},
               {"name": "b_near", "delta": 30.0, "phi": 29.9, "theta_w": 30.0, "a": 1.0, "status": "OK",
                "answered_by": "nlp", "reference": "OK", "cpu_s": 0.8, "wall_s": 0.9, "calls": 1, "error": 2e-10, "agrees": True}]
    d = summarize(rows_in)
    fresh = {"command": "hoppercas size", "command_cpu_s": [0.4], "import_cpu_s": [0.35], "command_median_s": 0.4,
             "import_median_s": 0.35, "cpu_s": 0.05, "cold_runs": [], "target_s": 0.3, "met": True, "repeats": 1}
    rows = BenchRun([_row("auto", 1e-3, 1e-9, "fast path (method='auto')"),
                     BenchRow("fresh_process", "auto", "hoppercas size", "typical", 0.0, 0.05, None, None, extra=fresh),
                     BenchRow("hard_distribution", "auto", "2 designs", "set", 0.0, d["median_cpu_s"], d["worst_error"],
                              None, extra=d)], machine_info(), "a test", 60.0, 50.0)
    text = format_targets(rows)
    assert "[met] hoppercas size in a fresh process" in text
    assert "[NOT met] share answered by the fast path itself >= 99%" in text and "b_near" in text
    path = tmp_path / "bench.md"
    path.write_text(f"# Title\n\nprose before\n\n{BEGIN}\nstale\n{END}\n\nprose after\n")
    write_markdown(rows, path, note="the quick bench only")
    out = path.read_text()
    assert "- **Note**: the quick bench only." in out
    assert out.startswith("# Title\n\nprose before\n") and out.rstrip().endswith("prose after")
    assert "stale" not in out and out.count(BEGIN) == out.count(END) == 1
    m = machine_info()
    assert " UTC" in out and m["cpu"] in out and f"Python {m['python']}" in out and f"CasADi {m['casadi']}" in out
    assert "load average at the start" in out and "a test" in out
    assert "| `b_near` | 30.000 | 29.900 | 30.00 | OK | nlp | OK | 800.0 | 900.0 |" in out and "`a`" not in out
    assert "issue" not in out.lower()
    fresh_file = tmp_path / "new.md"  # no markers: the file is the report
    write_markdown(list(rows), fresh_file)
    assert fresh_file.read_text().startswith(BEGIN) and "unknown" in fresh_file.read_text()
