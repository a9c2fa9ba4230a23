"""Named scenarios and test helpers, for the tests, the examples and the bench (a documented public API).

The scenarios are data: ``problems/*.toml`` in the source tree, one file per family, read with
the standard library's :mod:`tomllib`.  Each scenario has parameters, the tasks it exercises, what
it must give (``expect``) and agreement tolerances (relative, docs/tolerances.md).  Reference
values are never stored: :func:`reference` recomputes them with the shooting solver.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from hoppercas.model.parameters import Hopper, Material
from hoppercas.tolerances import ATOL

__all__ = ["Scenario", "family", "families", "all_scenarios", "reference", "rel_error", "problems_directory"]


@dataclass(frozen=True)
class Scenario:
    """One named parameter set.

    Attributes
    ----------
    name : str
    material, hopper : dict
        Keyword arguments of :class:`~hoppercas.Material` and :class:`~hoppercas.Hopper`.
    tasks : tuple of str
        ``"fields"``, ``"stress"`` (velocities singular), ``"none"`` (no solution), ``"size"``,
        ``"size_velocity"``, ``"hard"``.
    expect : str or dict
        The outcome every method must give: ``"converged"``, ``"stagnant"``, ``"no_solution"``,
        ``"order1_undefined"``, or (hard cases) a table task → Status name with a ``reason``.
    tolerances : dict
        Relative agreement tolerances for cross-method tests.
    """

    name: str
    material: dict
    hopper: dict
    tasks: tuple = ("fields",)
    expect: object = "converged"
    tolerances: dict = field(default_factory=lambda: {"fields": 1e-8})

    def build(self):
        """(Material, Hopper) of this scenario."""
        return Material(**self.material), Hopper(**self.hopper)


def problems_directory() -> Path:
    """``$HOPPERCAS_PROBLEMS``, else the ``problems/`` folder of the source tree."""
    env = os.environ.get("HOPPERCAS_PROBLEMS")
    path = Path(env) if env else Path(__file__).resolve().parents[1] / "problems"
    if not path.is_dir():
        raise FileNotFoundError(f"no scenario folder at {path} (set HOPPERCAS_PROBLEMS to the problems/ folder)")
    return path


@lru_cache(maxsize=None)
def families() -> dict:
    """Family name → tuple of :class:`Scenario`, from every ``problems/*.toml``."""
    out = {}
    for path in sorted(problems_directory().glob("*.toml")):
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        out[path.stem] = tuple(Scenario(name=s["name"], material=s["material"], hopper=s["hopper"],
                                        tasks=tuple(s.get("tasks", ("fields",))), expect=s.get("expect", "converged"),
                                        tolerances=s.get("tolerances", {"fields": 1e-8}))
                               for s in data["scenario"])
    return out


def family(name: str) -> tuple:
    fams = families()
    if name not in fams:
        raise ValueError(f"family must be one of {tuple(fams)}, got {name!r}")
    return fams[name]


def all_scenarios() -> tuple:
    return tuple(s for fam in families().values() for s in fam)


_REFERENCES: dict = {}


def reference(scenario: Scenario, task: str = "velocity"):
    """The shooting solution of ``scenario`` for ``task`` (computed once per process).

    ``task`` is a field task (``"order0"``, ``"order1"``, ``"velocity"``) or ``"size"`` /
    ``"size_velocity"`` (a sizing result by the shooting method at its tightest tolerance).
    """
    from hoppercas.ladder import Ladder, Rung
    from hoppercas.methods.shooting import RTOL_TIGHTEST, Shooting
    from hoppercas.tasks.fields import field_task
    from hoppercas.tasks.sizing import size_insert

    key = (scenario.name, task)
    if key not in _REFERENCES:
        material, hopper = scenario.build()
        if task.startswith("size"):
            # at the reference's tightest CVODES tolerance: at the default the sizing of a few edge designs
            # (tiny W/R of velocity characteristics, Φ → δ) is itself off by 1e-8 relative (docs/hard_cases.md)
            kind = "velocity" if task == "size_velocity" else "stress"
            tightest = Ladder((Rung("shooting", Shooting(rtol=RTOL_TIGHTEST)),))
            _REFERENCES[key] = size_insert(material, hopper, characteristics=kind, method=tightest)
        else:
            _REFERENCES[key] = field_task(task, method="shooting").solve(material, hopper)
    return _REFERENCES[key]


def rel_error(value, ref, atol: float = ATOL) -> float:
    """|value − ref| / (|ref| + atol/rtol-scale): the mixed relative error the tolerances are stated in.

    Returns inf if either is None or not finite.
    """
    if value is None or ref is None or not (math.isfinite(value) and math.isfinite(ref)):
        return math.inf
    return abs(value - ref) / max(abs(ref), atol)
