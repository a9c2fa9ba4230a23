"""Block-by-block shooting on fixed RK6 steps, compiled to C: the fast path of insert sizing, any order.

One CasADi Function is the whole fast path: (u0, grid0, p, tolerances) → status and numbers.
Inside it (docs/sizing.md, "The fast path", derives and measures each part):

* **An attempt** solves the sizing system block by block (order-0 stress, order-1 stress, the
  characteristics) on a grid of ``steps`` steps of Butcher's 7-stage RK of order 6, and again
  on every other node of that grid (``steps // 2`` steps) from the fine solution; the fine
  values are returned and ``(y_N − y_{N/2}) / 15`` (the h⁴ law, on the safe side of h⁶) is
  their error estimate.  The RK solution of a block-triangular system is computed block by
  block, exactly: the stages of an RK step are block-triangular too, so each block is
  integrated with the earlier blocks' stage values as inputs.  The order-0 stress is solved by
  Newton on its shooting unknown (:func:`block_solver`), the linear blocks by one sweep with
  their sensitivities (:func:`affine_block_solver`), the curves by Newton on the upstream ones
  with the downstream ones as an initial-value problem (:func:`curves_block_solver`).
* **Refinement by regrading.**  Where the estimates exceed the tolerance, the attempt is
  repeated on a graded grid of as many steps, which equidistributes the local errors the first
  attempt measured (:func:`_regrade`), then on twice the steps: the steep stretches of the
  corrected characteristics get the small steps.
* **A homotopy in wall friction.**  Where Newton does not converge from the start given (or a
  curve leaves its admissible range from it), the solve is continued from the boundary-value
  guess through the wall frictions t·μ, t in :data:`CONTINUATION`, on a coarse grid, and the
  attempt is repeated from the result.
* **One status** (:data:`FAST_STATUS`), checked in this order: a downstream curve (from the
  insert's top) not admissible with the stress converged (BREAKDOWN at once), non-finite, Newton
  not converged (every boundary residual ≤ :data:`RESIDUAL_TOLERANCE`), a characteristic not
  admissible at some node or RK stage, no admissible insert (r* ≤ 0 or R ≤ 0), an estimate above
  ``rtol·|W/R| + atol``.

**Order 2** (``FastSizing(kind, settings, order=2)``, docs/expansion.md §10): the same Function
first, unchanged, then three more blocks on the grid of its answer — velocities 0 and 1, the
order-2 stress (both linear), the order-2 curves (Newton on ln r*₂) — reusing its order-0/1 stress,
with their own checks (|ψ⁰| < 45° at every node and RK stage, else VELOCITY_SINGULAR), Richardson
estimate and refinement, and their own status (:class:`OrderTwoOutcome`): order 2 may be undefined
while orders 0 and 1 are answered.

The steps are ``mapaccum`` loops, the branches ``Function.conditional`` and the homotopy a
``mapaccum`` over its friction values, so the generated C stays small; it is compiled once
through :mod:`hoppercas.codegen.cache` (or evaluated in CasADi's VM without a compiler) and
called through CasADi's buffer interface.  :class:`FastSizing` is the Python face of it;
:mod:`hoppercas.codegen.export` writes the same Function as C.


The package, in the order data flows (each module imports only those above it):
:mod:`~.codes` (status codes) · :mod:`~.settings` (:class:`FixedStepShooting`, shared constants) ·
:mod:`~.scheme` (the RK6 tableau, one step) · :mod:`~.columns` (packed columns) · :mod:`~.unknowns`
(what each block iterates on, the chain of an order) · :mod:`~.newton` (the nonlinear order-0
block) · :mod:`~.linear` (the linear blocks) · :mod:`~.curves` (the characteristics) ·
:mod:`~.chain` (blocks one after the other) · :mod:`~.attempt` (one attempt and its checks) ·
:mod:`~.refinement` (regrade, homotopy, twice the steps, the orders' first attempts) ·
:mod:`~.path` (the whole path as one Function) · :mod:`~.compiled` (loaded from the cache) ·
:mod:`~.outcome` (frozen results) · :mod:`~.solver` (:class:`FastSizing`).
"""

from hoppercas.methods.fast.attempt import FIELD_EXPORTS, attempt_function, attempt_function_order, attempt_function_order2
from hoppercas.methods.fast.codes import (AS_STATUS, BREAKDOWN, DECLINED, ESTIMATE, FAST_STATUS, NO_INSERT,
                                          NON_FINITE, NOT_CONVERGED, OK, VELOCITY_SINGULAR, near_singular_code,
                                          status_name)
from hoppercas.methods.fast.columns import uniform_grid
from hoppercas.methods.fast.compiled import FastSizingFunction, fast_sizing_function, higher_orders
from hoppercas.methods.fast.outcome import FastOutcome, OrderOutcome, OrderTwoOutcome
from hoppercas.methods.fast.path import fast_path_function, order_prefix
from hoppercas.methods.fast.scheme import ESTIMATE_DIVISOR, ORDER, STAGES, TABLEAU_A, TABLEAU_B, TABLEAU_C
from hoppercas.methods.fast.settings import (CONTINUATION, CURVE_KEYS, DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_STEPS,
                                             MAX_FAST_ORDER, MAX_ITERATIONS, ORDERS, REGRADES, RESIDUAL_TOLERANCE,
                                             STEP_TOLERANCE, STEPS_BY_ORDER, FixedStepShooting, default_steps)
from hoppercas.methods.fast.solver import FastSizing
from hoppercas.methods.fast.unknowns import default_guess

__all__ = ["FastSizing", "FixedStepShooting", "FastOutcome", "OrderOutcome", "OrderTwoOutcome", "FAST_STATUS",
           "AS_STATUS", "ORDERS", "MAX_FAST_ORDER", "attempt_function_order", "order_prefix", "status_name",
           "fast_sizing_function", "FastSizingFunction", "higher_orders", "default_guess", "CURVE_KEYS",
           "STEP_TOLERANCE", "RESIDUAL_TOLERANCE", "MAX_ITERATIONS", "CONTINUATION", "REGRADES", "DEFAULT_STEPS",
           "STEPS_BY_ORDER", "default_steps", "DEFAULT_RTOL", "DEFAULT_ATOL", "uniform_grid", "attempt_function", "attempt_function_order2",
           "fast_path_function", "FIELD_EXPORTS", "OK", "NOT_CONVERGED", "BREAKDOWN", "NO_INSERT", "ESTIMATE",
           "NON_FINITE", "VELOCITY_SINGULAR", "DECLINED", "near_singular_code", "TABLEAU_A", "TABLEAU_B", "TABLEAU_C", "ORDER", "STAGES",
           "ESTIMATE_DIVISOR"]
