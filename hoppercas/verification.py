"""Independent checks of a solution against the full equations (2.6)–(2.11).

The truncated expansion T = r T⁰ + r² T¹, v = v⁰/r + v¹ is put into the full
equations at a fixed θ and shrinking r; each equation's relative residual
|Σ terms| / max |term| must fall off at the order NOTES.md gives.  This is the
arbiter of every derived equation in :mod:`hoppercas.equations`.
"""

from __future__ import annotations

import numpy as np

from hoppercas import equations
from hoppercas.parameters import parameter_vector
from hoppercas.results import FieldSolution

__all__ = ["expansion_residuals", "fitted_slopes"]


def expansion_residuals(solution: FieldSolution, theta_deg: float, r_values, with_order1: bool = True) -> dict:
    """Relative residuals of (2.6)–(2.11) for the truncated fields.

    Parameters
    ----------
    solution : FieldSolution
        Must contain the velocity stage (all seven fields).
    theta_deg : float
        Interior angle, degrees.
    r_values : (k,) array_like
        Distances from O (same length unit as ``a``).
    with_order1 : bool
        Use order 0 + 1 fields (True) or order-0 fields alone.

    Returns
    -------
    dict
        Equation label ("2.6", …) → (k,) array of |Σ terms| / max |term|.
    """
    if not solution.has("v_r0"):
        raise ValueError("expansion_residuals needs a solution that includes the velocity stage")
    x = solution.state([theta_deg])[:, 0]
    fn = equations.functions()["full_terms_order01" if with_order1 else "full_terms_order0"]
    p = parameter_vector(solution.material, solution.hopper)
    out = {name: [] for name in equations.FULL_EQUATIONS}
    for r in np.asarray(r_values, dtype=float):
        terms = fn(r, np.radians(theta_deg), x[0:2], x[2:4], x[4:8], p)
        for name, t in zip(equations.FULL_EQUATIONS, terms):
            t = t.full().ravel()
            out[name].append(abs(t.sum()) / np.max(np.abs(t)))
    return {k: np.array(v) for k, v in out.items()}


def fitted_slopes(r_values, residuals: dict) -> dict:
    """Least-squares slope of log(residual) against log(r) for each equation."""
    logr = np.log(np.asarray(r_values, dtype=float))
    return {k: float(np.polyfit(logr, np.log(np.maximum(v, 1e-300)), 1)[0]) for k, v in residuals.items()}
