"""How well the fast path's Richardson estimate predicts the true W/R error (docs/sizing.md).

For every sizing design of problems/ (the sizing and design_grid families), run the
whole fast path (hoppercas.methods.fast: RK6 on 48 and on 96 steps, with its refinement and
homotopy inside) from the default guess, and compare, per order, the estimate (fine - coarse)/15
of the returned (fine) value's error with its true error against shooting at rtol 1e-12.
"usable" = the fast path's status is 0 or 4 (estimate too large); other rows are marked.
Takes about a minute.
"""


from hoppercas import testing as problems
from hoppercas.methods.fast import fast_sizing_function
from hoppercas.model.parameters import parameter_vector
from hoppercas.tasks.sizing import insert_geometry


def study(steps_list=(48, 96)):
    """Rows (design, steps, order, estimate, fine error, extrapolated error, usable, largest state estimate)."""
    rows = []
    designs = [s for name in ("sizing", "design_grid") for s in problems.family(name) if "size" in s.tasks]
    for scenario in designs:
        material, hopper = scenario.build()
        ref = problems.reference(scenario, "size")
        p = parameter_vector(material, hopper)
        for steps in steps_list:
            fast = fast_sizing_function("stress", steps)
            out = fast.evaluate(fast.default_guess(p), p)
            usable = int(out["status"][0]) in (0, 4)
            fine, coarse = out["W_over_R_fine"], out["W_over_R_coarse"]
            extrapolated = insert_geometry(out["r_star"], hopper.theta_w_rad, hopper.a)[2]
            for order in (0, 1):
                exact = getattr(ref, f"W_over_R_order{order}")
                if exact is None:
                    continue
                rows.append((scenario.name, steps, order, abs(fine[order] - coarse[order]) / 15,
                             abs(fine[order] - exact), abs(extrapolated[order] - exact), usable,
                             out["curve_estimate"][order]))
    return rows


def main():
    rows = study()
    print("reference: shooting rtol 1e-12; estimate = |fine - coarse|/15 (of the fine value)")
    print(f"{'design':<32}{'steps':>6}{'order':>6}{'estimate':>10}{'fine err':>10}{'extrap err':>11}"
          f"{'curves':>10}  usable")
    for name, steps, order, est, fine, extrap, usable, curves in rows:
        print(f"{name:<32}{steps:6d}{order:6d}{est:10.2e}{fine:10.2e}{extrap:11.2e}{curves:10.2e}  "
              f"{'yes' if usable else 'no'}")
    for tol in (1e-8, 5e-9):
        for with_states in (False, True):
            ok = [r for r in rows if r[6] and r[3] <= tol and (not with_states or r[7] <= tol)]
            rule = "W/R and the curves' estimates" if with_states else "W/R estimate"
            print(f"{rule} <= {tol:g}: {len(ok)} rows accepted; worst fine err {max(r[4] for r in ok):.2e}, "
                  f"worst extrapolated err {max(r[5] for r in ok):.2e}")


if __name__ == "__main__":
    main()
