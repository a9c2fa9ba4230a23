"""Design example 2: the flattest hopper that still meets a required gap ratio.

Material δ = 40°, μ = 0.2. W/R (with correction) falls as the half angle grows; find the
largest θW ∈ [15°, 45°] with W/R ≥ 0.6 by a design NLP, and check it against a bisection on
the sizing function.

Run:  python examples/design_flattest_hopper.py [out.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas import Hopper, Material  # noqa: E402
from hoppercas.tasks.design import DesignProblem  # noqa: E402
from hoppercas.tasks.sizing import size_insert  # noqa: E402
from hoppercas.plotting import save_figure  # noqa: E402

MATERIAL = Material(delta=40, mu=0.2)
K = 0.6
THETA_RANGE = (15.0, 45.0)


def solve():
    prob = DesignProblem(MATERIAL, Hopper(30), free={"theta_w": THETA_RANGE})
    prob.subject_to(prob.W_over_R >= K)
    prob.maximize(prob.theta_w)
    return prob.solve(check=True)


def w_over_r(theta_w):
    """W/R with correction at this half angle (the default method, as in design_min_insert.py)."""
    return size_insert(MATERIAL, Hopper(float(theta_w)), check=True).W_over_R_order1


def brute_force(tol=1e-9):
    """Bisection on W/R(θW) = K between a feasible and an infeasible half angle."""
    lo, hi = 30.0, 40.0
    if not (w_over_r(lo) > K > w_over_r(hi)):
        raise RuntimeError("the bracket [30, 40] deg does not contain W/R = K")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if w_over_r(mid) >= K else (lo, mid)
    return 0.5 * (lo + hi)


def main(out="design_flattest_hopper.png"):
    result = solve()
    theta_bf = brute_force()
    grid = np.linspace(20, 40, 11)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(grid, [w_over_r(t) for t in grid], "o-", ms=3, label="W/R with correction (sizing)")
    ax.axhline(K, color="0.5", ls="--", label=f"required W/R >= {K}")
    ax.plot([result.values["theta_w"]], [result.values["W_over_R_order1"]], "r*", ms=12,
            label="design NLP: flattest hopper")
    ax.set_xlabel("hopper half angle theta_W (deg)")
    ax.set_ylabel("W/R")
    ax.set_title("Flattest hopper meeting W/R >= 0.6 (delta = 40 deg, mu = 0.2)", fontsize=9)
    ax.legend(fontsize=8)
    save_figure(fig, out, dpi=110)
    print(f"design NLP : theta_W = {result.values['theta_w']:.8f} deg, W/R = {result.values['W_over_R_order1']:.8f}")
    print(f"bisection  : theta_W = {theta_bf:.8f} deg")
    return out


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
