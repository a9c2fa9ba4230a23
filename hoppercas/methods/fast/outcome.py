"""What one call of the fast path gives, as frozen results: :class:`FastOutcome` (orders 0 and 1) with an :class:`OrderOutcome` per order above, and the reasons in words."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hoppercas.methods.fast.codes import BREAKDOWN, ESTIMATE, FAST_STATUS, NON_FINITE, NOT_CONVERGED, NO_INSERT, OK, VELOCITY_SINGULAR, status_name
from hoppercas.methods.fast.settings import CURVE_KEYS, RESIDUAL_TOLERANCE
from hoppercas.methods.fast.path import order_prefix

__all__ = ["NAN2", "OrderOutcome", "OrderTwoOutcome", "FastOutcome"]


#: Orders 0 and 1 not answered (read-only: outcomes share it).
NAN2 = np.full(2, math.nan)


NAN2.flags.writeable = False


@dataclass(frozen=True)
class OrderOutcome:
    """The part of order k >= 2 of a :class:`FastOutcome` (``FastSizing(..., order=K)``, k <= K): its own status.

    Order k can be undefined where the orders below are answered (its curves break down, or |ψ⁰|
    reaches 45° and the velocities it needs are singular); it is then reported here, and the
    outcome's ``status`` (orders 0 and 1) is not affected.

    Attributes
    ----------
    order : int
        k.
    status : int
        :data:`FAST_STATUS` code of order k; 0 = W/R_k accepted; VELOCITY_SINGULAR (6) = undefined
        because |ψ⁰| ≥ 45° somewhere; BREAKDOWN / NO_INSERT = undefined by its curves.
    reason : str
    r_star, r_wall, W_over_R : float
        NaN unless ``status == 0``.
    estimate, relative_estimate : float
        Error estimate of W/R_k (the larger of the W/R_k and the curves' estimates, in W/R) and over |W/R_k|.
    unknowns : (n_u,) ndarray
        The order-k chain's shooting unknowns (``unknown_names``) of the answering attempt.
    grid, theta : (steps + 1,) ndarray
        s and θ (radians) of its nodes (the order-(k − 1) answer's grid unless order k refined it).
    nodes, rates : (n_states, steps + 1) ndarray
        States (``state_names``: the fields of orders 0..k, the order-k curves) and d/dθ at the nodes.
    curves_r : (2, steps + 1) ndarray
        r of the order-k downstream and upstream curves.
    iterations : dict
    steps, regrades, attempts : int
        RK6 steps of the answering order-k attempt, refinements and attempts at order k.
    residual : float
        The largest boundary residual of the order-k chain.
    min_margin : (2,) ndarray
        Smallest admissibility margin of each order-k curve over every node and RK stage.
    max_abs_psi0 : float
        max |ψ⁰| (radians) over the nodes and RK stages: < π/4 is required.
    reused_stress : bool
        True where the answering order-k attempt reused the fields of the order-(k − 1) answer (on
        its grid, or at order 2 on its grid of twice the steps); False where it solved them again.
    """

    status: int
    reason: str
    r_star: float
    r_wall: float
    W_over_R: float
    estimate: float
    relative_estimate: float
    unknowns: np.ndarray = field(repr=False)
    grid: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    nodes: np.ndarray = field(repr=False)
    rates: np.ndarray = field(repr=False)
    curves_r: np.ndarray = field(repr=False)
    iterations: dict = field(repr=False)
    steps: int = 0
    regrades: int = 0
    attempts: int = 1
    residual: float = math.nan
    min_margin: np.ndarray = field(default=None, repr=False)
    max_abs_psi0: float = math.nan
    reused_stress: bool = False
    state_names: tuple = field(default=(), repr=False)
    stage_names: tuple = field(default=(), repr=False)
    unknown_names: tuple = field(default=(), repr=False)
    order: int = 2

    @property
    def success(self) -> bool:
        return self.status == OK

    @property
    def status_name(self) -> str:
        return status_name(self.status)


#: The former name of :class:`OrderOutcome` (order 2 only).
OrderTwoOutcome = OrderOutcome


@dataclass(frozen=True)
class FastOutcome:
    """What one call of the fast path gives: a status and, where it is 0, the numbers.

    Attributes
    ----------
    status : int
        :data:`FAST_STATUS` code of orders 0 and 1; 0 = answer accepted.
    reason : str
        In words: what was accepted, or why not.
    r_star, r_wall, W_over_R : (order + 1,) ndarray
        Per order 0 … ``order``; orders 0 and 1 NaN unless ``status == 0``, order k >= 2 NaN unless
        ``higher[k - 2].status == 0``.
    estimates : (order + 1,) ndarray
        Error estimate of W/R per order (the larger of the W/R and the curves' estimates, in W/R).
    relative_estimates : (order + 1,) ndarray
        ``estimates / |W/R|``, what ``rtol`` is compared with.
    unknowns : (5,) ndarray
        The shooting unknowns of orders 0/1 of the answering attempt (``unknown_names[:5]``): a warm start.
    grid : (steps + 1,) ndarray
        s of the nodes of the answering attempt (θ = −θW + 2θW s); with ``unknowns`` a warm start.
    theta : (steps + 1,) ndarray
        The nodes in radians.
    nodes, rates : (8, steps + 1) ndarray
        States (``state_names``) and dstate/dθ at the nodes, for a FieldSolution.
    curves_r : (4, steps + 1) ndarray
        r of the curves in :data:`CURVE_KEYS` order.
    iterations : dict
        Newton iterations per grid and block, of the answering attempt.
    steps : int
        RK6 steps of the answering attempt (its error estimate solved again on half as many).
    homotopy : bool
        True if the homotopy in wall friction ran.
    regrades : int
        How many refinements ran (regraded grids, the last on twice the steps).
    attempts : int
    residual : float
        The largest boundary residual.
    min_margin : (4,) ndarray
        The smallest admissibility margin of each curve over every node and RK stage.
    boundary_residuals : (10,) ndarray
    order : int
        The highest order asked for (1 … :data:`MAX_FAST_ORDER`).
    higher : tuple of OrderOutcome
        Orders 2 … ``order``, each with its own status and reason (empty at order 1).
    """

    status: int
    reason: str
    r_star: np.ndarray = field(repr=False)
    r_wall: np.ndarray = field(repr=False)
    W_over_R: np.ndarray
    estimates: np.ndarray
    relative_estimates: np.ndarray
    unknowns: np.ndarray = field(repr=False)
    grid: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    nodes: np.ndarray = field(repr=False)
    rates: np.ndarray = field(repr=False)
    curves_r: np.ndarray = field(repr=False)
    iterations: dict = field(repr=False)
    steps: int = 0
    homotopy: bool = False
    regrades: int = 0
    attempts: int = 1
    residual: float = math.nan
    min_margin: np.ndarray = field(default=None, repr=False)
    boundary_residuals: np.ndarray = field(default=None, repr=False)
    kind: str = "stress"
    state_names: tuple = field(default=(), repr=False)
    stage_names: tuple = field(default=(), repr=False)
    unknown_names: tuple = field(default=(), repr=False)
    order: int = 1
    higher: tuple = ()

    @property
    def success(self) -> bool:
        """Orders 0 and 1 answered (each higher order has its own: ``higher[k - 2].success``)."""
        return self.status == OK

    @property
    def status_name(self) -> str:
        return status_name(self.status)

    @property
    def order2(self) -> OrderOutcome | None:
        """The order-2 part (None below order 2)."""
        return self.higher[0] if self.higher else None

    def at_order(self, k: int) -> OrderOutcome:
        """The part of order k (2 … ``order``)."""
        if isinstance(k, bool) or not isinstance(k, int) or not 2 <= k <= self.order:
            raise ValueError(f"k must be an integer in [2, {self.order}], got {k!r}")
        return self.higher[k - 2]

    @property
    def status_by_order(self) -> tuple:
        """:data:`FAST_STATUS` code per order 0 … ``order`` (orders 0 and 1 share one)."""
        return (self.status, self.status) + tuple(part.status for part in self.higher)

    @property
    def reason_by_order(self) -> tuple:
        return (self.reason, self.reason) + tuple(part.reason for part in self.higher)

    def curves(self) -> dict:
        """(order, "downstream"|"upstream") → (θ in degrees, r) of the curves (four, and two per order above 1)."""
        theta_deg = np.degrees(self.theta)
        curves = {key: (theta_deg, self.curves_r[i]) for i, key in enumerate(CURVE_KEYS)}
        for part in self.higher:
            theta_k = np.degrees(part.theta)
            curves.update({(part.order, family): (theta_k, part.curves_r[i])
                           for i, family in enumerate(("downstream", "upstream"))})
        return curves


def order_keys(k: int) -> tuple:
    """The outputs :meth:`FastSizing._order_k` reads for order k, in its order."""
    return tuple(order_prefix(k) + name for name in (
        "status", "steps", "regrades", "attempts", "r_star", "r_wall", "W_over_R", "estimate", "curve_estimate",
        "relative_estimate", "u_fine", "grid", "nodes", "rates", "curves_r", "iterations", "residual", "min_margin",
        "max_abs_psi0", "reused_stress"))


def status_reason(status, out, prefix, rtol, atol, steps, regrades, order=None) -> str:
    """The reason of a status in words, from the outputs ``prefix + name`` of one order's attempt (a
    float where the output has one entry, :meth:`FastSizingFunction.outcome_values`)."""
    def get(name):
        return out[prefix + name]

    relative = get("relative_estimate")
    relative = relative if isinstance(relative, float) else float(relative.max())
    where = "" if order is None else f"order {order}: "
    if status == OK:
        return (f"{where}converged; curves admissible; fast path: {steps} RK6 steps, estimated W/R error "
                f"{relative:.2g} relative")
    if status == ESTIMATE:
        return (f"{where}error estimate {relative:.3g} x |W/R| > rtol {rtol:g} (atol {atol:g}) on "
                f"{steps} RK6 steps, after {regrades} refinements")
    if status == NOT_CONVERGED:
        return (f"{where}Newton did not converge: boundary residual {get('residual'):.3g} > "
                f"{RESIDUAL_TOLERANCE:g}")
    if status == BREAKDOWN:
        which = ("a downstream characteristic (from the insert's top)" if prefix + "downstream_breakdown" in out
                 and get("downstream_breakdown") else "a characteristic")
        return f"{where}{which} leaves its admissible range (margin {float(np.min(get('min_margin'))):.3g})"
    if status == NO_INSERT:
        return f"{where}no admissible insert: r* = {get('r_star_fine')}, W/R = {get('W_over_R_fine')}"
    if status == VELOCITY_SINGULAR:
        return (f"{where}undefined: |psi0| reaches {math.degrees(get('max_abs_psi0')):.4g} deg >= 45 deg "
                f"in the gap, where the velocity equations (3.12)-(3.14) are singular (a stagnant zone); the "
                f"order-{order} stress needs the velocities of the orders below")
    return where + FAST_STATUS[NON_FINITE][1]
