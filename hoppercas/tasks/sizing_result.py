"""The result of an insert sizing, :class:`SizingResult` (every order's size, status and trail), and the
fast path's warm start it carries."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hoppercas.model.parameters import Hopper, Material
from hoppercas.results import ORDER_SIZE_KEYS, FieldSolution, OrderSizing
from hoppercas.status import Status, StatusResult

if TYPE_CHECKING:  # annotations only
    from hoppercas.methods.fast import FastOutcome
    from hoppercas.tasks.expansion import ExpansionSizing

__all__ = ["SIZE_KEYS", "SizingResult", "FastWarmStart"]


#: The sizes of one order, in the order of :meth:`SizingResult.sizes_by_order` (:meth:`OrderSizing.sizes`).
SIZE_KEYS = ORDER_SIZE_KEYS
#: The constructor's "not given" for the aliases of orders 0 and 1.
_KEEP = object()

@dataclass(frozen=True)
class FastWarmStart:
    """The fast path's outcome (its shooting unknowns and graded grid), for a warm start."""

    outcome: FastOutcome


@dataclass(frozen=True, init=False)
class SizingResult(StatusResult):
    """Insert size by the criterion at every order it holds: ``orders[k]`` for k = 0 (without the
    correction), 1 (with the first-order correction) and, with ``size_insert(..., order=K)``, 2 … K.

    Attributes
    ----------
    method : {"fast", "nlp", "shooting"}
        The method that computed orders 0 and 1.
    characteristics : {"stress", "velocity"}
    status : Status
        OK both orders 0 and 1 found; BREAKDOWN the order-1 curves leave their admissible range (order
        0 given); NO_SOLUTION / VELOCITY_SINGULAR (velocity characteristics) / NOT_CONVERGED.
    message : str
    material, hopper : Material, Hopper
    orders : tuple of OrderSizing
        One per order, index = order: r*, R, W, W/R, r_w, the order's status and why it is undefined
        (:class:`~hoppercas.results.OrderSizing`).  Orders 0 and 1 are this answer's (their status is OK
        where defined, else the result's status); orders 2 … K are those of ``expansion``.
    curves : dict
        ``(order, "downstream"|"upstream") → (theta_deg, r)`` arrays for plotting.
    fields : FieldSolution or None
        The stress fields the answer was computed with.
    expansion : ExpansionSizing or None
        Orders 0 … K of the expansion (``size_insert(..., order=K)``, K >= 2): the source of
        ``orders[2:]``, the error bar of the corrected W/R and the verdict (properties
        ``expansion_error_W_over_R``, ``expansion_verdict``).
    answered_by : str
        The ladder's rung that answered ("" if none did).
    attempts : tuple of Attempt
    solve_time_s : float
        Seconds of solving, without building solvers (``build_time_s``: compiled functions loaded or
        NLPs built during this call, a once-per-process cost).
    build_time_s : float
    warm_start : FastWarmStart or None
    diagnostics : dict
        Informative only (iterations, estimates).

    Aliases (properties, the names and JSON keys of orders 0 and 1 before ``orders``):
    ``r_star_order{k}``, ``r_wall_order{k}``, ``R_order{k}``, ``W_order{k}``, ``W_over_R_order{k}`` for
    k = 0, 1 are ``orders[k].r_star``, … .  The constructor (and so ``dataclasses.replace``) also takes
    ``r_star_order0``, ``r_star_order1``, ``r_wall_order0``, ``r_wall_order1``: they set r* and r_w of
    that order (its R, W and W/R follow from the geometry).
    """

    method: str
    characteristics: str
    status: Status
    message: str
    material: Material
    hopper: Hopper
    orders: tuple = ()
    curves: dict = field(default_factory=dict, repr=False)
    fields: FieldSolution | None = field(default=None, repr=False)
    answered_by: str = ""
    attempts: tuple = ()
    solve_time_s: float = math.nan
    build_time_s: float = 0.0
    warm_start: FastWarmStart | None = field(default=None, repr=False)
    last_iterate: FieldSolution | None = field(default=None, repr=False)
    expansion: ExpansionSizing | None = field(default=None, repr=False)
    diagnostics: dict = field(default_factory=dict, repr=False)

    def __init__(self, method, characteristics, status, message, material, hopper, orders=(), curves=None,
                 fields=None, answered_by="", attempts=(), solve_time_s=math.nan, build_time_s=0.0, warm_start=None,
                 last_iterate=None, expansion=None, diagnostics=None, *, r_star_order0=_KEEP, r_star_order1=_KEEP,
                 r_wall_order0=_KEEP, r_wall_order1=_KEEP):
        status = Status(status)
        orders = tuple(orders)
        given = ((r_star_order0, r_wall_order0), (r_star_order1, r_wall_order1))
        own = tuple(_own_order(k, orders[k] if k < len(orders) else None, *given[k], hopper, status, message)
                    for k in (0, 1))
        higher = expansion.orders[2:] if expansion is not None else orders[2:]
        # (frozen: the fields are set once, here, in the instance's dictionary)
        self.__dict__.update(method=method, characteristics=characteristics, status=status, message=message,
                             material=material, hopper=hopper, orders=own + tuple(higher),
                             curves={} if curves is None else curves, fields=fields, answered_by=answered_by,
                             attempts=attempts, solve_time_s=solve_time_s, build_time_s=build_time_s,
                             warm_start=warm_start, last_iterate=last_iterate, expansion=expansion,
                             diagnostics={} if diagnostics is None else diagnostics)

    # Orders 0 and 1 by their names (the aliases of ``orders[0]``, ``orders[1]``).
    r_star_order0 = property(lambda self: self.orders[0].r_star, doc="orders[0].r_star: r* without correction")
    r_star_order1 = property(lambda self: self.orders[1].r_star, doc="orders[1].r_star: r* with the correction")
    r_wall_order0 = property(lambda self: self.orders[0].r_wall, doc="orders[0].r_wall")
    r_wall_order1 = property(lambda self: self.orders[1].r_wall, doc="orders[1].r_wall")
    R_order0 = property(lambda self: self.orders[0].R, doc="orders[0].R: insert base radius R = a − r* sin θW")
    R_order1 = property(lambda self: self.orders[1].R, doc="orders[1].R")
    W_order0 = property(lambda self: self.orders[0].W, doc="orders[0].W: horizontal gap W = 2 r* sin θW")
    W_order1 = property(lambda self: self.orders[1].W, doc="orders[1].W")
    W_over_R_order0 = property(lambda self: self.orders[0].W_over_R, doc="orders[0].W_over_R")
    W_over_R_order1 = property(lambda self: self.orders[1].W_over_R, doc="orders[1].W_over_R")

    @property
    def W_over_R_by_order(self) -> tuple:
        """W/R for every order of ``orders`` (None where undefined)."""
        return tuple(o.W_over_R for o in self.orders)

    @property
    def expansion_error_W_over_R(self) -> float | None:
        """The error bar of the corrected W/R: the last correction |W/R_m − W/R_(m−1)| of the expansion
        (docs/expansion.md); None without ``expansion`` (``size_insert(..., order=2)`` or more)."""
        return self.expansion.expansion_error_W_over_R if self.expansion is not None else None

    @property
    def expansion_verdict(self) -> str | None:
        """"converging", "not converging" or "undefined" (docs/expansion.md), None without ``expansion``."""
        return self.expansion.verdict if self.expansion is not None else None

    @property
    def r_top(self) -> float:
        return self.hopper.r_top

    def sizes_by_order(self, order: int = 1) -> tuple:
        """For orders 0..``order``: (r_star, W_over_R, R, W, r_wall) (:data:`SIZE_KEYS`), None where
        undefined or not held (orders above 1 without ``expansion``)."""
        return tuple(self.orders[k].sizes() if k < len(self.orders) else (None,) * len(SIZE_KEYS)
                     for k in range(order + 1))

    def as_dict(self) -> dict:
        """The JSON form: ``orders`` (a list of :meth:`OrderSizing.as_dict`), and the keys of orders 0
        and 1 by name (``r_star_order0``, … ``r_wall_order1``), the status, the method and the trail."""
        out = {f"{key}_order{k}": v for k, sizes in enumerate(self.sizes_by_order(1)) for key, v in zip(SIZE_KEYS, sizes)}
        out.update(orders=[o.as_dict() for o in self.orders])
        out.update(status=int(self.status), status_name=self.status.name, success=self.success,
                   message=self.message, method=self.method, answered_by=self.answered_by,
                   attempts=[a.as_dict() for a in self.attempts], characteristics=self.characteristics,
                   solve_time_s=self.solve_time_s, build_time_s=self.build_time_s)
        if self.expansion is not None:
            e = self.expansion
            out.update(order=e.order, W_over_R_by_order=list(self.W_over_R_by_order),
                       r_star_by_order=[o.r_star for o in self.orders],
                       reasons_by_order=list(e.reasons_by_order),
                       stress_term_ratio_by_order=list(e.stress_term_ratio_by_order),
                       expansion_error_W_over_R=e.expansion_error_W_over_R,
                       correction_ratios=list(e.correction_ratios), expansion_verdict=e.verdict,
                       expansion_method=e.method, expansion_solve_time_s=e.diagnostics.get("solve_time_s"))
        return out


def _own_order(k, held, r_star, r_wall, hopper, status, message) -> OrderSizing:
    """Order k (0 or 1) of a SizingResult: ``held`` (an OrderSizing or None) with the aliases given
    (``_KEEP``: not given); defined → OK, undefined → the result's status (NOT_CONVERGED if that is
    OK) and its message as the reason.  ``held`` is kept as it is where it already says so."""
    if r_star is _KEEP and r_wall is _KEEP and held is not None and held.order == k:
        if held.r_star is not None and held.status is Status.OK:
            return held
        if held.r_star is None and held.status is (Status.NOT_CONVERGED if status is Status.OK else status) \
                and held.reason == message:
            return held
    r_star = (held.r_star if held is not None else None) if r_star is _KEEP else r_star
    r_wall = (held.r_wall if held is not None else None) if r_wall is _KEEP else r_wall
    if r_star is None:
        return OrderSizing.of(k, None, None, hopper, status, message)
    return OrderSizing.of(k, float(r_star), None if r_wall is None else float(r_wall), hopper)
