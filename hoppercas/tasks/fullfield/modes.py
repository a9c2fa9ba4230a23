"""The homogeneous modes of the march: the linearised net from the top data down, its row map and its SVD.

A small change of the data on the top curve changes the net below it; to first order the change is a
linear map of the top data, the *propagator* P(r) from the top curve to the row whose insert-wall node is
at r.  It is measured here by central finite differences of whole nets (the march is a Python loop of
compiled rows with SciPy's spline on the top curve, not one CasADi Function of the top data):

* the top data vector: the coefficients c_m of ``√2 sin(m π s)`` (m = 1 … K, unit L2 norm in
  s = (θ − θ1)/(2θW)) added to ψ on the top curve, and ε, the relative change of σ at (r_c, θ1) (data on a
  characteristic carry one free function and one constant: σ follows along the curve from the −
  compatibility relation); K = :data:`MODE_COUNT` (fewer on coarse nets, :func:`mode_count`);
* the row's change, *Eulerian*: at the base net's nodes, δu_E = δu − u_θ δθ − u_ρ δρ (δ of a node of the
  same index; u = (σ/r, ψ); u_θ, u_ρ of the base net from the cubic spline along each row and a three-row
  difference across the rows at fixed θ), as (δσ/σ, δψ) weighted by the square roots of the trapezoid
  weights in s, so that the Euclidean norm of a row is its L2 norm over the gap;
* the step: :data:`FD_STEP` (radians for c_m, relative for ε), central differences.

From P the exponents, with the convention: a perturbation's size ∝ (r/r_c)^λ, so λ < 0 grows on the way
down and λ > 0 decays:

* ``eigen``: the eigenvalues μ of the row map restricted to the propagated data between the window's two
  rows, B = P(r_hi)⁺ P(r_lo) (least squares, (K+1) × (K+1)), λ = ln μ / ln(r_lo / r_hi): the exponents of the
  homogeneous modes those data excite (on a self-similar net whose data excite K + 1 modes, exactly the
  exponents of the modes r^λ φ(θ) of the linearised equations, otherwise the restricted map's eigenvalues;
  complex where the modes oscillate in ln r, the imaginary part only modulo 2π / ln(r_hi/r_lo));
  ``growth`` = min Re λ, ``decay`` = max Re λ;
* ``svd``: the least-squares slopes of ln s_i against ln(r/r_c) over the window's rows, s_1 ≥ s_2 ≥ … the
  singular values of P(r): the amplification of the most and least amplified of these top perturbations.

docs/fullfield.md §9 derives, checks (the planar limit against the linearised equations' own modes) and
measures it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hoppercas.methods.net.march import march
from hoppercas.status import Status, StatusResult
from hoppercas.tasks.fullfield.data import CLOSURES, DatumError, TopDatum, datum
from hoppercas.tasks.fullfield.field import check_common, net_parameters, top_curve

__all__ = ["ModeExponents", "ModeExponentEstimate", "propagator", "mode_exponents", "measure_modes",
           "estimate_modes", "mode_count", "MODE_COUNT", "FD_STEP", "WINDOWS"]

#: ψ modes sin(m π s), m = 1 … MODE_COUNT, in the top data vector (with the σ level: MODE_COUNT + 1 data).
MODE_COUNT = 6
#: Central finite-difference step of the top data (radians for ψ, relative for σ).
FD_STEP = 1e-5
#: The windows (r_hi, r_lo) / r_c of the exponents, top first (the headline is the first).
WINDOWS = ((0.9, 0.6), (0.6, 0.4))


def mode_count(N: int) -> int:
    """K, the ψ modes used on a net of N intervals: min(:data:`MODE_COUNT`, N/2 − 2), at least 1 (N = 16: 6,
    the highest mode's half wave over N/K ≈ 2.7 intervals)."""
    return max(1, min(MODE_COUNT, N // 2 - 2))


class _Perturbed:
    """A datum with ``√2 Σ c_m sin(m π s)`` added to ψ and σ scaled by (1 + ε) (the σ level at (r_c, θ1) is
    the only σ the top curve reads off the datum)."""

    def __init__(self, base, theta_w, coef, eps):
        self.base, self.theta_w, self.coef, self.eps = base, theta_w, np.asarray(coef, dtype=float), float(eps)
        if hasattr(base, "polynomial_at"):  # a series datum: the top curve's compiled steps
            self.order = base.order
            self.polynomial_at = self._polynomial_at

    def _dpsi(self, theta):
        s = (np.atleast_1d(np.asarray(theta, dtype=float)) + self.theta_w) / (2 * self.theta_w)
        m = np.arange(1, self.coef.size + 1)
        return math.sqrt(2) * (self.coef[:, None] * np.sin(math.pi * m[:, None] * s[None, :])).sum(axis=0)

    def scalar(self, r, theta):
        sigma, psi = self.base.scalar(r, theta)
        return sigma * (1 + self.eps), psi + float(self._dpsi(theta)[0])

    def _polynomial_at(self, theta, powers):
        C, add = self.base.polynomial_at(theta, powers)
        return C, add + self._dpsi(theta)


def _gradients(net):
    """(u_θ, u_ρ) (2, 2, rows, N+1) of the base net at its nodes, u = (σ/r, ψ), rows 1 … rows − 2 (NaN on the
    first and last rows): the derivative along each row from its cubic spline in θ, and the derivative at
    fixed θ from the three rows j − 1, j, j + 1 evaluated at the node's θ (quadratic through them)."""
    from scipy.interpolate import CubicSpline

    R, n = net.rows, net.N + 1
    vals = np.stack([net.rho, net.sigma / net.r, net.psi])  # (3, R, n)
    splines = [CubicSpline(net.theta[j], vals[:, j], axis=1) for j in range(R)]
    grad = np.full((2, 2, R, n), np.nan)
    for j in range(1, R - 1):
        th = net.theta[j]
        along = splines[j](th, 1)  # d/dθ along the row: (ρ, σ/r, ψ)
        at = [splines[k](np.clip(th, net.theta[k][0], net.theta[k][-1])) for k in (j - 1, j, j + 1)]
        x0, x1, x2 = at[0][0], at[1][0], at[2][0]
        h0, h1 = x1 - x0, x2 - x1
        c0, c1, c2 = -h1 / (h0 * (h0 + h1)), (h1 - h0) / (h0 * h1), h0 / (h1 * (h0 + h1))
        u_rho = np.array([c0 * at[0][q] + c1 * at[1][q] + c2 * at[2][q] for q in (1, 2)])
        grad[1, :, j] = u_rho
        grad[0, :, j] = along[1:] - along[0] * u_rho
    return grad


def _eulerian(net, plus, minus, grad, step, rows):
    """(rows, 2(N+1)): the weighted Eulerian change per unit top datum of rows 0 … rows − 1 (NaN on row 0)."""
    def stack(n):
        return np.stack([n.theta[:rows], n.rho[:rows], n.sigma[:rows], n.psi[:rows]])

    d_th, d_rho, d_sig, d_psi = (stack(plus) - stack(minus)) / (2 * step)
    r = net.r[:rows]
    s = net.sigma[:rows] / r
    d_s = d_sig / r - s * d_rho  # the node's change of σ/r
    g = grad[:, :, :rows]
    e_s = (d_s - g[0, 0] * d_th - g[1, 0] * d_rho) / s
    e_psi = d_psi - g[0, 1] * d_th - g[1, 1] * d_rho
    return np.concatenate([e_s, e_psi], axis=1)


def _weights(theta, theta_w):
    w = np.zeros_like(theta)
    d = np.diff(theta, axis=-1)
    w[..., :-1] += d / 2
    w[..., 1:] += d / 2
    return np.sqrt(w / (2 * theta_w))


def propagator(data, P, r_c, theta_w, N, *, modes=None, step=FD_STEP, r_stop=None):
    """The linearised march from the top data to the rows, by central differences.

    Parameters
    ----------
    data : datum
        The top datum's field (``scalar``, optionally ``polynomial_at``: :mod:`hoppercas.tasks.fullfield.data`).
    P : (6,) ndarray
        The net's parameter vector (:func:`~hoppercas.tasks.fullfield.field.net_parameters`).
    r_c, theta_w : float
        Start of the top curve on the insert wall (units of a), the half angle (radians).
    N : int
    modes : int, optional
        K, the ψ modes (default :func:`mode_count` (N)).
    step : float
    r_stop : float, optional
        March until the insert-wall node is below this r (default 0.35 r_c).

    Returns
    -------
    (net, r, X)
        The base net; r (rows,) the rows' insert-wall r / r_c; X (rows, 2(N+1), K+1) the weighted Eulerian
        change of each row ((δσ/σ at the N+1 nodes, then δψ) × √(trapezoid weight in s)) per unit of each
        datum (c_1 … c_K, then ε); NaN on the first and last rows.  Rows below the first row where any of
        the nets stopped are dropped.
    """
    K = mode_count(N) if modes is None else int(modes)
    rho_stop = math.log(0.35 * r_c if r_stop is None else r_stop)

    def net_of(coef, eps):
        return march(top_curve(_Perturbed(data, theta_w, coef, eps), P, r_c, theta_w, N), P, rho_stop)

    base = net_of(np.zeros(K), 0.0)
    pairs = []
    for k in range(K + 1):
        coef, eps = np.zeros(K), 0.0
        if k < K:
            coef[k] = step
        else:
            eps = step
        pairs.append((net_of(coef, eps), net_of(-coef, -eps)))
    rows = min([base.rows] + [n.rows for pair in pairs for n in pair])
    grad = _gradients(base)
    X = np.stack([_eulerian(base, a, b, grad, step, rows) for a, b in pairs], axis=-1)
    X *= np.concatenate([_weights(base.theta[:rows], theta_w)] * 2, axis=1)[:, :, None]
    X[rows - 1] = np.nan  # no row below it for the difference across the rows
    return base, base.r[:rows, 0] / r_c, X


def _row_near(r, target):
    """The measured row nearest to ``target`` (r / r_c) in ln r, or None where ``target`` is outside the
    measured rows by more than half a row."""
    ok = np.flatnonzero(np.isfinite(r))
    if ok.size < 2:
        return None
    lr = np.log(r[ok])
    j = int(np.argmin(np.abs(lr - math.log(target))))
    half = 0.5 * np.max(-np.diff(lr))
    return int(ok[j]) if lr[-1] - half <= math.log(target) <= lr[0] + half else None


def _window_exponents(r, X, window):
    """(eigen exponents (sorted by real part), SVD slopes) over one window, or (None, None) outside the net."""
    rr = np.where(np.isfinite(X[:, 0, 0]), r, np.nan)
    j1, j2 = _row_near(rr, window[0]), _row_near(rr, window[1])
    if j1 is None or j2 is None or j2 <= j1:
        return None, None
    B = np.linalg.lstsq(X[j1], X[j2], rcond=None)[0]
    lam = np.log(np.linalg.eigvals(B).astype(complex)) / math.log(r[j2] / r[j1])
    lam = lam[np.lexsort((lam.imag, lam.real))]
    js = np.arange(j1, j2 + 1)
    s = np.array([np.linalg.svd(X[j], compute_uv=False) for j in js])
    slopes = np.polyfit(np.log(r[js]), np.log(s), 1)[0]
    return tuple(complex(z) for z in lam), tuple(float(x) for x in slopes)


@dataclass(frozen=True)
class ModeExponents(StatusResult):
    """The homogeneous modes' exponents measured on one net (perturbation size ∝ (r/r_c)^λ: λ < 0 grows on
    the way down).

    Attributes
    ----------
    status : Status
        OK where the first window's exponents were measured.
    message : str
    N : int
    modes : int
        K: the top data are the ψ modes √2 sin(m π s), m = 1 … K, and the σ level (K + 1 data).
    step : float
        The central finite-difference step.
    windows : tuple of (float, float)
        (r_hi, r_lo) / r_c of each window (the rows nearest to them are used).
    eigen : tuple of (tuple of complex or None)
        Per window, the K + 1 exponents of the row map between the window's rows restricted to the
        propagated data, sorted by real part (imaginary parts modulo 2π / ln(r_hi / r_lo)).
    svd : tuple of (tuple of float or None)
        Per window, the K + 1 least-squares slopes of ln s_i (the singular values of the propagator from the
        top curve, largest first) against ln(r / r_c) over the window's rows.
    growth, decay : tuple of (float or None)
        Per window, min and max Re of ``eigen``: the leading growing and decaying exponents.
    r : (rows,) ndarray
        The rows' insert-wall r / r_c.
    singular_values : (rows, K+1) ndarray
        The propagator's singular values per row (NaN on the first and last rows).
    """

    status: Status
    message: str
    N: int
    modes: int
    step: float
    windows: tuple
    eigen: tuple = ()
    svd: tuple = ()
    growth: tuple = ()
    decay: tuple = ()
    r: np.ndarray | None = field(default=None, repr=False, compare=False)
    singular_values: np.ndarray | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict:
        def cplx(v):
            return None if v is None else [[z.real, z.imag] for z in v]

        return {"status": int(self.status), "status_name": self.status.name, "message": self.message, "N": self.N,
                "modes": self.modes, "step": self.step, "windows": [list(w) for w in self.windows],
                "growth": list(self.growth), "decay": list(self.decay), "eigen": [cplx(v) for v in self.eigen],
                "svd": [None if v is None else list(v) for v in self.svd]}


def mode_exponents(data, P, r_c, theta_w, N, *, modes=None, step=FD_STEP, windows=WINDOWS) -> ModeExponents:
    """:class:`ModeExponents` of the net from ``data`` (see :func:`propagator` for the arguments)."""
    windows = tuple((float(a), float(b)) for a, b in windows)
    K = mode_count(N) if modes is None else int(modes)
    net, r, X = propagator(data, P, r_c, theta_w, N, modes=K, step=step,
                           r_stop=0.9 * min(w[1] for w in windows) * r_c)
    per = [_window_exponents(r, X, w) for w in windows]
    eigen = tuple(e for e, _ in per)
    svd = tuple(s for _, s in per)
    growth = tuple(None if e is None else min(z.real for z in e) for e in eigen)
    decay = tuple(None if e is None else max(z.real for z in e) for e in eigen)
    sv = np.full((r.size, K + 1), np.nan)
    for j in range(r.size):
        if np.all(np.isfinite(X[j])):
            sv[j] = np.linalg.svd(X[j], compute_uv=False)
    if eigen[0] is not None:
        status, message = Status.OK, f"{len(r)} rows, {K + 1} top data"
    else:
        status = Status.NOT_CONVERGED
        measured = r[np.isfinite(X[:, 0, 0])]
        span = f"r = {measured[0]:.3g} to {measured[-1]:.3g} r_c" if measured.size else "no rows"
        message = f"the measured rows ({span}) do not hold the first window ({net.message})"
    return ModeExponents(status=status, message=message, N=N, modes=K, step=step, windows=windows, eigen=eigen,
                         svd=svd, growth=growth, decay=decay, r=r, singular_values=sv)


def measure_modes(material, hopper, top=TopDatum("series", 2), closure="curvature", r_c=0.7, N=16, **kw
                  ) -> ModeExponents:
    """:func:`mode_exponents` for a problem: the top curve from r_c r_top (r_c a fraction of r_top)."""
    check_common(material, hopper, closure, r_c, N)
    c_chi = CLOSURES[closure]
    data = datum(top, material, hopper, c_chi)
    return mode_exponents(data, net_parameters(material, hopper, c_chi), r_c * hopper.r_top, hopper.theta_w_rad,
                          N, **kw)


@dataclass(frozen=True)
class ModeExponentEstimate(StatusResult):
    """The homogeneous modes' exponents on N and 2N intervals (the value is 2N's).

    Attributes
    ----------
    status : Status
        OK where both nets gave the first window's exponents.
    message : str
    top : TopDatum
        The datum whose nets were linearised.
    N : int
        The coarse net.
    windows : tuple of (float, float)
        (r_hi, r_lo) / r_c.
    growth, decay : float or None
        The leading growing (min Re λ) and decaying (max Re λ) exponents of the first window, on 2N.
    growth_coarse, decay_coarse : float or None
        The same on N.
    grid_error : dict
        "growth" / "decay" → |value(2N) − value(N)| (the exponents converge at no stated order: this is the
        difference itself, not a Richardson estimate).
    fine, coarse : ModeExponents
        Everything measured on 2N and on N (every window, the eigen and SVD exponents, the singular values).
    """

    status: Status
    message: str
    top: TopDatum
    N: int
    windows: tuple
    growth: float | None = None
    decay: float | None = None
    growth_coarse: float | None = None
    decay_coarse: float | None = None
    grid_error: dict = field(default_factory=dict)
    fine: ModeExponents | None = field(default=None, repr=False, compare=False)
    coarse: ModeExponents | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict:
        return {"status": int(self.status), "status_name": self.status.name, "message": self.message,
                "top": self.top.name, "N": self.N, "N_fine": 2 * self.N, "windows": [list(w) for w in self.windows],
                "growth": self.growth, "decay": self.decay, "growth_coarse": self.growth_coarse,
                "decay_coarse": self.decay_coarse, "grid_error": self.grid_error,
                "fine": None if self.fine is None else self.fine.as_dict(),
                "coarse": None if self.coarse is None else self.coarse.as_dict()}


def estimate_modes(material, hopper, top=TopDatum("series", 2), closure="curvature", r_c=0.7, N=16, *,
                   windows=WINDOWS) -> ModeExponentEstimate:
    """:class:`ModeExponentEstimate`: :func:`measure_modes` on N and 2N with the same K (:func:`mode_count` (N))."""
    K = mode_count(N)
    try:
        coarse, fine = (measure_modes(material, hopper, top, closure, r_c, n, modes=K, windows=windows)
                        for n in (N, 2 * N))
    except DatumError as exc:
        return ModeExponentEstimate(status=exc.status, message=exc.message, top=top, N=N, windows=tuple(windows))
    err = {}
    for key in ("growth", "decay"):
        a, b = getattr(fine, key)[0], getattr(coarse, key)[0]
        err[key] = None if a is None or b is None else abs(a - b)
    ok = fine.status is Status.OK and coarse.status is Status.OK
    status = Status.OK if ok else Status.NOT_CONVERGED
    message = (f"N = {N} and {2 * N}, {K + 1} top data, window {fine.windows[0][0]:g}-{fine.windows[0][1]:g} r_c"
               if ok else "; ".join(f"N = {m.N}: {m.message}" for m in (coarse, fine) if m.status is not Status.OK))
    return ModeExponentEstimate(status=status, message=message, top=top, N=N, windows=fine.windows,
                                growth=fine.growth[0], decay=fine.decay[0], growth_coarse=coarse.growth[0],
                                decay_coarse=coarse.decay[0], grid_error=err, fine=fine, coarse=coarse)
