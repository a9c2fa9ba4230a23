"""Design atlases: grid layout, statuses, agreement with single solves, files, resume, CLI, dask."""

import csv
import json
import math
import os
import sys

import numpy as np
import pytest

from hoppercas import Hopper, Material
from hoppercas.cli import main
from hoppercas.tasks import atlas as atlas_mod
from hoppercas.tasks import points as points_mod
from hoppercas.tasks.sizing import size_insert
from hoppercas.tasks.atlas import INVALID_INPUT, MissingDependency, atlas, failures, write_atlas

from executors import InlineExecutor

xr = pytest.importorskip("xarray")  # the [atlas] extra is part of [test]: present in CI

# 2 x 3 x 3: wall friction 32 deg exceeds delta = 30 (invalid there, valid at delta = 40)
GRID = {"delta": [30.0, 40.0], "wall_friction": [5.0, 15.0, 32.0], "half_angle": [20.0, 26.0, 32.0]}
FLOAT_VARS = ("W_over_R", "r_star", "R", "W", "r_wall")


@pytest.fixture(scope="module")
def size_atlas():
    return atlas("size", GRID, method="fast")


def _same(a, b, rtol=0.0):
    """Statuses equal and every output equal (NaN where NaN), to rtol."""
    np.testing.assert_array_equal(a["status"].values, b["status"].values)
    for name in FLOAT_VARS:
        np.testing.assert_allclose(a[name].values, b[name].values, rtol=rtol, atol=0)


# ---------------------------------------------------------------------------
# Layout and statuses
# ---------------------------------------------------------------------------

def test_layout(size_atlas):
    ds = size_atlas
    assert list(ds["status"].dims) == ["delta", "wall_friction", "half_angle"]
    assert ds["W_over_R"].dims == ("delta", "wall_friction", "half_angle", "order")
    assert ds["order"].values.tolist() == [0, 1]
    assert all(ds[a].attrs["units"] == "deg" for a in GRID)
    meanings = json.loads(ds["status"].attrs["meanings"])
    assert set(np.unique(ds["status"].values).astype(str)) <= set(meanings)
    assert ds.attrs["task"] == "size" and ds.attrs["continuation_axis"] == "half_angle"


def test_invalid_points_are_a_status_not_an_exception(size_atlas):
    status = size_atlas["status"].sel(delta=30.0, wall_friction=32.0).values
    assert np.all(status == INVALID_INPUT)
    rows = [f for f in failures(size_atlas) if f["status"] == INVALID_INPUT]
    assert len(rows) == 3 and all("wall_friction must lie in [0, 30]" in f["message"] for f in rows)
    with pytest.raises(ValueError, match="no point of the grid is valid"):
        atlas("size", {"wall_friction": [41.0, 45.0]}, base={"delta": 40.0, "half_angle": 30.0})


def test_no_nan_without_a_status(size_atlas):
    ds = size_atlas
    ok = ds["status"].values == 0
    for name in FLOAT_VARS:
        assert np.all(np.isfinite(ds[name].values[ok])), name
    assert ok.sum() >= 12  # the typical designs are answered by the fast path
    assert set(int(i) for i in ds["failure_index"].values) == set(np.flatnonzero(~ok).tolist())


def test_values_equal_independent_solves(size_atlas):
    for delta, phi, theta in ((30.0, 15.0, 26.0), (40.0, 5.0, 32.0)):
        ref = size_insert(Material(delta, wall_friction=phi), Hopper(theta), method="shooting")
        got = size_atlas["W_over_R"].sel(delta=delta, wall_friction=phi, half_angle=theta).values
        # the fast path accepts an estimated W/R error <= 1e-8 (docs/sizing.md)
        assert got[0] == pytest.approx(ref.W_over_R_order0, rel=1e-8)
        assert got[1] == pytest.approx(ref.W_over_R_order1, rel=1e-8)


def test_auto_method_matches_fast_where_fast_answers(size_atlas):
    grid = {"delta": [40.0], "wall_friction": [5.0, 15.0], "half_angle": [20.0, 26.0]}
    ds = atlas("size", grid, method="auto")
    names = json.loads(ds["answered_by"].attrs["names"])
    assert {names[i] for i in ds["answered_by"].values.ravel()} == {"fast"}
    sub = size_atlas.sel(delta=[40.0], wall_friction=[5.0, 15.0], half_angle=[20.0, 26.0])
    np.testing.assert_allclose(ds["W_over_R"].values, sub["W_over_R"].values, rtol=1e-12)


def test_stagnant_and_solve_atlases():
    from hoppercas.methods.shooting import solve_shooting
    from hoppercas.tasks.stagnant import stagnant_zone

    ds = atlas("stagnant", {"wall_friction": [20.0, 36.0], "half_angle": [30.0, 35.0]}, base={"delta": 40.0})
    for phi in (20.0, 36.0):
        ref = stagnant_zone(Material(40, wall_friction=phi), Hopper(35))
        point = ds.sel(wall_friction=phi, half_angle=35.0)
        assert int(point["status"]) == 0
        assert float(point["theta_star_deg"]) == pytest.approx(ref.theta_star_deg, rel=1e-9)
        assert int(point["has_stagnant_zone"]) == int(ref.has_stagnant_zone)
    assert ds["has_stagnant_zone"].sel(wall_friction=36.0).values.tolist() == [1, 1]
    sv = atlas("solve", {"half_angle": [30.0, 35.0]}, base={"delta": 40.0, "wall_friction": 23.0},
               method="shooting")
    ref = solve_shooting(Material(40, wall_friction=23), Hopper(35), "velocity")
    point = sv.sel(half_angle=35.0)
    assert float(point["sigma0_insert"]) == pytest.approx(float(ref.sigma0(-35.0)), rel=1e-10)
    assert float(point["psi0_hopper_deg"]) == pytest.approx(math.degrees(ref.psi0(35.0)), rel=1e-10)
    for ds_ in (ds, sv):
        bad = ds_["status"].values != 0
        for name, var in ds_.data_vars.items():
            if var.dims == ds_["status"].dims and var.dtype.kind == "f" and name != "solve_time_s":
                assert not np.any(np.isnan(var.values) & ~bad), name


def test_stagnant_boundary_is_tan_phi_equals_sin_delta():
    # psi_w = 45 deg <=> tan(Phi_w) = sin(delta) (docs/atlas.md): 32.732 deg at delta = 40; the plot draws this line
    phi_star = math.degrees(math.atan(math.sin(math.radians(40.0))))
    ds = atlas("stagnant", {"wall_friction": [phi_star - 0.1, phi_star + 0.1], "half_angle": [20.0, 35.0]},
               base={"delta": 40.0})
    assert ds["has_stagnant_zone"].values.tolist() == [[0, 0], [1, 1]]
    assert ds["psi_w_deg"].values[0, 0] < 45.0 < ds["psi_w_deg"].values[1, 0]


def test_bad_arguments():
    base = {"delta": 40.0, "half_angle": 30.0}
    cases = [({"rho": [1.0]}, base, {}, "unknown axis"),
             ({"wall_friction": [1.0], "mu": [0.1]}, base, {}, "not both"),
             ({"wall_friction": [10.0, 5.0, 20.0]}, base, {}, "strictly increasing or decreasing"),
             ({"wall_friction": []}, base, {}, "non-empty"),
             ({"wall_friction": [10.0]}, {"delta": 40.0}, {}, "half_angle is required"),
             ({"wall_friction": [10.0]}, {**base, "mu": 0.2}, {}, "both on the grid"),
             ({"wall_friction": [10.0]}, {**base, "gravity": 9.8}, {}, "unknown keys"),
             ({"wall_friction": [10.0]}, base, {"order": 7}, "order must be an integer in"),
             ({"wall_friction": [10.0]}, base, {"method": "quick"}, "method must be"),
             ({"wall_friction": [10.0]}, base, {"axis": "delta"}, "axis must be one of"),
             ({"wall_friction": [10.0]}, base, {"workers": 0}, "workers must be")]
    for grid, b, kw, match in cases:
        with pytest.raises(ValueError, match=match):
            atlas("size", grid, base=b, **kw)
    with pytest.raises(ValueError, match="'fast' exists for task 'size' only"):
        atlas("stagnant", {"wall_friction": [10.0]}, base=base, method="fast")
    with pytest.raises(ValueError, match="more than the maximum"):
        atlas("size", {"delta": np.linspace(30, 40, 1000), "wall_friction": np.linspace(0, 20, 1000),
                       "half_angle": np.linspace(10, 40, 11)})


def test_missing_xarray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(MissingDependency, match=r"pip install hoppercas\[atlas\]") as info:
        atlas("size", {"wall_friction": [10.0]}, base={"delta": 40.0, "half_angle": 30.0})
    assert isinstance(info.value, ImportError)


# ---------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------

def test_netcdf_round_trip(tmp_path, size_atlas):
    path = write_atlas(size_atlas, tmp_path / "a.nc")
    back = xr.open_dataset(path)
    _same(back, size_atlas)
    assert back["status"].attrs["meanings"] == size_atlas["status"].attrs["meanings"]
    assert [str(m) for m in back["failure_message"].values] == list(size_atlas["failure_message"].values)
    assert back["delta"].attrs["units"] == "deg"
    back.close()
    assert os.listdir(tmp_path) == ["a.nc"]  # no temporary file left behind


def test_csv_long_format(tmp_path, size_atlas):
    write_atlas(size_atlas, tmp_path / "a.csv")
    rows = list(csv.DictReader(open(tmp_path / "a.csv")))
    assert len(rows) == 18
    assert list(rows[0])[:4] == ["delta", "wall_friction", "half_angle", "status"]
    row = next(r for r in rows if (r["delta"], r["wall_friction"], r["half_angle"]) == ("40.0", "5.0", "32.0"))
    assert float(row["W_over_R_order1"]) == size_atlas["W_over_R"].sel(delta=40, wall_friction=5, half_angle=32,
                                                                         order=1).item()
    bad = [r for r in rows if int(r["status"]) == INVALID_INPUT]
    assert len(bad) == 3 and all(r["W_over_R_order0"] == "" and "wall_friction" in r["message"] for r in bad)


def test_atomic_write_keeps_the_old_file(tmp_path, size_atlas, monkeypatch):
    path = tmp_path / "a.csv"
    path.write_text("old\n")

    def broken(ds):
        def rows():
            yield {"delta": 1.0}
            raise OSError("disk full")
        return ["delta"], rows()

    monkeypatch.setattr(atlas_mod, "atlas_rows", broken)
    with pytest.raises(OSError, match="disk full"):
        write_atlas(size_atlas, path)
    assert path.read_text() == "old\n" and os.listdir(tmp_path) == ["a.csv"]
    with pytest.raises(ValueError, match="must end in one of"):
        write_atlas(size_atlas, tmp_path / "a.json")


# ---------------------------------------------------------------------------
# Resume
# ---------------------------------------------------------------------------

_SOLVE_POINT = points_mod.solve_point


def _counting(monkeypatch, calls, stop_at=None):
    original = _SOLVE_POINT

    def counted(task, material, hopper, guess, method, order=1):
        if stop_at is not None and len(calls) == stop_at:
            raise KeyboardInterrupt
        calls.append((material.delta, material.wall_friction))
        return original(task, material, hopper, guess, method, order=order)

    monkeypatch.setattr(points_mod, "solve_point", counted)


def test_resume_skips_finished_chunks(tmp_path, monkeypatch, size_atlas):
    parts = tmp_path / "parts"
    first = []
    _counting(monkeypatch, first, stop_at=7)  # lines of 3 points: interrupted in the 2nd point of the 4th line
    with pytest.raises(KeyboardInterrupt):
        atlas("size", GRID, method="fast", resume=parts)
    stored = sorted(n for n in os.listdir(parts) if n.startswith("lines-"))
    assert len(stored) == 3  # lines (30, 5), (30, 15) and the invalid (30, 32), which needs no solve
    done_lines = set(first[:6])
    assert first[6] == (40.0, 5.0) and (40.0, 5.0) not in done_lines
    second = []
    _counting(monkeypatch, second)
    ds = atlas("size", GRID, method="fast", resume=parts)
    assert ds.attrs["lines_resumed"] == 3
    assert not done_lines & set(second)  # no point of a finished line was solved again
    assert (40.0, 5.0) in second  # the interrupted line was
    assert len(second) >= 18 - 6 - 3
    _same(ds, size_atlas)
    with pytest.raises(ValueError, match="holds a different atlas"):
        atlas("size", {**GRID, "half_angle": [20.0, 30.0]}, method="fast", resume=parts)


# ---------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------

def test_progress_bar(capsys):
    grid, base = {"half_angle": [25.0, 30.0]}, {"delta": 40.0, "wall_friction": 10.0}
    atlas("size", grid, base=base, method="fast", progress=True)  # stderr is not a terminal: silent
    err = capsys.readouterr().err
    assert "atlas size" not in err and "\r" not in err
    atlas("size", grid, base=base, method="fast", progress="always")
    err = capsys.readouterr().err
    assert "2/2" in err and "atlas size" in err


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("grid, message", [
    (["delta=30:50"], "expected AXIS=START:STOP:COUNT"),
    (["rho=1:2:3"], "unknown axis"),
    (["delta=30:50:0"], "COUNT must lie in"),
    (["delta=30:50:x"], "COUNT an integer"),
    (["wall_friction=0:10:2", "mu=0:0.1:2"], "given twice"),
    (["delta=30:40:2", "delta=30:40:2"], "given twice"),
    (["delta=30:40:1"], "COUNT 1 needs START == STOP"),
])
def test_cli_grid_errors(grid, message, capsys, tmp_path):
    args = ["atlas", "--task", "size", "--half-angle", "30", "--wall-friction", "10", "--out",
            str(tmp_path / "a.csv")]
    for g in grid:
        args += ["--grid", g]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_cli_checks_the_output_before_any_work(tmp_path, capsys, monkeypatch):
    calls = []
    _counting(monkeypatch, calls)
    # a folder that cannot be created (missing folders elsewhere are created), and a wrong extension
    for out, message in (("/proc/missing/a.nc", "cannot write into"), (tmp_path / "a.txt", "must end in")):
        code = main(["atlas", "--task", "size", "--grid", "half_angle=20:30:2", "--delta", "40",
                     "--wall-friction", "10", "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert main(["atlas", "--task", "size", "--grid", "delta=30:40:2", "--delta", "40", "--half-angle", "30",
                 "--wall-friction", "10", "--out", str(tmp_path / "a.csv")]) == 2
    assert "both given" in capsys.readouterr().err
    assert calls == []


def test_cli_atlas_with_plots(tmp_path, capsys):
    out, figs = tmp_path / "a.nc", tmp_path / "figs"
    code = main(["atlas", "--task", "size", "--grid", "delta=30:40:2", "--grid", "wall_friction=5:32:3",
                 "--grid", "half_angle=20:32:3", "--method", "fast", "--out", str(out), "--plot", str(figs)])
    assert code == 0
    text = capsys.readouterr().out
    assert "18 points" in text and f"status {int(INVALID_INPUT):>2}" in text and f"wrote {out}" in text
    pngs = sorted(os.listdir(figs))
    assert pngs == ["atlas_size_delta_30.png", "atlas_size_delta_40.png"]
    assert all((figs / p).stat().st_size > 5000 for p in pngs)
    assert not (tmp_path / "a.nc.parts").exists()  # the resume store is removed once the atlas is written
    with xr.open_dataset(out) as ds:
        assert ds.sizes["delta"] == 2 and int((ds["status"] == 0).sum()) >= 12


# ---------------------------------------------------------------------------
# Parallel: process pool and a real dask LocalCluster
# ---------------------------------------------------------------------------


def test_any_executor_gets_plain_parameters_only(size_atlas):
    ex = InlineExecutor()
    ds = atlas("size", GRID, method="fast", executor=ex, workers=2)
    _same(ds, size_atlas)
    assert len(ex.calls) == 6  # one line per chunk here (3 points a line, 6 lines, 2 workers)
    for args in ex.calls:  # no CasADi object, no solver: workers build their own from these
        text = json.dumps(args, default=lambda a: a.tolist())
        assert "casadi" not in text.lower() and json.loads(text)[0] == "size"


@pytest.mark.slow
def test_process_pool_equals_in_process(size_atlas):
    _same(atlas("size", GRID, method="fast", workers=2), size_atlas)


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       host="127.0.0.1")
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.mark.slow
def test_local_cluster_equals_in_process(dask_client, size_atlas):
    ds = atlas("size", GRID, method="fast", scheduler=dask_client)
    _same(ds, size_atlas)  # bit for bit: each line starts cold, the same compiled code on every worker
    names = json.loads(ds["answered_by"].attrs["names"])
    ok = ds["status"].values == 0
    assert {names[i] for i in ds["answered_by"].values[ok]} == {"fast"}
    infos = dask_client.run(atlas_mod.worker_info)
    assert len(infos) == 2 and len({i["pid"] for i in infos.values()} | {os.getpid()}) == 3
    for info in infos.values():  # every worker built its own solver, compiled (libraries from the disk cache)
        assert info["solvers"] == ["size/fast"] and info["fast_compiled"]["size/fast"] is True


@pytest.mark.slow
def test_sweep_on_the_cluster(dask_client):
    from hoppercas.tasks.sweep import sweep

    values, base = [5.0, 10.0, 15.0, 20.0], {"delta": 40.0, "half_angle": 30.0}
    local = sweep("size", "wall_friction", values, base, method="fast")
    remote = sweep("size", "wall_friction", values, base, method="fast", scheduler=dask_client)  # 2 chunks: 2 threads
    np.testing.assert_allclose(remote.column("W_over_R_order1"), local.column("W_over_R_order1"), rtol=1e-12)


@pytest.mark.slow
def test_cli_local_cluster(tmp_path, capsys):
    out = tmp_path / "a.csv"
    code = main(["atlas", "--task", "size", "--grid", "wall_friction=5:15:2", "--grid", "half_angle=20:26:2",
                 "--delta", "40", "--method", "fast", "--scheduler", "local", "--workers", "2", "--out", str(out)])
    assert code == 0 and len(list(csv.DictReader(open(out)))) == 4


def _install_killer(after_calls, marker):
    """On a dask worker: exit the process hard at its ``after_calls``-th point (a crashed worker)."""
    import os as _os

    from hoppercas.tasks import points as mod

    original, count = mod.solve_point, [0]

    def dying(*args, **kwargs):
        count[0] += 1
        if count[0] == after_calls:
            with open(marker, "w") as fh:
                fh.write(str(_os.getpid()))
            _os._exit(1)
        return original(*args, **kwargs)

    mod.solve_point = dying
    return _os.getpid()


@pytest.mark.slow
def test_killed_worker_chunk_is_rerun(dask_client, size_atlas, tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module
    victim = sorted(dask_client.scheduler_info()["workers"])[0]
    marker = tmp_path / "killed"
    pid = dask_client.run(_install_killer, 2, str(marker), workers=[victim])[victim]
    ds = atlas("size", GRID, method="fast", scheduler=dask_client)
    assert marker.read_text() == str(pid)  # the worker did die mid-chunk
    _same(ds, size_atlas)
