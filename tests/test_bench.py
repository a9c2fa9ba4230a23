"""The benchmark runs and its rows say what they claim (no timing is asserted here)."""

import json
import math

import pytest

from hoppercas.bench import format_table, plot_pareto, rows_json, run_bench

KEYS = {"task", "method", "settings", "build_s", "solve_s", "error_W_over_R", "error_fields"}


@pytest.fixture(scope="module")
def rows():
    return run_bench(quick=True, repeats=1)


@pytest.mark.slow
def test_rows_and_json(rows, tmp_path):
    data = json.loads(rows_json(rows))
    assert all(KEYS <= set(r) for r in data)
    methods = {r["method"] for r in data}
    assert {"shooting", "nlp-ipopt", "nlp-newton", "scipy solve_ivp+brentq", "scipy solve_bvp"} <= methods
    assert "reference: shooting, CVODES rtol 1e-12" in format_table(rows)
    out = plot_pareto(rows, tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 10_000 and out


@pytest.mark.slow
def test_accuracy_claims(rows):
    by = {(r.task, r.method, r.settings): r for r in rows}
    fast = by[("size", "nlp-newton", "rk4 N=20 M=5")]
    assert fast.error_W_over_R is not None and fast.error_W_over_R <= 1e-8
    default = by[("size", "nlp-ipopt", "rk4 N=30 M=8")]
    assert default.error_W_over_R <= 1e-9
    peers = [r for r in rows if r.method.startswith("scipy")]
    assert all(r.error_W_over_R is not None and r.error_W_over_R < 1e-6 for r in peers), peers
    sweep = [r for r in rows if r.task == "sweep100_mu"][0]
    assert sweep.error_W_over_R <= 1e-8 and math.isfinite(sweep.solve_s)
    compiled = [r for r in rows if r.method == "compiled C"]
    assert compiled and compiled[0].error_W_over_R is not None and compiled[0].error_W_over_R <= 1e-8
