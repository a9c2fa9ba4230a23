"""Named scenarios shared by tests, examples and the bench.

Each scenario is data: parameters, the task(s) it exercises and tolerances.
Reference values are never pasted here: :func:`reference` computes them with
the project's own shooting solver (cached per process).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hoppercas.parameters import Hopper, Material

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


FAMILIES = {"fig41": _fig41(), "delta40": _delta40(), "special": _special(), "sizing": _sizing()}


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
    ``"size_velocity"`` (a :class:`~hoppercas.sizing.SizingResult` by the shooting method).
    """
    from hoppercas.shooting import solve_shooting
    from hoppercas.sizing import size_insert

    key = (scenario.name, task)
    if key not in _REFERENCES:
        material, hopper = scenario.build()
        if task.startswith("size"):
            kind = "velocity" if task == "size_velocity" else "stress"
            _REFERENCES[key] = size_insert(material, hopper, characteristics=kind, method="shooting")
        else:
            _REFERENCES[key] = solve_shooting(material, hopper, task)
    return _REFERENCES[key]
