"""Fig. 4.1: stress components for delta = 30 deg, theta_W = 40 deg, mu = i/20 (i = 0..7).

Order-0 components T0 (units rho g r) and order-1 components T1 (units rho g r^2 / a), from the
NLP solver (one built solver for all eight cases, each warm-started from the previous).

Run:  python examples/fig4_1_stress.py [out.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas import Hopper, Material, solve  # noqa: E402
from hoppercas.plotting import save_figure  # noqa: E402

NAMES = ("rr", "r theta", "theta theta", "phi phi")


def solutions(task="order1"):
    out, guess = [], None
    for i in range(8):
        sol = solve(Material(30, mu=i / 20), Hopper(40), task, initial_guess=guess, check=True)
        out.append((i / 20, sol))
        guess = sol
    return out


def main(out="fig4_1_stress.png"):
    theta = np.linspace(-40, 40, 161)
    fig, axes = plt.subplots(2, 4, figsize=(14, 6.5), sharex=True)
    colours = plt.cm.viridis(np.linspace(0, 0.9, 8))
    for (mu, sol), colour in zip(solutions(), colours):
        st = sol.stress(theta)
        for k in range(4):
            axes[0, k].plot(theta, st["T0"][k], color=colour, label=f"mu = {mu:.2f}")
            axes[1, k].plot(theta, st["T1"][k], color=colour)
    for k, name in enumerate(NAMES):
        axes[0, k].set_title(f"T0_{name}", fontsize=9)
        axes[1, k].set_title(f"T1_{name}", fontsize=9)
        axes[1, k].set_xlabel("theta (deg)")
    axes[0, 0].set_ylabel("order 0 (rho g r)")
    axes[1, 0].set_ylabel("order 1 (rho g r^2 / a)")
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("Fig. 4.1: stress components, delta = 30 deg, theta_W = 40 deg, mu = i/20")
    save_figure(fig, out, dpi=100)
    return out


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
