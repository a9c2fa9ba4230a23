"""Fig. 4.4: stagnant-zone boundary theta* against the wall friction angle, theta_W = 30 deg.

theta* = 30 deg means no stagnant zone. Each curve runs up to Phi = delta - 0.01 deg, where the
order-0 problem is stiff; the default method solves it (IPOPT on graded multiple shooting, re-checked,
with the shooting reference behind it; the sweep reports the limit at Phi = delta, where no solution
exists).

Run:  python examples/fig4_4_stagnant.py [out.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas.tasks.sweep import sweep  # noqa: E402
from hoppercas.plotting import finish_line_plot  # noqa: E402

DELTAS = (22.5, 25.0, 30.0, 35.0, 40.0)


def curve(delta, points=16):
    phis = np.concatenate([np.linspace(0.5 * delta, delta - 0.5, points - 2), [delta - 0.1, delta - 0.01]])
    return sweep("stagnant", "wall_friction", phis, {"delta": delta, "half_angle": 30.0})


def main(out="fig4_4_stagnant.png"):
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for delta in DELTAS:
        res = curve(delta)
        ax.plot(res.values, res.column("theta_star_deg"), "o-", ms=3, label=f"delta = {delta:g} deg")
    return finish_line_plot(fig, ax, out, "wall friction angle Phi (deg)", "theta* (deg); 30 = no stagnant zone",
                            "Fig. 4.4: stagnant-zone boundary, theta_W = 30 deg")


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
