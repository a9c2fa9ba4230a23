"""Compile one generated C file into the cache, detached from the process that asked for it.

Run as a script (``python background.py SPEC``), never imported by the package at run time: it
uses the standard library only, so it starts in milliseconds and outlives its parent.  SPEC is a
JSON file written by :func:`hoppercas.codegen.cache.keyed_library`:

``command``
    the compiler's command line (its output is ``partial``);
``partial``, ``library``
    the library is compiled to ``partial``, then renamed to ``library`` (another process never
    loads a half-written file);
``sidecar``, ``entry``
    once the library is in place, ``entry`` with the library's sha256 is written to ``sidecar``
    (renamed into place too): the sidecar is what a later process looks for, so it never names a
    missing or partial library;
``source``, ``lock``
    the generated C and the lock file, removed at the end whatever happened (with SPEC and the
    scratch directory holding them).

A failed compile leaves no sidecar: the next process compiles again, in the foreground, and reports
the compiler's message there.
"""

import hashlib
import json
import os
import subprocess
import sys


def _write_atomically(path, text):
    partial = f"{path}.{os.getpid()}.tmp"
    with open(partial, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(partial, path)


def run(spec_path: str) -> int:
    """Compile as ``spec_path`` says; returns the compiler's exit code (0: the sidecar is written)."""
    with open(spec_path, encoding="utf-8") as fh:
        spec = json.load(fh)
    try:
        code = subprocess.run(spec["command"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL).returncode
        if code == 0:
            os.replace(spec["partial"], spec["library"])
            with open(spec["library"], "rb") as fh:
                entry = dict(spec["entry"], library_sha256=hashlib.sha256(fh.read()).hexdigest())
            _write_atomically(spec["sidecar"], json.dumps(entry, indent=1))
        return code
    finally:
        for path in (spec["partial"], spec["source"], spec["lock"], spec_path):
            try:
                os.remove(path)
            except OSError:
                pass
        try:
            os.rmdir(os.path.dirname(os.path.abspath(spec_path)))  # the scratch directory, now empty
        except OSError:
            pass


if __name__ == "__main__":
    sys.exit(run(sys.argv[1]))
