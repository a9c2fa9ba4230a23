"""Sweeps: continuation results equal independent solves; existence limits; executors; output files."""

import csv
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from hoppercas.status import Status
from hoppercas import Hopper, Material
from hoppercas.cli import main
from hoppercas.tasks.sizing import size_insert
from hoppercas.tasks.sweep import sweep

from executors import InlineExecutor

BASE = {"delta": 40.0, "half_angle": 35.0}
MUS = np.linspace(0.0, 0.35, 8)


@pytest.fixture(scope="module")
def size_sweep():
    return sweep("size", "mu", MUS, BASE)


def test_continuation_gives_the_independent_answers(size_sweep):
    assert all(p.success for p in size_sweep.points)
    for mu, wr in zip(MUS[::3], size_sweep.column("W_over_R_order1")[::3]):
        ref = size_insert(Material(40, mu=float(mu)), Hopper(35), method="shooting")
        assert wr == pytest.approx(ref.W_over_R_order1, abs=1e-8)
    assert np.all(np.diff(size_sweep.column("W_over_R_order1")) < 0)  # Fig. 4.8: W/R falls with mu


def test_existence_limit_is_located():
    res = sweep("stagnant", "wall_friction", [36.0, 38.0, 40.0], {"delta": 40.0, "half_angle": 30.0},
                method="shooting")
    assert [p.status for p in res.points] == [0, 0, 2]
    (limit,) = res.limits
    assert 39.8 <= limit["last_solved"] < limit["first_failed"] == 40.0
    assert "stress singularity" in limit["message"]


def test_process_pool_matches_sequential(size_sweep):
    with ProcessPoolExecutor(max_workers=2) as ex:
        par = sweep("size", "mu", MUS, BASE, executor=ex, workers=2)
    np.testing.assert_allclose(par.column("W_over_R_order1"), size_sweep.column("W_over_R_order1"), atol=1e-10)
    assert [p.value for p in par.points] == list(MUS)


def test_invalid_points_are_reported_not_raised():
    res = sweep("size", "mu", [0.2, 1.5], BASE, method="shooting")
    assert res.points[0].success and res.points[1].status == Status.INVALID_INPUT
    assert "mu must lie in" in res.points[1].message


def test_outputs(tmp_path, size_sweep):
    size_sweep.to_csv(tmp_path / "s.csv")
    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    assert len(rows) == len(MUS) and float(rows[2]["W_over_R_order1"]) == pytest.approx(
        size_sweep.points[2].outputs["W_over_R_order1"])
    data = json.loads(size_sweep.to_json(tmp_path / "s.json"))
    assert data["parameter"] == "mu" and len(data["points"]) == len(MUS)
    first = data["points"][0]
    assert first["status"] == 0 and first["status_name"] == "OK" and first["answered_by"]


def test_bad_arguments():
    with pytest.raises(ValueError, match="task must be one of"):
        sweep("plot", "mu", [0.1], BASE)
    with pytest.raises(ValueError, match="parameter must be one of"):
        sweep("size", "rho", [0.1], BASE)
    with pytest.raises(ValueError, match="values must be"):
        sweep("size", "mu", [], BASE)
    with pytest.raises(ValueError, match="unknown keys"):
        sweep("size", "mu", [0.1], {**BASE, "gravity": 9.81})
    with pytest.raises(ValueError, match="workers must be"):
        sweep("size", "mu", [0.1], BASE, workers=0)
    with pytest.raises(ValueError, match="delta must lie in"):
        sweep("size", "mu", [0.1], {"delta": 100.0, "half_angle": 30.0})


def test_cli_sweep(tmp_path, capsys):
    out, png = tmp_path / "r.csv", tmp_path / "r.png"
    code = main(["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--steps", "4",
                 "--delta", "40", "--half-angle", "35", "--out", str(out), "--plot", str(png)])
    assert code == 0 and out.exists() and png.stat().st_size > 1000
    assert "W_over_R_order1" in capsys.readouterr().out
    assert main(["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3",
                 "--delta", "40"]) == 2
    assert "--half-angle is required" in capsys.readouterr().err


def test_chunk_count_is_explicit(size_sweep):
    ex = InlineExecutor()
    res = sweep("size", "mu", MUS, BASE, executor=ex, workers=3)
    assert len(ex.calls) == 3  # chunks from workers=, never from a private attribute of the executor
    np.testing.assert_allclose(res.column("W_over_R_order1"), size_sweep.column("W_over_R_order1"), rtol=1e-9)
    ex = InlineExecutor()
    sweep("size", "mu", MUS, BASE, executor=ex, chunk_size=2)
    assert len(ex.calls) == 4
    with pytest.raises(ValueError, match="give workers="):
        sweep("size", "mu", MUS, BASE, executor=InlineExecutor())


def test_progress_is_tqdm_on_stderr(capsys):
    sweep("stagnant", "wall_friction", [20.0, 30.0], {"delta": 40.0, "half_angle": 30.0}, method="shooting",
          progress=True)
    err = capsys.readouterr().err  # (CasADi may print its own build notes there)
    assert "sweep stagnant" not in err and "\r" not in err  # not a terminal: no bar, no carriage returns
    sweep("stagnant", "wall_friction", [20.0, 30.0], {"delta": 40.0, "half_angle": 30.0}, method="shooting",
          progress="always")
    err = capsys.readouterr().err
    assert "sweep stagnant" in err and "2/2" in err


def test_cli_sweep_creates_missing_output_folders_and_says_so(tmp_path, capsys):
    out = tmp_path / "nowhere" / "deeper" / "r.csv"
    code = main(["sweep", "--task", "size", "--param", "mu", "--from", "0", "--to", "0.3", "--steps", "2",
                 "--delta", "40", "--half-angle", "35", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0 and out.exists()
    assert f"created directory {tmp_path / 'nowhere'}" in err
