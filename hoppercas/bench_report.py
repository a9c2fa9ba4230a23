"""The bench's rows as a markdown report: when and where they were measured, the targets, the table.

:func:`write_markdown` writes the report to a file.  Where the file already holds the markers
:data:`BEGIN` … :data:`END`, only the text between them is replaced, so that hand-written prose
around them stays; otherwise the file becomes the report.
"""

from __future__ import annotations

import datetime
import os
import platform

__all__ = ["BEGIN", "END", "machine_info", "format_machine", "bench_markdown", "write_markdown", "BenchRun"]

#: The markers around the generated part of a markdown file.
BEGIN = "<!-- generated: hoppercas.bench.write_markdown; the text up to the closing marker is overwritten -->"
END = "<!-- /generated -->"


class BenchRun(list):
    """The rows of one bench run (a list of :class:`~hoppercas.bench.BenchRow`) with what the
    report's header says of it: ``machine`` (:func:`machine_info` at the start), ``kind`` (which
    bench), ``wall_s`` and ``cpu_s`` (of the whole run, this process)."""

    def __init__(self, rows=(), machine=None, kind="", wall_s=None, cpu_s=None):
        super().__init__(rows)
        self.machine, self.kind, self.wall_s, self.cpu_s = machine, kind, wall_s, cpu_s


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _version(module) -> str:
    import importlib

    try:
        return importlib.import_module(module).__version__
    except ImportError:
        return "not installed"


def _source() -> str | None:
    """The commit of the checkout hoppercas is imported from, and whether its package differs from it
    (None outside a git checkout)."""
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        commit = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--", "hoppercas"], capture_output=True,
                               text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"commit {commit}" + (" with uncommitted changes to hoppercas/" if dirty else "") if commit else None


def machine_info() -> dict:
    """Where and when: UTC date-time, CPU model, cores, OS, Python and library versions, load average,
    and the commit measured (``source``)."""
    try:
        load = tuple(round(v, 2) for v in os.getloadavg())
    except OSError:
        load = None
    return {"utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
            "cpu": _cpu_model(), "cores": os.cpu_count(), "os": f"{platform.system()} {platform.release()}",
            "python": platform.python_version(), "casadi": _version("casadi"), "numpy": _version("numpy"),
            "scipy": _version("scipy"), "load_average": load, "source": _source()}


def format_machine(m: dict) -> str:
    load = ", ".join(f"{v:.2f}" for v in m["load_average"]) if m.get("load_average") else "unknown"
    return (f"{m['cpu']}, {m['cores']} cores, {m['os']}; Python {m['python']}, CasADi {m['casadi']}, numpy "
            f"{m['numpy']}, scipy {m['scipy']}; load average at the start {load} (1, 5, 15 min)")


def bench_markdown(rows, note: str = "", targets: str = "", table: str = "") -> str:
    """The report of ``rows`` (a :class:`BenchRun` or a plain list), between the markers; ``note``: a
    line of the header (e.g. why this run is not the full bench); ``targets`` and ``table``: the
    bench's formatted targets and table (:func:`hoppercas.bench.write_markdown` gives them)."""
    from hoppercas.bench_hard import format_fresh, hard_markdown

    machine = getattr(rows, "machine", None)
    kind = getattr(rows, "kind", "") or "a bench run"
    when = machine["utc"] if machine else "unknown"
    wall, cpu = getattr(rows, "wall_s", None), getattr(rows, "cpu_s", None)
    took = f"; it took {wall / 60:.1f} min wall, {cpu / 60:.1f} min CPU in the bench's process" if wall and cpu else ""
    lines = [BEGIN, "", "## Measured", "",
             f"- **What**: {kind}{took}.",
             f"- **When**: {when} (the start of the run).",
             f"- **Code**: {(machine or {}).get('source') or 'unknown'}.",
             f"- **Where**: {format_machine(machine) if machine else 'unknown'}.",
             *([f"- **Note**: {note.rstrip('.')}."] if note else []),
             "- Times on a shared machine are noisy; CPU times (the fresh-process and hard-design rows) less "
             "so than wall times (the other rows).", "",
             "### Targets", "", "```text", targets, "```", ""]
    fresh = [r for r in rows if r.task == "fresh_process"]
    if fresh:
        lines += ["### A fresh process", "", format_fresh(fresh[0].extra) + ".", ""]
    hard = [r for r in rows if r.task == "hard_distribution"]
    if hard:
        lines += ["### The hard-design distribution", "", hard_markdown(hard[0].extra), ""]
    lines += ["### The table", "", "```text", table, "```", "", END]
    return "\n".join(lines) + "\n"


def write_markdown(rows, path, note: str = "", targets: str = "", table: str = "") -> str:
    """Write :func:`bench_markdown` of ``rows`` to ``path`` (between the markers where the file has them)."""
    from hoppercas.files import atomic_write

    path = os.fspath(path)
    block = bench_markdown(rows, note, targets, table)
    text = block
    if os.path.exists(path):
        with open(path, encoding="utf-8") as fh:
            old = fh.read()
        start, end = old.find(BEGIN), old.find(END)
        if start >= 0 and end > start:
            text = old[:start] + block.rstrip("\n") + old[end + len(END):]
            if not text.endswith("\n"):
                text += "\n"
    atomic_write(path, text)
    return path
