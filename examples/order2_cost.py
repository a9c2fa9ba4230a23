"""The cost of an order-2 sizing on the fast path against an order-1 one (docs/expansion.md, "Cost").

Over the sizing designs of problems/ (families "sizing" and "design_grid") whose orders 0, 1 and 2
the fast path answers (where it says order 2 is undefined, ``size_insert`` asks the shooting
reference to confirm, a different cost; they are counted apart): the minimum of ``--repeats`` calls of ``FastSizing(order=1).solve`` and
``FastSizing(order=2).solve`` (compiled), cold (from the boundary-value guess) and warm (from the
outcome at a wall friction 0.2 deg off, as in a sweep), and of the public call ``size_insert``
with ``order=1`` and ``order=2`` (warm from the neighbour's result).  Prints the medians and the
median ratio per setting.

    python examples/order2_cost.py [--repeats 25]
"""

import argparse
import time

import numpy as np

from hoppercas import Material, size_insert
from hoppercas.methods.fast import FastSizing
from hoppercas.model.parameters import parameter_vector
from hoppercas.testing import family


def _best(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(repeats: int = 25) -> dict:
    """(setting → (order-1 times, order-2 times) in seconds, the designs counted apart, the names of
    the designs timed)."""
    f1, f2 = FastSizing("stress"), FastSizing("stress", order=2)
    times = {"FastSizing cold": ([], []), "FastSizing warm": ([], []), "size_insert warm": ([], [])}
    apart, names = [], []
    for scenario in family("sizing") + family("design_grid"):
        material, hopper = scenario.build()
        out = f2.solve(parameter_vector(material, hopper))
        if "size_velocity" in scenario.tasks or not out.success:
            continue
        if not out.order2.success:
            apart.append(f"{scenario.name} (order 2 {out.order2.status_name})")
            continue
        phi = material.wall_friction
        neighbour = Material(material.delta, wall_friction=phi - 0.2 if phi >= 0.2 else phi + 0.2)
        p, q = parameter_vector(material, hopper), parameter_vector(neighbour, hopper)
        names.append(scenario.name)
        g1, g2 = f1.solve(q), f2.solve(q)
        r1, r2 = size_insert(neighbour, hopper), size_insert(neighbour, hopper, order=2)
        for key, calls in (("FastSizing cold", (lambda: f1.solve(p), lambda: f2.solve(p))),
                           ("FastSizing warm", (lambda: f1.solve(p, g1 if g1.success else None),
                                                lambda: f2.solve(p, g2 if g2.success else None))),
                           ("size_insert warm", (lambda: size_insert(material, hopper, initial_guess=r1),
                                                 lambda: size_insert(material, hopper, order=2, initial_guess=r2)))):
            for i, call in enumerate(calls):
                times[key][i].append(_best(call, repeats))
    return times, apart, names


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=25)
    args = parser.parse_args(argv)
    times, apart, names = measure(args.repeats)
    print(f"{'setting':18s} {'designs':>7s} {'order 1 (ms)':>13s} {'order 2 (ms)':>13s} {'median ratio':>13s} "
          f"{'worst ratio':>12s}  {'above 2x':>8s}  worst design")
    for key, (one, two) in times.items():
        one, two = np.array(one), np.array(two)
        ratio = two / one
        print(f"{key:18s} {one.size:7d} {1e3 * np.median(one):13.3f} {1e3 * np.median(two):13.3f} "
              f"{np.median(ratio):13.2f} {ratio.max():12.2f}  {int(np.sum(ratio > 2)):8d}  {names[int(np.argmax(ratio))]}")
    print(f"counted apart ({len(apart)}): {', '.join(apart)}")


if __name__ == "__main__":
    main()
