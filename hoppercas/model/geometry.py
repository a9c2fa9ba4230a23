"""The insert's geometry in the meridian plane, stated once (docs/notation.md, "Geometry").

Polar coordinates (r, θ) are centred at O, the point where the insert's surface, continued
downwards, meets the hopper wall; O is at distance ``a`` from the axis, θ is measured from the
upward vertical, the insert wall is the ray θ1 = −θW and the hopper wall the ray θ2 = +θW.

* :func:`r_top` — the insert's top (its vertex, on the axis) lies on θ1 at ``r_top = a / sin θW``;
* :func:`theta_of_s`, :func:`s_of_theta`, :func:`dtheta_ds` — the stretched angle every stage and
  the fast path integrate in: ``θ(s) = −θW + 2 θW s`` for ``s ∈ [0, 1]``, its inverse
  ``s(θ) = (θ + θW) / (2 θW)`` and ``dθ/ds = 2 θW`` (the gap's width in θ), so that θW may be a
  parameter or a design variable;
* :func:`insert_geometry` — the insert whose bottom edge lies on θ1 at r*: base radius
  ``R = a − r* sin θW``, horizontal gap to the wall ``W = 2 r* sin θW``, and ``W/R``
  (:func:`w_over_r`); :func:`w_over_r_log_derivative` is ``d(W/R)/d ln r* = (W/R) a / R``.

Every function takes floats, NumPy arrays or CasADi expressions (SX, MX, DM) alike and performs
the same operations in the same order for all of them, so that the compiled fast path and the
Python post-processing compute the same bits.  Angles are radians.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["r_top", "theta_of_s", "s_of_theta", "dtheta_ds", "insert_geometry", "base_radius", "w_over_r",
           "w_over_r_log_derivative"]

_CASADI = (ca.SX, ca.MX, ca.DM)


def _is_casadi(*values) -> bool:
    return any(isinstance(v, _CASADI) for v in values)


def _sin(theta_w):
    """sin θW with the library that suits the argument (the three agree bit for bit on floats)."""
    if type(theta_w) is float:  # the common case first: results are built per design in sweeps
        return math.sin(theta_w)
    if _is_casadi(theta_w):
        return ca.sin(theta_w)
    if np.ndim(theta_w):
        return np.sin(theta_w)
    return math.sin(theta_w)


def r_top(theta_w, a):
    """Distance from O of the insert's top (its vertex, on the axis) along θ1: ``a / sin θW``.

    Floats give a float; arrays and CasADi expressions give the same type.
    """
    if type(theta_w) is float and type(a) in (float, int):
        return float(a) / math.sin(theta_w)
    if _is_casadi(theta_w, a):
        return a / ca.sin(theta_w)
    if np.ndim(theta_w) or np.ndim(a):
        return np.asarray(a, dtype=float) / np.sin(theta_w)
    return float(a) / math.sin(float(theta_w))


def theta_of_s(s, theta_w):
    """The angle θ = −θW + 2 θW s of the stretched coordinate s ∈ [0, 1] (s = 0: insert wall θ1,
    s = 1: hopper wall θ2)."""
    return -theta_w + 2 * theta_w * s


def s_of_theta(theta, theta_w):
    """The stretched coordinate s = (θ + θW) / (2 θW) of the angle θ, the inverse of :func:`theta_of_s`."""
    return (theta + theta_w) / (2 * theta_w)


def dtheta_ds(theta_w):
    """dθ/ds = 2 θW = θ2 − θ1, the gap's width in θ: rates in s are this times rates in θ."""
    return 2 * theta_w


def insert_geometry(r_star, theta_w, a):
    """(R, W, W/R) of the insert whose bottom edge lies on θ1 at r*.

    R = a − r* sin θW is the insert's base radius, W = 2 r* sin θW the horizontal gap between its
    bottom edge and the hopper wall, and W/R their ratio (independent of a at fixed r*/a).
    """
    s = _sin(theta_w)
    R = a - r_star * s
    W = 2 * r_star * s
    return R, W, W / R


def base_radius(r_star, theta_w, a):
    """R = a − r* sin θW alone (:func:`insert_geometry`; defined where R = 0, unlike W/R)."""
    return a - r_star * _sin(theta_w)


def w_over_r(r_star, theta_w, a):
    """W/R = 2 r* sin θW / (a − r* sin θW) (:func:`insert_geometry`)."""
    return insert_geometry(r_star, theta_w, a)[2]


def w_over_r_log_derivative(ratio, R, a):
    """d(W/R)/d ln r* = (W/R) a / R, from the insert's W/R and R: how far W/R moves when ln r* does
    (the fast path turns an error in ln r of a characteristic into one in W/R with it)."""
    return ratio * a / R
