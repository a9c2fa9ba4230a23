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
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas.model.stages import Stage

__all__ = ["MultipleShooting", "Transcription", "INTEGRATORS"]

INTEGRATORS = ("rk4", "collocation", "cvodes")
N_PARAMETERS = len(equations.PARAMETER_NAMES)


def _positive_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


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
        CVODES relative tolerance (absolute: rtol/10).
    """

    N: int = 20
    integrator: str = "rk4"
    substeps: int = 4
    degree: int = 4
    rtol: float = 1e-12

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

    @property
    def expandable(self) -> bool:
        """True when the whole NLP is plain SX (RK4), so IPOPT may use ``expand``."""
        return self.integrator == "rk4"

    def interval(self, st: Stage) -> ca.Function:
        """(x[n], s0, p[5]) → states at the ``substeps`` dense points of one interval, (n, substeps).

        The last column is the interval's end state.
        """
        n, M = st.n_states, self.substeps
        H = 1.0 / self.N
        x = ca.SX.sym("x", n)
        s0 = ca.SX.sym("s0")
        p = ca.SX.sym("p", N_PARAMETERS)
        if self.integrator == "rk4":
            h = H / M
            cols, xk = [], x
            for j in range(M):
                s = s0 + j * h
                k1 = st.rhs(s, xk, p)
                k2 = st.rhs(s + h / 2, xk + h / 2 * k1, p)
                k3 = st.rhs(s + h / 2, xk + h / 2 * k2, p)
                k4 = st.rhs(s + h, xk + h * k3, p)
                xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                cols.append(xk)
            return ca.Function(f"{st.name}_rk4", [x, s0, p], [ca.horzcat(*cols)], ["x", "s0", "p"], ["xs"])
        # Adaptive or collocation: CasADi integrator on a local time τ ∈ [0, H] with s = s0 + τ.
        tau = ca.SX.sym("tau")
        dae = {"t": tau, "x": x, "p": ca.vertcat(p, s0), "ode": st.rhs(s0 + tau, x, p)}
        grid = [H * (j + 1) / M for j in range(M)]
        if self.integrator == "cvodes":
            opts = {"abstol": self.rtol * 0.1, "reltol": self.rtol, "max_num_steps": 20000,
                    "linear_multistep_method": "adams", "disable_internal_warnings": True}
        else:
            opts = {"number_of_finite_elements": 1, "interpolation_order": self.degree,
                    "collocation_scheme": "legendre", "rootfinder": "fast_newton",
                    "rootfinder_options": {"abstol": 1e-14, "max_iter": 50}}
        F = ca.integrator(f"{st.name}_{self.integrator}", self.integrator, dae, 0.0, grid, opts)
        xm, s0m, pm = ca.MX.sym("x", n), ca.MX.sym("s0"), ca.MX.sym("p", N_PARAMETERS)
        xs = F(x0=xm, p=ca.vertcat(pm, s0m))["xf"]
        return ca.Function(f"{st.name}_{self.integrator}_interval", [xm, s0m, pm], [xs], ["x", "s0", "p"], ["xs"])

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
        self.s_dense = np.linspace(0.0, 1.0, N * M + 1)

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
