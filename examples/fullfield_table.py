"""The full-field W/R over Fig. 4.7's grid and the paper's example, beside the expansion's orders 0..3.

Regenerates the tables of docs/fullfield.md (between its ``<!-- fullfield-table -->``,
``<!-- fullfield-data -->`` and ``<!-- fullfield-rc -->`` markers) and docs/img/fullfield_wr.png.  Run from
the repository root:

    python examples/fullfield_table.py            # about 20 s on one core
    python examples/fullfield_table.py out.png    # the figure to out.png, the tables printed, docs untouched
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

import numpy as np

from hoppercas import Hopper, Material
from hoppercas.status import Status
from hoppercas.tasks import fullfield as F
from hoppercas.tasks.fullfield.sizing import size_one
from hoppercas.tasks.sizing import size_insert

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "fullfield.md"
FIG = ROOT / "docs" / "img" / "fullfield_wr.png"
DELTAS = (30, 35, 40, 45)
HALF_ANGLES = (10, 20, 30, 40)
N = 16


def fmt(x, digits=3):
    return "—" if x is None else f"{x:.{digits}f}"


def within(a, b, pct=5.0):
    return a is not None and b is not None and abs(a - b) <= pct / 100 * abs(b)


def case(material, hopper):
    t0 = time.perf_counter()
    series = [F.series_W_over_R(material, hopper, k) for k in range(4)]
    project = size_insert(material, hopper, order=2).W_over_R_by_order
    full = F.size_full(material, hopper, N=N)  # r_c: the ladder from 0.9 r_top down
    ref = full.by_datum[0]
    return {"series": series, "project": project, "full": full, "ref": ref, "time": time.perf_counter() - t0}


def table_rows(results):
    head = ("| δ | θW | order 0 | order 1 | order 2 | order 3 | (2.9) order 2 | full, slip (4.6) ± grid | "
            "full, net chars | r_c / r_top | in net | spread over top data (series data alone) | within 5 % of full | "
            "verdict |")
    lines = [head, "|" + "---|" * 14]
    for (d, tw, label), res in results:
        s, full, ref = res["series"], res["full"], res["ref"]
        wr, wn, ge = ref.W_over_R.get("slip"), ref.W_over_R.get("net"), ref.grid_error.get("slip")
        share = ref.net_share.get("slip")
        ok = [k for k in (1, 2) if within(s[k], wr)]
        spread = full.spread_percent
        verdict = ("undetermined" if spread is None else
                   "model leaves W/R open" if spread > F.VERDICT_PERCENT else f"determined to ±{spread:.1f} %")
        cells = [f"{d:g}{label}", f"{tw:g}", *(fmt(x) for x in s), fmt(res["project"][2]),
                 fmt(wr) + (f" ± {ge:.1e}" if ge is not None else ""), fmt(wn), f"{full.r_c:g}",
                 "—" if share is None else f"{share:.0%}",
                 ("—" if spread is None else f"±{spread:.1f} %") + ("" if full.spread_percent_series is None else
                                                                    f" (±{full.spread_percent_series:.1f} %)"),
                 ", ".join(f"order {k}" for k in ok) or "neither", verdict]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def datum_rows(results):
    names = [t.name for t in F.DEFAULT_TOPS]
    lines = ["| δ | θW | " + " | ".join(names) + " | λ smooth | λ oscillating |", "|" + "---|" * (len(names) + 4)]
    for (d, tw, label), res in results:
        full = res["full"]
        cells = [f"{fmt(b.W_over_R.get('slip'))} ({b.r_c:g})" if b.status is Status.OK else "—"
                 for b in full.by_datum]
        lam = [full.exponents.get(k) for k in ("smooth", "oscillating")]
        lines.append(f"| {d:g}{label} | {tw:g} | " + " | ".join(cells) + " | "
                     + " | ".join("—" if x is None else f"{x:.2f}" for x in lam) + " |")
    return lines


def rc_rows(cases):
    lines = ["| case | r_c / r_top | W/R slip, N = 16 | 32 | 64 | W/R net chars, N = 16 | 32 | 64 | in net (64) | "
             "status at 64 |", "|---|---|---|---|---|---|---|---|---|---|"]
    for label, material, hopper in cases:
        for rc in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95):
            slip, net, status, share = [], [], "", None
            for n in (16, 32, 64):
                b = size_one(material, hopper, F.TopDatum("series", 2), "curvature", rc, n // 2)
                slip.append(b.W_over_R.get("slip"))
                net.append(b.W_over_R.get("net"))
                share = b.net_share.get("slip")
                status = "OK" if b.status is Status.OK else b.message.split(" (net: ")[-1].rstrip(")")
            lines.append(f"| {label} | {rc:g} | " + " | ".join(fmt(x, 4) for x in slip) + " | "
                         + " | ".join(fmt(x, 4) for x in net) + " | " + ("—" if share is None else f"{share:.0%}")
                         + f" | {status} |")
    return lines


def replace_block(text, marker, lines):
    pattern = re.compile(rf"(<!-- {marker} -->\n).*?(<!-- /{marker} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"docs/fullfield.md has no <!-- {marker} --> block")
    return pattern.sub(lambda m: m.group(1) + "\n".join(lines) + "\n" + m.group(2), text)


def figure(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(DELTAS), figsize=(4 * len(DELTAS), 3.6), sharey=True)
    for ax, d in zip(axes, DELTAS):
        rows = [(tw, res) for (dd, tw, label), res in results if dd == d and not label]
        tws = [tw for tw, _ in rows]
        for k, style in zip(range(4), ("k:", "b--", "g-.", "m:")):
            ax.plot(tws, [np.nan if r["series"][k] is None else r["series"][k] for _, r in rows], style,
                    label=f"order {k}")
        full = [r["ref"].W_over_R.get("slip") for _, r in rows]
        lo, hi = [], []
        for _, r in rows:
            vals = [b.W_over_R.get("slip") for b in r["full"].by_datum if b.status is Status.OK]
            lo.append(min(vals) if vals else np.nan)
            hi.append(max(vals) if vals else np.nan)
        full = np.array([np.nan if v is None else v for v in full], dtype=float)
        ax.errorbar(tws, full, yerr=[full - np.array(lo), np.array(hi) - full], fmt="ro", capsize=3,
                    label="full field (range over top data)")
        ax.set_title(f"δ = {d}°, μ = 0.2")
        ax.set_xlabel("θW (deg)")
    axes[0].set_ylabel("W/R")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main():
    cases = [(d, tw, "") for d in DELTAS for tw in HALF_ANGLES] + [(40, 35, " (paper, Φ 23°)")]
    results = []
    for d, tw, label in cases:
        material = Material(d, wall_friction=23) if label else Material(d, mu=0.2)
        res = case(material, Hopper(tw))
        results.append(((d, tw, label), res))
        print(f"delta {d} thetaW {tw}{label}: r_c {res['full'].r_c} {res['ref'].W_over_R} "
              f"spread {res['full'].spread_percent} ({res['time']:.1f} s)", file=sys.stderr)
    rc_cases = [("paper (δ 40°, Φ 23°, θW 35°)", Material(40, wall_friction=23), Hopper(35)),
                ("δ 30°, μ 0.2, θW 20°", Material(30, mu=0.2), Hopper(20))]
    blocks = {"fullfield-table": table_rows(results), "fullfield-data": datum_rows(results),
              "fullfield-rc": rc_rows(rc_cases)}
    if len(sys.argv) > 1:  # a figure elsewhere; the tables printed, the docs left alone
        out = Path(sys.argv[1])
        figure(results, out)
        print("\n\n".join("\n".join(lines) for lines in blocks.values()))
        print(f"wrote {out}", file=sys.stderr)
        return
    text = DOC.read_text()
    for marker, lines in blocks.items():
        text = replace_block(text, marker, lines)
    DOC.write_text(text)
    figure(results, FIG)
    print(f"wrote {DOC} and {FIG}", file=sys.stderr)


if __name__ == "__main__":
    main()
