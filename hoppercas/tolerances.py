"""Every acceptance tolerance of hoppercas, in one table, with what it measures and how.

Accuracy claims are *mixed relative/absolute*: a quantity x with error e is accepted when
``e <= rtol * |x| + atol``, with ``atol`` far below any physical size (:func:`within`).  Residuals of
equations that are already scaled (boundary conditions of order-one fields, interval defects
divided by max(1, |x|)) are compared directly.  docs/tolerances.md explains each entry.
"""

from __future__ import annotations

__all__ = ["TOLERANCES", "RTOL", "ATOL", "within", "describe"]

#: Relative accuracy the library promises on what it prints (W/R, r*, r_w, field values).
RTOL = 1e-8
#: The absolute floor of the mixed criterion: far below any physical size (lengths in units of a,
#: stresses in units of rho g a, so physical values are order 1e-6 .. 1e3).
ATOL = 1e-14

#: name -> (value, meaning).  Values are relative unless the meaning says otherwise.
_TABLE = {
    "answer": (RTOL, "relative error promised on W/R, r*, r_w and the fields (plus ATOL)"),
    "fast_estimate": (RTOL, "the fast path accepts only where its Richardson error estimates of W/R and of the "
                            "curves are <= this times |W/R| (plus ATOL)"),
    "fast_residual": (1e-10, "boundary residuals of the fast path's Newton iterations (scaled, order-one rows)"),
    "nlp_residual": (1e-9, "continuity and boundary residuals of an NLP solution (scaled, order-one rows)"),
    "recheck": (1e-8, "CVODES from each node of a multiple-shooting solution to the next, |defect| / max(1, |x|)"),
    "shooting_bc": (1e-9, "boundary residuals of a shooting solution (scaled, order-one rows)"),
    "margin": (1e-6, "a characteristic is admissible while its margin cos(eps +- psi) (or D/|T|) exceeds this"),
    "design_constraint": (1e-7, "a DesignProblem answer: its user constraints, and r* against the shooting reference "
                                "re-solved at the optimum"),
}

TOLERANCES = {name: value for name, (value, _) in _TABLE.items()}


def describe(name: str) -> str:
    """The meaning of tolerance ``name``, in words."""
    return _TABLE[name][1]


def within(error: float, value: float, rtol: float = RTOL, atol: float = ATOL) -> bool:
    """The mixed criterion ``|error| <= rtol * |value| + atol`` (False for NaN)."""
    return bool(abs(error) <= rtol * abs(value) + atol)
