"""(mu/rho + lambda) evolution strategy with the 1/5th success rule (toolkit.optimize.evolution_strategy)."""

import numpy as np
import pytest
from scipy.optimize import rosen

from toolkit.optimize.common import DEFAULT_BUDGET
from toolkit.optimize.evolution_strategy import es, one_fifth_rule

D = 6
BOX = (np.full(D, -6.0), np.full(D, 6.0))
SEEDS = range(5)

# Best cost reached within DEFAULT_BUDGET (8000) evaluations with the default
# settings (mu = lam = 30, sigma0 = 0.5), on [-6, 6]^6. Over 30 seeds the worst
# runs reached 3.5e-12 (sphere), 2.2 (Rosenbrock: still in the curved valley)
# and 6.0 (Rastrigin: a local minimum); median 8.7e-13, 1.9 and 2.0.
TOLERANCES = {
    "sphere": (lambda X: np.sum(X ** 2, axis=1), 1e-10),
    "rosenbrock": (lambda X: rosen(X.T), 3.0),
    "rastrigin": (lambda X: 10 * D + np.sum(X ** 2 - 10 * np.cos(2 * np.pi * X), axis=1), 8.0),
}


@pytest.mark.parametrize("name", TOLERANCES)
@pytest.mark.parametrize("seed", SEEDS)
def test_es_reaches_the_stated_tolerance(name, seed):
    fun, tol = TOLERANCES[name]
    r = es(fun, BOX, seed=seed)
    assert r.nfev == DEFAULT_BUDGET and r.fun < tol


def test_defaults_are_recorded():
    r = es(TOLERANCES["sphere"][0], BOX, budget=100, seed=0)
    o = r.options
    used = tuple(o[k] for k in ("mu", "lam", "rho", "sigma0", "n_trials", "c"))
    assert used == (30, 30, 2, 0.5, 9, 0.817)
    assert list(np.diff(r.history[:, 0])) == [30, 30, 10] and r.history[0, 0] == 30


@pytest.mark.parametrize("seed", range(3))
def test_sigma_grows_on_a_linear_slope(seed):
    # All parents start at the centre of the box; 10 generations move them far
    # less than the distance to the bounds, so the slope is all they see.
    r = es(lambda X: X.sum(axis=1), BOX, seed=seed, sigma0=1e-3, x0=np.zeros((30, D)),
           budget=30 + 10 * 30)
    assert r.sigma_history[0] == 1e-3 and r.sigma_history[-1] > 20 * 1e-3
    assert np.abs(r.population).max() < 3
    assert np.mean(r.success_history[1:]) > 0.2


@pytest.mark.parametrize("seed", range(3))
def test_sigma_shrinks_near_an_optimum(seed):
    r = es(TOLERANCES["sphere"][0], BOX, seed=seed)
    assert r.sigma_history.shape == (r.nit + 1,) and r.sigma == r.sigma_history[-1]
    assert r.sigma < 1e-2 * 0.5
    assert np.all(r.sigma_history >= r.options["sigma_min"])


def test_sigma_stays_within_its_limits():
    r = es(lambda X: X.sum(axis=1), BOX, seed=0, x0=np.zeros((30, D)), sigma_max=2.0)
    assert r.sigma_history.max() <= 2.0
    r = es(lambda X: np.zeros(X.shape[0]), BOX, seed=0, sigma_min=0.1)  # never a success
    assert r.sigma == 0.1 and np.all(r.success_history[1:] == 0)


def test_one_fifth_rule_windows_and_carry_over():
    c = 0.817
    # 2 of 9 successes: > 1/5, sigma /= c; 1 of 9: < 1/5, sigma *= c; 3 trials carried over.
    trials = np.r_[[1, 1] + [0] * 7, [1] + [0] * 8, [1, 0, 1]].astype(bool)
    sigma, pending = one_fifth_rule(1.0, np.zeros(0, bool), trials, c=c)
    assert sigma == pytest.approx(1.0) and list(pending) == [True, False, True]
    sigma, pending = one_fifth_rule(sigma, pending, np.zeros(6, bool), c=c)
    assert sigma == pytest.approx(1 / c) and pending.size == 0
    sigma, pending = one_fifth_rule(1.0, np.zeros(0, bool), np.zeros(5, bool), c=c)
    assert sigma == 1.0 and pending.size == 5  # no complete window yet
    sigma, _ = one_fifth_rule(1.0, np.zeros(0, bool), np.zeros(18, bool), c=c)
    assert sigma == pytest.approx(c * c)
    sigma, _ = one_fifth_rule(1.0, np.zeros(0, bool), np.r_[1, 0, 0, 0, 0].astype(bool),
                              n_trials=5, c=c)
    assert sigma == 1.0  # exactly 1/5: unchanged


def test_plus_selection_never_loses_a_parent_rank():
    sorted_costs = []
    es(TOLERANCES["rastrigin"][0], BOX, seed=1, budget=900,
       callback=lambda r: sorted_costs.append(np.sort(r.population_fun)) and None)
    for prev, cur in zip(sorted_costs, sorted_costs[1:]):
        assert np.all(cur <= prev)


def test_trials_without_a_finite_cost_are_not_counted():
    # inf everywhere except x_0 > 5.5: until a finite cost is seen sigma stays at sigma0
    def fun(X):
        return np.where(X[:, 0] > 5.5, np.sum(X ** 2, axis=1), np.inf)

    r = es(fun, BOX, seed=0, budget=30 + 20 * 30, x0=np.full((30, D), -3.0))
    first = np.flatnonzero(np.isfinite(r.history[:, 1]))
    blind = r.sigma_history[: first[0] + 1] if first.size else r.sigma_history
    assert np.all(blind == 0.5) and np.all(np.isnan(r.success_history[1: len(blind)]))


def test_population_scaling_copes_with_a_badly_scaled_cost():
    # Two coordinates 100 times narrower than the others (condition number 1e4), as the
    # integral gains of the PID costs. 10 seeds at 3000 evaluations: median 9e-3, worst
    # 2e-2 with the default scaling; isotropic, median 2.2, worst 7.6.
    scales = np.array([1.0, 0.01, 1.0, 1.0, 0.01, 1.0])
    centre = np.array([0.3, 0.002, 0.3, -0.3, -0.01, -0.5])

    def fun(X):
        return np.sum(((X - centre) / scales) ** 2, axis=1)

    new = [es(fun, BOX, budget=3000, seed=s).fun for s in range(3)]
    old = [es(fun, BOX, budget=3000, seed=s, scaling="isotropic").fun for s in range(3)]
    assert max(new) < 0.1 and min(old) > 5 * max(new)
    assert es(fun, BOX, budget=100, seed=0).options["scaling"] == "population"


def test_success_counts_against_the_worse_parent_by_default():
    sphere = TOLERANCES["sphere"][0]
    worse = es(sphere, BOX, seed=0, budget=1500)
    better = es(sphere, BOX, seed=0, budget=1500, success_parent="better")
    assert worse.options["success_parent"] == "worse"
    assert better.options["success_parent"] == "better"
    # an offspring beats the worse of two parents more often than the better one
    assert np.nanmean(worse.success_history[1:]) > np.nanmean(better.success_history[1:])


def test_sigma_is_scaled_by_the_bound_width():
    wide = (BOX[0] * 100, BOX[1] * 100)
    a = es(lambda X: np.sum(X ** 2, axis=1), BOX, seed=0, budget=300)
    b = es(lambda X: np.sum((X / 100) ** 2, axis=1), wide, seed=0, budget=300)
    assert np.allclose(b.x / 100, a.x) and np.allclose(a.sigma_history, b.sigma_history)


def test_bad_options_raise():
    for kw in (dict(mu=1), dict(lam=0), dict(sigma0=0.0), dict(c=1.2), dict(scaling="diagonal"),
               dict(success_parent="both")):
        with pytest.raises(ValueError):
            es(TOLERANCES["sphere"][0], BOX, **kw)
