"""hoppercas: granular flow between a conical hopper and an inverted conical insert.

The fields are expanded in powers of r/a (Section 3 of the source paper):
order-0 stress (σ⁰, ψ⁰), order-1 stress (w, z), velocities (v_r⁰, v_r¹, v_θ¹); the insert is
sized by Johanson's criterion on the stress characteristics.

Quick start::

    from hoppercas import Material, Hopper, size_insert, solve
    res = size_insert(Material(delta=40, wall_friction=23), Hopper(half_angle=35))
    res.W_over_R_order1, res.status, res.answered_by
    sol = solve(Material(40, wall_friction=23), Hopper(35))
    sol.sigma0([-35, 0, 35])

Every task takes ``method="auto" | "fast" | "nlp" | "shooting"`` (sizing also ``"fast-only"``; :mod:`hoppercas.ladder`).
"""

from hoppercas.codegen.export import export as export_c
from hoppercas.errors import HoppercasError, SolverError
from hoppercas.ladder import LADDERS, METHODS, Ladder, Rung
from hoppercas.methods.fast import FixedStepShooting
from hoppercas.methods.ipopt import IpoptNLP
from hoppercas.methods.shooting import Shooting, solve_shooting
from hoppercas.methods.transcription import MultipleShooting
from hoppercas.model.parameters import Hopper, Material
from hoppercas.results import FieldSolution
from hoppercas.status import Attempt, Status
from hoppercas.tasks.batch import size_many
from hoppercas.tasks.design import DesignProblem, DesignResult
from hoppercas.tasks.fields import solve
from hoppercas.tasks.fullfield import FullField, FullSizing, TopDatum, size_full, solve_full
from hoppercas.tasks.sizing import SizingResult, SizingSolver, size_insert
from hoppercas.tasks.stagnant import StagnantResult, stagnant_zone

__all__ = ["Material", "Hopper", "solve", "size_insert", "size_many", "stagnant_zone", "DesignProblem", "export_c", "Status",
           "Attempt", "FieldSolution", "SizingResult", "SizingSolver", "StagnantResult", "DesignResult",
           "Ladder", "Rung", "LADDERS", "METHODS", "FixedStepShooting", "IpoptNLP", "Shooting", "MultipleShooting",
           "solve_shooting", "HoppercasError", "SolverError", "solve_full", "size_full", "FullField", "FullSizing",
           "TopDatum"]
__version__ = "0.2.0"
