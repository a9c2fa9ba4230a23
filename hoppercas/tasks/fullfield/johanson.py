"""Johanson's criterion on a field: the downstream and upstream curves traced through it.

The downstream curve from the insert's top (r_top, θ1) to the hopper wall (r_wall), the upstream curve
back from (r_wall, θ2) to the insert wall (r*), through a :class:`~hoppercas.tasks.fullfield.field.FullField`
(the datum above the top curve, the net below) or through a datum alone.  Two definitions of the curves:
``"net"`` (the full system's characteristics, det(A − κB) = 0) and ``"slip"`` (the slip lines (4.6),
±(45° − δ/2) to the major principal stress, the paper's definition).  docs/fullfield.md §5.
"""

from __future__ import annotations

import math

import numpy as np

from hoppercas.methods.net import local
from hoppercas.methods.net.march import Net
from hoppercas.model import equations
from hoppercas.model.parameters import Hopper, Material, require_problem
from hoppercas.tasks.fullfield.data import CLOSURES, TopDatum, datum
from hoppercas.tasks.fullfield.field import buffered, net_parameters

__all__ = ["johanson", "W_over_R_of", "series_W_over_R", "CHARACTERISTICS", "TRACE_STEPS_PER_INTERVAL"]

#: The two definitions of Johanson's curves.
CHARACTERISTICS = ("net", "slip")
#: RK4 steps per net interval when tracing Johanson's curves through the field.
TRACE_STEPS_PER_INTERVAL = 1


def _trace(view, rho0, theta_from, theta_to, family, kind, steps):
    """(ρ at θ_to, net share) of the curve of ``family`` ("down"/"up") and definition ``kind`` from
    (ρ0, θ_from): RK4 in θ (ρ NaN if the curve leaves the field); the share is the fraction of steps
    starting below the top curve."""
    P = view.net.P
    eps = math.pi / 4 - float(P[local.DELTA]) / 2
    idx = 0 if family == "down" else 1
    point = view.point
    if kind == "slip":  # (4.6)
        def slope(rh, th):
            s, p, below = point(rh, th)
            if s != s:
                return math.nan, below
            return (-math.tan(eps + p) if idx == 0 else math.tan(eps - p)), below
    else:
        fn = buffered("slopes")
        a_rho, a_theta, a_u, a_P = fn.inputs
        a_P[:] = P
        k = fn.outputs[0]

        def slope(rh, th):
            s, p, below = point(rh, th)
            if s != s:
                return math.nan, below
            a_rho[0], a_theta[0], a_u[0], a_u[1] = rh, th, s, p
            fn.evaluate()
            return float(k[idx]), below

    h = (theta_to - theta_from) / steps
    rh, th = rho0, theta_from
    inside = 0
    for _ in range(steps):
        k1, below = slope(rh, th)
        inside += below
        k2 = slope(rh + h / 2 * k1, th + h / 2)[0]
        k3 = slope(rh + h / 2 * k2, th + h / 2)[0]
        k4 = slope(rh + h * k3, th + h)[0]
        rh = rh + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        th = th + h
        if not math.isfinite(rh):
            return math.nan, inside / steps
    return rh, inside / steps


def johanson(view, kinds=CHARACTERISTICS) -> dict:
    """Definition → (r*, r_wall, net share) by curves of each of ``kinds`` ("net", "slip") through the field
    of ``view`` (a :class:`~hoppercas.tasks.fullfield.field.FullField`, or a datum alone); r*, r_wall None
    where undefined.  The net share is the fraction of the two curves' θ-steps that start below the top
    curve (in the net; the rest run through the datum)."""
    tw = view.hopper.theta_w_rad
    steps = TRACE_STEPS_PER_INTERVAL * view.net.N
    out = {}
    for kind in kinds:
        rho_w, share_w = _trace(view, math.log(view.hopper.r_top), -tw, tw, "down", kind, steps)
        if not math.isfinite(rho_w):
            out[kind] = (None, None, share_w / 2)
            continue
        rho_s, share_s = _trace(view, rho_w, tw, -tw, "up", kind, steps)
        out[kind] = (math.exp(rho_s) if math.isfinite(rho_s) else None, math.exp(rho_w), (share_w + share_s) / 2)
    return out


def W_over_R_of(r_star, hopper):
    """W/R of the insert whose edge is at r* (None where undefined)."""
    if r_star is None:
        return None
    R, W, WR = equations.insert_geometry(r_star, hopper.theta_w_rad, hopper.a)
    return float(WR) if R > 0 and r_star > 0 else None


class _DatumOnly:
    """The tracer's view of a datum alone (no net): Johanson's curves through the truncated series."""

    def __init__(self, data, hopper, P, N):
        self.datum, self.hopper = data, hopper
        self.net = Net(N=N, theta=np.zeros((1, 1)), rho=np.zeros((1, 1)), sigma=np.zeros((1, 1)),
                       psi=np.zeros((1, 1)), P=P)

    def point(self, rho, theta):
        return (*self.datum.scalar(math.exp(rho), theta), False)


def series_W_over_R(material: Material, hopper: Hopper, order: int, *, closure: str = "curvature",
                    characteristics: str = "slip", steps: int = 64) -> float | None:
    """W/R of the truncated closure series of ``order`` (Johanson's curves through it alone): the
    series' own answer under the same closure as the full field.  ``characteristics``: "slip" (4.6) or
    "net" (the full system's characteristics evaluated on the truncated stress).  None where undefined."""
    require_problem(material, hopper)
    if closure not in CLOSURES:
        raise ValueError(f"closure must be one of {tuple(CLOSURES)}, got {closure!r}")
    if characteristics not in CHARACTERISTICS:
        raise ValueError(f"characteristics must be 'slip' or 'net', got {characteristics!r}")
    data = datum(TopDatum("series", order), material, hopper, CLOSURES[closure])
    view = _DatumOnly(data, hopper, net_parameters(material, hopper, CLOSURES[closure]), steps)
    r_star = johanson(view, (characteristics,))[characteristics][0]
    return W_over_R_of(r_star, hopper)
