"""C export: generate, compile with the system compiler, load, and reproduce the Python results."""

import math
import os

import casadi as ca
import numpy as np
import pytest

from hoppercas import testing as problems
from hoppercas.codegen import export as ex
from hoppercas.cli import main
from hoppercas import Hopper, Material
from hoppercas.model.parameters import parameter_vector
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


def test_readme_and_headers_written(built):
    d, files, _ = built
    names = {os.path.basename(f) for f in files}
    assert {"hoppercas_rhs.h", "hoppercas_stages.h", "hoppercas_sizing.h", "README.md", "Makefile", "main.c",
            "hoppercas_loader.py"} <= names
    text = open(os.path.join(d, "README.md")).read()
    assert "cc -O2 -fPIC -shared" in text and "hoppercas_fast_w_over_r" in text
    header = open(os.path.join(d, "hoppercas_sizing.h")).read()
    assert "hoppercas_fast_w_over_r" in header and "hoppercas_w_over_r(" not in header  # no unchecked function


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


PAPER = Material(40, wall_friction=23), Hopper(35)
HARD = Material(45, mu=0.2), Hopper(40)


@pytest.mark.parametrize("design", [PAPER, HARD], ids=["paper", "hard"])
def test_exported_function_is_the_python_fast_path(design):
    """The exported Function (evaluated by CasADi) gives FastSizing's status and numbers, to 1e-12,
    from the 5-entry parameter vector: the same Function, called from the boundary-value guess."""
    from hoppercas.methods.fast import FastSizing

    p = parameter_vector(*design)
    status, wr, r_star, r_wall, estimate = (np.asarray(v).ravel() for v in ex.fast_sizing_function()(p))
    python = FastSizing("stress").solve(p)
    assert int(status[0]) == python.status == 0, python.reason
    assert np.max(np.abs(wr - python.W_over_R)) <= 1e-12 and np.max(np.abs(r_star - python.r_star)) <= 1e-12
    assert np.max(estimate) <= 1e-8


@pytest.mark.slow
def test_build_file_main_and_loader_answer_what_python_answers(built):
    """make builds the library and main.c from the exported files (-O2); main.c prints the paper's
    example (status 0, Python's W/R to 1e-12); the ctypes loader gives Python's numbers on the paper's
    example and on the hard case (delta 45, mu 0.2, theta_W 40), status 0 on both."""
    import subprocess
    import sys
    import time

    from hoppercas.methods.fast import FastSizing

    d, _, _ = built
    t0 = time.perf_counter()
    subprocess.run(["make", "-C", d, "-s"], check=True, capture_output=True, text=True)
    build_s = time.perf_counter() - t0
    run = subprocess.run([os.path.join(d, "hoppercas_main")], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    lines = dict(line.rsplit(" ", 1) for line in run.stdout.splitlines()[:3])
    python = FastSizing("stress").solve(parameter_vector(*PAPER))
    assert run.stdout.startswith("status 0 OK")
    assert float(lines["W/R order0"]) == pytest.approx(python.W_over_R[0], abs=1e-12)
    assert float(lines["W/R order1"]) == pytest.approx(python.W_over_R[1], abs=1e-12)
    sys.path.insert(0, d)
    try:
        import hoppercas_loader
    finally:
        sys.path.remove(d)
    lib = hoppercas_loader.FastSizingLibrary(os.path.join(d, "libhoppercas_sizing.so"))
    for design in (PAPER, HARD):
        p = parameter_vector(*design)
        out, python = lib.w_over_r(p), FastSizing("stress").solve(p)
        assert out["status"] == python.status == 0, (out, python.reason)
        assert np.max(np.abs(np.array(out["W_over_R"]) - python.W_over_R)) <= 1e-12
        assert np.max(np.abs(np.array(out["r_wall"]) - python.r_wall)) <= 1e-12
    print(f"make (library + main, -O2): {build_s:.1f} s")
