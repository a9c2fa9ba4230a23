"""Atlas throughput: sized designs per second in process, on 2 local processes and on a 2-worker dask LocalCluster.

The grid is n × n × n over δ ∈ [30°, 50°], Φ_w ∈ [0°, 20°], θW ∈ [10°, 45°] (every point valid:
Φ_w ≤ δ), task ``size``. Each engine is warmed first (solvers built, compiled libraries loaded
from the disk cache; pool processes and cluster workers started), so the timed runs measure the
steady state; the cold start is reported apart. Wall times are the minimum over ``repeats``
(the machine may be shared: the load average before and after is part of the result).

Run it with ``python -m hoppercas.bench_atlas [--n 20] [--repeats 3] [--method fast-only] [--json]``.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import time

import numpy as np

__all__ = ["bench_atlas", "format_atlas_bench", "bench_grid", "TARGET_POINTS_PER_S_PER_CORE", "TARGET_SPEEDUP"]

#: The atlas's throughput targets (checked by this bench, never by a timed unit test).
TARGET_POINTS_PER_S_PER_CORE = 2000.0
TARGET_SPEEDUP = 1.7
#: The extrapolation: an atlas of this many points on this many cores.
EXTRAPOLATE_POINTS, EXTRAPOLATE_CORES = 1_000_000, 64


def bench_grid(n: int = 20) -> dict:
    """The bench's n × n × n grid (δ, Φ_w, θW) in degrees."""
    return {"delta": np.linspace(30.0, 50.0, n), "wall_friction": np.linspace(0.0, 20.0, n),
            "half_angle": np.linspace(10.0, 45.0, n)}


def _children_cpu_s():
    """CPU seconds (user + system) used so far by this process' live children: pool processes and
    LocalCluster workers (Linux /proc; None elsewhere)."""
    me, total = os.getpid(), 0.0
    try:
        tick = os.sysconf("SC_CLK_TCK")
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                with open(f"/proc/{pid}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue  # exited meanwhile
            if int(fields[1]) == me:  # ppid; then utime, stime at fields 11, 12 (after the command)
                total += (int(fields[11]) + int(fields[12])) / tick
    except (OSError, ValueError):
        return None
    return total


def _timed(run, repeats):
    """(wall s, parent CPU s, children CPU s or None, result) of the fastest of ``repeats`` runs."""
    best, ds = (math.inf, math.nan, None), None
    for _ in range(repeats):
        c0, p0, t0 = _children_cpu_s(), time.process_time(), time.perf_counter()
        ds = run()
        wall, parent = time.perf_counter() - t0, time.process_time() - p0
        c1 = _children_cpu_s()
        children = c1 - c0 if c0 is not None and c1 is not None else None
        if wall < best[0]:
            best = (wall, parent, children)
    return (*best, ds)


def _row(engine, workers, points, wall, parent, children, **extra):
    row = {"engine": engine, "workers": workers, "wall_s": wall, "points_per_s": points / wall,
           "parent_cpu_s": parent, "workers_cpu_s": children, **extra}
    if children is not None and workers > 1:
        # the share of `workers` cores the machine gave the workers (1.0 on an idle machine)
        row["cpu_share"] = children / (wall * workers)
    return row


def bench_atlas(n: int = 20, *, method: str = "fast-only", repeats: int = 1, workers: int = 2,
                cluster: bool = True) -> dict:
    """Measure atlas throughput; returns a dict (see :func:`format_atlas_bench`).

    Parameters
    ----------
    n : int
        Grid points per axis (n³ designs).
    method : {"fast", "auto"}
        fast-only: the fast path alone (declined points get a status); auto: with its fallbacks.
    repeats : int
        Timed runs per engine (the minimum wall time counts).
    workers : int
        Processes of the parallel engines.
    cluster : bool
        Also measure a dask LocalCluster (needs distributed).
    """
    from hoppercas.tasks.atlas import atlas
    from hoppercas.tasks.sweep import warm_worker, close_client, dask_client, process_pool

    grid = bench_grid(n)
    points = n ** 3
    load_before = os.getloadavg()
    tiny = {k: v[:2] for k, v in grid.items()}
    t0 = time.perf_counter()
    atlas("size", tiny, method=method)  # builds this process' solver
    cold_in_process = time.perf_counter() - t0
    rows = []
    wall1, cpu1, _, ds = _timed(lambda: atlas("size", grid, method=method), repeats)
    rows.append(_row("in process", 1, points, wall1, cpu1, None))

    t0 = time.perf_counter()
    executor = process_pool(workers, "size", method)
    try:
        # warm: enough lines that every process starts (each builds its solver in its initializer)
        atlas("size", {**tiny, "wall_friction": grid["wall_friction"][: 4 * workers]}, method=method,
              executor=executor, workers=workers, lines_per_chunk=1)
        cold_pool = time.perf_counter() - t0
        wall_p, cpu_p, children_p, ds_p = _timed(
            lambda: atlas("size", grid, method=method, executor=executor, workers=workers), repeats)
    finally:
        executor.shutdown()
    rows.append(_row("process pool", workers, points, wall_p, cpu_p, children_p, cold_start_s=cold_pool))
    same = bool(np.array_equal(ds["status"].values, ds_p["status"].values)
                and np.array_equal(ds["W_over_R"].values, ds_p["W_over_R"].values, equal_nan=True))
    if cluster:
        t0 = time.perf_counter()
        client, _ = dask_client("local", workers)
        try:
            client.run(warm_worker, "size", method)
            cold_cluster = time.perf_counter() - t0
            wall_c, cpu_c, children_c, ds_c = _timed(lambda: atlas("size", grid, method=method, scheduler=client),
                                                     repeats)
        finally:
            close_client(client)
        rows.append(_row("dask LocalCluster", workers, points, wall_c, cpu_c, children_c, cold_start_s=cold_cluster))
        same = same and bool(np.array_equal(ds["status"].values, ds_c["status"].values)
                             and np.array_equal(ds["W_over_R"].values, ds_c["W_over_R"].values, equal_nan=True))
    names = json.loads(ds["answered_by"].attrs["names"])
    status = ds["status"].values.ravel()
    who = np.array([names[i] for i in ds["answered_by"].values.ravel()])
    times = ds["solve_time_s"].values.ravel()
    fast_ok = (who == "fast") & (status == 0)
    per_point = float(np.sum(times)) / points
    speedup = wall1 / wall_p
    efficiency = speedup / workers
    for r in rows[1:]:
        if r["workers_cpu_s"]:
            # On an idle machine the run takes as long as the busier of: the workers' CPU spread over
            # `workers` cores, and the parent's own CPU (collecting results, writing the store).
            r["projected_speedup_idle"] = cpu1 / max(r["workers_cpu_s"] / workers, r["parent_cpu_s"])
    result = {
        "grid": f"{n}x{n}x{n} (delta 30..50, wall_friction 0..20, half_angle 10..45 deg)", "points": points,
        "method": method, "repeats": repeats, "cpu_count": os.cpu_count(),
        "load_average_before": load_before, "load_average_after": os.getloadavg(),
        "cold_in_process_s": cold_in_process, "rows": rows, "same_answers_on_every_engine": same,
        "status_counts": {str(k): int(v) for k, v in sorted(collections.Counter(status.tolist()).items())},
        "answered_by_fast_path": int(fast_ok.sum()),
        "per_point_ms": 1e3 * per_point,
        "fast_path_points_per_s_per_core": float(fast_ok.sum() / np.sum(times[fast_ok])) if fast_ok.any() else None,
        "speedup_1_to_workers": speedup,
        "cluster_speedup_1_to_workers": (wall1 / rows[2]["wall_s"]) if cluster else None,
        "extrapolation": {
            "points": EXTRAPOLATE_POINTS, "cores": EXTRAPOLATE_CORES,
            "ideal_s": EXTRAPOLATE_POINTS * per_point / EXTRAPOLATE_CORES,
            "at_measured_efficiency_s": EXTRAPOLATE_POINTS * per_point / (EXTRAPOLATE_CORES * min(1.0, efficiency)),
            "efficiency": efficiency},
    }
    result["targets"] = [
        {"target": f">= {TARGET_POINTS_PER_S_PER_CORE:g} sized designs/s per core on the fast path (in process)",
         "measured": f"{points / wall1:.0f} designs/s overall; {result['fast_path_points_per_s_per_core'] or 0:.0f}"
                     f"/s over the {int(fast_ok.sum())} the fast path answered",
         "met": points / wall1 >= TARGET_POINTS_PER_S_PER_CORE},
        {"target": f">= {TARGET_SPEEDUP:g}x speed-up 1 -> {workers} workers (local processes)",
         "measured": f"{speedup:.2f}x", "met": speedup >= TARGET_SPEEDUP},
    ]
    return result


def format_atlas_bench(result: dict) -> str:
    """A short text report of :func:`bench_atlas`'s result."""
    lb, la = result["load_average_before"], result["load_average_after"]
    lines = [f"atlas bench: task size, method {result['method']}, grid {result['grid']}: {result['points']} designs; "
             f"{result['cpu_count']} cores, load average {lb[0]:.2f} before, {la[0]:.2f} after; min of "
             f"{result['repeats']} run(s)",
             f"{'engine':<20}{'workers':>8}{'wall_s':>10}{'points/s':>11}{'cold start_s':>14}{'parent cpu_s':>14}"
             f"{'workers cpu_s':>15}{'cpu share':>11}{'idle speed-up':>15}"]
    for r in result["rows"]:
        cold = f"{r['cold_start_s']:14.2f}" if "cold_start_s" in r else f"{result['cold_in_process_s']:14.2f}"
        opt = lambda k, f: format(r[k], f) if r.get(k) is not None else "-"  # noqa: E731
        lines.append(f"{r['engine']:<20}{r['workers']:>8}{r['wall_s']:>10.3f}{r['points_per_s']:>11.0f}{cold}"
                     f"{r['parent_cpu_s']:>14.2f}{opt('workers_cpu_s', '.2f'):>15}{opt('cpu_share', '.2f'):>11}"
                     f"{opt('projected_speedup_idle', '.2f'):>15}")
    ex = result["extrapolation"]
    lines += [f"statuses {result['status_counts']}; fast path answered {result['answered_by_fast_path']}; "
              f"same answers on every engine: {result['same_answers_on_every_engine']}",
              f"per point {result['per_point_ms']:.3f} ms (sum of point times / points, one core); speed-up 1 -> "
              f"{result['rows'][1]['workers']}: {result['speedup_1_to_workers']:.2f}x (processes)" +
              (f", {result['cluster_speedup_1_to_workers']:.2f}x (LocalCluster)"
               if result["cluster_speedup_1_to_workers"] else ""),
              "cpu share: the workers' CPU / (wall x workers), the fraction of their cores the machine gave them; "
              "idle speed-up: in-process CPU / max(workers' CPU / workers, parent CPU), a projection",
              f"extrapolated: {ex['points']:.0e} points on {ex['cores']} cores: {ex['ideal_s']:.0f} s ideal, "
              f"{ex['at_measured_efficiency_s']:.0f} s at the measured efficiency {ex['efficiency']:.2f}",
              "targets:"]
    for t in result["targets"]:
        lines.append(f"  [{'met' if t['met'] else 'NOT met'}] {t['target']}: {t['measured']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hoppercas.bench_atlas", description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20, help="grid points per axis (default 20: 8000 designs)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--method", choices=("fast-only", "auto"), default="fast-only")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-cluster", action="store_true", help="skip the dask LocalCluster")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = bench_atlas(args.n, method=args.method, repeats=args.repeats, workers=args.workers,
                         cluster=not args.no_cluster)
    print(json.dumps(result) if args.json else format_atlas_bench(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
