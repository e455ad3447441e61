import math
import pickle

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

import toolkit
from toolkit.testing.cloop import CLoop
from toolkit.loop.graph import SampledLoop
from toolkit.plants.paper import TABLE3

PAPER = ("WB", "VL", "WW", "OR")


@pytest.fixture(scope="module")
def problems():
    return {k: toolkit.Problem(k) for k in PAPER}


@pytest.mark.parametrize("key", PAPER)
def test_compiled_equals_vm(problems, paper_gains, key):
    p = problems[key]
    vm = toolkit.Problem(key, backend="vm")
    for g in paper_gains[key].values():
        assert p.cost(g) == pytest.approx(vm.cost(g), rel=1e-12)
    assert p.how in ("compiled", "cached")


@pytest.mark.parametrize("key", PAPER)
def test_paper_gains_reproduce_table3(problems, paper_gains, key):
    for algo, g in paper_gains[key].items():
        J = problems[key].cost(g)
        mean = TABLE3[key][algo][0]
        print(f"{key} {algo}: J = {J:.6f}, Table III mean {mean:.6f}, {100 * (J / mean - 1):+.3f}%")
        assert abs(J / mean - 1) < 0.015


@pytest.mark.slow
@pytest.mark.parametrize("key", PAPER)
def test_default_step_within_0p1_percent_of_limit(paper_gains, key):
    from toolkit.analysis.step_accuracy import convergence_rows
    row = convergence_rows(key, paper_gains[key]["ga"])
    print(row)
    assert abs(row["rel_error_at_step"]) < 1e-3
    assert 1.8 < row["order"] < 2.2  # second order in h


@pytest.mark.parametrize("key, step", [("WB", 0.05), ("VL", 0.01), ("WW", 0.2), ("OR", 0.01)])
def test_default_step_paper_plants_unchanged_by_cap(key, step):
    plant = toolkit.load_plant(key)
    assert toolkit.default_step(plant) == step
    assert toolkit.default_step(plant, plant.horizon) == step
    assert toolkit.default_step(plant, max_steps=None) == step
    assert toolkit.Problem(key, backend="vm").step == step


def _delays(plant):
    return [el.delay for row in plant.elements for el in row if not el.is_zero and el.delay > 0]


def test_default_step_cap_applies():
    from toolkit.loop.problem import MAX_DEFAULT_STEPS
    ty, a1 = toolkit.load_plant("TY"), toolkit.load_plant("A1")
    # uncapped: 0.01 min, 66 000 and 48 000 steps; capped: the smallest 1-2-5 step within the cap
    assert toolkit.default_step(ty, max_steps=None) == 0.01
    assert toolkit.default_step(a1, max_steps=None) == 0.01
    for plant in (ty, a1):
        h = toolkit.default_step(plant)
        assert h == 0.05 and plant.horizon / h <= MAX_DEFAULT_STEPS
        assert toolkit.Problem(plant, backend="vm").step == h
    # no 1-2-5 step in [0.033, 0.33) divides TY's 0.71 min delay: the smallest is taken
    assert abs(0.71 / 0.05 - round(0.71 / 0.05)) > 1e-6
    # an explicit horizon moves the cap: 100 min of TY fits 0.01 min (10 000 steps) ...
    assert toolkit.default_step(ty, 100.0) == 0.01
    assert toolkit.Problem("TY", horizon=100.0, backend="vm").step == 0.01
    # ... and a smaller cap gives a coarser step
    assert toolkit.default_step(ty, max_steps=1000) == 1.0
    assert 660.0 / toolkit.default_step(ty, max_steps=1000) <= 1000


def test_default_step_cap_prefers_a_dividing_step():
    from toolkit import Element, Plant
    # delays 1.5 and 3 min, lags 100 min: the rule gives 0.05 (1.5/20 = 0.075), 60 000 steps
    # over 3000 min. The cap needs h >= 0.15; of 0.2, 0.5 and 1 the smallest dividing both
    # delays is 0.5 (0.2 does not divide 1.5).
    el = ((Element.from_lags(1.0, [100.0], [], 1.5), Element.from_lags(0.5, [100.0], [], 3.0)),
          (Element.from_lags(0.2, [100.0], [], 3.0), Element.from_lags(1.0, [100.0], [], 1.5)))
    plant = Plant(el, horizon=3000.0)
    assert toolkit.default_step(plant, max_steps=None) == 0.05
    h = toolkit.default_step(plant)
    assert h == 0.5 and 3000.0 / h <= 20_000
    for dl in _delays(plant):
        assert abs(dl / h - round(dl / h)) < 1e-9
    # no horizon anywhere: no cap
    assert toolkit.default_step(Plant(el)) == 0.05


def test_cost_batch_matches_cost(problems, paper_gains):
    p = problems["WB"]
    rng = np.random.default_rng(0)
    G = np.array(list(paper_gains["WB"].values()))
    G = np.vstack([G, G * (1 + 0.05 * rng.standard_normal(G.shape)), np.full(6, 6.0), np.full(6, np.nan)])
    J = p.cost_batch(G)
    assert J.shape == (len(G),)
    for g, j in zip(G[:-1], J[:-1]):
        assert j == pytest.approx(p.cost(g), rel=1e-13)
    assert J[-1] == math.inf
    assert p.cost_batch(G, workers=1)[:-1] == pytest.approx(J[:-1], rel=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("g", [np.full(6, 6.0), np.full(6, -6.0), [6, -6, 6, -6, 6, -6]])
def test_unstable_gains_never_nan(problems, g):
    for key in PAPER:
        J = problems[key].cost(g)
        assert not math.isnan(J) and J > 0
        Jg, dJ = problems[key].gradient(g) if key == "WB" else (J, np.zeros(6))
        assert not math.isnan(Jg) and not np.any(np.isnan(dJ))


def test_gradient_matches_central_differences(problems, paper_gains):
    p = problems["WB"]
    g = paper_gains["WB"]["ca"]
    J, dJ = p.gradient(g)
    assert J == pytest.approx(p.cost(g), rel=1e-13)
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1e-6 * max(abs(g[k]), 1e-3)
        fd = (p.cost(g + e) - p.cost(g - e)) / (2 * e[k])
        assert dJ[k] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_terms_and_simulate(problems, paper_gains):
    p = problems["VL"]
    g = paper_gains["VL"]["es"]
    itse, isco = p.terms(g)
    assert itse.sum() + isco.sum() == pytest.approx(p.cost(g), rel=1e-13)


@pytest.mark.parametrize("bad, msg", [([1, 2, 3], "expected 6 gains"), ([1, 2, 3, 4, 5, "x"], "numbers"),
                                      ([1, 2, 3, 4, 5, np.inf], "finite")])
def test_bad_gains(problems, bad, msg):
    with pytest.raises(ValueError, match=msg):
        problems["WB"].cost(bad)


@pytest.mark.parametrize("kw, msg", [(dict(horizon=-1), "horizon must be positive"),
                                     (dict(step=0), "step must be positive"),
                                     (dict(step=200), "longer than the horizon"),
                                     (dict(weights=(1, -1)), "weights"),
                                     (dict(setpoints=[1]), "setpoints")])
def test_bad_problem_arguments(kw, msg):
    with pytest.raises(ValueError, match=msg):
        toolkit.Problem("WB", **kw)


def test_pickle_roundtrip(problems, paper_gains):
    p2 = pickle.loads(pickle.dumps(problems["OR"]))
    g = paper_gains["OR"]["ga"]
    assert p2.cost(g) == problems["OR"].cost(g)


def test_pairing_and_setpoints(paper_gains):
    p = toolkit.Problem("OR", pairing=[1, 0], setpoints=[1.0, 0.0], backend="vm")
    g = paper_gains["OR"]["ca"]
    assert math.isfinite(p.cost(g)) or p.cost(g) == math.inf
    assert p.loop.plant[0, 0] == toolkit.load_plant("OR")[0, 1]


stable_gains = st.tuples(*[st.floats(0.8, 1.2)] * 6)


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(stable_gains)
@example(scale=(1.0,) * 6)  # the paper's CA controllers, stable on both plants: the check runs
def test_against_independent_fine_step_reference(problems, paper_gains, scale):
    """J at the default step agrees with the plain C loop at h/16 within 0.2 % for every stabilizing
    controller near the paper's (an unstable loop's finite-horizon J can look moderate, and its
    discretization error is not bounded: WB at Kd x 1.19 in both loops gives 33.7 and 0.21 %)."""
    for key in ("WB", "OR"):
        p = problems[key]
        g = paper_gains[key]["ca"] * np.asarray(scale)
        if not toolkit.is_stable(p, g):
            continue  # not a stabilizing controller
        J = p.cost(g)
        fine = CLoop(SampledLoop(p.loop.plant, p.step / 16, p.horizon))(g)[0]
        assert J == pytest.approx(fine, rel=2e-3)
