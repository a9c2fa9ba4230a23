"""The default path as a user meets it: a fresh process's CPU, and the hard-design distribution.

:func:`fresh_process_cpu` runs ``hoppercas size --delta 40 --wall-friction 23 --half-angle 35``
in fresh processes (the compiled cache warm: one untimed run first) and subtracts the CPU of
``python -c "import hoppercas"``; CPU is user + system of the child (``getrusage(RUSAGE_CHILDREN)``),
the median of 5 runs of each.

:func:`hard_distribution` sizes every sizing design of ``problems/`` and a seeded random set
(:func:`hard_designs`: δ 20–55°, Φ uniform in [0, δ], θW 10–50°, and designs within 0.2° of
Φ = δ) with ``size_insert(material, hopper)``, the default method ``auto``, in one warm process:
one warm-up call first, and a call that built a solver (``build_time_s`` > 0) is made again, so
that builds are excluded.  Per design: the CPU time of the call (``time.process_time``; the
median of ``repeats`` calls where one takes under :data:`REPEAT_BELOW_S`, else one call), its
status and ``answered_by``, and the relative W/R error against the shooting reference (CVODES,
rtol 1e-12; computed once per design and process).

Run it with ``python -m hoppercas.bench_hard [--random 200] [--near 20] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from hoppercas.model.parameters import Hopper, Material

__all__ = ["FRESH_COMMAND", "TARGET_FRESH_CPU_S", "HARD_TARGETS", "fresh_process_cpu", "fresh_targets",
           "format_fresh", "problem_designs", "hard_designs", "hard_distribution", "hard_targets", "format_hard",
           "not_fast_rows", "REPEAT_BELOW_S"]

#: The command timed in a fresh process (arguments of ``hoppercas``).
FRESH_COMMAND = ("size", "--delta", "40", "--wall-friction", "23", "--half-angle", "35")
#: Its target: CPU seconds beyond those of importing hoppercas.
TARGET_FRESH_CPU_S = 0.3
#: The hard-design distribution's targets: worst CPU s of one warm sizing, share answered by the
#: fast path itself (of the designs the reference solves), worst relative W/R error of an accepted answer.
HARD_TARGETS = {"worst_cpu_s": 1.0, "fast_share": 0.99, "worst_error": 1e-8}
#: A sizing faster than this (CPU s) is timed ``repeats`` times, the median kept; a slower one once.
REPEAT_BELOW_S = 0.05


# ---------------------------------------------------------------------------
# A fresh process
# ---------------------------------------------------------------------------

def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def child_cpu_s(argv) -> float:
    """User + system CPU seconds of one run of ``argv`` (a child process, waited for); raises
    :class:`RuntimeError` if it fails."""
    before = _children_cpu_s()
    done = subprocess.run(list(argv), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False)
    cpu = _children_cpu_s() - before
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, argv))} exited with {done.returncode}: {done.stderr.strip()[-500:]}")
    return cpu


def _hoppercas_argv() -> list:
    """The ``hoppercas`` console script beside this interpreter, else ``python -m hoppercas``."""
    script = Path(sys.executable).with_name("hoppercas")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "hoppercas"]


def _cache_files() -> set:
    """The names in the compiled-function cache directory (empty if it cannot be listed)."""
    from hoppercas.codegen.cache import cache_directory

    try:
        return set(os.listdir(cache_directory()))
    except OSError:
        return set()


def fresh_process_cpu(repeats: int = 5, command=FRESH_COMMAND, max_cold: int | None = None) -> dict:
    """CPU of ``hoppercas <command>`` in a fresh process beyond that of importing hoppercas.

    One untimed run of each first (the compiled cache warm, the files in the page cache), then
    ``repeats`` runs of each, alternating.  A run of the command that wrote into the compiled-function
    cache (:func:`hoppercas.codegen.cache.cache_directory`) found it cold (the cache's key follows
    the package's sources, so an edit of them between runs makes it rebuild): it is counted in
    ``cold_runs`` and made again, at most ``max_cold`` times in all (default ``2 * repeats``).

    Returns
    -------
    dict
        ``command`` (str), ``command_cpu_s`` / ``import_cpu_s`` (lists, one per run),
        ``command_median_s``, ``import_median_s``, ``cpu_s`` (the difference of the medians),
        ``cold_runs`` (CPU s of the runs set aside), ``target_s``, ``met``, ``repeats``.
    """
    run = _hoppercas_argv() + list(command)
    imp = [sys.executable, "-c", "import hoppercas"]
    child_cpu_s(run)
    child_cpu_s(imp)
    max_cold = 2 * repeats if max_cold is None else max_cold
    runs, imports, cold = [], [], []
    while len(runs) < repeats:
        before = _cache_files()
        cpu = child_cpu_s(run)
        if _cache_files() - before and len(cold) < max_cold:
            cold.append(cpu)
            continue
        runs.append(cpu)
        imports.append(child_cpu_s(imp))
    cpu = statistics.median(runs) - statistics.median(imports)
    return {"command": "hoppercas " + " ".join(command), "command_cpu_s": runs, "import_cpu_s": imports,
            "command_median_s": statistics.median(runs), "import_median_s": statistics.median(imports),
            "cpu_s": cpu, "cold_runs": cold, "target_s": TARGET_FRESH_CPU_S, "met": cpu <= TARGET_FRESH_CPU_S,
            "repeats": repeats}


def fresh_targets(d: dict) -> list:
    """The fresh-process target as ``{"target", "measured", "met"}``."""
    return [{"target": f"{d['command']} in a fresh process (warm cache): CPU beyond importing hoppercas "
                       f"<= {d['target_s']:g} s",
             "measured": f"{d['cpu_s']:.3f} s (median of {d['repeats']}: {d['command_median_s']:.3f} s, import "
                         f"{d['import_median_s']:.3f} s)", "met": bool(d["met"])}]


def format_fresh(d: dict) -> str:
    runs = ", ".join(f"{t:.3f}" for t in d["command_cpu_s"])
    imports = ", ".join(f"{t:.3f}" for t in d["import_cpu_s"])
    cold = (f"; {len(d['cold_runs'])} run(s) set aside, the cache found cold ("
            f"{', '.join(f'{t:.3f}' for t in d['cold_runs'])} s)") if d.get("cold_runs") else ""
    return (f"fresh-process CPU: {d['command']}: {d['cpu_s']:.3f} s beyond the import (runs {runs} s; "
            f"python -c 'import hoppercas': {imports} s){cold}")


# ---------------------------------------------------------------------------
# The hard-design distribution
# ---------------------------------------------------------------------------

def problem_designs() -> list:
    """(name, Material, Hopper) of every sizing design of problems/: the scenarios with a sizing task
    (``size``, ``size_velocity``) and the hard family's scenarios that declare a sizing outcome; a
    design met twice (same material and hopper) is kept once, under its first name."""
    from hoppercas import testing

    out, seen = [], set()
    for scenario in testing.all_scenarios():
        sizing = any(t.startswith("size") for t in scenario.tasks) or (
            isinstance(scenario.expect, dict) and "size" in scenario.expect)
        if not sizing:
            continue
        material, hopper = scenario.build()
        key = (repr(material), repr(hopper))
        if key not in seen:
            seen.add(key)
            out.append((scenario.name, material, hopper))
    return out


def hard_designs(n_random: int = 200, near_delta: int = 20, seed: int = 23, problems: bool = True) -> list:
    """(name, Material, Hopper): :func:`problem_designs` (if ``problems``) and ``n_random`` seeded random
    designs, δ uniform in [20, 55]°, θW in [10, 50]°, of which ``near_delta`` have Φ = δ − U(0.01, 0.2)°
    and the rest Φ uniform in [0, δ]."""
    if not 0 <= near_delta <= n_random:
        raise ValueError(f"near_delta must lie in [0, n_random = {n_random}], got {near_delta}")
    out = problem_designs() if problems else []
    rng = np.random.default_rng(seed)
    for i in range(n_random):
        delta, theta_w = rng.uniform(20, 55), rng.uniform(10, 50)
        near = i >= n_random - near_delta
        phi = delta - rng.uniform(0.01, 0.2) if near else rng.uniform(0, delta)
        name = f"{'near' if near else 'random'}{i:03d}_d{delta:.2f}_phi{phi:.3f}_tw{theta_w:.2f}"
        out.append((name, Material(delta, wall_friction=phi), Hopper(theta_w)))
    return out


_REFERENCES: dict = {}


def _reference(material, hopper):
    """The shooting reference of a design, computed once per process."""
    from hoppercas.tasks.sizing import size_insert

    key = (repr(material), repr(hopper))
    if key not in _REFERENCES:
        _REFERENCES[key] = size_insert(material, hopper, method="shooting")
    return _REFERENCES[key]


def _wr_error(res, ref):
    """Largest relative W/R error over the orders both give (None if they share none)."""
    from hoppercas.testing import rel_error

    errors = [rel_error(a, b) for a, b in ((res.W_over_R_order0, ref.W_over_R_order0),
                                           (res.W_over_R_order1, ref.W_over_R_order1))
              if a is not None and b is not None]
    return max(errors) if errors else None


def _cpu_of(fn):
    t0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.process_time() - t0, out, time.perf_counter() - w0


def _time_design(material, hopper, repeats):
    """(CPU s, result, calls, wall s) of ``size_insert(material, hopper)``, builds excluded."""
    from hoppercas.tasks.sizing import size_insert

    call = lambda: size_insert(material, hopper)  # noqa: E731
    cpu, res, wall = _cpu_of(call)
    calls = 1
    while res.build_time_s > 0 and calls < 3:  # it built a solver: that call is not a warm one
        cpu, res, wall = _cpu_of(call)
        calls += 1
    if cpu < REPEAT_BELOW_S and repeats > 1:
        timed = [(cpu, wall)] + [_cpu_of(call)[::2] for _ in range(repeats - 1)]
        cpu, wall = statistics.median(t[0] for t in timed), statistics.median(t[1] for t in timed)
        calls += repeats - 1
    return cpu, res, calls, wall


def hard_distribution(designs=None, repeats: int = 3, progress=None) -> dict:
    """The default method over ``designs`` (default :func:`hard_designs`) in this process, warm.

    Parameters
    ----------
    designs : list of (name, Material, Hopper), optional
    repeats : int
        Calls of a design faster than :data:`REPEAT_BELOW_S`; the median CPU time is kept.
    progress : callable, optional
        Called with each design's row.

    Returns
    -------
    dict
        ``rows``: per design ``name``, ``delta``, ``phi``, ``theta_w``, ``a``, ``status`` (name),
        ``answered_by``, ``reference`` (the reference's status name), ``cpu_s``, ``wall_s``, ``calls``, ``error``
        (relative W/R, over the orders both give; None without), ``agrees`` (same status as the
        reference); ``designs``, ``median_cpu_s``, ``p99_cpu_s``, ``worst_cpu_s``, ``worst_design``,
        ``solvable`` (designs the reference solves), ``fast_share`` (answered by ``fast`` of them),
        ``answered_by`` and ``statuses`` (counts), ``worst_error`` (over answers with status OK) and
        ``worst_error_design``,
        ``disagreements`` (names whose status is not the reference's), ``targets``.
    """
    from hoppercas.tasks.sizing import size_insert

    designs = hard_designs() if designs is None else list(designs)
    warm_m, warm_h = Material(40, wall_friction=23), Hopper(35)
    size_insert(warm_m, warm_h)  # the warm-up call: the fast path loaded, the solvers built
    rows = []
    for name, material, hopper in designs:
        ref = _reference(material, hopper)
        cpu, res, calls, wall = _time_design(material, hopper, repeats)
        row = {"name": name, "delta": float(material.delta), "phi": float(material.wall_friction),
               "theta_w": float(hopper.half_angle), "a": float(hopper.a), "status": res.status.name,
               "answered_by": res.answered_by or "none", "reference": ref.status.name, "cpu_s": cpu, "wall_s": wall,
               "calls": calls, "error": _wr_error(res, ref) if res.success and ref.success else None,
               "agrees": res.status == ref.status}
        rows.append(row)
        if progress is not None:
            progress(row)
    return summarize(rows)


def summarize(rows) -> dict:
    """The summary of :func:`hard_distribution`'s rows (see there)."""
    cpu = np.array([r["cpu_s"] for r in rows]) if rows else np.array([math.nan])
    worst = int(np.argmax(cpu)) if rows else 0
    solvable = [r for r in rows if r["reference"] == "OK"]
    fast = [r for r in solvable if r["answered_by"] == "fast"]
    accepted = [r for r in rows if r["status"] == "OK" and r["error"] is not None]
    worst_error = max(accepted, key=lambda r: r["error"]) if accepted else None
    return {"rows": list(rows), "designs": len(rows), "median_cpu_s": float(np.median(cpu)),
            "p99_cpu_s": float(np.percentile(cpu, 99)), "worst_cpu_s": float(np.max(cpu)),
            "worst_design": rows[worst]["name"] if rows else None, "solvable": len(solvable),
            "fast_answered": len(fast), "fast_share": len(fast) / len(solvable) if solvable else math.nan,
            "answered_by": dict(Counter(r["answered_by"] for r in rows)),
            "statuses": dict(Counter(r["status"] for r in rows)),
            "worst_error": worst_error["error"] if worst_error else math.nan,
            "worst_error_design": f"{worst_error['name']}, by {worst_error['answered_by']}" if worst_error else None,
            "disagreements": [r["name"] for r in rows if not r["agrees"]], "targets": dict(HARD_TARGETS)}


def not_fast_rows(d: dict) -> list:
    """The rows of designs the fast path did not answer itself, slowest first."""
    return sorted((r for r in d["rows"] if r["answered_by"] != "fast"), key=lambda r: -r["cpu_s"])


def hard_targets(d: dict) -> list:
    """The distribution's targets as ``{"target", "measured", "met"}``."""
    t, n = d["targets"], d["designs"]
    share_note = f"{d['fast_answered']}/{d['solvable']} of the designs the reference solves"
    return [{"target": f"worst CPU of one warm sizing (auto) <= {t['worst_cpu_s']:g} s (hard designs, {n})",
             "measured": f"{d['worst_cpu_s']:.3f} s ({d['worst_design']}); median {d['median_cpu_s'] * 1e3:.2f} ms, "
                         f"p99 {d['p99_cpu_s'] * 1e3:.1f} ms", "met": bool(d["worst_cpu_s"] <= t["worst_cpu_s"])},
            {"target": f"share answered by the fast path itself >= {t['fast_share']:.0%} (hard designs, {n})",
             "measured": f"{d['fast_share']:.1%} ({share_note})", "met": bool(d["fast_share"] >= t["fast_share"])},
            {"target": f"worst relative W/R error of an accepted answer <= {t['worst_error']:g} (hard designs, {n})",
             "measured": f"{d['worst_error']:.2g} ({d['worst_error_design']}); status as the reference's on "
                         f"{n - len(d['disagreements'])}/{n}",
             "met": bool(d["worst_error"] <= t["worst_error"])}]


def _row_line(r) -> str:
    return (f"{r['name']:<48} {r['delta']:7.3f} {r['phi']:8.3f} {r['theta_w']:7.2f}  {r['status']:<17} "
            f"{r['answered_by']:<9} {r['reference']:<17} {r['cpu_s'] * 1e3:10.2f} {r.get('wall_s', math.nan) * 1e3:10.2f}")


def format_hard(d: dict) -> str:
    """The summary, the counts and the designs the fast path did not answer itself."""
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(d["statuses"].items()))
    by = ", ".join(f"{k} {v}" for k, v in sorted(d["answered_by"].items()))
    lines = [f"hard-design distribution ({d['designs']} designs, size_insert default method, warm, CPU time): "
             f"median {d['median_cpu_s'] * 1e3:.2f} ms, p99 {d['p99_cpu_s'] * 1e3:.1f} ms, worst "
             f"{d['worst_cpu_s'] * 1e3:.1f} ms ({d['worst_design']})",
             f"  answered by the fast path: {d['fast_answered']}/{d['solvable']} of the designs the reference "
             f"solves ({d['fast_share']:.1%}); worst relative W/R error of an OK answer {d['worst_error']:.2g} "
             f"({d['worst_error_design']})",
             f"  statuses: {statuses}; answered by: {by}",
             f"  status other than the reference's: {', '.join(d['disagreements']) or 'none'}"]
    rest = not_fast_rows(d)
    lines.append(f"  not answered by the fast path ({len(rest)}):")
    lines.append(f"    {'name':<48} {'delta':>7} {'phi':>8} {'theta_W':>7}  {'status':<17} {'answered':<9} "
                 f"{'reference':<17} {'CPU ms':>10} {'wall ms':>10}")
    lines += ["    " + _row_line(r) for r in rest]
    return "\n".join(lines)


def hard_markdown(d: dict) -> str:
    """The distribution as markdown: the summary and a table of the designs not answered by the fast path."""
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(d["statuses"].items()))
    by = ", ".join(f"{k} {v}" for k, v in sorted(d["answered_by"].items()))
    lines = [f"{d['designs']} designs, `size_insert(material, hopper)` (default method `auto`), warm, CPU time:",
             "", f"- median {d['median_cpu_s'] * 1e3:.2f} ms, p99 {d['p99_cpu_s'] * 1e3:.1f} ms, worst "
             f"{d['worst_cpu_s'] * 1e3:.1f} ms (`{d['worst_design']}`)",
             f"- answered by the fast path itself: {d['fast_answered']} of the {d['solvable']} designs the "
             f"reference solves ({d['fast_share']:.1%})",
             f"- worst relative W/R error of an OK answer: {d['worst_error']:.2g} ({d['worst_error_design']})",
             f"- statuses: {statuses}; answered by: {by}",
             f"- status other than the reference's: {', '.join(d['disagreements']) or 'none'}", "",
             "Designs not answered by the fast path itself, slowest first:", "",
             "| design | δ (°) | Φ (°) | θW (°) | status | answered by | reference | CPU (ms) | wall (ms) |",
             "|---|---:|---:|---:|---|---|---|---:|---:|"]
    lines += [f"| `{r['name']}` | {r['delta']:.3f} | {r['phi']:.3f} | {r['theta_w']:.2f} | {r['status']} | "
              f"{r['answered_by']} | {r['reference']} | {r['cpu_s'] * 1e3:.1f} | {r.get('wall_s', math.nan) * 1e3:.1f} |"
              for r in not_fast_rows(d)]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=200, help="seeded random designs (default 200)")
    parser.add_argument("--near", type=int, default=20, help="of them within 0.2 deg of Phi = delta (default 20)")
    parser.add_argument("--seed", type=int, default=23)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-fresh", action="store_true", help="skip the fresh-process CPU row")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    show = None if args.json else (lambda r: print(_row_line(r), flush=True))
    d = hard_distribution(hard_designs(args.random, args.near, args.seed), repeats=args.repeats, progress=show)
    fresh = None if args.no_fresh else fresh_process_cpu()
    if args.json:
        print(json.dumps({"hard": d, "fresh": fresh}, default=lambda o: None))
        return 0
    print("\n" + format_hard(d))
    checks = hard_targets(d) + (fresh_targets(fresh) if fresh else [])
    if fresh:
        print(format_fresh(fresh))
    print(f"load average now {os.getloadavg()[0]:.2f}")
    for t in checks:
        print(f"  [{'met' if t['met'] else 'NOT met'}] {t['target']}: {t['measured']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
