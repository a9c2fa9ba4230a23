"""The package's shape: layers that import downwards only, no import cycles, no private reach-ins.

Floors (docs/ladder.md; README "Layout"): vocabulary → model → results, compiler → methods →
ladder → tasks → interfaces.  Every import of a hoppercas module, at module level or inside a
function, must go to the same floor or a lower one, and the import graph has no cycle.
"""

import ast
import io
import pathlib
import re
import tokenize

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "hoppercas"

FLOORS = [
    ("hoppercas.status", "hoppercas.errors", "hoppercas.tolerances", "hoppercas._quiet", "hoppercas.files"),
    ("hoppercas.model",),
    ("hoppercas.results", "hoppercas.codegen.compiler", "hoppercas.codegen.cache"),
    ("hoppercas.methods",),
    ("hoppercas.ladder",),
    ("hoppercas.tasks", "hoppercas.verification"),
    ("hoppercas.testing", "hoppercas.codegen.export", "hoppercas.report", "hoppercas.plotting"),
    ("hoppercas.bench_fast", "hoppercas.bench", "hoppercas.cli", "hoppercas.__main__", "hoppercas"),
]


def _module_name(path):
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _floor(module):
    best = None
    for level, prefixes in enumerate(FLOORS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > best[1]):
                best = (level, len(prefix))
    return None if best is None else best[0]


def _imports(path):
    """(imported hoppercas module, imported names) of every import statement in ``path``."""
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("hoppercas"):
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                target = sub if (PACKAGE.parent / (sub.replace(".", "/") + ".py")).exists() or \
                    (PACKAGE.parent / sub.replace(".", "/")).is_dir() else node.module
                out.append((target, alias.name))
        elif isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names if a.name.startswith("hoppercas")]
    return out


def _sources():
    """The package's Python modules (not the export's templates, which are not importable code)."""
    return [p for p in PACKAGE.rglob("*.py") if "templates" not in p.parts]


MODULES = {_module_name(p): p for p in _sources()}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_downwards(module):
    own = _floor(module)
    assert own is not None, f"{module} has no floor in FLOORS"
    for target, _ in _imports(MODULES[module]):
        if target == "hoppercas" and module != "hoppercas":
            raise AssertionError(f"{module} imports the top-level package")
        floor = _floor(target)
        assert floor is not None and floor <= own, f"{module} (floor {own}) imports {target} (floor {floor})"


def test_no_import_cycles():
    graph = {m: {t for t, _ in _imports(p) if t in MODULES and t != m and t != "hoppercas"} for m, p in MODULES.items()}
    done, stack = set(), []

    def visit(m):
        if m in stack:
            raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(m):] + [m]))
        if m in done:
            return
        stack.append(m)
        for t in graph[m]:
            visit(t)
        stack.pop()
        done.add(m)

    for m in graph:
        visit(m)


@pytest.mark.parametrize("path", sorted([*_sources(), *(ROOT / "tests").rglob("*.py"),
                                         *(ROOT / "examples").glob("*.py")]), ids=lambda p: p.name)
def test_no_private_reach_ins(path):
    """No module imports another module's private names or calls module._private(...)."""
    own = _module_name(path) if path.is_relative_to(PACKAGE) else None
    for target, name in _imports(path):
        if name and name.startswith("_") and target != own:
            raise AssertionError(f"{path.name} imports the private {target}.{name}")
    tree = ast.parse(path.read_text())
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("hoppercas"):
            for a in node.names:
                aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("hoppercas"):
                    aliases[a.asname or a.name.split(".")[0]] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            raise AssertionError(f"{path.name}:{node.lineno} reaches into {aliases[node.value.id]}.{node.attr}")


def test_problems_is_data_not_a_package():
    assert not (ROOT / "problems" / "__init__.py").exists()
    assert sorted(p.suffix for p in (ROOT / "problems").iterdir()) == [".toml"] * len(list((ROOT / "problems").iterdir()))


def test_docs_are_self_contained():
    """No file of the repository points outside it (the paper's notes are restated in docs/notation.md)."""
    for path in [*ROOT.glob("*.md"), *(ROOT / "docs").glob("*.md"), *PACKAGE.rglob("*.py"),
                 *(ROOT / "tests").rglob("*.py"), *(ROOT / "examples").glob("*.py")]:
        text = path.read_text()
        if path.name == "test_architecture.py":
            continue
        assert "NOTES.md" not in text and "../shared" not in text, path


_NUMBER = r"(?<![\w.])\d+(?:\.\d+)?(?:e[-+]?\d+)?"
#: A timing (a number or range and a unit of time), "measured" followed by a number in the same clause,
#: or a speed-up ("8 % faster", "3× slower").
MEASURED_NUMBER = re.compile(
    _NUMBER + r"(?:\s*[–-]\s*\d+(?:\.\d+)?)?\s*(?:ms|µs|μs|us|ns|s|secs?|seconds?|min|minutes?)(?!\w)"
    r"|(?i:\bmeasured\b):?[^.;:()]{0,60}?(?<!-)" + _NUMBER + r"(?!\w)"
    r"|\d\s*(?:×|x|times|%)\s*(?i:faster|slower|quicker)")


def _comments_and_docstrings(path):
    """(line, text) of every comment (tokenize) and every string that is a statement of its own: module,
    class and function docstrings and the strings after an assignment (ast)."""
    source = path.read_text()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], tok.string
    # The export's templates hold @NAME@ placeholders where values go: parse them as names.
    tree = ast.parse(re.sub(r"@(\w+)@", r"\1", source))
    for node in ast.walk(tree):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            yield node.lineno, node.value.value


def test_measured_number_pattern():
    for text in ("takes 1–2 s warm", "6.4 s → 2.3 s", "(about 30 s)", "0.191 against 0.207 ms", "~1 ms",
                 "about 6 µs a call", "(measured on 2 workers)", "Measured: 12 seconds", "8-10 % faster"):
        assert MEASURED_NUMBER.search(text), text
    for text in ("measured faster calls than -O1", "θ is measured from the axis", "a 2×2 solve", "5S − 1",
                 "measured on the order-2 Function", "sin(m π s), m = 1", "TYPICAL_COMPILE_S, seconds"):
        assert not MEASURED_NUMBER.search(text), text


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_measured_numbers_in_comments(path):
    """Comments and docstrings give reasons, not measured timings: those drift.  The numbers live in
    the docs with when, where and how they were measured (docs/performance.md, docs/bench.md)."""
    found = [f"{path.relative_to(ROOT)}:{line + text[:m.start()].count(chr(10))}: {m.group(0)!r}"
             for line, text in _comments_and_docstrings(path) for m in MEASURED_NUMBER.finditer(text)]
    assert not found, ("measured numbers in comments or docstrings (move them to docs/performance.md "
                       "or the bench report, keep the reason):\n" + "\n".join(found))
