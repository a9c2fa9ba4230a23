"""The fast path near Φ = δ, where a wall value of ψ⁰ lies next to the stress singularity (3.20):
D_w = cos 2ψ_w + sin δ < 0.1 (docs/sizing.md, "Near Φ = δ").

The fast path does not answer these designs: the stress has a wall layer, and the corrected
downstream characteristic turns nearly radial just beyond the hopper wall, finer than its fixed RK6
steps (48, refined to 96) resolve.  It declines them as NOT_CONVERGED with that reason, never with a
physical verdict (a BREAKDOWN read off under-resolved fields would stop the ladder's IPOPT rungs,
which answer these designs), and without changing any other design.  The safeguarded order-0
Newton that lets the fast path answer a part of the band D_w = 0.1 … 0.5 is tested as a block here
(it is off in the compiled path, settings.SAFEGUARD_ORDER0).
"""

import numpy as np
import pytest

from hoppercas import Hopper, Material, Status, size_insert
from hoppercas.methods.fast import AS_STATUS, FastSizing, FixedStepShooting
from hoppercas.model.equations import NEAR_SINGULAR_D, wall_determinant
from hoppercas.model.parameters import parameter_vector

#: (δ, Φ, θW), degrees: Φ from 0.01° to 0.1° below δ.
DESIGNS = ((40, 39.99, 30), (22.5, 22.49, 30), (40, 39.9, 30), (30, 29.95, 30), (50, 49.9, 40), (40, 39.95, 35))


def _ids(design):
    return "d{}_phi{}_tw{}".format(*design)


@pytest.fixture(scope="module")
def fast():
    return FastSizing("stress")


@pytest.mark.parametrize("design", DESIGNS, ids=_ids)
def test_declined_near_the_singular_wall(fast, design):
    delta, phi, theta_w = design
    p = parameter_vector(Material(delta, wall_friction=phi), Hopper(theta_w))
    d_w = float(wall_determinant(*p[:3]))
    assert 0 < d_w < NEAR_SINGULAR_D
    out = fast.solve(p)
    assert out.status_name == "DECLINED" and AS_STATUS[out.status] is Status.NOT_CONVERGED, out.reason
    assert out.reason.startswith("declined near the stress singularity (3.20) at a wall"), out.reason
    assert f"here D_w = {d_w:.3g}" in out.reason
    assert np.all(np.isnan(out.W_over_R))


@pytest.mark.parametrize("design", DESIGNS[:2], ids=_ids)
def test_fast_only_reports_the_decline(design):
    """``method="fast-only"`` gives the decline (not a breakdown): the status the ladder goes on from."""
    delta, phi, theta_w = design
    res = size_insert(Material(delta, wall_friction=phi), Hopper(theta_w), method="fast-only")
    assert res.status.name == "NOT_CONVERGED", res.message
    assert "stress singularity" in res.message


def test_the_vm_reports_a_failed_call():
    """In CasADi's VM (no compiler) a call stops where a linear solve meets a non-finite matrix; it is
    reported NON_FINITE (before: a column of zeros, read as OK with W/R = 0)."""
    vm = FastSizing("stress", FixedStepShooting(compiled=False))
    p = parameter_vector(Material(40, wall_friction=39.99), Hopper(30))
    values = vm.function.outcome_values(vm.function.default_guess(p), p, 1e-8, 1e-12)
    assert values["status"] != 0
    out = vm.solve(p)
    assert out.status != 0 and np.all(np.isnan(out.W_over_R)), out.reason


def test_the_safeguarded_order0_newton(monkeypatch):
    """The order-0 block with the safeguard (``SAFEGUARD_ORDER0``, off in the compiled path: see
    settings.py) on δ = 40°, Φ = 39°, θW = 30° from the boundary-value guess (ln σ⁰(θ1) = 0), 48
    uniform steps: plain Newton stops after one tiny step with the residual at 0.49 (its full steps
    land below the critical σ⁰(θ1), where the sweep leaves the band |ψ⁰| < π/4 + δ/2); safeguarded,
    it converges."""
    from hoppercas.methods.fast import newton
    from hoppercas.methods.fast.scheme import STAGES

    p = parameter_vector(Material(40, wall_friction=39), Hopper(30))
    args = ([0.0], np.linspace(0, 1, 49), np.zeros((0, STAGES * 48)), np.zeros((0, 1)), np.zeros((0, 1)), p)
    monkeypatch.setattr(newton, "SAFEGUARD_ORDER0", False)
    plain = newton.block_solver.__wrapped__("order0", 48, 10)(*args)
    monkeypatch.setattr(newton, "SAFEGUARD_ORDER0", True)
    safe = newton.block_solver.__wrapped__("order0", 48, 10)(*args)
    assert np.abs(np.array(plain[1])).max() > 0.1
    assert np.abs(np.array(safe[1])).max() <= 1e-10
