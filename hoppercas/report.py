"""The designer's outputs: a Markdown report, a dimensioned drawing (PNG, SVG) and JSON.

Every length the report and the drawing show is formatted by one function, :func:`mm`, from
the same :class:`~hoppercas.tasks.design_check.DesignCheck`; :func:`draw_design` returns the
dimension texts it wrote so that tests can compare them with the report. Files are written
atomically (a temporary file in the target directory, then ``os.replace``), and
:func:`output_paths` checks the target directory before any work starts.
"""

from __future__ import annotations

import json
import math
import os
import textwrap

import numpy as np

from hoppercas.files import atomic_write

__all__ = ["OUTPUT_FILES", "output_paths", "mm", "dimensions", "markdown_report", "draw_design", "write_outputs"]

#: File names written into the output directory.
OUTPUT_FILES = {"report": "design_report.md", "png": "design_drawing.png", "svg": "design_drawing.svg",
                "json": "design_result.json"}


def mm(length_m: float) -> str:
    """A length in metres as the text both the report and the drawing show: millimetres, 1 decimal."""
    return f"{length_m * 1000:.1f} mm"


def output_paths(out_dir) -> dict:
    """Check (and create) ``out_dir``; return the output file paths, keyed as :data:`OUTPUT_FILES`.

    Raises ValueError if ``out_dir`` is a file, cannot be created or written, or if one of the
    output names is taken by a directory.
    """
    out_dir = os.fspath(out_dir)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"--out {out_dir}: exists and is not a directory")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {out_dir}: cannot create the directory: {exc.strerror or exc}") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise ValueError(f"--out {out_dir}: the directory is not writable")
    paths = {k: os.path.join(out_dir, name) for k, name in OUTPUT_FILES.items()}
    for path in paths.values():
        if os.path.isdir(path):
            raise ValueError(f"--out {out_dir}: {path} is a directory, cannot write the output file there")
    return paths


# ---------------------------------------------------------------------------
# The dimensions (one table for the report and the drawing)
# ---------------------------------------------------------------------------

def dimensions(check) -> dict:
    """The dimensioned lengths of ``check`` as ``label → metres`` (labels as in the drawing).

    Hopper: ``D_out``, ``D_top``, ``H``. Recommended insert: ``2R`` (base diameter), ``W`` (gap
    at the bottom edge), ``h_edge`` (bottom edge above the outlet), ``h_apex`` (apex above the
    outlet), ``h_wall`` (where the characteristics meet the wall, above the outlet).
    """
    h = check.design.hopper
    out = {"D_out": h.outlet_diameter, "D_top": h.top_diameter, "H": h.height}
    pos = check.insert
    if pos is not None:
        out.update({"2R": pos.base_diameter, "W": pos.gap, "h_edge": pos.bottom_height, "h_apex": pos.apex_height,
                    "h_wall": pos.wall_point_height})
    return out


_DIMENSION_MEANING = {"D_out": "outlet diameter", "D_top": "top diameter of the conical section",
                      "H": "height of the conical section", "2R": "insert base diameter",
                      "W": "gap W between the insert's bottom edge and the hopper wall",
                      "h_edge": "insert bottom edge above the outlet", "h_apex": "insert apex above the outlet",
                      "h_wall": "characteristics meet the hopper wall, above the outlet"}


def _order_label(order):
    return "with correction (order 1)" if order == 1 else "without correction (order 0)"


# ---------------------------------------------------------------------------
# Markdown
# ---------------------------------------------------------------------------

def markdown_report(check) -> str:
    """The report: verdicts, the insert in millimetres, wall stresses, assumptions and method."""

    d, m, h = check.design, check.design.material, check.design.hopper
    lines = [f"# Hopper design check{': ' + d.name if d.name else ''}", ""]
    lines += [f"**Status {check.status}:** {check.message}", ""]
    lines += ["## Input", "",
              "| quantity | value |", "|---|---|",
              f"| angle of internal friction δ | {m.delta:g} deg |",
              f"| hopper wall friction angle | {m.wall_friction:g} deg |",
              f"| insert wall friction angle | {m.insert_wall_friction:g} deg |",
              f"| bulk density ρ | {m.density:g} kg/m³ |",
              f"| hopper half angle θW | {h.half_angle:g} deg |",
              f"| outlet diameter | {mm(h.outlet_diameter)} |",
              f"| height of the conical section | {mm(h.height)} |",
              f"| top diameter | {mm(h.top_diameter)} |"]
    if d.insert.height is not None:
        lines.append(f"| insert placement: bottom edge above the outlet | {mm(d.insert.height)} |")
    else:
        lines.append(f"| insert placement: scale a (O from the axis) | {mm(d.insert.a)} |")
    lines.append("")

    mf = check.mass_flow
    lines += ["## 1. Mass flow of the bare hopper", "", f"{mf.verdict}.", ""]
    lines += [f"θ_max = {_deg(mf.theta_max_deg)} (Jenike's radial stress field, {mf.source}; the closed form "
              f"θ_c = {_deg(mf.closed_form_deg)} is its lower bound, docs/massflow.md): {mf.message}", ""]

    lines += ["## 2. Insert size (Johanson's criterion on stress characteristics)", ""]
    dims = dimensions(check)
    if check.recommended_order is None:
        lines += [f"No insert size: {check.message}", ""]
    else:
        lines += [f"Recommended: the size **{_order_label(check.recommended_order)}**.", "",
                  "| dimension (drawing label) | value |", "|---|---|"]
        lines += [f"| {_DIMENSION_MEANING[k]} ({k}) | {mm(v)} |" for k, v in dims.items()]
        lines += ["", "Both orders (heights above the outlet plane):", "",
                  "| | without correction | with correction |", "|---|---|---|"]
        rows = (("insert base diameter 2R", "base_diameter"), ("insert base radius R", "base_radius"),
                ("gap W", "gap"), ("bottom edge height", "bottom_height"), ("apex height", "apex_height"),
                ("characteristics meet the wall at height", "wall_point_height"),
                ("r* (bottom edge from O along the insert)", "r_star"))
        for label, attr in rows:
            cells = [mm(getattr(check.inserts[o], attr)) if check.inserts.get(o) else "undefined" for o in (0, 1)]
            lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
        ratios = [f"{check.inserts[o].W_over_R:.4f}" if check.inserts.get(o) else "undefined" for o in (0, 1)]
        lines += [f"| W/R | {ratios[0]} | {ratios[1]} |", ""]
        p = check.problem
        lines += [f"Scale a (distance of O from the axis) = {mm(p.a)}; O lies {mm(p.o_height)} above the outlet "
                  f"plane. {_placement_sentence(check)}", ""]
    err = "not available" if check.expansion_error is None else f"{check.expansion_error:.3g}"
    verdict = "not available" if check.expansion_verdict is None else check.expansion_verdict
    lines += [f"Expansion-error estimate of W/R: {err}; expansion verdict: {verdict}.", ""]
    if check.sizing is not None:
        lines += [f"Sizing solver: {check.sizing.method}; status {int(check.sizing.status)}: {check.sizing.message}.",
                  ""]

    lines += ["## 3. Stagnant zone", ""]
    st = check.stagnant
    if st is None:
        lines += ["Not computed.", ""]
    elif not st.success:
        lines += [f"Undetermined (status {int(st.status)}): {st.message}.", ""]
    elif st.has_stagnant_zone:
        lines += [f"**Yes**: ψ⁰ reaches 45° at θ* = {st.theta_star_deg:.2f} deg (hopper wall at "
                  f"{h.half_angle:g} deg); the material beyond θ*, next to the hopper wall, is interpreted as "
                  f"stagnant. {st.message}.", ""]
    else:
        lines += [f"No: {st.message}.", ""]

    lines += ["## 4. Wall stresses", ""]
    if check.wall_stresses:
        p = check.problem
        lines += ["Truncated stress T = r T⁰(θ) + r² T¹(θ) of the flowing material, times ρ g "
                  f"(= {p.stress_unit:.6g} Pa per m), at r from the insert's bottom edge (r = r*) to its apex "
                  "(r = a / sin θW); the same r on the hopper wall is the same height. Normal = T_θθ "
                  "(compressive), shear = |T_rθ| (opposing the downward flow). The expansion is in powers of r/a "
                  "and valid for small r/a; the last column is the first-order term relative to the leading one.",
                  "", "| wall | height above outlet | r/a | normal [kPa] | shear [kPa] | normal, order 0 only "
                  "[kPa] | first-order / leading term |", "|---|---|---|---|---|---|---|"]
        for w in check.wall_stresses:
            lines.append(f"| {w.wall} | {mm(w.height_m)} | {w.r_over_a:.3f} | {w.normal_kPa:.3f} | {w.shear_kPa:.3f} "
                         f"| {w.normal_order0_kPa:.3f} | {w.correction_ratio:.3f} |")
        lines.append("")
    else:
        lines += ["Not available.", ""]

    lines += ["## Warnings", ""]
    lines += [f"- {w}" for w in check.warnings] or ["None."]
    lines += ["", "## Assumptions and method", ""] + [f"- {a}" for a in _ASSUMPTIONS] + [""]
    return "\n".join(lines)


_ASSUMPTIONS = (
    "Cohesionless, rigid-plastic bulk solid with angle of internal friction δ, Coulomb wall friction on the "
    "hopper and the insert wall; steady flow; axisymmetric conical hopper and an inverted-cone insert of "
    "the same half angle θW (the model of the source paper).",
    "The stress and velocity fields are expanded in powers of r/a about O, the point where the insert's "
    "surface continued downwards meets the hopper wall (order 0 is Jenike's planar radial field; order 1 the "
    "curvature correction). The expansion is valid for small r/a; it is used here up to r/a = 1/sin θW at "
    "the insert's apex, and the stress table says how large the first-order term is there.",
    "The stresses are those of the asymptotic flow field in the gap; they do not depend on the fill height "
    "or a surcharge above, and they are not the filling (initial) or switch stresses that govern structural "
    "design of the walls.",
    "The insert size follows Johanson's criterion: the upstream stress characteristic from the insert's bottom "
    "edge and the downstream one from its apex meet on the hopper wall. The criterion is empirical; the "
    "size with correction is the more stringent (larger insert) and is the one recommended.",
    "Gravity g = 9.80665 m/s²; lengths in metres, shown in millimetres; stresses in kPa.",
    "The bare-hopper mass-flow verdict compares θW with the mass-flow limit θ_max of a conical hopper with "
    "this wall friction; it does not take the insert into account.",
)


def _deg(value):
    return "undefined" if value is None else f"{value:.2f} deg"


def _placement_sentence(check):
    if check.design.insert.height is not None:
        order = check.diagnostics.get("placement_order", check.recommended_order)
        return (f"The placement (bottom edge at {mm(check.design.insert.height)}) fixes a through the size "
                f"{_order_label(order)}; the other size shares the apex and O and has its own bottom edge.")
    return "a is given, so the apex and O are fixed; each size has its own bottom edge."


# ---------------------------------------------------------------------------
# The drawing
# ---------------------------------------------------------------------------

def _dimension(ax, p0, p1, text, offset, *, color="k", fontsize=8, texts=None, key=None, rotate=False):
    """A dimension line from p0 to p1 shifted by ``offset`` (data units), extension lines, and ``text``."""
    (x0, y0), (x1, y1), (dx, dy) = p0, p1, offset
    q0, q1 = (x0 + dx, y0 + dy), (x1 + dx, y1 + dy)
    for p, q in ((p0, q0), (p1, q1)):
        ax.plot([p[0], q[0]], [p[1], q[1]], color=color, lw=0.5)
    ax.annotate("", q1, q0, arrowprops={"arrowstyle": "<|-|>", "color": color, "lw": 0.8, "shrinkA": 0,
                                        "shrinkB": 0, "mutation_scale": 7})
    mx, my = (q0[0] + q1[0]) / 2, (q0[1] + q1[1]) / 2
    ax.text(mx, my, text, color=color, fontsize=fontsize, ha="center", va="center", rotation=90 if rotate else 0,
            bbox={"facecolor": "white", "edgecolor": "none", "pad": 1.0})
    if texts is not None:
        texts[key] = text


def draw_design(check, ax=None) -> dict:
    """Draw the hopper, the insert and the characteristics with dimension lines in mm.

    Parameters
    ----------
    check : DesignCheck
    ax : matplotlib Axes, optional

    Returns
    -------
    dict
        ``label → text`` of every dimension written (labels of :func:`dimensions`; texts
        ``"<label> = <mm(value)>"``).
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(8.0, 8.0))
    h = check.design.hopper
    x_out, x_top, H = h.outlet_diameter / 2, h.top_diameter / 2, h.height
    size = max(H, h.top_diameter)
    dims, texts = dimensions(check), {}
    # hopper outline: two walls, the outlet (solid) and the top of the conical section (dashed)
    for sign in (1, -1):
        ax.plot([sign * x_out, sign * x_top], [0, H], color="k", lw=2, label="hopper wall" if sign == 1 else None)
    ax.plot([-x_top, x_top], [H, H], color="k", lw=0.8, ls="--")
    ax.plot([-x_out, x_out], [0, 0], color="k", lw=0.8)
    ax.axvline(0, color="0.5", lw=0.6, ls="-.")
    pos, problem = check.insert, check.problem
    if pos is not None:
        a, z0 = problem.a, problem.o_height
        other = check.inserts.get(1 - check.recommended_order)
        if other is not None:
            for sign in (1, -1):
                ax.plot([0, sign * other.base_radius, 0], [other.apex_height, other.bottom_height,
                                                          other.bottom_height], color="0.4", lw=0.9, ls="--",
                        label=f"insert {_order_label(1 - check.recommended_order)}" if sign == 1 else None)
        ax.fill([-pos.base_radius, 0, pos.base_radius], [pos.bottom_height, pos.apex_height, pos.bottom_height],
                color="0.75", lw=1.2, ec="0.25", label=f"insert {_order_label(check.recommended_order)}")
        # the insert's surface continued to O (dashed) and O itself
        ax.plot([pos.base_radius, a], [pos.bottom_height, z0], "k:", lw=0.8)
        ax.plot([a], [z0], "ko", ms=3)
        ax.annotate("O", (a, z0), xytext=(5, -10), textcoords="offset points", fontsize=8)
        colours = {"downstream": "tab:blue", "upstream": "tab:red"}
        curves = check.sizing.curves
        for family in ("downstream", "upstream"):
            key = (check.recommended_order, family)
            if key in curves:
                theta_deg, r = curves[key]
                th = np.radians(np.asarray(theta_deg))
                ax.plot(a + np.asarray(r) * np.sin(th), z0 + np.asarray(r) * np.cos(th), color=colours[family],
                        lw=1.4, label=f"{family} stress characteristic")
        ax.plot([pos.wall_point_radius], [pos.wall_point_height], "o", color="tab:purple", ms=4)
        off = 0.05 * size
        _dimension(ax, (pos.base_radius, pos.bottom_height), (pos.base_radius + pos.gap, pos.bottom_height),
                   f"W = {mm(dims['W'])}", (0, -0.5 * off), color="tab:green", texts=texts, key="W")
        _dimension(ax, (-pos.base_radius, pos.bottom_height), (pos.base_radius, pos.bottom_height),
                   f"2R = {mm(dims['2R'])}", (0, -1.2 * off), color="tab:purple", texts=texts, key="2R")
        # vertical heights at the left, from the outlet plane
        for i, (key, z, x_from) in enumerate((("h_edge", pos.bottom_height, -pos.base_radius),
                                               ("h_apex", pos.apex_height, 0.0))):
            xd = -x_top - (1.2 + 1.6 * i) * off
            _dimension(ax, (x_from, 0), (x_from, z), f"{key} = {mm(dims[key])}", (xd - x_from, 0), texts=texts,
                       key=key, rotate=True)
        xr = x_top + 1.2 * off
        _dimension(ax, (pos.wall_point_radius, 0), (pos.wall_point_radius, pos.wall_point_height),
                   f"h_wall = {mm(dims['h_wall'])}", (xr - pos.wall_point_radius, 0), color="tab:purple",
                   texts=texts, key="h_wall", rotate=True)
    off = 0.05 * size
    _dimension(ax, (-x_out, 0), (x_out, 0), f"D_out = {mm(dims['D_out'])}", (0, -1.2 * off), texts=texts,
               key="D_out")
    _dimension(ax, (-x_top, H), (x_top, H), f"D_top = {mm(dims['D_top'])}", (0, 1.0 * off), texts=texts, key="D_top")
    xh = x_top + 2.8 * off
    _dimension(ax, (x_top, 0), (x_top, H), f"H = {mm(dims['H'])}", (xh - x_top, 0), texts=texts, key="H",
               rotate=True)
    theta_max = check.mass_flow.theta_max_deg
    if theta_max is not None and 0 < theta_max < 90:
        # the wall the bare hopper would need for mass flow, from the same outlet
        x_lim = x_out + H * math.tan(math.radians(theta_max))
        ax.plot([x_out, x_lim], [0, H], color="tab:red", lw=0.8, ls=(0, (6, 3)), alpha=0.7,
                label=f"mass-flow limit theta_max = {theta_max:.2f} deg")
    m = check.design.material
    title = (f"{check.design.name + ': ' if check.design.name else ''}delta = {m.delta:g} deg, wall friction = "
             f"{m.wall_friction:g} deg, theta_W = {h.half_angle:g} deg, rho = {m.density:g} kg/m3")
    ax.set_title(title + "\n" + "\n".join(textwrap.wrap(check.mass_flow.verdict, 100)), fontsize=8)
    ax.set_xlabel("distance from the axis [m]")
    ax.set_ylabel("height above the outlet [m]")
    ax.set_aspect("equal")
    ax.set_xlim(-x_top - 4.2 * off, x_top + 4.2 * off)
    ax.set_ylim(-3.0 * off, H + 2.5 * off)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2, frameon=False)
    return texts


def write_outputs(check, paths: dict) -> dict:
    """Write the report, the drawing (PNG and SVG) and the JSON of ``check`` to ``paths``
    (from :func:`output_paths`), each atomically; returns ``{"paths": paths, "dimensions": texts}``."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # SVG text kept as text (not paths), so the dimensions can be read back from the file.
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        h = check.design.hopper
        # equal aspect: the figure's shape follows the drawing's extent (plus room for title and legend)
        ratio = (h.height + 0.275 * max(h.height, h.top_diameter)) / (h.top_diameter + 0.42 * max(h.height,
                                                                                                    h.top_diameter))
        fig, ax = plt.subplots(figsize=(8.0, min(max(8.0 * ratio + 1.8, 5.0), 14.0)))
        texts = draw_design(check, ax)
        fig.tight_layout()
        for key, fmt in (("png", "png"), ("svg", "svg")):
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=110)
            atomic_write(paths[key], buf.getvalue())
        plt.close(fig)
    atomic_write(paths["report"], markdown_report(check))
    data = check.as_dict()
    data["drawing_dimensions"] = texts
    data["files"] = dict(paths)
    atomic_write(paths["json"], json.dumps(_json_safe(data), indent=2) + "\n")
    return {"paths": paths, "dimensions": texts}


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value
