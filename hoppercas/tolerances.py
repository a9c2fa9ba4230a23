"""Every acceptance tolerance of hoppercas, in one table, with what it measures and how.

Accuracy claims are *mixed relative/absolute*: a quantity x with error e is accepted when
``e <= rtol * |x| + atol``, with the absolute floor ``atol`` (:data:`ATOL`) far below any physical
size (:func:`within`).  Residuals of equations that are already scaled (boundary conditions of
order-one fields, interval defects divided by max(1, |x|)) are compared directly.

The code reads its tolerances from here (``TOLERANCES[name]``, or the entry's :class:`Tolerance`
in :data:`TABLE`); module constants such as ``shooting.BC_TOLERANCE`` are the same objects under
their module's name.  Numerics that are genuinely local to one algorithm (a bisection's stopping
width, a division guard, the step at which a Newton iteration is at rounding level) are named
constants in their module, with a comment saying why, and are not listed here.
docs/tolerances.md explains each entry; its table and the README state the values of this one
(a test parses them).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TOLERANCES", "TABLE", "Tolerance", "RTOL", "ATOL", "SCALES", "within", "describe"]

#: How an entry's value is compared:
#: "relative" — |e| <= value * |x| + floor (the mixed criterion, :func:`within`);
#: "absolute" — |e| <= value, in the quantity's own unit (given in the meaning);
#: "scaled" — a residual whose rows are already of order one (boundary conditions of order-one
#: fields, ln r of the characteristics, interval defects divided by max(1, |x|)) <= value.
SCALES = ("relative", "absolute", "scaled")


@dataclass(frozen=True)
class Tolerance:
    """One entry of :data:`TABLE`.

    Attributes
    ----------
    value : float
    scale : {"relative", "absolute", "scaled"}
        How it is compared (:data:`SCALES`).
    floor : float or None
        The absolute floor added to a relative tolerance (:data:`ATOL` for the answers; CVODES' absolute
        tolerance, a tenth of its relative one; 0 where the check has none); None for the others.
    meaning : str
        What it measures, in words.
    """

    value: float
    scale: str
    floor: float | None
    meaning: str

    def __post_init__(self):
        if self.scale not in SCALES:
            raise ValueError(f"scale must be one of {SCALES}, got {self.scale!r}")
        if (self.scale == "relative") != (self.floor is not None):
            raise ValueError("a relative tolerance has an absolute floor, the others none")


#: Relative accuracy the library promises on what it prints (W/R, r*, r_w, field values).
RTOL = 1e-8
#: The absolute floor of every relative criterion: the fast path accepts an answer where its error
#: estimates are <= rtol |W/R| + ATOL, and the tests compare relative to max(|ref|, ATOL).  Far below
#: any physical size (lengths in units of a, stresses in units of rho g a, so physical values are of
#: order 1e-6 .. 1e3; W/R >= 1e-5).
ATOL = 1e-12

#: name -> Tolerance: every acceptance tolerance of the library.
TABLE = {
    "answer": Tolerance(RTOL, "relative", ATOL, "error promised on W/R, r*, r_w and the fields, against the "
                                                "shooting reference"),
    "atol": Tolerance(ATOL, "absolute", None, "the absolute floor of every relative tolerance (rtol |x| + atol)"),
    "fast_estimate": Tolerance(RTOL, "relative", ATOL, "the fast path accepts an answer only where its Richardson "
                                                       "error estimates of W/R and of the curves are <= this times "
                                                       "|W/R| plus the floor"),
    "fast_residual": Tolerance(1e-10, "scaled", None, "boundary residuals of the fast path's Newton iterations"),
    "fast_step": Tolerance(1e-6, "scaled", None, "a fast-path block stops iterating after a Newton step of max-norm "
                                                 "<= this, relative to max(1, |u|) (quadratic convergence: what is "
                                                 "left is of the order of its square; fast_residual decides)"),
    "nlp_residual": Tolerance(1e-9, "scaled", None, "continuity and boundary residuals of an NLP solution"),
    "ipopt_tol": Tolerance(1e-12, "scaled", None, "IPOPT's own stopping tolerances (tol, constr_viol_tol) of the "
                                                  "field and mass-flow NLPs; an answer is then held to nlp_residual "
                                                  "and the re-check"),
    "recheck": Tolerance(1e-8, "scaled", None, "CVODES from each node of a solution to the next, |defect| / "
                                               "max(1, |x|), and the re-traced characteristics' ln r on the wall"),
    "shooting_bc": Tolerance(1e-9, "scaled", None, "boundary residuals of a shooting solution"),
    "cvodes_rtol": Tolerance(1e-12, "relative", 1e-13, "CVODES' relative tolerance (its absolute one a tenth of it) "
                                                       "in the shooting reference, the re-checks, the tracing of "
                                                       "characteristics and the NLPs' CVODES intervals"),
    "cvodes_rtol_tightest": Tolerance(1e-14, "relative", 1e-15, "the tightest CVODES tolerance the reference "
                                                                "tightens to (tenfold steps) where Newton stalls at "
                                                                "the integrator's noise, rather than loosen a check"),
    "margin": Tolerance(1e-6, "absolute", None, "a characteristic is admissible while its margin cos(eps +- psi) "
                                                "(or D/|T|, dimensionless) exceeds this"),
    "design_constraint": Tolerance(1e-7, "absolute", None, "a DesignProblem answer: its user constraints' "
                                                           "violation, and r* (units of a) against the shooting "
                                                           "reference re-solved at the optimum"),
    "massflow_recheck": Tolerance(1e-7, "absolute", None, "the mass-flow NLP's answer re-integrated by CVODES must "
                                                          "meet psi(thetaW) = psi_w to this (radians)"),
    "massflow_fold": Tolerance(1e-9, "absolute", None, "|d thetaW / d ln sigma0| (radians) the shooting accepts "
                                                       "as on the fold of the mass-flow limit"),
    "massflow_fold_nlp": Tolerance(1e-5, "absolute", None, "the same for the mass-flow NLP's optimum, re-integrated "
                                                           "by CVODES (its RK4 grid's error)"),
    "massflow_branch_end": Tolerance(1e-8, "relative", 0.0, "the mass-flow branch's end must match the closed "
                                                            "form theta_c to this"),
    "drawing": Tolerance(1e-3, "relative", 0.0, "a design file's hopper height and top diameter, both given, must "
                                                "agree to this (drawings are rounded to the millimetre)"),
}

#: name -> value (what the code reads).
TOLERANCES = {name: entry.value for name, entry in TABLE.items()}


def describe(name: str) -> str:
    """The meaning of tolerance ``name``, in words, with how it is compared."""
    entry = TABLE[name]
    floor = f", absolute floor {entry.floor:g}" if entry.floor is not None else ""
    return f"{entry.meaning} ({entry.scale}{floor})"


def within(error: float, value: float, rtol: float = RTOL, atol: float = ATOL) -> bool:
    """The mixed criterion ``|error| <= rtol * |value| + atol`` (False for NaN)."""
    return bool(abs(error) <= rtol * abs(value) + atol)
