"""Loading compiled Functions: a warm cache builds no graph, a changed source is a miss, never a stale hit."""

import json
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from hoppercas.codegen import cache
from hoppercas.codegen.cache import cached_library, compiler_available, keyed_library, source_key

pytestmark = pytest.mark.skipif(not compiler_available(), reason="no C compiler")


def _tiny():
    x = ca.SX.sym("x")
    return ca.Function("hoppercas_test_tiny", [x], [ca.sin(x) + 2 * x])


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("HOPPERCAS_CACHE_DIR", str(tmp_path))
    return tmp_path


def test_warm_entry_is_loaded_without_building(cache_dir):
    calls = []

    def build():
        calls.append(1)
        return [_tiny()], {"layout": {"y": [0, 1, [1]]}, "names": ["a", "b"]}

    first = keyed_library("tiny", {"n": 1}, build)
    assert calls == [1] and not first.cached
    again = keyed_library("tiny", {"n": 1}, build)
    assert calls == [1] and again.cached and not again.compiled
    assert again.metadata == {"layout": {"y": [0, 1, [1]]}, "names": ["a", "b"]}
    assert float(again.functions["hoppercas_test_tiny"](0.5)) == pytest.approx(np.sin(0.5) + 1.0, rel=1e-15)
    assert not [p for p in os.listdir(cache_dir) if p.endswith(".tmp")]  # written next to it, then renamed


def test_other_settings_or_sources_are_a_miss(cache_dir, monkeypatch):
    calls = []

    def build():
        calls.append(1)
        return [_tiny()], {}

    keyed_library("tiny", {"n": 1}, build)
    keyed_library("tiny", {"n": 2}, build)
    assert len(calls) == 2
    key = source_key("tiny", {"n": 1})
    # A source of the package changed: another key, so the old entry is never read.
    monkeypatch.setattr(cache, "source_fingerprint", lambda: "changed")
    assert source_key("tiny", {"n": 1}) != key
    assert cached_library("tiny", {"n": 1}) is None
    keyed_library("tiny", {"n": 1}, build)
    assert len(calls) == 3


def test_damaged_entry_is_a_miss(cache_dir):
    entry = keyed_library("tiny", {"n": 1}, lambda: ([_tiny()], {}))
    sidecar = os.path.join(cache_dir, f"tiny_{entry.key}.json")
    data = json.loads(open(sidecar).read())
    data["library_sha256"] = "0" * 64  # the library is not the one the sidecar was written for
    open(sidecar, "w").write(json.dumps(data))
    assert cached_library("tiny", {"n": 1}) is None
    open(sidecar, "w").write("{not json")
    assert cached_library("tiny", {"n": 1}) is None
    assert not keyed_library("tiny", {"n": 1}, lambda: ([_tiny()], {})).cached  # rebuilt, sidecar rewritten
    assert cached_library("tiny", {"n": 1}) is not None


_FRESH = """
import json, sys
from hoppercas import Hopper, Material
from hoppercas.methods import fast
from hoppercas.model.parameters import parameter_vector
f = fast.fast_sizing_function("stress", 48, order=int(sys.argv[1]))
out = fast.FastSizing("stress", order=int(sys.argv[1])).solve(parameter_vector(Material(40, wall_friction=23), Hopper(35)))
print(json.dumps({"compiled": f.compiled, "graphs": fast.fast_path_function.cache_info().currsize,
                  "W_over_R": [float(x) for x in out.W_over_R], "state_names": f.state_names}))
"""


@pytest.mark.parametrize("order", [1, 2])
def test_fresh_process_loads_the_fast_path_without_its_graph(order):
    from hoppercas.methods.fast import fast_sizing_function

    warm = fast_sizing_function("stress", 48, order=order)  # compiles once if the cache is cold
    assert warm.compiled
    out = subprocess.run([sys.executable, "-c", _FRESH, str(order)], capture_output=True, text=True, check=True)
    fresh = json.loads(out.stdout)
    assert fresh["compiled"] and fresh["graphs"] == 0
    # the layout stored beside the library reads the same answer as the warm process's own
    from hoppercas import Hopper, Material
    from hoppercas.methods.fast import FastSizing
    from hoppercas.model.parameters import parameter_vector

    here = FastSizing("stress", order=order).solve(parameter_vector(Material(40, wall_friction=23), Hopper(35)))
    assert fresh["W_over_R"] == [float(x) for x in here.W_over_R]
    assert tuple(fresh["state_names"]) == tuple(warm.state_names)


def test_a_compile_is_announced_in_one_line(cache_dir):
    import io

    stream = io.StringIO()
    cache.announce_compiles(stream)
    try:
        keyed_library("tiny", {"n": 7}, lambda: ([_tiny()], {}), what="the tiny function")
        keyed_library("tiny", {"n": 7}, lambda: ([_tiny()], {}), what="the tiny function")  # loaded: silent
    finally:
        cache.announce_compiles(None)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hoppercas: compiling the tiny function once (about 30 s;")
    # the next notice estimates from the measured time
    assert json.loads(open(os.path.join(cache_dir, "compile_times.json")).read())["tiny"] < 30


def test_build_command_compiles_up_front(monkeypatch, capsys):
    from hoppercas import cli
    from hoppercas.tasks import sizing

    calls = []
    monkeypatch.setattr(sizing, "prebuild", lambda: calls.append(1) or [("stress", 1, True, 0.5)])
    assert cli.main(["build"]) == 0 and calls == [1]
    assert "fast path, stress characteristics, orders 0-1: compiled C" in capsys.readouterr().out


@pytest.fixture
def background(cache_dir):
    cache.compile_in_background(True)
    yield cache_dir
    cache.compile_in_background(False)
    cache.wait_for_background()


def test_a_background_compile_answers_at_once_and_fills_the_cache(background):
    lib = keyed_library("tiny", {"n": 1}, lambda: ([_tiny()], {"names": ["a"]}))
    assert lib.pending and not lib.cached and not lib.compiled
    # until the compiler is done, the built Function itself answers (CasADi's virtual machine)
    assert float(lib.functions["hoppercas_test_tiny"](0.5)) == pytest.approx(np.sin(0.5) + 1.0, rel=1e-15)
    assert cache.wait_for_background() == [0]
    hit = cached_library("tiny", {"n": 1})
    assert hit is not None and hit.path == lib.path and hit.metadata == {"names": ["a"]}
    assert float(hit.functions["hoppercas_test_tiny"](0.5)) == pytest.approx(np.sin(0.5) + 1.0, rel=1e-15)
    # the lock, the generated C and its scratch directory are gone; the sidecar names a complete library
    assert sorted(os.listdir(background)) == sorted([os.path.basename(lib.path), "pending",
                                                     f"tiny_{lib.key}.json"])
    assert os.listdir(background / "pending") == []


@pytest.mark.slow
def test_a_first_run_answers_while_the_fast_path_compiles(tmp_path):
    """An empty cache: `hoppercas size` answers by the fast path at once (virtual machine) and says so."""
    env = dict(os.environ, HOPPERCAS_CACHE_DIR=str(tmp_path))
    proc = subprocess.run([sys.executable, "-m", "hoppercas", "size", "--delta", "40", "--wall-friction", "23",
                           "--half-angle", "35", "--json"], capture_output=True, text=True, env=env)
    locks = [p for p in os.listdir(tmp_path) if p.endswith(".lock")]
    for lock in locks:  # the background compile is not this test's business: stop it
        try:
            os.killpg(int((tmp_path / lock).read_text()), 9)
        except (ValueError, ProcessLookupError):
            pass
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["answered_by"] == "fast"
    notice = [line for line in proc.stderr.splitlines() if "compiling" in line]
    assert len(notice) == 1 and "in the background" in notice[0], proc.stderr
    assert len(locks) == 1
