"""solve, stagnant and full: the stress and velocity fields, the stagnant zone, the full field."""

from __future__ import annotations

import time

from hoppercas.cli.errors import exit_code
from hoppercas.cli.inputs import problem_inputs
from hoppercas.cli.output import describe, print_json
from hoppercas.results import MAX_GRID_POINTS
from hoppercas.status import Status

__all__ = ["run_solve", "run_stagnant", "run_full", "FIELD_KEYS"]

#: The fields of solve's table and JSON, in their order.
FIELD_KEYS = ("theta_deg", "sigma0", "psi0_deg", "w", "z", "sigma1", "v_r0", "v_r1", "v_theta1")


def run_solve(args) -> int:
    """``hoppercas solve``: the stress and velocity fields on a theta grid (a table, or JSON)."""
    from hoppercas.tasks.fields import solve

    if not 2 <= args.points <= MAX_GRID_POINTS:
        raise ValueError(f"--points must lie in [2, {MAX_GRID_POINTS}], got {args.points}")
    material, hopper = problem_inputs(args)
    by_order = None
    if args.order is not None:
        from hoppercas.tasks.expansion import fields_by_order

        from hoppercas.ladder import EXPANSION_LADDERS

        # the expansion's coefficients by the method its declared ladder names for this --method
        method = EXPANSION_LADDERS[args.method].rungs[0].method
        by_order = fields_by_order(material, hopper, order=args.order, points=args.points, method=method)
    t0 = time.perf_counter()
    result = solve(material, hopper, "velocity", method=args.method)
    solve_time = time.perf_counter() - t0
    d = result.diagnostics
    grid = result.on_grid(args.points) if result.stages else {}
    fields = {k: grid.get(k) for k in FIELD_KEYS}
    if args.json:
        out = dict(fields)
        out.update(bc_residuals={k: v.tolist() for k, v in result.bc_residuals.items()},
                   status=int(result.status), status_name=result.status.name, success=result.success,
                   message=result.message, method=result.method, answered_by=result.answered_by,
                   attempts=[a.as_dict() for a in result.attempts], ipopt_status=d.get("ipopt_status"),
                   iterations=d.get("iterations"), solve_time_s=solve_time)
        if by_order is not None:
            out.update({k: by_order[k] for k in ("T_rr", "T_rtheta", "T_thetatheta", "T_phiphi", "v_r", "v_theta")},
                       order=by_order["order"], reasons_by_order=by_order["reasons"])
        print_json(out, result)
    else:
        print(describe("solve", material, hopper))
        print(f"answered by: {result.answered_by or 'none'}; status {int(result.status)} ({result.status.name}): "
              f"{result.message}")
        if grid:
            present = [k for k in FIELD_KEYS if fields[k] is not None]
            print("".join(f"{k:>14s}" for k in present))
            for i in range(len(grid["theta_deg"])):
                print("".join(f"{fields[k][i]:14.6g}" for k in present))
            worst = result.max_bc_residual
            print(f"max boundary-condition residual: {worst:.2e}")
    return exit_code(result)


def run_stagnant(args) -> int:
    """``hoppercas stagnant``: the stagnant-zone boundary theta*, where psi0 reaches 45 deg."""
    from hoppercas.tasks.stagnant import stagnant_zone

    material, hopper = problem_inputs(args)
    result = stagnant_zone(material, hopper, method=args.method)
    if args.json:
        print_json(result.as_dict(), result)
    else:
        print(describe("stagnant", material, hopper))
        print(f"answered by {result.answered_by or 'none'}; status {int(result.status)} ({result.status.name}): "
              f"{result.message}")
        if result.success and result.has_stagnant_zone:
            print(f"stagnant zone: yes, beyond theta* = {result.theta_star_deg:.6f} deg; "
                  f"psi_w = {result.psi_w_deg:.6f} deg")
        elif result.success:  # no theta*: psi0 never reaches 45 deg (JSON: theta_star_deg = the half angle)
            print(f"stagnant zone: none; psi_w = {result.psi_w_deg:.6f} deg")
    return exit_code(result)


def _full_tops(text):
    """The --tops list as TopDatum objects (the default set where not given)."""
    from hoppercas.tasks.fullfield import DEFAULT_TOPS, TopDatum

    if text is None:
        return DEFAULT_TOPS
    tops = []
    for word in (w.strip() for w in text.split(",")):
        if word == "jenike":
            tops.append(TopDatum("jenike"))
        elif word == "perturbed":
            tops.append(TopDatum("perturbed", 2, 0.05, 1))
        elif word.startswith("series") and word[6:].isdigit():
            tops.append(TopDatum("series", int(word[6:])))
        else:
            raise ValueError(f"--tops: unknown top datum {word!r} (seriesK, jenike or perturbed)")
    return tuple(tops)


def run_full(args) -> int:
    """``hoppercas full``: the full stress field by a characteristic net, and W/R on it under several top data."""
    from hoppercas.tasks.fullfield import DEFAULT_N, size_full

    material, hopper = problem_inputs(args)
    result = size_full(material, hopper, tops=_full_tops(args.tops), closure=args.closure,
                       r_c="auto" if args.rc is None else args.rc, N=DEFAULT_N if args.N is None else args.N,
                       exponents=not args.no_exponents)
    out = result.as_dict()
    if args.json:
        print_json(out, result)
    else:
        print(describe("full", material, hopper))
        print(f"full field (closure {result.closure}, top curve from r_c = {result.r_c:g} r_top, N = {result.N} "
              f"and {2 * result.N}); status {int(result.status)} ({result.status.name}): {result.message}")
        print(f"{'top datum':28s}{'W/R slip (4.6)':>16s}{'grid est.':>11s}{'W/R net chars':>15s}{'grid est.':>11s}"
              f"{'in net':>8s}{'r_c':>6s}")
        for d in result.by_datum:
            cells = []
            for kind in ("slip", "net"):
                v, e = d.W_over_R.get(kind), d.grid_error.get(kind)
                cells.append(f"{v:16.5g}" if v is not None else f"{'undefined':>16s}")
                cells.append(f"{e:11.2g}" if e is not None else f"{'':>11s}")
            cells[2] = cells[2][1:]
            share = d.net_share.get("slip")
            cells.append(f"{share:8.0%}" if share is not None else f"{'':>8s}")
            cells.append(f"{d.r_c:6.2g}" if d.r_c == d.r_c else f"{'':>6s}")
            print(f"{d.top.name:28s}" + "".join(cells) + ("" if d.status is Status.OK else f"  ({d.message})"))
        spread = "undefined" if result.spread_percent is None else f"+-{result.spread_percent:.3g} %"
        series = ("undefined" if result.spread_percent_series is None else
                  f"+-{result.spread_percent_series:.3g} %")
        print(f"spread of W/R over the top data: {spread} (series data alone: {series}); verdict: "
              f"{result.verdict}")
        if result.exponents:
            print("growth of a small top perturbation (relative size ~ (r/r_c)^lambda): " + ", ".join(
                f"{k} lambda = {v:.3g}" if v is not None else f"{k} undefined" for k, v in result.exponents.items()))
        modes = result.mode_exponents
        if modes is not None:
            def pair(fine, coarse):
                return "undefined" if fine is None else (f"{fine:.3g}" + ("" if coarse is None else
                                                                           f" (N = {modes.N}: {coarse:.3g})"))
            hi, lo = modes.windows[0]
            print(f"homogeneous modes of the linearised march (size ~ (r/r_c)^lambda, r = {hi:g}..{lo:g} r_c, "
                  f"N = {2 * modes.N}): leading growing lambda = {pair(modes.growth, modes.growth_coarse)}, "
                  f"decaying lambda = {pair(modes.decay, modes.decay_coarse)}"
                  + ("" if modes.success else f" ({modes.message})"))
    return exit_code(result)
