"""The designer's check of a hopper with an insert, in physical units.

``check_design(design, method="auto")`` answers, for a :class:`~hoppercas.model.si.Design`:

1. does the bare hopper discharge in mass flow (θW against the mass-flow limit θ_max)?
2. the insert by Johanson's criterion, without and with the first-order correction, in metres:
   base radius R, gap W, bottom edge and apex above the outlet, where the characteristics meet
   the wall;
3. whether the flow between insert and wall has a stagnant zone (θ*);
4. normal and shear stress on the insert and the hopper wall, in kPa, at a few heights.

``method`` is the insert sizing's method, with the meaning it has in
:func:`hoppercas.tasks.sizing.size_insert` (and ``hoppercas size --method``); the stagnant zone and
the wall stresses are solved by their own defaults.

Everything is computed by the library in its scaled units, through the one conversion
:func:`hoppercas.model.si.to_paper`; docs/design.md derives the geometry and the scaling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hoppercas.model.si import Design, InsertPosition, PaperProblem, insert_position, to_paper, unit_scale_problem
from hoppercas.status import Status, StatusResult

__all__ = ["DesignCheck", "MassFlowCheck", "WallStress", "check_design", "mass_flow_check",
           "WALL_POINTS", "PLACEMENT_RTOL"]

#: Wall stresses are reported at this many equally spaced r from the insert's bottom edge to its apex.
WALL_POINTS = 5
#: r*/a of the sizing at the design's scale must reproduce the unit-scale r*/a that placed the insert.
PLACEMENT_RTOL = 1e-6


def _status_text(code) -> str:
    """A status in words (the Status enum's own message)."""
    return Status(int(code)).message


# ---------------------------------------------------------------------------
# Mass flow of the bare hopper
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class MassFlowCheck:
    """The bare hopper's mass-flow verdict.

    Attributes
    ----------
    theta_max_deg : float or None
        The mass-flow limit of the half angle, degrees.
    closed_form_deg : float or None
        The closed-form approximation of it.
    status : int
        0 success.
    message : str
    source : str
        ``"hoppercas.tasks.massflow"`` or :data:`CLOSED_FORM_LABEL` (the fallback when that
        module is absent).
    half_angle_deg : float
    mass_flow : bool or None
        θW < θ_max; None when θ_max is unknown.
    verdict : str
    """

    theta_max_deg: float | None
    closed_form_deg: float | None
    status: int
    message: str
    source: str
    half_angle_deg: float
    mass_flow: bool | None
    verdict: str

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("theta_max_deg", "closed_form_deg", "status", "message", "source",
                                               "half_angle_deg", "mass_flow", "verdict")}


def _mass_flow_limit(delta_deg: float, wall_friction_deg: float):
    """(theta_max_deg, closed_form_deg, status, message, source) from Jenike's limit of the bare cone."""
    from hoppercas.tasks.massflow import mass_flow_limit

    r = mass_flow_limit(delta_deg, wall_friction_deg)
    return r.theta_max_deg, r.closed_form_deg, r.status, r.message, "hoppercas.tasks.massflow"


def mass_flow_check(design: Design) -> MassFlowCheck:
    """θW of ``design`` against the mass-flow limit of its material and hopper wall."""
    m, theta_w = design.material, design.hopper.half_angle
    theta_max, closed, status, message, source = _mass_flow_limit(m.delta, m.wall_friction)
    if status is not Status.OK or theta_max is None:
        mass_flow, verdict = None, f"undetermined: {message}"
    elif theta_w < theta_max:
        mass_flow = True
        verdict = (f"mass flow expected for the bare hopper: half angle {theta_w:g} deg < theta_max = "
                   f"{theta_max:.2f} deg")
    else:
        mass_flow = False
        verdict = (f"funnel flow expected for the bare hopper: half angle {theta_w:g} deg >= theta_max = "
                   f"{theta_max:.2f} deg; an insert is needed for mass flow")
    return MassFlowCheck(theta_max, closed, status, message, source, theta_w, mass_flow, verdict)


# ---------------------------------------------------------------------------
# Wall stresses
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class WallStress:
    """Stress on one wall at one height, from T = r T⁰(θ) + r² T¹(θ).

    Attributes
    ----------
    wall : {"insert", "hopper"}
    height_m : float
        Above the outlet plane.
    r_m, r_over_a : float
        The point's distance from O along the wall's ray, and r/a.
    normal_kPa, shear_kPa : float
        T_θθ (compressive positive) and |T_rθ| of the truncated stress, kPa.
    normal_order0_kPa : float
        r T⁰_θθ alone.
    correction_ratio : float
        |r T¹_θθ / T⁰_θθ|: the first-order term relative to the leading one (small r/a: ≪ 1).
    """

    wall: str
    height_m: float
    r_m: float
    r_over_a: float
    normal_kPa: float
    shear_kPa: float
    normal_order0_kPa: float
    correction_ratio: float

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("wall", "height_m", "r_m", "r_over_a", "normal_kPa", "shear_kPa",
                                               "normal_order0_kPa", "correction_ratio")}


def _wall_stresses(problem: PaperProblem, fields, r_values) -> tuple:
    """WallStress rows on both walls at the radii ``r_values`` (m) from O."""
    tw = problem.hopper.half_angle
    T = fields.stress([-tw, tw])
    T0, T1 = T["T0"], T["T1"]  # rows rr, rθ, θθ, φφ; columns insert, hopper
    cos = math.cos(problem.hopper.theta_w_rad)
    rows = []
    for col, wall in ((0, "insert"), (1, "hopper")):
        for r in r_values:
            t = r * T0[:, col] + r * r * T1[:, col]
            rows.append(WallStress(wall=wall, height_m=problem.o_height + r * cos, r_m=float(r),
                                   r_over_a=float(r / problem.a), normal_kPa=float(problem.to_kpa(t[2])),
                                   shear_kPa=float(abs(problem.to_kpa(t[1]))),
                                   normal_order0_kPa=float(problem.to_kpa(r * T0[2, col])),
                                   correction_ratio=float(abs(r * T1[2, col] / T0[2, col]))))
    return tuple(rows)


# ---------------------------------------------------------------------------
# The check
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class DesignCheck(StatusResult):
    """Everything the designer's check found.

    Attributes
    ----------
    design : Design
    problem : PaperProblem or None
        The library's problem (a in metres); None if the insert could not be placed.
    status : Status
        OK: both sizing orders found and the insert fits; otherwise the sizing's status (BREAKDOWN:
        the corrected size is undefined, the uncorrected one is given; others: no size).
    message : str
    mass_flow : MassFlowCheck
    sizing : SizingResult or None
        The library's sizing at the design's scale.
    inserts : dict
        order (0, 1) → InsertPosition (metres) or None where that order is undefined.
    recommended_order : int or None
        1 (with correction) where defined, else 0.
    expansion_error : float or None
        The sizing's expansion-error estimate of W/R, where the library provides one.
    expansion_verdict : str or None
    stagnant : StagnantResult or None
    wall_stresses : tuple of WallStress
    warnings : tuple of str
        Assumptions the design strains (points outside the hopper, large r/a, ...).
    fields : FieldSolution or None
        The stress fields (orders 0 and 1, by the reference) the wall stresses were computed from;
        None where no insert was placed.
    diagnostics : dict
    """

    design: Design
    problem: PaperProblem | None
    status: Status
    message: str
    mass_flow: MassFlowCheck
    sizing: object = None
    inserts: dict = field(default_factory=dict)
    recommended_order: int | None = None
    expansion_error: float | None = None
    expansion_verdict: str | None = None
    stagnant: object = None
    wall_stresses: tuple = ()
    warnings: tuple = ()
    fields: object = field(default=None, repr=False)
    diagnostics: dict = field(default_factory=dict, repr=False)

    @property
    def insert(self) -> InsertPosition | None:
        """The recommended insert (with correction where defined)."""
        return None if self.recommended_order is None else self.inserts.get(self.recommended_order)

    def as_dict(self) -> dict:
        """JSON-ready: lengths in metres (keys ``*_m``), stresses in kPa, angles in degrees."""
        s = self.sizing
        inserts = {}
        for order, pos in self.inserts.items():
            inserts[f"order{order}"] = None if pos is None else {
                "r_star_m": pos.r_star, "r_wall_m": pos.r_wall, "base_radius_m": pos.base_radius,
                "base_diameter_m": pos.base_diameter, "gap_m": pos.gap, "W_over_R": pos.W_over_R,
                "bottom_height_m": pos.bottom_height, "apex_height_m": pos.apex_height,
                "wall_point_height_m": pos.wall_point_height, "wall_point_radius_m": pos.wall_point_radius}
        st = self.stagnant
        return {
            "status": int(self.status), "status_text": _status_text(self.status), "success": self.success,
            "message": self.message, "design": self.design.as_dict(),
            "paper": None if self.problem is None else {
                "a_m": self.problem.a, "o_height_m": self.problem.o_height,
                "stress_unit_Pa_per_rho_g_m": self.problem.stress_unit},
            "mass_flow": self.mass_flow.as_dict(),
            "sizing": None if s is None else {"status": int(s.status), "message": s.message, "method": s.method,
                                              "characteristics": s.characteristics},
            "inserts": inserts, "recommended_order": self.recommended_order,
            "expansion_error_W_over_R": self.expansion_error, "expansion_verdict": self.expansion_verdict,
            "stagnant": None if st is None else {"theta_star_deg": st.theta_star_deg,
                                                 "has_stagnant_zone": st.has_stagnant_zone,
                                                 "status": int(st.status), "message": st.message},
            "wall_stresses": [w.as_dict() for w in self.wall_stresses],
            "warnings": list(self.warnings),
        }


def _size(material, hopper, method):
    """The one call into the sizing task: ``method``'s ladder, with the expansion to order 2 (its error bar)."""
    from hoppercas.tasks.sizing import size_insert

    return size_insert(material, hopper, method=method, order=2)


def _r_star(result, order):
    return getattr(result, f"r_star_order{order}") if result is not None else None


def _best_order(result):
    for order in (1, 0):
        if _r_star(result, order) is not None:
            return order
    return None


def check_design(design: Design, method: str = "auto") -> DesignCheck:
    """Run the designer's whole check on ``design`` (module docstring).

    Parameters
    ----------
    design : Design
        The design in physical units.
    method : {"auto", "fast", "nlp", "shooting", "fast-only"}, optional
        The insert sizing's method (:data:`hoppercas.ladder.METHODS`), as in
        :func:`hoppercas.tasks.sizing.size_insert`; default ``"auto"``.

    Returns
    -------
    DesignCheck

    Raises
    ------
    ValueError
        For a design that is not a :class:`~hoppercas.model.si.Design`, an unknown ``method``, or a
        design whose insert does not fit the hopper (its apex above the top, or its bottom edge below
        the outlet).
    """
    from hoppercas.ladder import METHODS
    from hoppercas.model.geometry import r_top as insert_top
    from hoppercas.tasks.fields import solve
    from hoppercas.tasks.stagnant import stagnant_zone

    if not isinstance(design, Design):
        raise ValueError(f"design must be a hoppercas.model.si.Design, got {type(design).__name__}")
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    mass_flow = mass_flow_check(design)
    warnings, diagnostics = [], {}
    if design.insert.a is not None:
        problem = to_paper(design)
    else:
        # r*/a does not depend on a: size the dimensionless problem, then place the insert.
        unit = _size(*unit_scale_problem(design), method)
        diagnostics["unit_scale_sizing"] = unit
        order = _best_order(unit)
        if order is None:
            return DesignCheck(design, None, unit.status if not unit.success else Status.NOT_CONVERGED,
                               f"no insert size, so the insert cannot be placed: {unit.message}", mass_flow,
                               sizing=unit, diagnostics=diagnostics)
        if order == 0:
            warnings.append("the insert is placed by its size without correction: the corrected size is "
                            f"undefined ({unit.message})")
        problem = to_paper(design, _r_star(unit, order) / unit.hopper.a)
        diagnostics["placement_order"] = order
    sizing = _size(problem.material, problem.hopper, method)
    inserts = {}
    for order in (0, 1):
        r_star, r_wall = _r_star(sizing, order), getattr(sizing, f"r_wall_order{order}")
        inserts[order] = None if r_star is None else insert_position(problem, r_star, r_wall)
    best = _best_order(sizing)
    if design.insert.height is not None and best is not None:
        placed = inserts[diagnostics["placement_order"]]
        if placed is not None and abs(placed.bottom_height - design.insert.height) > PLACEMENT_RTOL * \
                design.insert.height:
            warnings.append(f"the sizing at the design's scale puts the bottom edge at {placed.bottom_height:.6g} m, "
                            f"not at insert.height = {design.insert.height:g} m (r*/a differs between scales)")
    if best is not None:
        _check_fit(design, problem, inserts[best], best)
        warnings.extend(_placement_warnings(design, problem, inserts, best))
    expansion_error, expansion_verdict = _expansion_estimate(sizing)
    stagnant = stagnant_zone(problem.material, problem.hopper)
    wall_stresses, fields = (), None
    if best is not None:
        # the wall stresses from the reference's fields (through its ladder: one answer path)
        fields = solve(problem.material, problem.hopper, "order1", method="shooting")
        if fields.success:
            pos = inserts[best]
            top = insert_top(problem.hopper.theta_w_rad, problem.a)
            wall_stresses = _wall_stresses(problem, fields, np.linspace(pos.r_star, top, WALL_POINTS))
            worst = max(w.correction_ratio for w in wall_stresses)
            if worst > 0.5:
                warnings.append(f"the first-order stress term reaches {worst:.2g} of the leading one on the walls "
                                f"(r/a up to {max(w.r_over_a for w in wall_stresses):.3g}): the expansion in r/a is "
                                f"used outside its small-r/a range there; treat those stresses as indicative")
            tensile = [w for w in wall_stresses if not w.normal_kPa > 0]
            if tensile:
                w = tensile[0]
                warnings.append(f"the truncated normal stress on the {w.wall} wall is not compressive at "
                                f"{w.height_m:.4g} m above the outlet (r/a = {w.r_over_a:.3g}, {w.normal_kPa:.3g} kPa): "
                                f"the expansion has broken down there; those stresses are not physical")
        else:
            warnings.append(f"wall stresses not available: the field solve failed ({fields.message})")
    if stagnant.success and stagnant.has_stagnant_zone:
        warnings.append(f"a stagnant zone is predicted next to the hopper wall beyond theta* = "
                        f"{stagnant.theta_star_deg:.4g} deg (hopper wall at {design.hopper.half_angle:g} deg; psi0 "
                        f"reaches 45 deg there, the source paper's criterion): by that criterion the material next "
                        f"to the wall does not flow, even with this insert")
    if best is None:
        status = sizing.status if not sizing.success else Status.NOT_CONVERGED
        message = f"no insert size: {sizing.message}"
    elif best == 0:
        status = sizing.status if not sizing.success else Status.BREAKDOWN
        message = f"the corrected insert size is undefined; the size without correction is given: {sizing.message}"
    else:
        status, message = Status.OK, f"insert sized with and without correction: {sizing.message}"
    return DesignCheck(design=design, problem=problem, status=status, message=message, mass_flow=mass_flow,
                       sizing=sizing, inserts=inserts, recommended_order=best, expansion_error=expansion_error,
                       expansion_verdict=expansion_verdict, stagnant=stagnant, wall_stresses=wall_stresses,
                       warnings=tuple(warnings), fields=fields, diagnostics=diagnostics)


def _expansion_estimate(sizing):
    """(the error bar of the corrected W/R or None, the expansion's verdict or None) (docs/expansion.md)."""
    return sizing.expansion_error_W_over_R, sizing.expansion_verdict


def _check_fit(design: Design, problem: PaperProblem, pos: InsertPosition, order: int):
    """ValueError if the recommended insert's bottom edge is not above the outlet."""
    if pos.bottom_height > 0:
        return
    h = design.hopper
    ratio = pos.r_star / problem.a
    a_min = h.outlet_diameter / 2 / (1 + ratio * math.sin(h.theta_w_rad))
    label = "with" if order == 1 else "without"
    raise ValueError(f"the insert does not fit: sized {label} correction, its bottom edge would be "
                     f"{-pos.bottom_height:.4g} m below the outlet (insert.a = {problem.a:.6g} m; it must be > "
                     f"{a_min:.6g} m, or give insert.height)")


def _placement_warnings(design: Design, problem: PaperProblem, inserts: dict, best: int) -> list:
    out = []
    h = design.hopper
    if problem.o_height < 0:
        out.append(f"O, where the insert's surface continued meets the hopper wall, lies {-problem.o_height:.4g} m "
                   f"below the outlet plane: the wedge the expansion describes near O is not inside the hopper")
    for order, pos in inserts.items():
        if pos is None:
            continue
        label = "with" if order == 1 else "without"
        if pos.wall_point_height > h.height:
            out.append(f"sized {label} correction, the characteristics meet the hopper wall {pos.wall_point_height:.4g} "
                       f"m above the outlet, above the top of the conical section ({h.height:g} m)")
        if pos.wall_point_height < 0:
            out.append(f"sized {label} correction, the characteristics meet the hopper wall's extension below the "
                       f"outlet ({pos.wall_point_height:.4g} m)")
        if order != best and pos.bottom_height <= 0:
            out.append(f"sized {label} correction, the insert's bottom edge would be below the outlet")
    return out
