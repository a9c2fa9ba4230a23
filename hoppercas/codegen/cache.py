"""Compile CasADi Functions to C once and load them back, with a disk cache.

CasADi's own ``jit`` option recompiles in every process.  Here two keys find a compiled library:

* :func:`compile_functions` (content-addressed): the generated C is hashed (with the compiler and
  its flags) and compiled into ``<cache>/<name>_<hash>.so`` the first time; a second process pays
  for building the graph and generating its C, never for compiling it again.
* :func:`keyed_library` (source-addressed, the fast path's loader): the key is a hash of the
  package's sources that define the Functions (:data:`SOURCE_PATHS`), the package, CasADi and
  compiler versions, the flags and the Functions' settings.  A sidecar ``<cache>/<name>_<key>.json``
  names the content-addressed library and holds what its caller needs besides the Function (e.g.
  the output layout), so a process with a warm cache loads the library with ``casadi.external``
  and reads the sidecar, without building any graph.  A change of any of those sources changes the
  key: the old sidecar is never read again, the graph is rebuilt, and its C is compiled unless the
  content-addressed library of the same C exists already.

The cache directory (:func:`cache_directory`) is ``$HOPPERCAS_CACHE_DIR``, else
``$XDG_CACHE_HOME/hoppercas``, else ``~/.cache/hoppercas``: the first of them that is set (an unset
or empty variable is skipped, and ``$XDG_CACHE_HOME`` must be an absolute path) and writable, else a
temporary directory.  Libraries and sidecars are written next to their final path
and renamed into place, so another process never reads a half-written file.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from hoppercas.codegen.compiler import compile_command, compile_shared, compiler_available, find_c_compiler

__all__ = ["CompiledLibrary", "KeyedLibrary", "compile_functions", "keyed_library", "cached_library",
           "source_fingerprint", "cache_directory", "compiler_available", "announce_compiles", "compile_in_background",
           "wait_for_background", "SOURCE_PATHS"]

#: -O3 (no -ffast-math: the fast path's NaN and inf checks need IEEE arithmetic): measured faster
#: fast-path calls than -O1 for about the same compile time.  CasADi's helpers (casadi_sq,
#: casadi_fmin, casadi_copy, ...) are global functions, called through the PLT: hidden (only the
#: CASADI_SYMBOL_EXPORT entry points, which GCC_HASCLASSVISIBILITY marks, stay visible), the small
#: ones are inlined.  That measured faster order-2 calls with identical numbers, the order-1 Function
#: unchanged; allowing -finline-functions as well gave no clear further gain for a longer compile.
#: The numbers, and examples/compile_flags.py that reproduces them: docs/performance.md.
DEFAULT_FLAGS = "-O3 -fvisibility=hidden -DGCC_HASCLASSVISIBILITY -fno-inline-functions"


@dataclass(frozen=True)
class CompiledLibrary:
    """Functions loaded from one compiled shared library.

    Attributes
    ----------
    functions : dict
        name → ``casadi.Function`` (an external function, evaluated in compiled C).
    path : str
        The shared library.
    cached : bool
        True if the library was found in the cache (no compilation in this call).
    build_time_s : float
        Code generation, plus compilation when not cached, plus loading.
    """

    functions: dict
    path: str
    cached: bool
    build_time_s: float


def cache_directory() -> str:
    """Where compiled libraries are kept (created if missing).

    The first writable of ``$HOPPERCAS_CACHE_DIR``, ``$XDG_CACHE_HOME/hoppercas`` and
    ``~/.cache/hoppercas`` (empty variables are skipped; ``XDG_CACHE_HOME`` must be an absolute
    path, as the XDG base-directory specification asks), else a temporary directory.
    """
    xdg = os.environ.get("XDG_CACHE_HOME")
    for candidate in (os.environ.get("HOPPERCAS_CACHE_DIR"),
                      os.path.join(xdg, "hoppercas") if xdg and os.path.isabs(xdg) else None,
                      os.path.join(os.path.expanduser("~"), ".cache", "hoppercas")):
        if not candidate:
            continue
        try:
            os.makedirs(candidate, exist_ok=True)
        except OSError:
            continue
        if os.access(candidate, os.W_OK):
            return candidate
    fallback = os.path.join(tempfile.gettempdir(), f"hoppercas-{os.getuid() if hasattr(os, 'getuid') else 0}")
    os.makedirs(fallback, exist_ok=True)
    return fallback


def _generate(functions, name, flags, directory):
    """Write the C of ``functions`` into ``directory``: (its path, the content-addressed library's path)."""
    compiler = find_c_compiler()
    cg = ca.CodeGenerator(f"{name}.c")
    for f in functions:
        cg.add(f)
    cg.generate(os.path.join(directory, ""))
    source_path = os.path.join(directory, f"{name}.c")
    with open(source_path, "rb") as fh:
        source = fh.read()
    key = hashlib.sha256(source + compiler.encode() + flags.encode() + ca.__version__.encode()).hexdigest()[:20]
    return source_path, os.path.join(cache_directory(), f"{name}_{key}.so")


def compile_functions(functions, name: str, flags: str = DEFAULT_FLAGS, what: str | None = None) -> CompiledLibrary:
    """Generate C for ``functions`` (sequence of ``casadi.Function``), compile once, load.

    ``what``: how :func:`announce_compiles` names it (default ``name``).

    Raises ``RuntimeError`` (with the compiler's message) if no compiler is found or
    compilation fails.
    """
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hoppercas_gen_") as tmp:
        source_path, library = _generate(functions, name, flags, tmp)
        cached = os.path.exists(library)
        if not cached:
            # compile next to the final path, then rename: another process never loads a half-written file
            partial = f"{library}.{os.getpid()}.tmp"
            with _Announced(name, what or name):
                compile_shared(source_path, partial, flags)
            os.replace(partial, library)
    loaded = {f.name(): ca.external(f.name(), library) for f in functions}
    return CompiledLibrary(functions=loaded, path=library, cached=cached, build_time_s=time.perf_counter() - t0)


#: The package's sources that define the compiled Functions, relative to the package directory: a
#: change in any of them changes :func:`source_fingerprint`, hence every :func:`keyed_library` key.
SOURCE_PATHS = ("__init__.py", "model", "methods", "tolerances.py", "status.py", "codegen/cache.py",
                "codegen/compiler.py")
#: The sidecar's format; another format is a miss.
SIDECAR_FORMAT = 1


@dataclass(frozen=True)
class KeyedLibrary:
    """Functions loaded by :func:`keyed_library`, with the metadata stored beside them.

    Attributes
    ----------
    functions : dict
        name → ``casadi.Function`` (external, compiled C).
    metadata : dict
        What the builder stored with them (JSON types: lists where tuples were given).
    path : str
        The shared library.
    key : str
        The source key (:func:`source_key`).
    cached : bool
        True if the sidecar was found (no graph built in this call).
    compiled : bool
        True if this call ran the C compiler.
    build_time_s : float
        Seconds of this call (loading only, when ``cached``).
    pending : bool
        True if the library is being compiled in a detached process (:func:`compile_in_background`):
        ``functions`` are then the built Functions, evaluated by CasADi's virtual machine (the same
        numbers, slower per call), and ``path`` is where the library will be.
    """

    functions: dict
    metadata: dict = field(repr=False)
    path: str
    key: str
    cached: bool
    compiled: bool
    build_time_s: float
    pending: bool = False


@functools.lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """sha256 of CasADi's version and every file of :data:`SOURCE_PATHS` (path and bytes; the package's
    version is in ``__init__.py``)."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(f"casadi {ca.__version__}\0".encode())
    for entry in SOURCE_PATHS:
        path = root / entry
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        for file in files:
            digest.update(file.relative_to(root).as_posix().encode() + b"\0")
            digest.update(file.read_bytes() + b"\0")
    return digest.hexdigest()


def source_key(name: str, settings: dict, flags: str = DEFAULT_FLAGS) -> str:
    """The key of ``name`` built with ``settings`` (a JSON-serialisable dict) and compiled with ``flags``:
    :func:`source_fingerprint`, the compiler's path and the flags included."""
    try:
        compiler = find_c_compiler()
    except RuntimeError:
        compiler = ""
    text = json.dumps({"name": name, "settings": settings, "flags": flags, "compiler": compiler,
                       "sources": source_fingerprint()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _sidecar_path(name, key):
    return os.path.join(cache_directory(), f"{name}_{key}.json")


def _file_sha256(path):
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def _write_atomically(path, text):
    partial = f"{path}.{os.getpid()}.tmp"
    with open(partial, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(partial, path)


def cached_library(name: str, settings: dict, flags: str = DEFAULT_FLAGS) -> KeyedLibrary | None:
    """The library of :func:`keyed_library` if its sidecar and library are in the cache, else None.

    Builds no graph: reads the sidecar, checks the library's sha256 against it, loads it with
    ``casadi.external``.  A sidecar of another format, key or library (a stale or damaged entry) is
    a miss.
    """
    t0 = time.perf_counter()
    key = source_key(name, settings, flags)
    sidecar = _sidecar_path(name, key)
    try:
        with open(sidecar, encoding="utf-8") as fh:
            entry = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict) or entry.get("format") != SIDECAR_FORMAT or entry.get("key") != key:
        return None
    library = os.path.join(os.path.dirname(sidecar), str(entry.get("library", "")))
    try:
        if _file_sha256(library) != entry.get("library_sha256"):
            return None
    except OSError:
        return None
    functions = {f: ca.external(f, library) for f in entry["functions"]}
    return KeyedLibrary(functions=functions, metadata=entry["metadata"], path=library, key=key, cached=True,
                        compiled=False, build_time_s=time.perf_counter() - t0)


def keyed_library(name: str, settings: dict, build, flags: str = DEFAULT_FLAGS, what: str | None = None
                  ) -> KeyedLibrary:
    """Functions compiled once per source key, loaded without building their graph where cached.

    Parameters
    ----------
    name : str
        The entry's name (file names ``<name>_<key>.json`` and ``<name>_<hash>.so``).
    settings : dict
        What, besides the sources, decides the Functions (JSON-serialisable): part of the key.
    build : callable
        ``build() -> (functions, metadata)``: the ``casadi.Function`` sequence and a JSON-serialisable
        dict stored beside it; called only on a miss.
    flags : str
        The compiler's flags.
    what : str, optional
        How :func:`announce_compiles` names it.

    Raises ``RuntimeError`` (with the compiler's message) if no compiler is found or compilation fails.
    """
    t0 = time.perf_counter()
    hit = cached_library(name, settings, flags)
    if hit is not None:
        return hit
    functions, metadata = build()
    key = source_key(name, settings, flags)
    if _BACKGROUND["on"]:
        pending = _compile_detached(functions, name, flags, key, _entry(key, name, settings, flags, functions, metadata),
                                    what or name, t0)
        if pending is not None:
            return pending
    lib = compile_functions(functions, name, flags, what)
    entry = dict(_entry(key, name, settings, flags, functions, metadata), library=os.path.basename(lib.path),
                 library_sha256=_file_sha256(lib.path))
    # (the library is in place before its sidecar: a sidecar always names a complete library)
    _write_atomically(_sidecar_path(name, key), json.dumps(entry, indent=1))
    return KeyedLibrary(functions=lib.functions, metadata=json.loads(json.dumps(metadata)), path=lib.path, key=key,
                        cached=False, compiled=not lib.cached, build_time_s=time.perf_counter() - t0)


def _entry(key, name, settings, flags, functions, metadata):
    """The sidecar of :func:`keyed_library` without its library's name and sha256."""
    return {"format": SIDECAR_FORMAT, "key": key, "name": name, "settings": settings, "flags": flags,
            "casadi": ca.__version__, "functions": [f.name() for f in functions], "metadata": metadata}


#: Whether :func:`keyed_library` compiles a miss in a detached process (:func:`compile_in_background`).
_BACKGROUND = {"on": False}
#: The detached compiles this process started: library path → ``subprocess.Popen``.
_DETACHED: dict = {}
#: A lock file older than this (seconds) is a compile that died without removing it.
STALE_LOCK_S = 900.0


def compile_in_background(on: bool) -> None:
    """On a miss, let :func:`keyed_library` start the compilation in a detached process and answer at
    once with the built Functions, evaluated by CasADi's virtual machine (the same numbers, slower per
    call), instead of waiting for the compiler (the library's default, ``on=False``).  The command
    line's choice for commands that size a few designs: their first run answers within seconds and a
    later process loads the compiled library."""
    _BACKGROUND["on"] = bool(on)


def wait_for_background(timeout_s: float | None = None) -> list:
    """Wait for the detached compiles this process started; returns their exit codes (0: compiled)."""
    return [proc.wait(timeout=timeout_s) for proc in _DETACHED.values()]


def _compile_detached(functions, name, flags, key, entry, what, t0):
    """Start compiling ``functions`` in a detached process (:mod:`hoppercas.codegen.background`);
    the pending :class:`KeyedLibrary`, or None where the library exists already (content-addressed:
    the caller loads it at once)."""
    import subprocess
    import sys

    directory = cache_directory()
    os.makedirs(os.path.join(directory, "pending"), exist_ok=True)
    scratch = tempfile.mkdtemp(prefix=f"{name}_", dir=os.path.join(directory, "pending"))
    source, library = _generate(functions, name, flags, scratch)
    if os.path.exists(library):
        shutil.rmtree(scratch, ignore_errors=True)
        return None
    lock = f"{library}.lock"
    try:
        if time.time() - os.path.getmtime(lock) > STALE_LOCK_S:
            os.remove(lock)
    except OSError:
        pass
    try:
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        started = True
    except FileExistsError:  # another process compiles the same C: use the virtual machine meanwhile
        started = False
        shutil.rmtree(scratch, ignore_errors=True)
    if started:
        partial = f"{library}.{os.getpid()}.tmp"
        spec = os.path.join(scratch, "spec.json")
        _write_atomically(spec, json.dumps({
            "command": compile_command(source, partial, flags), "partial": partial, "library": library,
            "sidecar": _sidecar_path(name, key), "entry": dict(entry, library=os.path.basename(library)),
            "source": source, "lock": lock}))
        script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "background.py")
        _DETACHED[library] = subprocess.Popen([sys.executable, script, spec], stdin=subprocess.DEVNULL,
                                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                              start_new_session=True, close_fds=True)
        with open(lock, "w", encoding="utf-8") as fh:  # who compiles (the process leads its own group)
            fh.write(str(_DETACHED[library].pid))
    stream = _ANNOUNCE["stream"]
    if stream is not None:
        stream.write(f"hoppercas: compiling {what} once, in the background (about {_expected_compile_s(name):.0f} s; "
                     f"until then it runs in CasADi's virtual machine: the same numbers, slower per call; "
                     f"'hoppercas build' compiles everything and waits)\n")
        stream.flush()
    return KeyedLibrary(functions={f.name(): f for f in functions}, metadata=json.loads(json.dumps(entry["metadata"])),
                        path=library, key=key, cached=False, compiled=False, build_time_s=time.perf_counter() - t0,
                        pending=True)


#: Where :func:`announce_compiles` writes (None: compile silently, the library's default).
_ANNOUNCE = {"stream": None}
#: The compile time said when none has been measured on this machine yet, seconds.
TYPICAL_COMPILE_S = 30.0


def announce_compiles(stream) -> None:
    """Say on ``stream`` (e.g. ``sys.stderr``; None: nothing) when a library is compiled, in one line,
    with dots while it compiles where ``stream`` is a terminal (the command line's choice)."""
    _ANNOUNCE["stream"] = stream


def _timings_path():
    return os.path.join(cache_directory(), "compile_times.json")


def _expected_compile_s(name):
    try:
        with open(_timings_path(), encoding="utf-8") as fh:
            return float(json.load(fh).get(name, TYPICAL_COMPILE_S))
    except (OSError, ValueError, TypeError, AttributeError):
        return TYPICAL_COMPILE_S


def _record_compile_s(name, seconds):
    try:
        with open(_timings_path(), encoding="utf-8") as fh:
            times = json.load(fh)
        if not isinstance(times, dict):
            times = {}
    except (OSError, ValueError):
        times = {}
    times[name] = round(seconds, 1)
    try:
        _write_atomically(_timings_path(), json.dumps(times, indent=1, sort_keys=True))
    except OSError:
        pass  # (only the next notice's estimate is lost)


class _Announced:
    """The one-line notice (and the dots on a terminal) around one compilation."""

    def __init__(self, name, what):
        self.name, self.what, self.stream = name, what, _ANNOUNCE["stream"]
        self._stop, self._thread, self._t0 = None, None, 0.0

    def __enter__(self):
        self._t0 = time.perf_counter()
        if self.stream is None:
            return self
        import threading

        expected = _expected_compile_s(self.name)
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.stream.write(f"hoppercas: compiling {self.what} once (about {expected:.0f} s; later runs load it from "
                          f"{cache_directory()}; 'hoppercas build' compiles everything up front)"
                          + (" " if tty else "\n"))
        self.stream.flush()
        if tty:
            self._stop = threading.Event()

            def dots():
                while not self._stop.wait(1.0):
                    self.stream.write(".")
                    self.stream.flush()

            self._thread = threading.Thread(target=dots, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, kind, value, traceback):
        seconds = time.perf_counter() - self._t0
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self.stream.write(f" done in {seconds:.0f} s\n" if kind is None else " failed\n")
            self.stream.flush()
        if kind is None:
            _record_compile_s(self.name, seconds)
        return False
