"""CVODES integration of a stage's initial-value problem: the tool under the shooting reference and
under every independent re-check (integrating from each node of a solution to the next).

Not a method: nothing here solves a boundary-value problem.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from hoppercas._quiet import quiet_stderr
from hoppercas.errors import HoppercasError
from hoppercas.methods import deadline
from hoppercas.methods.deadline import OutOfTime
from hoppercas.model import equations, geometry
from hoppercas.model.stages import stage
from hoppercas.model.equations import DELTA, THETA_W
from hoppercas.tolerances import TOLERANCES

__all__ = ["IntegrationFailure", "OutOfTime", "integrate", "last_reached", "interval_defects", "locate_failure",
           "chunk_integrator", "call_integrator", "stage_dae", "cvodes_options", "validate_tolerance", "DEFAULT_RTOL"]

#: CVODES relative tolerance of the reference (absolute: a tenth of it): ``TOLERANCES["cvodes_rtol"]``.
DEFAULT_RTOL = TOLERANCES["cvodes_rtol"]
DEFAULT_NODES = 321


class IntegrationFailure(HoppercasError):
    """The initial-value problem could not be integrated across (θ1, θ2)."""



def validate_tolerance(rtol):
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not (0 < rtol <= 1e-3):
        raise ValueError(f"rtol must be a number in (0, 1e-3], got {rtol!r}")
    return float(rtol)


def cvodes_options(rtol):
    return {"abstol": rtol * 1e-1, "reltol": rtol, "max_num_steps": 2000, "linear_multistep_method": "adams",
            "disable_internal_warnings": True, "show_eval_warnings": False}


def stage_dae(st):
    s = ca.SX.sym("s")
    x = ca.SX.sym("x", st.n_states)
    p = ca.SX.sym("p", len(equations.PARAMETER_NAMES))
    return {"t": s, "x": x, "p": p, "ode": st.rhs(s, x, p)}


@functools.lru_cache(maxsize=None)
@deadline.builder
def chunk_integrator(stage_name: str, rtol: float) -> ca.Function:
    """Integrates s0 → s0 + ds (parameters p, s0, ds): used only to locate an IVP failure."""
    st = stage(stage_name)
    tau = ca.SX.sym("tau")
    x = ca.SX.sym("x", st.n_states)
    p = ca.SX.sym("p", len(equations.PARAMETER_NAMES))
    s0, ds = ca.SX.sym("s0"), ca.SX.sym("ds")
    dae = {"t": tau, "x": x, "p": ca.vertcat(p, s0, ds), "ode": ds * st.rhs(s0 + tau * ds, x, p)}
    return ca.integrator(f"{stage_name}_chunk", "cvodes", dae, 0.0, 1.0, cvodes_options(rtol))


def call_integrator(evaluate, timed: bool = True):
    """Run ``evaluate()`` (CasADi calls), turning integration failures and non-finite output into IntegrationFailure.

    ``timed``: raise :class:`OutOfTime` instead of starting past the running deadline
    (:mod:`hoppercas.methods.deadline`); False for a final re-check, which may end past it.
    """
    if timed and deadline.expired():
        raise OutOfTime("the time budget ran out before this integration")
    try:
        with quiet_stderr():
            out = evaluate()
    except RuntimeError as exc:  # CVODES raises through CasADi as RuntimeError
        raise IntegrationFailure(str(exc).splitlines()[-1] if str(exc) else "integration failed") from None
    out = [np.asarray(o.full() if hasattr(o, "full") else o, dtype=float) for o in
           (out if isinstance(out, (list, tuple)) else [out])]
    if not all(np.all(np.isfinite(o)) for o in out):
        raise IntegrationFailure("non-finite values in the integration")
    return out


def last_reached(stage_name: str, xa, p, rtol: float = DEFAULT_RTOL, pieces: int = 128):
    """Integrate in ``pieces`` chunks; return (θ in degrees, state) where the IVP from ``xa`` stops, or None."""
    F = chunk_integrator(stage_name, rtol)
    theta_w = float(p[THETA_W])
    x = np.asarray(xa, dtype=float)
    ds = 1.0 / pieces
    for k in range(pieces):
        try:
            x = call_integrator(lambda: F(x0=x, p=np.concatenate([p, [k * ds, ds]]))["xf"])[0].ravel()
        except IntegrationFailure:
            return math.degrees(geometry.theta_of_s(k * ds, theta_w)), x
    return None


def interval_defects(stage_name: str, node_states, p, rtol: float = DEFAULT_RTOL, s_nodes=None) -> np.ndarray:
    """Independent check of a multiple-shooting solution: CVODES from each node to the next.

    Parameters
    ----------
    node_states : (n, N + 1) array
        All states of the stage at the nodes (θ1 … θ2).
    s_nodes : (N + 1,) array, optional
        The nodes in s, increasing from 0 to 1; equally spaced if omitted.

    Returns
    -------
    (n, N) array of |x_CVODES(s_{j+1}; from x_j) − x_{j+1}| / max(1, |x_{j+1}|): absolute for
    fields of order one, relative for large ones (near the stress singularity w, z grow large).
    """
    node_states = np.asarray(node_states, dtype=float)
    N = node_states.shape[1] - 1
    F = chunk_integrator(stage_name, rtol).map(N)
    s_nodes = np.linspace(0.0, 1.0, N + 1) if s_nodes is None else np.asarray(s_nodes, dtype=float)
    if s_nodes.shape != (N + 1,):
        raise ValueError(f"s_nodes must have {N + 1} entries (one per node), got shape {s_nodes.shape}")
    ps = np.vstack([np.repeat(np.asarray(p, dtype=float)[:, None], N, axis=1),
                    s_nodes[None, :N], np.diff(s_nodes)[None, :]])
    ends = call_integrator(lambda: F(x0=node_states[:, :N], p=ps)["xf"], timed=False)[0]
    return np.abs(ends - node_states[:, 1:]) / np.maximum(1.0, np.abs(node_states[:, 1:]))


def locate_failure(stage_name: str, xa, p, rtol: float = DEFAULT_RTOL) -> str:
    """Describe where the order-0 IVP from ``xa`` fails: the last angle reached and the state there."""
    stop = last_reached(stage_name, xa, p, rtol)
    if stop is None:
        return "the integration reaches theta2 in pieces (the failure is a tolerance or step-count limit)"
    theta, x = stop
    psi_sing = 0.5 * math.degrees(math.acos(-math.sin(float(p[DELTA]))))
    return (f"the integration stops near theta = {theta:.4g} deg with sigma0 = {x[0]:.4g}, "
            f"psi0 = {math.degrees(x[1]):.4g} deg (stress singularity (3.20) at psi0 = {psi_sing:.4g} deg)")


@functools.lru_cache(maxsize=None)
@deadline.builder
def _grid_integrator(stage_name: str, rtol: float, nodes: int) -> ca.Function:
    st = stage(stage_name)
    grid = np.linspace(0.0, 1.0, nodes)
    return ca.integrator(f"{stage_name}_ivp", "cvodes", stage_dae(st), 0.0, grid[1:], cvodes_options(rtol))


def integrate(stage_name: str, xa, p, rtol: float = DEFAULT_RTOL, nodes: int = DEFAULT_NODES) -> np.ndarray:
    """The IVP of a stage from θ1: states on ``nodes`` equally spaced angles, (n, nodes).

    Raises
    ------
    IntegrationFailure
        If CVODES cannot cross (θ1, θ2) or the values stop being finite.
    """
    F = _grid_integrator(stage_name, rtol, nodes)
    xa = np.asarray(xa, dtype=float)
    return np.column_stack([xa, call_integrator(lambda: F(x0=xa, p=p)["xf"])[0]])
