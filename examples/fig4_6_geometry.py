"""Fig. 4.6: geometry of the hopper/insert system and how r* is defined.

The downstream stress characteristic from the insert's top meets the hopper wall at r_w;
r* is where the upstream characteristic through that same wall point leaves the insert wall.

Run:  python examples/fig4_6_geometry.py [out.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hoppercas import Hopper, Material  # noqa: E402
from hoppercas.plotting import plot_geometry, save_figure  # noqa: E402
from hoppercas.tasks.sizing import size_insert  # noqa: E402


def main(out="fig4_6_geometry.png"):
    result = size_insert(Material(delta=30, mu=0.2), Hopper(half_angle=30), method="shooting", check=True)
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    plot_geometry(result, order=0, ax=axes[0])
    plot_geometry(result, order=1, ax=axes[1])
    save_figure(fig, out, dpi=110)
    return out


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
