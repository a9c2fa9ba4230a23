"""What happened: one :class:`Status` for every solver, result, CLI exit code and exported C function,
and the :class:`Attempt` record a result keeps of each method that was tried.

A method with finer codes of its own (the fast path: :data:`hoppercas.methods.fast.FAST_STATUS`,
mapped by :data:`~hoppercas.methods.fast.AS_STATUS`) gets them as a :class:`Reason` enum from
:func:`reason_enum` (:data:`hoppercas.codegen.export.Detail`); the exported C function returns both,
``status`` (``int(Status)``) and ``detail`` (that code).

A status is either an answer (``OK``), a property of the equations for these parameters (``physical``:
no order-0 solution, the velocity equations singular, the corrected characteristics breaking down),
or a solver that gave up (``NOT_CONVERGED``, ``RECHECK_FAILED``).  The fallback ladder
(:mod:`hoppercas.ladder`) tries the next method after a solver gave up, and confirms a physical
verdict with the reference method before it reports one, so that the same physics gives the same
status from every method.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["Status", "StatusResult", "Attempt", "EXIT_CODES", "Reason", "reason_enum"]


class Status(enum.IntEnum):
    """Outcome of a solve.  ``int(status)`` is the code in JSON output and in exported C."""

    OK = 0
    NOT_CONVERGED = 1
    NO_SOLUTION = 2
    VELOCITY_SINGULAR = 3
    RECHECK_FAILED = 4
    BREAKDOWN = 5
    INVALID_INPUT = 6

    @property
    def message(self) -> str:
        """What the status means, and what to do about it."""
        return _MESSAGES[self]

    @property
    def success(self) -> bool:
        return self is Status.OK

    @property
    def physical(self) -> bool:
        """True for verdicts that are properties of the equations, not of a solver."""
        return self in (Status.NO_SOLUTION, Status.VELOCITY_SINGULAR, Status.BREAKDOWN)

    @property
    def exit_code(self) -> int:
        """The CLI's exit code: 0 answer, 2 invalid input, 3 no answer (see README)."""
        return EXIT_CODES[self]


_MESSAGES = {
    Status.OK: "success: converged and re-checked independently",
    Status.NOT_CONVERGED: "the solver did not converge (a property of the solver, not of the equations); "
                          "the fallback ladder (method='auto') tries the other methods",
    Status.NO_SOLUTION: "no solution of the order-0 stress equations exists for these parameters "
                        "(e.g. wall friction at or above the internal friction)",
    Status.VELOCITY_SINGULAR: "psi0 reaches 45 deg in the gap: the velocity equations are singular there (a "
                              "stagnant zone, (3.21)); the stresses are given, velocities and velocity "
                              "characteristics are not (use stress characteristics, or see `stagnant`)",
    Status.RECHECK_FAILED: "the solver claimed success but the independent re-check rejected it (discretisation "
                           "too coarse); method='auto' refines or hands on to the reference",
    Status.BREAKDOWN: "the corrected (truncated-expansion) characteristics break down before the hopper wall: "
                      "that order's insert size is undefined for these parameters (the lower orders are given)",
    Status.INVALID_INPUT: "the parameters are outside the model's valid range",
}

#: Status → CLI exit code (one table; README "Exit codes").
EXIT_CODES = {status: (0 if status is Status.OK else 2 if status is Status.INVALID_INPUT else 3)
              for status in Status}


@dataclass(frozen=True)
class Attempt:
    """One method's try at a task, as kept in a result's ``attempts`` trail.

    Attributes
    ----------
    method : {"fast", "nlp", "shooting"}
    settings : str
        The method's options, in words (e.g. ``"MultipleShooting(N=30, rk4, substeps=8)"``).
    status : Status
    reason : str
        Why it ended so (for ``OK``: what accepted it).
    time_s : float
        Wall time of the attempt, seconds.
    """

    method: str
    settings: str
    status: Status
    reason: str
    time_s: float

    def as_dict(self) -> dict:
        return {"method": self.method, "settings": self.settings, "status": int(self.status),
                "status_name": self.status.name, "reason": self.reason, "time_s": self.time_s}


class Reason(enum.IntEnum):
    """Base of a method's finer codes (:func:`reason_enum`): each has a ``message`` and the
    :class:`Status` it reports."""

    @property
    def message(self) -> str:
        return type(self)._reasons[int(self)][0]

    @property
    def status(self) -> Status:
        """The :class:`Status` this reason is reported as."""
        return type(self)._reasons[int(self)][1]


def reason_enum(name: str, table: dict, as_status: dict, module: str | None = None) -> type:
    """An :class:`Reason` enum from a method's code table.

    Parameters
    ----------
    name : str
    table : dict
        code → (member name, meaning), e.g. :data:`hoppercas.methods.fast.FAST_STATUS`.
    as_status : dict
        code → :class:`Status`, e.g. :data:`hoppercas.methods.fast.AS_STATUS`; every code of ``table``.
    module : str, optional
        Where the enum is defined (for pickling and its repr).
    """
    missing = sorted(set(table) - set(as_status))
    if missing:
        raise ValueError(f"codes {missing} of {name} have no Status")
    cls = Reason(name, [(member, code) for code, (member, _) in sorted(table.items())], module=module,
                 qualname=name)
    cls._reasons = {code: (text, Status(as_status[code])) for code, (_, text) in table.items()}
    return cls


class StatusResult:
    """Base of the library's frozen result dataclasses: ``status`` is held as a :class:`Status`
    (an int given is converted), and ``success`` says whether it is ``Status.OK``."""

    def __post_init__(self):
        object.__setattr__(self, "status", Status(self.status))

    @property
    def success(self) -> bool:
        return self.status is Status.OK
