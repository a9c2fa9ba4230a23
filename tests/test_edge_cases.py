"""The edge designs of issue 18 (problems/edge.toml): the default method answers wherever the shooting
reference does, with the same value (relative 1e-8), and gives the reference's status elsewhere."""

import pytest

from hoppercas import size_insert
from hoppercas.testing import family, rel_error

EDGE = family("edge")


@pytest.mark.slow
@pytest.mark.parametrize("scenario", EDGE, ids=lambda s: s.name)
def test_auto_agrees_with_the_reference(scenario):
    kind = "velocity" if "size_velocity" in scenario.tasks else "stress"
    m, h = scenario.build()
    ref = size_insert(m, h, characteristics=kind, method="shooting")
    res = size_insert(m, h, characteristics=kind)
    assert res.status is ref.status, (res.status.name, res.message, ref.status.name, ref.message)
    for key in ("W_over_R_order0", "W_over_R_order1"):
        a, b = getattr(res, key), getattr(ref, key)
        assert (a is None) == (b is None), key
        if a is not None:
            assert rel_error(a, b) <= 1e-8, (key, a, b)
