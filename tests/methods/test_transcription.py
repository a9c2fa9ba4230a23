"""The multiple-shooting transcription: structure, index maps, validation, integrator order."""

import numpy as np
import pytest

from hoppercas.model.stages import stage
from hoppercas.methods.transcription import MultipleShooting


@pytest.mark.parametrize("name", ["order0", "order1", "velocity", "monolithic"])
def test_nlp_is_square_and_index_maps_cover_everything(name):
    st = stage(name)
    tr = MultipleShooting(N=5, substeps=2).transcribe(st)
    assert tr.nlp["g"].numel() == tr.n_x == st.n_unknown * 6
    assert sorted(tr.unknown_index().ravel()) == list(range(tr.n_x))
    assert tr.unknown_index().shape == (st.n_unknown, 6)
    assert tr.known_index().shape == (st.unknown.start, 6)
    assert tr.continuity == slice(0, st.n_unknown * 5) and tr.bc.stop == tr.nlp["g"].numel()
    assert tr.s_dense.size == 5 * 2 + 1


def test_pack_round_trip():
    tr = MultipleShooting(N=3, substeps=1).transcribe(stage("order1"))
    known = np.arange(8.0).reshape(2, 4)
    p = tr.pack_parameters([1, 2, 3, 4, 5], known)
    np.testing.assert_array_equal(p[:5], [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(p[tr.known_index()], known)
    u = np.arange(8.0).reshape(2, 4) + 100
    np.testing.assert_array_equal(tr.pack_unknowns(u)[tr.unknown_index()], u)


@pytest.mark.parametrize("kwargs,needle", [
    ({"N": 0}, "N must be an integer >= 1"),
    ({"N": 2.5}, "N must be an integer"),
    ({"substeps": 0}, "substeps must be"),
    ({"integrator": "euler"}, "integrator must be one of"),
    ({"degree": 12}, "degree must be <= 9"),
    ({"rtol": 1.0}, "rtol must be"),
])
def test_validation(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        MultipleShooting(**kwargs)


@pytest.mark.parametrize("integrator,substeps,expected_order", [("rk4", 1, 4), ("collocation", 1, 4)])
def test_interval_integrator_order(integrator, substeps, expected_order):
    """One interval's end state vs a tight CVODES step: error ∝ h^order (collocation degree 2: order 4)."""
    st = stage("order1")
    p = np.radians([40, 0, 0, 35, 0]); p[1:3] = 0.3; p[4] = 1.0
    x = np.array([0.9, -0.5, -0.1, 0.2])
    errors = []
    for N in (8, 16, 32):
        ref = MultipleShooting(N=N, integrator="cvodes", substeps=1, rtol=1e-13).interval(st)(x, 0.0, p)
        got = MultipleShooting(N=N, integrator=integrator, substeps=substeps, degree=2).interval(st)(x, 0.0, p)
        errors.append(float(np.max(np.abs(np.asarray(got - ref)))))
    # local error of a one-step method of order q is O(h^(q+1))
    slopes = np.diff(np.log(errors)) / np.log(0.5)
    assert np.all(np.abs(slopes - (expected_order + 1)) < 0.6), (errors, slopes)


def test_graded_nodes_stay_distinct_at_phi_equal_delta():
    """At Φ = δ (D_w = 0: no solution) the graded map must not put every node on a wall."""
    import numpy as np

    from hoppercas import Hopper, Material
    from hoppercas.methods.ipopt import GRADED_TRANSCRIPTION
    from hoppercas.model.parameters import parameter_vector

    for phi in (30.0, 29.99):
        s = GRADED_TRANSCRIPTION.s_of_nodes(np.linspace(0, 1, 241), parameter_vector(Material(30, wall_friction=phi),
                                                                                Hopper(30)))
        assert np.all(np.isfinite(s)) and np.all(np.diff(s) > 0) and s[0] == 0 and s[-1] == 1, (phi, s[:3])
