"""Export CasADi functions to C: right-hand sides, multiple-shooting residuals, and the fast sizing.

Everything exported is built from code-generable parts only.  ``hoppercas_sizing.c`` holds
``hoppercas_fast_w_over_r`` (orders 0 and 1; ``hoppercas_fast_w_over_r_order{K}`` for
``export(..., order=K)``): the library's fast path itself (:class:`hoppercas.methods.fast.FastSizing`,
the same CasADi Function: block-by-block RK6 shooting, its refinement on regraded grids and its
homotopy in wall friction inside).  Its ``status`` output is ``int(Status)``, the library's one
status; ``detail`` is the fast path's finer reason (:data:`FAST_STATUS`, :data:`Detail`).  No
exported function returns a number without a status.

:func:`export` also writes a Makefile, ``main.c`` (sizes the paper's example and prints W/R, the
status and the detail) and ``hoppercas_loader.py`` (ctypes, no CasADi needed) next to the sources,
from the templates in ``codegen/templates``; the header, ``main.c``, the loader and the README get
both code tables from the Python enums.
"""

from __future__ import annotations

import functools
import math
import os
import textwrap

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.parameters import parameter_vector
from hoppercas.model.stages import stage
from hoppercas.methods import fast as _fast
from hoppercas.methods.fast import near_singular_code
from hoppercas.methods.transcription import MultipleShooting
from hoppercas.codegen.compiler import compile_shared, find_c_compiler
from hoppercas.status import Status, reason_enum

__all__ = ["export", "find_c_compiler", "compile_shared", "fast_sizing_function", "FAST_STATUS", "FAST_OUTPUTS",
           "Detail", "EXPORT_ORDERS", "C_ADVICE", "sizing_function_name", "output_sizes", "as_status",
           "valid_parameters", "status_tables_c",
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


#: The exported fast function's finer reasons (its ``detail`` output): the fast path's own table
#: (one place: :data:`hoppercas.methods.fast.FAST_STATUS`), code → (name, meaning).
FAST_STATUS = _fast.FAST_STATUS
#: :data:`FAST_STATUS` as an enum (:class:`hoppercas.status.Reason`): ``Detail(code).name``,
#: ``.message`` and ``.status`` (the :class:`Status` it maps onto, :data:`hoppercas.methods.fast.AS_STATUS`).
Detail = reason_enum("Detail", FAST_STATUS, _fast.AS_STATUS, module=__name__)
#: The orders the exported fast function can be built for (``export(..., order=K)``).
EXPORT_ORDERS = _fast.ORDERS
#: The exported function's outputs, in order (``detail`` last, so that the first five keep their places).
FAST_OUTPUTS = ("status", "W_over_R", "r_star", "r_wall", "estimate", "detail")
#: What a C user does with each status of the exported function.
C_ADVICE = {
    Status.OK: "use the numbers of that order",
    Status.NOT_CONVERGED: "the fast path declined (a property of the solver): size the design with the library "
                          "(`hoppercas size`, method auto), which answers it or proves why not "
                          "(e.g. NO_SOLUTION)",
    Status.NO_SOLUTION: "no order-0 solution exists: no insert for these parameters (the exported function "
                        "never proves this itself; its declines are NOT_CONVERGED or RECHECK_FAILED)",
    Status.VELOCITY_SINGULAR: "orders >= 2 are undefined here (a stagnant zone); orders 0 and 1 keep their own "
                              "status",
    Status.RECHECK_FAILED: "declined: the error estimate stayed too large; as NOT_CONVERGED, use the library",
    Status.BREAKDOWN: "that order's insert size is undefined for these parameters (the corrected "
                      "characteristics break down); the lower orders keep their own status",
    Status.INVALID_INPUT: "p is outside the model's valid range (0 < delta < pi/2, 0 <= mu <= tan delta on both "
                          "walls, 0 < theta_W < pi/2, a > 0, all finite): fix the input",
}


def sizing_function_name(order: int = 1) -> str:
    """The exported fast function's name at ``order``: ``hoppercas_fast_w_over_r`` (order 1), else
    ``hoppercas_fast_w_over_r_order{K}`` (a different signature: a different name)."""
    return "hoppercas_fast_w_over_r" if order == 1 else f"hoppercas_fast_w_over_r_order{order}"


def output_sizes(order: int = 1) -> dict:
    """Output name → length at ``order`` K: status and detail K (orders 0 and 1 share the first
    entry, order k >= 2 has entry k − 1), the numbers K + 1 (one per order)."""
    return {name: order if name in ("status", "detail") else order + 1 for name in FAST_OUTPUTS}


def _validate_export_order(order):
    if isinstance(order, bool) or not isinstance(order, int) or order not in EXPORT_ORDERS:
        raise ValueError(f"order must be one of {EXPORT_ORDERS}, got {order!r}")


def as_status(code):
    """``int(Status)`` of a :data:`FAST_STATUS` code, as a CasADi expression (nested ``if_else`` built
    from :data:`hoppercas.methods.fast.AS_STATUS`; an unknown code is NOT_CONVERGED)."""
    out = ca.MX(int(Status.NOT_CONVERGED)) if isinstance(code, ca.MX) else int(Status.NOT_CONVERGED)
    for fast_code, status in sorted(_fast.AS_STATUS.items()):
        out = ca.if_else(code == fast_code, int(status), out)
    return out


def valid_parameters(p):
    """1 where ``p`` = (δ, μ_insert, μ_hopper, θW, a) is in the model's valid range (as
    :class:`~hoppercas.model.parameters.Material` and ``Hopper`` require; NaN and inf are not), as a
    CasADi expression."""
    delta, mu_insert, mu_hopper, theta_w, a = (p[i] for i in range(5))
    half_pi = math.pi / 2
    checks = [delta > 0, delta < half_pi, theta_w > 0, theta_w < half_pi, a > 0, a < math.inf]
    for mu in (mu_insert, mu_hopper):
        # wall friction angle <= delta (1e-12 rad: the rounding of tan and atan)
        checks += [mu >= 0, ca.atan(mu) <= delta + 1e-12]
    valid = checks[0]
    for check in checks[1:]:
        valid = ca.logic_and(valid, check)
    return valid


@functools.lru_cache(maxsize=None)
def fast_sizing_function(kind: str = "stress", steps: int | None = None, rtol: float | None = None,
                         atol: float | None = None, order: int = 1) -> ca.Function:
    """The exported fast sizing: ``p[5] → (status, W_over_R, r_star, r_wall, estimate, detail)``.

    The Python fast path's Function itself (:class:`hoppercas.methods.fast.FastSizing` at
    ``order``: the homotopy and the refinement inside), called from the boundary-value guess on the
    uniform grid with the tolerances fixed, so the C needs nothing but ``p`` = (δ, μ_insert,
    μ_hopper, θW, a) in radians and coefficients (:func:`hoppercas.model.parameters.parameter_vector`).

    Parameters
    ----------
    kind : {"stress", "velocity"}
    steps : int, optional
        RK6 steps of the first grid (default: the fast path's for ``order``, ``default_steps(order)``).
    rtol, atol : float, optional
    order : int
        K, 1 … :data:`EXPORT_ORDERS`; named :func:`sizing_function_name`.

    Notes
    -----
    ``status`` [K] is ``int(Status)``: entry 0 for orders 0 and 1, entry k − 1 for order k >= 2
    (which may be undefined where orders 0 and 1 are answered); INVALID_INPUT where ``p`` is outside
    the valid range (:func:`valid_parameters`).  ``detail`` [K] is the fast path's own code
    (:data:`FAST_STATUS`, :data:`hoppercas.codegen.export.Detail`), which maps onto ``status``
    (:data:`hoppercas.methods.fast.AS_STATUS`) except for invalid input, where it is not meaningful.
    ``W_over_R``, ``r_star``, ``r_wall``, ``estimate`` [K + 1], one per order 0 … K; the first
    three are NaN unless that order's status is 0; ``estimate`` is the relative error estimate of
    W/R (<= rtol where status is 0, with atol/|W/R| added).
    """
    _validate_export_order(order)
    steps = _fast.default_steps(order) if steps is None else steps
    rtol = _fast.DEFAULT_RTOL if rtol is None else rtol
    atol = _fast.DEFAULT_ATOL if atol is None else atol
    p = ca.MX.sym("p", len(equations.PARAMETER_NAMES))
    graph = _fast.fast_sizing_function(kind, steps, compiled=False, order=order)  # the graph, not compiled
    fn, layout = graph.function, graph.layout
    u0 = _fast.default_guess(p)
    if order > 1:
        u0 = ca.vertcat(u0, ca.DM.nan(order - 1))  # ln r*_k from the order below
    packed = fn(u0, _fast.uniform_grid(steps), p, ca.DM([rtol, atol]))

    def out(name):
        offset, size, _ = layout[name]
        return packed[offset:offset + size]

    prefixes = [""] + [_fast.order_prefix(k) for k in range(2, order + 1)]
    valid = valid_parameters(p)
    codes, statuses, columns = [], [], {"W_over_R": [], "r_star": [], "r_wall": [], "estimate": []}
    for prefix in prefixes:
        code = near_singular_code(out(prefix + "status"), p)  # the Python fast path's rule, on the graph
        ok = ca.logic_and(valid, code == _fast.OK)
        nan = ca.DM.nan(out(prefix + "W_over_R").numel())
        for name in ("W_over_R", "r_star", "r_wall"):
            columns[name].append(ca.if_else(ok, out(prefix + name), nan))
        columns["estimate"].append(out(prefix + "relative_estimate"))
        codes.append(code)
        statuses.append(ca.if_else(valid, as_status(code), int(Status.INVALID_INPUT)))
    outputs = [ca.vertcat(*statuses)] + [ca.vertcat(*columns[name]) for name in FAST_OUTPUTS[1:5]] + \
              [ca.vertcat(*codes)]
    name = sizing_function_name(order) + ("" if kind == "stress" else f"_{kind}")
    return ca.Function(name, [p], outputs, ["p"], list(FAST_OUTPUTS))


# ---------------------------------------------------------------------------
# Writing C
# ---------------------------------------------------------------------------

def _generate(functions, name, directory):
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for f in functions:
        cg.add(f)
    cg.generate(os.path.join(directory, ""))
    return [os.path.join(directory, f"{name}.c"), os.path.join(directory, f"{name}.h")]


def export(out_dir: str, what=WHAT, order: int = 1) -> list:
    """Write C sources, headers, a README and (for "sizing") a Makefile, main.c and
    hoppercas_loader.py into ``out_dir``; returns the paths.

    Parameters
    ----------
    out_dir : str
        Created if missing.
    what : str or sequence of {"rhs", "stages", "sizing"}
    order : int
        K of the exported fast sizing (1 … :data:`EXPORT_ORDERS`): orders 0 … K, in
        :func:`sizing_function_name` (order).
    """
    what = (what,) if isinstance(what, str) else tuple(what)
    bad = [w for w in what if w not in WHAT]
    if bad or not what:
        raise ValueError(f"what must be among {WHAT}, got {what!r}")
    _validate_export_order(order)
    os.makedirs(out_dir, exist_ok=True)
    files = []
    if "rhs" in what:
        files += _generate(rhs_functions(), "hoppercas_rhs", out_dir)
    if "stages" in what:
        files += _generate(residual_functions(), "hoppercas_stages", out_dir)
    if "sizing" in what:
        fn = fast_sizing_function(order=order)
        files += _generate([fn], "hoppercas_sizing", out_dir)
        _add_status_tables(files[-1], order)
        for name, text in (("Makefile", _makefile()), ("main.c", _main_c(order)),
                           ("hoppercas_loader.py", _loader(order))):
            path = os.path.join(out_dir, name)
            with open(path, "w") as fh:
                fh.write(text)
            files.append(path)
    readme = os.path.join(out_dir, "README.md")
    with open(readme, "w") as fh:
        fh.write(_readme(what, order))
    return files + [readme]


def _paper_parameters():
    from hoppercas.model.parameters import Hopper, Material

    ex = PAPER_EXAMPLE
    return parameter_vector(Material(ex["delta"], wall_friction=ex["wall_friction"]),
                            Hopper(ex["half_angle"], a=ex["a"]))


def _details():
    return list(Detail)


def _c_text(text: str) -> str:
    """``text`` safe inside a C comment and a C string."""
    return text.replace("*/", "* /").replace("\\", "/").replace('"', "'")


def status_tables_c(order: int = 1) -> str:
    """The C of both tables (``enum hoppercas_status`` from :class:`Status`, ``enum hoppercas_detail``
    from :data:`hoppercas.codegen.export.Detail`), with their meanings and what to do, for the header."""
    name = sizing_function_name(order)
    sizes = output_sizes(order)
    lines = ["", f"/* {name}(p[5]) -> ({', '.join(f'{k}[{n}]' for k, n in sizes.items())}), orders 0 ... {order}.",
             " * status[0], detail[0]: orders 0 and 1; status[k - 1], detail[k - 1]: order k >= 2.",
             " * status is hoppercas.Status; use an order's numbers only where its status is HOPPERCAS_STATUS_OK.",
             " * detail is the fast path's finer reason (hoppercas.codegen.export.Detail); it maps onto status",
             " * (except for INVALID_INPUT, where it is not meaningful). Written by hoppercas export from the",
             " * Python enums. */",
             "#ifndef HOPPERCAS_STATUS_CODES", "#define HOPPERCAS_STATUS_CODES"]
    lines.append("enum hoppercas_status {")
    for status in Status:
        lines.append(f"  /* {_c_text(status.message)}. In C: {_c_text(C_ADVICE[status])} */")
        lines.append(f"  HOPPERCAS_STATUS_{status.name} = {int(status)},")
    lines.append("};")
    lines.append("enum hoppercas_detail {")
    for detail in _details():
        lines.append(f"  /* {_c_text(detail.message)} (status {detail.status.name}) */")
        lines.append(f"  HOPPERCAS_DETAIL_{detail.name} = {int(detail)},")
    lines.append("};")
    lines.append("#endif")
    lines.append(f"#define {name}_ORDER {order}")
    for key, n in sizes.items():
        lines.append(f"#define {name}_SIZE_{key.upper()} {n}")
    return "\n".join(lines) + "\n"


def _add_status_tables(header: str, order: int):
    """Insert :func:`status_tables_c` into a generated header, before its closing ``extern "C"``."""
    with open(header) as fh:
        text = fh.read()
    closing = '#ifdef __cplusplus\n} /* extern "C" */'
    at = text.rfind(closing)
    if at < 0:
        raise RuntimeError(f"unexpected layout of the generated header {header}")
    with open(header, "w") as fh:
        fh.write(text[:at] + status_tables_c(order) + "\n" + text[at:])


_TEMPLATES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "templates")


def _template(name: str, **values) -> str:
    with open(os.path.join(_TEMPLATES, name)) as fh:
        text = fh.read()
    for key, value in values.items():
        text = text.replace("@" + key + "@", str(value))
    return text


def _makefile() -> str:
    return _template("Makefile")


def _main_c(order: int = 1) -> str:
    ex, fn = PAPER_EXAMPLE, fast_sizing_function(order=order)
    return _template("main.c", P=", ".join(repr(float(v)) for v in _paper_parameters()),
                     DELTA=f"{ex['delta']:g}", PHI=f"{ex['wall_friction']:g}", THETA_W=f"{ex['half_angle']:g}",
                     A=f"{ex['a']:g}", NAME=sizing_function_name(order), ORDER=order,
                     W_SIZE=max(1, fn.sz_w()), IW_SIZE=max(1, fn.sz_iw()),
                     ARG_SIZE=max(1, fn.sz_arg()), RES_SIZE=max(1, fn.sz_res()),
                     STATUS_CASES="\n".join(f'    case HOPPERCAS_STATUS_{s.name}: return "{s.name}";' for s in Status),
                     DETAIL_CASES="\n".join(f'    case HOPPERCAS_DETAIL_{d.name}: return "{d.name}";'
                                            for d in _details()))


def _loader(order: int = 1) -> str:
    return _template("hoppercas_loader.py", NAME=sizing_function_name(order), ORDER=order,
                     STATUS_TEXT="; ".join(f"{int(s)} {s.name}" for s in Status),
                     DETAIL_TEXT="; ".join(f"{int(d)} {d.name} ({d.status.name})" for d in _details()),
                     STATUS_TABLE=repr({int(s): (s.name, s.message, C_ADVICE[s]) for s in Status}),
                     DETAIL_TABLE=repr({int(d): (d.name, d.message, int(d.status)) for d in _details()}),
                     OUTPUTS=repr(tuple(output_sizes(order).items())),
                     EXAMPLE=repr([float(v) for v in _paper_parameters()]))


def _cell(text: str) -> str:
    """``text`` inside a Markdown table cell."""
    return text.replace("|", "\\|")


def _readme(what, order: int = 1) -> str:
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
        name = sizing_function_name(order)
        signature = ", ".join(f"{k}[{n}]" for k, n in output_sizes(order).items())
        statuses = "\n".join(f"| {int(s)} | {s.name} | {_cell(s.message)} | {_cell(C_ADVICE[s])} |" for s in Status)
        details = "\n".join(f"| {int(d)} | {d.name} | {_cell(d.message)} | {d.status.name} |" for d in _details())
        parts.append(textwrap.dedent("""\
            ## hoppercas_sizing.c
            `{name}(p[5]) -> ({signature})`, orders 0 ... {order}
            (`hoppercas export --order K`), p = (delta, mu_insert, mu_hopper, theta_W, a) in radians and
            coefficients. `W_over_R`, `r_star`, `r_wall`, `estimate` hold one entry per order 0 ... {order}
            (stress characteristics; 1 is the first-order correction). `status` and `detail` hold
            one entry for orders 0 and 1 together, then one per order k >= 2 (entry k - 1): order k
            can be undefined where the orders below are answered. It is the library's fast path, the
            same CasADi Function as `hoppercas.methods.fast.FastSizing(order={order})`: block-by-block
            shooting on {steps} RK6 steps from the boundary-value guess, a homotopy in wall friction where
            Newton does not converge, refinement (regraded grids, then twice the steps) where the error
            estimate is too large. `estimate` is the relative error estimate of W/R. Use an order's
            numbers only where its status is 0 (they are NaN elsewhere).

            `status` is the library's one status, `hoppercas.Status` (`enum hoppercas_status` in
            hoppercas_sizing.h), the same code as the library's fast path (`method="fast-only"`) gives:

            | code | name | meaning | what to do in C |
            |---|---|---|---|
            """).format(name=name, signature=signature, order=order, steps=_fast.default_steps(order)) + statuses
            + textwrap.dedent("""

            `detail` is the fast path's finer reason (`hoppercas.codegen.export.Detail`, `enum hoppercas_detail`),
            which maps onto `status` (not meaningful where status is INVALID_INPUT):

            | code | name | meaning | status |
            |---|---|---|---|
            """) + details + textwrap.dedent("""

            The fast path never proves that no solution exists: where the library's reference does
            (NO_SOLUTION), the exported function declines (NOT_CONVERGED). BREAKDOWN and
            VELOCITY_SINGULAR are verdicts on the equations; the library (method auto) confirms a
            BREAKDOWN with its reference before it reports one.

            `make` builds `libhoppercas_sizing.so` and `hoppercas_main` (main.c: sizes the paper's example,
            delta = 40 deg, Phi = 23 deg, theta_W = 35 deg, and prints W/R, the status and the detail of
            every order). `python hoppercas_loader.py [delta mu_insert mu_hopper theta_W a]` calls the
            library through ctypes (no CasADi needed); `FastSizingLibrary().w_over_r(p)` from Python.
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
