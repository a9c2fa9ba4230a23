"""How W/R changes with the order of the expansion in r/a, over Fig. 4.7's grid.

delta = 30, 35, 40, 45 deg; theta_W = 10, 15, ..., 40 deg; mu = 0.2; stress characteristics;
orders 0..K (default 4) by the shooting reference. Prints the markdown table of docs/expansion.md
and draws W/R by order against theta_W (one panel per delta).

Run:  python examples/expansion_study.py [out.png] [K]
"""

import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hoppercas.model.parameters import Hopper, Material  # noqa: E402
from hoppercas.tasks.expansion import size_by_order  # noqa: E402

DELTAS = (30, 35, 40, 45)
ANGLES = tuple(range(10, 41, 5))


def _why(reason):
    """A short label for a reason an order is undefined."""
    if reason is None:
        return ""
    if "downstream" in reason and "insert" not in reason and "r = " in reason:
        return "downstream curve inadmissible" + (" at the top" if "theta = -" in reason else "")
    if "upstream" in reason:
        return "upstream curve inadmissible"
    if "singular" in reason:
        return "velocities singular"
    return reason.split(":")[0]


def study(K=4):
    rows = []
    for delta in DELTAS:
        for tw in ANGLES:
            t0 = time.perf_counter()
            res = size_by_order(Material(float(delta), mu=0.2), Hopper(float(tw)), order=K)
            rows.append((delta, tw, res, time.perf_counter() - t0))
    return rows


def table(rows, K):
    head = ("| δ | θW | " + " | ".join(f"W/R_{k}" for k in range(K + 1)) + " | ratios ρ_k | verdict | "
            "\\|W/R_2 − W/R_1\\|/W/R_1 | max r_top^k‖T^k‖/‖T^0‖ (k=1..K) | first undefined order: why |")
    lines = [head, "|" + "---|" * (K + 8)]
    for delta, tw, res, _ in rows:
        wr = " | ".join("—" if v is None else f"{v:.4f}" for v in res.W_over_R_by_order)
        ratios = ", ".join("—" if r is None else f"{r:.2f}" for r in res.correction_ratios)
        terms = ", ".join("—" if t is None else f"{t:.2f}" for t in res.stress_term_ratio_by_order[1:])
        undefined = [k for k, v in enumerate(res.W_over_R_by_order) if v is None]
        why = f"{undefined[0]}: {_why(res.reasons_by_order[undefined[0]])}" if undefined else ""
        w = res.W_over_R_by_order
        bar = "—" if w[1] is None or w[2] is None else f"{100 * abs(w[2] - w[1]) / w[1]:.1f} %"
        lines.append(f"| {delta} | {tw} | {wr} | {ratios} | {res.verdict} | {bar} | {terms} | {why} |")
    return "\n".join(lines)


def figure(rows, K, out):
    fig, axes = plt.subplots(2, len(DELTAS), figsize=(13, 6.4), sharex=True)
    colours = plt.get_cmap("viridis")(np.linspace(0, 0.9, K + 1))
    for col, delta in enumerate(DELTAS):
        sub = [(tw, res) for d, tw, res, _ in rows if d == delta]
        angles = [tw for tw, _ in sub]
        for k in range(K + 1):
            y = np.array([np.nan if res.W_over_R_by_order[k] is None else res.W_over_R_by_order[k] for _, res in sub])
            ref = np.array([np.nan if res.W_over_R_by_order[1] is None else res.W_over_R_by_order[1] for _, res in sub])
            style = "o-." if k == 0 else "o-"
            axes[0, col].plot(angles, y, style, color=colours[k], ms=3, label=f"order {k}")
            axes[1, col].plot(angles, 100 * (y - ref) / ref, style, color=colours[k], ms=3)
        axes[0, col].set_yscale("log")
        axes[0, col].set_title(f"delta = {delta} deg, mu = 0.2", fontsize=9)
        axes[1, col].set_xlabel("theta_W (deg)")
        axes[1, col].set_ylim(-40, 60)
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("critical W/R (-)")
    axes[1, 0].set_ylabel("(W/R_k - W/R_1) / W/R_1 (%)")
    axes[0, -1].legend(fontsize=7, title="truncated at", title_fontsize=7)
    fig.suptitle("W/R by order of the expansion in r/a (stress characteristics); missing points: order undefined",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def cost(repeats=7):
    """Warm solve times (minimum over ``repeats``) of a sizing to order 1 and to order 2, and the
    operation counts of the right-hand sides integrated (the machine is shared: counts are stable)."""
    from hoppercas.model.stages import sizing_order_stage_name, sizing_upto_stage_name, stage
    from hoppercas.tasks.sizing import size_insert

    material, hopper = Material(40.0, wall_friction=23.0), Hopper(35.0)
    lines = ["| what | order 1 | order 2 |", "|---|---|---|"]

    def best(f):
        f()  # build and warm up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f()
            times.append(time.perf_counter() - t0)
        return min(times)

    for method in ("shooting", "nlp"):
        t = [best(lambda K=K: size_by_order(material, hopper, order=K, method=method)) for K in (1, 2)]
        lines.append(f"| size_by_order, {method} (s, min of {repeats}) | {t[0]:.3f} | {t[1]:.3f} |")
    t = best(lambda: size_insert(material, hopper, method="shooting"))
    lines.append(f"| today's size_insert, shooting, orders 0+1 (s) | {t:.3f} | |")
    for what, name in (("per-order characteristics stage", sizing_order_stage_name),
                       ("all-orders characteristics stage (NLP)", sizing_upto_stage_name)):
        n = [stage(name("stress", K)).rhs.n_instructions() for K in (1, 2)]
        lines.append(f"| rhs operations, {what} | {n[0]} | {n[1]} |")
    n = [stage(name).rhs.n_instructions() for name in ("sizing_stress", "sizing_order2_stress")]
    lines.append(f"| rhs operations, today's sizing stage (orders 0+1) vs the order-2 one | {n[0]} | {n[1]} |")
    return "\n".join(lines)


def main(out="expansion_wr_by_order.png", K="4"):
    if out == "--cost":
        return cost()
    K = int(K)
    rows = study(K)
    print(table(rows, K))
    times = [t for *_, t in rows]
    print(f"\n{len(rows)} sizings to order {K}, median {np.median(times):.2f} s, total {sum(times):.1f} s")
    return figure(rows, K, out)


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
