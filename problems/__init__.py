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
        a stagnant zone makes the velocities singular), ``"none"`` (no order-0 solution exists).
    expect : str
        ``"converged"``, ``"stagnant"`` (stresses converge, velocities singular) or ``"no_solution"``.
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


FAMILIES = {"fig41": _fig41(), "delta40": _delta40(), "special": _special()}


def family(name: str) -> tuple:
    if name not in FAMILIES:
        raise ValueError(f"family must be one of {tuple(FAMILIES)}, got {name!r}")
    return FAMILIES[name]


def all_scenarios() -> tuple:
    return tuple(s for fam in FAMILIES.values() for s in fam)


_REFERENCES: dict = {}


def reference(scenario: Scenario, task: str = "velocity"):
    """The shooting solution of ``scenario`` for ``task`` (computed once per process)."""
    from hoppercas.shooting import solve_shooting

    key = (scenario.name, task)
    if key not in _REFERENCES:
        material, hopper = scenario.build()
        _REFERENCES[key] = solve_shooting(material, hopper, task)
    return _REFERENCES[key]
