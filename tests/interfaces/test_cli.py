"""The command-line contract: output, JSON keys, exit codes."""

import json
import subprocess
import sys

import pytest

from hoppercas.cli import main

ARGS = ["solve", "--delta", "40", "--wall-friction", "23", "--half-angle", "35"]
FIELD_KEYS = {"theta_deg", "sigma0", "psi0_deg", "w", "z", "sigma1", "v_r0", "v_r1", "v_theta1"}
JSON_KEYS = FIELD_KEYS | {"bc_residuals", "status", "method", "ipopt_status", "iterations", "solve_time_s"}


def test_solve_json(capsys):
    assert main(ARGS + ["--json", "--points", "11"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert JSON_KEYS <= set(out)
    assert len(out["theta_deg"]) == 11 and out["theta_deg"][0] == -35 and out["theta_deg"][-1] == 35
    assert all(len(out[k]) == 11 for k in FIELD_KEYS)
    assert out["status"] == 0 and out["method"] == "nlp"
    assert set(out["ipopt_status"].values()) == {"Solve_Succeeded"}
    assert out["solve_time_s"] > 0 and out["iterations"]["order1"] >= 1
    assert max(abs(v) for res in out["bc_residuals"].values() for v in res) <= 1e-9


def test_nlp_and_shooting_agree_through_the_cli(capsys):
    assert main(ARGS + ["--json", "--method", "shooting"]) == 0
    shoot = json.loads(capsys.readouterr().out)
    assert main(ARGS + ["--json", "--method", "nlp"]) == 0
    nlp = json.loads(capsys.readouterr().out)
    assert shoot["method"] == "shooting" and shoot["ipopt_status"] is None
    for key in FIELD_KEYS:
        tol = 1e-8 * (180 / 3.141592653589793 if key == "psi0_deg" else 1)  # 1e-8 rad in degrees
        assert max(abs(a - b) for a, b in zip(shoot[key], nlp[key])) <= tol, key


def test_solve_table_default_points(capsys):
    assert main(ARGS) == 0
    lines = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(lines) if "theta_deg" in line)
    assert len(lines[header + 1: header + 42]) == 41


def test_mu_instead_of_angle(capsys):
    assert main(["solve", "--delta", "30", "--mu", "0.2", "--half-angle", "40", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == 0


@pytest.mark.parametrize("extra,needle", [
    (["--delta", "40", "--wall-friction", "45", "--half-angle", "35"], "wall_friction must lie in [0, 40]"),
    (["--delta", "40", "--wall-friction", "20", "--mu", "0.3", "--half-angle", "35"], "not both"),
    (["--delta", "nan", "--wall-friction", "20", "--half-angle", "35"], "delta must be finite"),
    (["--delta", "40", "--wall-friction", "20", "--half-angle", "95"], "half_angle must lie in"),
    (["--delta", "40", "--wall-friction", "20", "--half-angle", "35", "--points", "1"], "points"),
    (["--delta", "abc", "--wall-friction", "20", "--half-angle", "35"], "invalid float"),
])
def test_bad_input_exit_2(capsys, extra, needle):
    with pytest.raises(SystemExit) if "abc" in extra else _no_raise():
        code = main(["solve"] + extra)
        assert code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_no_solution_exit_3(capsys):
    assert main(["solve", "--delta", "5", "--wall-friction", "2", "--half-angle", "30", "--json"]) == 3
    captured = capsys.readouterr()
    assert "no order-0 solution" in captured.err
    assert json.loads(captured.out)["status"] == 2


def test_python_dash_m_and_console_script_exit_codes():
    bad = subprocess.run([sys.executable, "-m", "hoppercas", "solve", "--delta", "40", "--wall-friction", "41",
                          "--half-angle", "30"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "wall_friction" in bad.stderr


SIZE = ["size", "--delta", "40", "--wall-friction", "23", "--half-angle", "35"]
SIZE_KEYS = {f"{k}_order{o}" for k in ("r_star", "W_over_R", "R", "W", "r_wall") for o in (0, 1)} | {
    "status", "method", "characteristics", "solve_time_s"}


@pytest.mark.parametrize("method", ["nlp", "shooting"])
def test_size_json(capsys, method):
    assert main(SIZE + ["--json", "--method", method]) == 0
    out = json.loads(capsys.readouterr().out)
    assert SIZE_KEYS <= set(out)
    assert out["method"] == method and out["characteristics"] == "stress" and out["status"] == 0
    assert out["W_over_R_order1"] < out["W_over_R_order0"]


def test_size_table(capsys):
    assert main(SIZE) == 0  # the default order is 1, as in Python; the verdict on order 1 is printed
    text = capsys.readouterr().out
    assert "without correction" in text and "with correction" in text and "W/R" in text
    assert not [line for line in text.splitlines() if line.startswith("order 2")]
    assert "verdict: order 1 not to be trusted (half angle >= 35 deg" in text
    assert main(SIZE + ["--order", "2"]) == 0
    text = capsys.readouterr().out
    assert "order 2" in text and "expansion error of the corrected W/R" in text
    # the printed verdict never claims more than docs/expansion.md's study: at 35 deg order 1 is not trusted
    assert "verdict: order 1 not to be trusted (half angle >= 35 deg" in text
    assert "series of orders 0..2 (by fast): converging on one ratio of corrections (weak evidence" in text
    # no solution (Phi = delta): the series is undefined, without the hint about a firmer verdict
    assert main(["size", "--delta", "40", "--wall-friction", "40", "--half-angle", "35", "--order", "2"]) == 3
    text = capsys.readouterr().out
    assert "series of orders 0..2 (by shooting): undefined" in text and "weak evidence" not in text


@pytest.mark.parametrize("half_angle, trust", [(15, "trusted to a few per cent"), (30, "marginal"),
                                               (40, "not to be trusted"), (5, "extrapolated")])
def test_printed_verdict_follows_the_study(half_angle, trust):
    from hoppercas.cli import order1_trust

    assert trust in order1_trust(half_angle) and "converging" not in order1_trust(half_angle)


def test_stagnant_without_a_zone_prints_no_theta_star(capsys):
    assert main(["stagnant", "--delta", "40", "--wall-friction", "20", "--half-angle", "30"]) == 0
    text = capsys.readouterr().out
    assert "stagnant zone: none" in text and "theta*" not in text.splitlines()[-1]


def test_size_json_answers_by_auto_with_the_expansion(capsys):
    """Auto answers, with its trail; by default orders 0 and 1, as size_insert; with --order 2 W/R of
    orders 0..2 with the error bar, orders 0 and 1 of the list the answer's own."""
    from hoppercas import Hopper, Material, size_insert

    assert main(SIZE + ["--json"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert len(default["orders"]) == 2 and "expansion_error_W_over_R" not in default
    assert [o["W_over_R"] for o in default["orders"]] == [default["W_over_R_order0"], default["W_over_R_order1"]]
    assert main(SIZE + ["--order", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == 0 and out["answered_by"] == out["attempts"][-1]["method"] and out["attempts"]
    assert len(out["W_over_R_by_order"]) == 3 and out["W_over_R_by_order"][:2] == [out["W_over_R_order0"],
                                                                                   out["W_over_R_order1"]]
    assert out["expansion_verdict"] in ("converging", "not converging", "undefined")
    ref = size_insert(Material(40, wall_friction=23), Hopper(35), method="shooting", order=2)
    assert out["W_over_R_by_order"][2] == pytest.approx(ref.W_over_R_by_order[2], rel=1e-8)
    assert out["expansion_error_W_over_R"] == pytest.approx(
        abs(out["W_over_R_by_order"][2] - out["W_over_R_by_order"][1]), rel=1e-6)
    assert main(SIZE + ["--json", "--order", "1"]) == 0
    assert "W_over_R_by_order" not in json.loads(capsys.readouterr().out)


def test_size_exit_codes(capsys):
    assert main(["size", "--delta", "40", "--wall-friction", "50", "--half-angle", "35"]) == 2
    assert "wall_friction" in capsys.readouterr().err
    # the corrected criterion is undefined here: exit 3, reason on stderr, order 0 still printed
    assert main(["size", "--delta", "45", "--mu", "0.4", "--half-angle", "40", "--method", "shooting",
                 "--json"]) == 3
    captured = capsys.readouterr()
    assert "admissible range" in captured.err
    out = json.loads(captured.out)
    assert out["W_over_R_order1"] is None and out["W_over_R_order0"] > 0
    assert main(["size", "--delta", "40", "--wall-friction", "35", "--half-angle", "30",
                 "--characteristics", "velocity", "--method", "shooting"]) == 3
    assert "velocity characteristics are undefined" in capsys.readouterr().err


def test_stagnant_json_and_exit_codes(capsys):
    assert main(["stagnant", "--delta", "40", "--wall-friction", "36", "--half-angle", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"theta_star_deg", "has_stagnant_zone", "status"} <= set(out)
    assert out["has_stagnant_zone"] is True and 0 < out["theta_star_deg"] < 30
    assert main(["stagnant", "--delta", "40", "--wall-friction", "20", "--half-angle", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["has_stagnant_zone"] is False and out["theta_star_deg"] == 30
    assert main(["stagnant", "--delta", "30", "--wall-friction", "30", "--half-angle", "30"]) == 3
    assert "stress singularity" in capsys.readouterr().err
    assert main(["stagnant", "--delta", "30", "--wall-friction", "31", "--half-angle", "30"]) == 2


BAD_INPUTS = [
    (["sweep", "--task", "size", "--param", "mu", "--from", "nan", "--to", "0.3", "--delta", "40",
      "--half-angle", "30"], "--from"),
    (["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--steps", "10000000",
      "--delta", "40", "--half-angle", "30"], "--steps"),
    (["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.9", "--delta", "40",
      "--half-angle", "30"], "--to"),
    (["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--delta", "40",
      "--half-angle", "30", "--plot", "/proc/f.png"], "--plot"),
    (["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--delta", "40",
      "--half-angle", "30", "--out", "OUT/a.csv", "--plot", "OUT/fig.xyz"], "--plot"),
    (["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--delta", "40",
      "--half-angle", "30", "--out", "/proc/missing/x.csv"], "--out"),
    (["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--delta", "40",
      "--half-angle", "30", "--out", "OUT/file.txt/x.csv"], "--out"),
    (["atlas", "--task", "size", "--grid", "half_angle=20:30:2", "--delta", "40", "--wall-friction", "10",
      "--out", "/proc/missing/a.csv"], "--out"),
    (["atlas", "--task", "size", "--grid", "half_angle=20:30:2", "--delta", "40", "--wall-friction", "10",
      "--out", "OUT/a.csv", "--plot", "OUT/file.txt"], "--plot"),
    (["massflow", "--chart", "/proc/missing/c.png"], "--chart"),
    (["size", "--delta", "40", "--wall-friction", "23", "--half-angle", "35", "--a", "1e300"], "a must lie in"),
    (["size", "--delta", "40", "--wall-friction", "23", "--half-angle", "1e-9"], "half_angle must lie in [1, 89]"),
    (["solve", "--delta", "40", "--wall-friction", "23", "--half-angle", "30", "--a", "1e-9"], "a must lie in"),
    (["sweep", "--task", "size", "--param", "a", "--from", "1", "--to", "1e300", "--delta", "40",
      "--wall-friction", "23", "--half-angle", "30"], "--to"),
    (["design", "--delta", "40", "--wall-friction", "20", "--density", "800", "--half-angle", "30",
      "--outlet-diameter", "0.3", "--height", "2", "--insert-height", "0.5", "--out", "/proc/missing"], "--out"),
    (["bench", "--plot", "/proc/x.png"], "--plot"),
    (["bench", "--repeats", "0"], "--repeats"),
    (["export", "--out", "OUT/file.txt"], "--out"),
    (["solve", "--delta", "40", "--wall-friction", "20", "--half-angle", "30", "--points", "10000000"], "--points"),
    (["solve", "--delta", "inf", "--wall-friction", "20", "--half-angle", "30"], "delta"),
    (["size", "--delta", "40", "--wall-friction", "20", "--half-angle", "30", "--order", "9"], "order"),
    (["size", "--delta", "40", "--wall-friction", "20", "--mu", "0.3", "--half-angle", "30"], "mu"),
    (["massflow", "--delta", "40", "--wall-friction", "20", "--chart", "/proc/c.png"], "--chart"),
    (["sweep", "--task", "solve", "--param", "mu", "--from", "0", "--to", "0.3", "--delta", "40",
      "--half-angle", "30", "--method", "fast", "--out", "OUT/new/x.csv"], "method 'fast'"),
    (["atlas", "--task", "stagnant", "--grid", "half_angle=20:30:2", "--delta", "40", "--wall-friction", "10",
      "--method", "fast-only", "--out", "OUT/new/a.csv"], "method 'fast-only'"),
]


@pytest.mark.parametrize("argv, names", BAD_INPUTS, ids=[" ".join(a[:2]) + f" {n}" for a, n in BAD_INPUTS])
def test_bad_input_is_one_line_before_any_work(argv, names, tmp_path, capsys):
    """Exit 2, one line naming the option, no traceback, and nothing written (checked before any solve)."""
    (tmp_path / "file.txt").write_text("x")
    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    ours = [line for line in err if line.startswith("hoppercas:")]
    assert len(ours) == 1 and names in ours[0] and "Traceback" not in "\n".join(err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("call", [
    lambda: __import__("hoppercas").size_insert(None, __import__("hoppercas").Hopper(30)),
    lambda: __import__("hoppercas").size_insert(__import__("hoppercas").Material(40, mu=0.2),
                                                __import__("hoppercas").Hopper(30), order=True),
    lambda: __import__("hoppercas").solve(__import__("hoppercas").Material(40, mu=0.2), "30"),
    lambda: __import__("hoppercas").solve(__import__("hoppercas").Material(40, mu=0.2),
                                          __import__("hoppercas").Hopper(30), "stress"),
    lambda: __import__("hoppercas").stagnant_zone(__import__("hoppercas").Material(40, mu=0.2), None),
    lambda: __import__("hoppercas").Hopper(30, a=complex(1, 1)),
    lambda: __import__("hoppercas").IpoptNLP(max_wall_time_s=float("nan")),
    lambda: __import__("hoppercas").Shooting(rtol=True),
])
def test_public_functions_refuse_bad_types_with_a_value_error(call):
    with pytest.raises(ValueError):
        call()


def test_cache_directory_honours_xdg_cache_home(tmp_path, monkeypatch):
    """$HOPPERCAS_CACHE_DIR, then $XDG_CACHE_HOME/hoppercas, then ~/.cache/hoppercas."""
    from hoppercas.codegen.cache import cache_directory

    monkeypatch.delenv("HOPPERCAS_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_directory() == str(tmp_path / "xdg" / "hoppercas")
    monkeypatch.setenv("HOPPERCAS_CACHE_DIR", str(tmp_path / "own"))
    assert cache_directory() == str(tmp_path / "own")
    monkeypatch.delenv("HOPPERCAS_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/path")  # not absolute: ignored, as the XDG spec says
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_directory() == str(tmp_path / "home" / ".cache" / "hoppercas")


def test_missing_output_folders_are_created_and_said(tmp_path, capsys):
    """One rule on every command: a missing output folder is created, and a line on stderr says so."""
    chart = tmp_path / "a" / "b" / "chart.png"
    from hoppercas.files import check_output_path, make_directories

    assert check_output_path(chart, (".png",), "--chart") == str(chart)
    assert not (tmp_path / "a").exists()  # checking creates nothing
    assert make_directories(chart.parent) == str(tmp_path / "a")
    assert make_directories(chart.parent) is None
    code = main(["export", "--out", str(tmp_path / "x" / "y"), "--what", "rhs"])
    assert code == 0 and (tmp_path / "x" / "y").is_dir()
    assert f"hoppercas: created directory {tmp_path / 'x'}" in capsys.readouterr().err


def test_ctrl_c_is_one_line_and_exit_130(monkeypatch, capsys):
    import hoppercas.tasks.sizing as sizing
    import hoppercas.tasks.sweep as sweep_module

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_module, "sweep", interrupt)
    assert main(["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--delta", "40",
                 "--half-angle", "30"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted" in err[0]
    monkeypatch.setattr(sizing, "size_insert", interrupt)
    assert main(["size", "--delta", "40", "--wall-friction", "23", "--half-angle", "35"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["hoppercas: interrupted (size)"]


def test_method_is_offered_only_where_it_applies(capsys):
    """--method has one meaning; a command without the fast path does not offer it."""
    for command in ("solve", "stagnant"):
        with pytest.raises(SystemExit) as stop:
            main([command, "--delta", "40", "--wall-friction", "20", "--half-angle", "30", "--method", "fast"])
        assert stop.value.code == 2 and "invalid choice: 'fast'" in capsys.readouterr().err
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "fast: the fast path" not in text and "exists for sizing only" in text


def test_sweep_table_prints_no_theta_star_without_a_zone(capsys):
    assert main(["sweep", "--task", "stagnant", "--param", "wall_friction", "--from", "30", "--to", "38", "--steps",
                 "2", "--delta", "40", "--half-angle", "30"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:4]
    assert rows[0].split()[2] == "none" and float(rows[1].split()[2]) < 30


DESIGN = ["--delta", "40", "--wall-friction", "23", "--half-angle", "35"]
JSON_COMMANDS = {
    "size": ["size", *DESIGN, "--method", "fast", "--order", "1"],
    "solve": ["solve", *DESIGN, "--points", "5"],
    "stagnant": ["stagnant", *DESIGN],
    "massflow": ["massflow", "--delta", "40", "--wall-friction", "23", "--half-angle", "35"],
    "design": ["design", "--delta", "40", "--wall-friction", "20", "--density", "800", "--half-angle", "30",
               "--outlet-diameter", "0.3", "--height", "2", "--insert-height", "0.5", "--method", "fast"],
    "full": ["full", *DESIGN, "--N", "8", "--tops", "series1,jenike", "--no-exponents"],
}


@pytest.mark.parametrize("command", sorted(JSON_COMMANDS))
def test_every_json_output_carries_the_status_keys(command, capsys):
    """status, status_name, answered_by and attempts on every command's --json, with their types."""
    code = main(JSON_COMMANDS[command] + ["--json"])
    out = json.loads(capsys.readouterr().out)
    assert {"status", "status_name", "answered_by", "attempts"} <= set(out), sorted(out)
    assert code == 0 and out["status"] == 0 and out["status_name"] == "OK"
    assert isinstance(out["answered_by"], str) and out["answered_by"]
    assert isinstance(out["attempts"], list) and out["attempts"]


def test_design_method_is_the_sizing_method(capsys):
    """design --method has size's choices and meaning: it is the insert sizing's method."""
    assert main(JSON_COMMANDS["design"][:-2] + ["--method", "shooting", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["answered_by"] == "shooting" and out["sizing"]["method"] == "shooting"
    with pytest.raises(SystemExit) as stop:
        main(["design", "--method", "bogus"])
    assert stop.value.code == 2 and "invalid choice: 'bogus'" in capsys.readouterr().err


def test_method_choices_agree_with_what_each_command_accepts(capsys):
    """Each command's --method offers what its task accepts, and its help names every choice it offers."""
    from hoppercas.ladder import METHODS
    from hoppercas.tasks.massflow import METHODS as MASSFLOW_METHODS

    offered = {"size": METHODS, "design": METHODS, "sweep": METHODS, "atlas": METHODS,
               "solve": ("auto", "nlp", "shooting"), "stagnant": ("auto", "nlp", "shooting"),
               "massflow": MASSFLOW_METHODS}
    for command, methods in offered.items():
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "--method {" + ",".join(methods) + "}" in text, command
        for method in methods:
            assert f"{method}:" in text or f"{method} (default)" in text, (command, method)
    for command in ("bench", "export", "build", "full"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert "--method" not in capsys.readouterr().out, command


def test_bench_report_flags_are_checked_before_the_run(capsys):
    """--note belongs to --markdown; an unwritable --markdown path is refused before any measurement."""
    from hoppercas.cli import main

    assert main(["bench", "--note", "x"]) == 2
    assert main(["bench", "--markdown", "/proc/missing/bench.md"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--note" in err[0] and "--markdown" in err[1]
