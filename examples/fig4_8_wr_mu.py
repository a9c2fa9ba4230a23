"""Fig. 4.8: critical W/R against the wall friction mu, theta_W = 30 deg, several delta.

Dash-dot: without correction; solid: with correction. mu runs up to 0.9 tan(delta).

Run:  python examples/fig4_8_wr_mu.py [out.png]
"""

import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas.tasks.sweep import sweep  # noqa: E402
from hoppercas.plotting import finish_line_plot  # noqa: E402


def main(out="fig4_8_wr_mu.png"):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for delta, colour in zip((30, 35, 40, 45), ("tab:blue", "tab:orange", "tab:green", "tab:red")):
        mus = np.linspace(0.0, 0.9 * math.tan(math.radians(delta)), 12)
        res = sweep("size", "mu", mus, {"delta": float(delta), "half_angle": 30.0})
        ax.plot(res.values, res.column("W_over_R_order0"), "-.", color=colour)
        ax.plot(res.values, res.column("W_over_R_order1"), "-", color=colour, label=f"delta = {delta} deg")
    return finish_line_plot(fig, ax, out, "wall friction coefficient mu (-)", "critical W/R (-)",
                            "Fig. 4.8: theta_W = 30 deg; dash-dot without, solid with correction",
                            title_fontsize=9)


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
