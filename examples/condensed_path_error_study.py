"""How well the condensed Newton's error estimate predicts the true W/R error (docs/sizing.md).

For every sizing design of problems/ (the sizing and design_grid families), solve on
CONDENSED_SIZING's grid with the re-check switched off, and compare the error estimate (global,
by defect correction; r* in units of W/R) with the true W/R error against shooting at rtol
1e-12.  Prints one row per design and the largest error/estimate ratio, from which the fast
path's acceptance tolerance is chosen.  Takes about a minute.
"""

import math

import problems
from hoppercas.tasks.sizing import CONDENSED_SIZING, SizingSolver


def main():
    options = {**CONDENSED_SIZING, "recheck_tolerance": 1.0, "fallback": None}
    transcription = options.pop("transcription")
    solver = SizingSolver("stress", transcription, **options)
    designs = [s for name in ("sizing", "design_grid") for s in problems.family(name)
               if "size" in s.tasks]
    print(f"grid: rk4 N={transcription.N} M={transcription.substeps}; reference: shooting rtol 1e-12")
    print(f"{'design':<34}{'estimate':>10}{'W/R error':>11}{'ratio':>7}  status (fast, shooting)")
    worst = 0.0
    for scenario in designs:
        res, ref = solver.solve(*scenario.build()), problems.reference(scenario, "size")
        sol = res.diagnostics.get("field_solution")
        estimate = max((sol.diagnostics.get("recheck_defect") or {math.nan: math.nan}).values()) \
            if sol is not None else math.nan
        errors = [abs(getattr(res, f"W_over_R_order{o}") - getattr(ref, f"W_over_R_order{o}"))
                  for o in (0, 1) if getattr(res, f"r_star_order{o}") is not None
                  and getattr(ref, f"r_star_order{o}") is not None]
        error = max(errors) if errors else math.nan
        ratio = error / estimate if estimate > 0 and errors else math.nan
        if res.success and ref.success and estimate <= 1e-7:
            worst = max(worst, ratio)
        print(f"{scenario.name:<34}{estimate:10.2e}{error:11.2e}{ratio:7.2f}  ({res.status}, {ref.status})")
    print(f"largest error/estimate where both converged and the estimate is <= 1e-7: {worst:.2f}")


if __name__ == "__main__":
    main()
