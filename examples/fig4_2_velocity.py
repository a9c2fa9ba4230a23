"""Fig. 4.2: velocity components for delta = 30 deg, theta_W = 40 deg, mu = i/20 (i = 0..7).

v_r0 is normalised so that its integral over the gap is -1 (docs/notation.md); v_r1 and v_theta1 follow.

Run:  python examples/fig4_2_velocity.py [out.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas import Hopper, Material, solve  # noqa: E402
from hoppercas.plotting import save_figure  # noqa: E402


def main(out="fig4_2_velocity.png"):
    theta = np.linspace(-40, 40, 161)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), sharex=True)
    guess = None
    for i, colour in zip(range(8), plt.cm.viridis(np.linspace(0, 0.9, 8))):
        sol = solve(Material(30, mu=i / 20), Hopper(40), initial_guess=guess, check=True)
        guess = sol
        for ax, f in zip(axes, (sol.v_r0, sol.v_r1, sol.v_theta1)):
            ax.plot(theta, f(theta), color=colour, label=f"mu = {i / 20:.2f}")
    for ax, name in zip(axes, ("v_r0 (normalised, per unit r)", "v_r1", "v_theta1")):
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("theta (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.suptitle("Fig. 4.2: velocity components, delta = 30 deg, theta_W = 40 deg, mu = i/20")
    save_figure(fig, out, dpi=100)
    return out


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
