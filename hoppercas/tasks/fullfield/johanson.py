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
from hoppercas.tasks.fullfield.field import FullField, buffered, net_parameters

__all__ = ["johanson", "W_over_R_of", "series_W_over_R", "CHARACTERISTICS", "TRACE_STEPS_PER_INTERVAL"]

#: The two definitions of Johanson's curves.
CHARACTERISTICS = ("net", "slip")
#: RK4 steps per net interval when tracing Johanson's curves through the field.
TRACE_STEPS_PER_INTERVAL = 1


def _trace(ff: FullField, rho0, theta_from, theta_to, family, kind, steps):
    """(ρ at θ_to, net share) of the curve of ``family`` ("down"/"up") from (ρ0, θ_from): RK4 in θ (ρ NaN
    if the curve leaves the field); the share is the fraction of steps starting below the top curve."""
    P = ff.net.P
    delta = float(P[local.DELTA])
    idx = 0 if family == "down" else 1
    slopes = buffered("slopes")
    u = np.empty(2)

    eps = math.pi / 4 - delta / 2

    def slope(rh, th):
        s, p = ff.at_point(rh, th)
        if not math.isfinite(s):
            return math.nan
        if kind == "slip":  # (4.6)
            return -math.tan(eps + p) if idx == 0 else math.tan(eps - p)
        u[0], u[1] = s, p
        return float(slopes(rh, th, u, P)[0][idx, 0])

    h = (theta_to - theta_from) / steps
    rh, th = rho0, theta_from
    inside = 0
    top = ff.net if isinstance(ff, FullField) else None
    for _ in range(steps):
        if top is not None and rh <= np.interp(th, top.theta[0], top.rho[0]):
            inside += 1
        k1 = slope(rh, th)
        k2 = slope(rh + h / 2 * k1, th + h / 2)
        k3 = slope(rh + h / 2 * k2, th + h / 2)
        k4 = slope(rh + h * k3, th + h)
        rh = rh + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        th = th + h
        if not math.isfinite(rh):
            return math.nan, inside / steps
    return rh, inside / steps


def johanson(ff: FullField, kind: str):
    """(r*, r_wall, net share) by curves of ``kind`` ("net" or "slip") through the field; r*, r_wall None
    where undefined.  The net share is the fraction of the two curves' θ-steps that start below the top
    curve (in the net; the rest run through the datum)."""
    tw = ff.hopper.theta_w_rad
    steps = TRACE_STEPS_PER_INTERVAL * ff.net.N if isinstance(ff, FullField) else ff.net.N
    rho_w, share_w = _trace(ff, math.log(ff.hopper.r_top), -tw, tw, "down", kind, steps)
    if not math.isfinite(rho_w):
        return None, None, share_w / 2
    rho_s, share_s = _trace(ff, rho_w, tw, -tw, "up", kind, steps)
    share = (share_w + share_s) / 2
    if not math.isfinite(rho_s):
        return None, math.exp(rho_w), share
    return math.exp(rho_s), math.exp(rho_w), share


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

    def at_log(self, rho, theta):
        return self.datum(np.exp(rho), theta)

    def at_point(self, rho, theta):
        return self.datum.scalar(math.exp(rho), theta)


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
    r_star = johanson(view, characteristics)[0]
    return W_over_R_of(r_star, hopper)
