"""The full stress field in the gap: the top curve, the net marched down from it, and :class:`FullField`.

:func:`solve_full` marches a characteristic net (:mod:`hoppercas.methods.net`) downwards from data on
a top curve: the downstream characteristic (κ₋ of the full system, evaluated on the datum) from the
point (r_c, θ1) of the insert wall, r_c < r_top (the apex, where the hoop terms are singular).  The
friction condition (2.12) holds on both walls.  Above the top curve the field *is* the datum.
docs/fullfield.md §3–§4.
"""

from __future__ import annotations

import bisect
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from hoppercas.methods.net import local
from hoppercas.methods.net import top as net_top
from hoppercas.methods.net.fastcall import Buffered, compiled
from hoppercas.methods.net.march import Net, march
from hoppercas.model import equations
from hoppercas.model.parameters import Hopper, Material, parameter_vector, require_problem
from hoppercas.status import Attempt, Status, StatusResult
from hoppercas.tasks.fullfield.data import CLOSURES, DatumError, TopDatum, datum

__all__ = ["FullField", "solve_full", "top_curve", "DEFAULT_N", "DEFAULT_RC", "COLUMNS_PER_INTERVAL", "net_parameters",
           "check_common", "net_slopes", "buffered"]

#: Default intervals along each characteristic (the answer is given on N and 2N).
DEFAULT_N = 16
#: Default r_c / r_top of the top curve's start on the insert wall (docs/fullfield.md: how close it may go).
DEFAULT_RC = 0.4
#: Columns per net interval of the net's resampled grid (:attr:`FullField._grid`).
COLUMNS_PER_INTERVAL = 4


def net_slopes(rho, theta, sigma, psi, P):
    """(κ₋, κ₊) of the full system at points (arrays)."""
    rho, theta = np.atleast_1d(rho), np.atleast_1d(theta)
    fn = equations.mapped(local.functions()["slopes"], rho.size)
    k = fn(rho[None, :], theta[None, :], np.vstack([sigma, psi]), P).full()
    return k[0], k[1]


@functools.lru_cache(maxsize=None)
def _top_steps(chunk, powers):
    return Buffered(compiled(net_top.series_top_steps(chunk, powers)))


@functools.lru_cache(maxsize=None)
def buffered(name):
    """Buffered (low-overhead), compiled numeric versions of the net's Functions (a name of
    :func:`hoppercas.methods.net.local.functions`)."""
    return Buffered(compiled(local.functions()[name]))


def top_curve(data, P, r_c, theta_w, N, refine=4, compiled_steps=True):
    """Nodes (4, N+1) on the downstream characteristic from (r_c, θ1), with the top data on it.

    Data on a characteristic carry one free function: ψ is the datum's (corrected linearly in θ so that
    (2.12) holds exactly at both ends), σ is the datum's at (r_c, θ1) and follows along the curve from
    the − compatibility relation g₋·du + h₋ dθ = 0; the curve itself from dρ/dθ = κ₋.  Heun's method on
    ``refine`` N steps in θ.  The nodes are placed uniformly in μ = ∫ (κ₊ − κ₋) dθ along the curve, the
    spacing that makes the net of the planar radial field exactly self-similar (docs/fullfield.md).
    ``compiled_steps``: with a series datum the steps run in compiled chunks (:mod:`hoppercas.methods.net.top`),
    the same arithmetic as the Python loop that serves every other datum.
    """
    coef = buffered("coef")
    M = refine * N
    th = np.linspace(-theta_w, theta_w, M + 1)
    s_of = (th + theta_w) / (2 * theta_w)
    rho, sig, psi, gap = (np.empty(M + 1) for _ in range(4))
    G, H = np.empty((M, 2)), np.empty(M)
    rho[0] = math.log(r_c)

    def psi_at(rh, i):
        return data.scalar(math.exp(rh), th[i])[1]

    w1 = float(buffered("insert_psi")(rho[0], P)[0][0, 0])
    shift1 = w1 - psi_at(rho[0], 0)
    sig[0] = data.scalar(r_c, th[0])[0]
    psi[0] = w1
    u = np.empty(2)
    if compiled_steps and hasattr(data, "polynomial_at"):
        # the datum is a polynomial in r at each θ: the steps in compiled chunks (methods/net/top.py)
        chunk = 16 if M % 16 == 0 else refine
        powers = max(net_top.POWERS, data.order + 1)
        fn = _top_steps(chunk, powers)
        C, add = data.polynomial_at(th[1:], powers)
        cols = np.vstack([th[:-1], th[1:], C.reshape(3 * powers, M, order="F"), add + (1 - s_of[1:]) * shift1])
        P_in = np.repeat(np.asarray(P, dtype=float)[:, None], chunk, axis=1)
        x = np.array([rho[0], sig[0], psi[0]])
        for c in range(0, M, chunk):
            states, extra = fn(x, cols[:, c:c + chunk], P_in)
            rho[c + 1:c + chunk + 1], sig[c + 1:c + chunk + 1], psi[c + 1:c + chunk + 1] = states
            gap[c:c + chunk], G[c:c + chunk], H[c:c + chunk] = extra[0], extra[1:3].T, extra[3]
            x = states[:, -1]
    else:
        for i in range(M):
            d = th[i + 1] - th[i]
            u[0], u[1] = sig[i], psi[i]
            km0, kp0, g0, h0 = coef(rho[i], th[i], u, P)[:4]
            km0, kp0, h0, g0 = km0[0, 0], kp0[0, 0], h0[0, 0], g0.ravel()
            gap[i] = kp0 - km0
            rp = rho[i] + d * km0
            pp = psi_at(rp, i + 1) + (1 - s_of[i + 1]) * shift1
            u[0], u[1] = sig[i] - (g0[1] * (pp - psi[i]) + h0 * d) / g0[0], pp
            km1, _, g1, h1 = coef(rp, th[i + 1], u, P)[:4]
            km, g, h = (km0 + km1[0, 0]) / 2, (g0 + g1.ravel()) / 2, (h0 + h1[0, 0]) / 2
            rho[i + 1] = rho[i] + d * km
            psi[i + 1] = psi_at(rho[i + 1], i + 1) + (1 - s_of[i + 1]) * shift1
            sig[i + 1] = sig[i] - (g[1] * (psi[i + 1] - psi[i]) + h * d) / g[0]
            G[i], H[i] = g, h
    # the hopper end: ψ to its wall root, the correction spread linearly in θ, σ re-summed from the
    # stored compatibility coefficients (their change with the correction is second order)
    shift2 = float(buffered("hopper_psi")(rho[M], P)[0][0, 0]) - psi[M]
    if shift2:
        psi = psi + s_of * shift2
        dpsi = np.diff(psi)
        sig[1:] = sig[0] - np.cumsum((G[:, 1] * dpsi + H * np.diff(th)) / G[:, 0])
    u[0], u[1] = sig[M], psi[M]
    out = coef(rho[M], th[M], u, P)
    gap[M] = out[1][0, 0] - out[0][0, 0]
    mu = np.concatenate([[0.0], np.cumsum(0.5 * (gap[1:] + gap[:-1]) * np.diff(th))])
    targets = np.linspace(0.0, mu[-1], N + 1)
    th_n = np.interp(targets, mu, th)
    th_n[0], th_n[-1] = -theta_w, theta_w
    from scipy.interpolate import CubicSpline

    values = CubicSpline(th, np.vstack([rho, sig, psi]), axis=1)(th_n)
    return np.vstack([th_n, values])


@dataclass(frozen=True)
class FullField(StatusResult):
    """The full stress field in the gap: a characteristic net marched down from a top datum.

    Attributes
    ----------
    status : Status
        OK: marched to ``r_end``; NOT_CONVERGED: the net stopped (``message`` says where and why);
        NO_SOLUTION: the top datum does not exist (e.g. Jenike's field above the mass-flow limit).
    message : str
    material, hopper : Material, Hopper
    top : TopDatum
    closure : {"curvature", "mean"}
    r_c : float
        Where the top curve starts on the insert wall (units of a; r_c < r_top).
    r_end : float
        The depth asked for (insert-wall r of the last row at or below it).
    net : Net or None
        Nodes (θ, ρ = ln r, σ, ψ), rows of the − characteristics; row 0 is the top curve.
    answered_by : str
        "net".
    attempts : tuple of Attempt
    solve_time_s : float
    """

    status: Status
    message: str
    material: Material
    hopper: Hopper
    top: TopDatum
    closure: str
    r_c: float
    r_end: float
    net: Net | None = field(default=None, repr=False)
    answered_by: str = "net"
    attempts: tuple = ()
    solve_time_s: float = math.nan
    datum: object = field(default=None, repr=False, compare=False)

    @functools.cached_property
    def _grid(self):
        """The net resampled on COLUMNS_PER_INTERVAL N + 1 equally spaced θ per row (linear along each row):
        ρ, σ/r and ψ of shape (rows, M).  A point between two rows is interpolated linearly across them:
        second order, like the net."""
        n = self.net
        tw = self.hopper.theta_w_rad
        M = COLUMNS_PER_INTERVAL * n.N + 1
        th = np.linspace(-tw, tw, M)
        out = np.empty((3, n.rows, M))
        for j in range(n.rows):
            x = n.theta[j]
            out[0, j] = np.interp(th, x, n.rho[j])
            out[1, j] = np.interp(th, x, n.sigma[j] / n.r[j])
            out[2, j] = np.interp(th, x, n.psi[j])
        return th, out

    def _net_at(self, rho, theta):
        """(σ, ψ) from the net at points below the top curve ((m,) each; NaN below the last row)."""
        th, g = self._grid
        x = (theta - th[0]) / (th[1] - th[0])
        m = np.clip(np.floor(x).astype(int), 0, th.size - 2)
        w = x - m
        prof = g[:, :, m] * (1 - w) + g[:, :, m + 1] * w  # (3, rows, npts)
        rows, cols = prof.shape[1], np.arange(rho.size)
        col = prof[0]
        # rows descend (ρ decreasing down each column): j with col[j] >= ρ > col[j+1]
        j = np.maximum(np.count_nonzero(col >= rho[None, :], axis=0) - 1, 0)
        inside = j < rows - 1
        j = np.minimum(j, rows - 2)
        c0, c1 = col[j, cols], col[j + 1, cols]
        t = (c0 - rho) / (c0 - c1)
        sigma = (prof[1, j, cols] * (1 - t) + prof[1, j + 1, cols] * t) * np.exp(rho)
        psi = prof[2, j, cols] * (1 - t) + prof[2, j + 1, cols] * t
        return np.where(inside, sigma, np.nan), np.where(inside, psi, np.nan)

    def _below_top(self, rho, theta):
        top = self.net
        return rho <= np.interp(theta, top.theta[0], top.rho[0])

    def field(self, r, theta_deg):
        """(σ, ψ) at points (r, θ) ((m,) each; θ in degrees): the net below the top curve, the datum above it,
        NaN outside the net.  ψ in radians; σ in units ρ g a."""
        r = np.atleast_1d(np.asarray(r, dtype=float))
        theta = np.radians(np.atleast_1d(np.asarray(theta_deg, dtype=float)))
        return self.at_log(np.log(r), theta)

    def at_log(self, rho, theta):
        """(σ, ψ) at points (ρ = ln r, θ in radians) ((m,) each): :meth:`field` without the conversions."""
        return self.points(np.atleast_1d(rho), np.atleast_1d(theta))[:2]

    def points(self, rho, theta):
        """(σ, ψ, below) at points (ρ = ln r, θ in radians) ((m,) arrays): the net below the top curve, the
        datum above it (``below``: in the net), NaN below the net.  What Johanson's curves are traced through."""
        below = self._below_top(rho, theta)
        if below.all():
            return (*self._net_at(rho, theta), below)
        sigma, psi = self.datum.points(np.exp(rho), theta)
        if below.any():
            s, p = self._net_at(rho[below], theta[below])
            sigma, psi = sigma.copy(), psi.copy()
            sigma[below], psi[below] = s, p
        return sigma, psi, below

    @functools.cached_property
    def _point_tables(self):
        th, g = self._grid
        grid = np.ascontiguousarray(g.transpose(2, 0, 1))  # (M, 3, rows): one column per θ
        grid[:, 0, :] *= -1  # −ρ, ascending down the rows
        return th[0], th[1] - th[0], th.size, grid, self.net.theta[0].tolist(), self.net.rho[0].tolist()

    def point(self, rho, theta):
        """(σ, ψ, below) at one point (floats): :meth:`points` for the tracer's scalar loop."""
        th0, dth, M, grid, top_th, top_rho = self._point_tables
        i = bisect.bisect_right(top_th, theta) - 1
        if i < 0:
            top = top_rho[0]
        elif i >= len(top_th) - 1:
            top = top_rho[-1]
        else:
            top = top_rho[i] + (theta - top_th[i]) * (top_rho[i + 1] - top_rho[i]) / (top_th[i + 1] - top_th[i])
        if rho > top:
            return (*self.datum.scalar(math.exp(rho), theta), False)
        x = (theta - th0) / dth
        m = min(max(int(x), 0), M - 2)
        w = x - m
        prof = grid[m] * (1 - w) + grid[m + 1] * w
        col = prof[0]
        j = max(int(col.searchsorted(-rho, side="right")) - 1, 0)
        if j >= col.size - 1:
            return math.nan, math.nan, True
        t = (rho + col[j]) / (col[j] - col[j + 1])
        return ((prof[1, j] * (1 - t) + prof[1, j + 1] * t) * math.exp(rho),
                prof[2, j] * (1 - t) + prof[2, j + 1] * t, True)

    def stress(self, r, theta_deg):
        """(T_rr, T_rθ, T_θθ, T_φφ) (4, m) at points (r, θ°) under the closure."""
        r = np.atleast_1d(np.asarray(r, dtype=float))
        sigma, psi = self.field(r, theta_deg)
        fn = equations.mapped(local.functions()["stress"], r.size)
        return fn(np.log(r)[None, :], np.radians(np.atleast_1d(theta_deg))[None, :], np.vstack([sigma, psi]),
                  self.net.P).full()

    def as_dict(self) -> dict:
        n = self.net
        out = {"status": int(self.status), "status_name": self.status.name, "success": self.success,
               "message": self.message, "top": self.top.name, "top_description": self.top.describe(),
               "closure": self.closure, "r_c": self.r_c, "r_end": self.r_end, "answered_by": self.answered_by,
               "attempts": [a.as_dict() for a in self.attempts], "solve_time_s": self.solve_time_s}
        if n is not None:
            out.update(N=n.N, rows=n.rows, theta_deg=np.degrees(n.theta).tolist(), r=n.r.tolist(),
                       sigma=n.sigma.tolist(), psi_deg=np.degrees(n.psi).tolist())
        return out


def net_parameters(material, hopper, c_chi):
    p = parameter_vector(material, hopper)
    return np.array([p[0], p[1], p[2], p[3], 1.0 / hopper.a, c_chi])


def check_common(material, hopper, closure, r_c, N):
    require_problem(material, hopper)
    if closure not in CLOSURES:
        raise ValueError(f"closure must be one of {tuple(CLOSURES)}, got {closure!r}")
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or not 4 <= N <= 512:
        raise ValueError(f"N must be an integer in [4, 512], got {N!r}")
    if not (isinstance(r_c, (int, float)) and 0 < r_c < 1):
        raise ValueError(f"r_c (a fraction of r_top) must be in (0, 1), got {r_c!r}")
    why = material.wall_on_stress_singularity
    if why:
        raise DatumError(Status.NO_SOLUTION, why)


def solve_full(material: Material, hopper: Hopper, *, top: TopDatum | str = "series", closure: str = "curvature",
               r_c: float = DEFAULT_RC, N: int = DEFAULT_N, r_end: float | None = None) -> FullField:
    """The full stress field in the gap, by a characteristic net marched down from a top datum.

    Parameters
    ----------
    material, hopper : Material, Hopper
    top : TopDatum or {"series", "jenike"}
        The data on the top curve ("series": order 2).
    closure : {"curvature", "mean"}
        χ = r sin θ / a ((2.9) through order 1) or χ = 0 (T_φφ = p).
    r_c : float
        Start of the top curve on the insert wall, as a fraction of r_top = a / sin θW, in (0, 1).
    N : int
        Intervals along each characteristic (4 … 512).
    r_end : float, optional
        March until the insert-wall node is below this r (units of a; default r_c / 8).

    Returns
    -------
    FullField
    """
    t0 = time.perf_counter()
    if isinstance(top, str):
        top = TopDatum(top)
    if not isinstance(top, TopDatum):
        raise ValueError(f"top must be a TopDatum or 'series' / 'jenike', got {type(top).__name__}")
    c_chi = CLOSURES.get(closure)
    common = dict(material=material, hopper=hopper, top=top, closure=closure)
    try:
        check_common(material, hopper, closure, r_c, N)
        rc = r_c * hopper.r_top
        end = rc / 8 if r_end is None else float(r_end)
        if not 0 < end < rc:
            raise ValueError(f"r_end must be in (0, r_c), got {r_end!r}")
        data = datum(top, material, hopper, c_chi)
    except DatumError as exc:
        return FullField(status=exc.status, message=exc.message, r_c=r_c * hopper.r_top, r_end=math.nan,
                         solve_time_s=time.perf_counter() - t0, **common)
    P = net_parameters(material, hopper, c_chi)
    curve = top_curve(data, P, rc, hopper.theta_w_rad, N)
    net = march(curve, P, math.log(end))
    status = Status.OK if net.ok else Status.NOT_CONVERGED
    message = (f"marched {net.rows - 1} rows from the top curve at r_c = {rc:.4g} to r = {net.r[-1, 0]:.4g} "
               f"on the insert wall" if net.ok else net.message)
    dt = time.perf_counter() - t0
    attempt = Attempt(method="net", settings=f"Massau(N={N}, closure={closure}, top={top.name}, r_c={r_c:g} r_top)",
                      status=status, reason=message, time_s=dt)
    return FullField(status=status, message=message, r_c=rc, r_end=end, net=net, attempts=(attempt,),
                     solve_time_s=dt, datum=data, **common)

