"""Marching the characteristic net downwards from data on a top curve (Massau's method, second order).

Node (i, j) lies on the j-th − characteristic (downstream family, κ₋) and the i-th + characteristic
(upstream family, κ₊).  Row j holds the nodes i = j … j + N: node j on the insert wall, node j + N on
the hopper wall.  Row 0 is the top curve (given data); row j is computed from row j − 1 by
:func:`hoppercas.methods.net.local.row_function` (a CasADi Function; rows in chunks by ``mapaccum``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hoppercas.methods.net import local
from hoppercas.methods.net.fastcall import Buffered, compiled

__all__ = ["Net", "march", "MAX_ROWS"]

#: Most rows one march computes (a safety stop; a net reaches r_top/10 in about 3 N rows).
MAX_ROWS = 4000


@dataclass(frozen=True)
class Net:
    """The nodes of a characteristic net.

    Attributes
    ----------
    N : int
        Intervals along each − characteristic (N + 1 nodes per row).
    theta, rho, sigma, psi : (rows, N+1) ndarrays
        θ (radians), ρ = ln r, σ (units ρ g × length), ψ (radians) of node (j + i', j) at [j, i'].
    P : (6,) ndarray
        The net's parameter vector (:data:`hoppercas.methods.net.local.NET_PARAMETER_NAMES`).
    ok : bool
        False where a node is not finite, leaves the gap, or the rows stop descending.
    message : str
    """

    N: int
    theta: np.ndarray = field(repr=False)
    rho: np.ndarray = field(repr=False)
    sigma: np.ndarray = field(repr=False)
    psi: np.ndarray = field(repr=False)
    P: np.ndarray = field(repr=False)
    ok: bool = True
    message: str = ""

    @property
    def rows(self) -> int:
        return self.theta.shape[0]

    @property
    def r(self) -> np.ndarray:
        return np.exp(self.rho)

    def plus_characteristic(self, i: int):
        """Nodes (θ, ρ) of the + characteristic i, from its top (row max(0, i − N)) to the insert wall (row i)."""
        js = np.arange(max(0, i - self.N), min(i, self.rows - 1) + 1)
        return self.theta[js, i - js], self.rho[js, i - js]


def _check(rows_block, theta_w, rho_prev_wall):
    th, rh = rows_block[0], rows_block[1]
    if not np.all(np.isfinite(rows_block)):
        return "a node is not finite (the net crossed a singular point of the equations)"
    tol = 1e-9 * theta_w
    if np.any(th < -theta_w - tol) or np.any(th > theta_w + tol) or np.any(np.diff(th, axis=-1) <= 0):
        return "the nodes of a characteristic left the gap or crossed (the net folded)"
    if not rh[0] < rho_prev_wall:
        return "the net stopped descending along the insert wall"
    if np.any(rows_block[2] <= 0):
        return "the mean stress sigma is not positive at a node"
    return ""


def _regrid(row, P):
    """The nodes of one − characteristic moved along it to (nearly) uniform μ = ∫ (κ₊ − κ₋) dθ: the new
    positions from μ linearly, the values there from a cubic spline in θ along the characteristic."""
    from scipy.interpolate import CubicSpline

    th = row[0]
    k = _mapped_coef(th.size)(row[1], th, row[2:4], np.repeat(np.asarray(P, dtype=float)[:, None], th.size, axis=1))
    gap = (k[1] - k[0]).ravel()
    mu = np.concatenate([[0.0], np.cumsum(0.5 * (gap[1:] + gap[:-1]) * np.diff(th))])
    if not np.all(np.diff(mu) > 0):
        return row
    targets = np.linspace(0.0, mu[-1], th.size)
    theta_new = np.interp(targets, mu, th)  # where the nodes go need not be exact, only the values there
    theta_new[0], theta_new[-1] = th[0], th[-1]
    if not np.all(np.diff(theta_new) > 0):
        return row
    spline = CubicSpline(th, row[1:4], axis=1)
    return np.vstack([theta_new, spline(theta_new)])


_COEF: dict = {}


def _mapped_coef(n):
    if n not in _COEF:
        _COEF[n] = Buffered(compiled(local.functions()["coef"].map(f"net_coef_map{n}", "serial", n, [], [])))
    return _COEF[n]


def march(top: np.ndarray, P: np.ndarray, rho_stop: float, *, chunk: int | None = None, source=None,
          regrid: bool = True) -> Net:
    """March rows down from ``top`` ((4, N+1): θ, ρ, σ, ψ on the top curve, insert wall first) until
    the insert-wall node is below ``rho_stop`` (or a check fails).

    ``regrid``: after each row, move its nodes along it to uniform μ (:func:`_regrid`): the + characteristics
    are then followed from interpolated points of the row above (cubic, O(h⁴)), and the net cannot drift
    until two nodes cross.  Without it the rows are marched ``chunk`` at a time in one CasADi call
    (``mapaccum``), a pure Massau net.
    ``source``: the manufactured-solution parameters (6,) (:func:`~hoppercas.methods.net.local.manufactured_source`)."""
    top = np.asarray(top, dtype=float)
    N = top.shape[1] - 1
    if N < 2:
        raise ValueError(f"the top curve needs at least 3 nodes, got {N + 1}")
    if regrid:
        chunk = 1
    chunk = chunk or max(4, N // 2)
    fn = Buffered(local.march_function(N, chunk, source is not None) if chunk > 1
                  else compiled(local.row_function(N)) if source is None else local.row_function(N, True))
    extra = [np.asarray(source, dtype=float)] if source is not None else []
    if chunk > 1:  # mapaccum maps the other inputs over the rows: one column each
        P_in = np.repeat(np.asarray(P, dtype=float)[:, None], chunk, axis=1)
        extra = [np.repeat(e[:, None], chunk, axis=1) for e in extra]
    else:
        P_in = np.asarray(P, dtype=float)
    rows = [top]
    message = ""
    theta_w = float(P[local.THETA_W])
    while rows[-1][1, 0] > rho_stop and len(rows) < MAX_ROWS:
        # mapaccum stacks the rows horizontally, N + 1 columns per row
        block = np.stack(np.split(fn(rows[-1], P_in, *extra)[0], chunk, axis=1), axis=1)
        for j in range(chunk):
            why = _check(block[:, j], theta_w, rows[-1][1, 0])
            if why:
                message = f"{why} (row {len(rows)}, r = {math.exp(rows[-1][1, 0]):.4g} on the insert wall)"
                break
            rows.append(_regrid(block[:, j], P) if regrid and source is None else block[:, j])
            if rows[-1][1, 0] <= rho_stop:
                break
        if message:
            break
    arr = np.stack(rows, axis=1)  # (4, rows, N+1)
    return Net(N=N, theta=arr[0], rho=arr[1], sigma=arr[2], psi=arr[3], P=np.asarray(P, dtype=float),
               ok=not message, message=message or "marched to the requested depth")
