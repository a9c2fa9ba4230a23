"""C export: generate, compile with the system compiler, load, and reproduce the Python results."""

import math
import os
import re
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from hoppercas import testing as problems
from hoppercas.codegen import export as ex
from hoppercas.codegen.export import Detail
from hoppercas.cli import main
from hoppercas import Hopper, Material, Status
from hoppercas.methods.fast import AS_STATUS, FAST_STATUS, FastSizing
from hoppercas.model.parameters import parameter_vector
from hoppercas.model.stages import stage

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
#: The order of the exported sizing the compiled tests build (one build covers every outcome).
ORDER = 2


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The right-hand sides and the stages' residuals, exported and compiled at -O0: the same IEEE
    arithmetic as -O2 (no -ffast-math), and 10 s instead of 80 s for the 2.8 MB of the residuals."""
    d = str(tmp_path_factory.mktemp("c"))
    files = ex.export(d, what=("rhs", "stages"))
    libs = {name: ex.compile_shared(os.path.join(d, f"{name}.c"), os.path.join(d, f"lib{name}.so"), "-O0")
            for name in ("hoppercas_rhs", "hoppercas_stages")}
    return d, files, libs


@pytest.fixture(scope="module")
def sizing_sources(tmp_path_factory):
    """The fast sizing at order 2, exported (not compiled)."""
    d = str(tmp_path_factory.mktemp("sizing"))
    return d, ex.export(d, what="sizing", order=ORDER)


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


def test_readme_and_headers_written(built, sizing_sources):
    d, files, _ = built
    s, sizing_files = sizing_sources
    names = {os.path.basename(f) for f in files + sizing_files}
    assert {"hoppercas_rhs.h", "hoppercas_stages.h", "hoppercas_sizing.h", "README.md", "Makefile", "main.c",
            "hoppercas_loader.py"} <= names
    assert "cc -O2 -fPIC -shared" in open(os.path.join(d, "README.md")).read()
    text = open(os.path.join(s, "README.md")).read()
    assert "hoppercas_fast_w_over_r_order2(p[5]) -> (status[2], W_over_R[3]" in text and "detail[2]" in text
    header = open(os.path.join(s, "hoppercas_sizing.h")).read()
    assert "hoppercas_fast_w_over_r_order2(" in header and "hoppercas_w_over_r(" not in header  # no unchecked function
    assert "#define hoppercas_fast_w_over_r_order2_SIZE_STATUS 2" in header


def test_status_tables_are_the_python_enums(sizing_sources):
    """The header's enums, main.c's names, the loader's tables and the README's rows are Status and
    Detail (the fast path's FAST_STATUS), code for code; every Status has its advice for C users."""
    d, _ = sizing_sources
    header = open(os.path.join(d, "hoppercas_sizing.h")).read()
    enum = dict(re.findall(r"HOPPERCAS_STATUS_(\w+) = (\d+),", header))
    assert {name: int(code) for name, code in enum.items()} == {s.name: int(s) for s in Status}
    details = dict(re.findall(r"HOPPERCAS_DETAIL_(\w+) = (\d+),", header))
    assert {name: int(code) for name, code in details.items()} == {n: c for c, (n, _) in FAST_STATUS.items()}
    assert [(d_.name, int(d_), d_.status) for d_ in Detail] == [(n, c, AS_STATUS[c]) for c, (n, _) in
                                                                 sorted(FAST_STATUS.items())]
    main_c = open(os.path.join(d, "main.c")).read()
    assert all(f'case HOPPERCAS_STATUS_{s.name}: return "{s.name}";' in main_c for s in Status)
    assert all(f'case HOPPERCAS_DETAIL_{n}: return "{n}";' in main_c for n, _ in FAST_STATUS.values())
    namespace = {}
    exec(compile(open(os.path.join(d, "hoppercas_loader.py")).read(), "loader", "exec"), namespace)
    assert namespace["STATUS"] == {int(s): (s.name, s.message, ex.C_ADVICE[s]) for s in Status}
    assert namespace["DETAIL"] == {c: (n, text, int(AS_STATUS[c])) for c, (n, text) in FAST_STATUS.items()}
    assert namespace["NAME"] == "hoppercas_fast_w_over_r_order2" and namespace["ORDER"] == ORDER
    readme = open(os.path.join(d, "README.md")).read()
    assert all(f"| {int(s)} | {s.name} |" in readme for s in Status)
    assert all(f"| {c} | {n} |" in readme and f"| {AS_STATUS[c].name} |" in readme for c, (n, _) in FAST_STATUS.items())
    # the project README's status table is Status too
    project = open(os.path.join(ROOT, "README.md")).read()
    rows = re.findall(r"^\| (\d) \| `?([A-Z_]+)`? \|", project, re.M)
    assert [(int(c), n) for c, n in rows[:len(Status)]] == [(int(s), s.name) for s in Status]


def test_as_status_is_the_fast_path_table():
    code = ca.MX.sym("code")
    fn = ca.Function("f", [code], [ex.as_status(code)])
    assert {c: int(fn(c)) for c in FAST_STATUS} == {c: int(s) for c, s in AS_STATUS.items()}
    assert int(fn(99)) == Status.NOT_CONVERGED


def test_no_compiler_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(RuntimeError, match="no C compiler found"):
        ex.find_c_compiler()


def test_bad_what_and_order(tmp_path):
    with pytest.raises(ValueError, match="what must be among"):
        ex.export(str(tmp_path), what="everything")
    for order in (0, 7, 1.0, True):
        with pytest.raises(ValueError, match="order must be one of"):
            ex.export(str(tmp_path), what="rhs", order=order)


def test_cli_export(tmp_path, capsys):
    assert main(["export", "--out", str(tmp_path), "--what", "rhs"]) == 0
    assert (tmp_path / "hoppercas_rhs.c").exists() and (tmp_path / "README.md").exists()
    assert "hoppercas_rhs.c" in capsys.readouterr().out


def test_cli_export_order(tmp_path, capsys):
    assert main(["export", "--out", str(tmp_path), "--what", "sizing", "--order", str(ORDER)]) == 0
    assert "hoppercas_fast_w_over_r_order2(" in (tmp_path / "hoppercas_sizing.h").read_text()
    assert "ORDER = 2" in (tmp_path / "hoppercas_loader.py").read_text()


PAPER = Material(40, wall_friction=23), Hopper(35)
HARD = Material(45, mu=0.2), Hopper(40)


@pytest.mark.parametrize("design", [PAPER, HARD], ids=["paper", "hard"])
def test_exported_function_is_the_python_fast_path(design):
    """The exported order-1 Function (evaluated by CasADi) gives FastSizing's status and numbers, to
    1e-12, from the 5-entry parameter vector: the same Function, called from the boundary-value guess;
    its outputs keep their places, ``detail`` last."""
    p = parameter_vector(*design)
    fn = ex.fast_sizing_function()
    assert fn.name() == "hoppercas_fast_w_over_r" and fn.name_out() == list(ex.FAST_OUTPUTS)
    status, wr, r_star, r_wall, estimate, detail = (np.asarray(v).ravel() for v in fn(p))
    python = FastSizing("stress").solve(p)
    assert int(status[0]) == python.status == int(detail[0]) == 0, python.reason
    assert np.max(np.abs(wr - python.W_over_R)) <= 1e-12 and np.max(np.abs(r_star - python.r_star)) <= 1e-12
    assert np.max(estimate) <= 1e-8


#: Designs (problems/*.toml) covering every outcome of the exported order-2 function; the comment is
#: the fast path's verdict (orders 0/1; order 2) and the library's where it differs.
OUTCOMES = {
    "paper": (Material(40, wall_friction=23), Hopper(35)),                 # OK; OK
    "hard_fig44_delta40_end": (Material(40, wall_friction=39.99), Hopper(30)),  # NOT_CONVERGED; the library: OK
    "edge_d49.58_phi20.68_tw51.58": (Material(49.58, wall_friction=20.68), Hopper(51.58)),  # ESTIMATE; BREAKDOWN
    "hard_small_delta": (Material(5, wall_friction=2), Hopper(30)),         # NON_FINITE; the library: NO_SOLUTION
    "hard_half_angle_60": (Material(40, wall_friction=20), Hopper(60)),     # BREAKDOWN; BREAKDOWN
    "hard_stagnant_beyond45": (Material(40, wall_friction=36), Hopper(30)),  # OK; VELOCITY_SINGULAR
    "hard_mu_zero": (Material(30, mu=0.0), Hopper(40)),                      # OK; NON_FINITE
    "grid_delta50_mu0.5_tw40": (Material(50, mu=0.5), Hopper(40)),           # OK; ESTIMATE
}
#: Parameter vectors outside the valid range (Material or Hopper would refuse them).
INVALID = {"mu above tan(delta)": [0.7, 0.3, 1.0, 0.6, 1.0], "delta 0": [0.0, 0.0, 0.0, 0.6, 1.0],
           "a negative": [0.7, 0.3, 0.3, 0.6, -1.0], "NaN": [0.7, math.nan, 0.3, 0.6, 1.0],
           "theta_W 90 deg": [0.7, 0.3, 0.3, math.pi / 2, 1.0]}


@pytest.mark.slow
def test_compiled_c_gives_the_status_of_the_python_fast_path(sizing_sources):
    """make builds the order-2 library and main.c from the exported files (at -O0: the generated C means
    the same at every optimisation level, and -O0 compiles it in a third of -O2's time); main.c sizes the
    paper's example (Python's W/R to 1e-12); through the ctypes loader, on designs giving every outcome
    (OK, a decline, the fast path's verdict on a design without a solution, BREAKDOWN, VELOCITY_SINGULAR
    at order 2, and invalid input), the compiled C gives per order the Status of the Python fast path
    (FastSizing(order=2) through AS_STATUS), its FAST_STATUS code as ``detail``, and its numbers."""
    import time

    d, _ = sizing_sources
    t0 = time.perf_counter()
    subprocess.run(["make", "-C", d, "-s", "CFLAGS=-O0"], check=True, capture_output=True, text=True)
    build_s = time.perf_counter() - t0
    run = subprocess.run([os.path.join(d, "hoppercas_main")], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    python = FastSizing("stress", order=ORDER).solve(parameter_vector(*PAPER))
    lines = run.stdout.splitlines()
    assert len(lines) == ORDER + 1
    for k, line in enumerate(lines):
        assert line.startswith(f"order{k} status 0 OK detail 0 OK W/R "), line
        assert float(line.split()[8]) == pytest.approx(python.W_over_R[k], abs=1e-12)

    sys.path.insert(0, d)
    try:
        import hoppercas_loader
    finally:
        sys.path.remove(d)
    lib = hoppercas_loader.FastSizingLibrary(os.path.join(d, "libhoppercas_sizing.so"))
    fast = FastSizing("stress", order=ORDER)
    seen = set()
    for name, design in OUTCOMES.items():
        p = parameter_vector(*design)
        out, python = lib.w_over_r(p), fast.solve(p)
        want = [int(AS_STATUS[c]) for c in python.status_by_order]
        assert out["status_by_order"] == want, (name, out, python.reason_by_order)
        assert out["detail_by_order"] == list(python.status_by_order), name
        assert out["status_name"] == Status(want[0]).name and out["detail_name"] == Detail(python.status).name
        for key in ("W_over_R", "r_star", "r_wall"):
            got, ref = np.array(out[key]), np.asarray(getattr(python, key))
            assert np.array_equal(np.isnan(got), np.isnan(ref)), (name, key)
            assert np.nanmax(np.abs(got - ref), initial=0.0) <= 1e-12, (name, key)
        seen.update(Status(s) for s in want)
    for name, p in INVALID.items():
        out = lib.w_over_r(p)
        assert out["status_by_order"] == [int(Status.INVALID_INPUT)] * (ORDER + 1), name
        assert all(math.isnan(v) for v in out["W_over_R"]), name
    assert seen == {Status.OK, Status.NOT_CONVERGED, Status.RECHECK_FAILED, Status.BREAKDOWN,
                    Status.VELOCITY_SINGULAR}
    # the design without a solution: the fast path declines (only the reference proves NO_SOLUTION)
    assert problems_expect("hard_small_delta") == "NO_SOLUTION"
    assert lib.w_over_r(parameter_vector(*OUTCOMES["hard_small_delta"]))["status"] == Status.NOT_CONVERGED
    print(f"make (library + main, -O0, order {ORDER}): {build_s:.1f} s")


def problems_expect(name):
    """The sizing status problems/hard.toml declares for scenario ``name``."""
    return next(s for s in problems.family("hard") if s.name == name).expect["size"]
