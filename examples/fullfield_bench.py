"""Speed of a full-field sizing against the expansion at orders 1-3 (one core, warm processes).

Writes the table between ``<!-- fullfield-bench -->`` markers of docs/fullfield.md; run from the root:

    python examples/fullfield_bench.py

Each time is the fastest of ``REPEATS`` calls (after one warm-up call).  "fresh parameters": every call
has a new wall friction (μ + k·1e-6), so the top datum (the closure series and the order-0 start) is
recomputed; "same parameters": the datum is cached and only the net and Johanson's curves are computed.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

from hoppercas import Hopper, Material, size_insert
from hoppercas.tasks import fullfield as F

DOC = Path(__file__).resolve().parents[1] / "docs" / "fullfield.md"
REPEATS = 7
CASES = ((Material(40, wall_friction=23), Hopper(35), 0.7, "paper example"),
         (Material(30, mu=0.2), Hopper(20), 0.9, "delta 30, mu 0.2, thetaW 20"))


def best(fn, repeats=REPEATS):
    fn(0)
    times = []
    for k in range(1, repeats + 1):
        t0 = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    rows = ["| case | method | time (ms) | W/R |", "|---|---|---|---|"]
    for material, hopper, rc, label in CASES:
        def full(N, fresh):
            def run(k):
                m = Material(material.delta, mu=float(material.mu) + (k * 1e-6 if fresh else 0.0))
                out = F.size_full(m, hopper, tops=(F.TopDatum("series", 2),), r_c=rc, N=N, exponents=False,
                                  refine=False)
                run.value = out.W_over_R
            return run

        for N in (16, 32):
            for fresh in (False, True):
                fn = full(N, fresh)
                t = best(fn)
                rows.append(f"| {label} | full field, series-2 datum, r_c {rc} r_top, N = {N}, both definitions, "
                            f"{'fresh' if fresh else 'same'} parameters | {1e3 * t:.1f} | {fn.value:.4f} |")
        for order in (1, 2):
            def exp(k, order=order):
                m = Material(material.delta, mu=float(material.mu) + k * 1e-6)
                exp.value = size_insert(m, hopper, order=order).W_over_R_by_order[order]
            t = best(exp)
            rows.append(f"| {label} | expansion order {order} (size_insert, fast path) | {1e3 * t:.2f} | "
                        f"{exp.value:.4f} |")

        def exp3(k):
            m = Material(material.delta, mu=float(material.mu) + k * 1e-6)
            exp3.value = size_insert(m, hopper, order=3).W_over_R_by_order[3]
        t = best(exp3, repeats=1)
        v = exp3.value
        rows.append(f"| {label} | expansion order 3 (size_insert: the fast path where it answers, else the shooting "
                    f"reference) | {1e3 * t:.0f} | "
                    f"{'undefined' if v is None else f'{v:.4f}'} |")

        def series3(k):
            m = Material(material.delta, mu=float(material.mu) + k * 1e-6)
            series3.value = F.series_W_over_R(m, hopper, 3)
        t = best(series3, repeats=3)
        rows.append(f"| {label} | closure series order 3 (series_W_over_R) | {1e3 * t:.1f} | {series3.value:.4f} |")
        print("\n".join(rows[-9:]), file=sys.stderr)
    text = DOC.read_text()
    pattern = re.compile(r"(<!-- fullfield-bench -->\n).*?(<!-- /fullfield-bench -->)", re.S)
    DOC.write_text(pattern.sub(lambda m: m.group(1) + "\n".join(rows) + "\n" + m.group(2), text))
    print("\n".join(rows))


if __name__ == "__main__":
    main()
