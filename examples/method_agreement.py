"""Every method against the shooting reference over every scenario of problems/ (docs/ladder.md,
"One status per design"): sizing by auto, fast, nlp and shooting, fields by auto, nlp and shooting;
a disagreement is a different status, or a corrected W/R more than 1e-8 (relative) off.

    python examples/method_agreement.py      (about 3 minutes on one core)
"""
import time
from hoppercas import size_insert, solve
from hoppercas.testing import all_scenarios, rel_error
bad, n = [], 0
t0 = time.time()
for sc in all_scenarios():
    m, h = sc.build()
    if {"size", "size_velocity", "hard"} & set(sc.tasks):
        kind = "velocity" if "size_velocity" in sc.tasks else "stress"
        res = {meth: size_insert(m, h, characteristics=kind, method=meth) for meth in ("auto", "fast", "nlp", "shooting")}
        ref = res["shooting"]
        for meth, r in res.items():
            n += 1
            if r.status is not ref.status:
                bad.append((sc.name, "size", meth, r.status.name, ref.status.name))
            elif r.W_over_R_order1 is not None and not rel_error(r.W_over_R_order1, ref.W_over_R_order1) <= 1e-8:
                bad.append((sc.name, "size", meth, "W/R", rel_error(r.W_over_R_order1, ref.W_over_R_order1)))
    if {"fields", "hard"} & set(sc.tasks):
        res = {meth: solve(m, h, method=meth) for meth in ("auto", "nlp", "shooting")}
        ref = res["shooting"]
        for meth, r in res.items():
            n += 1
            if r.status is not ref.status:
                bad.append((sc.name, "fields", meth, r.status.name, ref.status.name))
print(f"{n} task runs, {len(bad)} disagreements, {time.time() - t0:.0f} s")
for b in bad: print(b)
