"""Every example script runs headless and writes its PNG."""

import os
import pathlib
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


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_example_writes_png(tmp_path, script):
    out = tmp_path / (script[:-3] + ".png")
    env = {**os.environ, "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(EXAMPLES.parent), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), str(out)], capture_output=True, text=True,
                          env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.exists() and out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
