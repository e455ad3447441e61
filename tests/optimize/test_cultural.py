"""GA-based cultural algorithm (toolkit.optimize.cultural): convergence and belief-space invariants."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.optimize import rosen

from toolkit.optimize.cultural import (accept, ca, directed_mutation, force_back, force_back_region,
                         normative_bounds, situational_mutation, update_situational)
from toolkit.optimize.common import DEFAULT_BUDGET

D = 6
BOX = (np.full(D, -6.0), np.full(D, 6.0))
SEEDS = range(5)

# Best cost reached within DEFAULT_BUDGET (8000) evaluations with the default
# settings, on [-6, 6]^6. Over 30 seeds the worst runs reached 6.2e-18
# (sphere), 4.8 (Rosenbrock: still in the curved valley) and 11.9 (Rastrigin:
# a local minimum); median 8.2e-19, 1.7 and 4.5.
TOLERANCES = {
    "sphere": (lambda X: np.sum(X ** 2, axis=1), 1e-15),
    "rosenbrock": (lambda X: rosen(X.T), 6.0),
    "rastrigin": (lambda X: 10 * D + np.sum(X ** 2 - 10 * np.cos(2 * np.pi * X), axis=1), 14.0),
}


@pytest.mark.parametrize("name", TOLERANCES)
@pytest.mark.parametrize("seed", SEEDS)
def test_ca_reaches_the_stated_tolerance(name, seed):
    fun, tol = TOLERANCES[name]
    r = ca(fun, BOX, seed=seed)
    assert r.nfev == DEFAULT_BUDGET and r.fun < tol


def test_literal_margin_zero_runs_and_contracts():
    r = ca(TOLERANCES["sphere"][0], BOX, seed=0, margin=0.0)
    lo, hi = r.belief["normative"]
    assert np.array_equal(r.belief["region"][0], lo) and np.array_equal(r.belief["region"][1], hi)
    assert np.all(hi - lo < 1e-3)


def trace(fun, seed, budget=1500, **kw):
    """Results seen by the callback, one per generation."""
    seen = []
    ca(fun, BOX, seed=seed, budget=budget, callback=lambda r: seen.append(r) and None, **kw)
    return seen


@pytest.mark.parametrize("name", TOLERANCES)
def test_belief_space_invariants_every_generation(name):
    fun = TOLERANCES[name][0]
    seen = trace(fun, seed=1)
    best_so_far = np.inf
    for k, r in enumerate(seen):
        b = r.belief
        lo, hi = b["normative"]
        rlo, rhi = b["region"]
        # normative knowledge spans the accepted individuals, inside the region, inside the box
        assert np.all(b["accepted"] >= lo) and np.all(b["accepted"] <= hi)
        assert np.all(rlo <= lo) and np.all(hi <= rhi)
        assert np.all(BOX[0] <= rlo) and np.all(rhi <= BOX[1]) and np.all(lo < hi)
        # accepted individuals come from the population and are about the best quarter
        assert len(b["accepted"]) == int(np.ceil(0.25 * len(r.population)))
        pop_rows = {tuple(x) for x in r.population}
        assert all(tuple(x) in pop_rows for x in b["accepted"])
        # situational knowledge: the best distinct individuals seen so far, best first
        best_so_far = min(best_so_far, r.population_fun.min())
        assert b["situational_fun"][0] == best_so_far == r.fun
        assert np.array_equal(b["situational"][0], r.x)
        assert np.all(np.diff(b["situational_fun"]) >= 0) and len(b["situational"]) == 3
        assert len({tuple(x) for x in b["situational"]}) == 3
        assert np.allclose(fun(b["situational"]), b["situational_fun"])
        if k:
            # every child was forced back into the region of the previous generation
            plo, phi = seen[k - 1].belief["region"]
            kids = r.population[2:]
            assert np.all(kids >= plo) and np.all(kids <= phi)


def test_accept_samples_the_best_and_ranks_non_finite_last():
    rng = np.random.default_rng(0)
    f = np.r_[np.arange(12.0), np.full(8, np.inf)]
    # rank weights 1/sqrt(rank) over all 20: the best is drawn with probability
    # 5 * 1 / sum(1/sqrt(r)) = 0.71, the 8 non-finite ones 1 or 2 times (expectation 1.4)
    drawn_best = 0
    for _ in range(200):
        idx = accept(rng, f, 0.25)
        assert idx.size == 5 and np.sum(np.isinf(f[idx])) in (1, 2)
        drawn_best += 0 in idx
    assert 0.6 < drawn_best / 200 < 0.8
    assert accept(rng, np.full(4, np.inf)).size == 0
    # one finite individual among 20: the accepted set is not just that one, so the
    # normative interval does not collapse onto it
    f = np.r_[1.0, np.full(19, np.inf)]
    idx = accept(rng, f, 0.25)
    assert 0 in idx and len(set(idx.tolist())) == 5


@settings(max_examples=50)
@given(hnp.arrays(float, st.tuples(st.integers(1, 10), st.just(3)),
                  elements=st.floats(-6, 6, allow_nan=False)))
def test_normative_bounds_contain_the_accepted(A):
    lo, hi = np.full(3, -6.0), np.full(3, 6.0)
    nlo, nhi = normative_bounds(A, lo, hi, min_width=1e-3)
    assert np.all(nlo <= A.min(axis=0)) and np.all(A.max(axis=0) <= nhi)
    assert np.all(lo <= nlo) and np.all(nhi <= hi)
    assert np.all(nhi - nlo >= 1e-3 * 12 * (1 - 1e-9))
    wide = A.max(axis=0) - A.min(axis=0) >= 1e-3 * 12
    assert np.array_equal(nlo[wide], A.min(axis=0)[wide])
    assert np.array_equal(nhi[wide], A.max(axis=0)[wide])


def test_normative_bounds_widen_a_degenerate_interval_inside_the_box():
    lo, hi = np.zeros(2), np.ones(2)
    nlo, nhi = normative_bounds(np.array([[0.0, 0.5]] * 3), lo, hi, min_width=0.1)
    assert np.allclose(nlo, [0.0, 0.45]) and np.allclose(nhi, [0.1, 0.55])


@settings(max_examples=50)
@given(hnp.arrays(float, (20, 3), elements=st.floats(-1e3, 1e3, allow_nan=False)),
       st.integers(0, 2 ** 32 - 1))
def test_force_back_keeps_individuals_inside_and_leaves_inside_points(X, seed):
    nlo, nhi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 0.1, 2.5])
    Y = force_back(np.random.default_rng(seed), X, nlo, nhi)
    assert np.all((Y >= nlo) & (Y <= nhi))
    inside = (X >= nlo) & (X <= nhi)
    assert np.array_equal(Y[inside], X[inside])


def test_force_back_region_widens_by_the_margin_within_the_box():
    rlo, rhi = force_back_region(np.array([0.0, -5.5]), np.array([2.0, -4.5]),
                                 np.full(2, -6.0), np.full(2, 6.0), 0.5)
    assert np.array_equal(rlo, [-1.0, -6.0]) and np.array_equal(rhi, [3.0, -4.0])


def test_directed_mutation_moves_towards_the_best():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (200, 4))
    X[0] = 0.0  # equal to the best: random direction
    best, width = np.zeros(4), np.full(4, 0.5)
    Y = directed_mutation(rng, X, best, width, 0.5)
    step = Y - X
    assert np.all(np.sign(step[1:]) == np.sign(best - X[1:]))
    assert np.all(step[0] != 0)


def test_situational_mutation_is_centred_on_the_best():
    rng = np.random.default_rng(0)
    best, width = np.array([1.0, -2.0, 0.0]), np.array([0.1, 1.0, 0.01])
    Y = situational_mutation(rng, 20000, best, width, 0.5)
    assert Y.shape == (20000, 3)
    assert np.allclose(Y.mean(axis=0), best, atol=0.02)
    assert np.allclose(Y.std(axis=0), 0.5 * width, rtol=0.03)


def test_directed_influence_and_step_history():
    sphere = TOLERANCES["sphere"][0]
    r = ca(sphere, BOX, seed=0, budget=3000, influence="directed")
    assert r.fun < 1e-3 and r.options["influence"] == "directed"
    r = ca(sphere, BOX, seed=0, budget=1500)
    h = r.step_history
    assert r.options["influence"] == "situational" and h.shape == (r.nit + 1,)
    assert h[0] == 1.0 and np.all((h > 0) & (h <= 1)) and h.min() < 1


def test_update_situational_keeps_the_best_distinct_rows():
    S, fS = np.array([[1.0, 1.0]]), np.array([2.0])
    X = np.array([[1.0, 1.0], [0.0, 0.0], [3.0, 3.0], [4.0, 4.0]])
    f = np.array([2.0, 0.0, np.inf, 5.0])
    S2, f2 = update_situational(S, fS, X, f, 3)
    assert np.array_equal(S2, [[0, 0], [1, 1], [4, 4]]) and np.array_equal(f2, [0, 2, 5])


def test_bad_options_raise():
    for kw in (dict(accept_fraction=0.0), dict(n_situational=0), dict(pop_size=1),
               dict(influence="normative"), dict(adapt_factor=0.0)):
        with pytest.raises(ValueError):
            ca(TOLERANCES["sphere"][0], BOX, **kw)
