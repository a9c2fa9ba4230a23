"""Result objects: small frozen dataclasses with named fields and interpolants.

Every result carries a :class:`~hoppercas.status.Status` (``status``; ``success`` is
``status == Status.OK``), a ``message`` in words, ``answered_by`` (the method whose answer it is)
and ``attempts`` (the ordered trail of :class:`~hoppercas.status.Attempt` the fallback ladder made).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hoppercas.model import equations, geometry, named
from hoppercas.model.parameters import Hopper, Material, parameter_vector
from hoppercas.status import Status, StatusResult

__all__ = ["FieldSolution", "OrderSizing", "ORDER_SIZE_KEYS", "hermite_interpolate", "velocity_singularity",
           "MAX_GRID_POINTS"]

#: The largest output grid (``on_grid``, ``hoppercas solve --points``): 100,001 points are a few MB.
MAX_GRID_POINTS = 100_001
#: How far outside the walls (relative to the gap's width, radians) a query angle may lie and still be
#: taken as on the wall: the rounding of degrees → radians, a local numeric.
_WALL_SLACK = 1e-12


#: The sizes of one order (:class:`OrderSizing`), in the order of ``SizingResult.sizes_by_order``.
ORDER_SIZE_KEYS = ("r_star", "W_over_R", "R", "W", "r_wall")


@dataclass(frozen=True, init=False)
class OrderSizing:
    """The insert's size by the criterion with the stress truncated at one order of the expansion.

    Attributes
    ----------
    order : int
        k: the characteristics of the stress ``Σ_{j≤k} r^(j+1) T^j`` (0: without correction, 1: with
        the first-order correction).
    status : Status
        OK where this order's size is defined; otherwise why not (BREAKDOWN: its characteristics leave
        their admissible range or there is no admissible insert; NO_SOLUTION, VELOCITY_SINGULAR,
        NOT_CONVERGED, RECHECK_FAILED as for a whole result).
    r_star : float or None
        Distance of the insert's bottom edge from O along θ1 (None where undefined).
    R, W, W_over_R : float or None
        Base radius a − r* sin θW, horizontal gap 2 r* sin θW and their ratio
        (:func:`hoppercas.model.geometry.insert_geometry`).
    r_wall : float or None
        Where the downstream characteristic from the insert's top meets the hopper wall.
    reason : str or None
        Why the order is undefined (None where it is defined).
    """

    order: int
    status: Status
    r_star: float | None = None
    R: float | None = None
    W: float | None = None
    W_over_R: float | None = None
    r_wall: float | None = None
    reason: str | None = None

    def __init__(self, order: int, status: Status, r_star=None, R=None, W=None, W_over_R=None, r_wall=None,
                 reason: str | None = None):
        # (frozen: set once, in the instance's dictionary; results are built per design in sweeps)
        self.__dict__.update(order=order, status=status if isinstance(status, Status) else Status(status),
                             r_star=r_star, R=R, W=W, W_over_R=W_over_R, r_wall=r_wall, reason=reason)

    @property
    def success(self) -> bool:
        return self.status is Status.OK

    @classmethod
    def of(cls, order: int, r_star, r_wall, hopper: Hopper, status: Status = Status.OK, reason: str | None = None,
           W_over_R=None) -> "OrderSizing":
        """The order's size from r* and r_w (R, W and W/R from the geometry of ``hopper``; ``W_over_R``, if
        given, instead of the one from r*).  Where ``r_star`` is None the order is undefined: ``status``
        must then say why (not OK) and the sizes are None."""
        if r_star is None:
            return cls(order=order, status=Status.NOT_CONVERGED if status is Status.OK else status, reason=reason)
        R, W, ratio = geometry.insert_geometry(r_star, hopper.theta_w_rad, hopper.a)
        return cls(order=order, status=status, r_star=r_star, R=R, W=W, W_over_R=ratio if W_over_R is None else W_over_R,
                   r_wall=r_wall, reason=reason)

    def sizes(self) -> tuple:
        """(r_star, W_over_R, R, W, r_wall) (:data:`ORDER_SIZE_KEYS`)."""
        return (self.r_star, self.W_over_R, self.R, self.W, self.r_wall)

    def as_dict(self) -> dict:
        """The JSON form: ``order``, ``status``, ``status_name``, the sizes of :data:`ORDER_SIZE_KEYS`, ``reason``."""
        return {"order": self.order, "status": int(self.status), "status_name": self.status.name,
                **dict(zip(ORDER_SIZE_KEYS, self.sizes())), "reason": self.reason}


def velocity_singularity(psi0, theta_deg):
    """(Status.VELOCITY_SINGULAR, message) if |ψ⁰| reaches 45° on the grid (the velocity equations are singular, (3.21)), else None.

    Parameters
    ----------
    psi0 : (m,) array, radians; theta_deg : (m,) array, degrees (the same grid).
    """
    over = np.abs(np.asarray(psi0)) >= math.pi / 4
    if not np.any(over):
        return None
    theta = np.asarray(theta_deg)[over]
    return (Status.VELOCITY_SINGULAR, f"|psi0| >= 45 deg on part of the gap (theta in [{theta.min():.4g}, {theta.max():.4g}] deg on a "
               f"{over.size}-point grid): the velocity equations (3.12)-(3.14) are singular at psi0 = +-45 deg "
               f"(3.21), a stagnant zone; the stress fields are returned, the velocities are not")


def hermite_interpolate(x_nodes, y_nodes, dy_nodes, x):
    """Piecewise cubic Hermite interpolation.

    Parameters
    ----------
    x_nodes : (m,) increasing; y_nodes, dy_nodes : (n, m) values and slopes;
    x : (k,) query points inside [x_nodes[0], x_nodes[-1]].

    Returns
    -------
    (n, k) array.
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    lo, hi = x_nodes[0], x_nodes[-1]
    tol = _WALL_SLACK * max(1.0, abs(hi - lo))
    if np.any(~np.isfinite(x)) or np.any(x < lo - tol) or np.any(x > hi + tol):
        raise ValueError(
            f"theta must lie between the walls [{math.degrees(lo):.6g}, {math.degrees(hi):.6g}] deg, "
            f"got values in [{math.degrees(np.nanmin(x)):.6g}, {math.degrees(np.nanmax(x)):.6g}] deg")
    x = np.clip(x, lo, hi)
    i = np.clip(np.searchsorted(x_nodes, x, side="right") - 1, 0, len(x_nodes) - 2)
    h = x_nodes[i + 1] - x_nodes[i]
    t = (x - x_nodes[i]) / h
    h00 = (1 + 2 * t) * (1 - t) ** 2
    h10 = t * (1 - t) ** 2
    h01 = t**2 * (3 - 2 * t)
    h11 = t**2 * (t - 1)
    return (h00 * y_nodes[:, i] + h10 * h * dy_nodes[:, i]
            + h01 * y_nodes[:, i + 1] + h11 * h * dy_nodes[:, i + 1])


@dataclass(frozen=True)
class FieldSolution(StatusResult):
    """Stress (and velocity) fields between the insert wall θ1 and the hopper wall θ2.

    Attributes
    ----------
    method : {"fast", "nlp", "shooting"}
        The method that computed these fields.
    status : Status
        ``success`` is ``status == Status.OK``.
    message : str
        What happened, in words; on failure, why.
    material, hopper : Material, Hopper
    stages : tuple of str
        The stages solved, e.g. ``("order0", "order1")``.
    theta : (m,) ndarray
        Nodes, radians, θ1 … θ2.
    states : (n, m) ndarray
        State values at the nodes, rows named by ``state_names``.
    rates : (n, m) ndarray
        dstate/dθ at the nodes (from the ODE), used by the interpolants.
    state_names : tuple of str
    bc_residuals : dict
        Stage name → boundary residual vector (3.16)–(3.18).
    free : dict
        Stage name → its free scalars (r* of the sizing stages), (n_free,).
    answered_by : str
        The ladder's method that gave this answer ("" for a single method's result).
    attempts : tuple of Attempt
        The ladder's trail, in order.
    warm_start : object
        Method-specific data for a warm start on the same discretisation (e.g.
        :class:`~hoppercas.methods.ipopt.NLPWarmStart`), or None.
    last_iterate : FieldSolution or None
        On failure: the failed stage's last iterate (a warm start for another grid).
    diagnostics : dict
        Iterations and times per stage (informative only: nothing reads it to decide anything; the
        properties ``iterations`` and ``recheck_defect`` name what a caller may read).

    Field values at any θ (degrees, θ1 ≤ θ ≤ θ2) come from the methods
    ``sigma0``, ``psi0`` (radians), ``w``, ``z``, ``sigma1``, ``v_r0``,
    ``v_r1``, ``v_theta1`` and ``stress``; accurate to the cubic-Hermite
    error on the node grid (O(h⁴)).
    """

    method: str
    status: Status
    message: str
    material: Material
    hopper: Hopper
    stages: tuple
    theta: np.ndarray = field(repr=False)
    states: np.ndarray = field(repr=False)
    rates: np.ndarray = field(repr=False)
    state_names: tuple = ()
    bc_residuals: dict = field(default_factory=dict)
    free: dict = field(default_factory=dict, repr=False)
    answered_by: str = ""
    attempts: tuple = ()
    warm_start: object = field(default=None, repr=False)
    last_iterate: "FieldSolution | None" = field(default=None, repr=False)
    diagnostics: dict = field(default_factory=dict, repr=False)

    @property
    def iterations(self) -> dict:
        """Stage name → the solver's iterations on it (IPOPT's, or the reference's Newton steps); {}
        where the method records none."""
        return dict(self.diagnostics.get("iterations") or {})

    @property
    def recheck_defect(self) -> dict:
        """Stage name → the largest defect of the CVODES re-check of an NLP's answer (relative to the
        states' size); {} for methods without that re-check."""
        return dict(self.diagnostics.get("recheck_defect") or {})

    @property
    def max_bc_residual(self) -> float:
        vals = [np.max(np.abs(v)) for v in self.bc_residuals.values() if np.size(v)]
        return float(max(vals)) if vals else math.nan

    def has(self, name: str) -> bool:
        return name in self.state_names

    def state(self, theta_deg, names=None) -> np.ndarray:
        """States at θ (degrees); returns (len(names), k)."""
        names = self.state_names if names is None else tuple(names)
        missing = [n for n in names if n not in self.state_names]
        if missing:
            raise ValueError(f"field(s) {missing} were not solved for; this solution has stages {self.stages}")
        rows = [self.state_names.index(n) for n in names]
        values = hermite_interpolate(self.theta, self.states[rows], self.rates[rows], np.radians(theta_deg))
        return values

    def _one(self, name, theta_deg):
        values = self.state(theta_deg, (name,))[0]
        return values if np.ndim(theta_deg) else float(values[0])

    def sigma0(self, theta_deg):
        """σ⁰ (units ρ g length)."""
        return self._one("sigma0", theta_deg)

    def psi0(self, theta_deg):
        """ψ⁰, radians."""
        return self._one("psi0", theta_deg)

    def w(self, theta_deg):
        return self._one("w", theta_deg)

    def z(self, theta_deg):
        return self._one("z", theta_deg)

    def v_r0(self, theta_deg):
        """v_r⁰, normalised so that ∫ v_r⁰ dθ = −1."""
        return self._one("v_r0", theta_deg)

    def v_r1(self, theta_deg):
        return self._one("v_r1", theta_deg)

    def v_theta1(self, theta_deg):
        return self._one("v_theta1", theta_deg)

    def stress(self, theta_deg) -> dict:
        """T⁰, T¹ components and σ¹ at θ (degrees).

        Returns a dict with ``T0`` and ``T1`` of shape (4, k) — rows
        (rr, rθ, θθ, φφ) — and ``sigma1`` of shape (k,).
        """
        theta_deg = np.atleast_1d(np.asarray(theta_deg, dtype=float))
        x = self.state(theta_deg, ("sigma0", "psi0", "w", "z"))
        fn = equations.mapped(named.functions()["stress"], theta_deg.size)
        T0, T1, s1 = fn(np.radians(theta_deg)[None, :], x[0:2], x[2:4],
                        parameter_vector(self.material, self.hopper))
        return {"T0": T0.full(), "T1": T1.full(), "sigma1": s1.full().ravel()}

    def sigma1(self, theta_deg):
        """σ¹ from (3.8)."""
        values = self.stress(theta_deg)["sigma1"]
        return values if np.ndim(theta_deg) else float(values[0])

    def on_grid(self, points: int = 41) -> dict:
        """All solved fields on ``points`` equally spaced θ from θ1 to θ2 (inclusive), as lists."""
        if not isinstance(points, int) or isinstance(points, bool) or not 2 <= points <= MAX_GRID_POINTS:
            raise ValueError(f"points must be an integer in [2, {MAX_GRID_POINTS}], got {points!r}")
        theta_deg = np.linspace(-self.hopper.half_angle, self.hopper.half_angle, points)
        out = {"theta_deg": theta_deg.tolist(),
               "sigma0": self.sigma0(theta_deg).tolist(),
               "psi0_deg": np.degrees(self.psi0(theta_deg)).tolist()}
        if self.has("w"):
            out.update(w=self.w(theta_deg).tolist(), z=self.z(theta_deg).tolist(),
                       sigma1=self.sigma1(theta_deg).tolist())
        if self.has("v_r0"):
            out.update(v_r0=self.v_r0(theta_deg).tolist(), v_r1=self.v_r1(theta_deg).tolist(),
                       v_theta1=self.v_theta1(theta_deg).tolist())
        return out
