"""Stagnant zones: where the order-0 velocity equations become singular (ψ⁰ = π/4, (3.21)).

Following the paper (Section 4.2) and NOTES.md, the flow beyond the ray where ψ⁰ first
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
from hoppercas.model.parameters import Hopper, Material
from hoppercas.results import FieldSolution, hermite_interpolate

__all__ = ["StagnantResult", "stagnant_zone", "stagnant_from_fields", "theta_star_from_fields"]

_QUARTER = math.pi / 4


@dataclass(frozen=True)
class StagnantResult:
    """Position of the stagnant-zone boundary.

    Attributes
    ----------
    method : {"shooting", "nlp"}
    status : int
        0 success; 2 no order-0 solution (or ψ_w on the stress singularity); 1/3/4 solver failures.
    message : str
    material, hopper : Material, Hopper
    theta_star_deg : float or None
        The critical ray θ*, degrees (θW when there is no stagnant zone).
    has_stagnant_zone : bool or None
    psi_w_deg : float
        Wall value of ψ⁰ on the hopper wall (a stagnant zone needs ψ_w > 45°).
    diagnostics : dict
    """

    method: str
    status: int
    message: str
    material: Material
    hopper: Hopper
    theta_star_deg: float | None
    has_stagnant_zone: bool | None
    psi_w_deg: float
    diagnostics: dict = field(default_factory=dict, repr=False)

    @property
    def success(self) -> bool:
        return self.status == 0

    def as_dict(self) -> dict:
        return {"theta_star_deg": self.theta_star_deg, "has_stagnant_zone": self.has_stagnant_zone,
                "status": self.status, "success": self.success, "message": self.message, "method": self.method,
                "psi_w_deg": self.psi_w_deg}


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
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)


def stagnant_zone(material: Material, hopper: Hopper, *, method: str = "shooting",
                  check: bool = False) -> StagnantResult:
    """Locate the stagnant-zone boundary θ* for ``material`` and ``hopper``.

    Parameters
    ----------
    method : {"shooting", "nlp"}
        Which solver provides the order-0 fields (default: the robust shooting search,
        which is what the stiff cases near Φ = δ need).
    check : bool
        Raise :class:`SolverError` on failure.
    """
    from hoppercas.methods.shooting import solve_shooting
    from hoppercas.methods.ipopt import solve_nlp

    if method not in ("shooting", "nlp"):
        raise ValueError(f"method must be 'shooting' or 'nlp', got {method!r}")
    if not isinstance(material, Material):
        raise ValueError(f"material must be a hoppercas.Material, got {type(material).__name__}")
    if not isinstance(hopper, Hopper):
        raise ValueError(f"hopper must be a hoppercas.Hopper, got {type(hopper).__name__}")
    t0 = time.perf_counter()
    fields = (solve_shooting if method == "shooting" else solve_nlp)(material, hopper, "order0")
    result = stagnant_from_fields(fields, method, time.perf_counter() - t0)
    if check and not result.success:
        raise SolverError(f"stagnant zone: {result.message}", result)
    return result


def stagnant_from_fields(fields: FieldSolution, method: str, solve_time_s: float = math.nan) -> StagnantResult:
    """θ* and the verdict from already solved order-0 fields (used by sweeps to warm-start)."""
    material, hopper = fields.material, fields.hopper
    diag = {"solve_time_s": solve_time_s, "fields": fields}
    psi_w = math.degrees(material.psi_w_hopper)
    if not fields.success:
        return StagnantResult(method, fields.status, fields.message, material, hopper, None, None, psi_w, diag)
    crossing = theta_star_from_fields(fields)
    has = crossing is not None and math.degrees(crossing) < hopper.half_angle
    theta_star = math.degrees(crossing) if has else hopper.half_angle
    message = (f"psi0 reaches 45 deg at theta* = {theta_star:.6g} deg: the flow beyond it is stagnant"
               if has else f"no stagnant zone: psi0 stays below 45 deg up to the hopper wall "
                           f"(psi_w = {psi_w:.6g} deg)")
    if has and not _symmetric(material):
        message += " (unequal wall frictions: the insert-side boundary is not at -theta*)"
    return StagnantResult(method, 0, message, material, hopper, theta_star, has, psi_w, diag)


def _symmetric(material: Material) -> bool:
    return material.mu == material.insert_mu
