"""The fast path's settings (:class:`FixedStepShooting`) and the constants every part of it shares: Newton's limits, the homotopy's schedule, the refinement's counts, the default steps and tolerances."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hoppercas.tolerances import ATOL, TOLERANCES

__all__ = ["STEP_TOLERANCE", "RESIDUAL_TOLERANCE", "MAX_ITERATIONS", "MAX_FAST_ORDER", "ORDERS", "MAX_STEP", "CONTINUATION", "SIGMA0_CANDIDATES", "HOMOTOPY_STEPS", "REGRADES", "DEFAULT_STEPS", "STEPS_BY_ORDER", "default_steps", "DEFAULT_RTOL", "CURVE_KEYS", "FixedStepShooting", "REFINE_STEP", "REGRADE_FLOOR", "DEFAULT_ATOL", "SAFEGUARD_ORDER0"]


#: A block stops iterating after a Newton step of max-norm at most this (relative to max(1, |u|)):
#: Newton's convergence is quadratic, so what is left after such a step is of the order of its
#: square; the residuals returned (:data:`RESIDUAL_TOLERANCE`) say whether that was so.
#: ``TOLERANCES["fast_step"]`` (hoppercas/tolerances.py).
STEP_TOLERANCE = TOLERANCES["fast_step"]


#: The boundary residuals of every block must end below this, else the solve has not converged
#: (``TOLERANCES["fast_residual"]``).
RESIDUAL_TOLERANCE = TOLERANCES["fast_residual"]


#: Newton iterations allowed per nonlinear block: on the fine grid of an attempt, on its coarse grid
#: (from the fine solution, which is within the discretisation error of its own: one step), and in
#: each homotopy step; keyed by the block's role (:func:`_block_key`).  A linear block (every
#: order-k stress for k >= 1, every velocity block: :func:`is_linear`) takes one step, which solves it.
MAX_ITERATIONS = {"fine": {"order0": 10, "sizing": 10, "sizing_order": 12},
                  "coarse": {"order0": 3, "sizing": 3, "sizing_order": 3},
                  "homotopy": {"order0": 8, "sizing": 14}}


#: The highest expansion order the fast path is built for (orders 0 and 1 always come together).
MAX_FAST_ORDER = 6


#: Expansion orders the fast path answers: 1 (orders 0 and 1), 2 (also order 2), ... MAX_FAST_ORDER.
ORDERS = tuple(range(1, MAX_FAST_ORDER + 1))


#: Largest Newton step (max-norm, in ln σ⁰ and ln r*) of the nonlinear blocks: a longer step is
#: shortened to this.  Full steps far from the solution can carry a characteristic into its
#: inadmissible range, where its slope has a pole; this keeps the iterates in the basin.
MAX_STEP = 0.5


#: The wall-friction fractions of the homotopy, denser towards 1 where r* moves fastest
#: (ψ_w → 45°); each step starts from the previous one's solution.
CONTINUATION = (0.0, 0.3, 0.55, 0.75, 0.87, 0.94, 0.98, 1.0)


#: The starts of σ⁰(θ1) the homotopy chooses from (ρ g a units), see :func:`_homotopy`.
SIGMA0_CANDIDATES = (0.3, 1.0, 3.0, 10.0, 30.0)


#: Steps of the homotopy's grid (coarse: it only has to lead Newton into the basin).
HOMOTOPY_STEPS = 40


#: Whether the order-0 Newton is safeguarded against the stress singularity (newton.py:
#: ``_safeguarded_iterations``, docs/sizing.md "Near Φ = δ"): where a sweep leaves the principal band,
#: the iterate goes back towards the last one whose sweep stayed in it, instead of Newton's step from
#: a residual that means nothing.  Where every sweep stays in the band the iterates are the plain
#: ones; what it changes on the hard designs is counted in docs/sizing.md.
SAFEGUARD_ORDER0 = True


#: How often an attempt whose estimates are too large is repeated on a regraded grid.
REGRADES = 1


#: Steps of the first grid at orders 0 and 1 (``FastSizing(order=1)``).
DEFAULT_STEPS = 48


#: Steps of the first grid by the highest order sized, where the settings leave them open
#: (``FixedStepShooting(steps=None)``, the default).  An order-k estimate is larger than order 1's on
#: the same grid, and a regrade at order k solves the chain of orders 0 … k again, so a first grid
#: that already serves the highest order asked for is cheaper than one refined after it; a finer one
#: costs every call, a warm one too, in proportion to its steps.  The counts chosen between, and the
#: cost of order K against order 1 they give, are measured in docs/performance.md.
STEPS_BY_ORDER = {1: DEFAULT_STEPS, 2: DEFAULT_STEPS, 3: 50, **{k: 56 for k in range(4, MAX_FAST_ORDER + 1)}}


def default_steps(order: int) -> int:
    """The first grid's steps of a fast sizing of orders 0 … ``order`` (:data:`STEPS_BY_ORDER`)."""
    validate_order(order)
    return STEPS_BY_ORDER[order]


#: The acceptance of an answer: estimates <= DEFAULT_RTOL |W/R| + DEFAULT_ATOL (``TOLERANCES["fast_estimate"]``
#: and the library's absolute floor :data:`~hoppercas.tolerances.ATOL`).
DEFAULT_RTOL, DEFAULT_ATOL = TOLERANCES["fast_estimate"], ATOL


#: The curves, in the order of the ``curves_r`` output.
CURVE_KEYS = ((0, "downstream"), (0, "upstream"), (1, "downstream"), (1, "upstream"))


@dataclass(frozen=True)
class FixedStepShooting:
    """Settings of the fast path (what :class:`FastSizing` and the ladder's ``Rung("fast", ...)`` take).

    Parameters
    ----------
    steps : int or None
        RK6 steps of the first attempt (even, >= 8); the error estimates solve again on ``steps // 2``.
        None (the default): by the highest order sized, :data:`STEPS_BY_ORDER`.
    rtol, atol : float
        An answer is accepted where both error estimates of each order are at most
        ``rtol * |W/R| + atol`` (relative: W/R can be as small as 1e-5).
    tolerance : float or None
        If given, an absolute tolerance instead (``rtol = 0``, ``atol = tolerance``); ``1.0``
        accepts whatever converged (the bench's rows "estimate not enforced").
    compiled : {True, False, "auto"}
        Compile to C (True: required; "auto": if a compiler is found).
    """

    steps: int | None = None
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    tolerance: float | None = None
    compiled: object = "auto"

    def __post_init__(self):
        if self.steps is not None:
            validate_steps(self.steps)
        for name in ("rtol", "atol", "tolerance"):
            value = getattr(self, name)
            if value is None and name == "tolerance":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.tolerance is not None and self.tolerance <= 0:
            raise ValueError(f"tolerance must be a finite number > 0, got {self.tolerance!r}")
        if self.compiled not in (True, False, "auto"):
            raise ValueError(f"compiled must be one of (True, False, 'auto'), got {self.compiled!r}")

    def describe(self) -> str:
        tol = (f"absolute tolerance {self.tolerance:g}" if self.tolerance is not None
               else f"rtol {self.rtol:g} (relative)")
        steps = (f"{self.steps} graded steps" if self.steps is not None else
                 f"{STEPS_BY_ORDER[2]} graded steps ({STEPS_BY_ORDER[3]} at order 3, {STEPS_BY_ORDER[4]} above)")
        return f"fixed-step RK6 shooting on {steps}, refined inside; estimate {tol}"

    def steps_at(self, order: int) -> int:
        """The first grid's steps of a sizing of orders 0 … ``order``: ``steps``, else :func:`default_steps`."""
        return default_steps(order) if self.steps is None else self.steps

    @property
    def tolerances(self) -> tuple:
        """(rtol, atol) as the compiled Function takes them."""
        return (0.0, float(self.tolerance)) if self.tolerance is not None else (float(self.rtol), float(self.atol))


#: :func:`curves_block_solver` with ``refine`` (the fine solve from the half-step solution): where its
#: first Newton step is at most this (relative to max(1, |u|)), the solution is the first sweep's
#: nodes, stage values and rates plus their tangents times the step (exact to O(step²), below
#: 1e-13), instead of a second sweep; else Newton as usual.
REFINE_STEP = 1e-7


#: Density floor of the regraded grid, relative to its mean: no stretch gets steps longer than
#: 1/REGRADE_FLOOR times the mean step, so that errors the first attempt did not see stay small.
REGRADE_FLOOR = 0.3


def validate_order(order):
    if isinstance(order, bool) or not isinstance(order, int) or order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")


def validate_steps(steps):
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 8 or steps % 2:
        raise ValueError(f"steps must be an even integer >= 8, got {steps!r}")
