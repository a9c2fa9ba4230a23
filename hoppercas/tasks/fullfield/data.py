"""The data on the top curve: :class:`TopDatum` (an explicit, named choice) and the datum's field.

A datum is a field (σ, ψ) at points (r, θ): the closure series of order K (:mod:`hoppercas.methods.net.series`,
the expansion derived under the net's closure), Jenike's radial field of the bare hopper
(:mod:`hoppercas.methods.net.jenike`), or the series with a stated perturbation of ψ.  docs/fullfield.md §4.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from hoppercas.methods.net.series import SeriesField, solve_series
from hoppercas.model import equations
from hoppercas.model.parameters import Hopper, Material, parameter_vector
from hoppercas.status import Status

__all__ = ["TopDatum", "DEFAULT_TOPS", "CLOSURES", "MAX_ORDER", "DatumError", "datum", "in_plane", "SeriesDatum",
           "JenikeDatum"]

#: Highest series order of a top datum (the closure series is derived to any order; each new order costs a
#: derivation and, once per machine, the compilation of its sweep).
MAX_ORDER = 12
#: Closure name → c_χ in χ = c_χ r sin θ / a (T_φφ − p = χ (T_θθ − p)).
CLOSURES = {"curvature": 1.0, "mean": 0.0}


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
        if isinstance(self.order, bool) or not isinstance(self.order, int) or not 0 <= self.order <= MAX_ORDER:
            raise ValueError(f"top order must be an integer in [0, {MAX_ORDER}], got {self.order!r}")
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


class DatumError(Exception):
    """A top datum that does not exist for the problem (``status``, ``message``)."""

    def __init__(self, status, message):
        super().__init__(message)
        self.status, self.message = status, message


def in_plane(T):
    """(σ, ψ) of stress components T (4, m): σ = (T_rr + T_θθ)/2, τ cos 2ψ = −(T_rr − T_θθ)/2,
    τ sin 2ψ = −T_rθ."""
    sigma = 0.5 * (T[0] + T[2])
    psi = 0.5 * np.arctan2(-T[1], -0.5 * (T[0] - T[2]))
    return sigma, psi


class SeriesDatum:
    """The closure series of ``order`` (plus ``amplitude`` sin(``mode`` π s) on ψ) as a field."""

    #: Points of the table behind :meth:`scalar` (linear interpolation: relative error ~ 1e-7).
    TABLE = 2049

    def __init__(self, series: SeriesField, order: int, amplitude=0.0, mode=1):
        self.series, self.order, self.amplitude, self.mode = series, order, amplitude, mode
        self.theta_w = float(series.p[equations.THETA_W])
        th = np.linspace(-self.theta_w, self.theta_w, self.TABLE)
        self._th0, self._dth = th[0], th[1] - th[0]
        self._C = series.table(th).reshape(4, series.order + 1, th.size)[:, :order + 1, :]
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

    def polynomial_at(self, theta, powers):
        """At each θ of ``theta`` ((m,)), the coefficients of T_rr, T_rθ, T_θθ in r^1 … r^powers ((3, powers,
        m); zero above the order) and the additive ψ perturbation ((m,)), by :meth:`scalar`'s table."""
        x = (theta - self._th0) / self._dth
        i = np.clip(x.astype(int), 0, self.TABLE - 2)
        w = x - i
        C = np.zeros((3, powers, theta.size))
        C[:, :self.order + 1] = self._C[:3, :, i] * (1 - w) + self._C[:3, :, i + 1] * w
        add = (self.amplitude * np.sin(self.mode * math.pi * (theta + self.theta_w) / (2 * self.theta_w))
               if self.amplitude else np.zeros(theta.size))
        return C, add

    def points(self, r, theta):
        """(σ, ψ) at points ((m,) arrays): :meth:`scalar` vectorised (the same table and arithmetic)."""
        x = (theta - self._th0) / self._dth
        i = np.clip(x.astype(int), 0, self.TABLE - 2)
        w = x - i
        powers = r[None, :] ** self._powers[:, None]  # (K+1, m)
        T = np.einsum("ikm,km->im", self._C[:, :, i] * (1 - w) + self._C[:, :, i + 1] * w, powers)
        psi = 0.5 * np.arctan2(-T[1], -0.5 * (T[0] - T[2]))
        if self.amplitude:
            psi = psi + self.amplitude * np.sin(self.mode * math.pi * (theta + self.theta_w) / (2 * self.theta_w))
        return 0.5 * (T[0] + T[2]), psi

    def __call__(self, r, theta):
        sigma, psi = in_plane(self.series.stress(r, theta, self.order))
        if self.amplitude:
            s = (np.asarray(theta) + self.theta_w) / (2 * self.theta_w)
            psi = psi + self.amplitude * np.sin(self.mode * math.pi * s)
        return sigma, psi


class JenikeDatum:
    """Jenike's radial field of the bare hopper, its in-plane (σ, ψ) in the gap's frame."""

    def __init__(self, jenike, a, theta_w):
        self.j, self.a, self.theta_w = jenike, a, theta_w

    def scalar(self, r, theta):
        s, p = self(np.array([r]), np.array([theta]))
        return float(s[0]), float(p[0])

    def points(self, r, theta):
        return self(r, theta)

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
        return in_plane(np.vstack([Trr, Trt, Ttt, t[3]]))


@functools.lru_cache(maxsize=64)
def _series_cached(key):
    """The closure series of order K for (p, K, c_χ) (cached: data of several nets share it)."""
    p, K, c_chi = np.array(key[0]), key[1], key[2]
    return solve_series(p, K, c_chi, _order0_start(tuple(p)))


@functools.lru_cache(maxsize=64)
def _order0_start(p):
    """σ⁰(θ1) of the order-0 solution (the project's shooting reference; closure-independent)."""
    from hoppercas.methods import shooting
    from hoppercas.tasks.sizing import size_insert

    delta, mu1, mu2, tw, a = p
    m = Material(math.degrees(delta), mu=mu2, insert_mu=mu1)
    h = Hopper(math.degrees(tw), a)
    fast = size_insert(m, h, method="fast-only")  # its fields hold σ⁰(θ1) (one compiled call)
    if fast.fields is not None and fast.fields.has("sigma0"):
        return float(fast.fields.states[fast.fields.state_names.index("sigma0"), 0])
    sol = shooting.solve_shooting(m, h, "order0")
    if not sol.success:
        raise DatumError(sol.status, f"order-0 stresses: {sol.message}")
    return float(sol.states[0, 0])


@functools.lru_cache(maxsize=64)
def _jenike_cached(delta, mu, tw):
    from hoppercas.methods.net.jenike import solve_jenike

    return solve_jenike(delta, mu, tw)


def datum(top: TopDatum, material, hopper, c_chi):
    """The datum's field (cached per datum, problem and closure).  Raises :class:`DatumError` where it
    does not exist."""
    return _datum_cached(top, material, hopper, float(c_chi))


@functools.lru_cache(maxsize=128)
def _datum_cached(top: TopDatum, material, hopper, c_chi):
    p = parameter_vector(material, hopper)
    if top.kind == "jenike":
        j = _jenike_cached(float(p[0]), float(p[2]), float(p[3]))
        if j is None:
            raise DatumError(Status.NO_SOLUTION, "Jenike's radial field does not exist for this hopper (half angle "
                                                 "above the mass-flow limit): no Jenike top datum")
        return JenikeDatum(j, hopper.a, hopper.theta_w_rad)
    try:
        series = _series_cached((tuple(float(x) for x in p), top.order, float(c_chi)))
    except RuntimeError as exc:
        raise DatumError(Status.NOT_CONVERGED, f"the series of order {top.order}: {exc}") from None
    return SeriesDatum(series, top.order, top.amplitude if top.kind == "perturbed" else 0.0, top.mode)
