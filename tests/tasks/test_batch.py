"""Batch sizing (size_many, ``hoppercas size --from``): one row per design, bad rows on their own, nothing lost."""

import csv

import pytest

from hoppercas import Hopper, Material, Status, size_insert
from hoppercas.cli import main
from hoppercas.tasks import batch
from hoppercas.tasks.batch import size_many

from executors import InlineExecutor

DESIGNS = [{"name": "paper", "delta": 40.0, "wall_friction": 23.0, "half_angle": 35.0},
           {"name": "too much friction", "delta": 40.0, "wall_friction": 50.0, "half_angle": 35.0},
           {"name": "text", "delta": "forty", "wall_friction": 23.0, "half_angle": 35.0},
           {"name": "no half angle", "delta": 40.0, "wall_friction": 23.0},
           {"name": "tiny", "delta": 40.0, "wall_friction": 23.0, "half_angle": 1e-9},
           {"name": "wide", "delta": 40.0, "mu": 0.2, "half_angle": 30.0, "a": 2.0}]


@pytest.fixture(scope="module")
def sized():
    return size_many(DESIGNS, method="fast")


def test_one_row_per_design_with_its_status(sized):
    assert [r.index for r in sized.rows] == list(range(len(DESIGNS)))
    statuses = [r.status for r in sized.rows]
    assert statuses == [Status.OK, Status.INVALID_INPUT, Status.INVALID_INPUT, Status.INVALID_INPUT,
                        Status.INVALID_INPUT, Status.OK]
    messages = [r.message for r in sized.rows]
    assert "wall_friction must lie in" in messages[1] and "delta must be a real number" in messages[2]
    assert "half_angle is missing" in messages[3] and "half_angle must lie in [1, 89]" in messages[4]
    ref = size_insert(Material(40, mu=0.2), Hopper(30, a=2.0), method="shooting")
    assert sized.rows[5].outputs["W_over_R_order1"] == pytest.approx(ref.W_over_R_order1, rel=1e-8)
    assert sized.rows[5].outputs["R_order1"] == pytest.approx(ref.R_order1, rel=1e-8)
    assert sized.counts() == {Status.OK: 2, Status.INVALID_INPUT: 4}


def test_executor_gives_the_same_rows(sized):
    ex = InlineExecutor()
    again = size_many(DESIGNS, method="fast", executor=ex, chunk_size=4)
    assert len(ex.calls) == 2
    assert [r.status for r in again.rows] == [r.status for r in sized.rows]
    assert again.rows[0].outputs["W_over_R_order1"] == pytest.approx(sized.rows[0].outputs["W_over_R_order1"],
                                                                     rel=1e-12)


def test_material_hopper_pairs_and_input_checks():
    res = size_many([(Material(40, wall_friction=23), Hopper(35))], method="fast")
    assert res.rows[0].success and res.rows[0].design["half_angle"] == 35
    for bad, needle in (([], "empty"), ("a.csv", "sequence"), ([{}], "method")):
        with pytest.raises(ValueError, match=needle):
            size_many(bad, method="nope" if needle == "method" else "auto")
    with pytest.raises(ValueError, match="order"):
        size_many(DESIGNS[:1], order=9)


def test_an_interrupted_batch_keeps_its_finished_rows(tmp_path, monkeypatch):
    real = batch.size_one

    def stop_at_two(index, *args):
        if index == 2:
            raise KeyboardInterrupt
        return real(index, *args)

    monkeypatch.setattr(batch, "size_one", stop_at_two)
    out = tmp_path / "sized.csv"
    with pytest.raises(KeyboardInterrupt):
        size_many(DESIGNS, method="fast", out=out)
    rows = list(csv.DictReader(out.open()))
    assert [r["name"] for r in rows] == ["paper", "too much friction"] and rows[0]["status_name"] == "OK"
    assert not (tmp_path / "sized.csv.partial").exists()


def _write_designs(path, rows):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["name", "delta", "wall_friction", "mu", "half_angle", "a"])
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in w.fieldnames})


def test_cli_size_from_a_table(tmp_path, capsys):
    src, out = tmp_path / "designs.csv", tmp_path / "new" / "sized.csv"
    _write_designs(src, DESIGNS)
    assert main(["size", "--from", str(src), "--out", str(out), "--method", "fast", "--order", "1"]) == 0
    captured = capsys.readouterr()
    assert "status 0 (OK): 2" in captured.out and "status 6 (INVALID_INPUT): 4" in captured.out
    assert "created directory" in captured.err
    rows = list(csv.DictReader(out.open()))
    assert [r["name"] for r in rows] == [d["name"] for d in DESIGNS]
    assert rows[2]["status"] == "6" and "delta must be a real number" in rows[2]["message"]


def test_cli_size_from_refuses_bad_tables_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(batch, "size_one", lambda *a: pytest.fail("no design may be sized"))
    src = tmp_path / "designs.csv"
    src.write_text("delta,height\n40,2\n")
    cases = [(["--from", str(src), "--out", str(tmp_path / "o.csv")], "unknown column"),
             (["--from", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "o.csv")], "no such file"),
             (["--from", str(src)], "--out"),
             (["--from", str(src), "--out", str(tmp_path / "o.txt")], "--out"),
             (["--from", str(src), "--out", str(tmp_path / "o.csv"), "--delta", "40"], "--delta"),
             (["--delta", "40", "--wall-friction", "20", "--half-angle", "30", "--out", "x.csv"], "--from")]
    for argv, needle in cases:
        assert main(["size", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], (argv, err)


def test_worker_processes_give_the_same_rows(sized):
    again = size_many(DESIGNS, method="fast", workers=2)
    assert [r.status for r in again.rows] == [r.status for r in sized.rows]
    for a, b in zip(again.rows, sized.rows):
        assert a.outputs.get("W_over_R_order1", 0.0) == pytest.approx(b.outputs.get("W_over_R_order1", 0.0), rel=1e-12)


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_rows(sized):
    pytest.importorskip("distributed")
    again = size_many(DESIGNS, method="fast", scheduler="local", workers=1)
    assert [r.status for r in again.rows] == [r.status for r in sized.rows]
