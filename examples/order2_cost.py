"""The cost of an order-2 sizing on the fast path against an order-1 one (docs/expansion.md, "Cost").

Over the sizing designs of problems/ whose orders 0, 1 and 2 the fast path answers: the minimum of
``--repeats`` calls of ``FastSizing(order=1)`` and ``FastSizing(order=2)`` in alternating blocks,
cold and warm (from a neighbour 0.2 deg off in wall friction), and of ``size_insert`` with
``order=1`` and ``order=2`` (warm): medians, the median and worst ratio, how many designs are above
2x and how many of those solved the order-0/1 stress again on a grid of their own, and the worst
ratio where order 2 ran on the order-1 answer's stress (:func:`hoppercas.bench_fast.order2_cost`,
also a row of ``hoppercas bench``).

    python examples/order2_cost.py [--repeats 15]
"""

import argparse

from hoppercas.bench_fast import format_order2_cost, order2_cost


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    print(format_order2_cost(order2_cost(args.repeats)))


if __name__ == "__main__":
    main()
