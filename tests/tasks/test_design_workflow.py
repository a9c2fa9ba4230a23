"""The designer's workflow in physical units: Design, the SI → paper conversion, the check, report and drawing.

Tolerances are relative (rtol·|x|); the scaling claims hold to round-off in exact arithmetic
(the scaled problem does not depend on a), here to rtol 1e-8 to leave room for the solvers'
own convergence tolerances.
"""

import json
import math
import os
import re
import xml.etree.ElementTree as ET

import pytest

from hoppercas.status import Status
from hoppercas.cli import main
from hoppercas.model.si import (ALTERNATIVES, G_STANDARD, Design, DesignHopper, DesignMaterial, InsertPlacement,
                                design_from_dict, insert_position, load_design, to_paper)
from hoppercas.report import OUTPUT_FILES, dimensions, markdown_report, mm, output_paths, write_outputs
from hoppercas.tasks import design_check
from hoppercas.tasks.design_check import check_design

SAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "examples",
                      "design_sample.toml")
RTOL = 1e-8


def _design(**over):
    data = {"material": {"delta": 40, "wall_friction": 20, "density": 800},
            "hopper": {"half_angle": 30, "outlet_diameter": 0.3, "height": 2.0},
            "insert": {"height": 0.5}}
    for key, value in over.items():
        section, name = key.split("__")
        if value is None:
            data[section].pop(name, None)
        else:
            data[section][name] = value
    return design_from_dict(data)


@pytest.fixture(scope="module")
def sample_check():
    return check_design(load_design(SAMPLE))


# --- Design and its validation ---------------------------------------------------------------

def test_top_diameter_and_height_are_interchangeable():
    d = _design(hopper__height=None, hopper__top_diameter=0.3 + 2 * 2.0 * math.tan(math.radians(30)))
    assert d.hopper.height == pytest.approx(2.0, rel=1e-14)
    both = _design(hopper__top_diameter=d.hopper.top_diameter * (1 + 0.5e-3))  # within 0.1 %: the height wins
    assert both.hopper.height == 2.0 and both.hopper.top_diameter == pytest.approx(d.hopper.top_diameter, rel=1e-14)


@pytest.mark.parametrize("over,needle", [
    ({"hopper__outlet_diameter": -0.2}, "hopper.outlet_diameter must be > 0 m, got -0.2 m"),
    ({"hopper__height": 0.0}, "hopper.height must be > 0 m, got 0 m"),
    ({"material__density": -1}, "material.density must be > 0 kg/m3, got -1 kg/m3"),
    ({"material__wall_friction": 41}, "material.wall_friction must lie in [0, 40] deg"),
    ({"material__insert_wall_friction": 45}, "material.insert_wall_friction must lie in [0, 40] deg"),
    ({"material__delta": 90}, "material.delta must lie in (0, 90) deg, got 90 deg"),
    ({"hopper__half_angle": 0}, "hopper.half_angle must lie in (0, 90) deg"),
    ({"hopper__top_diameter": 3.0}, "contradict each other"),
    ({"hopper__top_diameter": 0.2, "hopper__height": None}, "hopper.top_diameter must be > hopper.outlet_diameter"),
    ({"hopper__height": None}, "hopper.height (m; flag --height) or hopper.top_diameter"),
    ({"insert__a": 0.3}, "placement is given twice"),
    ({"insert__height": None}, "insert.height (m, the insert's bottom edge above the outlet; flag --insert-height)"),
    ({"insert__height": 2.5}, "insert.height must be < hopper.height = 2 m"),
    ({"insert__height": None, "insert__a": 3.0}, "the insert does not fit: with insert.a = 3 m its apex"),
    ({"insert__height": None, "insert__a": 0.05}, "apex would be"),
    ({"material__wall_friction": None}, "material.wall_friction (deg; flag --wall-friction) is required"),
    ({"hopper__outlet_diameter": "200 mm"}, "hopper.outlet_diameter must be a number in m, got '200 mm'"),
    ({"hopper__outlet_diameter_mm": 200}, "unknown key hopper.outlet_diameter_mm (units are fixed"),
    ({"hopper__outlet_diameter": float("nan")}, "hopper.outlet_diameter must be finite"),
    ({"material__delta": True}, "material.delta must be a number in deg"),
])
def test_invalid_designs_name_the_field_value_and_unit(over, needle):
    with pytest.raises(ValueError) as exc:
        _design(**over)
    assert needle in str(exc.value)


def test_unknown_section_and_missing_section():
    with pytest.raises(ValueError, match="unknown section or key 'silo'"):
        design_from_dict({"silo": {}, "material": {}, "hopper": {}, "insert": {}})
    with pytest.raises(ValueError, match=r"section \[insert\] is missing"):
        design_from_dict({"material": {"delta": 40, "wall_friction": 20, "density": 800},
                          "hopper": {"half_angle": 30, "outlet_diameter": 0.3, "height": 2.0}})


def test_every_alternative_is_a_field_pair():
    for (section, name), other in ALTERNATIVES.items():
        assert ALTERNATIVES[(section, other)] == name


# --- The conversion and the geometry ----------------------------------------------------------

def test_o_and_insert_geometry_follow_the_derivation():
    """docs/design.md: O on the wall at x = a; apex on the axis; W = wall − edge at the edge's height."""
    d = _design(insert__height=None, insert__a=0.4)
    p = to_paper(d)
    tan = math.tan(math.radians(30))
    assert p.hopper.a == 0.4 and p.stress_unit == pytest.approx(800 * G_STANDARD, rel=1e-15)
    assert 0.15 + p.o_height * tan == pytest.approx(0.4, rel=1e-14)  # O lies on the hopper wall
    pos = insert_position(p, 0.2, 0.3)
    s, c = math.sin(math.radians(30)), math.cos(math.radians(30))
    # the apex is on the axis: x = a − r_top sin θW = 0 at r_top = a / sin θW
    assert pos.apex_height == pytest.approx(p.o_height + 0.4 / s * c, rel=1e-14)
    wall_x_at_edge = 0.15 + pos.bottom_height * tan
    assert wall_x_at_edge - pos.base_radius == pytest.approx(pos.gap, rel=1e-13)
    assert pos.wall_point_radius == pytest.approx(0.15 + pos.wall_point_height * tan, rel=1e-14)
    # the insert's surface (slope −1/tan θW from the apex) passes through its bottom edge
    assert pos.apex_height - pos.base_radius / tan == pytest.approx(pos.bottom_height, rel=1e-13)


def test_placement_by_height_inverts_the_geometry():
    d = _design()
    with pytest.raises(ValueError, match="r_star_over_a is needed"):
        to_paper(d)
    p = to_paper(d, 0.53)
    pos = insert_position(p, 0.53 * p.a, 0.8 * p.a)
    assert pos.bottom_height == pytest.approx(0.5, rel=1e-14)


def test_bottom_edge_lands_at_the_requested_height(sample_check):
    c = sample_check
    assert c.success and c.recommended_order == 1
    assert c.insert.bottom_height == pytest.approx(0.5, rel=RTOL)
    assert c.inserts[0].apex_height == pytest.approx(c.inserts[1].apex_height, rel=1e-14)  # same apex and O
    assert c.inserts[1].base_radius > c.inserts[0].base_radius  # the corrected insert is the larger one
    assert c.insert.W_over_R == pytest.approx(c.sizing.W_over_R_order1, rel=1e-14)


# --- Scaling -------------------------------------------------------------------------------

def _lengths(check):
    """Every length of the check's JSON (keys ending in _m), flattened, and every stress."""
    data = check.as_dict()
    lengths = {f"{o}.{k}": v for o, ins in data["inserts"].items() for k, v in ins.items() if k.endswith("_m")}
    lengths.update({"a_m": data["paper"]["a_m"], "o_height_m": data["paper"]["o_height_m"]})
    for i, w in enumerate(data["wall_stresses"]):
        lengths[f"wall{i}.height_m"], lengths[f"wall{i}.r_m"] = w["height_m"], w["r_m"]
    stresses = {f"wall{i}.{k}": w[k] for i, w in enumerate(data["wall_stresses"])
                for k in ("normal_kPa", "shear_kPa", "normal_order0_kPa")}
    return lengths, stresses, data


@pytest.mark.parametrize("placement", [{}, {"insert__height": None, "insert__a": 0.35}])
def test_doubling_every_length_doubles_lengths_and_stresses(placement):
    d = _design(**placement)
    one, two = check_design(d), check_design(d.scaled(2.0))
    l1, s1, d1 = _lengths(one)
    l2, s2, d2 = _lengths(two)
    assert one.success and two.success and len(s1) == 30
    for k in l1:
        assert l2[k] == pytest.approx(2 * l1[k], rel=RTOL), k
    for k in s1:  # stresses scale with rho g x length
        assert s2[k] == pytest.approx(2 * s1[k], rel=RTOL), k
    for o in ("order0", "order1"):
        assert d2["inserts"][o]["W_over_R"] == pytest.approx(d1["inserts"][o]["W_over_R"], rel=RTOL)


def test_stresses_scale_with_density_and_dimensions_do_not():
    d = _design()
    heavy = Design(DesignMaterial(40, 20, 1600), d.hopper, d.insert)
    c1, c2 = check_design(d), check_design(heavy)
    for w1, w2 in zip(c1.wall_stresses, c2.wall_stresses):
        assert w2.normal_kPa == pytest.approx(2 * w1.normal_kPa, rel=1e-12)
        assert w2.height_m == pytest.approx(w1.height_m, rel=1e-12)
    assert dimensions(c2) == pytest.approx(dimensions(c1), rel=1e-12)


def test_wall_shear_is_the_wall_friction_times_the_normal_stress(sample_check):
    """The truncated stress meets T_rθ = ∓μ T_θθ at orders 0 and 1, so exactly on each wall."""
    mu = math.tan(math.radians(20))
    rows = sample_check.wall_stresses
    assert {w.wall for w in rows} == {"insert", "hopper"} and len(rows) == 2 * design_check.WALL_POINTS
    for w in rows:
        assert w.shear_kPa == pytest.approx(mu * w.normal_kPa, rel=1e-8)
        assert w.normal_kPa > 0
    # points run from the bottom edge (r = r*) to the apex (r/a = 1/sin θW); same r = same height on both walls
    ins = [w for w in rows if w.wall == "insert"]
    assert ins[0].height_m == pytest.approx(0.5, rel=RTOL) and ins[-1].r_over_a == pytest.approx(2.0, rel=1e-12)


def test_wall_stress_is_rho_g_times_the_library_stress(sample_check):
    c = sample_check
    fields = c.fields
    T = fields.stress([30.0])
    w = next(w for w in c.wall_stresses if w.wall == "hopper")
    expected = 800 * G_STANDARD * (w.r_m * T["T0"][2, 0] + w.r_m ** 2 * T["T1"][2, 0]) / 1000
    assert w.normal_kPa == pytest.approx(expected, rel=1e-12)


# --- Mass flow ---------------------------------------------------------------------------------

def test_mass_flow_verdict_comes_from_jenikes_limit():
    """The sample (δ 40°, Φ 20°, θW 30°): θ_max of the cone (27.15°, docs/massflow.md) < 30°: funnel flow."""
    from hoppercas.tasks.massflow import mass_flow_limit

    check = design_check.mass_flow_check(_design())
    limit = mass_flow_limit(40.0, 20.0)
    assert check.theta_max_deg == limit.theta_max_deg and check.mass_flow is False
    assert check.closed_form_deg == limit.closed_form_deg < check.theta_max_deg


# --- Report, drawing and files -----------------------------------------------------------------

def _svg_texts(path):
    texts = []
    for el in ET.parse(path).iter():
        if el.tag.endswith("text"):
            texts.append("".join(el.itertext()).strip())
    return texts


def _report_dimensions(report):
    """label → value text of the report's dimension table ('| meaning (label) | 123.4 mm |')."""
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| [^|]*\((\w+)\) \| ([0-9.]+ mm) \|$", report, re.M)}


def test_sample_end_to_end(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["design", SAMPLE, "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "mass flow:" in stdout and "wrote" in stdout
    files = {k: out / name for k, name in OUTPUT_FILES.items()}
    assert all(f.stat().st_size > 0 for f in files.values())
    assert sorted(os.listdir(out)) == sorted(OUTPUT_FILES.values())  # no temporary files left
    assert files["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(files["json"].read_text())
    assert data["status"] == 0 and data["recommended_order"] == 1
    assert data["mass_flow"]["source"] == "hoppercas.tasks.massflow"
    report = files["report"].read_text()
    for heading in ("Mass flow of the bare hopper", "Insert size", "Stagnant zone", "Wall stresses",
                    "Assumptions and method"):
        assert heading in report
    assert "Expansion-error estimate of W/R: " in report and "not available" not in report
    assert data["expansion_verdict"] in ("converging", "not converging", "undefined")

    # the drawing's dimensions are the report's numbers: read both files back
    in_report = _report_dimensions(report)
    in_svg = {t.split(" = ")[0]: t.split(" = ")[1] for t in _svg_texts(files["svg"]) if re.fullmatch(
        r"[\w]+ = [0-9.]+ mm", t)}
    assert set(in_report) == {"D_out", "D_top", "H", "2R", "W", "h_edge", "h_apex", "h_wall"}
    assert in_svg == in_report
    assert data["drawing_dimensions"] == {k: f"{k} = {v}" for k, v in in_report.items()}
    c = check_design(load_design(SAMPLE))
    for k, v in dimensions(c).items():
        assert in_report[k] == mm(v)
        assert float(in_report[k].split()[0]) == pytest.approx(v * 1000, abs=0.05 + 1e-9 * v * 1000)


def test_json_on_stdout(capsys):
    args = ["design", "--delta", "40", "--wall-friction", "20", "--density", "800", "--half-angle", "30",
            "--outlet-diameter", "0.2", "--height", "1.5", "--insert-height", "0.3", "--json"]
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["inserts"]["order1"]["bottom_height_m"] == pytest.approx(0.3, rel=RTOL)
    assert data["design"]["hopper"]["outlet_diameter"] == 0.2


def test_flags_override_the_file_and_replace_its_alternative(capsys):
    assert main(["design", SAMPLE, "--a", "0.3", "--json"]) == 0  # the file's insert.height gives way
    data = json.loads(capsys.readouterr().out)
    assert data["paper"]["a_m"] == 0.3 and "height" not in data["design"]["insert"]
    assert main(["design", SAMPLE, "--a", "0.3", "--insert-height", "0.4"]) == 2
    assert "placement is given twice" in capsys.readouterr().err


BAD_FILES = {
    "missing field": ("[material]\ndelta = 40\ndensity = 800\n[hopper]\nhalf_angle = 30\noutlet_diameter = 0.3\n"
                      "height = 2\n[insert]\nheight = 0.5\n", "material.wall_friction (deg; flag --wall-friction) "
                                                              "is required"),
    "unit in the key": ("[material]\ndelta = 40\nwall_friction = 20\ndensity = 800\n[hopper]\nhalf_angle = 30\n"
                        "outlet_diameter_mm = 300\nheight = 2\n[insert]\nheight = 0.5\n",
                        "unknown key hopper.outlet_diameter_mm"),
    "unit in the value": ("[material]\ndelta = 40\nwall_friction = 20\ndensity = 800\n[hopper]\nhalf_angle = 30\n"
                          "outlet_diameter = \"300 mm\"\nheight = 2\n[insert]\nheight = 0.5\n",
                          "hopper.outlet_diameter must be a number in m"),
    "unknown key": ("[material]\ndelta = 40\nwall_friction = 20\ndensity = 800\ncohesion = 1\n[hopper]\n"
                    "half_angle = 30\noutlet_diameter = 0.3\nheight = 2\n[insert]\nheight = 0.5\n",
                    "unknown key material.cohesion"),
    "negative length": ("[material]\ndelta = 40\nwall_friction = 20\ndensity = 800\n[hopper]\nhalf_angle = 30\n"
                        "outlet_diameter = 0.3\nheight = -2\n[insert]\nheight = 0.5\n",
                        "hopper.height must be > 0 m, got -2 m"),
    "wall friction above delta": ("[material]\ndelta = 40\nwall_friction = 42\ndensity = 800\n[hopper]\n"
                                  "half_angle = 30\noutlet_diameter = 0.3\nheight = 2\n[insert]\nheight = 0.5\n",
                                  "material.wall_friction must lie in [0, 40] deg"),
    "not TOML": ("[material\ndelta = 40\n", "not a valid TOML file"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_design_files_exit_2_with_one_line(tmp_path, capsys, case):
    text, needle = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["design", str(path), "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith("hoppercas: invalid input: ") and needle in lines[0], lines[0]
    assert not (tmp_path / "out").exists()  # nothing written for an invalid design


def test_missing_file_and_bad_output_directory_exit_2_before_any_work(tmp_path, capsys, monkeypatch):
    assert main(["design", str(tmp_path / "none.toml")]) == 2
    assert "cannot read the design file" in capsys.readouterr().err
    monkeypatch.setattr(design_check, "check_design", lambda design, **kw: pytest.fail("work started"))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["design", SAMPLE, "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert "--out must be a directory" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ValueError, match="is a directory"):
        (tmp_path / "o").mkdir()
        (tmp_path / "o" / OUTPUT_FILES["png"]).mkdir()
        output_paths(tmp_path / "o")


def test_insert_below_the_outlet_is_rejected(capsys):
    assert main(["design", SAMPLE, "--a", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "the insert does not fit" in err and "below the outlet" in err and len(err.strip().splitlines()) == 1


def test_report_writes_atomically_over_old_files(tmp_path, sample_check):
    paths = output_paths(tmp_path)
    for p in paths.values():
        with open(p, "w") as fh:
            fh.write("old")
    write_outputs(sample_check, paths)
    assert sorted(os.listdir(tmp_path)) == sorted(OUTPUT_FILES.values())
    assert open(paths["report"]).read() == markdown_report(sample_check)


def test_design_dataclasses_are_frozen():
    d = _design()
    with pytest.raises(AttributeError):
        d.hopper.height = 3.0  # type: ignore[misc]
    assert isinstance(d.material, DesignMaterial) and isinstance(d.hopper, DesignHopper)
    assert isinstance(d.insert, InsertPlacement)


def test_a_stagnant_zone_is_reported_and_warned_about():
    c = check_design(_design(material__wall_friction=36))
    assert c.stagnant.success and c.stagnant.has_stagnant_zone
    assert c.stagnant.theta_star_deg < 30
    assert any("stagnant zone is predicted" in w for w in c.warnings)
    assert "**Yes**" in markdown_report(c)


@pytest.mark.slow
def test_undefined_corrected_size_gives_order_0_exit_3_and_a_report(tmp_path, capsys):
    """δ = 45°, Φ = 21.8° (μ = 0.4), θW = 40°: the corrected curves break down (docs/sizing.md)."""
    args = ["design", "--delta", "45", "--wall-friction", "21.8", "--density", "800", "--half-angle", "40",
            "--outlet-diameter", "0.3", "--height", "2", "--a", "0.45", "--out", str(tmp_path)]
    assert main(args) == 3
    captured = capsys.readouterr()
    # (the NLP's own CasADi warnings may precede it on stderr: a solver failure, not an input error)
    ours = [line for line in captured.err.splitlines() if line.startswith("hoppercas:")]
    assert len(ours) == 1 and "corrected insert size is undefined" in ours[0] and "Traceback" not in captured.err
    data = json.loads((tmp_path / OUTPUT_FILES["json"]).read_text())
    assert data["status"] == Status.BREAKDOWN and data["recommended_order"] == 0 and data["inserts"]["order1"] is None
    report = (tmp_path / OUTPUT_FILES["report"]).read_text()
    assert "without correction (order 0)" in report and "| undefined |" in report
    assert any("not compressive" in w or "first-order stress term" in w for w in data["warnings"])


def test_sample_numbers_as_documented(sample_check):
    """The numbers docs/designer.md quotes for examples/design_sample.toml (to their printed digits)."""
    c = sample_check
    one, zero = c.inserts[1], c.inserts[0]
    documented = {
        (one.base_diameter, 0.5082), (one.gap, 0.1846), (one.bottom_height, 0.5000), (one.apex_height, 0.9401),
        (one.wall_point_height, 0.5792), (zero.base_diameter, 0.4657), (zero.gap, 0.2271),
        (zero.bottom_height, 0.5368), (c.problem.a, 0.3464), (c.problem.o_height, 0.3401),
    }
    for value, doc in documented:
        assert value == pytest.approx(doc, abs=0.6e-4)
    assert c.mass_flow.theta_max_deg == pytest.approx(27.15, abs=0.006)
    ins = [w for w in c.wall_stresses if w.wall == "insert"]
    hop = [w for w in c.wall_stresses if w.wall == "hopper"]
    assert ins[0].normal_kPa == pytest.approx(1.355, abs=6e-4) and ins[0].shear_kPa == pytest.approx(0.4933, abs=6e-5)
    assert hop[-1].normal_kPa == pytest.approx(7.209, abs=6e-4) and hop[-1].shear_kPa == pytest.approx(2.624, abs=6e-4)
    assert c.stagnant.has_stagnant_zone is False


def test_command_line_only_names_the_missing_flag(capsys):
    assert main(["design"]) == 2
    assert "give a TOML design file or the design's flags" in capsys.readouterr().err
    assert main(["design", "--delta", "40", "--density", "800"]) == 2
    assert "material.wall_friction (deg; flag --wall-friction) is required" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["bogus", None, 3, "FAST"])
def test_check_design_refuses_an_unknown_method_before_any_work(method, monkeypatch):
    monkeypatch.setattr(design_check, "mass_flow_check", lambda design: pytest.fail("work started"))
    with pytest.raises(ValueError, match="^method must be one of auto, fast, nlp, shooting, fast-only"):
        check_design(load_design(SAMPLE), method=method)


def test_check_design_sizes_by_the_given_method():
    check = check_design(load_design(SAMPLE), method="shooting")
    assert check.status == Status.OK and check.sizing.answered_by == "shooting"
    assert check.insert.base_diameter == pytest.approx(0.5082, rel=1e-3)
