"""Real-coded MATLAB-like genetic algorithm (toolkit.optimize.genetic)."""

import numpy as np
import pytest
from scipy.optimize import rosen

from toolkit.optimize.common import DEFAULT_BUDGET
from toolkit.optimize.genetic import (AdaptiveStep, blend_crossover, crossover_children, generation_count, ga,
                         mutation_successes)

D = 6
BOX = (np.full(D, -6.0), np.full(D, 6.0))
SEEDS = range(5)

# Best cost reached within DEFAULT_BUDGET (8000) evaluations with the default
# settings, on [-6, 6]^6. Over 30 seeds the worst runs reached 2.6e-14
# (sphere), 5.6 (Rosenbrock: still in the curved valley) and 8.0 (Rastrigin:
# a local minimum); median 4.7e-16, 2.5 and 4.0.
TOLERANCES = {
    "sphere": (lambda X: np.sum(X ** 2, axis=1), 1e-12),
    "rosenbrock": (lambda X: rosen(X.T), 6.5),
    "rastrigin": (lambda X: 10 * D + np.sum(X ** 2 - 10 * np.cos(2 * np.pi * X), axis=1), 10.0),
}


@pytest.mark.parametrize("name", TOLERANCES)
@pytest.mark.parametrize("seed", SEEDS)
def test_ga_reaches_the_stated_tolerance(name, seed):
    fun, tol = TOLERANCES[name]
    r = ga(fun, BOX, seed=seed)
    assert r.nfev == DEFAULT_BUDGET and r.fun < tol


def test_scattered_crossover_also_converges():
    r = ga(TOLERANCES["sphere"][0], BOX, seed=0, crossover="scattered")
    assert r.fun < 1e-2 and r.options["crossover"] == "scattered"


def test_defaults_are_recorded():
    r = ga(TOLERANCES["sphere"][0], BOX, budget=200, seed=0)
    assert r.options == dict(pop_size=50, elite_count=2, crossover_fraction=0.8,
                             crossover="blend", mutation="adaptive", mutation_scale=0.1,
                             adapt_factor=0.85, budget=200, target=None)
    r = ga(TOLERANCES["sphere"][0], BOX, budget=200, seed=0, mutation="gaussian")
    assert r.options["shrink"] == 1.0 and "adapt_factor" not in r.options


def test_generations_evaluate_pop_size_minus_elites():
    r = ga(TOLERANCES["sphere"][0], BOX, budget=50 + 3 * 48 + 5, seed=0)
    assert list(np.diff(r.history[:, 0])) == [48, 48, 48, 5]
    assert generation_count(3000, 50, 48) == 62 and generation_count(10, 50, 48) == 1


def test_elites_survive_unchanged():
    pops = []
    ga(TOLERANCES["rastrigin"][0], BOX, budget=500, seed=2,
       callback=lambda r: pops.append((r.population, r.population_fun)) and None)
    for (prev, fprev), (cur, fcur) in zip(pops, pops[1:]):
        best = np.argsort(fprev, kind="stable")[:2]
        assert np.array_equal(cur[:2], prev[best]) and np.array_equal(fcur[:2], fprev[best])


def test_crossover_children_split_and_selection_avoids_inf():
    rng = np.random.default_rng(0)
    pop = np.vstack([np.zeros((5, 2)), np.full((5, 2), 9.0)])
    f = np.r_[np.arange(5.0), np.full(5, np.inf)]
    tagged = []

    def mutate(parents):
        tagged.append(parents.shape[0])
        return parents + 0.5

    kids = crossover_children(rng, pop, f, 20, 0.8, "arithmetic", mutate)
    assert kids.shape == (20, 2) and tagged == [4]
    assert np.all(kids[:16] == 0.0) and np.all(kids[16:] == 0.5)  # no inf individual selected


def test_mutation_scale_shrinks_over_generations():
    def final_spread(shrink):
        r = ga(TOLERANCES["sphere"][0], BOX, budget=3000, seed=0, crossover_fraction=0.0,
               mutation="gaussian", shrink=shrink)
        return r.population.std(axis=0).mean()

    # Gaussian mutation only: the final spread about the optimum follows the mutation
    # scale, which the shrink schedule takes from 0.1 * 12 down to 1.2 / 62.
    full, half, none = final_spread(1.0), final_spread(0.5), final_spread(0.0)
    assert full < 0.2 * half and half < 0.7 * none


def test_adaptive_step_rule():
    c = AdaptiveStep(0.5)
    assert c.step == 1.0
    c.update([True, True, False, False, False])  # 2/5 > 1/5: grows, but never above 1
    assert c.step == 1.0
    c.update([False] * 5)
    assert c.step == 0.5
    c.update([True, False, False, False, False])  # exactly 1/5: unchanged
    assert c.step == 0.5
    c.update(np.zeros(0, bool))  # no judged mutation: unchanged
    assert c.step == 0.5
    c.update([True, True, False])
    assert c.step == 1.0
    c = AdaptiveStep(0.5, step_min=0.2)
    for _ in range(5):
        c.update([False])
    assert c.step == 0.2


def test_mutation_successes_skip_pairs_without_a_finite_cost():
    s = mutation_successes([1.0, np.inf, np.inf, 3.0, 2.0], [2.0, 1.0, np.inf, 2.0, np.inf])
    assert list(s) == [True, False, False, True]


def test_blend_crossover_spans_the_widened_interval():
    rng = np.random.default_rng(0)
    p1, p2 = np.zeros((20000, 3)), np.ones((20000, 3))
    kids = blend_crossover(rng, p1, p2)
    assert kids.min() >= -0.5 and kids.max() <= 1.5
    assert abs(np.mean((kids < 0) | (kids > 1)) - 0.5) < 0.01
    # random mating: the variance grows by 7/6 (the convex combination shrinks it to 2/3)
    pop = rng.normal(size=(40000, 2))
    kids = blend_crossover(rng, pop[:20000], pop[20000:])
    assert abs(kids.var() / pop.var() - 7 / 6) < 0.03


def test_generation_step_follows_the_mutation_successes():
    r = ga(TOLERANCES["sphere"][0], BOX, seed=0)
    h = r.step_history
    assert h.shape == (r.nit + 1,) and h[0] == h[1] == 1.0
    assert np.all((h > 0) & (h <= 1)) and h[-1] < 0.05
    # every change is one factor of adapt_factor
    ratio = h[1:] / h[:-1]
    assert np.all(np.isclose(ratio, 1) | np.isclose(ratio, 0.85) | np.isclose(ratio, 1 / 0.85)
                  | (h[1:] == 1.0))


# Badly scaled quadratic modelled on the PID costs: two coordinates (the "integral
# gains") 100 times narrower than the others, optimum off-centre (condition number 1e4).
SCALES = np.array([1.0, 0.01, 1.0, 1.0, 0.01, 1.0])
CENTRE = np.array([0.3, 0.002, 0.3, -0.3, -0.01, -0.5])


def badly_scaled(X):
    return np.sum(((X - CENTRE) / SCALES) ** 2, axis=1)


def test_adaptive_mutation_copes_with_a_badly_scaled_cost():
    # 10 seeds at 3000 evaluations: median 3e-4, worst 8e-4 with the defaults; the former
    # defaults (arithmetic crossover, Gaussian mutation with shrink) median 2.5, worst 7.
    new = [ga(badly_scaled, BOX, budget=3000, seed=s).fun for s in range(3)]
    old = [ga(badly_scaled, BOX, budget=3000, seed=s, crossover="arithmetic",
              mutation="gaussian").fun for s in range(3)]
    assert max(new) < 5e-3 and min(old) > 10 * max(new)


def test_bad_options_raise():
    for kw in (dict(pop_size=1), dict(elite_count=50), dict(crossover_fraction=1.5),
               dict(crossover="uniform"), dict(mutation="uniform"), dict(adapt_factor=1.0)):
        with pytest.raises(ValueError):
            ga(TOLERANCES["sphere"][0], BOX, **kw)
