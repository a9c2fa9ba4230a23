"""Command-line interface: argument parsing and output only.

Exit codes: 0 success, 2 invalid input (message on stderr, no traceback),
3 no solution or the solver did not converge (message says why).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from hoppercas.ladder import METHODS
from hoppercas.model.parameters import Hopper, Material
from hoppercas.results import MAX_GRID_POINTS
from hoppercas.status import Status

__all__ = ["main"]

EXIT_OK, EXIT_INPUT, EXIT_FAILED = Status.OK.exit_code, Status.INVALID_INPUT.exit_code, Status.NOT_CONVERGED.exit_code
#: Ctrl-C: the shell's code for SIGINT (128 + 2), on every command.
EXIT_INTERRUPTED = 130
#: --method: one meaning on every command (README "Methods"); a command offers only the methods it has.
_METHOD_HELP = ("auto (default): the fast path, then IPOPT, then the shooting reference; fast: the fast path, then "
                "the reference; nlp: IPOPT on multiple shooting, then the reference; shooting: the reference; "
                "fast-only: the fast path alone, which may decline (for throughput)")
_METHOD_HELP_FIELDS = ("auto (default): IPOPT on multiple shooting, then the shooting reference; nlp: IPOPT (with its "
                       "continuations), then the reference; shooting: the reference (the fast path, and with it "
                       "fast and fast-only, exists for sizing only)")
_METHOD_HELP_DRIVERS = _METHOD_HELP + " (fast and fast-only: task size only)"
_METHOD_HELP_DESIGN = _METHOD_HELP + " (the insert sizing's, as hoppercas size; the stagnant zone and the wall " \
                                     "stresses by their defaults)"
_METHOD_HELP_MASSFLOW = ("auto (default): the shooting (CVODES + Newton on the fold), then IPOPT where its checks "
                         "fail; nlp: IPOPT, re-checked by CVODES; shooting: the shooting alone (no fast path here)")
FIELD_KEYS = ("theta_deg", "sigma0", "psi0_deg", "w", "z", "sigma1", "v_r0", "v_r1", "v_theta1")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own exit code is 2 as well; keep its usage line
        self.print_usage(sys.stderr)
        print(f"hoppercas: error: {message}", file=sys.stderr)
        sys.exit(EXIT_INPUT)


def _add_material_arguments(sub, required=True):
    g = sub.add_argument_group("material and geometry")
    g.add_argument("--delta", type=float, required=required, help="angle of internal friction, degrees")
    g.add_argument("--wall-friction", type=float, help="hopper wall friction angle, degrees")
    g.add_argument("--mu", type=float, help="hopper wall friction coefficient (instead of --wall-friction)")
    g.add_argument("--insert-wall-friction", type=float, help="insert wall friction angle, degrees "
                   "(default: as the hopper wall)")
    g.add_argument("--insert-mu", type=float, help="insert wall friction coefficient")
    g.add_argument("--half-angle", type=float, required=required, help="hopper half opening angle, degrees")
    g.add_argument("--a", type=float, default=1.0, help="distance of the origin O from the axis (default 1)")


def _add_progress_arguments(group):
    """The progress bar of the long commands: on by default, shown on a terminal only (stderr)."""
    group.add_argument("--progress", dest="progress", action="store_true", default=True,
                       help="progress bar on stderr (the default; tqdm, shown on a terminal only)")
    group.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")


def _build_parser():
    parser = _Parser(prog="hoppercas", description=__doc__.splitlines()[0])
    subs = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    solve = subs.add_parser("solve", help="stress and velocity fields on a theta grid")
    _add_material_arguments(solve)
    solve.add_argument("--points", type=int, default=41,
                       help=f"grid points from theta1 to theta2 (default 41, at most {MAX_GRID_POINTS})")
    solve.add_argument("--method", choices=("auto", "nlp", "shooting"), default="auto", help=_METHOD_HELP_FIELDS)
    solve.add_argument("--order", type=int, help="also the coefficients of every expansion order 0..K (JSON keys "
                                                 "T_rr, T_rtheta, T_thetatheta, T_phiphi, v_r, v_theta, each a "
                                                 "list over k of lists over the grid; docs/expansion.md)")
    solve.add_argument("--json", action="store_true", help="print one JSON object")

    size = subs.add_parser("size", help="insert size by the characteristics criterion (r*, R, W, W/R); "
                                        "--from sizes a table of designs")
    _add_material_arguments(size, required=False)
    batch = size.add_argument_group("a batch of designs (instead of the material and geometry flags)")
    batch.add_argument("--from", dest="designs", metavar="DESIGNS.csv",
                       help="size every row of this CSV (columns among name, delta, wall_friction, mu, "
                            "insert_wall_friction, insert_mu, half_angle, a); one output row each, with its status")
    batch.add_argument("--out", help="with --from: the output CSV, every row written as it finishes")
    batch.add_argument("--workers", type=int, default=1, help="with --from: local processes (default 1: in process)")
    batch.add_argument("--scheduler", help="with --from: a dask scheduler address (tcp://host:8786), or 'local' for a "
                                           "dask LocalCluster of --workers processes")
    _add_progress_arguments(batch)
    size.add_argument("--method", choices=METHODS, default="auto", help=_METHOD_HELP)
    size.add_argument("--order", type=int, default=2,
                      help="expansion order K (default 2: W/R of orders 0, 1, 2, the error bar of the corrected "
                           "W/R and a verdict; up to 6; 1 for orders 0 and 1 only: docs/expansion.md)")
    size.add_argument("--characteristics", choices=("stress", "velocity"), default="stress",
                      help="stress (Johanson's criterion, default) or velocity characteristics")
    size.add_argument("--json", action="store_true", help="print one JSON object")
    # --- size: time budget -----------------------------------------------------------------------
    size.add_argument("--budget", type=float, metavar="SECONDS",
                      help="a time budget that holds for every method of the ladder, the reference included "
                           "(building excluded); default: auto's 3 s, the reference finishing past it")
    size.add_argument("--past-budget", action="store_true",
                      help="with --budget: let the reference finish past it (it alone proves NO_SOLUTION)")
    # --- end size: time budget -------------------------------------------------------------------

    stagnant = subs.add_parser("stagnant", help="stagnant-zone boundary theta* (psi0 reaches 45 deg)")
    _add_material_arguments(stagnant)
    stagnant.add_argument("--method", choices=("auto", "nlp", "shooting"), default="auto", help=_METHOD_HELP_FIELDS)
    stagnant.add_argument("--json", action="store_true", help="print one JSON object")

    sw = subs.add_parser("sweep", help="sweep one parameter with continuation (fields, sizing or stagnant zone)")
    _add_material_arguments(sw, required=False)
    sw.add_argument("--task", choices=("size", "stagnant", "solve"), required=True)
    sw.add_argument("--param", choices=("mu", "wall_friction", "delta", "half_angle", "a"), required=True,
                    help="the swept parameter (angles in degrees)")
    sw.add_argument("--from", dest="start", type=float, required=True)
    sw.add_argument("--to", dest="stop", type=float, required=True)
    sw.add_argument("--steps", type=int, default=21, help="number of values, end points included (default 21)")
    sw.add_argument("--method", choices=METHODS, default="auto", help=_METHOD_HELP_DRIVERS)
    sw.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    sw.add_argument("--out", help="write the rows to this .csv or .json file")
    sw.add_argument("--plot", help="write a plot of the main outputs to this PNG")
    _add_progress_arguments(sw)
    _add_atlas_parser(subs)  # the atlas block below

    bench = subs.add_parser("bench", help="speed against error: hoppercas' methods and scipy peers")
    bench.add_argument("--quick", action="store_true", help="fewer rows; under a minute on 2 cores")
    bench.add_argument("--json", action="store_true", help="print the rows as JSON")
    bench.add_argument("--plot", help="write a Pareto plot (time vs error, log-log) to this PNG")
    bench.add_argument("--repeats", type=int, help="timing repeats (median); default 3 quick, 7 full")
    _add_progress_arguments(bench)

    _add_design_parser(subs)
    # --- massflow (Jenike's mass-flow limit of a bare cone) -------------------------------------
    mf = subs.add_parser("massflow", help="Jenike's mass-flow limit theta_max of a bare conical hopper")
    mf.add_argument("--delta", type=float, help="angle of internal friction, degrees")
    mf.add_argument("--wall-friction", type=float, help="wall friction angle, degrees")
    mf.add_argument("--mu", type=float, help="wall friction coefficient (instead of --wall-friction)")
    mf.add_argument("--half-angle", type=float, help="hopper half angle, degrees: prints the mass-flow verdict")
    mf.add_argument("--method", choices=("auto", "nlp", "shooting"), default="auto", help=_METHOD_HELP_MASSFLOW)
    mf.add_argument("--chart", help="draw the design chart (theta_max against wall friction) to this PNG")
    mf.add_argument("--json", action="store_true", help="print one JSON object")
    # --- end massflow ----------------------------------------------------------------------------
    # --- full (the full stress field by a characteristic net) ----------------------------------
    _add_full_parser(subs)
    # --- end full --------------------------------------------------------------------------------

    exp = subs.add_parser("export", help="write C sources (CasADi code generation) and a README")
    exp.add_argument("--out", required=True, help="output directory")
    exp.add_argument("--what", choices=("rhs", "stages", "sizing"), action="append",
                     help="what to export (repeatable; default all)")
    exp.add_argument("--compile", action="store_true", help="also compile each file into a shared library")
    exp.add_argument("--order", type=int, default=1, help="the exported sizing's highest order K (1-6; default 1)")
    # --- build (compile the fast path up front) --------------------------------------------------
    subs.add_parser("build", help="compile the fast path of every setting once (later runs load it)")
    # --- end build -------------------------------------------------------------------------------
    return parser


def _build(args):
    from hoppercas.tasks.sizing import prebuild

    for kind, order, compiled, seconds in prebuild():
        state = "compiled C" if compiled else "CasADi's VM (no C compiler)"
        print(f"fast path, {kind} characteristics, orders 0-{order}: {state}, {seconds:.1f} s")
    return EXIT_OK


def _inputs(args):
    material = Material(args.delta, wall_friction=args.wall_friction, mu=args.mu,
                        insert_wall_friction=args.insert_wall_friction, insert_mu=args.insert_mu)
    return material, Hopper(args.half_angle, a=args.a)  # Hopper checks SUPPORTED_RANGES


def _describe(command, material, hopper):
    """The first line of a human-readable output: what was computed for which parameters."""
    insert = ("" if material.insert_mu == material.mu else
              f", insert wall friction = {material.insert_wall_friction:g} deg")
    return (f"hoppercas {command}: delta = {material.delta:g} deg, wall friction = {material.wall_friction:g} deg "
            f"(mu = {material.mu:.6g}){insert}, half angle = {hopper.half_angle:g} deg, a = {hopper.a:g}")


def _exit_code(result) -> int:
    """The status's exit code (0 success, 3 no answer); on failure the reason on stderr."""
    if not result.success:
        print(f"hoppercas: {result.status.name}: {result.message}", file=sys.stderr)
    return result.status.exit_code


def _make_folders(*directories) -> None:
    """The one rule for missing output folders: create them (after the inputs are checked), and say so."""
    from hoppercas.files import make_directories

    for directory in directories:
        created = make_directories(directory)
        if created is not None:
            print(f"hoppercas: created directory {created}", file=sys.stderr)


def _folder_of(path) -> str:
    import os

    return os.path.dirname(os.path.abspath(path))


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def _solve(args):
    from hoppercas.tasks.fields import solve

    if not 2 <= args.points <= MAX_GRID_POINTS:
        raise ValueError(f"--points must lie in [2, {MAX_GRID_POINTS}], got {args.points}")
    material, hopper = _inputs(args)
    by_order = None
    if args.order is not None:
        from hoppercas.tasks.expansion import fields_by_order

        by_order = fields_by_order(material, hopper, order=args.order, points=args.points,
                                   method="nlp" if args.method == "nlp" else "shooting")
    t0 = time.perf_counter()
    result = solve(material, hopper, "velocity", method=args.method)
    solve_time = time.perf_counter() - t0
    d = result.diagnostics
    grid = result.on_grid(args.points) if result.stages else {}
    fields = {k: grid.get(k) for k in FIELD_KEYS}
    if args.json:
        out = dict(fields)
        out.update(bc_residuals={k: v.tolist() for k, v in result.bc_residuals.items()},
                   status=int(result.status), status_name=result.status.name, success=result.success,
                   message=result.message, method=result.method, answered_by=result.answered_by,
                   attempts=[a.as_dict() for a in result.attempts], ipopt_status=d.get("ipopt_status"),
                   iterations=d.get("iterations"), solve_time_s=solve_time)
        if by_order is not None:
            out.update({k: by_order[k] for k in ("T_rr", "T_rtheta", "T_thetatheta", "T_phiphi", "v_r", "v_theta")},
                       order=by_order["order"], reasons_by_order=by_order["reasons"])
        print(json.dumps(_json_safe(out)))
    else:
        print(_describe("solve", material, hopper))
        print(f"answered by: {result.answered_by or 'none'}; status {int(result.status)} ({result.status.name}): "
              f"{result.message}")
        if grid:
            present = [k for k in FIELD_KEYS if fields[k] is not None]
            print("".join(f"{k:>14s}" for k in present))
            for i in range(len(grid["theta_deg"])):
                print("".join(f"{fields[k][i]:14.6g}" for k in present))
            worst = result.max_bc_residual
            print(f"max boundary-condition residual: {worst:.2e}")
    return _exit_code(result)


def _size(args):
    from hoppercas.tasks.sizing import size_insert

    if args.designs is not None:
        return _size_batch(args)
    for flag in ("out", "workers", "scheduler"):
        if getattr(args, flag) != {"out": None, "workers": 1, "scheduler": None}[flag]:
            raise ValueError(f"--{flag} is for a batch: give it with --from DESIGNS.csv")
    for flag in ("delta", "half_angle"):
        if getattr(args, flag) is None:
            raise ValueError(f"--{flag.replace('_', '-')} is required (or --from DESIGNS.csv)")
    material, hopper = _inputs(args)
    budget = {} if args.budget is None else {"budget": args.budget, "past_budget": args.past_budget}
    result = size_insert(material, hopper, characteristics=args.characteristics, method=args.method,
                         order=args.order, **budget)
    out = result.as_dict()
    if args.json:
        print(json.dumps(_json_safe(out)))
    else:
        print(_describe("size", material, hopper))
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
            print("expansion error: not computed (--order 1; --order 2 or more adds it, docs/expansion.md)")
        extra = out.get("expansion_solve_time_s")  # None: the expansion came with orders 0-1 in one call
        print(f"solve time: {out['solve_time_s']:.3g} s"
              + (f" (+ {extra:.3g} s for the expansion)" if extra is not None else ""))
    return _exit_code(result)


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
    _make_folders(_folder_of(args.out))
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


def _stagnant(args):
    from hoppercas.tasks.stagnant import stagnant_zone

    material, hopper = _inputs(args)
    result = stagnant_zone(material, hopper, method=args.method)
    if args.json:
        print(json.dumps(_json_safe(result.as_dict())))
    else:
        print(_describe("stagnant", material, hopper))
        print(f"answered by {result.answered_by or 'none'}; status {int(result.status)} ({result.status.name}): "
              f"{result.message}")
        if result.success and result.has_stagnant_zone:
            print(f"stagnant zone: yes, beyond theta* = {result.theta_star_deg:.6f} deg; "
                  f"psi_w = {result.psi_w_deg:.6f} deg")
        elif result.success:  # no theta*: psi0 never reaches 45 deg (JSON: theta_star_deg = the half angle)
            print(f"stagnant zone: none; psi_w = {result.psi_w_deg:.6f} deg")
    return _exit_code(result)


_SWEEP_COLUMNS = {"size": ("W_over_R_order0", "W_over_R_order1", "r_star_order0", "r_star_order1"),
                  "stagnant": ("theta_star_deg", "psi_w_deg"),
                  "solve": ("sigma0_insert", "sigma0_mid", "sigma1_insert", "v_r1_insert")}


#: The largest sweep (``--steps``): a sweep is a line of designs; grids belong to ``atlas``.
MAX_SWEEP_STEPS = 100_000


def _sweep(args):
    import numpy as np

    from hoppercas.files import check_output_path
    from hoppercas.tasks.sweep import point_inputs, sweep, validate_method

    validate_method(args.task, args.method)  # fast and fast-only: task size only
    if not 1 <= args.steps <= MAX_SWEEP_STEPS:
        raise ValueError(f"--steps must lie in [1, {MAX_SWEEP_STEPS}], got {args.steps}")
    for flag, value in (("--from", args.start), ("--to", args.stop)):
        if not math.isfinite(value):
            raise ValueError(f"{flag} must be a finite number, got {value!r}")
    names = {"delta": args.delta, "wall_friction": args.wall_friction, "mu": args.mu,
             "insert_wall_friction": args.insert_wall_friction, "insert_mu": args.insert_mu,
             "half_angle": args.half_angle, "a": args.a}
    base = {k: v for k, v in names.items() if v is not None and k != args.param}
    for needed in ("delta", "half_angle"):
        if needed not in base and args.param != needed:
            raise ValueError(f"--{needed.replace('_', '-')} is required (it is not the swept parameter)")
    if args.param not in ("mu", "wall_friction") and "mu" not in base and "wall_friction" not in base:
        raise ValueError("--wall-friction or --mu is required (it is not the swept parameter)")
    # Every output path, and both ends of the range, are checked before any point is solved.
    if args.out:
        check_output_path(args.out, (".csv", ".json"), "--out")
    if args.plot:
        check_output_path(args.plot, (".png",), "--plot")
    for flag, value in (("--from", args.start), ("--to", args.stop)):
        try:
            point_inputs(base, args.param, value)
        except ValueError as exc:
            raise ValueError(f"{flag} {value:g} is outside the valid range: {exc}") from None
    values = np.linspace(args.start, args.stop, args.steps)
    _make_folders(*(_folder_of(p) for p in (args.out, args.plot) if p))
    try:
        result = sweep(args.task, args.param, values, base, method=args.method, workers=args.workers,
                       progress=args.progress)
    except KeyboardInterrupt:
        print("hoppercas: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    columns = _SWEEP_COLUMNS[args.task]
    print(f"hoppercas sweep: task {args.task}, {args.param} from {args.start:g} to {args.stop:g} "
          f"({args.steps} values), method {args.method}, {result.wall_time_s:.3g} s")
    print(f"{args.param:>14s}{'status':>8s}" + "".join(f"{c:>18s}" for c in columns))
    for p in result.points:
        shown = dict(p.outputs)
        if shown.get("has_stagnant_zone") is False:
            shown["theta_star_deg"] = "none"  # no theta*: the CSV/JSON keep the half angle there
        cells = "".join(f"{shown.get(c):18.8g}" if isinstance(shown.get(c), (int, float))
                        else f"{shown.get(c) or '-':>18s}" for c in columns)
        print(f"{p.value:14.6g}{p.status:8d}{cells}")
    for lim in result.limits:
        print(f"existence limit: {lim['message']}")
    if args.out:
        (result.to_json if args.out.endswith(".json") else result.to_csv)(args.out)
        print(f"wrote {args.out}")
    if args.plot:
        from hoppercas.plotting import plot_sweep

        plot_sweep(result, columns, args.plot)
        print(f"wrote {args.plot}")
    return EXIT_OK if any(p.success for p in result.points) else EXIT_FAILED


def _bench(args):
    from hoppercas.bench import format_table, format_targets, plot_pareto, rows_json, run_bench

    from hoppercas.files import check_output_path

    if args.repeats is not None and not 1 <= args.repeats <= 1000:
        raise ValueError(f"--repeats must lie in [1, 1000], got {args.repeats}")
    if args.plot:
        check_output_path(args.plot, (".png",), "--plot")  # before the bench, not after it
        _make_folders(_folder_of(args.plot))
    rows = run_bench(quick=args.quick, repeats=args.repeats, progress=args.progress)
    print(rows_json(rows) if args.json else f"{format_table(rows)}\n\n{format_targets(rows)}")
    if args.plot:
        plot_pareto(rows, args.plot)
        written = [args.plot]
        dist = [r for r in rows if r.task == "distribution"]
        if dist:  # the fast path's time per design, sorted, beside the Pareto plot
            from hoppercas.plotting import plot_fast_distribution

            written.append(plot_fast_distribution(dist[0].extra, args.plot[:-4] + "_distribution.png"))
        if not args.json:
            print("wrote " + ", ".join(written))
    return EXIT_OK


def _export(args):
    import os

    from hoppercas.codegen.compiler import compile_shared
    from hoppercas.codegen.export import WHAT, export
    from hoppercas.files import check_output_directory

    check_output_directory(args.out, "--out")
    _make_folders(args.out)
    files = export(args.out, tuple(args.what) if args.what else WHAT, order=args.order)
    for f in files:
        print(f)
    if args.compile:
        for src in (f for f in files if f.endswith(".c")):
            lib = os.path.join(os.path.dirname(src), "lib" + os.path.basename(src)[:-2] + ".so")
            try:
                print(compile_shared(src, lib, "-O2"))  # the generated Makefile's flags
            except RuntimeError as exc:
                print(f"hoppercas: {exc}", file=sys.stderr)
                return EXIT_FAILED
    return EXIT_OK


# --- design: the designer's check in physical units (hoppercas.tasks.design_check) ---------------

def _add_design_parser(subs):
    from hoppercas.model.si import FIELDS

    design = subs.add_parser("design", help="check a hopper with an insert in physical units: mass flow, insert "
                                            "size in mm, stagnant zone, wall stresses; report and drawing")
    design.add_argument("file", nargs="?", help="TOML design file (examples/design_sample.toml); the flags below "
                                                "override its values")
    g = design.add_argument_group("design fields (angles deg, lengths m, density kg/m3)")
    for section, name, unit, flag, meaning in FIELDS:
        g.add_argument(flag, dest=f"design_{section}_{name}", type=float, metavar=unit.upper().replace("/", "_"),
                       help=f"{section}.{name}: {meaning}, {unit}")
    design.add_argument("--method", choices=METHODS, default="auto", help=_METHOD_HELP_DESIGN)
    design.add_argument("--out", help="write design_report.md, design_drawing.png/.svg, design_result.json here")
    design.add_argument("--json", action="store_true", help="print one JSON object")


def _design_inputs(args):
    """The design from the file (if any) with the flags' values on top; validated once."""
    import copy

    from hoppercas.model.si import ALTERNATIVES, FIELDS, design_from_dict, read_design_file

    data = copy.deepcopy(read_design_file(args.file)) if args.file is not None else {}
    given = {(s, n): getattr(args, f"design_{s}_{n}") for s, n, _, _, _ in FIELDS
             if getattr(args, f"design_{s}_{n}") is not None}
    if args.file is None:
        if not given:
            raise ValueError("give a TOML design file or the design's flags (see hoppercas design --help)")
        for section, _, _, _, _ in FIELDS:  # so that a missing value is named by its flag
            data.setdefault(section, {})
    for (section, name), value in given.items():
        part = data.setdefault(section, {})
        if not isinstance(part, dict):
            break  # design_from_dict names the malformed section
        part[name] = value
        other = ALTERNATIVES.get((section, name))
        if other is not None and (section, other) not in given:
            part.pop(other, None)  # a flag replaces the file's alternative option (both flags: rejected)
    return design_from_dict(data, source=args.file or "command line")


def _design(args):
    from hoppercas.report import output_paths, write_outputs
    from hoppercas.tasks.design_check import check_design

    design = _design_inputs(args)
    if args.out:
        from hoppercas.files import check_output_directory

        check_output_directory(args.out, "--out")
        _make_folders(args.out)
    paths = output_paths(args.out) if args.out else None  # checked before any work starts
    check = check_design(design, method=args.method)
    written = write_outputs(check, paths) if paths else None
    if args.json:
        out = check.as_dict()
        sizing = getattr(check, "sizing", None)  # the keys every JSON output carries
        out.setdefault("status_name", Status(check.status).name)
        out.setdefault("answered_by", getattr(sizing, "answered_by", "") or "")
        out.setdefault("attempts", [a.as_dict() for a in getattr(sizing, "attempts", ())])
        if written:
            out["files"] = written["paths"]
            out["drawing_dimensions"] = written["dimensions"]
        print(json.dumps(_json_safe(out)))
    else:
        _print_design(check)
        for path in (written["paths"].values() if written else ()):
            print(f"wrote {path}")
    return _exit_code(check)


def _print_design(check):
    from hoppercas.report import dimensions, mm

    m, h = check.design.material, check.design.hopper
    print(f"hoppercas design: delta = {m.delta:g} deg, wall friction = {m.wall_friction:g} deg, density = "
          f"{m.density:g} kg/m3, half angle = {h.half_angle:g} deg, outlet {mm(h.outlet_diameter)}, "
          f"height {mm(h.height)}")
    print(f"mass flow: {check.mass_flow.verdict}")
    print(f"status {check.status}: {check.message}")
    if check.insert is not None:
        order = "with" if check.recommended_order == 1 else "without"
        print(f"insert ({order} correction): " + ", ".join(f"{k} = {mm(v)}" for k, v in dimensions(check).items()
                                                          if k not in ("D_out", "D_top", "H")))
        other = check.inserts.get(1 - check.recommended_order)
        if other is not None:
            print(f"  {'without' if check.recommended_order == 1 else 'with'} correction: 2R = "
                  f"{mm(other.base_diameter)}, W = {mm(other.gap)}, h_edge = {mm(other.bottom_height)}")
        print(f"  a = {mm(check.problem.a)}, O at {mm(check.problem.o_height)} above the outlet")
    err = "not available" if check.expansion_error is None else f"{check.expansion_error:.3g}"
    print(f"expansion-error estimate of W/R: {err}")
    if check.stagnant is not None:
        print(f"stagnant zone: {check.stagnant.message}")
    if check.wall_stresses:
        print(f"{'wall':>8s}{'height':>12s}{'r/a':>8s}{'normal kPa':>12s}{'shear kPa':>12s}")
        for w in check.wall_stresses:
            print(f"{w.wall:>8s}{mm(w.height_m):>12s}{w.r_over_a:8.3f}{w.normal_kPa:12.4g}{w.shear_kPa:12.4g}")
    for w in check.warnings:
        print(f"warning: {w}")


# --- end of the design block --------------------------------------------------------------------
# --- massflow ------------------------------------------------------------------------------------
def _massflow(args):
    from hoppercas.tasks.massflow import mass_flow_limit

    if args.chart:
        if args.delta is not None or args.wall_friction is not None or args.mu is not None:
            raise ValueError("--chart draws the whole chart: give it without --delta, --wall-friction, --mu")
        from hoppercas import plotting
        from hoppercas.files import atomic_path, check_output_path

        check_output_path(args.chart, (".png",), "--chart")
        _make_folders(_folder_of(args.chart))
        with atomic_path(args.chart) as tmp:  # a reader never sees a half-written chart
            plotting.plot_mass_flow_chart(tmp, method=args.method)
        print(f"wrote {args.chart}")
        return EXIT_OK
    if args.delta is None:
        raise ValueError("--delta is required (or --chart)")
    result = mass_flow_limit(args.delta, args.wall_friction, mu=args.mu, method=args.method,
                             half_angle=args.half_angle)
    if args.json:
        print(json.dumps(_json_safe(result.as_dict())))
    else:
        print(f"hoppercas massflow: delta = {result.delta:g} deg, wall friction = {result.wall_friction:g} deg")
        print(f"answered by {result.answered_by or 'none'}; status {int(result.status)} ({result.status.name}): "
              f"{result.message}")
        if result.success:
            closed = "undefined" if result.closed_form_deg is None else f"{result.closed_form_deg:.6f} deg"
            print(f"theta_max = {result.theta_max_deg:.6f} deg ({result.limit}); closed form theta_c = {closed}")
            if result.mass_flow is not None:
                print(f"half angle {result.half_angle:g} deg: {'mass flow' if result.mass_flow else 'no mass flow'} "
                      f"(radial stress field {'exists' if result.mass_flow else 'does not exist'})")
    return _exit_code(result)
# --- end massflow --------------------------------------------------------------------------------
# ---------------------------------------------------------------------------
# atlas: a task on a grid of parameters (hoppercas.tasks.atlas); a self-contained block
# ---------------------------------------------------------------------------

#: Values per --grid axis at most; the whole grid is bounded by hoppercas.tasks.atlas.MAX_POINTS.
ATLAS_MAX_COUNT = 100_000
_ATLAS_AXES = ("delta", "wall_friction", "mu", "insert_wall_friction", "half_angle", "a")


def _add_atlas_parser(subs):
    at = subs.add_parser("atlas", help="a task on a grid of parameters: a design atlas (.nc or .csv)")
    _add_material_arguments(at, required=False)
    at.add_argument("--task", choices=("size", "stagnant", "solve"), required=True)
    at.add_argument("--grid", action="append", required=True, metavar="AXIS=START:STOP:COUNT",
                    help=f"a grid axis, end points included (repeatable; axes: {', '.join(_ATLAS_AXES)}; "
                         f"angles in degrees); the last one is the continuation axis")
    at.add_argument("--order", type=int, default=1, help="highest order stored for size (default 1)")
    at.add_argument("--method", choices=METHODS, default="auto", help=_METHOD_HELP_DRIVERS)
    at.add_argument("--out", required=True, help="output file: .nc (netCDF) or .csv (one row per point)")
    at.add_argument("--plot", metavar="DIR", help="write contour maps (PNG) into this directory")
    at.add_argument("--workers", type=int, default=1, help="local processes (default 1: in process)")
    at.add_argument("--scheduler", help="dask scheduler address (tcp://host:8786), or 'local' for a dask "
                                        "LocalCluster of --workers processes")
    at.add_argument("--resume", action="store_true", help="reuse the chunks finished by an interrupted run "
                                                          "(kept in OUT.parts/ until the output is written)")
    _add_progress_arguments(at)


def _parse_grid(specs):
    """``AXIS=START:STOP:COUNT`` strings → ordered dict axis → values (ValueError naming the problem)."""
    import numpy as np

    grid = {}
    for spec in specs:
        name, sep, rng = spec.partition("=")
        name = name.strip().replace("-", "_")
        parts = rng.split(":")
        if not sep or len(parts) != 3:
            raise ValueError(f"--grid {spec!r}: expected AXIS=START:STOP:COUNT, e.g. delta=30:50:21")
        if name not in _ATLAS_AXES:
            raise ValueError(f"--grid {spec!r}: unknown axis {name!r}; allowed: {', '.join(_ATLAS_AXES)}")
        if name in grid or (name in ("mu", "wall_friction") and ({"mu", "wall_friction"} & set(grid))):
            raise ValueError(f"--grid {spec!r}: axis {name!r} given twice (wall_friction and mu are one axis)")
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ValueError(f"--grid {spec!r}: START and STOP must be numbers and COUNT an integer") from None
        if not (1 <= count <= ATLAS_MAX_COUNT):
            raise ValueError(f"--grid {spec!r}: COUNT must lie in [1, {ATLAS_MAX_COUNT}], got {count}")
        if count == 1 and start != stop:
            raise ValueError(f"--grid {spec!r}: COUNT 1 needs START == STOP (or use --{name.replace('_', '-')})")
        if count > 1 and start == stop:
            raise ValueError(f"--grid {spec!r}: START == STOP needs COUNT 1")
        grid[name] = np.linspace(start, stop, count)
    return grid


def _atlas(args):
    from hoppercas.tasks.atlas import MAX_POINTS
    from hoppercas.tasks.sweep import validate_method

    validate_method(args.task, args.method)  # fast and fast-only: task size only
    grid = _parse_grid(args.grid)
    total = 1
    for v in grid.values():
        total *= v.size
    if total > MAX_POINTS:
        raise ValueError(f"--grid: {total} points, more than the maximum {MAX_POINTS}")
    names = {"delta": args.delta, "wall_friction": args.wall_friction, "mu": args.mu,
             "insert_wall_friction": args.insert_wall_friction, "insert_mu": args.insert_mu,
             "half_angle": args.half_angle}
    base = {k: v for k, v in names.items() if v is not None}
    if "a" not in grid:
        base["a"] = args.a
    for k in list(base):
        if k in grid:
            raise ValueError(f"--{k.replace('_', '-')} and --grid {k}=... both given")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler not in (None, "local") and args.workers != 1:
        raise ValueError("--workers is for local processes (or --scheduler local); a remote scheduler has its own")
    try:
        return _run_atlas(args, grid, base, total)
    except ImportError as exc:  # hoppercas.tasks.atlas.MissingDependency: names the extra to install
        print(f"hoppercas: {exc}", file=sys.stderr)
        return EXIT_INPUT


def _run_atlas(args, grid, base, total):
    import collections

    from hoppercas.files import check_output_directory, check_output_path
    from hoppercas.tasks.atlas import (OUTPUT_EXTENSIONS, atlas, check_atlas_output, remove_resume_store,
                                       status_meanings, write_atlas)

    out = check_atlas_output(check_output_path(args.out, OUTPUT_EXTENSIONS, "--out"))
    if args.plot:
        check_output_directory(args.plot, "--plot")
    _make_folders(_folder_of(out), *([args.plot] if args.plot else []))
    parts = out + ".parts"
    if not args.resume:
        remove_resume_store(parts)  # a stale store of an earlier run: start afresh (--resume reuses it)
    try:
        ds = atlas(args.task, grid, base=base, order=args.order, method=args.method,
                   scheduler=args.scheduler, workers=args.workers, progress=args.progress, resume=parts)
    except KeyboardInterrupt:
        print(f"hoppercas: interrupted; finished chunks are kept in {parts}: rerun with --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    write_atlas(ds, out)
    remove_resume_store(parts)
    counts = collections.Counter(int(s) for s in ds["status"].values.ravel())
    meanings = status_meanings(args.task)
    wall = ds.attrs["wall_time_s"]
    print(f"hoppercas atlas: task {args.task}, {total} points ({' x '.join(f'{k} {v.size}' for k, v in grid.items())}),"
          f" method {args.method}, {wall:.3g} s ({total / wall:.4g} points/s); resumed lines: "
          f"{ds.attrs['lines_resumed']}")
    for code, n in sorted(counts.items()):
        print(f"  status {code:>2}: {n:>8d}  {meanings.get(code, '')}")
    print(f"wrote {out}")
    if args.plot:
        from hoppercas.plotting import plot_atlas

        for f in plot_atlas(ds, args.plot):
            print(f"wrote {f}")
    return EXIT_OK if counts.get(0) else EXIT_FAILED


# --- full: the full stress field in the gap and Johanson's criterion on it ----------------------
def _add_full_parser(subs):
    full = subs.add_parser("full", help="the full stress field by a characteristic net, and W/R on it under "
                                        "several top data (docs/fullfield.md)")
    _add_material_arguments(full)
    full.add_argument("--closure", choices=("curvature", "mean"), default="curvature",
                      help="hoop stress: T_phiphi - p = chi (T_thetatheta - p) with chi = r sin(theta)/a "
                           "(curvature, default) or chi = 0 (mean)")
    full.add_argument("--rc", type=float, default=None, help="start of the top curve on the insert wall, as a "
                                                            "fraction of r_top (default: the largest of 0.9, "
                                                            "0.8, ... 0.3 whose net reaches the insert's edge)")
    full.add_argument("--N", type=int, default=None, help="intervals along each characteristic (answers on N "
                                                          "and 2N; default 16)")
    full.add_argument("--tops", default=None, help="comma-separated top data: seriesK, jenike, perturbed (default "
                                                   "series2,series1,series3,jenike,perturbed; the first is the "
                                                   "reference)")
    full.add_argument("--no-exponents", action="store_true", help="skip the growth exponents of top perturbations")
    full.add_argument("--json", action="store_true", help="print one JSON object")


def _full_tops(text):
    from hoppercas.tasks.fullfield import DEFAULT_TOPS, TopDatum

    if text is None:
        return DEFAULT_TOPS
    tops = []
    for word in (w.strip() for w in text.split(",")):
        if word == "jenike":
            tops.append(TopDatum("jenike"))
        elif word == "perturbed":
            tops.append(TopDatum("perturbed", 2, 0.05, 1))
        elif word.startswith("series") and word[6:].isdigit():
            tops.append(TopDatum("series", int(word[6:])))
        else:
            raise ValueError(f"--tops: unknown top datum {word!r} (seriesK, jenike or perturbed)")
    return tuple(tops)


def _full(args):
    from hoppercas.tasks.fullfield import DEFAULT_N, size_full

    material, hopper = _inputs(args)
    result = size_full(material, hopper, tops=_full_tops(args.tops), closure=args.closure,
                       r_c="auto" if args.rc is None else args.rc, N=DEFAULT_N if args.N is None else args.N,
                       exponents=not args.no_exponents)
    out = result.as_dict()
    if args.json:
        print(json.dumps(_json_safe(out)))
    else:
        print(_describe("full", material, hopper))
        print(f"full field (closure {result.closure}, top curve from r_c = {result.r_c:g} r_top, N = {result.N} "
              f"and {2 * result.N}); status {int(result.status)} ({result.status.name}): {result.message}")
        print(f"{'top datum':28s}{'W/R slip (4.6)':>16s}{'grid est.':>11s}{'W/R net chars':>15s}{'grid est.':>11s}"
              f"{'in net':>8s}{'r_c':>6s}")
        for d in result.by_datum:
            cells = []
            for kind in ("slip", "net"):
                v, e = d.W_over_R.get(kind), d.grid_error.get(kind)
                cells.append(f"{v:16.5g}" if v is not None else f"{'undefined':>16s}")
                cells.append(f"{e:11.2g}" if e is not None else f"{'':>11s}")
            cells[2] = cells[2][1:]
            share = d.net_share.get("slip")
            cells.append(f"{share:8.0%}" if share is not None else f"{'':>8s}")
            cells.append(f"{d.r_c:6.2g}" if d.r_c == d.r_c else f"{'':>6s}")
            print(f"{d.top.name:28s}" + "".join(cells) + ("" if d.status is Status.OK else f"  ({d.message})"))
        spread = "undefined" if result.spread_percent is None else f"+-{result.spread_percent:.3g} %"
        series = ("undefined" if result.spread_percent_series is None else
                  f"+-{result.spread_percent_series:.3g} %")
        print(f"spread of W/R over the top data: {spread} (series data alone: {series}); verdict: W/R is "
              f"{result.verdict}")
        if result.exponents:
            print("growth of a small top perturbation (relative size ~ (r/r_c)^lambda): " + ", ".join(
                f"{k} lambda = {v:.3g}" if v is not None else f"{k} undefined" for k, v in result.exponents.items()))
    return _exit_code(result)


# --- end full ------------------------------------------------------------------------------------


def main(argv=None) -> int:
    """Entry point of the ``hoppercas`` console script; returns the exit code."""
    args = _build_parser().parse_args(argv)
    from hoppercas.codegen.cache import announce_compiles

    announce_compiles(sys.stderr)  # a first run says that it compiles the fast path, once
    handlers = {"solve": _solve, "size": _size, "stagnant": _stagnant, "sweep": _sweep, "bench": _bench,
                "export": _export, "design": _design, "massflow": _massflow, "atlas": _atlas,
                "full": _full, "build": _build}
    try:
        return handlers[args.command](args)
    except ValueError as exc:
        print(f"hoppercas: invalid input: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:  # sweep, atlas and size --from say what they kept; the rest keep nothing
        print(f"hoppercas: interrupted ({args.command})", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader stopped early (`| head`): no traceback, and no second error at exit
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
