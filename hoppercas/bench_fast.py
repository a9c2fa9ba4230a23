"""The fast path's distribution over many designs: share answered, time, error (docs/sizing.md).

:func:`bench_rows` runs :class:`hoppercas.methods.fast.FastSizing` on the sizing designs of
``problems/`` (families ``sizing`` and ``design_grid``, stress characteristics) and on seeded
random designs (δ 10–60°, Φ uniform in [0, δ], θW 5–60°), and compares every accepted W/R with
the shooting reference (CVODES, rtol 1e-12).  Only designs the reference solves (both orders)
count.  Times are per warm sizing (from the solution of a neighbouring design, Φ − 0.2°), the
minimum over ``repeats`` calls, on one core: the machine may be shared, and the minimum is the
least disturbed measurement.
"""

from __future__ import annotations

import math
import time

import numpy as np

from hoppercas.model.parameters import Hopper, Material, parameter_vector

__all__ = ["bench_rows", "designs", "neighbour", "TARGETS", "order2_cost", "format_order2_cost", "ORDER2_RATIO",
           "order_cost", "format_order_cost", "COST_ORDERS"]

#: The targets of the fast path's distribution (checked by the bench, never by a timed unit test).
TARGETS = {"share": 0.95, "median_s": 0.3e-3, "p95_s": 1e-3, "worst_s": 2e-3, "worst_error": 1e-8}


def designs(n_random: int = 60, seed: int = 14) -> list:
    """(name, Material, Hopper) of the problems/ sizing designs and ``n_random`` seeded random ones."""
    from hoppercas import testing as problems

    out = []
    for family in ("sizing", "design_grid"):
        for scenario in problems.family(family):
            if "size" in scenario.tasks:
                out.append((scenario.name, *scenario.build()))
    rng = np.random.default_rng(seed)
    for i in range(n_random):
        delta = rng.uniform(10, 60)
        phi = rng.uniform(0, delta)
        theta_w = rng.uniform(5, 60)
        out.append((f"random{i:03d}_d{delta:.1f}_phi{phi:.1f}_tw{theta_w:.1f}",
                    Material(delta, wall_friction=phi), Hopper(theta_w)))
    return out


def neighbour(material: Material, step: float = 0.2) -> Material:
    """The warm start's design: ``material`` with the wall friction ``step`` degrees lower (higher
    where that would be negative), as a neighbour in a sweep."""
    phi = material.wall_friction
    return Material(material.delta, wall_friction=phi - step if phi >= step else phi + step)


#: Calls per block of :func:`timed` when it times several functions.
TIMING_BLOCK = 5


def timed(*fns, repeats):
    """The minimum time of ``repeats`` calls of each of ``fns`` and its last value: [(best_s, value)].

    With several functions, blocks of :data:`TIMING_BLOCK` calls of each in turn, so that every
    minimum comes from the same stretch of time (this VM's speed drifts, and two runs of calls one
    after the other can see different speeds), each from calls after its own (a block's first call
    may find the caches holding another function's code)."""
    best, values = [math.inf] * len(fns), [None] * len(fns)
    block = TIMING_BLOCK if len(fns) > 1 else repeats
    for start in range(0, repeats, block):
        for i, fn in enumerate(fns):
            for _ in range(min(block, repeats - start)):
                t0 = time.perf_counter()
                values[i] = fn()
                best[i] = min(best[i], time.perf_counter() - t0)
    return list(zip(best, values))


def bench_rows(n_random: int = 60, seed: int = 14, repeats: int = 20, kind: str = "stress", settings=None,
               reference_floor: float = 1e-10, progress=None, design_list=None) -> dict:
    """Share answered, time and error of the fast path over :func:`designs` (or ``design_list``).

    Parameters
    ----------
    n_random, seed : int
        How many seeded random designs besides those of problems/.
    design_list : list of (name, Material, Hopper), optional
        These designs instead of :func:`designs` (``n_random`` and ``seed`` then unused).
    repeats : int
        Warm calls per design; the minimum is reported.
    settings : FixedStepShooting, optional
    reference_floor : float
        Relative accuracy of the reference itself: an error below ``reference_floor * |W/R|`` is
        not held against the estimate (``honest`` below).
    progress : callable, optional
        Called with each design's row.

    Returns
    -------
    dict
        ``share`` (answered / counted), ``median_s``, ``p95_s``, ``worst_s`` (warm, over the
        answered designs), ``worst_error`` (relative, over the answered), ``dishonest`` (answered
        designs whose error exceeds their estimate and the floor), ``counted``, ``answered``,
        ``rows``: per design ``name``, ``delta``, ``phi``, ``theta_w``, ``status`` (fast path),
        ``status_name``, ``reference`` (its status), ``warm_s``, ``cold_s``, ``error`` (relative),
        ``estimate`` (relative), ``steps``, ``homotopy``, ``regrades``.
    """
    from hoppercas.methods.fast import FastSizing
    from hoppercas.tasks.sizing import size_insert

    fast = FastSizing(kind, settings)
    rows = []
    for name, material, hopper in designs(n_random, seed) if design_list is None else design_list:
        ref = size_insert(material, hopper, characteristics=kind, method="shooting")
        p = parameter_vector(material, hopper)
        phi = material.wall_friction
        near = fast.solve(parameter_vector(neighbour(material), hopper))
        [(cold_s, _)] = timed(lambda: fast.solve(p), repeats=max(1, repeats // 4))
        guess = near if near.success else None
        [(warm_s, out)] = timed(lambda: fast.solve(p, guess), repeats=repeats)
        row = {"name": name, "delta": material.delta, "phi": phi, "theta_w": hopper.half_angle,
               "status": out.status, "status_name": out.status_name, "reference": ref.status, "warm_s": warm_s,
               "cold_s": cold_s, "error": None, "estimate": float(np.max(out.relative_estimates)),
               "steps": out.steps, "homotopy": out.homotopy, "regrades": out.regrades, "counted": ref.success}
        if ref.success and out.success:
            exact = np.array([ref.W_over_R_order0, ref.W_over_R_order1])
            relative = np.abs(out.W_over_R - exact) / np.abs(exact)
            row["error"] = float(np.max(relative))
            row["honest"] = bool(np.all(relative <= np.maximum(out.relative_estimates, reference_floor)))
        rows.append(row)
        if progress is not None:
            progress(row)
    counted = [r for r in rows if r["counted"]]
    answered = [r for r in counted if r["status"] == 0]
    times = np.array([r["warm_s"] for r in answered]) if answered else np.array([math.nan])
    return {"share": len(answered) / len(counted) if counted else math.nan,
            "median_s": float(np.median(times)), "p95_s": float(np.percentile(times, 95)),
            "worst_s": float(np.max(times)),
            "worst_error": max((r["error"] for r in answered), default=math.nan),
            "dishonest": [r["name"] for r in answered if not r["honest"]],
            "counted": len(counted), "answered": len(answered), "compiled": fast.compiled, "rows": rows,
            "targets": dict(TARGETS)}


#: The order-2 cost target: an order-2 sizing on the fast path within this factor of an order-1 one.
ORDER2_RATIO = 2.0
#: The settings :func:`order2_cost` times, in its output's order.
ORDER2_SETTINGS = ("FastSizing cold", "FastSizing warm", "size_insert warm")


def order2_cost(repeats: int = 15, kind: str = "stress") -> dict:
    """The cost of an order-2 sizing on the fast path against an order-1 one (docs/expansion.md, "Cost").

    Over the sizing designs of problems/ (families "sizing" and "design_grid") whose orders 0, 1
    and 2 the fast path answers (where it finds order 2 undefined or not accurate enough,
    ``size_insert`` asks the shooting reference, a different cost: those are listed apart), the
    minimum of ``repeats`` calls of ``FastSizing(order=1).solve`` and ``FastSizing(order=2).solve``
    (compiled; the two in alternating blocks of calls, so that both minima see the same stretch of
    time), cold (from the boundary-value guess) and warm (from the outcome at a wall friction
    0.2° off, as in a sweep), and of the public ``size_insert`` with ``order=1`` and ``order=2``
    (warm from the neighbour's result).

    Returns
    -------
    dict
        ``designs`` (names timed), ``apart`` (names with the order-2 status that kept them out),
        ``settings``: per name in :data:`ORDER2_SETTINGS` a dict with ``order1_s``, ``order2_s``
        (arrays over ``designs``), ``ratio`` (their quotient), ``median_ratio``, ``worst_ratio``,
        ``worst_design``, ``above`` (how many ratios exceed :data:`ORDER2_RATIO`), ``reused``
        (bool array, from the last timed order-2 call: order 2 answered on the order-1 answer's
        order-0/1 stress, ``OrderTwoOutcome.reused_stress``, for ``size_insert`` that of its fast
        path's outcome, ``SizingResult.warm_start.outcome``), ``above_solved_again`` (of ``above``,
        those where order 2 solved the stress again on a grid of its own), ``worst_reused_ratio``
        (the largest ratio where it did not; NaN if none).
    """
    from hoppercas.methods.fast import FastOutcome, FastSizing
    from hoppercas.tasks.sizing import size_insert

    f1, f2 = FastSizing(kind), FastSizing(kind, order=2)
    times = {key: ([], []) for key in ORDER2_SETTINGS}
    reused = {key: [] for key in ORDER2_SETTINGS}
    apart, names = [], []
    for name, material, hopper in designs(0):
        p = parameter_vector(material, hopper)
        out = f2.solve(p)
        if not out.success:
            continue
        if not out.order2.success:
            apart.append(f"{name} (order 2 {out.order2.status_name})")
            continue
        near = neighbour(material)
        q = parameter_vector(near, hopper)
        names.append(name)
        g1, g2 = f1.solve(q), f2.solve(q)
        g1, g2 = (g1 if g1.success else None), (g2 if g2.success else None)
        r1 = size_insert(near, hopper, characteristics=kind)
        r2 = size_insert(near, hopper, characteristics=kind, order=2)
        calls = {"FastSizing cold": (lambda: f1.solve(p), lambda: f2.solve(p)),
                 "FastSizing warm": (lambda: f1.solve(p, g1), lambda: f2.solve(p, g2)),
                 "size_insert warm": (lambda: size_insert(material, hopper, characteristics=kind, initial_guess=r1),
                                      lambda: size_insert(material, hopper, characteristics=kind, order=2,
                                                          initial_guess=r2))}
        for key, (one, two) in calls.items():
            (t1, _), (t2, last) = timed(one, two, repeats=repeats)
            times[key][0].append(t1)
            times[key][1].append(t2)
            outcome = last if isinstance(last, FastOutcome) else last.warm_start and last.warm_start.outcome
            reused[key].append(bool(outcome and outcome.order2.reused_stress))
    settings = {}
    for key, (one, two) in times.items():
        one, two = np.array(one), np.array(two)
        ratio = two / one if one.size else np.array([math.nan])
        worst = int(np.argmax(ratio)) if one.size else 0
        flags = np.array(reused[key], dtype=bool)
        settings[key] = {"order1_s": one, "order2_s": two, "ratio": ratio, "median_ratio": float(np.median(ratio)),
                         "worst_ratio": float(np.max(ratio)), "worst_design": names[worst] if names else None,
                         "above": int(np.sum(ratio > ORDER2_RATIO)), "reused": flags,
                         "above_solved_again": int(np.sum((ratio > ORDER2_RATIO) & ~flags)) if one.size else 0,
                         "worst_reused_ratio": float(np.max(ratio[flags])) if flags.any() else math.nan}
    return {"designs": names, "apart": apart, "settings": settings}


def format_order2_cost(cost: dict) -> str:
    """The table of :func:`order2_cost`: one line per setting, then the designs counted apart."""
    lines = [f"{'setting':18s} {'designs':>7s} {'order 1 (ms)':>13s} {'order 2 (ms)':>13s} {'median ratio':>13s} "
             f"{'worst ratio':>12s}  {'above 2x':>8s}  {'of them solved again':>20s}  {'worst reused':>12s}  "
             f"worst design"]
    for key, s in cost["settings"].items():
        lines.append(f"{key:18s} {s['order1_s'].size:7d} {1e3 * np.median(s['order1_s']):13.3f} "
                     f"{1e3 * np.median(s['order2_s']):13.3f} {s['median_ratio']:13.2f} {s['worst_ratio']:12.2f}  "
                     f"{s['above']:8d}  {s['above_solved_again']:20d}  {s['worst_reused_ratio']:12.2f}  "
                     f"{s['worst_design']}")
    lines.append("solved again: order 2 needed a grid of its own and solved the order-0/1 stress again on it; "
                 "worst reused: the largest ratio where order 2 ran on the order-1 answer's stress")
    lines.append(f"counted apart ({len(cost['apart'])}): {', '.join(cost['apart'])}")
    return "\n".join(lines)


#: The orders :func:`order_cost` times against order 1.
COST_ORDERS = (2, 3, 4)


def order_cost(orders=COST_ORDERS, repeats: int = 10, kind: str = "stress") -> dict:
    """The cost of a fast sizing of orders 0 … K against one of orders 0 and 1, for each K in ``orders``.

    For each K, over the sizing designs of problems/ (families "sizing" and "design_grid") whose
    orders 0 … K the fast path answers from the boundary-value guess, the minimum of ``repeats``
    calls of ``FastSizing(order=K).solve`` and of ``FastSizing(order=1).solve`` (in alternating
    blocks of calls, :func:`timed`: both minima from the same stretch of time), cold
    (boundary-value guess) and warm (from the outcome at a wall friction 0.2° off, as in a
    sweep).  The target: the median order-K sizing costs at most K times the median order-1 one,
    over the same designs.

    Returns
    -------
    dict
        ``orders``; ``by_order``: K → {``designs`` (names timed), ``apart`` (names with the first order
        not answered), and per setting "cold" / "warm" {``order1_s``, ``orderK_s`` (medians),
        ``ratio`` (their quotient), ``met`` (ratio <= K)}}.
    """
    from hoppercas.methods.fast import FastSizing

    orders = tuple(orders)
    one = FastSizing(kind)
    by_order = {}
    for K in orders:
        fast = FastSizing(kind, order=K)
        times = {setting: ([], []) for setting in ("cold", "warm")}
        names, apart = [], []
        for name, material, hopper in designs(0):
            p = parameter_vector(material, hopper)
            missing = [k for k, code in enumerate(fast.solve(p).status_by_order) if code != 0]
            if missing:
                apart.append(f"{name} (order {missing[0]})")
                continue
            q = parameter_vector(neighbour(material), hopper)
            g1, gK = one.solve(q), fast.solve(q)
            names.append(name)
            for setting, (t1, tK) in times.items():
                warm = setting == "warm"
                (b1, _), (bK, _) = timed(lambda: one.solve(p, g1 if warm else None),
                                         lambda: fast.solve(p, gK if warm else None), repeats=repeats)
                t1.append(b1)
                tK.append(bK)
        entry = {"designs": names, "apart": apart}
        for setting, (t1, tK) in times.items():
            m1 = float(np.median(t1)) if t1 else math.nan
            mK = float(np.median(tK)) if tK else math.nan
            entry[setting] = {"order1_s": m1, "orderK_s": mK, "ratio": mK / m1, "met": bool(mK <= K * m1)}
        by_order[K] = entry
    return {"orders": orders, "by_order": by_order}


def format_order_cost(cost: dict) -> str:
    """The table of :func:`order_cost`: one line per order K and setting."""
    lines = [f"{'order K':>7s} {'setting':8s} {'designs':>7s} {'order 1 (ms)':>13s} {'order K (ms)':>13s} "
             f"{'ratio':>6s} {'limit':>6s}  met"]
    for K, entry in cost["by_order"].items():
        for setting in ("cold", "warm"):
            s = entry[setting]
            lines.append(f"{K:7d} {setting:8s} {len(entry['designs']):7d} {1e3 * s['order1_s']:13.3f} "
                         f"{1e3 * s['orderK_s']:13.3f} {s['ratio']:6.2f} {K:6d}  {'yes' if s['met'] else 'no'}")
    return "\n".join(lines)
