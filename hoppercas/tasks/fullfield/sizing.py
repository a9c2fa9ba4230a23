"""Insert size by Johanson's criterion on the full field, under several top data: the spread and the verdict.

Each answer is computed on N and 2N intervals (grid estimate |W/R(2N) − W/R(N)| / 3, second order).
Over the top data :func:`size_full` reports the spread of W/R, the growth exponents of small top
perturbations, the homogeneous modes' exponents of the linearised march on N and 2N
(:mod:`~hoppercas.tasks.fullfield.modes`) and a verdict ("determined by the model to ±p %" or "depends on
the flow above the insert").  docs/fullfield.md §5, §9.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hoppercas.model import equations
from hoppercas.model.parameters import Hopper, Material
from hoppercas.status import Attempt, Status, StatusResult
from hoppercas.tasks.fullfield.data import DEFAULT_TOPS, DatumError, TopDatum
from hoppercas.tasks.fullfield.field import DEFAULT_N, FullField, check_common, solve_full
from hoppercas.tasks.fullfield.johanson import W_over_R_of, johanson
from hoppercas.tasks.fullfield.modes import ModeExponentEstimate, estimate_modes

__all__ = ["FullSizing", "FullSizingByDatum", "size_full", "size_one", "mode_exponent", "RC_LADDER",
           "VERDICT_PERCENT"]

#: The r_c / r_top tried by ``size_full(r_c="auto")``, in order.
RC_LADDER = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3)
#: A spread of W/R over the top data above ±this (percent) means "depends on the flow above the insert".
VERDICT_PERCENT = 5.0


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
    r_net_end : float
        r on the insert wall of the fine net's last row: the field reaches down to it (below r*).
    field : FullField or None
        The fine net's field (σ, ψ, the four stress components), from the top down to ``r_net_end``.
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
    r_net_end: float = math.nan
    field: FullField | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict:
        return {"top": self.top.name, "top_description": self.top.describe(), "status": int(self.status),
                "status_name": self.status.name, "message": self.message, "r_star": self.r_star,
                "r_wall": self.r_wall, "W_over_R": self.W_over_R, "W_over_R_coarse": self.W_over_R_coarse,
                "grid_error": self.grid_error, "net_share": self.net_share, "r_c": self.r_c,
                "r_net_end": self.r_net_end}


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
        and m = N/2), ∝ (r / r_c)^λ, fitted (:func:`mode_exponent`) on the 2N net below 0.7 r_c (λ < 0: it
        grows going down).
    mode_exponents : ModeExponentEstimate or None
        The homogeneous modes of the march linearised about the reference datum's net, on N and 2N
        (:func:`~hoppercas.tasks.fullfield.modes.estimate_modes`): ``growth`` and ``decay``, the leading
        growing (min Re λ) and decaying (max Re λ) exponents of perturbation size ∝ (r / r_c)^λ between
        0.9 and 0.6 r_c on 2N, the same on N (``growth_coarse``, ``decay_coarse``), their differences
        (``grid_error``), and every window's exponents on both nets (``fine``, ``coarse``).  None without
        ``exponents`` or where the reference datum gave no W/R.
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
    mode_exponents: ModeExponentEstimate | None = field(default=None, repr=False, compare=False)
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
                "mode_exponents": None if self.mode_exponents is None else self.mode_exponents.as_dict(),
                "by_top": [d.as_dict() for d in self.by_datum], "answered_by": self.answered_by,
                "attempts": [a.as_dict() for a in self.attempts], "solve_time_s": self.solve_time_s}


def size_one(material, hopper, top, closure, r_c, N, refine=True):
    """FullSizingByDatum for one datum (nets on N and 2N; on N alone without ``refine``)."""
    results = {}
    grids = (N, 2 * N) if refine else (N,)
    for n in grids:
        ff = solve_full(material, hopper, top=top, closure=closure, r_c=r_c, N=n, r_end=r_c * hopper.r_top / 4)
        if ff.net is None:
            return FullSizingByDatum(top=top, status=ff.status, message=ff.message, r_c=r_c)
        out = johanson(ff)
        # an upstream curve may end below the net: march deeper once (the rows above are the same)
        if ff.net.ok and any(r_star is None and r_wall is not None for r_star, r_wall, _ in out.values()):
            ff = solve_full(material, hopper, top=top, closure=closure, r_c=r_c, N=n, r_end=r_c * hopper.r_top / 40)
            out = johanson(ff)
        results[n] = (ff, out)
    ff, fine = results[grids[-1]]
    coarse = results[N][1] if refine else None
    r_star = {k: fine[k][0] for k in fine}
    r_wall = {k: fine[k][1] for k in fine}
    share = {k: fine[k][2] for k in fine}
    WR = {k: W_over_R_of(fine[k][0], hopper) for k in fine}
    WRc = {k: W_over_R_of(coarse[k][0], hopper) for k in coarse} if refine else {}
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
                             W_over_R_coarse=WRc, grid_error=err, net_share=share, r_c=r_c,
                             r_net_end=float(ff.net.r[-1, 0]), field=ff)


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
        Also measure the growth of a smooth and an oscillating top perturbation (two more nets) and the
        homogeneous modes' exponents on N and 2N (``mode_exponents``: 2(K + 1) + 1 more nets on each,
        K = :func:`~hoppercas.tasks.fullfield.modes.mode_count` (N)).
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
        check_common(material, hopper, closure, ladder[-1] if ladder else r_c, N)
    except DatumError as exc:
        return FullSizing(status=exc.status, message=exc.message, r_c=math.nan, **base)
    tried = []

    def down_from(t, rungs):
        """The datum's sizing at the first rung where it gives W/R by both definitions (or the last)."""
        for rc in rungs:
            b = size_one(material, hopper, t, closure, rc, N, refine)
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
        modes = estimate_modes(material, hopper, ref.top, closure, r_c, N)
    else:
        modes = None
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
                      spread_percent=spread, spread_percent_series=spread_series, verdict=verdict, exponents=lam,
                      mode_exponents=modes, attempts=(attempt,), solve_time_s=dt, **base)
