"""The argument definitions of every subcommand; a usage error exits with 2 (argparse's usage line, then one line).

``--method`` has one meaning on every command (README, "Methods"); a command offers only the methods it
has: the sizing commands (size, design, and sweep and atlas for their task size) all five, the field
commands (solve, stagnant) no fast path, massflow its own shooting-first ladder.
"""

from __future__ import annotations

import argparse
import sys

from hoppercas.cli.errors import EXIT_INPUT
from hoppercas.ladder import AUTO_BUDGET_S, METHODS
from hoppercas.results import MAX_GRID_POINTS

__all__ = ["build_parser", "ATLAS_AXES", "FIELD_METHODS", "MASSFLOW_METHODS", "DESCRIPTION"]

#: The first line of ``hoppercas --help``.
DESCRIPTION = "Command-line interface: argument parsing and output only."
#: The methods of the commands without the fast path (solve, stagnant).
FIELD_METHODS = ("auto", "nlp", "shooting")
#: The methods of massflow (hoppercas.tasks.massflow.METHODS).
MASSFLOW_METHODS = ("auto", "nlp", "shooting")
#: The --grid axes of atlas.
ATLAS_AXES = ("delta", "wall_friction", "mu", "insert_wall_friction", "half_angle", "a")

_METHOD_HELP = ("auto (default): the fast path, then IPOPT, then the shooting reference; fast: the fast path, then "
                "the reference; nlp: IPOPT on multiple shooting, then the reference; shooting: the reference; "
                "fast-only: the fast path alone, which may decline (for throughput)")
_METHOD_HELP_FIELDS = ("auto (default): IPOPT on multiple shooting, then the shooting reference; nlp: IPOPT (with its "
                       "continuations), then the reference; shooting: the reference (the fast path, and with it "
                       "fast and fast-only, exists for sizing only)")
_METHOD_HELP_DRIVERS = _METHOD_HELP + " (fast and fast-only: task size only)"
_METHOD_HELP_DESIGN = _METHOD_HELP + (" (the insert sizing's, as hoppercas size; the stagnant zone and the wall "
                                      "stresses by their defaults)")
_METHOD_HELP_MASSFLOW = ("auto (default): the shooting (CVODES + Newton on the fold), then IPOPT where its checks "
                         "fail; nlp: IPOPT, re-checked by CVODES; shooting: the shooting alone (no fast path here)")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own exit code is 2 as well; keep its usage line
        self.print_usage(sys.stderr)
        print(f"hoppercas: error: {message}", file=sys.stderr)
        sys.exit(EXIT_INPUT)


def build_parser() -> argparse.ArgumentParser:
    """The ``hoppercas`` parser with every subcommand; ``args.command`` names the one given."""
    parser = _Parser(prog="hoppercas", description=DESCRIPTION)
    subs = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (_add_solve, _add_size, _add_stagnant, _add_sweep, _add_atlas, _add_bench, _add_design,
                _add_massflow, _add_full, _add_export, _add_build):
        add(subs)
    return parser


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


def _add_solve(subs):
    solve = subs.add_parser("solve", help="stress and velocity fields on a theta grid")
    _add_material_arguments(solve)
    solve.add_argument("--points", type=int, default=41,
                       help=f"grid points from theta1 to theta2 (default 41, at most {MAX_GRID_POINTS})")
    solve.add_argument("--method", choices=FIELD_METHODS, default="auto", help=_METHOD_HELP_FIELDS)
    solve.add_argument("--order", type=int, help="also the coefficients of every expansion order 0..K (JSON keys "
                                                 "T_rr, T_rtheta, T_thetatheta, T_phiphi, v_r, v_theta, each a "
                                                 "list over k of lists over the grid; docs/expansion.md)")
    solve.add_argument("--json", action="store_true", help="print one JSON object")


def _add_size(subs):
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
    size.add_argument("--order", type=int, default=1,
                      help="expansion order K (default 1, as in Python: W/R of orders 0 and 1; 2 adds order 2, "
                           "the error bar of the corrected W/R and a verdict; up to 6: docs/expansion.md)")
    size.add_argument("--characteristics", choices=("stress", "velocity"), default="stress",
                      help="stress (Johanson's criterion, default) or velocity characteristics")
    size.add_argument("--json", action="store_true", help="print one JSON object")
    size.add_argument("--budget", type=float, metavar="SECONDS",
                      help="a time budget that holds for every method of the ladder, the reference included "
                           f"(building excluded); default: auto's {AUTO_BUDGET_S:g} s, the reference finishing past it")
    size.add_argument("--past-budget", action="store_true",
                      help="with --budget: let the reference finish past it (it alone proves NO_SOLUTION)")


def _add_stagnant(subs):
    stagnant = subs.add_parser("stagnant", help="stagnant-zone boundary theta* (psi0 reaches 45 deg)")
    _add_material_arguments(stagnant)
    stagnant.add_argument("--method", choices=FIELD_METHODS, default="auto", help=_METHOD_HELP_FIELDS)
    stagnant.add_argument("--json", action="store_true", help="print one JSON object")


def _add_sweep(subs):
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


def _add_atlas(subs):
    at = subs.add_parser("atlas", help="a task on a grid of parameters: a design atlas (.nc or .csv)")
    _add_material_arguments(at, required=False)
    at.add_argument("--task", choices=("size", "stagnant", "solve"), required=True)
    at.add_argument("--grid", action="append", required=True, metavar="AXIS=START:STOP:COUNT",
                    help=f"a grid axis, end points included (repeatable; axes: {', '.join(ATLAS_AXES)}; "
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


def _add_bench(subs):
    bench = subs.add_parser("bench", help="speed against error: hoppercas' methods and scipy peers")
    bench.add_argument("--quick", action="store_true", help="fewer rows and repeats: a quick check")
    bench.add_argument("--json", action="store_true", help="print the rows as JSON")
    bench.add_argument("--plot", help="write a Pareto plot (time vs error, log-log) to this PNG")
    bench.add_argument("--repeats", type=int, help="timing repeats (median); default 3 quick, 7 full")
    bench.add_argument("--hard", action="store_true",
                       help="add the hard-design distribution to a quick bench (the full bench has it)")
    bench.add_argument("--markdown", metavar="PATH.md",
                       help="write the report (when, where, targets, the table) into this Markdown file, "
                            "between its generated-part markers where it has them (e.g. docs/bench.md)")
    bench.add_argument("--note", default="", help="a line for the report's header (with --markdown)")
    _add_progress_arguments(bench)


def _add_design(subs):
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


def _add_massflow(subs):
    mf = subs.add_parser("massflow", help="Jenike's mass-flow limit theta_max of a bare conical hopper")
    mf.add_argument("--delta", type=float, help="angle of internal friction, degrees")
    mf.add_argument("--wall-friction", type=float, help="wall friction angle, degrees")
    mf.add_argument("--mu", type=float, help="wall friction coefficient (instead of --wall-friction)")
    mf.add_argument("--half-angle", type=float, help="hopper half angle, degrees: prints the mass-flow verdict")
    mf.add_argument("--method", choices=MASSFLOW_METHODS, default="auto", help=_METHOD_HELP_MASSFLOW)
    mf.add_argument("--chart", help="draw the design chart (theta_max against wall friction) to this PNG")
    mf.add_argument("--json", action="store_true", help="print one JSON object")


def _add_full(subs):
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


def _add_export(subs):
    exp = subs.add_parser("export", help="write C sources (CasADi code generation) and a README")
    exp.add_argument("--out", required=True, help="output directory")
    exp.add_argument("--what", choices=("rhs", "stages", "sizing"), action="append",
                     help="what to export (repeatable; default all)")
    exp.add_argument("--compile", action="store_true", help="also compile each file into a shared library")
    exp.add_argument("--order", type=int, default=1, help="the exported sizing's highest order K (1-6; default 1)")


def _add_build(subs):
    subs.add_parser("build", help="compile the fast path of every setting once (later runs load it)")
