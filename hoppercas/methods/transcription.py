"""Multiple-shooting transcription: a stage → an NLP, kept apart from the problem.

As rockit separates ``ocp`` from ``MultipleShooting(N=…)``, a
:class:`MultipleShooting` object knows nothing of hoppers: given a
:class:`~hoppercas.model.stages.Stage` it lays N shooting intervals on s ∈ [0, 1]
(θ1 … θ2), makes the stage's unknown states at the N + 1 nodes the decision
variables, and returns the continuity constraints and the boundary
conditions as equality constraints.  States of the blocks the stage depends
on are NLP *parameters* (fixed from the previous stage's solution), as are
the material and geometry, so one built NLP serves a whole sweep.

Interval integrators: ``"rk4"`` (fixed-step RK4 with ``substeps`` steps per
interval; pure SX, code-generable), ``"collocation"`` (CasADi's collocation
integrator, ``substeps`` finite elements of degree ``degree``), ``"cvodes"``
(adaptive, ``rtol``).

``grading=True`` lays the nodes out in a stretched variable x ∈ [0, 1] with s = S(x; p)
(:func:`graded_s`): uniform where the walls are regular, clustered at the walls where the order-0
equations approach their singularity (3.20) there (Φ → δ), so that fixed RK4 steps resolve the
wall layers; docs/nlp.md derives the map.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.stages import Stage
from hoppercas.tolerances import TOLERANCES

__all__ = ["MultipleShooting", "Transcription", "INTEGRATORS", "graded_s", "grading_strength"]

INTEGRATORS = ("rk4", "collocation", "cvodes")
N_PARAMETERS = len(equations.PARAMETER_NAMES)
#: Wall determinant below which the nodes are graded (:func:`grading_strength`); most designs have
#: D_w ≥ 1 (ψ_w ≤ 45° gives D_w ≥ sin δ), the Φ → δ ends 0.01–0.05.
GRADING_D_REF = 1.0
#: The smallest D_w the grading follows: at Φ = δ itself D_w = 0 (no solution, (3.20)) and the map
#: would put every node on the walls; the Φ → δ ends that have solutions have D_w ≥ 0.01.
GRADING_D_MIN = 1e-3


#: acosh's argument is floored just above 1, where its derivative is infinite (a guard, not a tolerance).
_ACOSH_FLOOR = 1 + 1e-9


def grading_strength(p):
    """λ of the graded map: acosh(max(1, D_ref / max(D_w, D_min))); 0 (uniform nodes) where D_w ≥ D_ref.

    Near a wall where D_w is small the order-0 fields obey D dD/dθ ≈ const, so a map with
    dθ/dx ∝ D² makes D, ψ⁰, σ⁰ and w ∝ 1/D smooth (exponential) in x.  The tanh map has
    dθ/dx ∝ sech²: its end-to-centre ratio 1/cosh²λ = (D_w/D_ref)² gives that at the walls.
    """
    ratio = GRADING_D_REF / ca.fmax(equations.wall_determinant(p[equations.DELTA], p[equations.MU_INSERT],
                                                               p[equations.MU_HOPPER]), GRADING_D_MIN)
    # acosh' is infinite at 1: the floor keeps derivatives with respect to p finite (zero) where λ = 0.
    return ca.if_else(ratio > 1, ca.acosh(ca.fmax(ratio, _ACOSH_FLOOR)), 0.0)


@functools.lru_cache(maxsize=1)
def _graded_s_function() -> ca.Function:
    """Numeric s(x; p) (x a row, broadcast over p), built once."""
    xs, ps = ca.SX.sym("x"), ca.SX.sym("p", N_PARAMETERS)
    return ca.Function("graded_s", [xs, ps], [graded_s(xs, ps)[0]])


def graded_s(x, p):
    """(s, ds/dx) of the graded map s = ½(1 + tanh(λ(2x − 1)) / tanh λ), uniform (s = x) for λ = 0."""
    lam = grading_strength(p)
    lam_safe = ca.fmax(lam, 1e-3)  # the graded branch is discarded at λ = 0; keep it finite there
    u = 2 * x - 1
    s_graded = 0.5 * (1 + ca.tanh(lam_safe * u) / ca.tanh(lam_safe))
    ds_graded = lam_safe * (1 - ca.tanh(lam_safe * u) ** 2) / ca.tanh(lam_safe)
    graded = lam > 0
    return ca.if_else(graded, s_graded, x), ca.if_else(graded, ds_graded, 1.0)


def _positive_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


#: The collocation rootfinder's absolute tolerance: a collocation interval's equations are solved to
#: rounding level (the discretisation's error, far larger, is what the re-check measures).
_COLLOCATION_ABSTOL = 1e-14


@dataclass(frozen=True)
class MultipleShooting:
    """Multiple shooting with N intervals on (θ1, θ2).

    Parameters
    ----------
    N : int
        Shooting intervals (≥ 1).
    integrator : {"rk4", "collocation", "cvodes"}
    substeps : int
        RK4 steps, or collocation finite elements, per interval (≥ 1).  Also the
        number of dense-output points per interval.
    degree : int
        Collocation polynomial degree (Legendre points), 1…9.
    rtol : float
        CVODES relative tolerance (absolute: rtol/10); default ``TOLERANCES["cvodes_rtol"]``.
    grading : bool
        Nodes graded towards singular walls (:func:`graded_s`); False: equally spaced in s.
    """

    N: int = 20
    integrator: str = "rk4"
    substeps: int = 4
    degree: int = 4
    rtol: float = TOLERANCES["cvodes_rtol"]
    grading: bool = False

    def __post_init__(self):
        object.__setattr__(self, "N", _positive_int("N", self.N, 1))
        object.__setattr__(self, "substeps", _positive_int("substeps", self.substeps, 1))
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        object.__setattr__(self, "degree", _positive_int("degree", self.degree, 1))
        if self.degree > 9:
            raise ValueError(f"degree must be <= 9, got {self.degree}")
        if isinstance(self.rtol, bool) or not isinstance(self.rtol, (int, float)) or not 0 < self.rtol <= 1e-3:
            raise ValueError(f"rtol must be a number in (0, 1e-3], got {self.rtol!r}")
        if not isinstance(self.grading, bool):
            raise ValueError(f"grading must be True or False, got {self.grading!r}")

    @property
    def expandable(self) -> bool:
        """True when the whole NLP is plain SX (RK4), so IPOPT may use ``expand``."""
        return self.integrator == "rk4"

    def interval(self, st: Stage) -> ca.Function:
        """(x[n], s0, p[5]) → states at the ``substeps`` dense points of one interval, (n, substeps).

        ``s0`` is the interval's start in the node variable (s itself unless ``grading``).  The last
        column is the interval's end state.
        """
        n, M = st.n_states, self.substeps
        H = 1.0 / self.N
        x = ca.SX.sym("x", n)
        s0 = ca.SX.sym("s0")
        p = ca.SX.sym("p", N_PARAMETERS)
        rhs = self._rhs_in_node_variable(st)
        if self.integrator == "rk4":
            h = H / M
            cols, xk = [], x
            for j in range(M):
                s = s0 + j * h
                k1 = rhs(s, xk, p)
                k2 = rhs(s + h / 2, xk + h / 2 * k1, p)
                k3 = rhs(s + h / 2, xk + h / 2 * k2, p)
                k4 = rhs(s + h, xk + h * k3, p)
                xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                cols.append(xk)
            return ca.Function(f"{st.name}_rk4", [x, s0, p], [ca.horzcat(*cols)], ["x", "s0", "p"], ["xs"])
        # Adaptive or collocation: CasADi integrator on a local time τ ∈ [0, H] with s = s0 + τ.
        tau = ca.SX.sym("tau")
        dae = {"t": tau, "x": x, "p": ca.vertcat(p, s0), "ode": rhs(s0 + tau, x, p)}
        grid = [H * (j + 1) / M for j in range(M)]
        if self.integrator == "cvodes":
            opts = {"abstol": self.rtol * 0.1, "reltol": self.rtol, "max_num_steps": 20000,
                    "linear_multistep_method": "adams", "disable_internal_warnings": True}
        else:
            opts = {"number_of_finite_elements": 1, "interpolation_order": self.degree,
                    "collocation_scheme": "legendre", "rootfinder": "fast_newton",
                    "rootfinder_options": {"abstol": _COLLOCATION_ABSTOL, "max_iter": 50}}
        F = ca.integrator(f"{st.name}_{self.integrator}", self.integrator, dae, 0.0, grid, opts)
        xm, s0m, pm = ca.MX.sym("x", n), ca.MX.sym("s0"), ca.MX.sym("p", N_PARAMETERS)
        xs = F(x0=xm, p=ca.vertcat(pm, s0m))["xf"]
        return ca.Function(f"{st.name}_{self.integrator}_interval", [xm, s0m, pm], [xs], ["x", "s0", "p"], ["xs"])

    def _rhs_in_node_variable(self, st: Stage):
        """dx/d(node variable): the stage's dx/ds, times ds/dx where the nodes are graded."""
        if not self.grading:
            return st.rhs
        xv, X, p = ca.SX.sym("xv"), ca.SX.sym("X", st.n_states), ca.SX.sym("p", N_PARAMETERS)
        s, ds = graded_s(xv, p)
        return ca.Function(f"{st.name}_graded_rhs", [xv, X, p], [st.rhs(s, X, p) * ds])

    def s_of_nodes(self, x, p) -> np.ndarray:
        """s at node-variable values ``x`` for parameters ``p`` (x itself unless ``grading``)."""
        x = np.asarray(x, dtype=float)
        if not self.grading:
            return x
        p_model = np.asarray(p, dtype=float)[:N_PARAMETERS]
        return np.asarray(_graded_s_function()(x[None, :], p_model[:, None]).full()).ravel()

    def transcribe(self, st: Stage, symbolic: str | None = None) -> "Transcription":
        """Build the NLP of stage ``st`` (see :class:`Transcription`).

        ``symbolic="MX"`` keeps the interval integrator as one mapped function (compact
        generated C); the default is SX for RK4 (fastest to evaluate) and MX otherwise.
        """
        return Transcription(st, self, symbolic)


class Transcription:
    """The multiple-shooting NLP of one stage, with a named index map.

    Decision variables ``x``: the unknown states at the nodes, laid out by
    :meth:`unknown_index` (shape (n_unknown, N + 1)), then the stage's free
    scalars (:meth:`free_index`, e.g. r*).  NLP parameters ``p``:
    the 5 model parameters, then the known states at the nodes
    (:meth:`known_index`).  Constraints ``g``: continuity of the unknown block
    on every interval (``continuity`` slice), then the stage's boundary
    conditions (``bc`` slice).  Objective 0: the system is square.
    """

    def __init__(self, st: Stage, method: MultipleShooting, symbolic: str | None = None):
        self.stage = st
        self.method = method
        N, k = method.N, st.unknown.start
        nu, nf = st.n_unknown, st.n_free
        self.n_nodes = N + 1
        self._unknown_index = np.arange(nu * (N + 1)).reshape(N + 1, nu).T
        self._free_index = nu * (N + 1) + np.arange(nf)
        self._known_index = N_PARAMETERS + np.arange(k * (N + 1)).reshape(N + 1, k).T
        if symbolic not in (None, "SX", "MX"):
            raise ValueError(f"symbolic must be None, 'SX' or 'MX', got {symbolic!r}")
        if symbolic == "SX" and not method.expandable:
            raise ValueError(f"the {method.integrator} integrator cannot be expressed in SX; use symbolic='MX'")
        Sym = ca.MX if symbolic == "MX" or not method.expandable else ca.SX
        x = Sym.sym("w", nu * (N + 1) + nf)
        p = Sym.sym("p", N_PARAMETERS + k * (N + 1))
        model = p[:N_PARAMETERS]
        U = ca.reshape(x[:nu * (N + 1)], nu, N + 1)
        free = x[nu * (N + 1):]
        K = ca.reshape(p[N_PARAMETERS:], k, N + 1) if k else Sym(0, N + 1)
        X = ca.vertcat(K, U)  # full states at the nodes, (n, N + 1)
        interval = method.interval(st)
        s_nodes = np.linspace(0.0, 1.0, N + 1)
        dense = interval.map(N)(X[:, :N], ca.DM(s_nodes[:N]).T, ca.repmat(model, 1, N))
        M = method.substeps
        ends = dense[:, [M * (j + 1) - 1 for j in range(N)]]
        continuity = ends[k:, :] - U[:, 1:]
        bc = st.bc(X[:, 0], X[:, N], model, free)
        g = ca.vertcat(ca.vec(continuity), bc)
        self.continuity = slice(0, nu * N)
        self.bc = slice(nu * N, nu * N + nu + nf)
        self.nlp = {"x": x, "p": p, "g": g, "f": 0}
        # Dense output: node 0, then the substep states of every interval, shape (n, N·M + 1).
        states = ca.horzcat(X[:, 0], dense)
        self.dense = ca.Function(f"{st.name}_dense", [x, p], [states, g], ["x", "p"], ["states", "g"])
        #: the dense points in the node variable (in s itself unless ``method.grading``: :meth:`s_at`)
        self.s_dense = np.linspace(0.0, 1.0, N * M + 1)

    def s_at(self, p) -> np.ndarray:
        """s of the dense points (N·M + 1,) for the model parameters ``p``."""
        return self.method.s_of_nodes(self.s_dense, p)

    @property
    def n_x(self) -> int:
        return int(self.nlp["x"].numel())

    @property
    def n_p(self) -> int:
        return int(self.nlp["p"].numel())

    def unknown_index(self) -> np.ndarray:
        """Indices into ``x`` of the unknown states, shape (n_unknown, N + 1)."""
        return self._unknown_index

    def free_index(self) -> np.ndarray:
        """Indices into ``x`` of the free scalars, shape (n_free,)."""
        return self._free_index

    def known_index(self) -> np.ndarray:
        """Indices into ``p`` of the known states, shape (n_known, N + 1)."""
        return self._known_index

    def pack_parameters(self, model_p, known_nodes) -> np.ndarray:
        """NLP parameter vector from the model parameters (5,) and the known states (n_known, N + 1)."""
        out = np.zeros(self.n_p)
        out[:N_PARAMETERS] = model_p
        if self._known_index.size:
            out[self._known_index] = known_nodes
        return out

    def pack_unknowns(self, unknown_nodes, free=()) -> np.ndarray:
        """Decision vector from the unknown states at the nodes, (n_unknown, N + 1), and the free scalars."""
        out = np.zeros(self.n_x)
        out[self._unknown_index] = unknown_nodes
        out[self._free_index] = free
        return out
