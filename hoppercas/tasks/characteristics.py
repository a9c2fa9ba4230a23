"""Stress and velocity characteristics traced from the insert wall to the hopper wall.

The slopes d ln r/dθ are those of :func:`hoppercas.model.named.characteristic_slopes`
(docs/notation.md, Johanson's criterion): at order 0 they depend on θ through ψ⁰ only; with
the first-order correction, ψ (or T_rθ/(T_θθ − p)) is that of the truncated stress
``r T⁰ + r² T¹`` at the point (r, θ) of the curve, so the curve depends on r/a.

A curve is admissible while its margin (cos(ε ± ψ) for stress characteristics,
(T_θθ − p)/|T| for velocity characteristics) stays positive.  Where it does not,
the slope has passed through infinity (the curve turned radial) and the answer is
an explicit failure, never a number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hoppercas.model import equations, named
from hoppercas.model.stages import trace_stage_name
from hoppercas.model.parameters import parameter_vector
from hoppercas.results import FieldSolution, velocity_singularity
from hoppercas.status import Status, StatusResult
from hoppercas.tolerances import TOLERANCES

__all__ = ["Characteristic", "trace_characteristic", "curve_margin", "ADMISSIBLE_MARGIN",
           "velocity_characteristics_undefined"]

#: A curve whose margin falls to this is treated as having left its admissible range.
ADMISSIBLE_MARGIN = TOLERANCES["margin"]


@dataclass(frozen=True)
class Characteristic(StatusResult):
    """One characteristic curve (θ, r) from the insert wall θ1 to the hopper wall θ2.

    Attributes
    ----------
    kind : {"stress", "velocity"}
    family : {"downstream", "upstream"}
    order : {0, 1}
    status : Status
        OK, or BREAKDOWN: the curve left its admissible range or could not be integrated.
    message : str
    theta_deg, r : (m,) ndarray
        The curve (empty when the integration failed before θ2 … up to the failure).
    min_margin : float
        Smallest admissibility margin met along the curve.
    """

    kind: str
    family: str
    order: int
    status: Status
    message: str
    theta_deg: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    min_margin: float = math.nan

    @property
    def r_wall(self) -> float:
        """r where the curve meets the hopper wall θ2."""
        if not self.success:
            raise ValueError(f"the curve did not reach the hopper wall: {self.message}")
        return float(self.r[-1])


def _validate(kind, family, order):
    if kind not in equations.CHARACTERISTIC_KINDS:
        raise ValueError(f"kind must be one of {equations.CHARACTERISTIC_KINDS}, got {kind!r}")
    if family not in equations.FAMILIES:
        raise ValueError(f"family must be one of {equations.FAMILIES}, got {family!r}")
    if order not in (0, 1):
        raise ValueError(f"order must be 0 or 1, got {order!r}")


def curve_margin(kind, family, order, theta, ln_r, x0, x1, p) -> np.ndarray:
    """Admissibility margin along a curve; arrays of shape (m,), x0 (2, m), x1 (2, m)."""
    _validate(kind, family, order)
    fn = equations.mapped(named.functions()[f"characteristic_{kind}_order{order}"], len(theta))
    out = fn(np.asarray(ln_r)[None, :], np.asarray(theta)[None, :], x0, x1, p)
    return out[2 if family == "downstream" else 3].full().ravel()


def describe_breakdown(kind, family, order, theta_deg, r) -> str:
    what = "cos(eps -+ psi) -> 0: the curve turns radial" if kind == "stress" else \
        "T_thth - p -> 0 (psi -> 45 deg): the slope is unbounded"
    return (f"the order-{order} {family} {kind} characteristic leaves its admissible range near "
            f"theta = {theta_deg:.4g} deg, r = {r:.4g} ({what}); the criterion is undefined there")


def trace_characteristic(solution: FieldSolution, r_start: float, family: str = "downstream", order: int = 1,
                         kind: str = "stress", nodes: int = 321) -> Characteristic:
    """Trace a characteristic from (r_start, θ1) on the insert wall to the hopper wall.

    Parameters
    ----------
    solution : FieldSolution
        Stress fields (order 0, and order 1 when ``order == 1``), from any solver.
    r_start : float
        Distance from O on the insert wall, same unit as ``a`` (> 0).
    family, order, kind : see :class:`Characteristic`.
    nodes : int
        Points on the returned curve.
    """
    from hoppercas.methods.integrate import IntegrationFailure, integrate, last_reached

    _validate(kind, family, order)
    if isinstance(r_start, bool) or not isinstance(r_start, (int, float)) or not (r_start > 0) \
            or not math.isfinite(r_start):
        raise ValueError(f"r_start must be a finite number > 0, got {r_start!r}")
    if not solution.has("psi0") or (order == 1 and not solution.has("w")):
        raise ValueError(f"an order-{order} characteristic needs the order-{order} stress fields; "
                         f"this solution has stages {solution.stages}")
    stage_name = trace_stage_name(kind, order, "down" if family == "downstream" else "up")
    n_stress = 4 if order == 1 else 2
    x_stress = solution.state([-solution.hopper.half_angle], solution.state_names[:n_stress])[:, 0]
    xa = np.concatenate([x_stress, [math.log(r_start)]])
    row = n_stress
    p = parameter_vector(solution.material, solution.hopper)
    theta = np.linspace(-solution.hopper.theta_w_rad, solution.hopper.theta_w_rad, nodes)
    common = dict(kind=kind, family=family, order=order)
    try:
        states = integrate(stage_name, xa, p, nodes=nodes)
    except IntegrationFailure:
        stop = last_reached(stage_name, xa, p)
        th, x = stop if stop is not None else (math.degrees(theta[-1]), xa)
        return Characteristic(status=Status.BREAKDOWN, message=describe_breakdown(kind, family, order, th, math.exp(x[row])),
                              theta_deg=np.zeros(0), r=np.zeros(0), **common)
    x1 = states[2:4] if order == 1 else np.zeros((2, nodes))
    margin = curve_margin(kind, family, order, theta, states[row], states[0:2], x1, p)
    r = np.exp(states[row])
    if np.min(margin) <= ADMISSIBLE_MARGIN:
        k = int(np.argmax(margin <= ADMISSIBLE_MARGIN))
        return Characteristic(status=Status.BREAKDOWN, message=describe_breakdown(kind, family, order, math.degrees(theta[k]), r[k]),
                              theta_deg=np.degrees(theta[:k]), r=r[:k], min_margin=float(np.min(margin)), **common)
    return Characteristic(status=Status.OK, message="reached the hopper wall", theta_deg=np.degrees(theta), r=r,
                          min_margin=float(np.min(margin)), **common)


def velocity_characteristics_undefined(fields: FieldSolution) -> str:
    """Why velocity characteristics cannot exist for these order-0 fields (|ψ⁰| reaches 45°: (4.4) is
    singular there, a stagnant zone), or '' if they can."""
    psi = fields.states[fields.state_names.index("psi0")]
    singular = velocity_singularity(psi, np.degrees(fields.theta))
    return "" if singular is None else f"velocity characteristics are undefined: {singular[1]}; use stress characteristics"
