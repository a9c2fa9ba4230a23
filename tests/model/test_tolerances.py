"""The one table of tolerances (hoppercas/tolerances.py): the numbers the README and docs state are
its numbers (parsed here), the modules read it, and the core modules hold no tolerance inline."""

import ast
import pathlib
import re

import pytest

from hoppercas import tolerances
from hoppercas.tolerances import ATOL, RTOL, SCALES, TABLE, TOLERANCES

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _number(text):
    return 0.0 if text.strip() == "0" else float(text)


def _docs_table():
    """name → (value, scale, floor) from docs/tolerances.md's table."""
    rows = {}
    for line in (ROOT / "docs" / "tolerances.md").read_text().splitlines():
        m = re.match(r"\|\s*`(\w+)`\s*\|\s*([0-9.e+-]+)\s*\|\s*(\w+)\s*\|\s*([0-9.e+-]+|—)\s*\|", line)
        if m:
            name, value, scale, floor = m.groups()
            rows[name] = (_number(value), scale, None if floor == "—" else _number(floor))
    return rows


def test_the_table_is_well_formed():
    assert set(TOLERANCES) == set(TABLE)
    for name, entry in TABLE.items():
        assert TOLERANCES[name] == entry.value > 0
        assert entry.scale in SCALES and entry.meaning
        assert (entry.floor is not None) == (entry.scale == "relative")
        assert tolerances.describe(name).startswith(entry.meaning) and entry.scale in tolerances.describe(name)
    assert TOLERANCES["answer"] == RTOL and TOLERANCES["atol"] == ATOL
    assert TABLE["answer"].floor == ATOL and TABLE["fast_estimate"].floor == ATOL


def test_docs_state_the_table():
    rows = _docs_table()
    assert set(rows) == set(TABLE), "docs/tolerances.md lists other entries than the table"
    for name, (value, scale, floor) in rows.items():
        entry = TABLE[name]
        assert (value, scale, floor) == (entry.value, entry.scale, entry.floor), name
    text = (ROOT / "docs" / "tolerances.md").read_text()
    m = re.search(r"rtol = ([0-9.e+-]+) \(RTOL\),\s+atol = ([0-9.e+-]+) \(ATOL\)", text)
    assert m and (float(m.group(1)), float(m.group(2))) == (RTOL, ATOL)


def test_readme_states_the_table():
    text = " ".join((ROOT / "README.md").read_text().split())
    m = re.search(r"within ([0-9.e+-]+) × \|x\| \(\+ ([0-9.e+-]+), the absolute floor\) of the shooting "
                  r"reference at rtol ([0-9.e+-]+)", text)
    assert m, "README no longer states the promise in the form this test parses"
    assert (float(m.group(1)), float(m.group(2)), float(m.group(3))) == (RTOL, ATOL, TOLERANCES["cvodes_rtol"])


def test_sizing_doc_states_the_table():
    text = " ".join((ROOT / "docs" / "sizing.md").read_text().split())
    m = re.search(r"\(rtol = ([0-9.e+-]+), atol = ([0-9.e+-]+)\)", text)
    assert m and (float(m.group(1)), float(m.group(2))) == (TOLERANCES["fast_estimate"], ATOL)
    residuals = re.findall(r"boundary residual (?:must end ≤|above) ([0-9.e+-]+)", text)
    assert len(residuals) >= 2
    for found in residuals:
        assert float(found.rstrip(".")) == TOLERANCES["fast_residual"]  # (a sentence may end after it)


def test_the_modules_read_the_table():
    from hoppercas import verification
    from hoppercas.methods import fast, integrate, shooting, transcription
    from hoppercas.methods.fast import codes
    from hoppercas.model import si
    from hoppercas.tasks import characteristics, massflow

    assert fast.DEFAULT_RTOL == TOLERANCES["fast_estimate"] and fast.DEFAULT_ATOL == ATOL
    assert fast.RESIDUAL_TOLERANCE == TOLERANCES["fast_residual"] and fast.STEP_TOLERANCE == TOLERANCES["fast_step"]
    assert fast.FixedStepShooting().tolerances == (RTOL, ATOL)
    assert f"{TOLERANCES['fast_residual']:g}" in codes.FAST_STATUS[codes.NOT_CONVERGED][1]
    assert shooting.BC_TOLERANCE == TOLERANCES["shooting_bc"]
    assert shooting.RTOL_TIGHTEST == TOLERANCES["cvodes_rtol_tightest"]
    assert integrate.DEFAULT_RTOL == shooting.DEFAULT_RTOL == TOLERANCES["cvodes_rtol"]
    assert transcription.MultipleShooting(integrator="cvodes").rtol == TOLERANCES["cvodes_rtol"]
    assert verification.RECHECK_TOLERANCE == TOLERANCES["recheck"]
    assert characteristics.ADMISSIBLE_MARGIN == TOLERANCES["margin"]
    assert massflow.RTOL == TOLERANCES["cvodes_rtol"] and massflow.RECHECK_TOLERANCE == TOLERANCES["massflow_recheck"]
    assert (massflow.FOLD_TOLERANCE, massflow.FOLD_TOLERANCE_NLP) == (TOLERANCES["massflow_fold"],
                                                                      TOLERANCES["massflow_fold_nlp"])
    assert massflow.BRANCH_END_RTOL == TOLERANCES["massflow_branch_end"]
    assert si.HEIGHT_TOP_RTOL == TOLERANCES["drawing"]


def test_within_is_the_mixed_criterion():
    assert tolerances.within(1e-8, 1.0) and not tolerances.within(1.1e-8 + ATOL, 1.0)
    assert tolerances.within(ATOL, 0.0) and not tolerances.within(2 * ATOL, 0.0)
    assert not tolerances.within(float("nan"), 1.0)


#: The core modules: every small float in them is the table's or a named module constant.
CORE = [*sorted(p for p in (ROOT / "hoppercas" / "model").glob("*.py") if p.name != "parameters.py"),
        *sorted((ROOT / "hoppercas" / "methods" / "fast").glob("*.py")),
        *[ROOT / "hoppercas" / "methods" / f"{m}.py" for m in ("shooting", "ipopt", "integrate", "transcription")],
        *[ROOT / "hoppercas" / "tasks" / f"{m}.py" for m in ("sizing", "expansion", "characteristics", "stagnant",
                                                            "massflow", "points", "sweep")],
        *[ROOT / "hoppercas" / f"{m}.py" for m in ("tolerances", "results", "verification", "report")]]


def _inline_small_floats(path):
    """(line, value) of float literals 0 < |x| <= 1e-6 outside module-level assignments."""
    tree = ast.parse(path.read_text())
    named = {id(sub) for node in tree.body if isinstance(node, (ast.Assign, ast.AnnAssign)) for sub in ast.walk(node)}
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, float) and 0 < abs(node.value) <= 1e-6
            and id(node) not in named]


@pytest.mark.parametrize("path", CORE, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_inline_tolerances_in_the_core(path):
    assert _inline_small_floats(path) == []
