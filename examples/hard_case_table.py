"""The hard-case table of docs/hard_cases.md: every hard case of problems/ with every method.

For each case and task (fields, sizing) and method: the status (the declared one in
problems/hard.toml first), whether the answer passed the independent re-check
(hoppercas.verification), who answered, and the time.

Run:  python examples/hard_case_table.py > table.md
"""

import time

from hoppercas import size_insert, solve
from hoppercas.testing import family
from hoppercas.verification import recheck_fields, recheck_sizing

COLUMNS = (("fields", "auto"), ("fields", "nlp"), ("fields", "shooting"),
           ("size", "auto"), ("size", "fast"), ("size", "fast-only"), ("size", "nlp"), ("size", "shooting"))


def run(scenario, task, method):
    m, h = scenario.build()
    t0 = time.perf_counter()
    res = solve(m, h, method=method) if task == "fields" else size_insert(m, h, method=method)
    elapsed = time.perf_counter() - t0
    if task == "fields":
        check = recheck_fields(res)[0] if res.stages else None
    else:
        check = recheck_sizing(res)[0] if res.r_star_order0 is not None and res.method != "fast" else None
    mark = {True: ", re-check passed", False: ", RE-CHECK FAILED", None: ""}[check]
    by = f" by {res.answered_by}" if res.answered_by else ""
    return f"{res.status.name}{mark}{by}; {elapsed:.2f} s"


def main():
    head = "| case | declared (fields / size) | " + " | ".join(f"{t} {m}" for t, m in COLUMNS) + " |"
    print(head)
    print("|" + "---|" * (len(COLUMNS) + 2))
    for scenario in family("hard"):
        declared = f"{scenario.expect['fields']} / {scenario.expect['size']}"
        cells = [run(scenario, t, m) for t, m in COLUMNS]
        print(f"| {scenario.name} | {declared} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
