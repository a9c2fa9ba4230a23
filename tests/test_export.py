"""C export: generate, compile with the system compiler, load, and reproduce the Python results."""

import math
import os

import casadi as ca
import numpy as np
import pytest

from hoppercas import testing as problems
from hoppercas.codegen import export as ex
from hoppercas.cli import main
from hoppercas.model.parameters import parameter_vector
from hoppercas.tasks.sizing import SizingSolver
from hoppercas.model.stages import stage


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("c"))
    files = ex.export(d)
    libs = {name: ex.compile_shared(os.path.join(d, f"{name}.c"), os.path.join(d, f"lib{name}.so"))
            for name in ("hoppercas_rhs", "hoppercas_stages", "hoppercas_sizing")}
    return d, files, libs


def _scenario_states(name, scenario):
    sol = problems.reference(scenario)
    x = sol.state([7.0])[:, 0]
    return x[:stage(name).n_states] if name != "sizing_stress_monolithic" else \
        np.concatenate([x[:4], [-0.3, -0.9, -0.35, -1.0]])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", problems.family("fig41")[::3] + problems.family("delta40")[2:3],
                         ids=lambda s: s.name)
def test_rhs_and_jacobians(built, scenario):
    _, _, libs = built
    p = parameter_vector(*scenario.build())
    for f in ex.rhs_functions():
        name = f.name().removeprefix("hoppercas_").rsplit("_rhs", 1)[0]
        x = _scenario_states(name, scenario)
        c = ca.external(f.name(), libs["hoppercas_rhs"])
        np.testing.assert_allclose(np.asarray(c(0.37, x, p)), np.asarray(f(0.37, x, p)), rtol=1e-12, atol=1e-10)


@pytest.mark.slow
def test_stage_residuals_and_jacobians(built):
    _, _, libs = built
    rng = np.random.default_rng(1)
    for f in ex.residual_functions():
        c = ca.external(f.name(), libs["hoppercas_stages"])
        nx, npar = f.size1_in(0), f.size1_in(1)
        x = 0.5 + 0.1 * rng.standard_normal(nx)
        p = np.concatenate([[math.radians(40), 0.3, 0.3, math.radians(35), 1.0], 0.5 + 0.1 * rng.random(npar - 5)])
        got, want = c(x, p), f(x, p)
        diff = np.max(np.abs(np.asarray(ca.DM(got)) - np.asarray(ca.DM(want))))
        assert diff <= 1e-10 * max(1.0, float(np.max(np.abs(np.asarray(ca.DM(want)))))), f.name()


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [s for s in problems.family("sizing") if s.expect == "converged"
                                      and "size_velocity" not in s.tasks], ids=lambda s: s.name)
def test_compiled_sizing_reproduces_python(built, scenario):
    _, _, libs = built
    compiled = ca.external("hoppercas_w_over_r", libs["hoppercas_sizing"])
    m, h = scenario.build()
    got = ex.evaluate_sizing(compiled, m, h)
    assert got == pytest.approx(ex.evaluate_sizing(ex.sizing_function(), m, h), abs=1e-10)
    python = SizingSolver("stress", ex.SIZING_TRANSCRIPTION, nonlinear_solver="newton", recheck_tolerance=None,
                          fallback=None).solve(m, h)
    assert got[0] == pytest.approx(python.W_over_R_order0, abs=1e-8)
    assert got[1] == pytest.approx(python.W_over_R_order1, abs=1e-8)
    ref = problems.reference(scenario, "size")
    assert got[1] == pytest.approx(ref.W_over_R_order1, abs=1e-7)  # the discretisation's own accuracy


def test_readme_and_headers_written(built):
    d, files, _ = built
    names = {os.path.basename(f) for f in files}
    assert {"hoppercas_rhs.h", "hoppercas_stages.h", "hoppercas_sizing.h", "README.md"} <= names
    text = open(os.path.join(d, "README.md")).read()
    assert "cc -O2 -fPIC -shared" in text and "hoppercas_w_over_r" in text
    header = open(os.path.join(d, "hoppercas_sizing.h")).read()
    assert "hoppercas_w_over_r" in header and "hoppercas_fast_w_over_r" in header and "hoppercas_fast_w_over_r" in text


def test_no_compiler_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(RuntimeError, match="no C compiler found"):
        ex.find_c_compiler()


def test_bad_what(tmp_path):
    with pytest.raises(ValueError, match="what must be among"):
        ex.export(str(tmp_path), what="everything")


def test_cli_export(tmp_path, capsys):
    assert main(["export", "--out", str(tmp_path), "--what", "rhs"]) == 0
    assert (tmp_path / "hoppercas_rhs.c").exists() and (tmp_path / "README.md").exists()
    assert "hoppercas_rhs.c" in capsys.readouterr().out


@pytest.mark.parametrize("scenario", [s for s in problems.family("sizing") if "size_velocity" not in s.tasks],
                         ids=lambda s: s.name)
def test_compiled_fast_sizing_is_the_python_fast_path(built, scenario):
    """hoppercas_fast_w_over_r gives the Python fast path's numbers (80 steps, from the default guess)
    and status 0 exactly where that path accepts its answer without continuing in friction; its
    checks are the same."""
    from hoppercas.methods.fast import FixedStepShooting
    from hoppercas.tasks.sizing import CONDENSED_SIZING

    _, _, libs = built
    compiled = ca.external("hoppercas_fast_w_over_r", libs["hoppercas_sizing"])
    m, h = scenario.build()
    if m.insert_mu != m.mu:
        pytest.skip("the exported function takes one friction for both walls")
    wr, r_star, estimate, status = (np.asarray(v).ravel() for v in compiled(ex._degrees_to_params(m, h)))
    python = SizingSolver("stress", fast_shooting=FixedStepShooting(80, tolerance=1e-8), **CONDENSED_SIZING)
    res = python.solve(m, h)
    # Python continues in friction where the cold Newton fails; the exported function does not.
    accepted = res.method == "fast-shooting" and "continued in friction" not in res.message
    assert (int(status[0]) == 0) == accepted, (status, res.diagnostics.get("fast_shooting_rejected"), res.message)
    if accepted:
        assert wr == pytest.approx([res.W_over_R_order0, res.W_over_R_order1], abs=1e-12)
        assert estimate[0] <= 1e-8
        ref = problems.reference(scenario, "size")
        assert wr[1] == pytest.approx(ref.W_over_R_order1, abs=estimate[0] + 1e-11)
