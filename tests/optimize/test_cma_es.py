"""CMA-ES (the cma package) behind the package's optimizer signature."""

import numpy as np
import pytest

import toolkit
from toolkit.optimize import cmaes


@pytest.fixture(scope="module")
def wb_problem():
    return toolkit.Problem("WB", backend="vm")


@pytest.mark.slow
def test_cmaes_budget_and_seed(wb_problem, check_run):
    pytest.importorskip("cma")
    state = np.random.get_state()
    r = cmaes(wb_problem.cost_batch, wb_problem.bounds, budget=400, seed=5)
    assert np.array_equal(np.random.get_state()[1], state[1])     # global numpy state restored
    check_run(r, 400)
    assert r.algorithm == "cmaes" and r.seed == 5 and r.options["popsize"] == 9
    assert wb_problem.cost(r.x) == pytest.approx(r.fun, rel=1e-12)
    again = cmaes(wb_problem.cost_batch, wb_problem.bounds, budget=400, seed=5)
    np.testing.assert_array_equal(again.x, r.x)
    np.testing.assert_array_equal(again.history, r.history)
    other = cmaes(wb_problem.cost_batch, wb_problem.bounds, budget=400, seed=6)
    assert not np.array_equal(other.x, r.x)
    # a budget that is not a multiple of the population: the last generation is truncated
    short = cmaes(wb_problem.cost_batch, wb_problem.bounds, budget=40, seed=1)
    assert short.nfev == 40
