"""hoppercas: granular flow between a conical hopper and an inverted conical insert.

The fields are expanded in powers of r/a (Section 3 of the source paper):
order-0 stress (σ⁰, ψ⁰), order-1 stress (w, z), velocities (v_r⁰, v_r¹, v_θ¹).

Quick start::

    from hoppercas import Material, Hopper, solve_shooting
    sol = solve_shooting(Material(delta=40, wall_friction=23), Hopper(half_angle=35))
    sol.sigma0([-35, 0, 35])
"""

from hoppercas.errors import HoppercasError, SolverError
from hoppercas.model.parameters import Hopper, Material
from hoppercas.results import FieldSolution
from hoppercas.methods.shooting import solve_shooting

__all__ = ["Material", "Hopper", "FieldSolution", "solve_shooting", "HoppercasError", "SolverError"]
__version__ = "0.1.0"
