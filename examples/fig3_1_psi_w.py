"""Fig. 3.1: the wall value psi_w of (3.6) against the wall friction mu, for several delta.

Run:  python examples/fig3_1_psi_w.py [out.png]
"""

import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas.model.equations import psi_wall  # noqa: E402
from hoppercas.plotting import finish_line_plot  # noqa: E402


def main(out="fig3_1_psi_w.png"):
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for delta in (20, 30, 40, 50):
        d = math.radians(delta)
        mu = np.linspace(0, math.tan(d), 200)  # psi_w needs mu <= tan(delta)
        ax.plot(mu, [math.degrees(psi_wall(d, m)) for m in mu], label=f"delta = {delta} deg")
    ax.axhline(45, color="0.5", ls=":", lw=1)
    ax.text(0.02, 45.5, "45 deg: velocity singularity (3.21)", fontsize=7, color="0.4")
    return finish_line_plot(fig, ax, out, "wall friction coefficient mu = tan(Phi) (-)", "psi_w (deg)",
                            "Fig. 3.1: boundary value psi_w of (3.6)")


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
