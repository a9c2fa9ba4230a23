"""A hopper design in physical units, and its one conversion to the paper's scaled problem.

Units, everywhere (dataclass fields, TOML keys, CLI flags): **angles in degrees, lengths in
metres, bulk density in kg/m³**; stresses come out in Pa (kPa in reports). The names are the
same in all three places: the TOML section ``[hopper]`` key ``outlet_diameter`` is the field
``Design.hopper.outlet_diameter`` and the flag ``--outlet-diameter`` (:data:`FIELDS` is the
table).

Geometry (docs/design.md derives every line): a meridian plane, z the height above the outlet
plane, x the distance from the axis. The hopper wall is x = D_out/2 + z tan θW. The paper's
origin O is on that wall at x = a, i.e. at the height z_O = (a − D_out/2)/tan θW; a point
(r, θ) of the paper's O-centred polar coordinates is at x = a + r sin θ, z = z_O + r cos θ.

:func:`to_paper` is the only place where physical lengths become the library's parameters.
"""

from __future__ import annotations

import math
import numbers
import tomllib
from dataclasses import MISSING, dataclass, fields

from hoppercas.model import geometry
from hoppercas.tolerances import TOLERANCES
from hoppercas.model.parameters import Hopper, Material

__all__ = ["Design", "DesignMaterial", "DesignHopper", "InsertPlacement", "PaperProblem", "InsertPosition",
           "FIELDS", "ALTERNATIVES", "G_STANDARD", "HEIGHT_TOP_RTOL", "to_paper", "unit_scale_problem", "insert_position", "load_design", "read_design_file",
           "design_from_dict"]

#: Standard gravity, m/s² (the library's stresses are in units of ρ g × length).
G_STANDARD = 9.80665
#: Height and top diameter may both be given if they agree to this relative tolerance
#: (drawings are rounded to the millimetre); the height is then the one used (``TOLERANCES["drawing"]``).
HEIGHT_TOP_RTOL = TOLERANCES["drawing"]
#: The apex may lie this far (relative) above the hopper's top and still fit: the rounding of the
#: heights computed from the drawing, a local numeric.
_FIT_ROUNDING = 1e-12

#: (section, field, unit, CLI flag, meaning) of every design input: one table for the
#: dataclasses, the TOML reader and the CLI.
FIELDS = (
    ("material", "delta", "deg", "--delta", "angle of internal friction"),
    ("material", "wall_friction", "deg", "--wall-friction", "hopper wall friction angle"),
    ("material", "insert_wall_friction", "deg", "--insert-wall-friction",
     "insert wall friction angle (default: as the hopper wall)"),
    ("material", "density", "kg/m3", "--density", "bulk density"),
    ("hopper", "half_angle", "deg", "--half-angle", "hopper half angle from the vertical"),
    ("hopper", "outlet_diameter", "m", "--outlet-diameter", "outlet diameter"),
    ("hopper", "height", "m", "--height", "height of the conical section above the outlet"),
    ("hopper", "top_diameter", "m", "--top-diameter", "diameter at the top of the conical section "
                                                       "(instead of the height)"),
    ("insert", "height", "m", "--insert-height", "height of the insert's bottom edge above the outlet"),
    ("insert", "a", "m", "--a", "the paper's scale a: distance of O from the axis (instead of the height)"),
)
#: Options of which a design gives one: (section, name) → the alternative's name.
ALTERNATIVES = {("hopper", "height"): "top_diameter", ("hopper", "top_diameter"): "height",
                ("insert", "height"): "a", ("insert", "a"): "height"}
_UNIT_SUFFIXES = ("_mm", "_cm", "_m", "_deg", "_rad", "_kg_m3", "_in", "_ft", "_kpa", "_pa")


def _unit(section: str, name: str) -> str:
    return next(u for s, n, u, _, _ in FIELDS if s == section and n == name)


def _required(section: str, name: str) -> str:
    """The 'is required' message: key, unit and the CLI flag."""
    flag = next(f for s, n, _, f, _ in FIELDS if s == section and n == name)
    return f"{section}.{name} ({_unit(section, name)}; flag {flag}) is required"


def _number(section: str, name: str, value, *, optional: bool = False):
    """``value`` as a finite float, or ValueError naming ``section.name`` and its unit."""
    key, unit = f"{section}.{name}", _unit(section, name)
    if value is None:
        if optional:
            return None
        raise ValueError(_required(section, name))
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{key} must be a number in {unit}, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{key} must be finite ({unit}), got {value!r}")
    return value


def _positive(section: str, name: str, value: float):
    if not value > 0:
        unit = _unit(section, name)
        raise ValueError(f"{section}.{name} must be > 0 {unit}, got {value:g} {unit}")


def _angle(section: str, name: str, value: float, lo: float, hi: float, *, lo_open: bool, hi_open: bool,
           why: str = ""):
    below = value <= lo if lo_open else value < lo
    above = value >= hi if hi_open else value > hi
    if below or above:
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ValueError(f"{section}.{name} must lie in {left}{lo:g}, {hi:g}{right} deg{why}, got {value:g} deg")


@dataclass(frozen=True)
class DesignMaterial:
    """Bulk solid: δ and the wall friction angles (degrees), bulk density ρ (kg/m³)."""

    delta: float
    wall_friction: float
    density: float
    insert_wall_friction: float | None = None

    def __post_init__(self):
        s = "material"
        delta = _number(s, "delta", self.delta)
        _angle(s, "delta", delta, 0.0, 90.0, lo_open=True, hi_open=True)
        wall = _number(s, "wall_friction", self.wall_friction)
        _angle(s, "wall_friction", wall, 0.0, delta, lo_open=False, hi_open=False,
               why=" (at most material.delta: wall friction cannot exceed internal friction)")
        insert = _number(s, "insert_wall_friction", self.insert_wall_friction, optional=True)
        insert = wall if insert is None else insert
        _angle(s, "insert_wall_friction", insert, 0.0, delta, lo_open=False, hi_open=False,
               why=" (at most material.delta)")
        density = _number(s, "density", self.density)
        _positive(s, "density", density)
        for name, value in (("delta", delta), ("wall_friction", wall), ("insert_wall_friction", insert),
                            ("density", density)):
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class DesignHopper:
    """Conical hopper: half angle θW (deg), outlet diameter (m), and its height or top diameter (m).

    After construction both ``height`` and ``top_diameter`` hold values
    (D_top = D_out + 2 H tan θW).
    """

    half_angle: float
    outlet_diameter: float
    height: float | None = None
    top_diameter: float | None = None

    def __post_init__(self):
        s = "hopper"
        theta = _number(s, "half_angle", self.half_angle)
        _angle(s, "half_angle", theta, 0.0, 90.0, lo_open=True, hi_open=True)
        d_out = _number(s, "outlet_diameter", self.outlet_diameter)
        _positive(s, "outlet_diameter", d_out)
        height = _number(s, "height", self.height, optional=True)
        d_top = _number(s, "top_diameter", self.top_diameter, optional=True)
        if height is None and d_top is None:
            raise ValueError("hopper.height (m; flag --height) or hopper.top_diameter (m; flag --top-diameter) is "
                             "required")
        tan = math.tan(math.radians(theta))
        if height is not None:
            _positive(s, "height", height)
        if d_top is not None:
            if not d_top > d_out:
                raise ValueError(f"hopper.top_diameter must be > hopper.outlet_diameter = {d_out:g} m, "
                                 f"got {d_top:g} m")
        if height is not None and d_top is not None:
            expected = d_out + 2 * height * tan
            if abs(d_top - expected) > HEIGHT_TOP_RTOL * expected:
                raise ValueError(
                    f"hopper.height = {height:g} m and hopper.top_diameter = {d_top:g} m contradict each other: "
                    f"with half_angle = {theta:g} deg and outlet_diameter = {d_out:g} m the height gives "
                    f"top_diameter = {expected:.6g} m (give one of the two, or both within "
                    f"{HEIGHT_TOP_RTOL * 100:g} %)")
        if height is None:
            height = (d_top - d_out) / (2 * tan)
        d_top = d_out + 2 * height * tan  # the height is the one used (documented)
        for name, value in (("half_angle", theta), ("outlet_diameter", d_out), ("height", height),
                            ("top_diameter", d_top)):
            object.__setattr__(self, name, value)

    @property
    def theta_w_rad(self) -> float:
        return math.radians(self.half_angle)


@dataclass(frozen=True)
class InsertPlacement:
    """Where the insert sits: its bottom edge's height above the outlet (m), or the scale a (m).

    Exactly one. With ``height`` the scale a follows from the sizing (the corrected r*/a,
    docs/design.md); with ``a`` the insert's apex is fixed and the sizing gives its bottom edge.
    """

    height: float | None = None
    a: float | None = None

    def __post_init__(self):
        s = "insert"
        height = _number(s, "height", self.height, optional=True)
        a = _number(s, "a", self.a, optional=True)
        if height is None and a is None:
            raise ValueError("insert.height (m, the insert's bottom edge above the outlet; flag --insert-height) "
                             "or insert.a (m; flag --a) is required")
        if height is not None and a is not None:
            raise ValueError(f"the insert's placement is given twice (insert.height = {height:g} m and "
                             f"insert.a = {a:g} m): give one of the two")
        if height is not None:
            _positive(s, "height", height)
        else:
            _positive(s, "a", a)
        object.__setattr__(self, "height", height)
        object.__setattr__(self, "a", a)


@dataclass(frozen=True)
class Design:
    """A hopper with an insert, in physical units (docs/design.md).

    Parameters
    ----------
    material : DesignMaterial
    hopper : DesignHopper
    insert : InsertPlacement
    name : str, optional
        A label for reports.
    """

    material: DesignMaterial
    hopper: DesignHopper
    insert: InsertPlacement
    name: str = ""

    def __post_init__(self):
        for attr, cls in (("material", DesignMaterial), ("hopper", DesignHopper), ("insert", InsertPlacement)):
            if not isinstance(getattr(self, attr), cls):
                raise ValueError(f"{attr} must be a {cls.__name__}, got {type(getattr(self, attr)).__name__}")
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a string, got {self.name!r}")
        h = self.insert.height
        if h is not None and not h < self.hopper.height:
            raise ValueError(f"insert.height must be < hopper.height = {self.hopper.height:g} m (the insert's "
                             f"bottom edge inside the hopper), got {h:g} m")
        if self.insert.a is not None:
            _check_apex(self.hopper, self.insert.a)

    def scaled(self, factor: float) -> "Design":
        """The same design with every length multiplied by ``factor`` (angles and density unchanged)."""
        if isinstance(factor, bool) or not isinstance(factor, numbers.Real) or not (math.isfinite(factor) and
                                                                                    factor > 0):
            raise ValueError(f"factor must be a finite number > 0, got {factor!r}")
        h, i = self.hopper, self.insert
        return Design(self.material,
                      DesignHopper(h.half_angle, h.outlet_diameter * factor, height=h.height * factor),
                      InsertPlacement(height=None if i.height is None else i.height * factor,
                                      a=None if i.a is None else i.a * factor), self.name)

    def as_dict(self) -> dict:
        """Nested dict with the TOML file's sections and keys (resolved values)."""
        out = {"material": {f.name: getattr(self.material, f.name) for f in fields(DesignMaterial)},
               "hopper": {f.name: getattr(self.hopper, f.name) for f in fields(DesignHopper)},
               "insert": {k: v for k, v in (("height", self.insert.height), ("a", self.insert.a))
                          if v is not None}}
        if self.name:
            out["name"] = self.name
        return out


def _o_height(hopper: DesignHopper, a: float) -> float:
    """Height of O above the outlet: O is on the wall x = D_out/2 + z tan θW at x = a."""
    return (a - hopper.outlet_diameter / 2) / math.tan(hopper.theta_w_rad)


def _apex_height(hopper: DesignHopper, a: float) -> float:
    """Height of the insert's apex above the outlet: z_O + r_top cos θW = z_O + a / tan θW."""
    return _o_height(hopper, a) + a / math.tan(hopper.theta_w_rad)


def _check_apex(hopper: DesignHopper, a: float):
    """The insert's apex must lie inside the conical section: 0 < z_apex ≤ H."""
    z = _apex_height(hopper, a)
    if not z > 0:
        raise ValueError(f"the insert does not fit: with insert.a = {a:g} m its apex would be {-z:.4g} m below the "
                         f"outlet (insert.a must be > outlet_diameter/4 = {hopper.outlet_diameter / 4:g} m)")
    if z > hopper.height * (1 + _FIT_ROUNDING):
        a_max = (hopper.height * math.tan(hopper.theta_w_rad) + hopper.outlet_diameter / 2) / 2
        raise ValueError(f"the insert does not fit: with insert.a = {a:g} m its apex would be at {z:.4g} m above the "
                         f"outlet, above the top of the hopper (hopper.height = {hopper.height:g} m); "
                         f"insert.a must be <= {a_max:.4g} m")


# ---------------------------------------------------------------------------
# The one conversion to the paper's problem
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class PaperProblem:
    """The library's problem for a design: Material, Hopper with a in metres, and the scales back.

    Attributes
    ----------
    material : Material
    hopper : Hopper
        ``a`` in metres: the library's lengths are then metres.
    a : float
        m.
    o_height : float
        Height of O above the outlet plane, m (negative: O lies below the outlet).
    stress_unit : float
        Pa per library stress unit: the library sets ρ = g = 1, so its stresses are in
        ρ g × (its length unit) = ρ g × m when a is in metres.
    """

    material: Material
    hopper: Hopper
    a: float
    o_height: float
    stress_unit: float

    def to_kpa(self, stress):
        """A library stress (units ρ g m) in kPa."""
        return stress * self.stress_unit / 1000.0


def to_paper(design: Design, r_star_over_a: float | None = None) -> PaperProblem:
    """Convert ``design`` to the library's scaled problem (the only SI → paper conversion).

    Parameters
    ----------
    design : Design
    r_star_over_a : float, optional
        r*/a of the sizing that fixes the placement; needed (and only used) when the design
        gives the insert's bottom-edge height: then
        a = (h + D_out / (2 tan θW)) / ((r*/a) cos θW + 1 / tan θW)   (docs/design.md).
        r*/a does not depend on a, so it comes from a sizing at any scale.

    Returns
    -------
    PaperProblem
    """
    if not isinstance(design, Design):
        raise ValueError(f"design must be a Design, got {type(design).__name__}")
    h = design.hopper
    material, _ = unit_scale_problem(design)
    tan, cos = math.tan(h.theta_w_rad), math.cos(h.theta_w_rad)
    if design.insert.a is not None:
        a = design.insert.a
    else:
        if r_star_over_a is None:
            raise ValueError("r_star_over_a is needed to place an insert given by its bottom-edge height")
        if isinstance(r_star_over_a, bool) or not isinstance(r_star_over_a, numbers.Real) or \
                not 0 < r_star_over_a < geometry.r_top(h.theta_w_rad, 1.0):
            raise ValueError(f"r_star_over_a must lie in (0, 1/sin(half_angle)), got {r_star_over_a!r}")
        a = (design.insert.height + h.outlet_diameter / (2 * tan)) / (r_star_over_a * cos + 1 / tan)
        _check_apex(h, a)
    return PaperProblem(material=material, hopper=Hopper(h.half_angle, a=a), a=a, o_height=_o_height(h, a),
                        stress_unit=design.material.density * G_STANDARD)


def unit_scale_problem(design: Design) -> tuple[Material, Hopper]:
    """The design's dimensionless problem: its Material and Hopper(θW, a = 1).

    Its r*/a (independent of a) places an insert given by its bottom-edge height
    (:func:`to_paper`); no physical length enters it.
    """
    m = design.material
    material = Material(m.delta, wall_friction=m.wall_friction, insert_wall_friction=m.insert_wall_friction)
    return material, Hopper(design.hopper.half_angle, a=1.0)


@dataclass(frozen=True)
class InsertPosition:
    """An insert of a sizing order in the hopper, in metres (heights above the outlet plane).

    Attributes
    ----------
    r_star, r_wall : float
        Along the paper's rays from O, m.
    base_radius, gap : float
        R = a − r* sin θW and W = 2 r* sin θW.
    W_over_R : float
    bottom_height, apex_height : float
        The insert's bottom edge and apex (vertex, on the axis).
    wall_point_height, wall_point_radius : float
        Where the two characteristics meet on the hopper wall (z and x).
    """

    r_star: float
    r_wall: float
    base_radius: float
    gap: float
    W_over_R: float
    bottom_height: float
    apex_height: float
    wall_point_height: float
    wall_point_radius: float

    @property
    def base_diameter(self) -> float:
        return 2 * self.base_radius


def insert_position(problem: PaperProblem, r_star: float, r_wall: float) -> InsertPosition:
    """Place the insert of a sizing (r*, r_w in metres along the rays from O) in the hopper."""
    tw = problem.hopper.theta_w_rad
    s, c, a, z0 = math.sin(tw), math.cos(tw), problem.a, problem.o_height
    radius, gap, ratio = geometry.insert_geometry(r_star, tw, a)
    return InsertPosition(r_star=r_star, r_wall=r_wall, base_radius=radius, gap=gap, W_over_R=ratio,
                          bottom_height=z0 + r_star * c, apex_height=z0 + geometry.r_top(tw, a) * c,
                          wall_point_height=z0 + r_wall * c, wall_point_radius=a + r_wall * s)


# ---------------------------------------------------------------------------
# Design files (TOML) and dicts
# ---------------------------------------------------------------------------

_SECTIONS = {"material": DesignMaterial, "hopper": DesignHopper, "insert": InsertPlacement}


def design_from_dict(data: dict, *, source: str = "design") -> Design:
    """A :class:`Design` from a nested dict with the sections of the TOML file.

    Unknown sections or keys are rejected naming them (with a hint where the key looks like
    a unit-suffixed name: units are fixed, see the module docstring).
    """
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a table of sections, got {type(data).__name__}")
    name = data.get("name", "")
    for section in data:
        if section == "name":
            continue
        if section not in _SECTIONS:
            raise ValueError(f"{source}: unknown section or key {section!r} (expected {sorted(_SECTIONS)} "
                             f"and an optional 'name')")
        if not isinstance(data[section], dict):
            raise ValueError(f"{source}: [{section}] must be a table of keys, got {data[section]!r}")
    parts = {}
    for section, cls in _SECTIONS.items():
        if section not in data:
            raise ValueError(f"{source}: section [{section}] is missing")
        allowed = [f.name for f in fields(cls)]
        for key in data[section]:
            if key not in allowed:
                hint = ""
                base = next((key[: -len(sfx)] for sfx in _UNIT_SUFFIXES if key.lower().endswith(sfx)), None)
                if base in allowed:
                    hint = (f" (units are fixed: {section}.{base} is in {_unit(section, base)}; write "
                            f"{base} = <value in {_unit(section, base)}>)")
                raise ValueError(f"{source}: unknown key {section}.{key}{hint}; allowed in [{section}]: "
                                 f"{', '.join(allowed)}")
        _required_present(section, data[section])
        parts[section] = cls(**data[section])
    return Design(parts["material"], parts["hopper"], parts["insert"], name)


def _required_present(section, values):
    """Raise the 'is required' error naming the first missing required key of ``section``."""
    for f in fields(_SECTIONS[section]):
        if f.default is MISSING and f.name not in values:
            raise ValueError(_required(section, f.name))
    return True


def read_design_file(path) -> dict:
    """The raw nested dict of a TOML design file (not yet validated; :func:`design_from_dict` does that)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not a valid TOML file: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the design file: {exc.strerror or exc}") from None


def load_design(path) -> Design:
    """Read a TOML design file (sections [material], [hopper], [insert]; see examples/design_sample.toml).

    Raises ValueError (naming the file, and the key where one is at fault) for unreadable
    files, TOML syntax errors, unknown or missing keys and invalid values.
    """
    return design_from_dict(read_design_file(path), source=str(path))
