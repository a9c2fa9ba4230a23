"""Design example 1: the smallest hopper that takes an insert of a minimum size.

Material δ = 40°, μ = 0.2. Find the scale a (distance of O from the axis, a length) and the
half angle θW ∈ [15°, 40°] of the smallest hopper whose insert, sized by the corrected
criterion, has a base radius R ≥ 0.5 and leaves a gap W ≥ 0.4 (same length unit as a).

The design NLP is checked against a brute-force scan of the sizing function: at a = 1 the
sizing gives R/a and W/a as functions of θW (both scale with a), so the smallest admissible a
at each θW is max(R_min / (R/a), W_min / (W/a)); its minimum over θW is the optimum.

Run:  python examples/design_min_insert.py [out.png]
"""

import math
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
R_MIN, W_MIN = 0.5, 0.4
THETA_RANGE = (15.0, 40.0)


def solve():
    """The design NLP: minimise a subject to R ≥ R_MIN, W ≥ W_MIN."""
    prob = DesignProblem(MATERIAL, Hopper(30), free={"theta_w": THETA_RANGE, "a": (0.2, 10.0)})
    prob.subject_to(prob.R >= R_MIN)
    prob.subject_to(prob.W >= W_MIN)
    prob.minimize(prob.a)
    return prob.solve(check=True)


def smallest_a(theta_w):
    """Brute force: the smallest a at this half angle, from one sizing at a = 1 (the default method: the
    fast path, checked against the shooting reference, which answers where it does not)."""
    r = size_insert(MATERIAL, Hopper(float(theta_w)), check=True)
    return max(R_MIN / r.R_order1, W_MIN / r.W_order1)


def brute_force(step=1.0, tol=1e-7):
    """Scan θW, then golden-section search around the best grid point; returns (θW, a)."""
    grid = np.arange(THETA_RANGE[0], THETA_RANGE[1] + 1e-9, step)
    values = [smallest_a(t) for t in grid]
    k = int(np.argmin(values))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    g = (math.sqrt(5) - 1) / 2
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = smallest_a(c), smallest_a(d)
    while hi - lo > tol:
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - g * (hi - lo)
            fc = smallest_a(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + g * (hi - lo)
            fd = smallest_a(d)
    theta = 0.5 * (lo + hi)
    return theta, smallest_a(theta), (grid, np.array(values))


def main(out="design_min_insert.png"):
    result = solve()
    theta_bf, a_bf, (grid, values) = brute_force()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(grid, values, "o-", ms=3, label="brute force: smallest a at each half angle")
    ax.plot([result.values["theta_w"]], [result.values["a"]], "r*", ms=12, label="design NLP optimum")
    ax.set_xlabel("hopper half angle theta_W (deg)")
    ax.set_ylabel("smallest scale a (length)")
    ax.set_title(f"Smallest hopper with R >= {R_MIN}, W >= {W_MIN} (delta = 40 deg, mu = 0.2)", fontsize=9)
    ax.legend(fontsize=8)
    save_figure(fig, out, dpi=110)
    print(f"design NLP : theta_W = {result.values['theta_w']:.6f} deg, a = {result.values['a']:.8f}, "
          f"R = {result.values['R_order1']:.6f}, W = {result.values['W_order1']:.6f}")
    print(f"brute force: theta_W = {theta_bf:.6f} deg, a = {a_bf:.8f}")
    return out


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
