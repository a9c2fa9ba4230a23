"""The fast path's own status codes (:data:`FAST_STATUS`), finer than the library's one :class:`~hoppercas.status.Status`, and the map onto it (:data:`AS_STATUS`)."""

from __future__ import annotations

import casadi as ca

from hoppercas.model import equations
from hoppercas.status import Status
from hoppercas.tolerances import TOLERANCES

__all__ = ["FAST_STATUS", "OK", "AS_STATUS", "status_name", "NOT_CONVERGED", "BREAKDOWN", "NO_INSERT", "ESTIMATE", "NON_FINITE",
           "VELOCITY_SINGULAR", "DECLINED", "near_singular_code"]


#: Status codes of the fast path (the compiled Function's ``status`` output), in one place:
#: code → (name, what it means).  :func:`status_name` maps a code to its name.
FAST_STATUS = {
    0: ("OK", "answer accepted: converged, curves admissible, error estimates within tolerance"),
    1: ("NOT_CONVERGED", f"Newton did not converge (a boundary residual above {TOLERANCES['fast_residual']:g}), "
                         "after the homotopy too"),
    2: ("BREAKDOWN", "a characteristic leaves its admissible range (a property of the equations)"),
    3: ("NO_INSERT", "no admissible insert: r* <= 0 or W/R <= 0"),
    4: ("ESTIMATE", "an error estimate stays above rtol*|W/R| + atol after the refinement"),
    5: ("NON_FINITE", "not finite (an integration ran into a singularity)"),
    6: ("VELOCITY_SINGULAR", "|psi0| >= 45 deg at a node or RK stage: the velocities, hence every order >= 2, "
                             "are undefined (order 2 only)"),
    7: ("DECLINED", f"declined near the stress singularity (3.20) at a wall (D_w = cos 2psi_w + sin delta < "
                    f"{equations.NEAR_SINGULAR_D:g}): the wall layer of the fields is finer than fixed RK6 steps "
                    f"resolve, so a failed attempt there is no verdict"),
}


OK, NOT_CONVERGED, BREAKDOWN, NO_INSERT, ESTIMATE, NON_FINITE, VELOCITY_SINGULAR, DECLINED = range(8)


#: The fast path's codes as the library's one :class:`~hoppercas.status.Status` (the ladder reads
#: only this; "no admissible insert" is a property of the equations, like a breakdown).
AS_STATUS = {OK: Status.OK, NOT_CONVERGED: Status.NOT_CONVERGED, BREAKDOWN: Status.BREAKDOWN,
             NO_INSERT: Status.BREAKDOWN, ESTIMATE: Status.RECHECK_FAILED, NON_FINITE: Status.NOT_CONVERGED,
             VELOCITY_SINGULAR: Status.VELOCITY_SINGULAR, DECLINED: Status.NOT_CONVERGED}


def status_name(code: int) -> str:
    """The name of a :data:`FAST_STATUS` code ("OK", "NOT_CONVERGED", ...): the one switch to the lead's enum."""
    return FAST_STATUS[int(code)][0]


def near_singular_code(code, p):
    """The fast path's one rule near a singular wall: an order's code other than OK becomes DECLINED where
    D_w (:func:`hoppercas.model.equations.wall_determinant`) is below ``NEAR_SINGULAR_D`` — what the
    attempt found there (a breakdown read off under-resolved fields, say) is no verdict.

    ``code`` and ``p`` (5,) numbers (the Python fast path) or CasADi expressions (the exported C): the same
    rule for both."""
    if not isinstance(code, (ca.MX, ca.SX)) and int(code) == OK:
        return OK  # (an answer is never rewritten: the fast path's hot path computes nothing more)
    d_w = equations.wall_determinant(p[equations.DELTA], p[equations.MU_INSERT], p[equations.MU_HOPPER])
    if isinstance(code, (ca.MX, ca.SX)):
        return ca.if_else(ca.logic_and(code != OK, d_w < equations.NEAR_SINGULAR_D), DECLINED, code)
    return DECLINED if float(d_w) < equations.NEAR_SINGULAR_D else int(code)
