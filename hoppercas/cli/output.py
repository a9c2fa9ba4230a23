"""What the commands print and where they write: JSON, the first line of a table, output folders."""

from __future__ import annotations

import json
import math
import os
import sys

from hoppercas.status import Status

__all__ = ["STATUS_KEYS", "describe", "json_safe", "print_json", "make_folders", "folder_of"]

#: The keys every JSON output carries (README, "Methods, the ladder, one status").
STATUS_KEYS = ("status", "status_name", "answered_by", "attempts")


def describe(command, material, hopper) -> str:
    """The first line of a human-readable output: what was computed for which parameters."""
    insert = ("" if material.insert_mu == material.mu else
              f", insert wall friction = {material.insert_wall_friction:g} deg")
    return (f"hoppercas {command}: delta = {material.delta:g} deg, wall friction = {material.wall_friction:g} deg "
            f"(mu = {material.mu:.6g}){insert}, half angle = {hopper.half_angle:g} deg, a = {hopper.a:g}")


def json_safe(value):
    """``value`` with every non-finite float (in lists and dicts too) replaced by None (JSON's null)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    return value


def print_json(out: dict, result, answered=None) -> None:
    """Print ``out`` as one JSON object that carries :data:`STATUS_KEYS`.

    Parameters
    ----------
    out : dict
        The command's JSON object; keys it has are kept as they are.
    result : StatusResult
        Gives ``status`` and ``status_name`` where ``out`` lacks them.
    answered : object, optional
        Gives ``answered_by`` and ``attempts`` where ``out`` lacks them (default ``result``; the design
        check passes its sizing, the solve that answered).
    """
    answered = result if answered is None else answered
    out = dict(out)
    out.setdefault("status", int(result.status))
    out.setdefault("status_name", Status(int(result.status)).name)
    out.setdefault("answered_by", getattr(answered, "answered_by", "") or "")
    out.setdefault("attempts", [a.as_dict() for a in getattr(answered, "attempts", ())])
    print(json.dumps(json_safe(out)))


def make_folders(*directories) -> None:
    """The one rule for missing output folders: create them (after the inputs are checked), and say so."""
    from hoppercas.files import make_directories

    for directory in directories:
        created = make_directories(directory)
        if created is not None:
            print(f"hoppercas: created directory {created}", file=sys.stderr)


def folder_of(path) -> str:
    """The absolute folder of the file ``path``."""
    return os.path.dirname(os.path.abspath(path))
