"""The fast path's distribution over the sizing designs of problems/ and 60 seeded random designs.

For every design the reference (shooting, CVODES rtol 1e-12) is computed, then the fast path
(hoppercas.methods.fast.FastSizing, one compiled call) from a neighbouring design's solution
(Phi - 0.2 deg): min-of-repeats time per warm sizing on one core (the machine may be shared),
the status, and the relative W/R error.  Prints one line per design, the summary against the
fast path's targets (hoppercas.bench_fast.TARGETS: at least 95 % of the designs answered by the fast
path, warm time per sizing at most 0.3 ms median, 1 ms at the 95th percentile and 2 ms worst, and a
relative W/R error of at most 1e-8), and (with --plot out.png) the sorted time distribution.  Takes
a few minutes (the references).  docs/sizing.md quotes its output.
"""

import argparse
import sys

from hoppercas.bench_fast import TARGETS, bench_rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=60, help="seeded random designs (default 60)")
    parser.add_argument("--seed", type=int, default=14)
    parser.add_argument("--repeats", type=int, default=20, help="warm calls per design; the minimum counts")
    parser.add_argument("--plot", help="write the sorted distribution of warm times to this PNG")
    args = parser.parse_args(argv)

    def show(r):
        err = "-" if r["error"] is None else f"{r['error']:.1e}"
        print(f"{r['name']:<40} ref {r['reference']}  fast {r['status']} {r['status_name']:<13} warm "
              f"{r['warm_s'] * 1e3:6.3f} ms  cold {r['cold_s'] * 1e3:6.3f} ms  err {err:>8}  est {r['estimate']:.1e}  "
              f"steps {r['steps']:3d}  homotopy {int(r['homotopy'])}  refinements {r['regrades']}", flush=True)

    out = bench_rows(n_random=args.random, seed=args.seed, repeats=args.repeats, progress=show)
    print(f"\ncounted (reference solves both orders): {out['counted']}; answered by the fast path: "
          f"{out['answered']}; compiled: {out['compiled']}")
    checks = [("share answered", out["share"], TARGETS["share"], ">=", f"{out['share'] * 100:.1f} %"),
              ("median warm time", out["median_s"], TARGETS["median_s"], "<=", f"{out['median_s'] * 1e3:.3f} ms"),
              ("p95 warm time", out["p95_s"], TARGETS["p95_s"], "<=", f"{out['p95_s'] * 1e3:.3f} ms"),
              ("worst warm time", out["worst_s"], TARGETS["worst_s"], "<=", f"{out['worst_s'] * 1e3:.3f} ms"),
              ("worst relative error", out["worst_error"], TARGETS["worst_error"], "<=", f"{out['worst_error']:.2e}")]
    for name, value, target, op, text in checks:
        met = value >= target if op == ">=" else value <= target
        print(f"  [{'met' if met else 'NOT met'}] {name}: {text} (target {op} {target:g})")
    print(f"  errors above their estimate (and the reference floor 1e-10): {out['dishonest'] or 'none'}")
    not_answered = [r for r in out["rows"] if r["counted"] and r["status"] != 0]
    for r in not_answered:
        print(f"  not answered: {r['name']} ({r['status_name']})")
    if args.plot:
        from hoppercas.plotting import plot_fast_distribution

        plot_fast_distribution(out, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
