"""Named scenarios shared by tests, examples and the bench.

Each scenario is data: parameters, the task(s) it exercises and tolerances.
Reference values are never pasted here: :func:`reference` computes them with
the project's own shooting solver (cached per process).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hoppercas.model.parameters import Hopper, Material

__all__ = ["Scenario", "FAMILIES", "all_scenarios", "family", "reference"]


@dataclass(frozen=True)
class Scenario:
    """One named parameter set.

    Attributes
    ----------
    name : str
    material : dict
        Keyword arguments of :class:`hoppercas.Material`.
    hopper : dict
        Keyword arguments of :class:`hoppercas.Hopper`.
    tasks : tuple of str
        What the scenario is for: ``"fields"`` (all stages), ``"stress"`` (order 0 + 1 only:
        a stagnant zone makes the velocities singular), ``"none"`` (no order-0 solution exists),
        ``"size"`` / ``"size_velocity"`` (insert sizing with stress / velocity characteristics).
    expect : str
        ``"converged"``, ``"stagnant"`` (stresses converge, velocities singular), ``"no_solution"``,
        or ``"order1_undefined"`` (sizing: the corrected characteristics break down).
    tolerances : dict
        Agreement tolerances for cross-method tests (absolute, in field units).
    """

    name: str
    material: dict
    hopper: dict
    tasks: tuple = ("fields",)
    expect: str = "converged"
    tolerances: dict = field(default_factory=lambda: {"fields": 1e-8})

    def build(self):
        """(Material, Hopper) of this scenario."""
        return Material(**self.material), Hopper(**self.hopper)


def _fig41():
    # Fig. 4.1/4.2 of the paper: delta = 30 deg, theta_W = 40 deg, mu = i/20, i = 0..7.
    return tuple(Scenario(f"fig41_mu{i:02d}", {"delta": 30.0, "mu": i / 20}, {"half_angle": 40.0})
                 for i in range(8))


def _delta40():
    # The README's example family: delta = 40 deg, theta_W = 35 deg, several wall frictions.
    return tuple(Scenario(f"delta40_phi{phi:g}", {"delta": 40.0, "wall_friction": phi}, {"half_angle": 35.0})
                 for phi in (0.0, 10.0, 23.0, 28.0))


def _special():
    return (
        Scenario("unequal_walls", {"delta": 40.0, "wall_friction": 20.0, "insert_wall_friction": 10.0},
                 {"half_angle": 30.0, "a": 2.0}),
        Scenario("stagnant_psiw_beyond_45", {"delta": 40.0, "wall_friction": 35.0}, {"half_angle": 30.0},
                 tasks=("stress",), expect="stagnant"),
        Scenario("small_delta_no_solution", {"delta": 5.0, "wall_friction": 2.0}, {"half_angle": 30.0},
                 tasks=("none",), expect="no_solution"),
    )


def _sizing():
    # Fig. 4.7 (mu = 0.2, W/R against the half angle) and Fig. 4.8 (theta_W = 30 deg, against mu),
    # plus a scaled geometry and the velocity-characteristics variant.
    fig47 = tuple(Scenario(f"fig47_delta{d}_tw{tw}", {"delta": float(d), "mu": 0.2}, {"half_angle": float(tw)},
                           tasks=("size",), tolerances={"W_over_R": 1e-8})
                  for d in (30, 40) for tw in (20, 30, 40))
    fig48 = tuple(Scenario(f"fig48_delta40_mu{mu:g}", {"delta": 40.0, "mu": mu}, {"half_angle": 30.0},
                           tasks=("size",), tolerances={"W_over_R": 1e-8})
                  for mu in (0.0, 0.1, 0.3, 0.5))
    return fig47 + fig48 + (
        Scenario("size_scaled_a", {"delta": 40.0, "mu": 0.2}, {"half_angle": 30.0, "a": 2.5},
                 tasks=("size",), tolerances={"W_over_R": 1e-8}),
        Scenario("size_velocity", {"delta": 30.0, "mu": 0.2}, {"half_angle": 30.0},
                 tasks=("size_velocity",), tolerances={"W_over_R": 1e-8}),
        Scenario("size_order1_breakdown", {"delta": 45.0, "mu": 0.4}, {"half_angle": 40.0},
                 tasks=("size",), expect="order1_undefined"),
    )


def wall_friction_for_psi_w(delta: float, psi_w_deg: float) -> float:
    """The wall friction angle (deg) at which psi_w of (3.6) equals ``psi_w_deg`` (bisection)."""
    import math

    from hoppercas.model.equations import psi_wall

    lo, hi = 0.0, delta
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if math.degrees(psi_wall(math.radians(delta), math.tan(math.radians(mid)))) < psi_w_deg:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _hard():
    """Issue 8's hard-case suite: each case says what it stresses; ``expect`` is informative only."""
    near45 = [(f"hard_psiw_{tag}", {"delta": 40.0, "wall_friction": wall_friction_for_psi_w(40.0, target)},
               {"half_angle": 30.0}) for tag, target in (("44p6", 44.6), ("45p4", 45.4))]
    cases = [
        ("hard_phi_near_delta30", {"delta": 30.0, "wall_friction": 29.95}, {"half_angle": 30.0}),
        ("hard_phi_near_delta40", {"delta": 40.0, "wall_friction": 39.95}, {"half_angle": 35.0}),
        *near45,
        ("hard_stagnant_beyond45", {"delta": 40.0, "wall_friction": 36.0}, {"half_angle": 30.0}),
        ("hard_mu_zero", {"delta": 30.0, "mu": 0.0}, {"half_angle": 40.0}),
        ("hard_small_delta", {"delta": 5.0, "wall_friction": 2.0}, {"half_angle": 30.0}),
        ("hard_half_angle_60", {"delta": 40.0, "wall_friction": 20.0}, {"half_angle": 60.0}),
        ("hard_half_angle_70", {"delta": 30.0, "mu": 0.2}, {"half_angle": 70.0}),
        ("hard_a_small", {"delta": 40.0, "mu": 0.2}, {"half_angle": 30.0, "a": 0.3}),
        ("hard_a_large", {"delta": 40.0, "mu": 0.2}, {"half_angle": 30.0, "a": 5.0}),
        ("hard_fig44_delta22p5_end", {"delta": 22.5, "wall_friction": 22.49}, {"half_angle": 30.0}),
        ("hard_fig44_delta40_end", {"delta": 40.0, "wall_friction": 39.99}, {"half_angle": 30.0}),
        ("hard_order1_turns_far", {"delta": 45.0, "mu": 0.2}, {"half_angle": 40.0}),
        ("hard_order1_breakdown", {"delta": 45.0, "mu": 0.4}, {"half_angle": 40.0}),
    ]
    return tuple(Scenario(name, m, h, tasks=("hard",), expect="any") for name, m, h in cases)


def _design_grid():
    # A coarse grid over the design space, for the fast path's error estimate (docs/sizing.md):
    # steep hoppers with high friction are where 160 RK4 steps stop being enough.
    undefined = {(50, 0.3, 40)}  # the corrected curves break down (shooting says so)
    return tuple(Scenario(f"grid_delta{d}_mu{mu:g}_tw{tw}", {"delta": float(d), "mu": mu}, {"half_angle": float(tw)},
                          tasks=("size",), expect="order1_undefined" if (d, mu, tw) in undefined else "converged",
                          tolerances={"W_over_R": 1e-8})
                 for d in (30, 40, 50) for mu in (0.1, 0.3, 0.5) for tw in (15, 30, 40))


FAMILIES = {"fig41": _fig41(), "delta40": _delta40(), "special": _special(), "sizing": _sizing(),
            "hard": _hard(), "design_grid": _design_grid()}


def family(name: str) -> tuple:
    if name not in FAMILIES:
        raise ValueError(f"family must be one of {tuple(FAMILIES)}, got {name!r}")
    return FAMILIES[name]


def all_scenarios() -> tuple:
    return tuple(s for fam in FAMILIES.values() for s in fam)


_REFERENCES: dict = {}


def reference(scenario: Scenario, task: str = "velocity"):
    """The shooting solution of ``scenario`` for ``task`` (computed once per process).

    ``task`` is a field task (``"order0"``, ``"order1"``, ``"velocity"``) or ``"size"`` /
    ``"size_velocity"`` (a :class:`~hoppercas.tasks.sizing.SizingResult` by the shooting method).
    """
    from hoppercas.methods.shooting import solve_shooting
    from hoppercas.tasks.sizing import size_insert

    key = (scenario.name, task)
    if key not in _REFERENCES:
        material, hopper = scenario.build()
        if task.startswith("size"):
            kind = "velocity" if task == "size_velocity" else "stress"
            _REFERENCES[key] = size_insert(material, hopper, characteristics=kind, method="shooting")
        else:
            _REFERENCES[key] = solve_shooting(material, hopper, task)
    return _REFERENCES[key]
