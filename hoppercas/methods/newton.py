"""Newton's method for the square multiple-shooting systems, by condensing, optionally compiled to C.

The transcribed stages are square: continuity ``F_k(X_k) − X_{k+1} = 0`` on the N
intervals and the boundary conditions ``b(X_0, X_N, v) = 0`` (v: free scalars such as r*),
as many equations as unknowns.  Newton's method on exactly that residual (the one IPOPT and
CasADi's rootfinder solve, :class:`~hoppercas.methods.transcription.Transcription`) needs, per step,
the interval Jacobians ``A_k = ∂F_k/∂X_k`` and the boundary Jacobians, and the linear system
has the multiple-shooting structure, solved by condensing (the linear algebra of the
paper's shooting method)::

    dX_0 = free, dX_{k+1} = A_k dX_k + c_k          ⇒  dX_k = Φ_k dX_0 + e_k,
    (B_a + B_b Φ_N) dX_0 + B_v dv = −b − B_b e_N     (an (n + n_free)-square system).

Two economies over a general sparse Newton solver: the interval Jacobians come from one
SX function per interval (forward AD on the expanded RK4 steps, sparsity-coloured: the
characteristics' columns share one direction), and after the first step the
linearisation is frozen (chord iterations: residual evaluations only) for as long as the
residual falls by at least :data:`CHORD_RATE` per step; otherwise it is rebuilt.  The
result is Newton's on the same equations, so the solution is the same to round-off.

:meth:`CondensedNewton.error_estimate` estimates the global discretisation error of a
solution by defect correction: one such Newton step towards RK4 with twice the substeps.

Everything is a CasADi Function of (x, p) laid out as the transcription's NLP; compiled
to C through :mod:`hoppercas.codegen.cache` (cached on disk) when a compiler is available.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas.model.stages import N_PARAMETERS
from hoppercas.methods.transcription import MultipleShooting, Transcription

__all__ = ["CondensedNewton", "NewtonReport", "doubling_defects_function", "CHORD_RATE", "COMPILE_MODES"]

#: A chord step must reduce the residual's max-norm by at least this factor, else the
#: Jacobian is re-evaluated at the current iterate.
CHORD_RATE = 0.05
COMPILE_MODES = (True, False, "auto")


@dataclass(frozen=True)
class NewtonReport:
    """How one condensed-Newton solve ended.

    Attributes
    ----------
    status : {"converged", "max_iter", "not finite"}
    iterations : int
        Steps taken (Newton and chord).
    jacobians : int
        Linearisations (Jacobian evaluations) among them.
    residual_norm : float
        Max-norm of the residual at the returned iterate.
    """

    status: str
    iterations: int
    jacobians: int
    residual_norm: float
    linearisation: tuple = field(default=(), repr=False, compare=False)  # the last (A, Ba, Bb, Bv) used

    @property
    def success(self) -> bool:
        return self.status == "converged"


class CondensedNewton:
    """Newton's method with condensing for one transcribed stage (RK4 intervals).

    Parameters
    ----------
    method : MultipleShooting
        Must use the ``"rk4"`` integrator (the interval Jacobians are SX).
    stage : Stage
        The stage the transcription poses (its known blocks are parameters).
    abstol : float
        Converged when the residual's max-norm is at most this.
    max_iter : int
        Steps allowed.
    compiled : {True, False, "auto"}
        Compile the functions to C (cached on disk); ``"auto"`` compiles when a C compiler
        is found and otherwise evaluates them in CasADi's virtual machine (correct, slower).

    Attributes
    ----------
    compiled : bool
        Whether the compiled functions are in use.
    build_time_s : float
    dense : casadi.Function
        (x, p) → (states (n, N·M + 1), g, dx/ds (n, N·M + 1), margins (len(stage.margin_states),
        N·M + 1)): the transcription's dense output, its residual, the right-hand side and the
        curves' admissibility margins at the dense points.
    doubling_defects : casadi.Function
        (nodes (n, N + 1), p (5)) → |RK4 with 2M substeps from each node − the next node| /
        max(1, |node|), shape (n, N): the step-doubling estimate of the discretisation error.
    """

    def __init__(self, method: MultipleShooting, stage, *, abstol: float = 1e-12, max_iter: int = 30,
                 compiled="auto"):
        if not isinstance(method, MultipleShooting) or method.integrator != "rk4":
            raise ValueError(f"the condensed Newton solver needs an rk4 MultipleShooting, got {method!r}")
        if compiled not in COMPILE_MODES:
            raise ValueError(f"compiled must be one of {COMPILE_MODES}, got {compiled!r}")
        if not (abstol > 0) or not math.isfinite(abstol):
            raise ValueError(f"abstol must be a finite number > 0, got {abstol!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
        t0 = time.perf_counter()
        self.method, self.stage, self.abstol, self.max_iter = method, stage, float(abstol), max_iter
        self.transcription = method.transcribe(stage, symbolic="MX")
        prefix = f"hoppercas_{stage.name}_N{method.N}M{method.substeps}"
        functions = _build_functions(self.transcription, prefix)
        self.compiled = False
        self.compile_error = None
        self.cached = False
        if compiled:
            from hoppercas.codegen.cache import compile_functions

            try:
                lib = compile_functions(list(functions.values()), prefix)
            except RuntimeError as exc:
                if compiled is True:
                    raise
                self.compile_error = str(exc).splitlines()[0]
            else:
                functions = {role: lib.functions[f.name()] for role, f in functions.items()}
                self.compiled, self.cached = True, lib.cached
        self._linearise = functions["linearise"]
        self._chord = functions["chord"]
        self.dense = functions["dense"]
        self.doubling_defects = functions["doubling_defects"]
        self._error_estimate = functions["error_estimate"]
        self.build_time_s = time.perf_counter() - t0

    def solve(self, x0, p) -> tuple[np.ndarray, NewtonReport]:
        """Solve g(x, p) = 0 from ``x0``; returns (last iterate, report).  Never raises on divergence."""
        # x stays a CasADi DM inside the loop: only the answer is converted to numpy
        x = ca.DM(np.asarray(x0, dtype=float).ravel())
        p = ca.DM(np.asarray(p, dtype=float).ravel())
        out = self._linearise(x, p)
        norm, x_next, lin = _max_norm(out[0], out[1]), out[2], out[3:]
        iterations, jacobians = 0, 1
        while True:
            if not math.isfinite(norm):
                return x.full().ravel(), NewtonReport("not finite", iterations, jacobians, norm, lin)
            if norm <= self.abstol:
                return x.full().ravel(), NewtonReport("converged", iterations, jacobians, norm, lin)
            if iterations >= self.max_iter:
                return x.full().ravel(), NewtonReport("max_iter", iterations, jacobians, norm, lin)
            x = x_next
            iterations += 1
            g_max, g_sum, x_next = self._chord(x, p, *lin)
            new_norm = _max_norm(g_max, g_sum)
            if not new_norm <= CHORD_RATE * norm and new_norm > self.abstol:
                out = self._linearise(x, p)  # the frozen Jacobian is no longer good enough
                new_norm, x_next, lin = _max_norm(out[0], out[1]), out[2], out[3:]
                jacobians += 1
            norm = new_norm

    def error_estimate(self, x, p, report: NewtonReport) -> np.ndarray:
        """Estimated discretisation error of a solution ``x``, shape of ``x`` (states and free scalars).

        Defect correction: the interval defects of ``x`` against RK4 with twice the substeps
        are the residual of the finer discretisation at ``x``; one Newton step of that residual
        (with ``report``'s linearisation) moves ``x`` to the finer solution, so it estimates the
        global error of ``x`` (amplification by the boundary-value problem included), the
        free scalars (r*) too.  Step doubling per interval would only see the local error.
        """
        if not report.linearisation:
            raise ValueError("report carries no linearisation: pass the report of solve(x, p)")
        return self._error_estimate(x, p, *report.linearisation).full().ravel()

    def scaled_error(self, x, p, report: NewtonReport) -> tuple[float, np.ndarray]:
        """(max scaled estimated error, the estimate): what the ``"estimate"`` re-check compares.

        States are scaled by max(1, |x|); free scalars also in the units of the result, through
        ``stage.free_weights`` (r* → W/R).  inf if the estimate is not finite.
        """
        x = np.asarray(x, dtype=float)
        correction = self.error_estimate(x, p, report)
        scaled = np.abs(correction) / np.maximum(1.0, np.abs(x))
        if self.stage.free_weights is not None:
            fi = self.transcription.free_index()
            weights = self.stage.free_weights(np.asarray(p)[:N_PARAMETERS], x[fi]).full().ravel()
            scaled[fi] = np.maximum(scaled[fi], np.abs(correction[fi]) * weights)
        return (float(np.max(scaled)) if np.all(np.isfinite(scaled)) else math.inf), correction


def _max_norm(g_max, g_sum) -> float:
    """max |g|, or NaN when the sum of g is not finite (CasADi's max-norm alone would drop a NaN)."""
    return float(g_max) if math.isfinite(float(g_sum)) else math.nan


def _build_functions(tr: Transcription, prefix: str) -> dict:
    """role → CasADi Function (named ``{prefix}_{role}``), on the transcription's layout of x and p."""
    st, method = tr.stage, tr.method
    n, k, nu, nf, N = st.n_states, st.unknown.start, st.n_unknown, st.n_free, method.N
    interval = method.interval(st)
    xs, s0, ps = ca.SX.sym("x", n), ca.SX.sym("s0"), ca.SX.sym("p", N_PARAMETERS)
    end = interval(xs, s0, ps)[:, -1]
    # only the unknown block moves: A_k = ∂(end of interval k)/∂(unknown states at node k)
    end_jac = ca.Function("end_jac", [xs, s0, ps], [end[k:], ca.jacobian(end[k:], xs[k:])])
    end_only = ca.Function("end_only", [xs, s0, ps], [end[k:]])
    xa, xb, v = ca.SX.sym("xa", n), ca.SX.sym("xb", n), ca.SX.sym("v", nf)
    b = st.bc(xa, xb, ps, v)
    bc_jac = ca.Function("bc_jac", [xa, xb, ps, v], [b, ca.jacobian(b, xa[k:]), ca.jacobian(b, xb[k:]),
                                                      ca.jacobian(b, v)])

    x, p = tr.nlp["x"], tr.nlp["p"]
    model = p[:N_PARAMETERS]
    U = ca.reshape(x[:nu * (N + 1)], nu, N + 1)
    free = x[nu * (N + 1):]
    K = ca.reshape(p[N_PARAMETERS:], k, N + 1) if k else ca.MX(0, N + 1)
    X = ca.vertcat(K, U)
    s_nodes = ca.DM(np.linspace(0.0, 1.0, N + 1)[:N]).T
    P = ca.repmat(model, 1, N)

    def step(C, b_val, A, Ba, Bb, Bv):
        """Newton step of the linearisation (A, Ba, Bb, Bv) for residuals C (nu, N), b."""
        Phi, e = ca.MX.eye(nu), ca.MX.zeros(nu, 1)
        phis, es = [Phi], [e]
        for j in range(N):
            Aj = A[:, j * nu:(j + 1) * nu]
            Phi, e = ca.mtimes(Aj, Phi), ca.mtimes(Aj, e) + C[:, j]
            phis.append(Phi)
            es.append(e)
        system = ca.horzcat(Ba + ca.mtimes(Bb, Phi), Bv)
        d = ca.solve(system, -b_val - ca.mtimes(Bb, e))
        dU = ca.horzcat(*[ca.mtimes(ph, d[:nu]) + ej for ph, ej in zip(phis, es)])
        return ca.vertcat(ca.vec(dU), d[nu:])

    def norms(C, b_val):
        # max |g| drops NaN (fmax), so the sum goes along: it is NaN or inf if any entry is
        g = ca.vertcat(ca.vec(C), b_val)
        return [ca.mmax(ca.fabs(g)), ca.sum1(g)]

    E, A = end_jac.map(N)(X[:, :N], s_nodes, P)
    C = E - U[:, 1:]
    b_val, Ba, Bb, Bv = bc_jac(X[:, 0], X[:, N], model, free)
    lin_names = ["A", "Ba", "Bb", "Bv"]
    linearise = ca.Function(f"{prefix}_linearise", [x, p],
                            norms(C, b_val) + [x + step(C, b_val, A, Ba, Bb, Bv), A, Ba, Bb, Bv],
                            ["x", "p"], ["g_max", "g_sum", "x_next"] + lin_names)
    A_in, Ba_in, Bb_in, Bv_in = (ca.MX.sym(name, out.sparsity()) for name, out in zip(lin_names, (A, Ba, Bb, Bv)))
    C2 = end_only.map(N)(X[:, :N], s_nodes, P) - U[:, 1:]
    b2 = st.bc(X[:, 0], X[:, N], model, free)
    chord = ca.Function(f"{prefix}_chord", [x, p, A_in, Ba_in, Bb_in, Bv_in],
                        norms(C2, b2) + [x + step(C2, b2, A_in, Ba_in, Bb_in, Bv_in)], ["x", "p"] + lin_names,
                        ["g_max", "g_sum", "x_next"])

    doubling = doubling_defects_function(method, st, f"{prefix}_doubling_defects")
    defects = _doubled_ends(method, st, X, model)[k:, :] - end_only.map(N)(X[:, :N], s_nodes, P)
    estimate = ca.Function(f"{prefix}_error_estimate", [x, p, A_in, Ba_in, Bb_in, Bv_in],
                           [step(defects, ca.MX.zeros(nu + nf), A_in, Ba_in, Bb_in, Bv_in)],
                           ["x", "p"] + lin_names, ["correction"])
    states, g = tr.dense(x, p)
    s_dense = ca.DM(tr.s_dense).T
    m = s_dense.numel()
    ds = st.rhs.map(m)(s_dense, states, ca.repmat(model, 1, m))
    margins = st.margins.map(m)(s_dense, states, ca.repmat(model, 1, m)) if st.margins is not None else ca.MX(0, m)
    dense = ca.Function(f"{prefix}_dense", [x, p], [states, g, ds, margins], ["x", "p"],
                        ["states", "g", "dx_ds", "margins"])
    return {"linearise": linearise, "chord": chord, "dense": dense, "doubling_defects": doubling,
            "error_estimate": estimate}


def doubling_defects_function(method: MultipleShooting, st, name: str = "doubling_defects") -> ca.Function:
    """(nodes (n, N + 1), p (5)) → scaled defects (n, N) of RK4 with twice ``method``'s substeps.

    From each node, the interval is integrated again with 2M RK4 steps; the miss of the next
    node, divided by max(1, |node|), estimates RK4's own error on the interval (step doubling).
    """
    nodes, p = ca.MX.sym("nodes", st.n_states, method.N + 1), ca.MX.sym("p", N_PARAMETERS)
    ends = _doubled_ends(method, st, nodes, p)
    defects = ca.fabs(ends - nodes[:, 1:]) / ca.fmax(1.0, ca.fabs(nodes[:, 1:]))
    return ca.Function(name, [nodes, p], [defects], ["nodes", "p"], ["defects"])


def _doubled_ends(method: MultipleShooting, st, nodes, p):
    """Ends (n, N) of every interval integrated from ``nodes`` (n, N + 1) by RK4 with 2M substeps."""
    N, M = method.N, method.substeps
    fine = MultipleShooting(N=N, integrator="rk4", substeps=2 * M).interval(st)
    s_nodes = ca.DM(np.linspace(0.0, 1.0, N + 1)[:N]).T
    return fine.map(N)(nodes[:, :N], s_nodes, ca.repmat(p, 1, N))[:, [2 * M * (j + 1) - 1 for j in range(N)]]
