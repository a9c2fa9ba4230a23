"""Command-line interface: argument parsing and output only.

Exit codes: 0 success, 2 invalid input (message on stderr, no traceback),
3 no solution or the solver did not converge (message says why).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from hoppercas.model.parameters import Hopper, Material

__all__ = ["main"]

EXIT_OK, EXIT_INPUT, EXIT_FAILED = 0, 2, 3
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


def _build_parser():
    parser = _Parser(prog="hoppercas", description=__doc__.splitlines()[0])
    subs = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    solve = subs.add_parser("solve", help="stress and velocity fields on a theta grid")
    _add_material_arguments(solve)
    solve.add_argument("--points", type=int, default=41, help="grid points from theta1 to theta2 (default 41)")
    solve.add_argument("--method", choices=("nlp", "shooting"), default="nlp",
                       help="nlp: multiple-shooting NLPs solved by IPOPT (default); shooting: the reference solver")
    solve.add_argument("--json", action="store_true", help="print one JSON object")

    size = subs.add_parser("size", help="insert size by the characteristics criterion (r*, R, W, W/R)")
    _add_material_arguments(size)
    size.add_argument("--method", choices=("nlp", "shooting"), default="nlp",
                      help="nlp: one NLP with r* free (default); shooting: the reference")
    size.add_argument("--characteristics", choices=("stress", "velocity"), default="stress",
                      help="stress (Johanson's criterion, default) or velocity characteristics")
    size.add_argument("--json", action="store_true", help="print one JSON object")

    stagnant = subs.add_parser("stagnant", help="stagnant-zone boundary theta* (psi0 reaches 45 deg)")
    _add_material_arguments(stagnant)
    stagnant.add_argument("--method", choices=("shooting", "nlp"), default="shooting",
                          help="solver of the order-0 fields (default shooting: robust near Phi = delta)")
    stagnant.add_argument("--json", action="store_true", help="print one JSON object")

    sw = subs.add_parser("sweep", help="sweep one parameter with continuation (fields, sizing or stagnant zone)")
    _add_material_arguments(sw, required=False)
    sw.add_argument("--task", choices=("size", "stagnant", "solve"), required=True)
    sw.add_argument("--param", choices=("mu", "wall_friction", "delta", "half_angle", "a"), required=True,
                    help="the swept parameter (angles in degrees)")
    sw.add_argument("--from", dest="start", type=float, required=True)
    sw.add_argument("--to", dest="stop", type=float, required=True)
    sw.add_argument("--steps", type=int, default=21, help="number of values, end points included (default 21)")
    sw.add_argument("--method", choices=("nlp", "shooting", "auto", "fast"), default="nlp",
                    help="nlp (default), shooting; auto/fast: the sizing fast path")
    sw.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    sw.add_argument("--out", help="write the rows to this .csv or .json file")
    sw.add_argument("--plot", help="write a plot of the main outputs to this PNG")
    sw.add_argument("--progress", action="store_true", help="progress bar on stderr (tqdm; on a terminal only)")
    _add_atlas_parser(subs)  # the atlas block below

    bench = subs.add_parser("bench", help="speed against error: hoppercas' methods and scipy peers")
    bench.add_argument("--quick", action="store_true", help="fewer rows; under a minute on 2 cores")
    bench.add_argument("--json", action="store_true", help="print the rows as JSON")
    bench.add_argument("--plot", help="write a Pareto plot (time vs error, log-log) to this PNG")
    bench.add_argument("--repeats", type=int, help="timing repeats (median); default 3 quick, 7 full")

    exp = subs.add_parser("export", help="write C sources (CasADi code generation) and a README")
    exp.add_argument("--out", required=True, help="output directory")
    exp.add_argument("--what", choices=("rhs", "stages", "sizing"), action="append",
                     help="what to export (repeatable; default all)")
    exp.add_argument("--compile", action="store_true", help="also compile each file into a shared library")
    return parser


def _inputs(args):
    material = Material(args.delta, wall_friction=args.wall_friction, mu=args.mu,
                        insert_wall_friction=args.insert_wall_friction, insert_mu=args.insert_mu)
    return material, Hopper(args.half_angle, a=args.a)


def _describe(command, material, hopper):
    """The first line of a human-readable output: what was computed for which parameters."""
    insert = ("" if material.insert_mu == material.mu else
              f", insert wall friction = {material.insert_wall_friction:g} deg")
    return (f"hoppercas {command}: delta = {material.delta:g} deg, wall friction = {material.wall_friction:g} deg "
            f"(mu = {material.mu:.6g}){insert}, half angle = {hopper.half_angle:g} deg, a = {hopper.a:g}")


def _exit_code(result) -> int:
    """0 on success; otherwise the reason on stderr and 3 (no solution / not converged)."""
    if result.success:
        return EXIT_OK
    print(f"hoppercas: {result.message}", file=sys.stderr)
    return EXIT_FAILED


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def _solve(args):
    from hoppercas.methods.shooting import solve_shooting
    from hoppercas.methods.ipopt import solve_nlp

    if args.points < 2:
        raise ValueError(f"--points must be >= 2, got {args.points}")
    material, hopper = _inputs(args)
    solver = solve_nlp if args.method == "nlp" else solve_shooting
    result = solver(material, hopper, "velocity")
    d = result.diagnostics
    grid = result.on_grid(args.points) if result.stages else {}
    fields = {k: grid.get(k) for k in FIELD_KEYS}
    if args.json:
        out = dict(fields)
        out.update(bc_residuals={k: v.tolist() for k, v in result.bc_residuals.items()},
                   status=result.status, success=result.success, message=result.message, method=result.method,
                   ipopt_status=d.get("ipopt_status"), iterations=d.get("iterations"),
                   solve_time_s=d.get("total_solve_time_s", d.get("solve_time_s")))
        print(json.dumps(_json_safe(out)))
    else:
        print(_describe("solve", material, hopper))
        print(f"method: {result.method}; status {result.status}: {result.message}; iterations {d.get('iterations')}")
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

    material, hopper = _inputs(args)
    result = size_insert(material, hopper, characteristics=args.characteristics, method=args.method)
    out = result.as_dict()
    if args.json:
        print(json.dumps(_json_safe(out)))
    else:
        print(_describe("size", material, hopper))
        print(f"{args.characteristics} characteristics, method {result.method}; status {result.status}: "
              f"{result.message}")
        print(f"{'':22s}{'r*':>12s}{'R':>12s}{'W':>12s}{'W/R':>12s}{'r_wall':>12s}")
        for order, label in ((0, "without correction"), (1, "with correction")):
            row = [out[f"{k}_order{order}"] for k in ("r_star", "R", "W", "W_over_R", "r_wall")]
            print(f"{label:22s}" + "".join(f"{v:12.6g}" if v is not None else f"{'undefined':>12s}" for v in row))
        if out["solve_time_s"] is not None:
            print(f"solve time: {out['solve_time_s']:.3g} s")
    return _exit_code(result)


def _stagnant(args):
    from hoppercas.tasks.stagnant import stagnant_zone

    material, hopper = _inputs(args)
    result = stagnant_zone(material, hopper, method=args.method)
    if args.json:
        print(json.dumps(_json_safe(result.as_dict())))
    else:
        print(_describe("stagnant", material, hopper))
        print(f"method {result.method}; status {result.status}: {result.message}")
        if result.success:
            print(f"theta* = {result.theta_star_deg:.6f} deg; stagnant zone: "
                  f"{'yes' if result.has_stagnant_zone else 'no'}; psi_w = {result.psi_w_deg:.6f} deg")
    return _exit_code(result)


_SWEEP_COLUMNS = {"size": ("W_over_R_order0", "W_over_R_order1", "r_star_order0", "r_star_order1"),
                  "stagnant": ("theta_star_deg", "psi_w_deg"),
                  "solve": ("sigma0_insert", "sigma0_mid", "sigma1_insert", "v_r1_insert")}


def _sweep(args):
    import numpy as np

    from hoppercas.tasks.sweep import sweep

    if args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    names = {"delta": args.delta, "wall_friction": args.wall_friction, "mu": args.mu,
             "insert_wall_friction": args.insert_wall_friction, "insert_mu": args.insert_mu,
             "half_angle": args.half_angle, "a": args.a}
    base = {k: v for k, v in names.items() if v is not None and k != args.param}
    for needed in ("delta", "half_angle"):
        if needed not in base and args.param != needed:
            raise ValueError(f"--{needed.replace('_', '-')} is required (it is not the swept parameter)")
    if args.param not in ("mu", "wall_friction") and "mu" not in base and "wall_friction" not in base:
        raise ValueError("--wall-friction or --mu is required (it is not the swept parameter)")
    if args.out:
        from hoppercas.tasks.sweep import check_output_path

        check_output_path(args.out, (".csv", ".json"))
    values = np.linspace(args.start, args.stop, args.steps)
    result = sweep(args.task, args.param, values, base, method=args.method, workers=args.workers,
                   progress=args.progress)
    columns = _SWEEP_COLUMNS[args.task]
    print(f"hoppercas sweep: task {args.task}, {args.param} from {args.start:g} to {args.stop:g} "
          f"({args.steps} values), method {args.method}, {result.wall_time_s:.3g} s")
    print(f"{args.param:>14s}{'status':>8s}" + "".join(f"{c:>18s}" for c in columns))
    for p in result.points:
        cells = "".join(f"{p.outputs.get(c):18.8g}" if isinstance(p.outputs.get(c), (int, float))
                        and p.outputs.get(c) is not None else f"{'-':>18s}" for c in columns)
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

    if args.repeats is not None and args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    rows = run_bench(quick=args.quick, repeats=args.repeats)
    print(rows_json(rows) if args.json else f"{format_table(rows)}\n\n{format_targets(rows)}")
    if args.plot:
        plot_pareto(rows, args.plot)
        if not args.json:
            print(f"wrote {args.plot}")
    return EXIT_OK


def _export(args):
    import os

    from hoppercas.codegen.compiler import compile_shared
    from hoppercas.codegen.export import WHAT, export

    files = export(args.out, tuple(args.what) if args.what else WHAT)
    for f in files:
        print(f)
    if args.compile:
        for src in (f for f in files if f.endswith(".c")):
            lib = os.path.join(os.path.dirname(src), "lib" + os.path.basename(src)[:-2] + ".so")
            try:
                print(compile_shared(src, lib))
            except RuntimeError as exc:
                print(f"hoppercas: {exc}", file=sys.stderr)
                return EXIT_FAILED
    return EXIT_OK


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
    at.add_argument("--method", choices=("auto", "fast", "nlp", "shooting"), default="auto")
    at.add_argument("--out", required=True, help="output file: .nc (netCDF) or .csv (one row per point)")
    at.add_argument("--plot", metavar="DIR", help="write contour maps (PNG) into this directory")
    at.add_argument("--workers", type=int, default=1, help="local processes (default 1: in process)")
    at.add_argument("--scheduler", help="dask scheduler address (tcp://host:8786), or 'local' for a dask "
                                        "LocalCluster of --workers processes")
    at.add_argument("--resume", action="store_true", help="reuse the chunks finished by an interrupted run "
                                                          "(kept in OUT.parts/ until the output is written)")
    at.add_argument("--progress", action="store_true", help="progress bar on stderr (tqdm; on a terminal only)")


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
    import os

    from hoppercas.tasks.atlas import atlas, check_atlas_output, remove_resume_store, status_meanings, write_atlas

    out = check_atlas_output(args.out)
    if args.plot:
        if os.path.exists(args.plot) and not os.path.isdir(args.plot):
            raise ValueError(f"--plot must be a directory, got the file {args.plot!r}")
        os.makedirs(args.plot, exist_ok=True)
    parts = out + ".parts"
    if not args.resume:
        remove_resume_store(parts)  # a stale store of an earlier run: start afresh (--resume reuses it)
    try:
        ds = atlas(args.task, grid, base=base, order=args.order, method=args.method,
                   scheduler=args.scheduler, workers=args.workers, progress=args.progress, resume=parts)
    except KeyboardInterrupt:
        print(f"hoppercas: interrupted; finished chunks are kept in {parts}: rerun with --resume", file=sys.stderr)
        return 130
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


def main(argv=None) -> int:
    """Entry point of the ``hoppercas`` console script; returns the exit code."""
    args = _build_parser().parse_args(argv)
    handlers = {"solve": _solve, "size": _size, "stagnant": _stagnant, "sweep": _sweep, "bench": _bench,
                "export": _export, "atlas": _atlas}
    try:
        return handlers[args.command](args)
    except ValueError as exc:
        print(f"hoppercas: invalid input: {exc}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
