"""Export CasADi functions to C: right-hand sides, multiple-shooting residuals, and the fast sizing.

Everything exported is built from code-generable parts only.  ``hoppercas_sizing.c`` holds
``hoppercas_fast_w_over_r``: the library's fast path itself (:class:`hoppercas.methods.fast.FastSizing`,
the same CasADi Function: block-by-block RK6 shooting, its refinement on regraded grids and its
homotopy in wall friction inside), with one status output from :data:`FAST_STATUS`.  No exported
function returns a number without a status.

:func:`export` also writes a Makefile, ``main.c`` (sizes the paper's example and prints W/R and
the status) and ``hoppercas_loader.py`` (ctypes, no CasADi needed) next to the sources, from the
templates in ``codegen/templates``.
"""

from __future__ import annotations

import functools
import os
import textwrap

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.parameters import parameter_vector
from hoppercas.model.stages import stage
from hoppercas.methods.transcription import MultipleShooting
from hoppercas.codegen.compiler import compile_shared, find_c_compiler

__all__ = ["export", "find_c_compiler", "compile_shared", "fast_sizing_function", "FAST_STATUS", "FAST_OUTPUTS",
           "compiled_fast_sizing_function", "evaluate_sizing", "rhs_functions", "residual_functions", "WHAT",
           "STAGE_TRANSCRIPTION", "RHS_STAGES", "RESIDUAL_STAGES", "PAPER_EXAMPLE"]

WHAT = ("rhs", "stages", "sizing")
RHS_STAGES = ("order0", "order1", "velocity", "sizing_stress_monolithic")
RESIDUAL_STAGES = ("order0", "order1", "velocity")
#: Fixed structure of the exported residuals (the library's default transcription).
STAGE_TRANSCRIPTION = MultipleShooting(N=30, integrator="rk4", substeps=8)
#: The paper's example that main.c sizes: δ = 40°, Φ = 23° on both walls, θW = 35°, a = 1.
PAPER_EXAMPLE = {"delta": 40.0, "wall_friction": 23.0, "half_angle": 35.0, "a": 1.0}


# ---------------------------------------------------------------------------
# The functions
# ---------------------------------------------------------------------------

def rhs_functions() -> list:
    """Each stage's right-hand side dx/ds(s, x, p) and its Jacobian d(dx/ds)/dx."""
    out = []
    for name in RHS_STAGES:
        st = stage(name)
        s, x, p = ca.SX.sym("s"), ca.SX.sym("x", st.n_states), ca.SX.sym("p", len(equations.PARAMETER_NAMES))
        f = st.rhs(s, x, p)
        base = f"hoppercas_{name}"
        out.append(ca.Function(f"{base}_rhs", [s, x, p], [f], ["s", "x", "p"], ["dx_ds"]))
        out.append(ca.Function(f"{base}_rhs_jac", [s, x, p], [ca.jacobian(f, x)], ["s", "x", "p"], ["jac"]))
    return out


def residual_functions(transcription: MultipleShooting = STAGE_TRANSCRIPTION) -> list:
    """Each stage's multiple-shooting residual g(x, p) and its Jacobian dg/dx (fixed structure)."""
    out = []
    for name in RESIDUAL_STAGES:
        tr = transcription.transcribe(stage(name), symbolic="MX")
        x, p, g = tr.nlp["x"], tr.nlp["p"], tr.nlp["g"]
        base = f"hoppercas_{name}"
        out.append(ca.Function(f"{base}_residual", [x, p], [g], ["x", "p"], ["g"]))
        out.append(ca.Function(f"{base}_residual_jac", [x, p], [ca.jacobian(g, x)], ["x", "p"], ["jac"]))
    return out


def _fast_status_table():
    from hoppercas.methods.fast import FAST_STATUS

    return FAST_STATUS


#: The exported fast function's status codes: the fast path's own table (one place:
#: :data:`hoppercas.methods.fast.FAST_STATUS`), code → (name, meaning).
FAST_STATUS = _fast_status_table()
#: The exported function's outputs, in order.
FAST_OUTPUTS = ("status", "W_over_R", "r_star", "r_wall", "estimate")


@functools.lru_cache(maxsize=None)
def fast_sizing_function(kind: str = "stress", steps: int | None = None, rtol: float | None = None,
                         atol: float | None = None) -> ca.Function:
    """``hoppercas_fast_w_over_r(p[5]) → (status, W_over_R[2], r_star[2], r_wall[2], estimate[2])``.

    The Python fast path's Function itself (:class:`hoppercas.methods.fast.FastSizing`: the
    homotopy and the refinement inside), called from the boundary-value guess on the uniform grid
    with the tolerances fixed, so the C needs nothing but ``p`` = (δ, μ_insert, μ_hopper, θW, a)
    in radians and coefficients (:func:`hoppercas.model.parameters.parameter_vector`).  Use the
    numbers only where ``status == 0`` (:data:`FAST_STATUS`); elsewhere they are NaN.  Index 0 is
    without, 1 with the first-order correction; ``estimate`` is the relative error estimate of
    W/R (≤ rtol where status is 0, with atol/|W/R| added).
    """
    from hoppercas.methods import fast

    steps = fast.DEFAULT_STEPS if steps is None else steps
    rtol = fast.DEFAULT_RTOL if rtol is None else rtol
    atol = fast.DEFAULT_ATOL if atol is None else atol
    fn, layout = fast.fast_path_function(kind, steps)
    p = ca.MX.sym("p", len(equations.PARAMETER_NAMES))
    packed = fn(fast.default_guess(p), fast.uniform_grid(steps), p, ca.DM([rtol, atol]))

    def out(name):
        offset, size, _ = layout[name]
        return packed[offset:offset + size]

    status = out("status")
    ok = status == fast.OK
    nan = ca.DM.nan(2)
    values = [ca.if_else(ok, out(name), nan) for name in ("W_over_R", "r_star", "r_wall")]
    name = "hoppercas_fast_w_over_r" if kind == "stress" else f"hoppercas_fast_w_over_r_{kind}"
    return ca.Function(name, [p], [status, *values, out("relative_estimate")], ["p"], list(FAST_OUTPUTS))


# ---------------------------------------------------------------------------
# Writing C
# ---------------------------------------------------------------------------

def _generate(functions, name, directory):
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for f in functions:
        cg.add(f)
    cg.generate(os.path.join(directory, ""))
    return [os.path.join(directory, f"{name}.c"), os.path.join(directory, f"{name}.h")]


def export(out_dir: str, what=WHAT) -> list:
    """Write C sources, headers, a README and (for "sizing") a Makefile, main.c and
    hoppercas_loader.py into ``out_dir``; returns the paths.

    Parameters
    ----------
    out_dir : str
        Created if missing.
    what : str or sequence of {"rhs", "stages", "sizing"}
    """
    what = (what,) if isinstance(what, str) else tuple(what)
    bad = [w for w in what if w not in WHAT]
    if bad or not what:
        raise ValueError(f"what must be among {WHAT}, got {what!r}")
    os.makedirs(out_dir, exist_ok=True)
    files = []
    if "rhs" in what:
        files += _generate(rhs_functions(), "hoppercas_rhs", out_dir)
    if "stages" in what:
        files += _generate(residual_functions(), "hoppercas_stages", out_dir)
    if "sizing" in what:
        files += _generate([fast_sizing_function()], "hoppercas_sizing", out_dir)
        for name, text in (("Makefile", _makefile()), ("main.c", _main_c()), ("hoppercas_loader.py", _loader())):
            path = os.path.join(out_dir, name)
            with open(path, "w") as fh:
                fh.write(text)
            files.append(path)
    readme = os.path.join(out_dir, "README.md")
    with open(readme, "w") as fh:
        fh.write(_readme(what))
    return files + [readme]


def _paper_parameters():
    from hoppercas.model.parameters import Hopper, Material

    ex = PAPER_EXAMPLE
    return parameter_vector(Material(ex["delta"], wall_friction=ex["wall_friction"]),
                            Hopper(ex["half_angle"], a=ex["a"]))


_TEMPLATES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "templates")


def _template(name: str, **values) -> str:
    with open(os.path.join(_TEMPLATES, name)) as fh:
        text = fh.read()
    for key, value in values.items():
        text = text.replace("@" + key + "@", str(value))
    return text


def _makefile() -> str:
    return _template("Makefile")


def _main_c() -> str:
    ex, fn = PAPER_EXAMPLE, fast_sizing_function()
    return _template("main.c", P=", ".join(repr(float(v)) for v in _paper_parameters()),
                     DELTA=f"{ex['delta']:g}", PHI=f"{ex['wall_friction']:g}", THETA_W=f"{ex['half_angle']:g}",
                     A=f"{ex['a']:g}", W_SIZE=max(1, fn.sz_w()), IW_SIZE=max(1, fn.sz_iw()),
                     ARG_SIZE=max(1, fn.sz_arg()), RES_SIZE=max(1, fn.sz_res()),
                     STATUS_CASES="\n".join(f'    case {code}: return "{name}";'
                                            for code, (name, _) in FAST_STATUS.items()))


def _loader() -> str:
    return _template("hoppercas_loader.py",
                     STATUS_TEXT="; ".join(f"{c} {n}" for c, (n, _) in FAST_STATUS.items()),
                     STATUS_TABLE=repr({c: tuple(v) for c, v in FAST_STATUS.items()}),
                     EXAMPLE=repr([float(v) for v in _paper_parameters()]))


def _readme(what) -> str:
    tr = STAGE_TRANSCRIPTION
    parts = [textwrap.dedent("""\
        # hoppercas: generated C

        CasADi-generated, self-contained C (no CasADi or Python at run time). Compile each file into
        a shared library or link it into your program:

            cc -O2 -fPIC -shared hoppercas_sizing.c -o libhoppercas_sizing.so -lm

        Every function `f` comes with `f_work(&sz_arg, &sz_res, &sz_iw, &sz_w)` (work sizes),
        `f_sparsity_in/out`, `f_checkout()`/`f_release(mem)`, and `int f(const casadi_real** arg,
        casadi_real** res, casadi_int* iw, casadi_real* w, int mem)` which returns 0 on success.
        Inputs and outputs are dense column-major arrays unless the sparsity says otherwise (the
        Jacobians are sparse: read their sparsity patterns with `f_sparsity_out(0)`, in CasADi's
        compressed-column format). From Python, `casadi.external("f", "lib.so")` loads any of them.

        Units and conventions are the library's: rho = g = 1, angles in radians, the parameter vector
        p = (delta, mu_insert, mu_hopper, theta_W, a), and s in [0, 1] with theta = -theta_W + 2 theta_W s.
        """)]
    if "rhs" in what:
        parts.append(textwrap.dedent("""\
            ## hoppercas_rhs.c
            `hoppercas_<stage>_rhs(s, x, p) -> dx/ds` and `hoppercas_<stage>_rhs_jac(s, x, p) -> d(dx/ds)/dx`
            for the stages order0 (x = sigma0, psi0), order1 (+ w, z), velocity (+ v_r0, v_r1, v_theta1,
            flux0) and sizing_stress_monolithic (sigma0, psi0, w, z, ln_r_down0, ln_r_up0, ln_r_down1,
            ln_r_up1).
            """))
    if "stages" in what:
        parts.append(textwrap.dedent(f"""\
            ## hoppercas_stages.c
            `hoppercas_<stage>_residual(x, p) -> g` and `hoppercas_<stage>_residual_jac(x, p) -> dg/dx` for
            order0, order1 and velocity: multiple shooting with N = {tr.N} intervals and {tr.substeps} RK4
            steps per interval. `x` holds the stage's unknown states at the N + 1 nodes, node after node;
            `p` the 5 model parameters followed by the known states (of the earlier stages) at the nodes,
            node after node. `g` = continuity of every interval, then the boundary conditions (3.16)-(3.18).
            Solve g = 0 with Newton's method (the system is square).
            """))
    if "sizing" in what:
        from hoppercas.methods import fast

        codes = "\n".join(f"    {code}  {name:<14} {text}" for code, (name, text) in FAST_STATUS.items())
        parts.append(textwrap.dedent("""\
            ## hoppercas_sizing.c
            `hoppercas_fast_w_over_r(p[5]) -> (status[1], W_over_R[2], r_star[2], r_wall[2], estimate[2])`,
            p = (delta, mu_insert, mu_hopper, theta_W, a) in radians and coefficients. Index 0 is without,
            1 with the first-order correction (stress characteristics). It is the library's fast path,
            the same CasADi Function as `hoppercas.methods.fast.FastSizing`: block-by-block shooting on
            {steps} RK6 steps from the boundary-value guess, a homotopy in wall friction where Newton does
            not converge, refinement (regraded grids, then twice the steps) where the error estimate is
            too large. `estimate` is the relative error estimate of W/R. Use the numbers only where
            status == 0 (they are NaN elsewhere):

            """).format(steps=fast.DEFAULT_STEPS) + codes + textwrap.dedent("""

            `make` builds `libhoppercas_sizing.so` and `hoppercas_main` (main.c: sizes the paper's example,
            delta = 40 deg, Phi = 23 deg, theta_W = 35 deg, and prints W/R and the status).
            `python hoppercas_loader.py [delta mu_insert mu_hopper theta_W a]` calls the library through
            ctypes (no CasADi needed); `FastSizingLibrary().w_over_r(p)` from Python.
            """))
    return "\n".join(parts)


@functools.lru_cache(maxsize=None)
def compiled_fast_sizing_function():
    """:func:`fast_sizing_function` compiled to a shared library (disk-cached) and loaded: (Function, build seconds)."""
    from hoppercas.codegen.cache import compile_functions

    fn = fast_sizing_function()
    lib = compile_functions([fn], "hoppercas_fast_sizing")
    return lib.functions[fn.name()], lib.build_time_s


def evaluate_sizing(fn, material, hopper):
    """(status, W/R order 0, W/R order 1) from the exported fast function (Python or compiled)."""
    out = fn(parameter_vector(material, hopper))
    wr = np.asarray(out[1]).ravel()
    return int(np.asarray(out[0]).ravel()[0]), float(wr[0]), float(wr[1])
