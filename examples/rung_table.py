"""Which rung of ``method="auto"`` gives the reported result, over every scenario of problems/
(docs/ladder.md, "Every rung earns its place").

Sizing: the scenarios with task ``size``, ``size_velocity`` (velocity characteristics) or ``hard``;
fields: those with task ``fields`` or ``hard``.  Prints, per task, how many results each rung gave
(``answered_by``; for a physical verdict the rung that reported it) and the designs of the rarer rungs.

    python examples/rung_table.py
"""

import collections

from hoppercas import size_insert, solve
from hoppercas.testing import all_scenarios

RUNGS = ("fast", "nlp RK4", "nlp CVODES", "shooting", "none")


def _rung(result) -> str:
    """The rung's name: the answering method, the IPOPT ones told apart by their settings."""
    if not result.answered_by:
        return "none"
    if result.answered_by != "nlp":
        return result.answered_by
    last = [a for a in result.attempts if a.method == "nlp"][-1]
    return "nlp CVODES" if "cvodes" in last.settings.lower() else "nlp RK4"


def table() -> dict:
    """task → rung → [(scenario name, status name)]."""
    out = {"sizing": collections.defaultdict(list), "fields": collections.defaultdict(list)}
    for scenario in all_scenarios():
        m, h = scenario.build()
        if {"size", "size_velocity", "hard"} & set(scenario.tasks):
            kind = "velocity" if "size_velocity" in scenario.tasks else "stress"
            res = size_insert(m, h, characteristics=kind)
            out["sizing"][_rung(res)].append((scenario.name, res.status.name))
        if {"fields", "hard"} & set(scenario.tasks):
            res = solve(m, h)
            out["fields"][_rung(res)].append((scenario.name, res.status.name))
    return out


def main():
    for task, rungs in table().items():
        total = sum(len(v) for v in rungs.values())
        print(f"{task} ({total} designs): " + ", ".join(f"{r} {len(rungs[r])}" for r in RUNGS if rungs[r]))
        for r in RUNGS:
            if rungs[r] and len(rungs[r]) <= 20:
                print(f"  {r}: " + ", ".join(f"{name} ({status})" for name, status in rungs[r]))


if __name__ == "__main__":
    main()
