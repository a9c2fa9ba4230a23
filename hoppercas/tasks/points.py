"""One grid point of a sweep or an atlas: the one adapter from plain parameters to a task's answer.

Sweeps and atlases run many points, possibly in worker processes; a point travels as plain
parameters, and each process builds its own solvers (the compiled fast path comes from the disk
cache, :mod:`hoppercas.codegen.cache`).  Every solver call of sweeps and atlases goes through
:func:`solve_point`, which climbs the task's ladder (``method="auto" | "fast" | "nlp" | "shooting"``,
:mod:`hoppercas.ladder`).
"""

from __future__ import annotations

import math
import os
import numpy as np

from hoppercas.status import Status
from hoppercas.tasks.sizing import SIZE_KEYS

__all__ = ["solve_point", "prepare", "worker_info", "by_order", "plain", "INVALID_INPUT"]

#: The status of a point whose parameters are invalid (it is not solved).
INVALID_INPUT = Status.INVALID_INPUT
_FIELDS_TASK = {"solve": "velocity", "stagnant": "order0"}
_PREPARED: set = set()


def plain(v):
    """Plain Python scalars (small pickles, JSON for resume files)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, np.bool_):
        return bool(v)
    return float(v)


def by_order(result, order: int) -> dict:
    """``{key}_order{k}`` for r_star, W_over_R, R, W, r_wall of a sizing result and k = 0..order (plain
    floats; None where undefined)."""
    return {f"{key}_order{k}": None if v is None else float(v)
            for k, sizes in enumerate(result.sizes_by_order(order)) for key, v in zip(SIZE_KEYS, sizes)}


def prepare(task: str, method: str) -> None:
    """Build this process' solvers for ``task``/``method`` (one solve of a typical design), once."""
    key = (task, method)
    if key in _PREPARED:
        return
    from hoppercas.model.parameters import Hopper, Material

    solve_point(task, Material(40.0, mu=0.2), Hopper(30.0), None, method)
    _PREPARED.add(key)


def worker_info() -> dict:
    """What this process has prepared: pid, the (task, method) pairs, and where the compiled libraries are.

    For checking a cluster: ``client.run(worker_info)`` (each worker builds its own solvers).
    """
    from hoppercas.codegen.cache import cache_directory
    from hoppercas.tasks.sizing import sizing_solver

    fast = {f"size/{m}": sizing_solver("stress", m).fast_compiled
            for t, m in sorted(_PREPARED) if t == "size" and m in ("auto", "fast", "fast-only")}
    return {"pid": os.getpid(), "solvers": sorted(f"{t}/{m}" for t, m in _PREPARED), "fast_compiled": fast,
            "cache_directory": cache_directory()}


def solve_point(task: str, material, hopper, guess, method: str, order: int = 1):
    """Solve one point: (status, message, outputs, warm start for the next point or None).

    ``outputs`` are plain scalars: for ``size`` ``{key}_order{k}`` for r_star, W_over_R, R, W,
    r_wall and k = 0..order; ``answered_by``: the method that answered ("" if none).
    """
    if task == "size":
        from hoppercas.tasks.sizing import size_insert

        res = size_insert(material, hopper, method=method, order=order, initial_guess=guess)
        out = {"answered_by": res.answered_by, **by_order(res, order)}
        # a broken-down corrected criterion still yields the order-0 size: keep it as a warm start
        return res.status, res.message, out, (res if res.r_star_order0 is not None else None)
    from hoppercas.tasks.fields import solve

    sol = solve(material, hopper, _FIELDS_TASK[task], method=method, initial_guess=guess)
    warm = sol if sol.success else None
    if task == "stagnant":
        from hoppercas.tasks.stagnant import stagnant_from_fields

        res = stagnant_from_fields(sol)
        out = {"theta_star_deg": plain(res.theta_star_deg), "has_stagnant_zone": plain(res.has_stagnant_zone),
               "psi_w_deg": plain(res.psi_w_deg), "answered_by": sol.answered_by}
        return res.status, res.message, out, warm
    out = {"answered_by": sol.answered_by}
    if sol.stages:
        th = hopper.half_angle
        out.update(sigma0_insert=sol.sigma0(-th), sigma0_hopper=sol.sigma0(th), sigma0_mid=sol.sigma0(0.0),
                   psi0_insert_deg=math.degrees(sol.psi0(-th)), psi0_hopper_deg=math.degrees(sol.psi0(th)),
                   psi0_mid_deg=math.degrees(sol.psi0(0.0)), max_bc_residual=sol.max_bc_residual)
        if sol.has("w"):
            out.update(w_insert=sol.w(-th), z_insert=sol.z(-th), sigma1_insert=sol.sigma1(-th))
        if sol.has("v_r0"):
            out.update(v_r0_mid=sol.v_r0(0.0), v_r1_insert=sol.v_r1(-th), v_theta1_mid=sol.v_theta1(0.0))
        out = {k: plain(np.asarray(v).ravel()[0]) if k != "answered_by" else v for k, v in out.items()}
    return sol.status, sol.message, out, warm
