"""Marching the characteristic net downwards from data on a top curve (Massau's method, second order).

Node (i, j) lies on the j-th − characteristic (downstream family, κ₋) and the i-th + characteristic
(upstream family, κ₊).  Row j holds the nodes i = j … j + N: node j on the insert wall, node j + N on
the hopper wall.  Row 0 is the top curve (given data); row j is computed from row j − 1 by
:func:`hoppercas.methods.net.local.row_function` and regridded (:func:`regrid_function`), a few rows per
call of one compiled CasADi Function (``mapaccum``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas.methods.net import local
from hoppercas.methods.net.fastcall import Buffered, compiled

__all__ = ["Net", "march", "MAX_ROWS", "STEP_CHUNK", "regrid_function", "regrid_reference", "spline_slopes",
           "step_function"]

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


def regrid_reference(row, P):
    """The nodes of one − characteristic moved along it to (nearly) uniform μ = ∫ (κ₊ − κ₋) dθ: the new
    positions from μ linearly, the values there from a cubic spline in θ along the characteristic
    (not-a-knot).  The reference in NumPy/SciPy of :func:`regrid_function` (which the march uses)."""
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


def spline_slopes(n: int) -> ca.Function:
    """(x (n,), Y (m, n)) → the slopes (m, n) at the nodes of the not-a-knot cubic spline through the rows of
    Y (SciPy's ``CubicSpline`` default): its tridiagonal system solved by the Thomas algorithm, as SX."""
    x, Y = ca.SX.sym("x", n), ca.SX.sym("Y", 3, n)
    dx = [x[i + 1] - x[i] for i in range(n - 1)]
    sl = [(Y[:, i + 1] - Y[:, i]) / dx[i] for i in range(n - 1)]
    lower, diag, upper, rhs = [ca.SX(0)] * n, [None] * n, [ca.SX(0)] * n, [None] * n
    d0 = x[2] - x[0]
    diag[0], upper[0] = dx[1], d0
    rhs[0] = ((dx[0] + 2 * d0) * dx[1] * sl[0] + dx[0] ** 2 * sl[1]) / d0
    for i in range(1, n - 1):
        lower[i], diag[i], upper[i] = dx[i], 2 * (dx[i - 1] + dx[i]), dx[i - 1]
        rhs[i] = 3 * (dx[i] * sl[i - 1] + dx[i - 1] * sl[i])
    d1 = x[n - 1] - x[n - 3]
    lower[n - 1], diag[n - 1] = d1, dx[n - 3]
    rhs[n - 1] = (dx[n - 2] ** 2 * sl[n - 3] + (2 * d1 + dx[n - 2]) * dx[n - 3] * sl[n - 2]) / d1
    cp, dp = [None] * n, [None] * n
    cp[0], dp[0] = upper[0] / diag[0], rhs[0] / diag[0]
    for i in range(1, n):
        m = diag[i] - lower[i] * cp[i - 1]
        cp[i] = upper[i] / m
        dp[i] = (rhs[i] - lower[i] * dp[i - 1]) / m
    S = [None] * n
    S[n - 1] = dp[n - 1]
    for i in range(n - 2, -1, -1):
        S[i] = dp[i] - cp[i] * S[i + 1]
    return ca.Function(f"net_spline_slopes{n}", [x, Y], [ca.horzcat(*S)], ["x", "Y"], ["S"])


def regrid_function(N: int) -> ca.Function:
    """:func:`_regrid` as one CasADi Function: (row (4, N+1), P) → row (4, N+1).  The intervals containing
    the new positions (in μ) and the new positions (in θ) are found by ``casadi.low``; the values there are
    the not-a-knot spline's (:func:`spline_slopes`), evaluated as SciPy does."""
    n = N + 1
    row, P = ca.MX.sym("row", 4, n), ca.MX.sym("P", local.N_P)
    th = row[0, :].T
    k = local.functions()["slopes"].map("net_slopes_map", "serial", n, [3], [])(row[1, :], row[0, :], row[2:4, :], P)
    gap = (k[1, :] - k[0, :]).T
    incr = 0.5 * (gap[1:] + gap[:-1]) * (th[1:] - th[:-1])
    mu = ca.vertcat(0, ca.cumsum(incr))
    targets = mu[n - 1] * ca.DM(np.linspace(0.0, 1.0, n))
    i = ca.low(mu, targets)
    theta_new = th[i] + (targets - mu[i]) * (th[i + 1] - th[i]) / (mu[i + 1] - mu[i])
    theta_new = ca.vertcat(th[0], theta_new[1:n - 1], th[n - 1])
    ok = ca.logic_and(ca.mmin(incr) > 0, ca.mmin(theta_new[1:] - theta_new[:-1]) > 0)
    S = spline_slopes(n)(th, row[1:4, :])
    j = ca.low(th, theta_new)
    h = th[j + 1] - th[j]
    t = theta_new - th[j]
    values = []
    for q in range(3):
        y, s = row[1 + q, :].T, S[q, :].T
        yi, si, si1 = y[j], s[j], s[j + 1]
        slope = (y[j + 1] - yi) / h
        c0 = (si + si1 - 2 * slope) / h ** 2
        c1 = (3 * slope - 2 * si - si1) / h
        values.append((((c0 * t + c1) * t + si) * t + yi).T)
    new = ca.vertcat(theta_new.T, *values)
    return ca.Function(f"net_regrid{N}", [row, P], [ca.if_else(ok, new, row)], ["row", "P"], ["regridded"])


_STEPS: dict = {}


def step_function(N: int, rows: int) -> ca.Function:
    """``rows`` regridded rows of the net at once: (row (4, N+1), P (6, rows)) → (regridded rows, rows as
    marched) (4, (N+1) rows) each, the regridded ones fed forward (``mapaccum``)."""
    key = (N, rows)
    if key not in _STEPS:
        prev, P = ca.MX.sym("prev", 4, N + 1), ca.MX.sym("P", local.N_P)
        raw = local.row_function(N)(prev, P)
        step = ca.Function(f"net_step{N}", [prev, P], [regrid_function(N)(raw, P), raw])
        _STEPS[key] = step.mapaccum(f"net_steps{N}_{rows}", rows, [0], [0])
    return _STEPS[key]


#: Rows per call of the compiled regridded march (rows past the stop or a failed check are discarded).
STEP_CHUNK = 4


def march(top: np.ndarray, P: np.ndarray, rho_stop: float, *, chunk: int | None = None, source=None,
          regrid: bool = True) -> Net:
    """March rows down from ``top`` ((4, N+1): θ, ρ, σ, ψ on the top curve, insert wall first) until
    the insert-wall node is below ``rho_stop`` (or a check fails).

    ``regrid``: after each row, move its nodes along it to uniform μ (:func:`regrid_function`): the +
    characteristics are then followed from interpolated points of the row above (cubic, O(h⁴)), and the net
    cannot drift until two nodes cross.  The rows are marched ``chunk`` at a time in one compiled CasADi call
    (``mapaccum``; default :data:`STEP_CHUNK` regridded rows, max(4, N/2) without the regridding, a pure
    Massau net); the checks run on each row as marched, and rows after a failed check or past the stop are
    discarded.
    ``source``: the manufactured-solution parameters (6,) (:func:`~hoppercas.methods.net.local.manufactured_source`);
    with a source the rows are not regridded."""
    top = np.asarray(top, dtype=float)
    N = top.shape[1] - 1
    if N < 2:
        raise ValueError(f"the top curve needs at least 3 nodes, got {N + 1}")
    regridded = regrid and source is None
    if regridded:
        chunk = chunk or STEP_CHUNK
        fn = Buffered(compiled(step_function(N, chunk)))
    else:
        chunk = chunk or max(4, N // 2)
        fn = Buffered(local.march_function(N, chunk, source is not None) if chunk > 1
                      else compiled(local.row_function(N)) if source is None else local.row_function(N, True))
    extra = [np.asarray(source, dtype=float)] if source is not None else []
    if chunk > 1 or regridded:  # mapaccum maps the other inputs over the rows: one column each
        P_in = np.repeat(np.asarray(P, dtype=float)[:, None], chunk, axis=1)
        extra = [np.repeat(e[:, None], chunk, axis=1) for e in extra]
    else:
        P_in = np.asarray(P, dtype=float)
    rows = [top]
    message = ""
    theta_w = float(P[local.THETA_W])
    while rows[-1][1, 0] > rho_stop and len(rows) < MAX_ROWS:
        # mapaccum stacks the rows horizontally, N + 1 columns per row
        out = fn(rows[-1], P_in, *extra)
        block = np.stack(np.split(out[0], chunk, axis=1), axis=1)
        marched = np.stack(np.split(out[1], chunk, axis=1), axis=1) if regridded else block
        for j in range(chunk):
            why = _check(marched[:, j], theta_w, rows[-1][1, 0])
            if why:
                message = f"{why} (row {len(rows)}, r = {math.exp(rows[-1][1, 0]):.4g} on the insert wall)"
                break
            rows.append(block[:, j])
            if rows[-1][1, 0] <= rho_stop:
                break
        if message:
            break
    arr = np.stack(rows, axis=1)  # (4, rows, N+1)
    return Net(N=N, theta=arr[0], rho=arr[1], sigma=arr[2], psi=arr[3], P=np.asarray(P, dtype=float),
               ok=not message, message=message or "marched to the requested depth")
