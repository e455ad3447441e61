"""RobustProblem: per-model costs, the aggregate, gradients and stability on every model."""

import math

import numpy as np
import pytest

from toolkit import ModelSet, Problem, RobustProblem, is_stable
from toolkit.plants.model_set import perturbed

#: The paper's WB gains (Table III).
X_WB = np.array([0.273853, 0.001801, 0.25349, -0.25855, -0.01177, -0.5521])


@pytest.fixture(scope="module")
def wb_set():
    from toolkit import load_plant
    wb = load_plant("WB")
    models = [perturbed(wb, {(0, 0, "gain"): 1.2, (1, 0, "delay"): 1.2}),
              perturbed(wb, {(0, 1, "gain"): 0.8, (1, 1, "delay"): 0.85})]   # 0.85 * 3 is off the step grid
    return ModelSet.from_plants(wb, models)


@pytest.fixture(scope="module")
def rp(wb_set):
    return RobustProblem(wb_set)


def test_model_costs_are_each_models_problem_cost(rp, wb_set):
    J = rp.model_costs(X_WB)
    assert J.shape == (3,)
    for k, plant in enumerate(wb_set.plants):
        assert J[k] == pytest.approx(Problem(plant, step=rp.step).cost(X_WB), rel=1e-12)
    assert J[0] == pytest.approx(14.64, rel=2e-3)          # the nominal is model 0
    assert rp.cost(X_WB) == J.max()
    assert rp.worst_model(X_WB) == int(np.argmax(J))


def test_mean_aggregate_and_batch(wb_set):
    rm = RobustProblem(wb_set, aggregate="mean")
    G = np.vstack([X_WB, X_WB * 0.9])
    C = rm.costs(G)
    assert C.shape == (2, 3)
    np.testing.assert_allclose(rm.cost_batch(G), C.mean(axis=1), rtol=0)
    assert rm(G).shape == (2,)


def test_gradients(rp):
    J, dJ = rp.model_gradients(X_WB)
    assert dJ.shape == (3, 6)
    h = 1e-6
    for c in (0, 3):
        e = np.zeros(6)
        e[c] = h
        fd = (rp.model_costs(X_WB + e) - rp.model_costs(X_WB - e)) / (2 * h)
        np.testing.assert_allclose(dJ[:, c], fd, rtol=1e-4, atol=1e-6)
    Jmax, g = rp.gradient(X_WB)
    k = int(np.argmax(J))
    assert Jmax == J[k] and np.array_equal(g, dJ[k])


def test_stable_on_all_needs_every_model():
    # +-20 % corners of WB: the paper's gains are unstable on some of them
    ms = ModelSet.box("WB", 0.2, sample="corners", n=16, seed=1)
    rp = RobustProblem(ms, backend="vm")
    nominal_ok = is_stable(rp.nominal, X_WB)
    per_model = [is_stable(loop, X_WB) for loop in rp.loops]
    assert nominal_ok and per_model[0]
    assert not all(per_model)
    assert is_stable(rp, X_WB) is False
    # the failing model moved to the front: the next verdict asks it first
    assert per_model[rp._order[0]] is False


def test_bad_arguments(wb_set):
    with pytest.raises(ValueError, match="aggregate must be one of max, mean"):
        RobustProblem(wb_set, aggregate="median")
    with pytest.raises(ValueError, match="must be a ModelSet"):
        RobustProblem("WB")
    rp = RobustProblem(wb_set, backend="vm")
    with pytest.raises(ValueError, match="expected 6 gains"):
        rp.cost([1.0, 2.0])
    with pytest.raises(ValueError, match="model must be an index in 0..2"):
        rp.simulate(X_WB, model=3)
    assert math.isfinite(rp.simulate(X_WB, model=2).J)


@pytest.mark.slow
def test_one_library_for_the_set_and_its_cost_function(rp, wb_set):
    assert rp.evaluator == "parametric"
    J = rp.model_costs(X_WB)
    # "cached+compiled" when the cache held one of its libraries and not the other
    assert rp.how and set(rp.how.split("+")) <= {"compiled", "cached"}
    f = rp.model_cost_function()
    np.testing.assert_allclose(np.array(f(X_WB)).ravel(), J, rtol=1e-12)
    import pickle
    again = pickle.loads(pickle.dumps(rp))   # process pools: the library is reloaded from the cache
    assert again.evaluator == "parametric" and np.array_equal(again.model_costs(X_WB), J)
    # a set of other structure (here an element of another order) is evaluated model by model, the same J
    from toolkit import Element, Plant, load_plant
    wb = load_plant("WB")
    two = Plant(((Element.from_lags(12.8, [16.7, 1.0], [], 1.0), wb[0, 1]), wb.elements[1]), name="WB2",
                horizon=100.0)
    mixed = RobustProblem(ModelSet.from_plants(wb, [two]), backend="vm")
    assert mixed.evaluator.startswith("per-model: element (1,1) has order 2")
    np.testing.assert_allclose(mixed.model_costs(X_WB), [Problem(p, step=mixed.step, backend="vm").cost(X_WB)
                                                          for p in (wb, two)], rtol=1e-12)


def test_guard_models_enter_stability_not_the_cost():
    # the paper's WB gains are stable on the nominal plant and unstable on some +-20 % corners
    nominal_only = ModelSet.from_plants("WB", [])
    corners = ModelSet.box("WB", 0.2, sample="corners", n=16, seed=1)
    rp = RobustProblem(nominal_only, backend="vm", guard_models=corners)
    assert rp.K == 1 and len(rp.guard_loops) == len(corners) - 1
    assert rp.cost(X_WB) == pytest.approx(14.64, rel=2e-3)        # the cost: the nominal plant alone
    assert is_stable(RobustProblem(nominal_only, backend="vm"), X_WB)
    assert not is_stable(rp, X_WB)                                  # the guard: the corners as well
    assert f"guard_models=ModelSet('WB', {len(corners)} models" in repr(rp)
    # the refinement's sets keep the guard models
    from toolkit.optimize.refine import _like
    assert _like(rp, corners).guard_models is corners and _like(rp, corners, guard=False).guard_models is None
    with pytest.raises(ValueError, match="guard_models must be a ModelSet or None"):
        RobustProblem(nominal_only, guard_models=[corners])
    with pytest.raises(ValueError, match="same nominal plant and pairing"):
        RobustProblem(nominal_only, guard_models=ModelSet.box("VL", 0.2, sample="corners", n=2))
