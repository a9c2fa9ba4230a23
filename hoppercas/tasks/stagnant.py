"""Stagnant zones: where the order-0 velocity equations become singular (ψ⁰ = π/4, (3.21)).

Following the paper (Section 4.2, docs/notation.md), the flow beyond the ray where ψ⁰ first
reaches +45° on the way from the insert wall to the hopper wall is interpreted as stagnant.
θ* is that ray; θ* = θ2 (= θW) means no stagnant zone.  By the symmetry of the order-0
problem with equal wall frictions, −θ* bounds the matching region at the insert wall.

Only the order-0 stress stage is solved (no velocities are needed to locate θ*).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hoppercas.errors import SolverError
from hoppercas.model.parameters import Hopper, Material, require_problem
from hoppercas.results import FieldSolution, hermite_interpolate
from hoppercas.status import Status, StatusResult
from hoppercas.tasks.fields import solve

__all__ = ["StagnantResult", "stagnant_zone", "stagnant_from_fields", "theta_star_from_fields"]

_QUARTER = math.pi / 4
#: The bisection for θ* stops at this width (radians): the rounding of θ (|θ| < π/2), a local numeric.
_BISECTION_WIDTH = 1e-15


@dataclass(frozen=True)
class StagnantResult(StatusResult):
    """Position of the stagnant-zone boundary.

    Attributes
    ----------
    method : {"nlp", "shooting"}
        The method whose order-0 fields gave θ*.
    status : Status
        OK; NO_SOLUTION (no order-0 solution, or ψ_w on the stress singularity); solver failures.
    message : str
    material, hopper : Material, Hopper
    theta_star_deg : float or None
        The critical ray θ*, degrees (θW when there is no stagnant zone).
    has_stagnant_zone : bool or None
    psi_w_deg : float
        Wall value of ψ⁰ on the hopper wall (a stagnant zone needs ψ_w > 45°).
    fields : FieldSolution
        The order-0 fields θ* was read from.
    answered_by : str
    attempts : tuple of Attempt
    solve_time_s : float
    """

    method: str
    status: Status
    message: str
    material: Material
    hopper: Hopper
    theta_star_deg: float | None
    has_stagnant_zone: bool | None
    psi_w_deg: float
    fields: FieldSolution | None = field(default=None, repr=False)
    answered_by: str = ""
    attempts: tuple = ()
    solve_time_s: float = math.nan

    def as_dict(self) -> dict:
        return {"theta_star_deg": self.theta_star_deg, "has_stagnant_zone": self.has_stagnant_zone,
                "status": int(self.status), "status_name": self.status.name, "success": self.success,
                "message": self.message, "method": self.method, "answered_by": self.answered_by,
                "attempts": [a.as_dict() for a in self.attempts], "psi_w_deg": self.psi_w_deg,
                "solve_time_s": self.solve_time_s}


def theta_star_from_fields(solution: FieldSolution) -> float | None:
    """θ* (radians) from order-0 fields: the first θ where ψ⁰ = +45°, or None if it never gets there.

    The crossing is bracketed on the node grid and refined by bisection on the cubic-Hermite
    interpolant (accurate to the interpolant's O(h⁴) error).
    """
    psi = solution.states[solution.state_names.index("psi0")]
    theta = solution.theta
    above = np.nonzero(psi >= _QUARTER)[0]
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0:
        return float(theta[0])  # ψ⁰ ≥ 45° on the insert wall already (ψ_w(insert) < −… cannot give this)
    row = [solution.state_names.index("psi0")]
    lo, hi = theta[k - 1], theta[k]
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        value = hermite_interpolate(theta, solution.states[row], solution.rates[row], [mid])[0, 0]
        lo, hi = (mid, hi) if value < _QUARTER else (lo, mid)
        if hi - lo < _BISECTION_WIDTH:
            break
    return 0.5 * (lo + hi)


def stagnant_zone(material: Material, hopper: Hopper, *, method="auto",
                  check: bool = False) -> StagnantResult:
    """Locate the stagnant-zone boundary θ* for ``material`` and ``hopper``.

    Parameters
    ----------
    method : {"auto", "nlp", "shooting"} or Ladder
        How the order-0 fields are found (:func:`hoppercas.tasks.fields.solve`); ``"auto"`` hands the
        stiff cases near Φ = δ on to the shooting reference.
    check : bool
        Raise :class:`SolverError` on failure.
    """
    require_problem(material, hopper)
    t0 = time.perf_counter()
    fields = solve(material, hopper, "order0", method=method)
    result = stagnant_from_fields(fields, time.perf_counter() - t0)
    if check and not result.success:
        raise SolverError(f"stagnant zone: {result.message}", result)
    return result


def stagnant_from_fields(fields: FieldSolution, solve_time_s: float = math.nan) -> StagnantResult:
    """θ* and the verdict from already solved order-0 fields (used by sweeps to warm-start)."""
    material, hopper = fields.material, fields.hopper
    psi_w = math.degrees(material.psi_w_hopper)
    common = dict(method=fields.method, material=material, hopper=hopper, psi_w_deg=psi_w, fields=fields,
                  answered_by=fields.answered_by, attempts=fields.attempts, solve_time_s=solve_time_s)
    if not fields.success:
        return StagnantResult(status=fields.status, message=fields.message, theta_star_deg=None,
                              has_stagnant_zone=None, **common)
    crossing = theta_star_from_fields(fields)
    has = crossing is not None and math.degrees(crossing) < hopper.half_angle
    theta_star = math.degrees(crossing) if has else hopper.half_angle
    message = (f"psi0 reaches 45 deg at theta* = {theta_star:.6g} deg: the flow beyond it is stagnant"
               if has else f"no stagnant zone: psi0 stays below 45 deg up to the hopper wall "
                           f"(psi_w = {psi_w:.6g} deg)")
    if has and not _symmetric(material):
        message += " (unequal wall frictions: the insert-side boundary is not at -theta*)"
    return StagnantResult(status=Status.OK, message=message, theta_star_deg=theta_star, has_stagnant_zone=has,
                          **common)


def _symmetric(material: Material) -> bool:
    return material.mu == material.insert_mu
