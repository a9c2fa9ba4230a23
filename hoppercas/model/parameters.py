"""Material and geometry parameters, validated where they enter.

Angles are given in degrees at this interface and kept in radians inside
(the ``*_rad`` properties).  Every invalid value raises :class:`ValueError`
naming the parameter, the value received and the allowed range.

The model's stated range, :data:`SUPPORTED_RANGES`, is checked here, where a
:class:`Hopper` is constructed, and nowhere else: the Python API, the command
line and the drivers (sweeps, atlases, batches) all reject the same values.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from hoppercas.model import equations

__all__ = ["Material", "Hopper", "parameter_vector", "PARAMETER_NAMES", "require_problem", "SUPPORTED_RANGES",
           "check_supported"]

#: Order of the numeric parameter vector ``p`` every CasADi function takes.
PARAMETER_NAMES = equations.PARAMETER_NAMES

#: The geometry the model answers for, name → (lowest, highest, unit), both ends included; a
#: :class:`Hopper` outside it is refused.  Outside it the answers were found wrong or meaningless:
#: below θW = 1° the gap is too narrow for the solvers (at θW = 1e-9° W/R = 5e10 where no order-0
#: solution is found independently, and from 1e-4° the order-1 correction vanishes); for a outside
#: [1e-4, 1e6] the absolute tolerances of the re-checks and of the expansion no longer match the
#: scale (a = 1e-6: the re-check rejects answers; a = 1e9: an expansion error twice the one at
#: a = 1; a = 1e300: an overflow), while r*/a and W/R do not depend on a.
SUPPORTED_RANGES = {"half_angle": (1.0, 89.0, " deg"), "a": (1e-4, 1e6, "")}


def _real(name: str, value, *, allow_none: bool = False):
    """Return ``value`` as a finite float or raise ValueError naming ``name``."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r} of type {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _in_range(name: str, value: float, lo: float, hi: float, *, lo_open: bool, hi_open: bool, unit: str = ""):
    below = value <= lo if lo_open else value < lo
    above = value >= hi if hi_open else value > hi
    if below or above:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ValueError(f"{name} must lie in {left}{lo:g}, {hi:g}{right}{unit}, got {value:g}{unit}")


def _supported(name: str, value: float) -> None:
    """ValueError naming ``name``, its value and its :data:`SUPPORTED_RANGES` entry where ``value`` is outside it."""
    lo, hi, unit = SUPPORTED_RANGES[name]
    if not lo <= value <= hi:
        raise ValueError(f"{name} must lie in [{lo:g}, {hi:g}]{unit} (the range the solvers answer reliably), "
                         f"got {value:g}{unit}")


class _Derived(float):
    """A friction value this module computed from its partner (the angle from μ, or μ from the angle).

    It marks the value as not given by the user, so that ``dataclasses.replace(material, mu=0.3)``
    (which passes every stored field back to ``__init__``) changes the friction instead of
    failing on an angle and a coefficient that disagree.
    """

    __slots__ = ()


class _FromHopper(_Derived):
    """An insert friction value that defaulted to the hopper's."""

    __slots__ = ()


def _wall_friction(delta: float, name: str, angle, mu, default: float | None):
    """Resolve a wall friction given as an angle (deg) or as mu = tan(angle); returns the angle."""
    mu_name = {"wall_friction": "mu", "insert_wall_friction": "insert_mu"}[name]
    if isinstance(angle, _Derived) and isinstance(mu, _Derived):
        if isinstance(angle, _FromHopper) and isinstance(mu, _FromHopper):
            angle = mu = None  # both were the hopper's: follow the hopper again
        else:
            angle = None  # both derived from the same value: keep the coefficient
    elif isinstance(angle, _Derived) and mu is not None:
        angle = None  # the coefficient was given (replace(..., mu=...)): the old angle yields
    elif isinstance(mu, _Derived) and angle is not None:
        mu = None
    angle = _real(name, angle, allow_none=True)
    mu = _real(mu_name, mu, allow_none=True)
    if angle is not None and mu is not None:
        raise ValueError(f"give {name} (an angle in degrees) or {mu_name} (= tan of it), not both")
    if angle is None and mu is None:
        if default is None:
            raise ValueError(f"{name} (degrees) or {mu_name} is required")
        angle = default
    if mu is not None:
        if mu < 0:
            raise ValueError(f"{mu_name} must be >= 0, got {mu:g}")
        angle = math.degrees(math.atan(mu))
        mu_max = math.tan(math.radians(delta))
        if angle > delta:
            raise ValueError(
                f"{mu_name} must lie in [0, tan(delta)] = [0, {mu_max:.6g}] (wall friction cannot exceed "
                f"internal friction delta = {delta:g} deg), got {mu:g}"
            )
    else:
        _in_range(name, angle, 0.0, delta, lo_open=False, hi_open=False, unit=" deg")
    return angle


@dataclass(frozen=True)
class Material:
    """Bulk solid and wall friction.

    Parameters
    ----------
    delta : float
        Angle of internal friction δ, degrees, in (0, 90).
    wall_friction, mu : float, optional
        Hopper wall friction, as the angle Φ in degrees (0 ≤ Φ ≤ δ) or as the
        coefficient μ = tan Φ (0 ≤ μ ≤ tan δ). Exactly one of the two.
    insert_wall_friction, insert_mu : float, optional
        Friction on the insert wall, same conventions; defaults to the
        hopper's value (the paper's assumption).

    Attributes ``wall_friction`` and ``insert_wall_friction`` always hold the
    angle in degrees afterwards; ``mu`` and ``insert_mu`` the coefficients.
    """

    delta: float
    wall_friction: float | None = None
    mu: float | None = None
    insert_wall_friction: float | None = None
    insert_mu: float | None = None

    def __post_init__(self):
        delta = _real("delta", self.delta)
        _in_range("delta", delta, 0.0, 90.0, lo_open=True, hi_open=True, unit=" deg")
        hopper = _wall_friction(delta, "wall_friction", self.wall_friction, self.mu, None)
        defaulted = ((self.insert_wall_friction is None and self.insert_mu is None)
                     or (isinstance(self.insert_wall_friction, _FromHopper) and isinstance(self.insert_mu, _FromHopper)))
        insert = _wall_friction(delta, "insert_wall_friction", self.insert_wall_friction, self.insert_mu, hopper)
        # The stored angle and coefficient are marked as derived (see _Derived), so that
        # dataclasses.replace works on any field; they compare and print as plain floats.
        mark = _FromHopper if defaulted else _Derived
        object.__setattr__(self, "delta", delta)
        object.__setattr__(self, "wall_friction", _Derived(hopper))
        object.__setattr__(self, "mu", _Derived(math.tan(math.radians(hopper))))
        object.__setattr__(self, "insert_wall_friction", mark(insert))
        object.__setattr__(self, "insert_mu", mark(math.tan(math.radians(insert))))

    def __repr__(self):
        insert = "" if self.insert_mu == self.mu else f", insert_wall_friction={float(self.insert_wall_friction)!r}"
        return f"Material(delta={self.delta!r}, wall_friction={float(self.wall_friction)!r}{insert})"

    def with_friction_scaled(self, factor: float) -> "Material":
        """The same material with both wall friction coefficients multiplied by ``factor`` in [0, 1]
        (the friction continuation of :mod:`hoppercas.ladder`)."""
        return Material(self.delta, mu=float(self.mu) * factor, insert_mu=float(self.insert_mu) * factor)

    @property
    def delta_rad(self) -> float:
        return math.radians(self.delta)

    @property
    def psi_w_hopper(self) -> float:
        """ψ_w of (3.6) on the hopper wall, radians."""
        return equations.psi_wall(self.delta_rad, self.mu)

    @property
    def psi_w_insert(self) -> float:
        """ψ_w of (3.6) on the insert wall, radians."""
        return equations.psi_wall(self.delta_rad, self.insert_mu)

    @property
    def wall_on_stress_singularity(self) -> str:
        """Why there is no order-0 solution if a wall value ψ_w lies on the stress singularity (3.20),
        cos 2ψ_w + sin δ = 0 (a wall friction equal to δ), else '' (a property of the equations,
        known before any solve)."""
        if max(self.wall_friction, self.insert_wall_friction) < self.delta - 1e-6:
            # (3.20) holds at Φ = δ only; 1e-6 deg below, cos 2ψ_w + sin δ is about 2e-4: far from it
            return ""
        for where, psi in (("hopper", self.psi_w_hopper), ("insert", self.psi_w_insert)):
            if math.cos(2 * psi) + math.sin(self.delta_rad) <= 1e-12:
                return (f"no order-0 solution: the {where} wall friction equals the internal friction (Phi = delta), "
                        f"so psi_w = {math.degrees(psi):.6g} deg lies on the stress singularity "
                        f"cos 2 psi0 + sin delta = 0 (3.20)")
        return ""


@dataclass(frozen=True)
class Hopper:
    """Geometry: hopper half opening angle θW and scale a.

    The hopper wall is the ray θ2 = +θW, the insert wall the ray θ1 = −θW
    (docs/notation.md, geometry); ``a`` is the distance of the origin O from the axis.

    Parameters
    ----------
    half_angle : float
        Half opening angle θW, degrees, in [1, 89] (:data:`SUPPORTED_RANGES`).
    a : float, optional
        Distance of O from the axis, > 0 and in [1e-4, 1e6] (:data:`SUPPORTED_RANGES`); default 1.

    Raises
    ------
    ValueError
        Naming the parameter, the value received and the range, for a value that is not a finite
        real number or lies outside its range.
    """

    half_angle: float
    a: float = 1.0

    def __post_init__(self):
        half_angle = _real("half_angle", self.half_angle)
        _supported("half_angle", half_angle)
        a = _real("a", self.a)
        if a <= 0:
            raise ValueError(f"a must be > 0 (a length), got {a:g}")
        _supported("a", a)
        object.__setattr__(self, "half_angle", half_angle)
        object.__setattr__(self, "a", a)

    @property
    def theta_w_rad(self) -> float:
        return math.radians(self.half_angle)

    @property
    def r_top(self) -> float:
        """Distance from O of the insert's top along θ1, a / sin θW (same unit as ``a``)."""
        return equations.r_top(self.theta_w_rad, self.a)

    @property
    def theta1(self) -> float:
        """Insert wall angle θ1 = −θW, radians."""
        return -self.theta_w_rad

    @property
    def theta2(self) -> float:
        """Hopper wall angle θ2 = +θW, radians."""
        return self.theta_w_rad


def parameter_vector(material: Material, hopper: Hopper) -> np.ndarray:
    """Numeric parameter vector ``p`` in the order :data:`PARAMETER_NAMES`, shape (5,)."""
    return np.array([material.delta_rad, material.insert_mu, material.mu, hopper.theta_w_rad, hopper.a])


def check_supported(hopper: Hopper) -> None:
    """ValueError naming the parameter, its value and :data:`SUPPORTED_RANGES` where ``hopper`` is outside it.

    A :class:`Hopper` checks this when it is constructed; this re-check is for an object whose
    fields were set around the constructor.
    """
    for name in SUPPORTED_RANGES:
        _supported(name, getattr(hopper, name))


def require_problem(material, hopper) -> None:
    """ValueError unless ``material`` is a :class:`Material` and ``hopper`` a :class:`Hopper` (every task's
    first check, so that a wrong argument is named instead of failing deep inside a solver)."""
    if not isinstance(material, Material):
        raise ValueError(f"material must be a hoppercas.Material, got {type(material).__name__}")
    if not isinstance(hopper, Hopper):
        raise ValueError(f"hopper must be a hoppercas.Hopper, got {type(hopper).__name__}")
