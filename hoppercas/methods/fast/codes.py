"""The fast path's own status codes (:data:`FAST_STATUS`), finer than the library's one :class:`~hoppercas.status.Status`, and the map onto it (:data:`AS_STATUS`)."""

from __future__ import annotations

from hoppercas.status import Status
from hoppercas.tolerances import TOLERANCES

__all__ = ["FAST_STATUS", "OK", "AS_STATUS", "status_name", "NOT_CONVERGED", "BREAKDOWN", "NO_INSERT", "ESTIMATE", "NON_FINITE", "VELOCITY_SINGULAR"]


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
}


OK, NOT_CONVERGED, BREAKDOWN, NO_INSERT, ESTIMATE, NON_FINITE, VELOCITY_SINGULAR = range(7)


#: The fast path's codes as the library's one :class:`~hoppercas.status.Status` (the ladder reads
#: only this; "no admissible insert" is a property of the equations, like a breakdown).
AS_STATUS = {OK: Status.OK, NOT_CONVERGED: Status.NOT_CONVERGED, BREAKDOWN: Status.BREAKDOWN,
             NO_INSERT: Status.BREAKDOWN, ESTIMATE: Status.RECHECK_FAILED, NON_FINITE: Status.NOT_CONVERGED,
             VELOCITY_SINGULAR: Status.VELOCITY_SINGULAR}


def status_name(code: int) -> str:
    """The name of a :data:`FAST_STATUS` code ("OK", "NOT_CONVERGED", ...): the one switch to the lead's enum."""
    return FAST_STATUS[int(code)][0]
