"""Design NLPs: the worked examples against brute force, and the API's input checks."""

import importlib.util
import pathlib

import pytest

from hoppercas import Hopper, Material
from hoppercas.tasks.design import DesignProblem

EXAMPLES = pathlib.Path(__file__).resolve().parents[2] / "examples"


def _example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_min_insert_example_matches_brute_force():
    ex = _example("design_min_insert")
    result = ex.solve()
    assert result.success, result.message
    theta_bf, a_bf, _ = ex.brute_force()
    assert result.values["theta_w"] == pytest.approx(theta_bf, abs=1e-5)
    assert result.values["a"] == pytest.approx(a_bf, rel=1e-6)
    # both constraints active at the optimum, within IPOPT's interior-point tolerance
    assert result.values["R_order1"] == pytest.approx(ex.R_MIN, abs=1e-7)
    assert result.values["W_order1"] == pytest.approx(ex.W_MIN, abs=1e-7)
    assert result.recheck_r_star_gap <= 1e-7 and result.max_user_violation <= 1e-7


@pytest.mark.slow
def test_flattest_hopper_example_matches_bisection():
    ex = _example("design_flattest_hopper")
    result = ex.solve()
    assert result.success, result.message
    assert result.values["theta_w"] == pytest.approx(ex.brute_force(), abs=1e-5)
    assert result.values["W_over_R_order1"] == pytest.approx(ex.K, abs=1e-7)
    assert result.hopper.half_angle == pytest.approx(result.values["theta_w"])


def test_quantities_and_validation():
    m, h = Material(40, mu=0.2), Hopper(30)
    prob = DesignProblem(m, h, free={"theta_w": (20, 40)})
    for name in ("r_star", "R", "W", "W_over_R", "r_wall"):
        assert prob.quantity(name, 0) is not prob.quantity(name, 1)
    with pytest.raises(ValueError, match="quantity must be one of"):
        prob.quantity("height")
    with pytest.raises(ValueError, match="a constraint must be a CasADi relation"):
        prob.subject_to(True)
    with pytest.raises(ValueError, match="set an objective"):
        prob.solve()
    with pytest.raises(ValueError, match="free design variables must be among"):
        DesignProblem(m, h, free={"delta": (20, 30)})
    with pytest.raises(ValueError, match="lower < upper"):
        DesignProblem(m, h, free={"theta_w": (40, 20)})
    with pytest.raises(ValueError, match="half_angle must lie in"):
        DesignProblem(m, h, free={"theta_w": (10, 95)})
    with pytest.raises(ValueError, match="a must be > 0"):
        DesignProblem(m, h, free={"a": (-1, 2)})


@pytest.mark.slow
def test_an_active_bound_holds_exactly():
    """W/R falls with θW, so its maximum over θW in [15, 40] is at the lower bound: inside it (IPOPT's
    bound relaxation off), and re-checked by the shooting reference at the optimum."""
    prob = DesignProblem(Material(40, mu=0.2), Hopper(30), free={"theta_w": (15, 40)})
    prob.maximize(prob.W_over_R)
    result = prob.solve()
    assert result.success, result.message
    assert 15.0 <= result.values["theta_w"] <= 15.0 + 1e-7


@pytest.mark.slow
def test_one_built_problem_serves_many_materials():
    """The material is an Opti parameter: solving one built problem for another material gives the
    answer of a problem built for it (and both are re-checked by shooting)."""
    def problem(material):
        prob = DesignProblem(material, Hopper(30), free={"theta_w": (15, 40), "a": (0.2, 10)})
        prob.subject_to(prob.R >= 0.5)
        prob.subject_to(prob.W >= 0.4)
        prob.minimize(prob.a)
        return prob

    shared = problem(Material(40, mu=0.2))
    first = shared.solve()
    other = Material(38, mu=0.25)
    again = shared.solve(other)
    fresh = problem(other).solve()
    assert first.success and again.success and fresh.success, (again.message, fresh.message)
    assert again.values["a"] == pytest.approx(fresh.values["a"], rel=1e-7)
    assert again.values["theta_w"] == pytest.approx(fresh.values["theta_w"], rel=1e-7)
    # a = R + W/2 = 0.7 for any material (both constraints active); the half angle that achieves it differs
    assert abs(again.values["theta_w"] - first.values["theta_w"]) > 1e-3
    with pytest.raises(ValueError, match="material must be"):
        shared.solve("sand")


def _problem():
    return DesignProblem(Material(40, mu=0.2), Hopper(30), free={"theta_w": (15, 40), "a": (0.2, 10)})


@pytest.mark.parametrize("case", ["contradictory", "nan_objective", "unknown_option", "unreachable"])
def test_impossible_designs_end_in_a_status_not_an_error(case):
    """Contradictory or unreachable constraints, a NaN objective, an unknown IPOPT option: success=False with a
    Status and the cause named; no CasADi error escapes, and no value outside its bounds is reported."""
    from hoppercas import Status

    prob, options, budget = _problem(), None, 60.0
    if case == "contradictory":
        prob.subject_to(prob.W >= 0.4)
        prob.subject_to(prob.W <= 0.3)
        prob.minimize(prob.a)
    elif case == "nan_objective":
        prob.minimize(prob.a * float("nan"))
    elif case == "unknown_option":
        prob.minimize(prob.a)
        options = {"no_such_option": 1}
    else:
        prob.subject_to(prob.R >= 1e6)
        prob.minimize(prob.a)
        budget = 1.0  # IPOPT stops at the budget, or earlier with a failure of its own: either way, a status
    result = prob.solve(ipopt_options=options, budget_s=budget)
    assert not result.success and isinstance(result.status, Status)
    assert result.values == {} and result.hopper is None
    expected = {"contradictory": (Status.NOT_CONVERGED, "Infeasible_Problem_Detected"),
                "nan_objective": (Status.INVALID_INPUT, "NaN"),
                "unknown_option": (Status.INVALID_INPUT, "no_such_option"),
                "unreachable": (Status.NOT_CONVERGED, "IPOPT")}[case]
    assert result.status is expected[0] and expected[1] in result.message, result.message
    with pytest.raises(ValueError, match="budget_s"):
        prob.solve(budget_s=0)
