"""Fig. 4.3: streamlines of the order-0 + order-1 velocity v = v0/r + v1 in the meridian plane.

delta = 30 deg, theta_W = 40 deg, mu = 0.2, a = 1; shown for r/a up to 0.6 around O.

Run:  python examples/fig4_3_streamlines.py [out.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas import Hopper, Material, solve  # noqa: E402
from hoppercas.plotting import save_figure  # noqa: E402

R_MAX = 0.6


def main(out="fig4_3_streamlines.png"):
    hopper = Hopper(40)
    sol = solve(Material(30, mu=0.2), hopper, "velocity", check=True)
    a, tw = hopper.a, hopper.theta_w_rad
    # Cartesian grid around O: X = distance from the axis − a, Y = height above O
    X, Y = np.meshgrid(np.linspace(-R_MAX, R_MAX, 121), np.linspace(0.0, R_MAX, 81))
    r = np.hypot(X, Y)
    theta = np.arctan2(X, Y)
    inside = (r > 0.02) & (r < R_MAX) & (np.abs(theta) < tw)
    th = np.degrees(np.clip(theta[inside], -tw, tw))
    v_r = sol.v_r0(th) / r[inside] + sol.v_r1(th)
    v_t = sol.v_theta1(th)
    U, V = np.full(X.shape, np.nan), np.full(X.shape, np.nan)
    U[inside] = v_r * np.sin(theta[inside]) + v_t * np.cos(theta[inside])
    V[inside] = v_r * np.cos(theta[inside]) - v_t * np.sin(theta[inside])
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.streamplot(X + a, Y, U, V, density=1.4, color=np.hypot(U, V), cmap="viridis", linewidth=0.8,
                  arrowsize=0.8)
    for sign, label in ((1, "hopper wall"), (-1, "insert wall")):
        ax.plot([a, a + sign * R_MAX * np.sin(tw)], [0, R_MAX * np.cos(tw)], "k", lw=2)
        ax.text(a + sign * 0.55 * R_MAX * np.sin(tw), 0.6 * R_MAX * np.cos(tw), label, fontsize=8,
                ha="left" if sign > 0 else "right")
    ax.plot([a], [0], "ko")
    ax.set_xlabel("distance from the axis (units of a)")
    ax.set_ylabel("height above O (units of a)")
    ax.set_title("Fig. 4.3: streamlines of v0/r + v1 (delta = 30 deg, theta_W = 40 deg, mu = 0.2)", fontsize=9)
    ax.set_aspect("equal")
    save_figure(fig, out, dpi=110)
    return out


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
