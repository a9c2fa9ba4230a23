"""The compiled order-2 fast path under two sets of C compiler flags (docs/expansion.md, "Cost").

Compiles the order-2 Function (48 steps) with each flag set into the compile cache (distinct keys:
the flags are part of the key), then, in alternating child processes (one library per process:
two libraries with the same exported names must not share one), times one call per sizing design
of problems/ warm from a neighbour 0.2 deg off in wall friction: the minimum of ``--calls`` calls
per design, the median over the designs, ``--runs`` times each.  Also checks that both give the
same numbers.

    python examples/compile_flags.py [--runs 3] [--calls 60] [-- "-O3" "-O3 -fvisibility=hidden ..."]

Without flag sets: -O3 against the cache's flags (``DEFAULT_FLAGS``).
"""

import argparse
import json
import math
import statistics
import subprocess
import sys
import time

import numpy as np

from hoppercas.codegen.cache import DEFAULT_FLAGS

NAME = "hoppercas_fast_sizing_stress_N48_order2"


def _library(flags: str) -> str:
    from hoppercas.codegen.cache import compile_functions
    from hoppercas.methods.fast import fast_sizing_function

    fn = fast_sizing_function("stress", 48, compiled=False, order=2).function  # the Function, not compiled
    return compile_functions([fn], fn.name(), flags).path


def _time(path: str, calls: int) -> dict:
    """(in a child process) median over the designs of the fastest of ``calls`` calls, and the outputs."""
    import casadi as ca

    from hoppercas.bench_fast import designs, neighbour
    from hoppercas.methods.fast import FastSizing
    from hoppercas.model.parameters import parameter_vector

    fast = FastSizing("stress", order=2)
    fn = ca.external(NAME, path)
    buffer, call = fn.buffer()
    args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
    out = np.zeros(fn.nnz_out(0))
    for i, a in enumerate(args):
        buffer.set_arg(i, memoryview(a))
    buffer.set_res(0, memoryview(out))
    best, outputs = [], []
    for _, material, hopper in designs(0):
        guess = fast.solve(parameter_vector(neighbour(material), hopper))
        if not guess.success:
            continue
        args[0][:] = np.append(guess.unknowns, guess.order2.unknowns[-1] if guess.order2.success else math.nan)
        args[1][:] = guess.grid
        args[2][:] = parameter_vector(material, hopper)
        args[3][:] = (1e-8, 1e-12)
        args[4][:] = math.nan
        fastest = math.inf
        for _ in range(calls):
            t0 = time.perf_counter()
            call()
            fastest = min(fastest, time.perf_counter() - t0)
        best.append(fastest)
        outputs.append(out.copy())
    return {"median_us": 1e6 * statistics.median(best), "outputs": np.concatenate(outputs).tolist()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("flags", nargs="*", help="flag sets (after --), default: -O3 and DEFAULT_FLAGS")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--calls", type=int, default=60)
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.flags = args.flags or ["-O3", DEFAULT_FLAGS]
    if args.child:
        print(json.dumps(_time(args.child[0], int(args.child[1]))))
        return
    paths = []
    for flags in args.flags:
        t0 = time.perf_counter()
        paths.append(_library(flags))
        print(f"{flags!r}: {paths[-1]} ({time.perf_counter() - t0:.1f} s, compile included if not cached)")
    medians = {flags: [] for flags in args.flags}
    outputs = {}
    for _ in range(args.runs):
        for flags, path in zip(args.flags, paths):
            child = subprocess.run([sys.executable, __file__, "--child", path, str(args.calls)], capture_output=True,
                                   text=True, check=True)
            result = json.loads(child.stdout.strip().splitlines()[-1])
            medians[flags].append(result["median_us"])
            outputs[flags] = np.array(result["outputs"])
    reference = outputs[args.flags[0]]
    for flags in args.flags:
        same = np.array_equal(outputs[flags], reference, equal_nan=True)
        print(f"{flags!r}: median call {', '.join(f'{m:.1f}' for m in medians[flags])} us; "
              f"outputs {'identical to' if same else 'DIFFERENT from'} {args.flags[0]!r}")


if __name__ == "__main__":
    main()
