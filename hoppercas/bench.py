"""Speed against error, for the sizing task and for each stage, with outside peers in the same run.

Error is measured against an accurate reference: hoppercas' shooting solver at rtol 1e-12
(CVODES, Adams; Newton on the boundary conditions), for W/R (both orders) and for the
fields (max over a 41-point θ grid).  Times are medians of repeats; build time is reported
apart from solve time.  Peers (need scipy; :mod:`hoppercas.bench_peers`): ``scipy.integrate.solve_bvp``
on the whole sizing BVP, and ``scipy.integrate.solve_ivp`` + ``scipy.optimize.brentq`` shooting — both
on the same equations (the CasADi Functions of :mod:`hoppercas.model.stages`, evaluated numerically).
Two rows are CPU times (:mod:`hoppercas.bench_hard`): a fresh process's ``hoppercas size``, and the
default method over the hard designs (the full bench only).  :func:`write_markdown` writes the rows
as a report (:mod:`hoppercas.bench_report`).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import asdict

import numpy as np

from hoppercas.bench_fast import TARGETS as FAST_TARGETS
from hoppercas.bench_peers import peer_rows, python_function, scipy_shooting
from hoppercas import bench_report
from hoppercas.bench_report import BenchRun, machine_info
from hoppercas.bench_rows import BenchRow, field_error, median_time, wr_error
from hoppercas.model.parameters import Hopper, Material
from hoppercas.methods.transcription import MultipleShooting

__all__ = ["BenchRow", "run_bench", "CASES", "format_table", "format_targets", "targets", "plot_pareto",
           "write_markdown", "python_function", "main"]

#: The bench cases: a typical design and a hard one (near the breakdown of the corrected curves).
CASES = {
    "typical": (dict(delta=40.0, mu=0.2), dict(half_angle=30.0)),
    "hard": (dict(delta=45.0, mu=0.2), dict(half_angle=40.0)),
}
REFERENCE = "shooting, CVODES rtol 1e-12"


# ---------------------------------------------------------------------------
# hoppercas' own methods
# ---------------------------------------------------------------------------

def _one(method, options, continuation=False):
    """A one-rung ladder: a single method with these options (the bench times methods, not the ladder)."""
    from hoppercas.ladder import Ladder, Rung

    return Ladder((Rung(method, options, continuation),), budget_s=math.inf)


def _sizing_rows(case, m, h, ref, repeats, quick):
    from hoppercas.methods.fast import FixedStepShooting
    from hoppercas.methods.ipopt import IpoptNLP
    from hoppercas.methods.shooting import Shooting
    from hoppercas.tasks.sizing import SizingSolver

    rows = []
    for rtol in ((1e-8, 1e-10) if quick else (1e-6, 1e-8, 1e-10)):
        solver = SizingSolver("stress", _one("shooting", Shooting(rtol=rtol)))
        t, res = median_time(lambda: solver.solve(m, h), repeats)
        rows.append(BenchRow("size", "shooting", f"rtol={rtol:g}", case, 0.0, t, wr_error(res, ref), None))
    # (method label, ladder, settings label, note); the first is the default, method="auto"
    settings = [("auto", "auto", "the default ladder", "fast path (method='auto'): RK6 graded-step shooting "
                 "compiled, refinement and homotopy inside; hands on to IPOPT, then shooting"),
                ("fast", _one("fast", FixedStepShooting(compiled=False)), "RK6 48 steps, CasADi VM",
                 "the same fast path in CasADi's VM (not compiled)"),
                ("fast", _one("fast", FixedStepShooting(steps=24, tolerance=1.0)), "RK6 24 steps",
                 "estimate not enforced"),
                ("nlp", "nlp", "rk4 N=30 M=8", "method='nlp': IPOPT with the CVODES re-check"),
                ("nlp", _one("nlp", IpoptNLP(MultipleShooting(N=15, substeps=5), recheck=False)),
                 "rk4 N=15 M=5", "IPOPT, no re-check")]
    if not quick:
        settings += [("fast", _one("fast", FixedStepShooting(steps=96, tolerance=1.0)), "RK6 96 steps",
                      "estimate not enforced"),
                     ("nlp", _one("nlp", IpoptNLP(MultipleShooting(N=10, integrator="collocation", substeps=2),
                                                  recheck=False)), "collocation N=10 M=2", "IPOPT, no re-check"),
                     ("nlp", _one("nlp", IpoptNLP(MultipleShooting(N=10, integrator="cvodes", substeps=1),
                                                  recheck=False)), "cvodes N=10", "IPOPT, no re-check")]
    for method, ladder, label, note in settings:
        t0 = time.perf_counter()
        solver = SizingSolver("stress", ladder)
        # warm: built solver, initial guess from a neighbouring design (mu - 0.01), as in a sweep
        neighbour = solver.solve(Material(m.delta, mu=m.mu - 0.01), h)
        build = time.perf_counter() - t0  # the solvers are built on first use: included here
        guess = neighbour if neighbour.r_star_order1 is not None else None
        t, res = median_time(lambda: solver.solve(m, h, initial_guess=guess), repeats)
        t_cold, _ = median_time(lambda: solver.solve(m, h), 1)
        answered = f"answered by {res.answered_by}" if res.answered_by else f"no answer ({res.status.name})"
        rows.append(BenchRow("size", method, label, case, build, t, wr_error(res, ref), None,
                             f"{note}; {answered}; warm from mu-0.01 (cold: {t_cold * 1e3:.2f} ms)"))
    return rows


def _stage_rows(case, m, h, repeats, quick):
    from hoppercas.methods.ipopt import FieldSolver, IpoptNLP
    from hoppercas.methods.shooting import solve_shooting

    rows = []
    for task, names in (("order0", ("sigma0", "psi0")), ("order1", ("sigma0", "psi0", "w", "z")),
                        ("velocity", None)):
        ref = solve_shooting(m, h, task, rtol=1e-12)
        if not ref.success:
            rows.append(BenchRow(task, "shooting", "rtol=1e-12", case, 0.0, math.nan, None, None, ref.message))
            continue
        names = names or ref.state_names
        t, sol = median_time(lambda: solve_shooting(m, h, task, rtol=1e-10), repeats)
        rows.append(BenchRow(task, "shooting", "rtol=1e-10", case, 0.0, t, None, field_error(sol, ref, names)))
        t0 = time.perf_counter()
        solver = FieldSolver(task, IpoptNLP(recheck=False))
        build = time.perf_counter() - t0
        solver.solve(m, h)
        t, sol = median_time(lambda: solver.solve(m, h), repeats)
        rows.append(BenchRow(task, "nlp", "rk4 N=30 M=8", case, build, t, None, field_error(sol, ref, names),
                             "cold start, no re-check"))
    return rows


def _sweep_row(repeats):
    from hoppercas.tasks.sizing import SizingSolver, size_insert

    h = Hopper(30)
    mus = np.linspace(0.0, 0.4, 100)
    solver = SizingSolver("stress", "auto")

    def run():
        guess, out = None, []
        for mu in mus:
            guess = solver.solve(Material(40, mu=float(mu)), h, initial_guess=guess)
            out.append(guess)
        return out

    # The first pass builds what the sweep needs: build time, reported apart; "warm" is every later pass.
    t0 = time.perf_counter()
    first = run()
    build = time.perf_counter() - t0
    t, results = median_time(run, max(1, repeats // 2))
    errors = [wr_error(results[k], size_insert(Material(40, mu=float(mus[k])), h, method="shooting"))
              for k in (0, 50, 99)]
    answered = Counter(r.answered_by or "none" for r in first)
    how = ", ".join(f"{n} by {k}" for k, n in sorted(answered.items()))
    return BenchRow("sweep100_mu", "auto", "the default ladder", "typical", build, t,
                    max(e for e in errors if e is not None), None,
                    f"100 sizings warm from the neighbour, delta 40, theta_W 30, mu 0..0.4 ({how}); build_s: the "
                    f"first pass")


def _distribution(quick, repeats):
    """The fast path's distribution over problems/ and seeded random designs (hoppercas.bench_fast), with the
    time of the scipy shooting peer (rtol 1e-8, its fastest setting) on every design the fast path
    answered: the ratio's median and worst over the set (designs where scipy fails are counted apart)."""
    import importlib.util

    from hoppercas.bench_fast import bench_rows, designs

    d = bench_rows(n_random=12 if quick else 60, repeats=3 if quick else 20)
    if importlib.util.find_spec("scipy") is None:
        return d
    by_name = {name: (m, h) for name, m, h in designs(12 if quick else 60)}
    ratios, failed = [], 0
    for row in d["rows"]:
        if not (row["counted"] and row["status"] == 0):
            continue
        m, h = by_name[row["name"]]
        try:
            t, _ = median_time(lambda: scipy_shooting(m, h, 1e-8), 1, min_total_s=0.0)
        except (ArithmeticError, ValueError):
            failed += 1
            continue
        ratios.append(t / row["warm_s"])
    d["scipy_ratio"] = {"median": float(np.median(ratios)) if ratios else math.nan,
                        "worst": float(np.min(ratios)) if ratios else math.nan, "designs": len(ratios),
                        "scipy_failed": failed}
    return d


def _failure_rows(repeats):
    """The time to report a failing design on the default method, over the hard family."""
    from hoppercas.tasks.sizing import SizingSolver
    from hoppercas.testing import family

    solver = SizingSolver("stress", "auto")
    rows = []
    for scenario in family("hard"):
        if scenario.expect["size"] == "OK":
            continue
        m, h = scenario.build()
        solver.solve(m, h)  # builds what the ladder needs for this design
        t, res = median_time(lambda: solver.solve(m, h), max(1, repeats // 3), min_total_s=0.0)
        rows.append(BenchRow("size_failure", "auto", scenario.name, "hard", 0.0, t, None, None,
                             f"{res.status.name} by {res.answered_by or 'none'}; declared {scenario.expect['size']}"))
    return rows


# ---------------------------------------------------------------------------
# Driver and output
# ---------------------------------------------------------------------------

def run_bench(quick: bool = False, repeats: int | None = None, include_stages: bool = True,
              distribution: bool = True, progress=False, hard: bool | None = None, fresh: bool = True) -> BenchRun:
    """All rows; ``quick`` keeps it to about a minute (fewer settings and designs, no hard-case peers).

    ``hard``: the hard-design distribution (:mod:`hoppercas.bench_hard`; minutes: its shooting
    references); default: in the full bench, not in the quick one.  ``fresh``: the fresh-process
    CPU row.  ``progress``: a bar on stderr counting the bench's parts (True: on a terminal only;
    ``"always"``).  The rows come as a :class:`~hoppercas.bench_report.BenchRun`, a list that also
    says when and where it was measured (for :func:`write_markdown`).
    """
    from hoppercas.tasks.sizing import size_insert
    from hoppercas.tasks.sweep import progress_bar

    machine, wall0, cpu0 = machine_info(), time.perf_counter(), time.process_time()
    hard = not quick if hard is None else hard
    repeats = repeats or (3 if quick else 7)
    cases = [c for c in CASES if not (quick and c == "hard")]
    bar = progress_bar(len(cases) + 2 + (0 if quick else 3) + int(distribution) + int(hard) + int(fresh), progress,
                       "bench")

    def done(part):
        if bar is not None:
            bar.set_postfix_str(part, refresh=False)
            bar.update(1)

    try:
        rows = _run_parts(quick, repeats, include_stages, distribution, cases, size_insert, done)
        rows += _user_rows(hard, fresh, done)
    finally:
        if bar is not None:
            bar.close()
    kind = "the full bench" if not quick else "the quick bench" + (" with the hard-design distribution" if hard else "")
    return BenchRun(rows, machine, f"{kind} (`hoppercas.bench.run_bench(quick={quick}, hard={hard})`)",
                    time.perf_counter() - wall0, time.process_time() - cpu0)


def _user_rows(hard, fresh, done) -> list:
    """The fresh-process CPU row and the hard-design distribution (:mod:`hoppercas.bench_hard`)."""
    from hoppercas import bench_hard

    rows = []
    if fresh:
        f = bench_hard.fresh_process_cpu()
        rows.append(BenchRow("fresh_process", "auto", f["command"], "typical", 0.0, f["cpu_s"], None, None,
                             f"CPU (user+sys) of a fresh process beyond importing hoppercas, median of {f['repeats']} "
                             f"(solve_ms: CPU ms)", extra=f))
        done("fresh process")
    if hard:
        d = bench_hard.hard_distribution()
        rows.append(BenchRow("hard_distribution", "auto", f"{d['designs']} designs", "set", 0.0, d["median_cpu_s"],
                             d["worst_error"], None,
                             f"CPU per warm size_insert: median {d['median_cpu_s'] * 1e3:.2f} ms, p99 "
                             f"{d['p99_cpu_s'] * 1e3:.1f} ms, worst {d['worst_cpu_s'] * 1e3:.1f} ms; fast path "
                             f"{d['fast_answered']}/{d['solvable']}; not by the fast path: "
                             f"{d['designs'] - d['answered_by'].get('fast', 0)}", extra=d))
        done("hard designs")
    return rows


def _run_parts(quick, repeats, include_stages, distribution, cases, size_insert, done) -> list:
    rows = []
    for case in cases:
        mkw, hkw = CASES[case]
        m, h = Material(**mkw), Hopper(**hkw)
        ref = size_insert(m, h, method="shooting")  # shooting at its default rtol 1e-12: the reference
        rows += _sizing_rows(case, m, h, ref, repeats, quick)
        rows += peer_rows(case, m, h, ref, repeats, quick)
        if include_stages and case == "typical":
            rows += _stage_rows(case, m, h, repeats, quick)
        done(f"{case} design")
    rows.append(_sweep_row(repeats))
    done("sweep")
    rows += _compiled_rows(repeats)
    done("compiled C")
    if not quick:
        rows += _failure_rows(repeats)
        done("failing designs")
    if not quick:
        from hoppercas.bench_atlas import bench_atlas

        a = bench_atlas(n=20, method="fast-only", repeats=3, workers=2, cluster=True)  # the fastest of 3: a shared VM
        rows.append(BenchRow("atlas", "fast-only", a["grid"], "set", a["cold_in_process_s"], a["per_point_ms"] * 1e-3,
                             None, None, "; ".join(f"{r['engine']}: {r['points_per_s']:.0f} points/s"
                                                   for r in a["rows"]) + f"; load average {a['load_average_before'][0]:.2f}",
                             extra=a))
        done("atlas")
    if not quick:
        from hoppercas.bench_fast import order2_cost

        cost = order2_cost(repeats=15)
        warm = cost["settings"]["FastSizing warm"]
        rows.append(BenchRow("order2_cost", "fast", f"{len(cost['designs'])} designs", "set", 0.0,
                             float(np.median(warm["order2_s"])), None, None,
                             "; ".join(f"{key}: median {s['median_ratio']:.2f}x, worst {s['worst_ratio']:.2f}x "
                                       f"({s['worst_design']}), {s['above']} above 2x"
                                       for key, s in cost["settings"].items()), extra=cost))
        done("order-2 cost")
    if not quick:
        from hoppercas.bench_fast import order_cost

        cost = order_cost(repeats=10)
        rows.append(BenchRow("order_cost", "fast", f"orders {', '.join(map(str, cost['orders']))}", "set", 0.0,
                             min(e["warm"]["orderK_s"] for e in cost["by_order"].values()), None, None,
                             "; ".join(f"order {K}: cold {e['cold']['ratio']:.2f}x, warm {e['warm']['ratio']:.2f}x "
                                       f"({len(e['designs'])} designs)" for K, e in cost["by_order"].items()),
                             extra=cost))
    if distribution:
        d = _distribution(quick, repeats)
        rows.append(BenchRow("distribution", "fast", f"{d['counted']} designs", "set", 0.0, d["median_s"],
                             d["worst_error"], None,
                             f"share {d['share']:.3f} ({d['answered']}/{d['counted']}), median {d['median_s'] * 1e3:.3f}"
                             f" ms, p95 {d['p95_s'] * 1e3:.3f} ms, worst {d['worst_s'] * 1e3:.3f} ms, worst relative "
                             f"error {d['worst_error']:.2g}; error above estimate: {d['dishonest'] or 'none'}"
                             + _ratio_note(d), extra=d))
        done("distribution")
    return rows


def _ratio_note(d) -> str:
    r = d.get("scipy_ratio")
    if not r:
        return ""
    return (f"; scipy solve_ivp+brentq (rtol 1e-8) / fast path over {r['designs']} designs: median "
            f"{r['median']:.0f}x, worst {r['worst']:.0f}x (scipy failed on {r['scipy_failed']} more)")


def _compiled_rows(repeats):
    """Row for the exported fast function compiled to C, when a C compiler is available."""
    from hoppercas.codegen.export import compiled_fast_sizing_function, evaluate_sizing
    from hoppercas.tasks.sizing import size_insert

    try:
        fn, build = compiled_fast_sizing_function()
    except (OSError, RuntimeError) as exc:  # no compiler, or compilation failed: a note in the table
        return [BenchRow("size", "compiled C", "-", "typical", 0.0, math.nan, None, None, f"unavailable: {exc}")]
    m, h = Material(**CASES["typical"][0]), Hopper(**CASES["typical"][1])
    ref = size_insert(m, h, method="shooting")
    t, (status, wr0, wr1) = median_time(lambda: evaluate_sizing(fn, m, h), repeats * 5)
    err = max(abs(wr0 - ref.W_over_R_order0), abs(wr1 - ref.W_over_R_order1)) if status == 0 else None
    return [BenchRow("size", "compiled C", "RK6 48 steps, refinement inside", "typical", build, t, err, None,
                     f"hoppercas_fast_w_over_r: the fast path with its checks, cold (status {status}), called from "
                     f"Python")]


#: The performance targets of one sizing and of a sweep (checked by the bench, never by a timed unit test).
TARGET_SOLVE_S, TARGET_ERROR, TARGET_SPEEDUP, TARGET_SWEEP_S = 10e-3, 1e-8, 50.0, 1.0
#: The default method reports a failing design within this, warm.
TARGET_FAILURE_S = 2.0


def _single_design_targets(f, rows) -> list:
    """The targets on the typical design: time and error, and the speed-up over scipy."""
    out = []
    out.append({"target": f"one sizing to <= {TARGET_ERROR:g} (relative) in W/R in <= {TARGET_SOLVE_S * 1e3:g} ms warm",
                "measured": f"{f.solve_s * 1e3:.2f} ms at {f.error_W_over_R:.2e} ({f.settings}, {f.method})",
                "met": f.solve_s <= TARGET_SOLVE_S and f.error_W_over_R <= TARGET_ERROR})
    peers = [r for r in rows if r.task == "size" and r.case == "typical" and r.method == "scipy solve_ivp+brentq"
             and r.error_W_over_R is not None and math.isfinite(r.solve_s)]
    comparable = [r for r in peers if r.error_W_over_R >= f.error_W_over_R]
    name = f">= {TARGET_SPEEDUP:g}x faster than scipy solve_ivp+brentq at equal error"
    if comparable:
        peer = min(comparable, key=lambda r: r.solve_s)
        ratio = peer.solve_s / f.solve_s
        out.append({"target": name, "measured": f"scipy {peer.settings}: {peer.solve_s * 1e3:.1f} ms at "
                                                f"{peer.error_W_over_R:.2e}; fast path {f.solve_s * 1e3:.2f} ms at "
                                                f"{f.error_W_over_R:.2e}: {ratio:.0f}x",
                    "met": ratio >= TARGET_SPEEDUP})
    else:
        out.append({"target": name, "measured": "no scipy shooting row at an error >= the fast path's", "met": False})
    return out


def _order2_targets(cost) -> list:
    """The order-2 cost target from :func:`hoppercas.bench_fast.order2_cost`: at the median of every
    setting, and per design (every design of every setting)."""
    from hoppercas.bench_fast import ORDER2_RATIO

    settings = cost["settings"]
    medians = ", ".join(f"{key} {s['median_ratio']:.2f}x" for key, s in settings.items())
    worst_key = max(settings, key=lambda k: settings[k]["worst_ratio"])
    worst = settings[worst_key]
    above = ", ".join(f"{key} {s['above']} ({s['above_solved_again']} with the order-0/1 stress solved again)"
                      for key, s in settings.items())
    return [{"target": f"an order-2 sizing within {ORDER2_RATIO:g}x of an order-1 one, at the median ("
                       f"fast path, {len(cost['designs'])} designs)", "measured": medians,
             "met": all(s["median_ratio"] <= ORDER2_RATIO for s in settings.values())},
            {"target": "... for every design",
             "measured": f"designs above {ORDER2_RATIO:g}x: {above}; worst {worst['worst_ratio']:.2f}x "
                         f"({worst_key}, {worst['worst_design']})",
             "met": all(s["above"] == 0 for s in settings.values())}]


def targets(rows) -> list:
    """The performance targets as measured in ``rows``: dicts with ``target``, ``measured``, ``met``.

    Speed-up "at equal error": the fast path against the fastest scipy shooting row (same case)
    whose W/R error is at least the fast path's (scipy is allowed to be less accurate, never
    more), so the ratio is a lower bound on the speed-up at equal error.
    """
    fast = [r for r in rows if r.task == "size" and r.case == "typical" and r.note.startswith("fast path")]
    out = []
    if fast and fast[0].error_W_over_R is not None:
        out += _single_design_targets(fast[0], rows)
    elif any(r.task == "size" for r in rows):
        out.append({"target": "fast path", "measured": "no fast-path row", "met": False})
    sweep = [r for r in rows if r.task == "sweep100_mu"]
    if sweep:
        s = sweep[0]
        out.append({"target": f"100-point mu sweep of sizing in <= {TARGET_SWEEP_S:g} s warm",
                    "measured": f"{s.solve_s:.3f} s, worst error {s.error_W_over_R:.2e}",
                    "met": s.solve_s <= TARGET_SWEEP_S and s.error_W_over_R is not None
                    and s.error_W_over_R <= TARGET_ERROR})
    dist = [r for r in rows if r.task == "distribution"]
    if dist:
        d = dist[0].extra
        for key, name, fmt in (("share", "share answered by the fast path alone", "{:.3f}"),
                               ("median_s", "median warm sizing", "{:.3g} s"), ("p95_s", "p95 warm sizing", "{:.3g} s"),
                               ("worst_s", "worst warm sizing", "{:.3g} s"),
                               ("worst_error", "worst relative error of an accepted answer", "{:.2g}")):
            goal = FAST_TARGETS[key]
            value = d[key]
            met = value >= goal if key == "share" else value <= goal
            out.append({"target": f"{name} {'>=' if key == 'share' else '<='} {goal:g} ("
                                  f"{d['counted']} designs)", "measured": fmt.format(value), "met": bool(met)})
        ratio = d.get("scipy_ratio")
        if ratio:
            out.append({"target": f"median ratio to scipy solve_ivp+brentq over the set >= {TARGET_SPEEDUP:g}x "
                                  f"({ratio['designs']} designs)",
                        "measured": f"median {ratio['median']:.0f}x, worst {ratio['worst']:.0f}x; scipy failed on "
                                    f"{ratio['scipy_failed']} more", "met": ratio["median"] >= TARGET_SPEEDUP})
    for atlas_row in (r for r in rows if r.task == "atlas"):
        out += [{**t, "target": f"{t['target']} (atlas)"} for t in atlas_row.extra["targets"]]
    for cost_row in (r for r in rows if r.task == "order_cost"):
        for K, e in cost_row.extra["by_order"].items():
            out.append({"target": f"the median fast sizing of orders 0..{K} within {K}x of an order-1 one "
                                  f"({len(e['designs'])} designs answered to order {K})",
                        "measured": f"cold {e['cold']['ratio']:.2f}x, warm {e['warm']['ratio']:.2f}x",
                        "met": e["cold"]["met"] and e["warm"]["met"]})
    for cost_row in (r for r in rows if r.task == "order2_cost"):
        out += _order2_targets(cost_row.extra)
    from hoppercas.bench_hard import fresh_targets, hard_targets

    for row in rows:
        out += fresh_targets(row.extra) if row.task == "fresh_process" else []
        out += hard_targets(row.extra) if row.task == "hard_distribution" else []
    failures = [r for r in rows if r.task == "size_failure"]
    if failures:
        worst = max(failures, key=lambda r: r.solve_s)
        out.append({"target": f"a failing design reported in <= {TARGET_FAILURE_S:g} s warm (hard family)",
                    "measured": f"worst {worst.solve_s:.3g} s ({worst.settings}: {worst.note})",
                    "met": worst.solve_s <= TARGET_FAILURE_S})
    return out


def format_targets(rows, with_lists: bool = True) -> str:
    """One line per target; ``with_lists``: then the hard designs the fast path did not answer itself."""
    from hoppercas.bench_hard import format_hard

    lines = ["targets:"]
    for t in targets(rows):
        lines.append(f"  [{'met' if t['met'] else 'NOT met'}] {t['target']}: {t['measured']}")
    if with_lists:
        lines += ["", *(format_hard(r.extra) for r in rows if r.task == "hard_distribution")]
    return "\n".join(lines).rstrip()


def format_table(rows) -> str:
    """The rows as a table whose columns are as wide as their widest cell (never run together)."""
    def cells(r):
        fmt = lambda v: f"{v:.2e}" if isinstance(v, float) else "-"  # noqa: E731
        solve = f"{r.solve_s * 1e3:.2f}" if math.isfinite(r.solve_s) else "-"
        return [r.task, r.method, r.settings, r.case, f"{r.build_s:.2f}", solve, fmt(r.error_W_over_R),
                fmt(r.error_fields), r.note]

    head = ["task", "method", "settings", "case", "build_s", "solve_ms", "err W/R", "err fields", "note"]
    body = [cells(r) for r in rows]
    widths = [max(len(row[i]) for row in [head] + body) for i in range(len(head) - 1)]
    right = {4, 5, 6, 7}  # numbers right-aligned

    def line(row):
        parts = [f"{c:>{w}}" if i in right else f"{c:<{w}}" for i, (c, w) in enumerate(zip(row, widths))]
        return "  ".join(parts + [row[-1]]).rstrip()

    header = line(head)
    return "\n".join([f"reference: {REFERENCE}", header, "-" * len(header)] + [line(row) for row in body])


def rows_json(rows) -> str:
    keys = ("task", "method", "settings", "build_s", "solve_s", "error_W_over_R", "error_fields")
    return json.dumps([{**{k: asdict(r)[k] for k in keys}, "case": r.case, "note": r.note} for r in rows],
                      default=lambda o: None)


def plot_pareto(rows, out):
    """Solve time against W/R error, log-log, one marker per method (sizing rows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.8))
    methods = sorted({r.method for r in rows if r.task == "size"})
    for method, marker in zip(methods, "osD^v<>ph*"):
        pts = [(r.solve_s, max(r.error_W_over_R, 1e-16)) for r in rows
               if r.task == "size" and r.method == method and r.error_W_over_R is not None and
               math.isfinite(r.solve_s)]
        if pts:
            ax.loglog(*zip(*pts), marker, ls="none", label=method)
    ax.set_xlabel("solve time per sizing (s, median)")
    ax.set_ylabel("max relative error in W/R (orders 0 and 1)")
    ax.set_title(f"Sizing: speed against error (reference: {REFERENCE})", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    from hoppercas.files import atomic_path

    with atomic_path(out) as tmp:  # a failed write leaves no half-written plot
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out


def write_markdown(rows, path, note: str = "") -> str:
    """Write the report of ``rows`` to ``path`` (:func:`hoppercas.bench_report.write_markdown`, between
    its markers), with this bench's targets and table."""
    return bench_report.write_markdown(rows, path, note, targets=format_targets(rows, with_lists=False),
                                       table=format_table(rows))


def main(argv=None) -> int:
    """``python -m hoppercas.bench [--quick] [--hard] [--markdown PATH]``: the bench, its table and targets."""
    import argparse

    parser = argparse.ArgumentParser(description="speed against error: hoppercas' methods and scipy peers")
    parser.add_argument("--quick", action="store_true", help="fewer rows, no hard-design distribution")
    parser.add_argument("--hard", action="store_true", help="the hard-design distribution in the quick bench too")
    parser.add_argument("--repeats", type=int, help="timing repeats (median); default 3 quick, 7 full")
    parser.add_argument("--markdown", help="write the report (markdown) to this file, between its markers if any")
    parser.add_argument("--note", default="", help="a line for the report's header")
    args = parser.parse_args(argv)
    if args.markdown:
        from hoppercas.files import check_output_path

        check_output_path(args.markdown, (".md",), "--markdown")
    rows = run_bench(quick=args.quick, repeats=args.repeats, hard=True if args.hard else None, progress=True)
    print(f"{format_table(rows)}\n\n{format_targets(rows)}")
    if args.markdown:
        print(f"wrote {write_markdown(rows, args.markdown, note=args.note)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
