"""The bench's outside peers: scipy on the same equations as hoppercas' methods.

``scipy.integrate.solve_bvp`` on the whole sizing BVP, and ``scipy.integrate.solve_ivp`` +
``scipy.optimize.brentq`` shooting, both on the CasADi Functions of :mod:`hoppercas.model.stages`
(the right-hand side written out as plain Python arithmetic by :func:`python_function`, or called
as a CasADi Function in every callback).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.equations import DELTA, MU_HOPPER, MU_INSERT
from hoppercas.model.parameters import parameter_vector
from hoppercas.model.stages import sizing_stage_name, stage, trace_stage_name

__all__ = ["python_function", "peer_rows", "scipy_shooting", "scipy_bvp"]


# ---------------------------------------------------------------------------

_PY_BINARY = {"OP_ADD": "{} + {}", "OP_SUB": "{} - {}", "OP_MUL": "{} * {}", "OP_DIV": "{} / {}",
              "OP_POW": "{} ** {}", "OP_ATAN2": "math.atan2({}, {})", "OP_FMIN": "min({}, {})",
              "OP_FMAX": "max({}, {})"}
_PY_UNARY = {"OP_NEG": "-{}", "OP_TWICE": "2.0 * {}", "OP_SQ": "{0} * {0}", "OP_SQRT": "math.sqrt({})",
             "OP_SIN": "math.sin({})", "OP_COS": "math.cos({})", "OP_TAN": "math.tan({})",
             "OP_EXP": "math.exp({})", "OP_LOG": "math.log({})", "OP_FABS": "abs({})",
             "OP_ATAN": "math.atan({})", "OP_ASIN": "math.asin({})", "OP_ACOS": "math.acos({})",
             "OP_INV": "1.0 / {}", "OP_ASSIGN": "{}"}
_PY_CACHE: dict = {}


def python_function(fn):
    """A plain-Python version of the SX Function ``fn`` (floats in, list of floats out, 1 output).

    The peers' right-hand side: the same instructions as ``fn``, written out as Python
    arithmetic on floats, as a scipy user would hand-code the equations, without CasADi's
    per-call overhead (tens of µs) in every callback.
    """
    if fn.name() in _PY_CACHE:
        return _PY_CACHE[fn.name()]
    if fn.n_out() != 1 or not fn.is_a("SXFunction"):
        raise ValueError(f"python_function needs an SX Function with one output, got {fn}")
    ops = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
    lines = [f"def f({', '.join(f'a{i}' for i in range(fn.n_in()))}):",
             f"    out = [0.0] * {fn.nnz_out(0)}"]
    for k in range(fn.n_instructions()):
        op, i, o = ops[fn.instruction_id(k)], fn.instruction_input(k), fn.instruction_output(k)
        if op == "OP_INPUT":
            lines.append(f"    w{o[0]} = a{i[0]}[{i[1]}]")
        elif op == "OP_OUTPUT":
            lines.append(f"    out[{o[1]}] = w{i[0]}")
        elif op == "OP_CONST":
            lines.append(f"    w{o[0]} = {float(fn.instruction_constant(k))!r}")
        elif op in _PY_BINARY:
            lines.append(f"    w{o[0]} = " + _PY_BINARY[op].format(f"w{i[0]}", f"w{i[1]}"))
        elif op in _PY_UNARY:
            lines.append(f"    w{o[0]} = " + _PY_UNARY[op].format(f"w{i[0]}"))
        else:
            raise ValueError(f"python_function: operation {op} of {fn.name()} is not translated")
    lines.append("    return out")
    namespace = {"math": math}
    exec("\n".join(lines), namespace)  # noqa: S102 - source generated from our own SX graph above
    _PY_CACHE[fn.name()] = namespace["f"]
    return namespace["f"]


class _StageCallables:
    """Numerical rhs / bc of a stage for scipy, from the CasADi Functions (the same equations).

    ``callbacks="python"``: the rhs as plain Python arithmetic (:func:`python_function`);
    ``"casadi"``: by calling the CasADi Function from Python in every callback.
    """

    def __init__(self, name, p, callbacks="python"):
        st = stage(name)
        self.st, self.p = st, np.asarray(p, dtype=float)
        self._p_list = [float(v) for v in self.p]
        self._python = python_function(st.rhs) if callbacks == "python" else None

    def rhs(self, s, x):
        if self._python is not None:
            return np.array(self._python((float(s),), x.tolist(), self._p_list))
        return self.st.rhs(s, x, self.p).full().ravel()

    def rhs_vec(self, s, X):
        m = X.shape[1]
        return equations.mapped(self.st.rhs, m)(s[None, :], X, self.p).full()


def scipy_shooting(m, h, rtol, callbacks="python"):
    """solve_ivp (DOP853) + brentq: σ0(θ1), then r* of each order; order 1 by affine superposition.

    ``callbacks``: how the right-hand side is evaluated (:class:`_StageCallables`).
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    p = parameter_vector(m, h)
    opts = dict(method="DOP853", rtol=rtol, atol=rtol * 1e-2)
    o0 = _StageCallables("order0", p, callbacks)
    psi1, psi2 = equations.psi_wall(p[DELTA], p[MU_INSERT]), equations.psi_wall(p[DELTA], p[MU_HOPPER])

    def end(st, x0):
        sol = solve_ivp(st.rhs, (0.0, 1.0), x0, **opts)
        if not sol.success:
            raise ArithmeticError(sol.message)
        return sol.y[:, -1]

    def residual0(log_sigma):
        try:
            return end(o0, [math.exp(log_sigma), -psi1])[1] - psi2
        except ArithmeticError:
            return math.nan

    hi = 0.0
    while not residual0(hi) < 0:  # large σ0(θ1): ψ0(θ2) below ψ_w (a failed IVP is NaN)
        hi += 1.0
        if hi > 30:
            raise ArithmeticError("no bracket")
    lo, step = hi, 0.5
    while True:  # walk down to R > 0; where the IVP fails, shorten the step towards the failure edge
        r = residual0(lo - step)
        if r > 0:
            lo -= step
            break
        if r < 0:
            lo -= step
            hi = lo
        else:
            step /= 2
            if step < 1e-12:
                raise ArithmeticError("no bracket: the IVP fails before the residual changes sign")
    sigma = math.exp(brentq(residual0, lo, hi, xtol=1e-14, rtol=1e-15))
    x0 = [sigma, -psi1]
    o1 = _StageCallables("order1", p, callbacks)
    bc1 = stage("order1").bc

    def bc_of(u):
        xa = np.array(x0 + list(u))
        return bc1(xa, end(o1, xa), p, []).full().ravel()

    base = bc_of([0.0, 0.0])
    J = np.column_stack([bc_of([1.0, 0.0]) - base, bc_of([0.0, 1.0]) - base])
    w_z = np.linalg.solve(J, -base)
    xa = np.array(x0 + list(w_z))
    out = {}
    ln_top = math.log(h.a / math.sin(h.theta_w_rad))
    for order in (0, 1):
        down = _StageCallables(trace_stage_name("stress", order, "down"), p, callbacks)
        up = _StageCallables(trace_stage_name("stress", order, "up"), p, callbacks)
        stress0 = xa[:2] if order == 0 else xa
        ln_wall = end(down, np.concatenate([stress0, [ln_top]]))[-1]
        f = lambda ln_r: end(up, np.concatenate([stress0, [ln_r]]))[-1] - ln_wall  # noqa: E731
        out[order] = math.exp(brentq(f, ln_top - 6.0, ln_top, xtol=1e-14, rtol=1e-15))
    return _as_sizing(m, h, out)


def scipy_bvp(m, h, tol):
    """solve_bvp on the whole sizing BVP (8 states, r*0 and r*1 as unknown parameters)."""
    from scipy.integrate import solve_bvp

    p = parameter_vector(m, h)
    st = stage(sizing_stage_name("stress", 1, monolithic=True))
    calls = _StageCallables(st.name, p)
    mesh = np.linspace(0.0, 1.0, 21)
    psi1, psi2 = equations.psi_wall(p[DELTA], p[MU_INSERT]), equations.psi_wall(p[DELTA], p[MU_HOPPER])
    ln_top = math.log(h.a / math.sin(h.theta_w_rad))
    y0 = np.zeros((st.n_states, mesh.size))
    y0[0], y0[1] = 1.0, -psi1 + (psi1 + psi2) * mesh
    y0[4:] = ln_top
    guess_r = np.full(2, h.a / math.sin(h.theta_w_rad) / 3)

    def fun(s, y, v):
        return calls.rhs_vec(s, y)

    def bc(ya, yb, v):
        return st.bc(ya, yb, p, v).full().ravel()

    sol = solve_bvp(fun, bc, mesh, y0, p=guess_r, tol=tol, max_nodes=20000)
    if not sol.success:
        raise ArithmeticError(sol.message)
    return _as_sizing(m, h, {0: sol.p[0], 1: sol.p[1]})


def _as_sizing(m, h, r_star):
    from hoppercas.tasks.sizing import SizingResult

    return SizingResult(method="peer", characteristics="stress", status=0, message="", material=m, hopper=h,
                        r_star_order0=float(r_star[0]), r_star_order1=float(r_star[1]))


def peer_rows(case, m, h, ref, repeats, quick):
    """The peers' rows of one case (``ref``: the reference result; times by the bench's median)."""
    from hoppercas.bench_rows import BenchRow, median_time, wr_error

    rows = []
    import importlib.util

    if importlib.util.find_spec("scipy") is None:
        return [BenchRow("size", "scipy", "-", case, 0.0, math.nan, None, None, "scipy not installed")]
    # The peer proper evaluates the right-hand side as plain Python arithmetic (as a scipy user would
    # code it); one row calls the CasADi Function in every callback instead, to show what that costs.
    shooting = [(rtol, "python", "scipy solve_ivp+brentq", "rhs as Python arithmetic")
                for rtol in ((1e-8, 1e-10) if quick else (1e-8, 1e-10, 1e-12))]
    shooting.append((1e-8, "casadi", "scipy ivp+brentq/casadi", "rhs by a CasADi Function call in every callback"))
    for rtol, callbacks, method, note in shooting:
        try:
            t, res = median_time(lambda: scipy_shooting(m, h, rtol, callbacks), repeats)
            rows.append(BenchRow("size", method, f"DOP853 rtol={rtol:g}", case, 0.0, t, wr_error(res, ref), None,
                                 note))
        except (ArithmeticError, ValueError) as exc:
            rows.append(BenchRow("size", method, f"DOP853 rtol={rtol:g}", case, 0.0, math.nan, None, None,
                                 f"failed: {exc}"))
    for tol in ((1e-6,) if quick else (1e-4, 1e-6, 1e-8)):
        try:
            t, res = median_time(lambda: scipy_bvp(m, h, tol), max(1, repeats // 2))
            rows.append(BenchRow("size", "scipy solve_bvp", f"tol={tol:g}", case, 0.0, t, wr_error(res, ref), None))
        except (ArithmeticError, ValueError) as exc:
            rows.append(BenchRow("size", "scipy solve_bvp", f"tol={tol:g}", case, 0.0, math.nan, None, None,
                                 f"failed: {exc}"))
    return rows
