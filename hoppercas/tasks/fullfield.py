"""The full stress field in the gap by a characteristic net, and Johanson's criterion on it.

:func:`solve_full` marches a characteristic net (:mod:`hoppercas.methods.net`) downwards from data on
a top curve: the downstream characteristic (κ₋ of the full system, evaluated on the datum) from the
point (r_c, θ1) of the insert wall, r_c < r_top (the apex, where the hoop terms are singular).  The
friction condition (2.12) holds on both walls.  Above the top curve the field *is* the datum.

:func:`size_full` applies Johanson's criterion to that field (the datum above the top curve, the net
below): the downstream curve from the insert's top (r_top, θ1) to the hopper wall (r_wall), the
upstream curve back from (r_wall, θ2) to the insert wall (r*), with two definitions of the curves:
``"net"`` (the full system's characteristics, det(A − κB) = 0) and ``"slip"`` (the slip lines (4.6),
±(45° − δ/2) to the major principal stress, the paper's definition).  Each answer is computed on N and
2N intervals (grid estimate |W/R(2N) − W/R(N)| / 3, second order).  Over the top data it reports the
spread of W/R and a verdict; docs/fullfield.md derives and measures everything.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas.methods.net import local
from hoppercas.methods.net.fastcall import Buffered, compiled
from hoppercas.methods.net.march import Net, march
from hoppercas.methods.net.series import SeriesField, solve_series
from hoppercas.model import equations
from hoppercas.model.parameters import Hopper, Material, parameter_vector, require_problem
from hoppercas.status import Attempt, Status, StatusResult

__all__ = ["TopDatum", "CLOSURES", "FullField", "FullSizing", "FullSizingByDatum", "solve_full", "size_full",
           "series_W_over_R", "DEFAULT_TOPS", "DEFAULT_N", "DEFAULT_RC", "VERDICT_PERCENT", "mode_exponent"]

#: Closure name → c_χ in χ = c_χ r sin θ / a (T_φφ − p = χ (T_θθ − p)).
CLOSURES = {"curvature": 1.0, "mean": 0.0}
#: Default intervals along each characteristic (the answer is given on N and 2N).
DEFAULT_N = 16
#: Default r_c / r_top of the top curve's start on the insert wall (docs/fullfield.md: how close it may go).
DEFAULT_RC = 0.4
#: The r_c / r_top tried by ``size_full(r_c="auto")``, in order.
RC_LADDER = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3)
#: A spread of W/R over the top data above ±this (percent) means "depends on the flow above the insert".
VERDICT_PERCENT = 5.0
#: RK4 steps per net interval when tracing Johanson's curves through the field.
TRACE_STEPS_PER_INTERVAL = 1
#: Columns per net interval of the net's resampled grid (:attr:`FullField._grid`).
COLUMNS_PER_INTERVAL = 4


@dataclass(frozen=True)
class TopDatum:
    """The data on the top curve, as an explicit choice.

    Attributes
    ----------
    kind : {"series", "jenike", "perturbed"}
        "series": the expansion of ``order`` under the net's closure; "jenike": Jenike's radial field of
        the bare hopper (about its apex, Haar–von Kármán hoop stress), in-plane σ and ψ; "perturbed": the
        series of ``order`` with ``amplitude`` sin(``mode`` π s) (radians) added to ψ, s = (θ − θ1)/(2θW)
        (zero on the walls, so (2.12) is unchanged).
    order : int
    amplitude : float
    mode : int
    """

    kind: str = "series"
    order: int = 2
    amplitude: float = 0.0
    mode: int = 1

    def __post_init__(self):
        if self.kind not in ("series", "jenike", "perturbed"):
            raise ValueError(f"top kind must be 'series', 'jenike' or 'perturbed', got {self.kind!r}")
        if isinstance(self.order, bool) or not isinstance(self.order, int) or not 0 <= self.order <= 4:
            raise ValueError(f"top order must be an integer in [0, 4], got {self.order!r}")
        if not (isinstance(self.mode, int) and self.mode >= 1):
            raise ValueError(f"top mode must be an integer >= 1, got {self.mode!r}")
        if not (math.isfinite(self.amplitude) and abs(self.amplitude) < 1):
            raise ValueError(f"top amplitude must be in (-1, 1), got {self.amplitude!r}")

    @property
    def name(self) -> str:
        if self.kind == "series":
            return f"series{self.order}"
        if self.kind == "jenike":
            return "jenike"
        return f"series{self.order}+{self.amplitude:g}sin{self.mode}psi"

    def describe(self) -> str:
        if self.kind == "series":
            return f"the expansion of order {self.order} (same closure) evaluated on the top curve"
        if self.kind == "jenike":
            return "Jenike's radial field of the bare hopper (in-plane sigma, psi) on the top curve"
        return (f"the expansion of order {self.order} with {self.amplitude:g} sin({self.mode} pi s) rad added to psi, "
                f"s = (theta - theta1)/(2 thetaW)")


#: The top data of the sensitivity study (W/R under each and its spread).
DEFAULT_TOPS = (TopDatum("series", 2), TopDatum("series", 1), TopDatum("series", 3), TopDatum("jenike"),
                TopDatum("perturbed", 2, 0.05, 1))


# ---------------------------------------------------------------------------
# Data fields: (σ, ψ) at points (r, θ)
# ---------------------------------------------------------------------------

def _in_plane(T):
    """(σ, ψ) of stress components T (4, m): σ = (T_rr + T_θθ)/2, τ cos 2ψ = −(T_rr − T_θθ)/2,
    τ sin 2ψ = −T_rθ."""
    sigma = 0.5 * (T[0] + T[2])
    psi = 0.5 * np.arctan2(-T[1], -0.5 * (T[0] - T[2]))
    return sigma, psi


class _SeriesDatum:
    #: Points of the table behind :meth:`scalar` (linear interpolation: relative error ~ 1e-7).
    TABLE = 2049

    def __init__(self, series: SeriesField, order: int, amplitude=0.0, mode=1):
        self.series, self.order, self.amplitude, self.mode = series, order, amplitude, mode
        self.theta_w = float(series.p[equations.THETA_W])
        th = np.linspace(-self.theta_w, self.theta_w, self.TABLE)
        self._th0, self._dth = th[0], th[1] - th[0]
        self._C = series._table(th).reshape(4, series.order + 1, th.size)[:, :order + 1, :]
        self._powers = np.arange(order + 1) + 1.0

    def scalar(self, r, theta):
        """(σ, ψ) at one point (floats): the table, linearly interpolated."""
        x = (theta - self._th0) / self._dth
        i = min(max(int(x), 0), self.TABLE - 2)
        w = x - i
        T = (self._C[:, :, i] * (1 - w) + self._C[:, :, i + 1] * w) @ (r ** self._powers)
        psi = 0.5 * math.atan2(-T[1], -0.5 * (T[0] - T[2]))
        if self.amplitude:
            psi += self.amplitude * math.sin(self.mode * math.pi * (theta + self.theta_w) / (2 * self.theta_w))
        return 0.5 * (T[0] + T[2]), psi

    def __call__(self, r, theta):
        sigma, psi = _in_plane(self.series.stress(r, theta, self.order))
        if self.amplitude:
            s = (np.asarray(theta) + self.theta_w) / (2 * self.theta_w)
            psi = psi + self.amplitude * np.sin(self.mode * math.pi * s)
        return sigma, psi


class _JenikeDatum:
    def __init__(self, jenike, a, theta_w):
        self.j, self.a, self.theta_w = jenike, a, theta_w

    def scalar(self, r, theta):
        s, p = self(np.array([r]), np.array([theta]))
        return float(s[0]), float(p[0])

    def __call__(self, r, theta):
        r, theta = np.atleast_1d(np.asarray(r, float)), np.atleast_1d(np.asarray(theta, float))
        x = self.a + r * np.sin(theta)
        z = r * np.cos(theta) + self.a / math.tan(self.theta_w)  # height above the hopper's apex
        R, Th = np.hypot(x, z), np.arctan2(x, z)
        t = self.j.stress_at(R, Th)
        b = theta - Th
        c, s = np.cos(b), np.sin(b)
        # rotate the in-plane tensor from (e_R, e_Θ) to (e_r, e_θ): e_r = c e_R + s e_Θ, e_θ = −s e_R + c e_Θ
        Trr = c * c * t[0] + 2 * c * s * t[1] + s * s * t[2]
        Ttt = s * s * t[0] - 2 * c * s * t[1] + c * c * t[2]
        Trt = -c * s * t[0] + (c * c - s * s) * t[1] + c * s * t[2]
        return _in_plane(np.vstack([Trr, Trt, Ttt, t[3]]))


@functools.lru_cache(maxsize=64)
def _series_cached(key):
    """The closure series of order K for (p, K, c_χ) (cached: data of several nets share it)."""
    p, K, c_chi = np.array(key[0]), key[1], key[2]
    return solve_series(p, K, c_chi, _order0_start(tuple(p)))


@functools.lru_cache(maxsize=64)
def _order0_start(p):
    """σ⁰(θ1) of the order-0 solution (the project's shooting reference; closure-independent)."""
    from hoppercas.methods import shooting

    delta, mu1, mu2, tw, a = p
    m = Material(math.degrees(delta), mu=mu2, insert_mu=mu1)
    h = Hopper(math.degrees(tw), a)
    from hoppercas.tasks.sizing import size_insert

    fast = size_insert(m, h, method="fast-only")  # its fields hold σ⁰(θ1) (about 1 ms once compiled)
    if fast.fields is not None and fast.fields.has("sigma0"):
        return float(fast.fields.states[fast.fields.state_names.index("sigma0"), 0])
    sol = shooting.solve_shooting(m, h, "order0")
    if not sol.success:
        raise _DatumError(sol.status, f"order-0 stresses: {sol.message}")
    return float(sol.states[0, 0])


@functools.lru_cache(maxsize=64)
def _jenike_cached(delta, mu, tw):
    from hoppercas.methods.net.jenike import solve_jenike

    return solve_jenike(delta, mu, tw)


class _DatumError(Exception):
    def __init__(self, status, message):
        super().__init__(message)
        self.status, self.message = status, message


def _datum(top: TopDatum, material, hopper, c_chi):
    """The datum's field (cached per datum, problem and closure)."""
    return _datum_cached(top, material, hopper, float(c_chi))


@functools.lru_cache(maxsize=128)
def _datum_cached(top: TopDatum, material, hopper, c_chi):
    p = parameter_vector(material, hopper)
    if top.kind == "jenike":
        j = _jenike_cached(float(p[0]), float(p[2]), float(p[3]))
        if j is None:
            raise _DatumError(Status.NO_SOLUTION, "Jenike's radial field does not exist for this hopper (half angle "
                                                  "above the mass-flow limit): no Jenike top datum")
        return _JenikeDatum(j, hopper.a, hopper.theta_w_rad)
    try:
        series = _series_cached((tuple(float(x) for x in p), top.order, float(c_chi)))
    except RuntimeError as exc:
        raise _DatumError(Status.NOT_CONVERGED, f"the series of order {top.order}: {exc}") from None
    return _SeriesDatum(series, top.order, top.amplitude if top.kind == "perturbed" else 0.0, top.mode)


# ---------------------------------------------------------------------------
# Slopes
# ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def _slopes_fn():
    rho, theta, u, P = ca.SX.sym("rho"), ca.SX.sym("theta"), ca.SX.sym("u", 2), ca.SX.sym("P", local.N_P)
    km, kp = local.coefficients(rho, theta, u, P)[:2]
    return ca.Function("net_slopes", [rho, theta, u, P], [ca.vertcat(km, kp)])


def _net_slopes(rho, theta, sigma, psi, P):
    """(κ₋, κ₊) of the full system at points (arrays)."""
    rho, theta = np.atleast_1d(rho), np.atleast_1d(theta)
    fn = equations.mapped(_slopes_fn(), rho.size)
    k = fn(rho[None, :], theta[None, :], np.vstack([sigma, psi]), P).full()
    return k[0], k[1]


def _slip_slopes(psi, delta):
    """(4.6): downstream −tan(ε + ψ), upstream tan(ε − ψ), ε = π/4 − δ/2."""
    eps = math.pi / 4 - delta / 2
    return -np.tan(eps + psi), np.tan(eps - psi)


# ---------------------------------------------------------------------------
# The field
# ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _buffered(name):
    """Buffered (low-overhead) numeric versions of the net's Functions."""
    if name == "slopes":
        return Buffered(compiled(_slopes_fn()))
    return Buffered(compiled(local.functions()[name]))


def _top_curve(datum, P, r_c, theta_w, N, refine=4):
    """Nodes (4, N+1) on the downstream characteristic from (r_c, θ1), with the top data on it.

    Data on a characteristic carry one free function: ψ is the datum's (corrected linearly in θ so that
    (2.12) holds exactly at both ends), σ is the datum's at (r_c, θ1) and follows along the curve from
    the − compatibility relation g₋·du + h₋ dθ = 0; the curve itself from dρ/dθ = κ₋.  Heun's method on
    ``refine`` N steps in θ.  The nodes are placed uniformly in μ = ∫ (κ₊ − κ₋) dθ along the curve, the
    spacing that makes the net of the planar radial field exactly self-similar (docs/fullfield.md).
    """
    coef = _buffered("coef")
    M = refine * N
    th = np.linspace(-theta_w, theta_w, M + 1)
    s_of = (th + theta_w) / (2 * theta_w)
    rho, sig, psi, gap = (np.empty(M + 1) for _ in range(4))
    G, H = np.empty((M, 2)), np.empty(M)
    rho[0] = math.log(r_c)

    def psi_at(rh, i):
        return datum.scalar(math.exp(rh), th[i])[1]

    w1 = float(_buffered("insert_psi")(rho[0], P)[0][0, 0])
    shift1 = w1 - psi_at(rho[0], 0)
    sig[0] = datum.scalar(r_c, th[0])[0]
    psi[0] = w1
    u = np.empty(2)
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
    shift2 = float(_buffered("hopper_psi")(rho[M], P)[0][0, 0]) - psi[M]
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
        M = th.size
        x = (theta - th[0]) / (th[1] - th[0])
        m = np.clip(np.floor(x).astype(int), 0, M - 2)
        w = x - m
        prof = g[:, :, m] * (1 - w) + g[:, :, m + 1] * w  # (3, rows, npts)
        rows = prof.shape[1]
        sigma = np.full(rho.shape, np.nan)
        psi = np.full(rho.shape, np.nan)
        for k in range(rho.size):
            col = prof[0, :, k]
            # rows descend: col decreasing; find j with col[j] >= ρ > col[j+1]
            j = int(np.searchsorted(-col, -rho[k], side="right")) - 1
            if j < 0:
                j = 0
            if j >= rows - 1:
                continue
            t = (col[j] - rho[k]) / (col[j] - col[j + 1])
            sigma[k] = (prof[1, j, k] * (1 - t) + prof[1, j + 1, k] * t) * math.exp(rho[k])
            psi[k] = prof[2, j, k] * (1 - t) + prof[2, j + 1, k] * t
        return sigma, psi

    def _below_top(self, rho, theta):
        top = self.net
        return rho <= np.interp(theta, top.theta[0], top.rho[0])

    def field(self, r, theta_deg):
        """(σ, ψ) at points (r, θ) ((m,) each; θ in degrees): the net below the top curve, the datum above it,
        NaN outside the net.  ψ in radians; σ in units ρ g a."""
        r = np.atleast_1d(np.asarray(r, dtype=float))
        theta = np.radians(np.atleast_1d(np.asarray(theta_deg, dtype=float)))
        return self._field_rad(np.log(r), theta)

    def _field_rad(self, rho, theta):
        rho, theta = np.atleast_1d(rho), np.atleast_1d(theta)
        below = self._below_top(rho, theta)
        sigma = np.full(rho.shape, np.nan)
        psi = np.full(rho.shape, np.nan)
        if np.any(below):
            sigma[below], psi[below] = self._net_at(rho[below], theta[below])
        if np.any(~below):
            s, p = self.datum(np.exp(rho[~below]), theta[~below])
            sigma[~below], psi[~below] = s, p
        return sigma, psi

    def _scalar(self, rho, theta):
        """(σ, ψ) at one point (floats; NaN outside the net): the fast path of :meth:`field` for tracing."""
        top = self.net
        if rho > np.interp(theta, top.theta[0], top.rho[0]):
            return self.datum.scalar(math.exp(rho), theta)
        th, g = self._grid
        x = (theta - th[0]) / (th[1] - th[0])
        m = min(max(int(x), 0), th.size - 2)
        w = x - m
        prof = g[:, :, m] * (1 - w) + g[:, :, m + 1] * w
        col = prof[0]
        j = max(int(np.searchsorted(-col, -rho, side="right")) - 1, 0)
        if j >= col.size - 1:
            return math.nan, math.nan
        t = (col[j] - rho) / (col[j] - col[j + 1])
        return ((prof[1, j] * (1 - t) + prof[1, j + 1] * t) * math.exp(rho),
                prof[2, j] * (1 - t) + prof[2, j + 1] * t)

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


def _net_parameters(material, hopper, c_chi):
    p = parameter_vector(material, hopper)
    return np.array([p[0], p[1], p[2], p[3], 1.0 / hopper.a, c_chi])


def _check_common(material, hopper, closure, r_c, N):
    require_problem(material, hopper)
    if closure not in CLOSURES:
        raise ValueError(f"closure must be one of {tuple(CLOSURES)}, got {closure!r}")
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or not 4 <= N <= 512:
        raise ValueError(f"N must be an integer in [4, 512], got {N!r}")
    if not (isinstance(r_c, (int, float)) and 0 < r_c < 1):
        raise ValueError(f"r_c (a fraction of r_top) must be in (0, 1), got {r_c!r}")
    why = material.wall_on_stress_singularity
    if why:
        raise _DatumError(Status.NO_SOLUTION, why)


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
        _check_common(material, hopper, closure, r_c, N)
        rc = r_c * hopper.r_top
        end = rc / 8 if r_end is None else float(r_end)
        if not 0 < end < rc:
            raise ValueError(f"r_end must be in (0, r_c), got {r_end!r}")
        datum = _datum(top, material, hopper, c_chi)
    except _DatumError as exc:
        return FullField(status=exc.status, message=exc.message, r_c=r_c * hopper.r_top, r_end=math.nan,
                         solve_time_s=time.perf_counter() - t0, **common)
    P = _net_parameters(material, hopper, c_chi)
    curve = _top_curve(datum, P, rc, hopper.theta_w_rad, N)
    net = march(curve, P, math.log(end))
    status = Status.OK if net.ok else Status.NOT_CONVERGED
    message = (f"marched {net.rows - 1} rows from the top curve at r_c = {rc:.4g} to r = {net.r[-1, 0]:.4g} "
               f"on the insert wall" if net.ok else net.message)
    dt = time.perf_counter() - t0
    attempt = Attempt(method="net", settings=f"Massau(N={N}, closure={closure}, top={top.name}, r_c={r_c:g} r_top)",
                      status=status, reason=message, time_s=dt)
    return FullField(status=status, message=message, r_c=rc, r_end=end, net=net, attempts=(attempt,),
                     solve_time_s=dt, datum=datum, **common)


# ---------------------------------------------------------------------------
# Johanson's criterion on the field
# ---------------------------------------------------------------------------

def _trace(ff: FullField, rho0, theta_from, theta_to, family, kind, steps):
    """(ρ at θ_to, net share) of the curve of ``family`` ("down"/"up") from (ρ0, θ_from): RK4 in θ (ρ NaN
    if the curve leaves the field); the share is the fraction of steps starting below the top curve."""
    P = ff.net.P
    delta = float(P[local.DELTA])
    idx = 0 if family == "down" else 1
    slopes = _buffered("slopes")
    u = np.empty(2)

    eps = math.pi / 4 - delta / 2

    def slope(rh, th):
        s, p = ff._scalar(rh, th)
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


def _johanson(ff: FullField, kind: str):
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


@dataclass(frozen=True)
class FullSizingByDatum:
    """Johanson's criterion on the full field under one top datum, on N and 2N intervals.

    Attributes
    ----------
    top : TopDatum
    status : Status
    message : str
    r_star, r_wall, W_over_R : dict
        Definition ("net" | "slip") → value on 2N (None where undefined).
    W_over_R_coarse : dict
        Definition → W/R on N intervals.
    grid_error : dict
        Definition → |W/R(2N) − W/R(N)| / 3 (second-order Richardson estimate of the 2N error).
    net_share : dict
        Definition → fraction of Johanson's two curves (in θ) that runs through the net (the rest runs
        through the datum above the top curve): 0 means W/R is the datum's own.
    r_c : float
        r_c / r_top of the top curve.
    """

    top: TopDatum
    status: Status
    message: str
    r_star: dict = field(default_factory=dict)
    r_wall: dict = field(default_factory=dict)
    W_over_R: dict = field(default_factory=dict)
    W_over_R_coarse: dict = field(default_factory=dict)
    grid_error: dict = field(default_factory=dict)
    net_share: dict = field(default_factory=dict)
    r_c: float = math.nan

    def as_dict(self) -> dict:
        return {"top": self.top.name, "top_description": self.top.describe(), "status": int(self.status),
                "status_name": self.status.name, "message": self.message, "r_star": self.r_star,
                "r_wall": self.r_wall, "W_over_R": self.W_over_R, "W_over_R_coarse": self.W_over_R_coarse,
                "grid_error": self.grid_error, "net_share": self.net_share, "r_c": self.r_c}


@dataclass(frozen=True)
class FullSizing(StatusResult):
    """Insert size by Johanson's criterion on the full field (order "full"), under several top data.

    Attributes
    ----------
    order : str
        "full".
    status : Status
        OK where the reference datum (the first of ``by_datum``) gave a W/R by both definitions.
    message : str
    material, hopper : Material, Hopper
    closure : str
    r_c : float
        r_c / r_top of the top curves.
    N : int
        The coarse net; answers are on 2N.
    by_datum : tuple of FullSizingByDatum
    characteristics : str
        "slip" (the definition of r_star ... W_over_R below; the paper's (4.6)); "net" values are in
        ``by_datum`` and ``W_over_R_net``.
    r_star, r_wall, R, W, W_over_R : float or None
        Under the reference datum, slip lines (4.6), on 2N.
    W_over_R_net : float or None
        The same with the full system's characteristics.
    grid_error : float or None
        Of W_over_R.
    spread_percent : float or None
        Half the range of W/R (slip) over the data that gave one, in percent of their mean.
    spread_percent_series : float or None
        The same over the series data alone (series and perturbed series, without Jenike's field).
    verdict : str
        "determined by the model to ±p %" or "depends on the flow above the insert".
    exponents : dict
        "smooth" / "oscillating" → λ of the size of a small top perturbation of ψ (1e-4 sin(m π s), m = 1
        and m = N/2), ∝ (r / r_c)^λ, measured on the 2N net below 0.7 r_c (λ < 0: it grows going down).
    answered_by : str
    attempts : tuple of Attempt
    solve_time_s : float
    """

    order: str
    status: Status
    message: str
    material: Material
    hopper: Hopper
    closure: str
    r_c: float
    N: int
    by_datum: tuple = ()
    characteristics: str = "slip"
    r_star: float | None = None
    r_wall: float | None = None
    W_over_R: float | None = None
    W_over_R_net: float | None = None
    grid_error: float | None = None
    spread_percent: float | None = None
    spread_percent_series: float | None = None
    verdict: str = ""
    exponents: dict = field(default_factory=dict)
    answered_by: str = "net"
    attempts: tuple = ()
    solve_time_s: float = math.nan

    @property
    def R(self):
        return None if self.r_star is None else equations.insert_geometry(self.r_star, self.hopper.theta_w_rad,
                                                                          self.hopper.a)[0]

    @property
    def W(self):
        return None if self.r_star is None else equations.insert_geometry(self.r_star, self.hopper.theta_w_rad,
                                                                          self.hopper.a)[1]

    def as_dict(self) -> dict:
        return {"order": self.order, "status": int(self.status), "status_name": self.status.name,
                "success": self.success, "message": self.message, "closure": self.closure, "r_c": self.r_c,
                "N": self.N, "N_fine": 2 * self.N, "characteristics": self.characteristics, "r_star": self.r_star,
                "r_wall": self.r_wall, "R": self.R, "W": self.W, "W_over_R": self.W_over_R,
                "W_over_R_net": self.W_over_R_net, "grid_error": self.grid_error,
                "spread_percent": self.spread_percent, "spread_percent_series": self.spread_percent_series,
                "verdict": self.verdict, "exponents": self.exponents,
                "by_top": [d.as_dict() for d in self.by_datum], "answered_by": self.answered_by,
                "attempts": [a.as_dict() for a in self.attempts], "solve_time_s": self.solve_time_s}


def _W_over_R(r_star, hopper):
    if r_star is None:
        return None
    R, W, WR = equations.insert_geometry(r_star, hopper.theta_w_rad, hopper.a)
    return float(WR) if R > 0 and r_star > 0 else None


def _size_one(material, hopper, top, closure, r_c, N, refine=True):
    """FullSizingByDatum for one datum (nets on N and 2N; on N alone without ``refine``)."""
    results = {}
    grids = (N, 2 * N) if refine else (N,)
    for n in grids:
        ff = solve_full(material, hopper, top=top, closure=closure, r_c=r_c, N=n, r_end=r_c * hopper.r_top / 4)
        if ff.net is None:
            return FullSizingByDatum(top=top, status=ff.status, message=ff.message, r_c=r_c)
        out = {}
        for kind in ("net", "slip"):
            r_star, r_wall, share = _johanson(ff, kind)
            # the upstream curve may end below the net: march deeper once
            if r_star is None and r_wall is not None and ff.net.ok:
                ff = solve_full(material, hopper, top=top, closure=closure, r_c=r_c, N=n,
                                r_end=r_c * hopper.r_top / 40)
                r_star, r_wall, share = _johanson(ff, kind)
            out[kind] = (r_star, r_wall, share)
        results[n] = (ff, out)
    ff, fine = results[grids[-1]]
    coarse = results[N][1] if refine else None
    r_star = {k: fine[k][0] for k in fine}
    r_wall = {k: fine[k][1] for k in fine}
    share = {k: fine[k][2] for k in fine}
    WR = {k: _W_over_R(fine[k][0], hopper) for k in fine}
    WRc = {k: _W_over_R(coarse[k][0], hopper) for k in coarse} if refine else {}
    err = {k: (abs(WR[k] - WRc[k]) / 3 if WR[k] is not None and WRc.get(k) is not None else None) for k in WR}
    if all(v is not None for v in WR.values()):
        status, message = Status.OK, "both definitions reached the insert wall"
    else:
        status = Status.BREAKDOWN
        message = "; ".join(f"{k}: the {'downstream' if r_wall[k] is None else 'upstream'} curve left the field"
                            for k in WR if WR[k] is None)
        if not ff.net.ok:
            message += f" (net: {ff.net.message})"
    return FullSizingByDatum(top=top, status=status, message=message, r_star=r_star, r_wall=r_wall, W_over_R=WR,
                             W_over_R_coarse=WRc, grid_error=err, net_share=share, r_c=r_c)


def mode_exponent(base: FullField, perturbed: FullField, *, below: float = 0.7) -> float | None:
    """λ in |Δ| ∝ r^λ for the difference of two nets (a small top perturbation): the least-squares slope
    of ln max_i (|Δψ|, |Δσ/σ|) per row against ln r, over the rows with r ≤ ``below`` r_c (the first rows
    carry the perturbation's own shape).  λ < 0: the perturbation grows on the way down."""
    a, b = base.net, perturbed.net
    rows = min(a.rows, b.rows)
    d = np.maximum(np.max(np.abs(b.psi[:rows] - a.psi[:rows]), axis=1),
                   np.max(np.abs(b.sigma[:rows] / a.sigma[:rows] - 1), axis=1))
    r = a.r[:rows, 0] / a.r[0, 0]
    ok = (d > 0) & (r <= below)
    if ok.sum() < 4:
        return None
    return float(np.polyfit(np.log(r[ok]), np.log(d[ok]), 1)[0])


def size_full(material: Material, hopper: Hopper, *, tops=DEFAULT_TOPS, closure: str = "curvature",
              r_c="auto", N: int = DEFAULT_N, exponents: bool = True, refine: bool = True) -> FullSizing:
    """Johanson's criterion on the full field under each top datum, its spread and a verdict.

    Parameters
    ----------
    material, hopper : Material, Hopper
    tops : sequence of TopDatum
        The first is the reference (the result's r_star, W_over_R).
    closure : {"curvature", "mean"}
    r_c : float or "auto"
        Start of the top curves, fraction of r_top, in (0, 1).  "auto": the first of :data:`RC_LADDER`
        (from 0.9 down) for which the reference datum's nets give W/R by both definitions: the largest
        share of Johanson's construction in the net (near the apex the nets of series data fold, §6 of
        docs/fullfield.md).
    N : int
        The coarse net (answers on 2N, grid estimate from N).
    exponents : bool
        Also measure the growth of a smooth and an oscillating top perturbation (two more nets).
    refine : bool
        False: the net of N intervals alone (no grid estimate; the fast sizing).

    Returns
    -------
    FullSizing
    """
    t0 = time.perf_counter()
    tops = tuple(tops)
    if not tops or not all(isinstance(t, TopDatum) for t in tops):
        raise ValueError("tops must be a non-empty sequence of TopDatum")
    ladder = RC_LADDER if isinstance(r_c, str) and r_c == "auto" else None
    if ladder is None and (isinstance(r_c, str) or isinstance(r_c, bool)):
        raise ValueError(f"r_c must be a fraction of r_top in (0, 1) or 'auto', got {r_c!r}")
    base = dict(order="full", material=material, hopper=hopper, closure=closure, N=N)
    try:
        _check_common(material, hopper, closure, ladder[-1] if ladder else r_c, N)
    except _DatumError as exc:
        return FullSizing(status=exc.status, message=exc.message, r_c=math.nan, **base)
    tried = []

    def down_from(t, rungs):
        """The datum's sizing at the first rung where it gives W/R by both definitions (or the last)."""
        for rc in rungs:
            b = _size_one(material, hopper, t, closure, rc, N, refine)
            if b.status in (Status.OK, Status.NO_SOLUTION):
                return b
            if t is tops[0]:
                tried.append(f"{rc:g}: {b.message}")
        return b

    rungs = ladder or (r_c,)
    ref = down_from(tops[0], rungs)
    r_c = ref.r_c
    rest = rungs[rungs.index(r_c):]
    by = (ref,) + tuple(down_from(t, rest) for t in tops[1:])
    base["r_c"] = r_c
    def spread_of(data):
        values = [d.W_over_R["slip"] for d in data if d.status is Status.OK]
        if len(values) < 2:
            return None
        return 100 * (max(values) - min(values)) / 2 / (sum(values) / len(values))

    spread = spread_of(by)
    spread_series = spread_of([d for d in by if d.top.kind != "jenike"])
    if spread is None:
        verdict = "undetermined: fewer than two top data gave a W/R"
    elif spread <= VERDICT_PERCENT:
        verdict = f"determined by the model to +-{spread:.2g} %"
    else:
        verdict = f"depends on the flow above the insert (W/R spread +-{spread:.2g} % over the top data)"
    lam = {}
    if exponents and ref.status is Status.OK:
        t_ref = ref.top if ref.top.kind != "jenike" else TopDatum("series", 2)
        deep = r_c * hopper.r_top / 10
        f0 = solve_full(material, hopper, top=TopDatum("series", t_ref.order), closure=closure, r_c=r_c, N=2 * N,
                        r_end=deep)
        for name, mode in (("smooth", 1), ("oscillating", max(2, N // 2))):
            f1 = solve_full(material, hopper, top=TopDatum("perturbed", t_ref.order, 1e-4, mode), closure=closure,
                            r_c=r_c, N=2 * N, r_end=deep)
            lam[name] = mode_exponent(f0, f1) if f0.net is not None and f1.net is not None else None
    status = ref.status
    message = ref.message if status is Status.OK else f"reference top datum {ref.top.name}: {ref.message}"
    if ladder and tried:
        message += f" at r_c = {r_c:g} r_top (larger r_c: " + "; ".join(t.split(" (net:")[0] for t in tried) + ")"
    dt = time.perf_counter() - t0
    attempt = Attempt(method="net", settings=f"Massau(N={N}{f' and {2 * N}' if refine else ''}, closure={closure}, "
                                                      f"r_c={r_c:g} r_top)",
                      status=status, reason=message, time_s=dt)
    return FullSizing(status=status, message=message, by_datum=by, r_star=ref.r_star.get("slip"),
                      r_wall=ref.r_wall.get("slip"), W_over_R=ref.W_over_R.get("slip"),
                      W_over_R_net=ref.W_over_R.get("net"), grid_error=ref.grid_error.get("slip"),
                      spread_percent=spread, spread_percent_series=spread_series, verdict=verdict, exponents=lam, attempts=(attempt,), solve_time_s=dt,
                      **base)


class _DatumOnly:
    """The tracer's view of a datum alone (no net): Johanson's curves through the truncated series."""

    def __init__(self, datum, hopper, P, N):
        self.datum, self.hopper = datum, hopper
        self.net = Net(N=N, theta=np.zeros((1, 1)), rho=np.zeros((1, 1)), sigma=np.zeros((1, 1)),
                       psi=np.zeros((1, 1)), P=P)

    def _field_rad(self, rho, theta):
        return self.datum(np.exp(rho), theta)

    def _scalar(self, rho, theta):
        return self.datum.scalar(math.exp(rho), theta)


def series_W_over_R(material: Material, hopper: Hopper, order: int, *, closure: str = "curvature",
                    characteristics: str = "slip", steps: int = 64) -> float | None:
    """W/R of the truncated closure series of ``order`` (Johanson's curves through it alone): the
    series' own answer under the same closure as the full field.  ``characteristics``: "slip" (4.6) or
    "net" (the full system's characteristics evaluated on the truncated stress).  None where undefined."""
    require_problem(material, hopper)
    if closure not in CLOSURES:
        raise ValueError(f"closure must be one of {tuple(CLOSURES)}, got {closure!r}")
    if characteristics not in ("slip", "net"):
        raise ValueError(f"characteristics must be 'slip' or 'net', got {characteristics!r}")
    datum = _datum(TopDatum("series", order), material, hopper, CLOSURES[closure])
    view = _DatumOnly(datum, hopper, _net_parameters(material, hopper, CLOSURES[closure]), steps)
    r_star = _johanson(view, characteristics)[0]
    return _W_over_R(r_star, hopper)
