"""Compile CasADi Functions to C once and load them back, with a content-addressed disk cache.

CasADi's own ``jit`` option recompiles in every process.  Here the generated C is hashed
(with the compiler and its flags), compiled into ``<cache>/<hash>.so`` the first time, and
loaded with ``casadi.external`` afterwards, so a second process pays only for code
generation.  The cache directory is ``$HOPPERCAS_CACHE_DIR``, else ``~/.cache/hoppercas``
(a temporary directory if neither is writable).  A cached library is keyed by the full C
source, so a change of the equations can never load a stale one.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from dataclasses import dataclass

import casadi as ca

from hoppercas.codegen.compiler import compile_shared, compiler_available, find_c_compiler

__all__ = ["CompiledLibrary", "compile_functions", "cache_directory", "compiler_available"]

#: -O3 (no -ffast-math: the fast path's NaN and inf checks need IEEE arithmetic).  Measured on the
#: order-1 fast path: 8-10 % faster calls than -O1 (0.191 against 0.207 ms on five designs) for about
#: the same compile time (6.3 s; the order-2 Function 15 s against 12 s).  CasADi's helpers
#: (casadi_sq, casadi_fmin, casadi_copy, ...) are global functions, called through the PLT: hidden
#: (only the CASADI_SYMBOL_EXPORT entry points, which GCC_HASCLASSVISIBILITY marks, stay visible),
#: the small ones are inlined.  Measured on the order-2 Function by examples/compile_flags.py (median
#: over the sizing designs of problems/, warm, fastest of 60 calls each, alternating processes):
#: 377–381 µs at -O3, 331–368 µs with these flags over six runs, identical numbers; with
#: -finline-functions allowed as well no clear further gain (343–365 µs) for 24 s of compilation
#: instead of about 17 s (-O3: 15 s).  The order-1 Function is unchanged in speed (195 µs).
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


def compile_functions(functions, name: str, flags: str = DEFAULT_FLAGS) -> CompiledLibrary:
    """Generate C for ``functions`` (sequence of ``casadi.Function``), compile once, load.

    Raises ``RuntimeError`` (with the compiler's message) if no compiler is found or
    compilation fails.
    """
    t0 = time.perf_counter()
    compiler = find_c_compiler()
    with tempfile.TemporaryDirectory(prefix="hoppercas_gen_") as tmp:
        cg = ca.CodeGenerator(f"{name}.c")
        for f in functions:
            cg.add(f)
        cg.generate(os.path.join(tmp, ""))
        source_path = os.path.join(tmp, f"{name}.c")
        with open(source_path, "rb") as fh:
            source = fh.read()
        key = hashlib.sha256(source + compiler.encode() + flags.encode() + ca.__version__.encode()).hexdigest()[:20]
        library = os.path.join(cache_directory(), f"{name}_{key}.so")
        cached = os.path.exists(library)
        if not cached:
            # compile next to the final path, then rename: another process never loads a half-written file
            partial = f"{library}.{os.getpid()}.tmp"
            compile_shared(source_path, partial, flags)
            os.replace(partial, library)
    loaded = {f.name(): ca.external(f.name(), library) for f in functions}
    return CompiledLibrary(functions=loaded, path=library, cached=cached, build_time_s=time.perf_counter() - t0)
