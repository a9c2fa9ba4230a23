"""Export CasADi functions to C: right-hand sides, multiple-shooting residuals, and W/R.

Everything exported is built from code-generable parts only: SX right-hand sides, the
fixed-step RK4 interval integrator (mapped over the intervals, MX, so the C stays compact),
and CasADi's ``fast_newton`` rootfinder for the sizing function.  ``fast_newton`` is used
rather than IPOPT because the sizing system is square (Newton's method is what IPOPT does
on it anyway) and because CasADi generates self-contained C for it, with no IPOPT library
to link.  The sizing function carries its own initial guess (built from the boundary values,
as the Python solver's) and a fixed five-step continuation in wall friction (μ·0, μ/4, …, μ).

Generated files: ``hoppercas_rhs.c/.h``, ``hoppercas_stages.c/.h``, ``hoppercas_sizing.c/.h``
and ``README.md`` (how to compile and call).  ``hoppercas_sizing.c`` also holds
``hoppercas_fast_w_over_r``: the library's fast path (block-by-block fixed-step shooting,
:mod:`hoppercas.methods.fast`) with its convergence, admissibility and error-estimate checks
inside, reported as a status.
"""

from __future__ import annotations

import functools
import os
import textwrap

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.stages import sizing_stage_name, stage
from hoppercas.methods.transcription import MultipleShooting
from hoppercas.codegen.compiler import compile_shared, find_c_compiler

__all__ = ["export", "find_c_compiler", "compile_shared", "sizing_function", "fast_sizing_function", "FAST_STATUS",
           "compiled_sizing_function", "compiled_fast_sizing_function",
           "evaluate_sizing", "rhs_functions", "residual_functions", "WHAT", "STAGE_TRANSCRIPTION", "SIZING_TRANSCRIPTION", "RHS_STAGES", "RESIDUAL_STAGES"]

WHAT = ("rhs", "stages", "sizing")
RHS_STAGES = ("order0", "order1", "velocity", "sizing_stress_monolithic")
RESIDUAL_STAGES = ("order0", "order1", "velocity")
#: Fixed structure of the exported residuals (the library's default transcription).
STAGE_TRANSCRIPTION = MultipleShooting(N=30, integrator="rk4", substeps=8)
#: The sizing function's discretisation: the grid of the library's fast path (sizing.FAST_SIZING).
SIZING_TRANSCRIPTION = MultipleShooting(N=20, integrator="rk4", substeps=8)
_CONTINUATION = (0.0, 0.25, 0.5, 0.75, 1.0)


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


@functools.lru_cache(maxsize=None)
def sizing_function(transcription: MultipleShooting = SIZING_TRANSCRIPTION) -> ca.Function:
    """``hoppercas_w_over_r(params) → (W_over_R, r_star)``, params = (δ, μ, θW, a) in radians.

    Outputs are 2-vectors: order 0 (without correction) and order 1 (with correction).
    Stress characteristics; the same friction on both walls.  No admissibility re-check is
    done inside (a breakdown of the corrected curves gives a meaningless order-1 value):
    callers needing that guarantee use :func:`hoppercas.tasks.sizing.size_insert`.
    """
    tr = transcription.transcribe(stage(sizing_stage_name("stress")), symbolic="MX")
    residual = ca.Function("hoppercas_sizing_residual", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["g"]])
    newton = ca.rootfinder("hoppercas_sizing_newton", "fast_newton", residual, {"abstol": 1e-13, "max_iter": 40})
    q = ca.MX.sym("params", 4)
    delta, mu, theta_w, a = q[0], q[1], q[2], q[3]
    N = transcription.N
    s = ca.DM(np.linspace(0.0, 1.0, N + 1)).T
    psi_w = equations.psi_wall(delta, mu)
    r_top = a / ca.sin(theta_w)
    rows = []
    for n in tr.stage.states:  # the guess the Python solver builds from the boundary values
        if n == "sigma0":
            rows.append(ca.DM.ones(1, N + 1))
        elif n == "psi0":
            rows.append(-psi_w + 2 * psi_w * s)
        elif n.startswith("ln_r_"):
            rows.append(ca.repmat(ca.log(r_top), 1, N + 1))
        else:
            rows.append(ca.DM.zeros(1, N + 1))
    x = ca.vertcat(ca.vec(ca.vertcat(*rows)), ca.repmat(r_top / 3, tr.stage.n_free, 1))
    for t in _CONTINUATION:
        x = newton(x, ca.vertcat(delta, t * mu, t * mu, theta_w, a))
    r_star = ca.vertcat(*[x[int(i)] for i in tr.free_index()])
    sw = ca.sin(theta_w)
    w_over_r = 2 * r_star * sw / (a - r_star * sw)
    return ca.Function("hoppercas_w_over_r", [q], [w_over_r, r_star], ["params"], ["W_over_R", "r_star"])


#: Status codes of ``hoppercas_fast_w_over_r`` (those of :mod:`hoppercas.results`).
FAST_STATUS = {0: "success: converged, curves admissible, error estimate within tolerance",
               1: "Newton did not converge (or NaN)", 3: "a characteristic left its admissible range",
               4: "the error estimate exceeds the tolerance"}


def fast_sizing_function(steps: int = 80, tolerance: float = 1e-8) -> ca.Function:
    """``hoppercas_fast_w_over_r(params) → (W_over_R[2], r_star[2], error_estimate, status)``.

    The library's fast path (:mod:`hoppercas.methods.fast`, ``steps`` RK4 steps and the
    half-step solve), from the guess built from the boundary values, with its checks done
    inside: ``status`` is 0 only if Newton converged (every boundary residual ≤ 1e-10), every
    curve stayed admissible at every node and RK4 stage, and both error estimates (of W/R and
    of the curves, in W/R) are ≤ ``tolerance``; otherwise see :data:`FAST_STATUS` (the values
    are then not to be used).  params = (δ, μ, θW, a) in radians, the same friction on both
    walls; W/R and r* are Richardson-extrapolated, index 0 without and 1 with the correction.
    """
    from hoppercas.tasks.characteristics import ADMISSIBLE_MARGIN
    from hoppercas.methods.fast import RESIDUAL_TOLERANCE, default_guess
    from hoppercas.methods.fast import fast_sizing_function as fast_function

    fast = fast_function("stress", steps, compiled=False)  # the CasADi graph, generated below
    q = ca.MX.sym("params", 4)
    delta, mu, theta_w, a = q[0], q[1], q[2], q[3]
    p = ca.vertcat(delta, mu, mu, theta_w, a)
    packed = fast.function(default_guess(p), p)

    def out(name):
        offset, size, _ = fast.layout[name]
        return packed[offset:offset + size]

    summary = out("summary")
    residual, margin, total, smallest = ca.fmax(summary[0], summary[1]), summary[2], summary[3], summary[4]
    estimate = ca.fmax(summary[5], summary[6])
    r_star = out("r_star")
    w_over_r = equations.insert_geometry(r_star, theta_w, a)[2]
    converged = ca.logic_and(ca.fabs(total) < 1e300, residual <= RESIDUAL_TOLERANCE)  # NaN compares false
    status = ca.if_else(converged, ca.if_else(ca.logic_and(margin > ADMISSIBLE_MARGIN, smallest > 0),
                                              ca.if_else(estimate <= tolerance, 0, 4), 3), 1)
    return ca.Function("hoppercas_fast_w_over_r", [q], [w_over_r, r_star, estimate, status],
                       ["params"], ["W_over_R", "r_star", "error_estimate", "status"])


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
    """Write C sources, headers and a README for ``what`` into ``out_dir``; returns the paths.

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
        files += _generate([sizing_function(), fast_sizing_function()], "hoppercas_sizing", out_dir)
    readme = os.path.join(out_dir, "README.md")
    with open(readme, "w") as fh:
        fh.write(_readme(what))
    return files + [readme]


def _readme(what) -> str:
    tr, sz = STAGE_TRANSCRIPTION, SIZING_TRANSCRIPTION
    parts = [textwrap.dedent("""\
        # hoppercas: generated C

        CasADi-generated, self-contained C (no CasADi or Python at run time). Compile each file into
        a shared library or link it into your program:

            cc -O2 -fPIC -shared hoppercas_sizing.c -o libhoppercas_sizing.so -lm

        Every function `f` comes with `f_work(&sz_arg, &sz_res, &sz_iw, &sz_w)` (work sizes),
        `f_sparsity_in/out`, and `int f(const casadi_real** arg, casadi_real** res, casadi_int* iw,
        casadi_real* w, int mem)` which returns 0 on success. Inputs and outputs are dense column-major
        arrays unless the sparsity says otherwise (the Jacobians are sparse: read their sparsity
        patterns with `f_sparsity_out(0)`, in CasADi's compressed-column format). From Python,
        `casadi.external("f", "lib.so")` loads any of them.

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
        parts.append(textwrap.dedent(f"""\
            ## hoppercas_sizing.c
            `hoppercas_w_over_r(params[4]) -> (W_over_R[2], r_star[2])` with params = (delta, mu, theta_W, a),
            radians; index 0 is without, 1 with the first-order correction (stress characteristics, the
            same friction on both walls). Inside: fast_newton on the sizing residual (N = {sz.N}, {sz.substeps}
            RK4 steps per interval) from a guess built from the boundary values, continued in wall friction
            over mu * (0, 1/4, 1/2, 3/4, 1). A non-zero return value or NaN outputs mean the Newton iteration
            failed. No
            admissibility check of the corrected characteristics is made here; use the Python library where
            that matters.

            `hoppercas_fast_w_over_r(params[4]) -> (W_over_R[2], r_star[2], error_estimate[1], status[1])`,
            the same params: the library's fast path (block-by-block shooting on 80 RK4 steps and a 40-step
            solve for the Richardson error estimates, extrapolated values; docs/sizing.md), with its
            checks inside. Use the values only if status == 0 (converged, curves admissible, estimated W/R
            error <= 1e-8); 1: Newton did not converge, 3: a characteristic left its admissible range,
            4: the estimate exceeds 1e-8. It starts from the boundary values alone, so designs far from
            that guess (high friction, steep curves) give status != 0 where the Python library's
            fallbacks would still answer. Called like `hoppercas_w_over_r` below, with res[2] and res[3]
            pointing at one casadi_real each.

                #include "hoppercas_sizing.h"
                #include <stdio.h>
                #include <math.h>
                int main(void) {{
                  casadi_int sz_arg, sz_res, sz_iw, sz_w;
                  hoppercas_w_over_r_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
                  casadi_int iw[sz_iw]; casadi_real w[sz_w];
                  casadi_real params[4] = {{40 * M_PI / 180, 0.2, 30 * M_PI / 180, 1.0}}, wr[2], rs[2];
                  const casadi_real* arg[sz_arg]; casadi_real* res[sz_res];
                  arg[0] = params; res[0] = wr; res[1] = rs;
                  if (hoppercas_w_over_r(arg, res, iw, w, 0)) return 1;
                  printf("W/R = %.10g (order 0), %.10g (order 1)\\n", wr[0], wr[1]);
                  return 0;
                }}
            """))
    return "\n".join(parts)


@functools.lru_cache(maxsize=None)
def compiled_sizing_function():
    """The sizing function compiled to a shared library (disk-cached) and loaded: (Function, build seconds)."""
    from hoppercas.codegen.cache import compile_functions

    lib = compile_functions([sizing_function()], "hoppercas_sizing")
    return lib.functions["hoppercas_w_over_r"], lib.build_time_s


@functools.lru_cache(maxsize=None)
def compiled_fast_sizing_function():
    """:func:`fast_sizing_function` compiled to a shared library (disk-cached) and loaded: (Function, build seconds)."""
    from hoppercas.codegen.cache import compile_functions

    lib = compile_functions([fast_sizing_function()], "hoppercas_fast_sizing")
    return lib.functions["hoppercas_fast_w_over_r"], lib.build_time_s


def _degrees_to_params(material, hopper):
    return [material.delta_rad, material.mu, hopper.theta_w_rad, hopper.a]


def evaluate_sizing(fn, material, hopper):
    """(W/R order 0, W/R order 1) from a sizing function (Python or compiled)."""
    out = fn(_degrees_to_params(material, hopper))
    wr = np.asarray(out[0] if isinstance(out, (list, tuple)) else out).ravel()
    return float(wr[0]), float(wr[1])

