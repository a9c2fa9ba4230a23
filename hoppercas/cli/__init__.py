"""The ``hoppercas`` command line: argument parsing and output only (the work is the library's).

Exit codes: 0 success, 2 invalid input (message on stderr, no traceback), 3 no solution or the
solver did not converge (message says why), 130 interrupted (Ctrl-C).

Modules: :mod:`~hoppercas.cli.parser` (every subcommand's arguments), :mod:`~hoppercas.cli.errors`
(exit codes; a command's errors as one line), :mod:`~hoppercas.cli.output` (JSON with the status
keys, output folders), :mod:`~hoppercas.cli.inputs` (flags → Material, Hopper), and the commands:
:mod:`~hoppercas.cli.fields` (solve, stagnant, full), :mod:`~hoppercas.cli.sizing` (size),
:mod:`~hoppercas.cli.drivers` (sweep, atlas, bench), :mod:`~hoppercas.cli.design` (design, massflow),
:mod:`~hoppercas.cli.codegen` (export, build).
"""

from __future__ import annotations

import sys

from hoppercas.cli.codegen import run_build, run_export
from hoppercas.cli.design import run_design, run_massflow
from hoppercas.cli.drivers import ATLAS_MAX_COUNT, MAX_SWEEP_STEPS, run_atlas, run_bench, run_sweep
from hoppercas.cli.errors import EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK, run
from hoppercas.cli.fields import FIELD_KEYS, run_full, run_solve, run_stagnant
from hoppercas.cli.parser import build_parser
from hoppercas.cli.sizing import ORDER1_STUDY_RANGE, ORDER1_TRUST, order1_trust, run_size

__all__ = ["main", "COMMANDS", "order1_trust", "ORDER1_TRUST", "ORDER1_STUDY_RANGE", "FIELD_KEYS",
           "MAX_SWEEP_STEPS", "ATLAS_MAX_COUNT", "EXIT_OK", "EXIT_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED"]

#: Subcommand → its function (parsed arguments → exit code).
COMMANDS = {"solve": run_solve, "size": run_size, "stagnant": run_stagnant, "sweep": run_sweep, "bench": run_bench,
            "export": run_export, "design": run_design, "massflow": run_massflow, "atlas": run_atlas,
            "full": run_full, "build": run_build}


#: The commands that solve one design (or a handful): they never wait for a compilation.
FEW_DESIGNS = ("solve", "size", "stagnant", "design", "full")


def main(argv=None) -> int:
    """Entry point of the ``hoppercas`` console script and of ``python -m hoppercas``.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code (module docstring). A usage error exits with 2 from the parser itself.
    """
    args = build_parser().parse_args(argv)
    from hoppercas.codegen.cache import announce_compiles, compile_in_background

    announce_compiles(sys.stderr)  # a first run says that it compiles the fast path, once
    # A command on a few designs answers on a first run at once (CasADi's virtual machine) while the
    # fast path compiles in the background for the next run; a batch, sweep, atlas or benchmark,
    # whose many calls the compiled code pays for, waits for the compiler.
    compile_in_background(args.command in FEW_DESIGNS and not getattr(args, "designs", None))
    try:
        return run(args.command, COMMANDS[args.command], args)
    finally:  # (main may be called in a longer-lived process: leave the library's defaults behind)
        announce_compiles(None)
        compile_in_background(False)
