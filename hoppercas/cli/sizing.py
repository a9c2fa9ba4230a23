"""size: the insert size of one design (a table, or JSON) or of a table of designs (CSV)."""

from __future__ import annotations

import sys

from hoppercas.cli.errors import EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK, exit_code
from hoppercas.cli.inputs import problem_inputs
from hoppercas.cli.output import describe, folder_of, make_folders, print_json
from hoppercas.status import Status

__all__ = ["run_size", "order1_trust", "ORDER1_TRUST", "ORDER1_STUDY_RANGE"]


def run_size(args) -> int:
    """``hoppercas size``: one design's insert size (a table, or JSON), or ``--from`` a table of designs."""
    from hoppercas.tasks.sizing import size_insert

    if args.designs is not None:
        return _size_batch(args)
    for flag in ("out", "workers", "scheduler"):
        if getattr(args, flag) != {"out": None, "workers": 1, "scheduler": None}[flag]:
            raise ValueError(f"--{flag} is for a batch: give it with --from DESIGNS.csv")
    for flag in ("delta", "half_angle"):
        if getattr(args, flag) is None:
            raise ValueError(f"--{flag.replace('_', '-')} is required (or --from DESIGNS.csv)")
    material, hopper = problem_inputs(args)
    budget = {} if args.budget is None else {"budget": args.budget, "past_budget": args.past_budget}
    result = size_insert(material, hopper, characteristics=args.characteristics, method=args.method,
                         order=args.order, **budget)
    out = result.as_dict()
    if args.json:
        print_json(out, result)
    else:
        print(describe("size", material, hopper))
        print(f"{args.characteristics} characteristics, answered by {result.answered_by or 'none'}; status "
              f"{int(result.status)} ({result.status.name}): {result.message}")
        print(f"{'':22s}{'r*':>12s}{'R':>12s}{'W':>12s}{'W/R':>12s}{'r_wall':>12s}")
        for order, label in ((0, "without correction"), (1, "with correction")):
            row = [out[f"{k}_order{order}"] for k in ("r_star", "R", "W", "W_over_R", "r_wall")]
            print(f"{label:22s}" + "".join(f"{v:12.6g}" if v is not None else f"{'undefined':>12s}" for v in row))
        e = result.expansion
        if e is not None:
            for k in range(2, e.order + 1):
                r_star = e.r_star_by_order[k]
                R, W = e.R_by_order[k], e.W_by_order[k]
                cells = [r_star, R, W, e.W_over_R_by_order[k], e.r_wall_by_order[k]]
                print(f"{f'order {k}':22s}" + "".join(f"{v:12.6g}" if v is not None else f"{'undefined':>12s}"
                                                     for v in cells))
            error = result.expansion_error_W_over_R
            series = result.expansion_verdict
            if series == "converging":
                series += (" on one ratio of corrections (weak evidence: --order 3)" if e.order == 2 else
                           f" on {e.order - 1} ratios of corrections")
            print(f"expansion error of the corrected W/R: {'undefined' if error is None else f'{error:.3g}'}; "
                  f"verdict: {order1_trust(hopper.half_angle)}; series of orders 0..{e.order} (by {e.method}): "
                  f"{series}")
            for k, why in enumerate(e.reasons_by_order):
                if not why:
                    continue
                if k <= 1 and out[f"W_over_R_order{k}"] is not None:  # given above, by the sizing itself
                    print(f"  the expansion's own order-{k} solve failed (order {k} above is the sizing's, "
                          f"answered by {result.answered_by}): {why}")
                else:
                    print(f"  order {k} undefined: {why}")
        else:
            print(f"verdict: {order1_trust(hopper.half_angle)}; expansion error: not computed (--order 2 or more "
                  f"adds it, docs/expansion.md)")
        extra = out.get("expansion_solve_time_s")  # None: the expansion came with orders 0-1 in one call
        print(f"solve time: {out['solve_time_s']:.3g} s"
              + (f" (+ {extra:.3g} s for the expansion)" if extra is not None else ""))
    return exit_code(result)


#: How far order 1 can be trusted, from the study of docs/expansion.md (section 7, mu = 0.2, delta 30-45 deg,
#: half angle 10-40 deg, orders 0..4): (highest half angle in degrees, the verdict) in increasing order.
ORDER1_TRUST = ((20.0, "order 1 trusted to a few per cent (half angle <= 20 deg in docs/expansion.md)"),
                (34.999, "order 1 marginal (half angle 25-30 deg in docs/expansion.md: orders 3-4 move W/R "
                         "by 4-32 %)"),
                (90.0, "order 1 not to be trusted (half angle >= 35 deg in docs/expansion.md)"))


#: The half angles the study of docs/expansion.md covered, degrees.
ORDER1_STUDY_RANGE = (10.0, 40.0)


def order1_trust(half_angle: float) -> str:
    """The printed verdict on order 1: never more than the convergence study in docs/expansion.md supports."""
    verdict = next(text for top, text in ORDER1_TRUST if half_angle <= top)
    lo, hi = ORDER1_STUDY_RANGE
    if not lo <= half_angle <= hi:
        verdict += f", extrapolated: the study covers {lo:g}-{hi:g} deg"
    return verdict


def _size_batch(args):
    """``size --from DESIGNS.csv --out SIZED.csv``: one row per design, each with its status and reason."""
    import collections

    from hoppercas.files import check_output_path
    from hoppercas.tasks.batch import read_designs, size_many
    from hoppercas.tasks.sweep import positive_int

    given = [f"--{k.replace('_', '-')}" for k in ("delta", "wall_friction", "mu", "insert_wall_friction", "insert_mu",
                                                  "half_angle") if getattr(args, k) is not None]
    if given or args.a != 1.0:
        raise ValueError(f"--from sizes the designs of the file: give {', '.join(given) or '--a'} as its columns")
    if args.json:
        raise ValueError("--json is for one design; with --from the rows go to --out (CSV)")
    if args.out is None:
        raise ValueError("--from needs --out SIZED.csv")
    positive_int("--workers", args.workers, allow_none=False)
    check_output_path(args.out, (".csv",), "--out")
    designs = read_designs(args.designs)
    if not designs:
        raise ValueError(f"--from {args.designs!r}: no designs (only a header)")
    make_folders(folder_of(args.out))
    try:
        result = size_many(designs, method=args.method, order=args.order, characteristics=args.characteristics,
                           out=args.out, workers=args.workers, scheduler=args.scheduler, progress=args.progress)
    except ImportError as exc:  # hoppercas.tasks.sweep.MissingDependency: names the extra to install
        print(f"hoppercas: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"hoppercas: interrupted; the designs finished so far are in {args.out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    counts = collections.Counter(row.status for row in result.rows)
    print(f"hoppercas size: {len(result.rows)} designs from {args.designs}, method {args.method}, order {args.order}, "
          f"{result.wall_time_s:.3g} s")
    for status, n in sorted(counts.items()):
        print(f"  status {int(status)} ({status.name}): {n}")
    print(f"wrote {args.out}")
    return EXIT_OK if counts.get(Status.OK) else EXIT_FAILED
