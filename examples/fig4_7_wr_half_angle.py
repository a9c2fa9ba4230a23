"""Fig. 4.7: critical W/R against the half opening angle, mu = 0.2, several delta.

Dash-dot: without correction; solid: with correction (stress characteristics). One sizing NLP
serves every point (a sweep with continuation in theta_W).

Run:  python examples/fig4_7_wr_half_angle.py [out.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas.tasks.sweep import sweep  # noqa: E402
from hoppercas.plotting import finish_line_plot  # noqa: E402


def main(out="fig4_7_wr_half_angle.png"):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    angles = np.linspace(10, 40, 13)
    for delta, colour in zip((30, 35, 40, 45), ("tab:blue", "tab:orange", "tab:green", "tab:red")):
        res = sweep("size", "half_angle", angles, {"delta": float(delta), "mu": 0.2})
        ax.plot(res.values, res.column("W_over_R_order0"), "-.", color=colour)
        ax.plot(res.values, res.column("W_over_R_order1"), "-", color=colour, label=f"delta = {delta} deg")
    return finish_line_plot(fig, ax, out, "half opening angle theta_W (deg)", "critical W/R (-)",
                            "Fig. 4.7: mu = 0.2; dash-dot without, solid with correction", title_fontsize=9)


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
