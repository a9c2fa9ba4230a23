"""The hard-case table of docs/hard_cases.md: every hard case of problems/ with every method.

For each case: shooting (fields), staged NLP, monolithic NLP (fields), sizing by NLP and by
shooting.  A converged result must pass the independent re-check (hoppercas.verification);
otherwise the failure's status and message are shown.

Run:  python examples/hard_case_table.py > table.md
"""

import time

from hoppercas import testing as problems
from hoppercas.methods.shooting import solve_shooting
from hoppercas.tasks.sizing import size_insert
from hoppercas.methods.ipopt import FieldSolver
from hoppercas.verification import recheck_fields, recheck_sizing

METHODS = ("shooting", "staged NLP", "monolithic NLP", "sizing NLP", "sizing shooting")


def run_case(scenario, solvers):
    """{method: (status, passed re-check or None, iterations, seconds, message)}."""
    m, h = scenario.build()
    out = {}
    for method in METHODS:
        t0 = time.perf_counter()
        if method == "shooting":
            res = solve_shooting(m, h)
        elif method == "staged NLP":
            res = solvers["staged"].solve(m, h)
        elif method == "monolithic NLP":
            res = solvers["monolithic"].solve(m, h)
        else:
            res = size_insert(m, h, method="nlp" if method == "sizing NLP" else "shooting")
        elapsed = time.perf_counter() - t0
        if method.startswith("sizing"):
            claimed = res.r_star_order0 is not None
            check = recheck_sizing(res)[0] if claimed else None
            its = res.diagnostics.get("nlp", {}).get("iterations", "")
        else:
            claimed = bool(res.stages)
            check = recheck_fields(res)[0] if claimed else None
            its = res.diagnostics.get("iterations", "")
        if isinstance(its, dict):
            its = sum(its.values())
        out[method] = (res.status, check, its, elapsed, res.message)
    return out


def main():
    solvers = {"staged": FieldSolver("velocity"), "monolithic": FieldSolver("velocity", monolithic=True)}
    print("| case | parameters | " + " | ".join(METHODS) + " |")
    print("|---|---|" + "---|" * len(METHODS))
    notes = []
    for s in problems.family("hard"):
        row = run_case(s, solvers)
        cells = []
        for method in METHODS:
            status, check, its, t, msg = row[method]
            mark = "ok" if status == 0 else f"status {status}"
            if check is not None:
                mark += ", re-check " + ("passed" if check else "FAILED")
            cells.append(f"{mark}; {its} it; {t:.2f} s")
            if status != 0:
                notes.append(f"- **{s.name}, {method}**: {msg}")
        params = ", ".join(f"{k}={v:.6g}" for k, v in {**s.material, **s.hopper}.items())
        print(f"| {s.name} | {params} | " + " | ".join(cells) + " |")
    print("\nWhy the failures fail (messages as returned):\n")
    print("\n".join(notes))


if __name__ == "__main__":
    main()
