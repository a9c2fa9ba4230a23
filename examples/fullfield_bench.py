"""Speed of a full-field sizing against the expansion at orders 1-3: time against error, in one run.

Writes the table between ``<!-- fullfield-bench -->`` markers of docs/fullfield.md and the figure
docs/img/fullfield_bench.png (time against error); run from the root:

    python examples/fullfield_bench.py            # about 15 s
    python examples/fullfield_bench.py out.png    # the figure to out.png, the table printed, docs untouched
    python examples/fullfield_bench.py out.png 3  # the same with 3 calls per row (a check that it runs)

The process is pinned to one core.  Every time is CPU time (``time.process_time``) of one call, over
``REPEATS`` calls after a warm-up call (compiled Functions loaded, caches of other parameters warm); the
median and the worst are reported.  Every call has fresh parameters (a new wall friction, μ + k·1e-6), so
the top datum (the closure series and its order-0 start) is recomputed each time.

Error columns: for the full field, its grid estimate |W/R(2N) − W/R(N)| / 3 (the value is 2N's; the
table's accuracy is N = 16 and 32); for the expansion, its deviation from the full field (series-2 datum,
N = 16 and 32) — on the same closure for the closure series, on (2.9) for ``size_insert``.
"""

from __future__ import annotations

import os
import re
import statistics
import sys
import time
from pathlib import Path

from hoppercas import Hopper, Material, size_insert
from hoppercas.tasks import fullfield as F

DOC = Path(__file__).resolve().parents[1] / "docs" / "fullfield.md"
FIG = DOC.parent / "img" / "fullfield_bench.png"
REPEATS = 21
CASES = ((Material(40, wall_friction=23), Hopper(35), 0.7, "paper example"),
         (Material(30, mu=0.2), Hopper(20), 0.9, "δ 30°, μ 0.2, θW 20°"))


def fresh(material, k):
    return Material(material.delta, mu=float(material.mu) + k * 1e-6)


def timed(fn, repeats=None):
    """(median, worst) CPU seconds of ``fn(k)``, k = 1 … repeats (default REPEATS), after ``fn(0)``; fn's
    last value."""
    repeats = REPEATS if repeats is None else min(repeats, REPEATS)
    fn(0)
    times = []
    for k in range(1, repeats + 1):
        t0 = time.process_time()
        value = fn(k)
        times.append(time.process_time() - t0)
    return statistics.median(times), max(times), value


def pct(x):
    return "—" if x is None else f"{100 * x:.2g} %"


def figure(points, path):
    """Time against error: one marker per method and case (points: (case, method, ms, error))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    styles = {"full": "ro", "expansion": "bs", "series": "g^"}
    cases = sorted({c for c, *_ in points})
    fills = dict(zip(cases, ("full", "none")))
    for case, kind, ms, err, label in points:
        if err is None or err <= 0:
            continue
        ax.loglog(ms, 100 * err, styles[kind], mfc=None if fills[case] == "full" else "none")
        ax.annotate(label, (ms, 100 * err), textcoords="offset points", xytext=(4, 3), fontsize=7)
    for kind, style in styles.items():
        ax.plot([], [], style, label={"full": "full field (error: grid estimate)",
                                      "expansion": "expansion, size_insert (deviation from the full field)",
                                      "series": "closure series (deviation from the full field)"}[kind])
    ax.plot([], [], "ko", label=cases[0])
    ax.plot([], [], "ko", mfc="none", label=cases[1])
    ax.set_xlabel("CPU time, median (ms)")
    ax.set_ylabel("error (%)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main():
    global REPEATS
    if len(sys.argv) > 2:
        REPEATS = int(sys.argv[2])
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        pinned = "one core"
    except (AttributeError, OSError):
        pinned = "not pinned"
    rows = ["| case | method | CPU median (ms) | worst (ms) | W/R | error (estimate) |", "|---|---|---|---|---|---|"]
    worst_table = 0.0
    points = []
    for material, hopper, rc, label in CASES:
        ref = None
        for N, refine, what in ((16, True, "N = 16 and 32 (the table's accuracy), grid estimate"),
                                (32, False, "N = 32 alone"), (16, False, "N = 16 alone")):
            def full(k, N=N, refine=refine):
                return F.size_full(fresh(material, k), hopper, tops=(F.TopDatum("series", 2),), r_c=rc, N=N,
                                   exponents=False, refine=refine)
            med, worst, out = timed(full)
            if refine:
                ref, err = out, out.grid_error / out.W_over_R
                worst_table = max(worst_table, worst)
            else:
                # the value on N alone against the reference's 2N: N = 32 is the reference's own value
                err = (ref.grid_error / ref.W_over_R if N == 2 * ref.N
                       else abs(out.W_over_R / ref.W_over_R - 1) + ref.grid_error / ref.W_over_R)
            rows.append(f"| {label} | full field, series-2 datum, r_c {rc} r_top, both definitions, {what} | "
                        f"{1e3 * med:.1f} | {1e3 * worst:.1f} | {out.W_over_R:.4f} | {pct(err)} |")
            points.append((label, "full", 1e3 * med, err, f"N={N}" + (f"+{2 * N}" if refine else "")))
        full_wr = ref.W_over_R
        for order in (1, 2, 3):
            def expansion(k, order=order):
                return size_insert(fresh(material, k), hopper, order=order).W_over_R_by_order[order]
            med, worst, v = timed(expansion, REPEATS if order < 3 else 3)
            rows.append(f"| {label} | expansion order {order} (size_insert: the fast path, else the shooting "
                        f"reference) | {1e3 * med:.2f} | {1e3 * worst:.2f} | {'undefined' if v is None else f'{v:.4f}'}"
                        f" | {'—' if v is None else pct(abs(v / full_wr - 1))} |")
            points.append((label, "expansion", 1e3 * med, None if v is None else abs(v / full_wr - 1), f"{order}"))
        for order in (1, 2, 3):
            def series(k, order=order):
                return F.series_W_over_R(fresh(material, k), hopper, order)
            med, worst, v = timed(series, 5)
            rows.append(f"| {label} | closure series order {order} (series_W_over_R, same closure) | {1e3 * med:.1f} | "
                        f"{1e3 * worst:.1f} | {v:.4f} | {pct(abs(v / full_wr - 1))} |")
            points.append((label, "series", 1e3 * med, abs(v / full_wr - 1), f"{order}"))
        print("\n".join(rows[-9:]), file=sys.stderr)
    rows.append("")
    rows.append(f"Process {pinned}; worst full-field sizing at the table's accuracy: {1e3 * worst_table:.1f} ms CPU.")
    if len(sys.argv) > 1:  # a figure elsewhere; the table printed, the docs left alone
        figure(points, Path(sys.argv[1]))
        print("\n".join(rows))
        return
    figure(points, FIG)
    text = DOC.read_text()
    pattern = re.compile(r"(<!-- fullfield-bench -->\n).*?(<!-- /fullfield-bench -->)", re.S)
    DOC.write_text(pattern.sub(lambda m: m.group(1) + "\n".join(rows) + "\n" + m.group(2), text))
    print("\n".join(rows))


if __name__ == "__main__":
    main()
