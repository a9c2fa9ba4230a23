"""Find the system C compiler and build shared libraries from generated C.

The lowest floor of code generation: :mod:`hoppercas.codegen.cache` (used by the methods) and
:mod:`hoppercas.codegen.export` (which uses them) both build through here.
"""

from __future__ import annotations

import os
import shutil
import subprocess

__all__ = ["find_c_compiler", "compile_command", "compile_shared", "compiler_available"]


def find_c_compiler() -> str:
    """Path of the C compiler: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on the PATH."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise RuntimeError(f"no C compiler found (looked for {', '.join(candidates)}): install one "
                       f"(e.g. 'apt-get install gcc') or set CC to its path")


def compile_command(source: str, output: str, optimisation: str = "-O3") -> list:
    """The command line that compiles the generated C file ``source`` into the shared library ``output``."""
    return [find_c_compiler(), *optimisation.split(), "-fPIC", "-shared", source, "-o", output, "-lm"]


def compile_shared(source: str, output: str, optimisation: str = "-O3") -> str:
    """Compile a generated C file into a shared library; returns ``output``."""
    cmd = compile_command(source, output, optimisation)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compilation failed ({' '.join(cmd)}):\n{proc.stderr[-2000:]}")
    return output


def compiler_available() -> bool:
    """True if :func:`find_c_compiler` finds a C compiler."""
    try:
        find_c_compiler()
    except RuntimeError:
        return False
    return True
