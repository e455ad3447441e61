"""Differential evolution (scipy's) behind the package's optimizer signature."""

import warnings

import numpy as np
import pytest

import toolkit
from toolkit.optimize import cmaes, de


@pytest.fixture(scope="module")
def wb_problem():
    return toolkit.Problem("WB", backend="vm")


@pytest.mark.slow
def test_de_budget_and_seed(wb_problem, check_run):
    r = de(wb_problem.cost_batch, wb_problem.bounds, budget=360, seed=5)
    check_run(r, 360)
    assert r.nfev == 360 and r.algorithm == "de" and r.seed == 5
    assert wb_problem.cost(r.x) == pytest.approx(r.fun, rel=1e-12)
    again = de(wb_problem.cost_batch, wb_problem.bounds, budget=360, seed=5)
    np.testing.assert_array_equal(again.x, r.x)
    np.testing.assert_array_equal(again.history, r.history)
    other = de(wb_problem.cost_batch, wb_problem.bounds, budget=360, seed=6)
    assert not np.array_equal(other.x, r.x)
    with pytest.raises(ValueError, match="budget"):
        de(wb_problem.cost_batch, wb_problem.bounds, budget=10, seed=1)


def test_callback_stops_de_and_cmaes(wb_problem):
    seen = []
    for f in (de, cmaes):
        seen.clear()
        r = f(wb_problem.cost_batch, wb_problem.bounds, budget=2000, seed=1,
              callback=lambda res: seen.append(res.nfev) or len(seen) >= 3)
        assert len(seen) == 3 and r.nfev == seen[-1] < 2000
        assert r.message == "Stopped by the callback." and not r.success


def test_de_huge_costs_print_no_numpy_warning():
    # unstable members have huge costs: the std in scipy's convergence test overflows; no
    # warning must reach the console, the result must be the same, and the cost's own
    # warnings must still reach it
    def huge(X):
        X = np.atleast_2d(X)
        return 1e200 * (1.0 + X[:, 0] ** 2)

    bounds = [(-1.0, 1.0), (-1.0, 1.0)]
    with np.errstate(over="ignore", invalid="ignore"):
        quiet = de(huge, bounds, budget=200, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = de(huge, bounds, budget=200, seed=3)
    np.testing.assert_array_equal(r.x, quiet.x)
    assert r.fun == quiet.fun and r.nfev == quiet.nfev

    def overflowing(X):
        return np.square(np.full(np.atleast_2d(X).shape[0], 1e200))

    with pytest.warns(RuntimeWarning, match="overflow"):
        de(overflowing, bounds, budget=200, seed=3)
