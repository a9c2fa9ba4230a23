"""Matplotlib figures (matplotlib is imported only when a function here is called)."""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["meridian_xy", "plot_geometry", "plot_sweep", "plot_atlas", "save_figure", "finish_line_plot",
           "plot_mass_flow_chart", "plot_fast_distribution"]


def meridian_xy(r, theta_rad, a):
    """Meridian-plane coordinates of (r, θ): distance from the axis a + r sin θ, height r cos θ above O."""
    r = np.asarray(r, dtype=float)
    return a + r * np.sin(theta_rad), r * np.cos(theta_rad)


def save_figure(fig, out, dpi: int = 110):
    """Lay out, write ``fig`` to ``out`` (PNG), close it; returns ``out``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def finish_line_plot(fig, ax, out, xlabel, ylabel, title, title_fontsize=None, dpi: int = 110):
    """Label ``ax`` (axes, title, legend, light grid), then :func:`save_figure`; returns ``out``."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=title_fontsize)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, out, dpi=dpi)


def plot_geometry(result, order: int = 1, ax=None):
    """Hopper, insert and the two characteristics that define r* (Fig. 4.6).

    Parameters
    ----------
    result : SizingResult
        With the curves of ``order`` available.
    order : {0, 1}
        Which criterion to draw (0: without, 1: with the first-order correction).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib.pyplot as plt

    r_star = getattr(result, f"r_star_order{order}")
    if r_star is None:
        raise ValueError(f"the order-{order} insert size is undefined for this result: {result.message}")
    h = result.hopper
    a, tw = h.a, h.theta_w_rad
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 6.0))
    r_top = result.r_top
    r_max = 1.15 * r_top
    # hopper wall (θ2 = θW), from the hopper's vertex on the axis upwards; mirrored on the left
    rr = np.linspace(-a / math.sin(tw), r_max, 2)
    for sign in (1, -1):
        x, y = meridian_xy(rr, tw, a)
        ax.plot(sign * x, y, color="k", lw=2, label="hopper wall" if sign == 1 else None)
        # insert: cone from its top (on the axis) down to the bottom edge at r*, flat base
        xi, yi = meridian_xy(np.array([r_top, r_star]), -tw, a)
        ax.fill([0, sign * xi[1], 0], [yi[0], yi[1], yi[1]], color="0.75", lw=0,
                label="insert" if sign == 1 else None)
        ax.plot(sign * xi, yi, color="0.3", lw=1.5)
    # the insert wall continued to O (dashed), as in Fig. 1.1
    xd, yd = meridian_xy(np.array([r_star, 0.0]), -tw, a)
    ax.plot(xd, yd, "k--", lw=0.8)
    colours = {"downstream": "tab:blue", "upstream": "tab:red"}
    for family in ("downstream", "upstream"):
        theta_deg, r = result.curves[(order, family)]
        x, y = meridian_xy(r, np.radians(theta_deg), a)
        start = "insert top" if family == "downstream" else "bottom edge r*"
        ax.plot(x, y, color=colours[family], lw=1.8, label=f"{family} {result.characteristics} characteristic "
                                                           f"from the {start}")
    r_w = getattr(result, f"r_wall_order{order}")
    xw, yw = meridian_xy(r_w, tw, a)
    xs, ys = meridian_xy(r_star, -tw, a)
    ax.plot([xw], [yw], "ko", ms=5)
    ax.annotate("r_w: the curves meet\non the hopper wall", (xw, yw), xytext=(10, -25), textcoords="offset points",
                fontsize=8)
    ax.plot([a], [0], "ko", ms=4)
    ax.annotate("O", (a, 0), xytext=(6, -12), textcoords="offset points")
    ax.annotate("", (xs + 2 * r_star * math.sin(tw), ys), (xs, ys),
                arrowprops={"arrowstyle": "<->", "color": "tab:green"})
    ax.text(xs + r_star * math.sin(tw), ys + 0.02 * r_top, "W", color="tab:green", ha="center", va="bottom")
    ax.annotate("", (xs, ys - 0.04 * r_top), (0, ys - 0.04 * r_top),
                arrowprops={"arrowstyle": "<->", "color": "tab:purple"})
    ax.text(xs / 2, ys - 0.05 * r_top, "R", color="tab:purple", ha="center", va="top")
    ax.axvline(0, color="0.5", lw=0.6, ls=":")
    label = "with" if order == 1 else "without"
    ax.set_title(f"Insert size {label} correction: W/R = {getattr(result, f'W_over_R_order{order}'):.4g}\n"
                 f"delta = {result.material.delta:g} deg, mu = {result.material.mu:.3g}, "
                 f"theta_W = {h.half_angle:g} deg, a = {a:g}", fontsize=9)
    ax.set_xlabel("distance from the axis (units of a)")
    ax.set_ylabel("height above O (units of a)")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="lower right")
    return ax


_LABELS = {"W_over_R_order0": "W/R without correction", "W_over_R_order1": "W/R with correction",
           "r_star_order0": "r* without correction", "r_star_order1": "r* with correction",
           "theta_star_deg": "theta* (deg)", "psi_w_deg": "psi_w (deg)"}
_UNITS = {"mu": "mu (-)", "wall_friction": "wall friction angle (deg)", "delta": "delta (deg)",
          "half_angle": "half angle theta_W (deg)", "a": "a (length)"}


def plot_sweep(result, columns, out):
    """Outputs of a :class:`~hoppercas.tasks.sweep.SweepResult` against the swept parameter, saved to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for c in columns:
        ax.plot(result.values, result.column(c), "o-", ms=3, label=_LABELS.get(c, c))
    for lim in result.limits:
        ax.axvspan(lim["last_solved"], lim["first_failed"], color="red", alpha=0.15)
    ax.set_xlabel(_UNITS.get(result.parameter, result.parameter))
    ax.set_title(f"sweep: {result.task}, {result.method}; fixed {result.base}", fontsize=8)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, out)


def plot_mass_flow_chart(out, deltas=(30, 40, 50, 60, 70), step: float = 2.5, method: str = "auto",
                         closed_form: bool = True):
    """Jenike-style design chart of a conical hopper: θ_max against wall friction Φ_w for each δ.

    Every point is a computed :func:`hoppercas.tasks.massflow.mass_flow_limit` (Φ_w = 0, step, …
    below δ; points without a limit are left out).  Below a curve a radial stress field exists
    (mass flow); above it, none.  Dashed: the closed form θ_c.  Returns ``out``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hoppercas.tasks.massflow import closed_form_deg, mass_flow_limit

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for delta in deltas:
        phis = np.arange(0.0, delta - 1e-9, step)
        limits = [mass_flow_limit(delta, phi, method=method) for phi in phis]
        pts = [(phi, r.theta_max_deg) for phi, r in zip(phis, limits) if r.success]
        if not pts:
            continue
        line, = ax.plot(*zip(*pts), "-", marker=".", label=f"δ = {delta:g}°")
        if closed_form:
            approx = [(phi, closed_form_deg(delta, phi)) for phi, _ in pts]
            approx = [(phi, t) for phi, t in approx if t is not None]
            if approx:
                ax.plot(*zip(*approx), "--", color=line.get_color(), lw=0.8)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    return finish_line_plot(fig, ax, out, "wall friction angle Φ_w (deg)", "θ_max: hopper half angle (deg)",
                            "Mass-flow limit of a conical hopper (dashed: closed form θ_c)")


# ---------------------------------------------------------------------------
# Design atlases (hoppercas.tasks.atlas): contour maps over (wall friction, half angle)
# ---------------------------------------------------------------------------

_ATLAS_PANELS = {"stagnant": (("theta_star_deg", "theta* (deg)"), ("psi_w_deg", "psi_w (deg)")),
                 "solve": (("sigma0_insert", "sigma0 on the insert wall"), ("psi0_hopper_deg", "psi0 on the hopper "
                                                                                             "wall (deg)"))}


def plot_atlas(ds, out_dir, max_deltas: int = 3) -> list:
    """Contour maps of an atlas over (wall friction, θW), one PNG per δ (at most ``max_deltas``: ends and middle).

    Size atlases: W/R without correction, W/R at the highest order K, and the size of the last
    term |W/R_K − W/R_(K−1)| (what the last correction changed: an error estimate of order K−1,
    not of order K). Drawn on every panel: where a solution was found (status 0, solid black),
    where the order-0 size exists (dashed), and the stagnant-zone boundary — the contour
    ``has_stagnant_zone`` of a stagnant atlas, else ψ_w = 45° (from δ and Φ_w; ψ⁰ runs
    continuously from −ψ_w at the insert to +ψ_w at the hopper wall, so ψ_w > 45° means it
    crosses 45° inside the gap: a stagnant zone). Other grid axes are taken at their first value.

    Returns the paths written.
    """
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = list(ds["status"].dims)
    x_name = "wall_friction" if "wall_friction" in dims else "mu" if "mu" in dims else None
    if x_name is None or "half_angle" not in dims:
        raise ValueError(f"plot_atlas needs wall_friction (or mu) and half_angle on the grid, got axes {dims}")
    if ds.sizes[x_name] < 2 or ds.sizes["half_angle"] < 2:
        raise ValueError("plot_atlas needs at least 2 values of the wall friction and of half_angle")
    task = ds.attrs.get("task", "size")
    base = json.loads(ds.attrs.get("base", "{}"))
    fixed = {d: 0 for d in dims if d not in (x_name, "half_angle", "delta")}
    if "delta" in dims:
        n = ds.sizes["delta"]
        picks = sorted({0, n // 2, n - 1})[:max_deltas] if n > 1 else [0]
    else:
        picks = [None]
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for pick in picks:
        sel = dict(fixed)
        if pick is not None:
            sel["delta"] = pick
        sub = ds.isel(sel)
        delta = float(sub["delta"].values) if pick is not None else float(base["delta"])
        panels = _atlas_panels(sub, task)
        x = sub[x_name].values
        y = sub["half_angle"].values
        fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.2), squeeze=False)
        for ax, (field, label) in zip(axes[0], panels):
            z = np.ma.masked_invalid(field.transpose("half_angle", x_name).values)
            if z.count() >= 2 and np.ptp(z.compressed()) > 0:
                cs = ax.contourf(x, y, z, levels=12, cmap="viridis")
                fig.colorbar(cs, ax=ax, shrink=0.85)
            ax.set_title(label, fontsize=9)
            ax.set_xlabel("wall friction angle Phi_w (deg)" if x_name == "wall_friction" else "mu = tan Phi_w")
            ax.set_ylabel("half angle theta_W (deg)")
            handles = _atlas_boundaries(ax, sub, task, x_name, x, y, delta)
            if handles:
                ax.legend(handles=handles, fontsize=6, loc="upper right")
        others = ", ".join(f"{d} = {float(ds[d].values[i]):g}" for d, i in fixed.items())
        fig.suptitle(f"atlas ({task}): delta = {delta:g} deg" + (f"; {others}" if others else ""), fontsize=10)
        name = f"atlas_{task}_delta_{delta:g}.png"
        written.append(save_figure(fig, os.path.join(out_dir, name)))
    return written


def _atlas_panels(sub, task):
    if task != "size":
        return [(sub[name], label) for name, label in _ATLAS_PANELS[task] if name in sub]
    wr = sub["W_over_R"]
    orders = [int(k) for k in sub["order"].values]
    top = max(orders)
    panels = [(wr.sel(order=0), "W/R without correction (order 0)")]
    if top >= 1:
        panels.append((wr.sel(order=top), f"W/R with correction (order {top})"))
        panels.append((abs(wr.sel(order=top) - wr.sel(order=top - 1)),
                       f"|W/R order {top} - order {top - 1}| (last term)"))
    return panels


def _atlas_boundaries(ax, sub, task, x_name, x, y, delta):
    """Status contours on ``ax``; returns legend handles for what was drawn."""
    from matplotlib.lines import Line2D

    from hoppercas.model.parameters import Material

    handles = []

    def contour(field, level, **style):
        f = np.asarray(field, dtype=float)
        if np.nanmin(f) < level < np.nanmax(f):
            ax.contour(x, y, f, levels=[level], **style)
            return True
        return False

    ok = (sub["status"] == 0).transpose("half_angle", x_name).values.astype(float)
    if contour(ok, 0.5, colors="k", linewidths=1.4):
        handles.append(Line2D([], [], color="k", lw=1.4, label="solved (status 0) | not"))
    if task == "size":
        exists = np.isfinite(sub["W_over_R"].sel(order=0).transpose("half_angle", x_name).values).astype(float)
        if contour(exists, 0.5, colors="k", linewidths=1.0, linestyles="--"):
            handles.append(Line2D([], [], color="k", lw=1.0, ls="--", label="order-0 size exists | not"))
    if "has_stagnant_zone" in sub:
        has = sub["has_stagnant_zone"].transpose("half_angle", x_name).values.astype(float)
        has[has < 0] = np.nan
        if contour(np.nan_to_num(has, nan=0.0), 0.5, colors="tab:red", linewidths=1.4):
            handles.append(Line2D([], [], color="tab:red", lw=1.4, label="stagnant zone boundary"))
    else:
        psi = np.full(x.size, np.nan)
        for i, v in enumerate(x):
            try:
                m = Material(delta, **{x_name: float(v)})
            except ValueError:
                continue  # wall friction above delta: no psi_w
            psi[i] = math.degrees(m.psi_w_hopper)
        psi_grid = np.broadcast_to(psi, (y.size, x.size))
        if np.any(np.isfinite(psi)) and contour(np.where(np.isfinite(psi_grid), psi_grid, np.nanmax(psi) + 1),
                                                45.0, colors="tab:red", linewidths=1.4, linestyles=":"):
            handles.append(Line2D([], [], color="tab:red", lw=1.4, ls=":", label="psi_w = 45 deg (stagnant beyond)"))
    return handles


def plot_fast_distribution(distribution: dict, out):
    """The fast path's warm time per design, sorted (``hoppercas.bench_fast.bench_rows``), with the
    median and p95 targets; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hoppercas.files import atomic_path

    targets = distribution["targets"]

    times = sorted(r["warm_s"] * 1e3 for r in distribution["rows"] if r["counted"] and r["status"] == 0)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(range(1, len(times) + 1), times, ".-", label="fast path, warm (min of repeats)")
    ax.axhline(targets["median_s"] * 1e3, ls=":", color="gray", label="median target")
    ax.axhline(targets["p95_s"] * 1e3, ls="--", color="gray", label="p95 target")
    ax.set_xlabel("design (sorted)")
    ax.set_ylabel("warm sizing, ms")
    ax.set_title(f"fast path: time per design ({len(times)} answered of {distribution['counted']})", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return out
