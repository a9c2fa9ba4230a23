"""The stress and velocity fields between the insert wall and the hopper wall: one public function.

:func:`solve` climbs the fields ladder (:mod:`hoppercas.ladder`): IPOPT on RK4 multiple
shooting (continued in wall friction where a cold start fails), IPOPT on CVODES intervals, and
the shooting reference, which also confirms a "no solution" verdict.  Only the stages the task
needs are built (a stress-only task never builds the velocity NLP).
"""

from __future__ import annotations

import threading
import time

from hoppercas.errors import SolverError
from hoppercas.ladder import ladder_for
from hoppercas.methods.ipopt import TASKS, FieldSolver
from hoppercas.methods.shooting import solve_shooting
from hoppercas.model.parameters import Hopper, Material, require_problem
from hoppercas.results import FieldSolution

__all__ = ["solve", "FieldTask", "TASKS"]


class FieldTask:
    """The fields of one task by a ladder of methods; each rung's solver is built on first use.

    Parameters
    ----------
    task : {"order0", "order1", "velocity"}
        The last stage needed; ``"order1"`` = stresses only.
    method : {"auto", "nlp", "shooting"} or Ladder
    """

    def __init__(self, task: str = "velocity", method="auto"):
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        self.task = task
        self.ladder = ladder_for(method, fast_available=False)
        self._solvers = {}
        self._lock = threading.Lock()

    def _solve_rung(self, rung, material, hopper, guess, step=None, so_far=None):
        if rung.method == "shooting":  # by its steps (hoppercas.ladder.field_shooting_steps)
            options = rung.options if step is None else step.options_of(rung)
            return solve_shooting(material, hopper, self.task, rtol=options.rtol, nodes=options.nodes)
        if rung.options not in self._solvers:
            self._solvers[rung.options] = FieldSolver(self.task, rung.options)
        return self._solvers[rung.options].solve(material, hopper,
                                                 initial_guess=guess if isinstance(guess, FieldSolution) else None)

    def solve(self, material: Material, hopper: Hopper, *, initial_guess: FieldSolution | None = None,
              check: bool = False) -> FieldSolution:
        """Solve for ``material`` and ``hopper``; ``initial_guess`` a neighbouring solution (any method)."""
        require_problem(material, hopper)
        if initial_guess is not None and not isinstance(initial_guess, FieldSolution):
            raise ValueError(f"initial_guess must be a FieldSolution or None, got {type(initial_guess).__name__}")
        def timing(result):
            return {"diagnostics": {**result.diagnostics, "ladder_time_s": time.perf_counter() - t0}}

        t0 = time.perf_counter()
        with self._lock:
            result = self.ladder.climb(self._solve_rung, material, hopper, initial_guess, finish=timing, task="fields")
        if check and not result.success:
            raise SolverError(f"fields ({self.task}): {result.message}", result)
        return result


_TASKS: dict = {}


def field_task(task: str = "velocity", method="auto") -> FieldTask:
    """The process-wide cached :class:`FieldTask` for these settings."""
    key = (task, ladder_for(method, fast_available=False))
    if key not in _TASKS:
        _TASKS[key] = FieldTask(task, method)
    return _TASKS[key]


def solve(material: Material, hopper: Hopper, task: str = "velocity", *, method="auto",
          initial_guess: FieldSolution | None = None, check: bool = False) -> FieldSolution:
    """The stress (and velocity) fields for ``material`` and ``hopper``.

    Parameters
    ----------
    material, hopper : Material, Hopper
    task : {"order0", "order1", "velocity"}
        The last stage: order-0 stress, + order-1 stress, + velocities.
    method : {"auto", "nlp", "shooting"} or Ladder
        ``"auto"``: IPOPT, then IPOPT on CVODES intervals, then shooting (:mod:`hoppercas.ladder`).
    initial_guess : FieldSolution, optional
    check : bool
        Raise :class:`SolverError` (carrying the result) on failure.

    Returns
    -------
    FieldSolution
        With ``answered_by`` and ``attempts``; if a later stage fails (a stagnant zone makes the
        velocities singular), the earlier stages' fields are kept and ``status`` says why.
    """
    return field_task(task, method).solve(material, hopper, initial_guess=initial_guess, check=check)
