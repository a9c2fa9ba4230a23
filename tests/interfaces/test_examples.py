"""Every example script runs headless and writes its PNG."""

import os
import pathlib
import runpy
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[2] / "examples"
# Scripts that print a table instead of drawing a figure (run by hand; docs/nlp.md, docs/hard_cases.md,
# docs/ladder.md).
NOT_FIGURES = {"nlp_settings_study.py", "hard_case_table.py", "fast_shooting_error_study.py",
               "fast_path_distribution.py", "order2_cost.py", "rung_table.py",
               "method_agreement.py", "compile_flags.py"}
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py") if p.name not in NOT_FIGURES)


def test_every_example_is_covered():
    assert {"fig3_1_psi_w.py", "fig4_1_stress.py", "fig4_2_velocity.py", "fig4_3_streamlines.py",
            "fig4_4_stagnant.py", "fig4_5_characteristics.py", "fig4_6_geometry.py", "fig4_7_wr_half_angle.py",
            "fig4_8_wr_mu.py", "design_min_insert.py", "design_flattest_hopper.py"} <= set(SCRIPTS)


#: Arguments after the output path: the expansion study to order 2 (its default, 4, is the docs' table;
#: order 2 runs the same code on fewer stages); the full-field benchmark with 3 calls per row (its default
#: is for the docs' timings, the check here is that it runs).
ARGS = {"expansion_study.py": ["2"], "fullfield_bench.py": ["3"]}
#: Scripts run in a process of their own: the benchmark pins its process to one core.
OWN_PROCESS = {"fullfield_bench.py"}


def _run_here(path, argv, monkeypatch, capsys):
    """Run a script as ``__main__`` in this process (its imports and built Functions shared with the
    other examples): returns its exit code and stderr."""
    monkeypatch.setattr(sys, "argv", [str(path), *argv])
    monkeypatch.setenv("MPLBACKEND", "Agg")
    try:
        runpy.run_path(str(path), run_name="__main__")
        code = 0
    except SystemExit as stop:
        code = stop.code or 0
    finally:
        import matplotlib.pyplot as plt

        plt.close("all")
    return code, capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_example_writes_png(tmp_path, script, monkeypatch, capsys):
    out = tmp_path / (script[:-3] + ".png")
    argv = [str(out), *ARGS.get(script, [])]
    if script in OWN_PROCESS:
        env = {**os.environ, "MPLBACKEND": "Agg",
               "PYTHONPATH": os.pathsep.join([str(EXAMPLES.parent), os.environ.get("PYTHONPATH", "")])}
        proc = subprocess.run([sys.executable, str(EXAMPLES / script), *argv], capture_output=True, text=True,
                              env=env, timeout=900)
        code, err = proc.returncode, proc.stderr
    else:
        code, err = _run_here(EXAMPLES / script, argv, monkeypatch, capsys)
    assert code == 0, err[-2000:]
    assert out.exists() and out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
