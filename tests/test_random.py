"""Randomised tests (seeded) over the valid parameter box and over invalid inputs."""

import math

import numpy as np
import pytest

from hoppercas import Hopper, Material, solve_shooting
from hoppercas.tasks.sizing import size_insert
from hoppercas.methods.ipopt import solve_nlp

RNG = np.random.default_rng(20261212)
VALID = [dict(delta=float(d), wall_friction=float(f * d), half_angle=float(t), a=float(a))
         for d, f, t, a in zip(RNG.uniform(20, 45, 10), RNG.uniform(0, 0.9, 10), RNG.uniform(15, 45, 10),
                               RNG.uniform(0.5, 3, 10))]


def _build(kw):
    return Material(kw["delta"], wall_friction=kw["wall_friction"]), Hopper(kw["half_angle"], a=kw["a"])


@pytest.mark.slow
@pytest.mark.parametrize("kw", VALID, ids=lambda kw: "d{delta:.1f}_f{wall_friction:.1f}_t{half_angle:.1f}".format(**kw))
def test_methods_agree_or_fail_alike(kw):
    m, h = _build(kw)
    a, b = solve_shooting(m, h, "order1"), solve_nlp(m, h, "order1")
    assert a.success == b.success, (a.message, b.message)
    if a.success:
        th = np.linspace(-h.half_angle, h.half_angle, 41)
        assert np.max(np.abs(a.state(th) - b.state(th))) <= 1e-7
    sa, sb = size_insert(m, h, method="shooting"), size_insert(m, h, method="nlp")
    for order in (0, 1):
        va, vb = getattr(sa, f"W_over_R_order{order}"), getattr(sb, f"W_over_R_order{order}")
        assert (va is None) == (vb is None), (order, sa.message, sb.message)
        if va is not None:
            assert va == pytest.approx(vb, abs=1e-8)


INVALID = [
    ("delta", lambda v: Material(v, wall_friction=0.0), [-5.0, 0.0, 90.0, 91.0, math.nan, math.inf]),
    ("wall_friction", lambda v: Material(30.0, wall_friction=v), [-0.1, 30.01, 45.0, math.nan]),
    ("mu", lambda v: Material(30.0, mu=v), [-1.0, 0.58, 2.0, math.inf]),
    ("insert_mu", lambda v: Material(30.0, mu=0.1, insert_mu=v), [-0.5, 0.6]),
    ("half_angle", lambda v: Hopper(v), [0.0, -10.0, 90.0, 120.0, math.nan]),
    ("a", lambda v: Hopper(30.0, a=v), [0.0, -1.0, math.inf]),
]


@pytest.mark.parametrize("name,make,values", INVALID, ids=[c[0] for c in INVALID])
def test_invalid_inputs_name_the_parameter(name, make, values):
    extra = list(RNG.uniform(-1e3, -1e-3, 2)) if name in ("a", "mu") else []
    for v in values + extra:
        with pytest.raises(ValueError, match=rf"^{name} "):
            make(v)
