"""The Python face of the fast path: :class:`FastSizing`, one compiled call per design, warm starts from a neighbour's outcome."""

from __future__ import annotations

import math

import numpy as np

from hoppercas.model import equations, geometry
from hoppercas.model.equations import THETA_W
from hoppercas.model.stages import N_PARAMETERS, stage
from hoppercas.methods.fast.codes import DECLINED, FAST_STATUS, OK, near_singular_code
from hoppercas.methods.fast.settings import FixedStepShooting, validate_order
from hoppercas.methods.fast.path import order_prefix
from hoppercas.methods.fast.compiled import fast_sizing_function
from hoppercas.methods.fast.outcome import FastOutcome, NAN2, OrderOutcome, order_keys, status_reason

__all__ = ["FastSizing"]


def _near_singular(status: int, reason: str, p) -> tuple:
    """(status, reason) after the fast path's rule near a singular wall
    (:func:`~hoppercas.methods.fast.codes.near_singular_code`): a declined attempt says why."""
    declined = near_singular_code(status, p)
    if declined == status:
        return status, reason
    d_w = float(equations.wall_determinant(p[equations.DELTA], p[equations.MU_INSERT], p[equations.MU_HOPPER]))
    return declined, f"{FAST_STATUS[DECLINED][1]}; here D_w = {d_w:.3g}; the attempt: {reason}"


class FastSizing:
    """The fast path of insert sizing: one compiled call → :class:`FastOutcome`.

    Parameters
    ----------
    kind : {"stress", "velocity"}
        The characteristics.
    settings : FixedStepShooting, optional
        Steps, tolerances, compilation (default: ``FixedStepShooting()``: the first grid's steps by the order,
        :data:`~hoppercas.methods.fast.settings.STEPS_BY_ORDER`, rtol and atol
        ``TOLERANCES["fast_estimate"]`` and ``ATOL`` of hoppercas/tolerances.py).
    order : int
        The highest order of the expansion sized, 1 … :data:`MAX_FAST_ORDER`: 1 (orders 0 and 1,
        the default), K >= 2 also the sizes of orders 2 … K, each with its own status in
        ``FastOutcome.higher`` (docs/expansion.md §10–11).  Orders 0 and 1 are the same numbers at
        every K from the same start on the same first grid; the default first grid has more steps
        at higher K (:data:`~hoppercas.methods.fast.settings.STEPS_BY_ORDER`), where they agree
        within their estimates, and a warm start from an outcome of order >= 2 begins on the grid of
        its highest order answered on as many steps (see :meth:`solve`).

    Examples
    --------
    >>> from hoppercas import Material, Hopper
    >>> from hoppercas.model.parameters import parameter_vector
    >>> fast = FastSizing("stress")
    >>> out = fast.solve(parameter_vector(Material(40, wall_friction=23), Hopper(35)))
    >>> out.status, out.status_name
    (0, 'OK')
    """

    def __init__(self, kind: str = "stress", settings: FixedStepShooting | None = None, order: int = 1):
        if settings is None:
            settings = FixedStepShooting()
        if not isinstance(settings, FixedStepShooting):
            raise ValueError(f"settings must be a FixedStepShooting or None, got {type(settings).__name__}")
        validate_order(order)
        self.kind, self.settings, self.order = kind, settings, order
        self.function = fast_sizing_function(kind, settings.steps_at(order), settings.compiled, order)
        self.state_names = (self.function.state_names if self.function.state_names is not None
                            else stage(self.function.stage_names[-1]).states)
        self._keys = {k: order_keys(k) for k in self.function.higher}

    @property
    def compiled(self) -> bool:
        return self.function.compiled

    @property
    def steps(self) -> int:
        return self.function.steps

    def solve(self, p, guess=None) -> FastOutcome:
        """Size the insert for the parameter vector ``p`` (5,), from ``guess``.

        Parameters
        ----------
        p : array_like (5,)
            (δ, μ_insert, μ_hopper, θW, a), radians and coefficients
            (:func:`hoppercas.model.parameters.parameter_vector`).
        guess : FastOutcome or array_like or None
            A neighbouring outcome (its unknowns and grid; above order 1 also its ln r*_k, and the
            grid of its highest order answered on as many steps instead), the shooting unknowns
            alone (5, or 5 + order − 1: the ones after the fifth a neighbour's ln r*_k, which move
            with ln r*_(k−1) to this answer's), or None (the boundary-value guess; above order 1,
            r*_k starts from the answer of order k − 1).
        """
        p = np.asarray(p, dtype=float).ravel()
        if p.size != N_PARAMETERS or not np.isfinite(p).all():
            raise ValueError(f"p must hold {N_PARAMETERS} finite numbers {equations.PARAMETER_NAMES}, got {p!r}")
        grid = None
        n_u = len(self.function.unknown_names)
        if guess is None:
            u0 = self.function.default_guess(p)
        elif isinstance(guess, FastOutcome):
            u0 = guess.unknowns
            if guess.grid.size == self.steps + 1 and np.isfinite(guess.grid).all():
                grid = guess.grid
            if self.order >= 2:
                starts = [part.unknowns[-1] if part.success else math.nan for part in guess.higher]
                starts += [math.nan] * (self.order - 1 - len(starts))
                u0 = np.concatenate((u0, starts[:self.order - 1]))
                # Order 1 starts on the grid of the highest order answered on as many steps: where an
                # order refined the grid of the orders below, its regrade balanced every order's local
                # errors, and each order can then reuse the fields of the order below.
                for part in guess.higher[:self.order - 1]:
                    if part.success and part.steps == self.steps and part.grid.size == self.steps + 1:
                        grid = part.grid
        else:
            u0 = np.asarray(guess, dtype=float).ravel()
            if self.order >= 2 and u0.size == 5:
                u0 = np.append(u0, np.full(self.order - 1, math.nan))
            if u0.size != n_u:
                raise ValueError(f"guess must be a FastOutcome or {n_u} unknowns "
                                 f"{self.function.unknown_names}, got {u0.size} values")
        rtol, atol = self.settings.tolerances
        return self._outcome(self.function.outcome_values(u0, p, rtol, atol, grid), p, rtol, atol)

    def _outcome(self, out, p, rtol, atol) -> FastOutcome:
        """The outcome from the outputs of :meth:`FastSizingFunction.outcome_values` (one-entry ones as floats)."""
        status, steps, regrades = int(out["status"]), int(out["steps"]), int(out["regrades"])
        estimates = np.maximum(out["estimate"], out["curve_estimate"])
        relative = out["relative_estimate"]
        reason = status_reason(status, out, "", rtol, atol, steps, regrades)
        if out["homotopy"]:
            reason += " (after the homotopy in wall friction)"
        status, reason = _near_singular(status, reason, p)
        ok = status == OK
        theta = geometry.theta_of_s(out["grid"], p[THETA_W])
        r_star, r_wall = (out["r_star"], out["r_wall"]) if ok else (NAN2, NAN2)
        W_over_R = out["W_over_R"] if ok else NAN2
        higher = ()
        if self.order >= 2:
            higher, below = [], theta
            for k in range(2, self.order + 1):
                part = self._order_k(k, out, p, rtol, atol, below)
                higher.append(part)
                below = part.theta
            higher = tuple(higher)
            by_order = np.empty((5, self.order + 1))
            by_order[:, :2] = r_star, r_wall, W_over_R, estimates, relative
            for part in higher:
                by_order[:, part.order] = (part.r_star, part.r_wall, part.W_over_R, part.estimate,
                                           part.relative_estimate)
            r_star, r_wall, W_over_R, estimates, relative = by_order
        fn = self.function
        return FastOutcome(
            status=status, reason=reason, r_star=r_star, r_wall=r_wall,
            W_over_R=W_over_R, estimates=estimates, relative_estimates=relative,
            unknowns=out["u_fine"], grid=out["grid"], theta=theta, nodes=out["nodes"], rates=out["rates"],
            curves_r=out["curves_r"], iterations=dict(zip(fn.iteration_names, out["iterations"].astype(int).tolist())),
            steps=steps, homotopy=bool(out["homotopy"]), regrades=regrades, attempts=int(out["attempts"]),
            residual=out["residual"], min_margin=out["min_margin"], boundary_residuals=out["residual_fine"],
            kind=self.kind, state_names=self.state_names, stage_names=fn.stage_names,
            unknown_names=fn.unknown_names, order=self.order, higher=higher)

    def _order_k(self, k, out, p, rtol, atol, theta_below) -> OrderOutcome:
        """The part of order k; ``theta_below`` the order-(k − 1) answer's nodes (radians), order k's
        where it reused those fields."""
        (status, steps, regrades, attempts, r_star, r_wall, W_over_R, estimate, curve_estimate, relative, unknowns,
         grid, nodes, rates, curves_r, iterations, residual, min_margin, max_abs_psi0, reused) = map(
            out.__getitem__, self._keys[k])
        status, steps, regrades, reused = int(status), int(steps), int(regrades), bool(reused)
        reason = status_reason(status, out, order_prefix(k), rtol, atol, steps, regrades, order=k)
        status, reason = _near_singular(status, reason, p)
        ok = status == OK
        names = self.function.higher[k]
        return OrderOutcome(
            status=status, reason=reason, r_star=r_star if ok else math.nan, r_wall=r_wall if ok else math.nan,
            W_over_R=W_over_R if ok else math.nan, estimate=max(estimate, curve_estimate), relative_estimate=relative,
            unknowns=unknowns, grid=grid,
            theta=theta_below.copy() if reused else geometry.theta_of_s(grid, p[THETA_W]),
            nodes=nodes, rates=rates, curves_r=curves_r,
            iterations=dict(zip(names["iteration_names"], iterations.astype(int).tolist())),
            steps=steps, regrades=regrades, attempts=int(attempts), residual=residual, min_margin=min_margin,
            max_abs_psi0=max_abs_psi0, reused_stress=reused, state_names=names["state_names"],
            stage_names=names["stage_names"], unknown_names=names["unknown_names"], order=k)
