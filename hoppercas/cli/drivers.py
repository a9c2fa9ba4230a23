"""sweep, atlas and bench: many designs, with continuation, in parallel, timed."""

from __future__ import annotations

import math
import sys

from hoppercas.cli.errors import EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK
from hoppercas.cli.output import folder_of, make_folders
from hoppercas.cli.parser import ATLAS_AXES

__all__ = ["run_sweep", "run_atlas", "run_bench", "MAX_SWEEP_STEPS", "ATLAS_MAX_COUNT"]

#: The columns of sweep's table, per task (the CSV/JSON hold every output).
_SWEEP_COLUMNS = {"size": ("W_over_R_order0", "W_over_R_order1", "r_star_order0", "r_star_order1"),
                  "stagnant": ("theta_star_deg", "psi_w_deg"),
                  "solve": ("sigma0_insert", "sigma0_mid", "sigma1_insert", "v_r1_insert")}
#: The largest sweep (``--steps``): a sweep is a line of designs; grids belong to ``atlas``.
MAX_SWEEP_STEPS = 100_000


def run_sweep(args) -> int:
    """``hoppercas sweep``: one parameter swept with continuation; a table, and the rows to --out."""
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
    make_folders(*(folder_of(p) for p in (args.out, args.plot) if p))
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


#: Values per --grid axis at most; the whole grid is bounded by hoppercas.tasks.atlas.MAX_POINTS.
ATLAS_MAX_COUNT = 100_000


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
        if name not in ATLAS_AXES:
            raise ValueError(f"--grid {spec!r}: unknown axis {name!r}; allowed: {', '.join(ATLAS_AXES)}")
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


def run_atlas(args) -> int:
    """``hoppercas atlas``: a task on a grid of parameters, written to .nc or .csv (and contour maps)."""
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
    """The atlas once its arguments are checked: outputs checked, folders made, points solved, files written."""
    import collections

    from hoppercas.files import check_output_directory, check_output_path
    from hoppercas.tasks.atlas import (OUTPUT_EXTENSIONS, atlas, check_atlas_output, remove_resume_store,
                                       status_meanings, write_atlas)

    out = check_atlas_output(check_output_path(args.out, OUTPUT_EXTENSIONS, "--out"))
    if args.plot:
        check_output_directory(args.plot, "--plot")
    make_folders(folder_of(out), *([args.plot] if args.plot else []))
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


def run_bench(args) -> int:
    """``hoppercas bench``: speed against error of the methods and scipy peers (a table, or JSON rows)."""
    from hoppercas.bench import format_table, format_targets, plot_pareto, rows_json, run_bench, write_markdown
    from hoppercas.files import check_output_path

    if args.repeats is not None and not 1 <= args.repeats <= 1000:
        raise ValueError(f"--repeats must lie in [1, 1000], got {args.repeats}")
    for flag, path, suffixes in (("--plot", args.plot, (".png",)), ("--markdown", args.markdown, (".md",))):
        if path:
            check_output_path(path, suffixes, flag)  # before the bench, not after it
            make_folders(folder_of(path))
    if args.note and not args.markdown:
        raise ValueError("--note is a line of the --markdown report: give --markdown too")
    rows = run_bench(quick=args.quick, repeats=args.repeats, progress=args.progress, hard=True if args.hard else None)
    print(rows_json(rows) if args.json else f"{format_table(rows)}\n\n{format_targets(rows)}")
    if args.markdown:
        written = write_markdown(rows, args.markdown, note=args.note)
        if not args.json:
            print(f"wrote {written}")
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
