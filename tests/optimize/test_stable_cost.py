"""The stability-guarded cost (toolkit.optimize.stable_cost): rejected iff unstable and better than the incumbent."""

import math

import numpy as np
import pytest

import toolkit
from toolkit.stability import is_stable, sampled_spectral_radius
from toolkit.optimize.stable_cost import UNSTABLE_COST, StableCost

#: Vinante-Luyben gains where a GA on the plain cost ended (seed of study unit VL/ga/4, budget
#: 8000): J = 33.9028 below the stable optimum 34.8842, spectral radius 1.00034 (slowly unstable).
VL_UNSTABLE = [-1.35749, -0.17572, -0.707481, 1.599109, -0.071907, 0.794382]
#: The stable optimum that the guarded GA reaches from the same seed (J = 34.884233).
VL_STABLE = [-1.224674, -0.159327, -0.425124, 1.698824, 0.163924, 0.62151]


@pytest.fixture(scope="module")
def vl():
    return toolkit.Problem("VL")


@pytest.mark.slow
def test_the_fixture_is_what_it_says(vl):
    """Independent checks (cost, Nyquist, sampled spectral radius) of the two points."""
    Ju, Js = vl.cost(VL_UNSTABLE), vl.cost(VL_STABLE)
    assert math.isfinite(Ju) and Ju < Js
    assert Js == pytest.approx(34.884233, abs=1e-5)
    assert not is_stable(vl, VL_UNSTABLE) and sampled_spectral_radius(vl, VL_UNSTABLE) > 1.0
    assert is_stable(vl, VL_STABLE) and sampled_spectral_radius(vl, VL_STABLE) < 1.0


def test_unstable_point_that_beats_the_incumbent_is_rejected(vl):
    g = StableCost(vl)
    J = g(np.array([VL_UNSTABLE, VL_STABLE]))
    assert J[1] == pytest.approx(vl.cost(VL_STABLE), rel=1e-12)   # stable: the plain cost
    assert J[0] == pytest.approx(g.penalty(VL_UNSTABLE, vl.cost(VL_UNSTABLE))) and J[0] >= UNSTABLE_COST
    assert g.best == J[1] and np.array_equal(g.best_x, VL_STABLE)
    assert (g.checks, g.rejected) == (2, 1)


def test_points_worse_than_the_incumbent_are_not_checked(vl):
    g = StableCost(vl)
    g(np.array([VL_STABLE]))
    worse = np.array(VL_STABLE) * 1.3
    J = g(np.array([worse]))
    assert J[0] == pytest.approx(vl.cost(worse), rel=1e-12) and J[0] > g.best
    assert g.checks == 1


def test_penalty_orders_rejected_points_by_cost_and_distance_from_the_centre(vl):
    g = StableCost(vl)
    near, far = g.penalty(np.full(6, 0.5), 40.0), g.penalty(np.full(6, 5.0), 40.0)
    assert UNSTABLE_COST < near < far < 1e300
    assert g.penalty(np.zeros(6)) == UNSTABLE_COST
    assert g.penalty(np.full(6, 5.0), 1e30) < g.penalty(np.zeros(6), 1e40) < 1e300


def test_astronomical_costs_are_penalized_without_a_verdict(vl):
    from toolkit.optimize.stable_cost import PRESUMED_UNSTABLE
    g = StableCost(vl)
    X = np.array([np.full(6, 6.0), VL_STABLE])
    assert vl.cost(X[0]) > PRESUMED_UNSTABLE or not np.isfinite(vl.cost(X[0]))
    J = g(X)
    assert J[1] == pytest.approx(vl.cost(VL_STABLE), rel=1e-12)
    assert J[0] >= UNSTABLE_COST and g.checks == 1


def test_guarded_ga_ends_stable_and_is_reproducible(vl):
    """Short runs (budget 1500, the seed whose plain run ends unstable at budget 8000)."""
    from toolkit.optimize.genetic import ga
    from toolkit.study import unit_seed
    seed = unit_seed(0, "VL", "ga", 4)
    g = StableCost(vl)
    res = ga(g, vl.bounds, budget=1500, seed=seed)
    assert is_stable(vl, res.x) and res.fun == g.best
    assert res.fun == pytest.approx(vl.cost(res.x), rel=1e-12)
    # same seed, same result, bit for bit
    res2 = ga(StableCost(vl), vl.bounds, budget=1500, seed=seed)
    assert np.array_equal(res.x, res2.x) and res.fun == res2.fun


def test_picklable_with_counters(vl):
    import pickle
    g = StableCost(vl)
    g(np.array([VL_UNSTABLE, VL_STABLE]))
    h = pickle.loads(pickle.dumps(g))
    assert (h.checks, h.rejected, h.best) == (g.checks, g.rejected, g.best)
    assert h(np.array([VL_UNSTABLE]))[0] >= UNSTABLE_COST


def test_decay_rejects_stable_points_that_settle_slower_than_asked():
    """The paper's WB CA gains are stable but their slowest mode has tau ~ 236 min > T = 100."""
    from toolkit.plants.paper import GAINS
    wb = toolkit.Problem("WB")
    g = np.asarray(GAINS["WB"]["ca"], dtype=float)
    assert StableCost(wb)(g[None])[0] == pytest.approx(wb.cost(g), rel=1e-12)
    settle = StableCost(wb, decay=1.0 / wb.horizon)
    assert settle(g[None])[0] >= UNSTABLE_COST and settle.rejected == 1


def test_guarded_cost_of_each_mode(vl):
    from toolkit.optimize.stable_cost import guarded_cost
    assert guarded_cost(vl, "ignore") is None
    assert guarded_cost(vl, "require").decay == 0.0
    assert guarded_cost(vl, "settle", workers=1).decay == pytest.approx(1.0 / vl.horizon)
    with pytest.raises(ValueError, match="stability must be one of"):
        guarded_cost(vl, "maybe")


def test_timings_count_the_evaluations_and_the_verdicts(vl):
    g = StableCost(vl)
    g(np.array([VL_UNSTABLE, VL_STABLE]))
    g(np.array([VL_STABLE, [np.nan] * 6, VL_UNSTABLE]))
    t = g.timings()
    assert t["cost"]["evaluations"] == 5 and t["cost"]["seconds"] > 0
    v = t["guard"]
    assert v["verdicts"] == g.checks and v["unstable"] == g.rejected
    assert sum(s["count"] for s in v["by_step"].values()) == g.checks
    assert v["seconds"] == pytest.approx(sum(s["seconds"] for s in v["by_step"].values()))
    clone = __import__("pickle").loads(__import__("pickle").dumps(g))
    assert clone.timings()["guard"]["verdicts"] == g.checks


def _no_tables(*args, **kwargs):
    raise AssertionError("a verdict built the contour's tables")


def test_the_guard_builds_its_tables_before_the_run(monkeypatch):
    """StableCost prepares the verdicts' shared tables at construction (its setup_seconds): the
    run's verdicts, a full Nyquist count among them, build none of them."""
    from toolkit.stability import cache, contour, table_store
    problem = toolkit.Problem("VL")
    cache.clear()
    g = StableCost(problem)
    assert g.setup_seconds > 0 and g.timings()["guard"]["setup_seconds"] == g.setup_seconds
    # the contour's grid, G on it and the stored tables: what building the tables would ask first
    for owner, name in ((contour, "frequency_grid"), (contour, "plant_response"), (table_store, "load_tables")):
        monkeypatch.setattr(owner, name, _no_tables)
    J = g(np.array([VL_STABLE]))
    assert g.checks == 1 and g.verdicts.stats()["by_step"]["nyquist"]["count"] == 1 and g.best == J[0]


def test_prepare_covers_every_model_and_a_refused_rate():
    """A robust problem's guard asks every model: prepare builds each model's tables; a decay rate
    beyond the plant's poles (which nyquist_decay refuses) prepares no contour and does not raise."""
    from toolkit.stability import cache, prepare
    rp = toolkit.RobustProblem(toolkit.ModelSet.box("WB", 0.1, sample="lhs", n=3, seed=1), step=0.1)
    cache.clear()
    prepare(rp)
    for loop in rp.stability_loops:
        assert cache.peek(loop.plant, "stacked contour", (0.0, 0.0)) is not None
    loop = toolkit.Problem("WB").loop
    prepare(loop, decay=1e6)
    assert cache.peek(loop.plant, "stacked contour", (0.0, 1e6)) is None
