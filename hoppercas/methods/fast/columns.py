"""Small helpers of MX columns: stacking rows, reading an output of a packed column, finiteness, packing outputs with their layout."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["uniform_grid"]


def stack_rows(*parts):
    """``ca.vertcat(*parts)`` of MX matrices with the same number of columns, as one nonzero assignment
    per part: CasADi stacks matrices of several columns by transposing each part and the result
    (three passes and two temporaries), which for the stage values of a chain [rows, 7 steps] costs
    about as much as a block's boundary conditions."""
    columns = {x.size2() for x in parts}
    if len(columns) != 1:
        raise RuntimeError(f"stack_rows needs parts with one number of columns, got {sorted(columns)}")
    n = columns.pop()
    parts = [x for x in parts if x.size1() > 0]
    if not parts:
        return ca.MX(0, n)
    if len(parts) == 1 or n == 1:
        return ca.vertcat(*parts)
    out = ca.MX.zeros(sum(x.size1() for x in parts), n)
    row = 0
    for x in parts:
        out[row:row + x.size1(), :] = x
        row += x.size1()
    return out


def packed_field(packed, layout, name):
    """The entries of output ``name`` in a packed column (``layout``: name → (offset, size, shape))."""
    offset, size, _ = layout[name]
    return packed[offset:offset + size]


def all_finite(*values):
    """1 if every entry is finite (NaN and inf compare false), as an MX scalar."""
    total = sum(ca.sum1(ca.vec(v)) for v in values)
    return ca.fabs(total) < math.inf


def uniform_grid(steps):
    return ca.DM(np.linspace(0.0, 1.0, steps + 1)).T


def pack_outputs(outputs: dict):
    """(one packed column of the outputs, their layout: name → (offset, size, shape))."""
    layout, offset = {}, 0
    for name, value in outputs.items():
        layout[name] = (offset, value.numel(), value.shape if value.shape[1] > 1 else (value.shape[0],))
        offset += value.numel()
    return ca.vertcat(*[ca.vec(value) for value in outputs.values()]), layout
