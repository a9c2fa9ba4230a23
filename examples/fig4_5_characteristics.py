"""Fig. 4.5: downstream characteristics from the insert top, order 0 (dash-dot) vs order 1 (solid).

Left: velocity characteristics; right: stress characteristics. delta = 30 deg, theta_W = 40 deg,
mu = 0, 0.2, 0.4.

Run:  python examples/fig4_5_characteristics.py [out.png]
"""

import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas import Hopper, Material, solve  # noqa: E402
from hoppercas.tasks.characteristics import trace_characteristic  # noqa: E402
from hoppercas.plotting import meridian_xy, save_figure  # noqa: E402


def main(out="fig4_5_characteristics.png"):
    hopper = Hopper(40)
    r_top = hopper.a / math.sin(hopper.theta_w_rad)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, kind in zip(axes, ("velocity", "stress")):
        for mu, colour in zip((0.0, 0.2, 0.4), ("tab:blue", "tab:orange", "tab:green")):
            fields = solve(Material(30, mu=mu), hopper, "order1", check=True)
            for order, style in ((0, "-."), (1, "-")):
                c = trace_characteristic(fields, r_top, "downstream", order, kind)
                x, y = meridian_xy(c.r, np.radians(c.theta_deg), hopper.a)
                ax.plot(x, y, style, color=colour, label=f"mu = {mu:g}, order {order}" +
                        ("" if c.success else " (breaks down)"))
        for theta in (-hopper.theta_w_rad, hopper.theta_w_rad):
            x, y = meridian_xy(np.array([0.0, 1.1 * r_top]), theta, hopper.a)
            ax.plot(x, y, "k", lw=1.5)
        ax.set_title(f"downstream {kind} characteristics from the insert top", fontsize=9)
        ax.set_xlabel("distance from the axis (units of a)")
        ax.set_ylabel("height above O (units of a)")
        ax.set_aspect("equal")
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 4.5: delta = 30 deg, theta_W = 40 deg; dash-dot: order 0, solid: order 1")
    save_figure(fig, out, dpi=100)
    return out


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
