"""export (C sources of the equations and the sizing) and build (the fast path compiled once)."""

from __future__ import annotations

import sys

from hoppercas.cli.errors import EXIT_FAILED, EXIT_OK
from hoppercas.cli.output import make_folders

__all__ = ["run_export", "run_build"]


def run_export(args) -> int:
    """``hoppercas export``: C sources of the equations and the sizing, and a README (compiled with --compile)."""
    import os

    from hoppercas.codegen.compiler import compile_shared
    from hoppercas.codegen.export import WHAT, export
    from hoppercas.files import check_output_directory

    check_output_directory(args.out, "--out")
    make_folders(args.out)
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


def run_build(args) -> int:
    """``hoppercas build``: compile the fast path of every setting once, so that later runs load it."""
    from hoppercas.tasks.sizing import prebuild

    for kind, order, compiled, seconds in prebuild():
        state = "compiled C" if compiled else "CasADi's VM (no C compiler)"
        print(f"fast path, {kind} characteristics, orders 0-{order}: {state}, {seconds:.1f} s")
    return EXIT_OK
