"""How the default transcription was chosen: error against shooting and solve time, per setting.

For every converged scenario in problems/, solve the fields with the NLP at several
(integrator, N, substeps) and report the worst field error on the 41-point output grid
against the shooting reference, and the median cold solve time (build time apart). The
independent re-check and its fallback are switched off: the discretisations themselves are compared.

Run:  python examples/nlp_settings_study.py
"""

import time

import numpy as np

from hoppercas import testing as problems
from hoppercas.methods.ipopt import FieldSolver, IpoptNLP
from hoppercas.methods.transcription import MultipleShooting

SETTINGS = [
    MultipleShooting(N=20, substeps=4),
    MultipleShooting(N=40, substeps=4),
    MultipleShooting(N=20, substeps=8),
    MultipleShooting(N=30, substeps=8),
    MultipleShooting(N=40, substeps=6),
    MultipleShooting(N=10, integrator="collocation", substeps=4, degree=4),
    MultipleShooting(N=10, integrator="cvodes", substeps=4),
]


def main():
    scenarios = [s for s in problems.all_scenarios() if s.expect == "converged" and "fields" in s.tasks]
    refs = [problems.reference(s) for s in scenarios]
    print(f"{'integrator':>12s} {'N':>4s} {'M':>3s} {'build_s':>8s} {'solve_ms':>9s} {'max_error':>10s} failed")
    for tr in SETTINGS:
        t0 = time.perf_counter()
        # the discretisation itself is measured: no re-check, no fallback
        solver = FieldSolver("velocity", IpoptNLP(tr, recheck=False))
        build = time.perf_counter() - t0
        errors, times, failed = [], [], 0
        for s, ref in zip(scenarios, refs):
            m, h = s.build()
            t0 = time.perf_counter()
            sol = solver.solve(m, h)
            times.append(time.perf_counter() - t0)
            if not sol.success:
                failed += 1
                continue
            th = np.linspace(-h.half_angle, h.half_angle, 41)
            errors.append(np.max(np.abs(sol.state(th) - ref.state(th))))
        print(f"{tr.integrator:>12s} {tr.N:4d} {tr.substeps:3d} {build:8.2f} {np.median(times) * 1e3:9.1f} "
              f"{max(errors):10.2e} {failed}")


if __name__ == "__main__":
    main()
