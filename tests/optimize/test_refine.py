"""refine_robust: a robust tuning set refined from the controller's own worst models (real plant, WB)."""

import numpy as np
import pytest

import toolkit
from toolkit.optimize.refine import search_seed

#: WB's polished nominal optimum (README).
WB_OPT = np.array([0.269159, 0.0018056, 0.254824, -0.258006, -0.0119598, -0.549329])
#: A robust WB controller (README, "Robust tuning": polished over 15 corners of +-20 %).
WB_ROBUST = np.array([0.31202, 0.0465099, 0.397351, -0.175697, -0.0136746, -0.41865])
STEP = 0.05


@pytest.fixture(scope="module")
def wb_set():
    # two random corners of +-20 % and the nominal plant: a set the nominal optimum is not robust on
    ms = toolkit.ModelSet.box("WB", 0.2, ("gain", "delay"), sample="corners", n=2, seed=7)
    return toolkit.RobustProblem(ms, step=STEP)


def _cheap_retune(rp, x):
    # a retune that must see the refined set: one polish of its epigraph, a few iterations
    pol = toolkit.polish(rp, x, max_iter=8, require_stable=True)
    return pol.x, {"J": float(pol.fun), "status": str(pol.status)}


@pytest.fixture(scope="module")
def refined(wb_set):
    return toolkit.refine_robust(wb_set, WB_ROBUST, rounds=1, n_search=8, add=2, retune=_cheap_retune)


def _independent_search(rp, x, r):
    """The round-``r`` search sample and every drawn model's J and verdict, each model its own Problem."""
    ms = rp.models
    drawn = toolkit.ModelSet.box(ms.nominal, ms.sizes, list(ms.sizes), sample="lhs", n=8,
                                 seed=search_seed(ms.seed, r))
    J = np.array([toolkit.Problem(p, step=STEP).cost(x) for p in drawn.plants[1:]])
    ok = np.array([toolkit.is_stable(toolkit.Problem(p, step=STEP), x) for p in drawn.plants[1:]])
    return drawn, J, ok


@pytest.mark.slow
def test_the_worst_search_models_are_added(wb_set, refined):
    first = refined.rounds[0]
    drawn, J, ok = _independent_search(wb_set, WB_ROBUST, 0)
    worst = float(np.max(wb_set.model_costs(WB_ROBUST)))
    assert first["set_size"] == wb_set.K and first["set_worst_J"] == pytest.approx(worst, rel=1e-12)
    assert first["search_evaluated"] == J.size == len(drawn) - 1
    # the expected picks: unstable first, then the stable ones above the set's worst J, the costliest first
    order = [k for k in np.argsort(-J, kind="stable") if not ok[k]] + \
        [k for k in np.argsort(-J, kind="stable") if ok[k] and J[k] > worst * (1 + 1e-3)]
    assert order, "the search sample must hold a model worse than this 3-model set"
    assert first["worse"] == len(order)
    assert [a["drawn_index"] for a in first["added"]] == [int(k) + 1 for k in order[:2]]
    for a, k in zip(first["added"], order):
        assert a["J"] == pytest.approx(J[k], rel=1e-9) and a["stable"] == bool(ok[k])
        # the refined set holds that very model, with its factors and label
        assert refined.models.plants[a["index"]] == drawn.plants[k + 1]
        assert refined.models.factors[a["index"]] == drawn.factors[k + 1]
        assert a["label"] == drawn.model_label(k + 1)
    assert refined.models.plants[:wb_set.K] == wb_set.models.plants
    assert [a["index"] for a in refined.added] == [a["index"] for a in first["added"]]


@pytest.mark.slow
def test_retune_on_the_refined_set_and_the_final_check(wb_set, refined):
    first = refined.rounds[0]
    assert refined.problem.K == wb_set.K + len(first["added"]) and refined.problem is not wb_set
    assert first["kept"] in ("retuned", "previous") and first["retune"]["status"]
    # the kept controller's numbers are on the refined set
    assert first["J_set"] == pytest.approx(refined.problem.cost(refined.x), rel=1e-12)
    assert first["stable_on_all"] and refined.stable_on_all
    assert refined.fun == pytest.approx(refined.problem.cost(refined.x), rel=1e-15)
    assert refined.stable_on_all == toolkit.stable_on_all(refined.problem, refined.x)
    # rounds=1: one retune, then one more search that checks it (and adds nothing: no retune left)
    assert len(refined.rounds) == 2 and refined.rounds[1]["round"] == 1 and "J_set" not in refined.rounds[1]
    assert refined.rounds[1]["set_size"] == refined.problem.K
    assert refined.converged == (refined.rounds[1]["worse"] == 0)
    assert refined.rounds[1]["added"] == []


@pytest.mark.slow
def test_search_seeds_come_from_the_tuning_seed_and_validation_refuses_them(wb_set, refined):
    seeds = [e["search_seed"] for e in refined.rounds]
    assert seeds == [search_seed(7, 0), search_seed(7, 1)] and len(set(seeds)) == 2 and 7 not in seeds
    assert refined.seeds == [7, *seeds] == list(refined.models.seeds)
    assert refined.models.describe()["seeds"] == refined.seeds
    for s in refined.seeds:
        with pytest.raises(ValueError, match=f"validation seed {s} is a seed the tuning used"):
            toolkit.validate_robust(refined.problem, refined.x, 0.2, n=2, seed=s)
    v = toolkit.validate_robust(refined.problem, refined.x, 0.2, n=2, seed=1)
    assert v["seed"] == 1 and v["drawn"] == 2
    # the caller's problem is left as it was
    assert wb_set.models.seeds == (7,) and wb_set.models.added == ()


@pytest.mark.slow
def test_a_retune_that_cannot_stabilize_the_refined_set_stops(wb_set):
    # the nominal optimum is unstable on some search models, and a short polish cannot fix that
    rr = toolkit.refine_robust(wb_set, WB_OPT, rounds=2, n_search=8, add=2, retune=_cheap_retune)
    first = rr.rounds[0]
    assert first["unstable"] > 0 and not first["added"][0]["stable"]
    assert len(rr.rounds) == 1 and not first["stable_on_all"] and not rr.stable_on_all and not rr.converged
    assert "no controller found stable on every model" in rr.message
    assert toolkit.stable_on_all(rr.problem, rr.x) is False


@pytest.mark.slow
def test_rounds_zero_searches_once_and_changes_nothing(wb_set):
    rr = toolkit.refine_robust(wb_set, WB_OPT, rounds=0, n_search=4, retune=_cheap_retune)
    assert len(rr.rounds) == 1 and rr.rounds[0]["added"] == [] and "J_set" not in rr.rounds[0]
    np.testing.assert_array_equal(rr.x, WB_OPT)
    assert rr.problem.K == wb_set.K and rr.seeds == [7, search_seed(7, 0)]


@pytest.mark.slow
@pytest.mark.parametrize("kw, msg", [({"rounds": -1}, "rounds must be"), ({"n_search": 0}, "n_search must be"),
                                     ({"add": 0}, "add must be"), ({"tol": -1.0}, "tol must be"),
                                     ({"search": "grid"}, "search must be one of"),
                                     ({"stability": "maybe"}, "stability must be one of")])
def test_bad_arguments(wb_set, kw, msg):
    with pytest.raises(ValueError, match=msg):
        toolkit.refine_robust(wb_set, WB_OPT, **kw)


def test_refusals():
    with pytest.raises(ValueError, match="needs a RobustProblem"):
        toolkit.refine_robust(toolkit.Problem("WB", step=STEP), WB_OPT)
    listed = toolkit.RobustProblem(toolkit.ModelSet.from_plants("WB", []), step=STEP)
    with pytest.raises(ValueError, match="a list of models has none"):
        toolkit.refine_robust(listed, WB_OPT)
    with pytest.raises(ValueError, match="a list of models has none"):
        toolkit.tune(listed, "cmaes", budget=10, refine=1)
    with pytest.raises(ValueError, match="refine needs a RobustProblem"):
        toolkit.tune(toolkit.Problem("WB", step=STEP), "cmaes", budget=10, refine=1)
    rp = toolkit.RobustProblem(toolkit.ModelSet.box("WB", 0.2, sample="corners", n=2, seed=7), step=STEP)
    with pytest.raises(ValueError, match="unknown refine option 'budget'"):
        toolkit.tune(rp, "cmaes", budget=10, refine={"budget": 3})
    with pytest.raises(ValueError, match="refine must be a number of rounds"):
        toolkit.tune(rp, "cmaes", budget=10, refine=-2)


@pytest.mark.slow
def test_tune_with_refine_records_the_rounds(wb_set):
    r = toolkit.tune(wb_set, "cmaes", budget=40, seed=0, x0=WB_OPT, polish=False,
                     refine={"rounds": 1, "n_search": 6, "add": 1})
    rr = r.refine
    assert isinstance(rr, toolkit.RefineResult) and len(rr.rounds) >= 1
    assert r.models == rr.problem.K == wb_set.K + len(rr.added)
    np.testing.assert_array_equal(r.x, rr.x)
    np.testing.assert_array_equal(r.model_J, rr.problem.model_costs(r.x))
    assert r.fun == rr.fun and r.worst_J == float(np.max(r.model_J)) and r.fun_nominal == r.model_J[0]
    assert r.stable == toolkit.stable_on_all(rr.problem, r.x)
    # without refine the field is None; the first tuning's own fields are those of the set given
    assert toolkit.tune(wb_set, "cmaes", budget=20, seed=0, x0=WB_OPT, polish=False).refine is None
