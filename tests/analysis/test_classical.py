"""Classical baselines: ZN and BLT against Luyben (1986); DE and CMA-ES budget and seeds."""

import numpy as np
import pytest

import toolkit
from toolkit.analysis.classical import blt, cmaes_baseline, de_baseline, ultimate_gain, ziegler_nichols_pi
from toolkit.analysis.robustness import luyben_lcm


@pytest.fixture(scope="module")
def wb_problem():
    return toolkit.Problem("WB", backend="vm")


def test_ultimate_gain_definition():
    el = toolkit.load_plant("WB")[0, 0]
    Ku, wu = ultimate_gain(el)
    G = el.freqresp(wu)
    assert np.angle(G) == pytest.approx(np.pi, abs=1e-9) or np.angle(G) == pytest.approx(-np.pi, abs=1e-9)
    assert Ku * abs(G) == pytest.approx(1.0, rel=1e-12)
    # w + atan(16.7 w) = pi for 12.8 e^{-s}/(16.7 s + 1)
    assert wu + np.arctan(16.7 * wu) == pytest.approx(np.pi, rel=1e-12)


def test_zn_wood_berry_matches_luyben():
    zn = ziegler_nichols_pi(toolkit.load_plant("WB"))
    np.testing.assert_allclose(zn["Kc"], [0.96, -0.19], rtol=0.02)
    np.testing.assert_allclose(zn["tauI"], [3.25, 9.2], rtol=0.02)
    assert zn["gains"][1] == pytest.approx(zn["Kc"][0] / zn["tauI"][0]) and zn["gains"][2] == 0


def test_zn_signs_follow_process_gains():
    for key in ("VL", "WW", "OR"):
        pl = toolkit.load_plant(key)
        zn = ziegler_nichols_pi(pl)
        assert np.all(np.sign(zn["Kc"]) == np.sign(np.diag(pl.dcgain())))
        assert np.all(zn["Ku"] > 0) and np.all(zn["Pu"] > 0)


def test_blt_wood_berry_matches_luyben():
    b = blt(toolkit.load_plant("WB"))
    assert b["F"] == pytest.approx(2.55, rel=0.02)
    np.testing.assert_allclose(b["Kc"], [0.375, -0.075], rtol=0.02)
    np.testing.assert_allclose(b["tauI"], [8.29, 23.6], rtol=0.02)
    assert b["Lcm_db"] == pytest.approx(4.0, abs=1e-6) and b["stable"]


def test_blt_three_by_three_hits_6_db():
    pl = toolkit.load_plant("OLMR")
    b = blt(pl)
    assert b["Lcm_db"] == pytest.approx(6.0, abs=1e-6) and b["stable"] and b["F"] > 1
    assert luyben_lcm(pl, b["zn"]["gains"])[0] > 6.0


def _check_run(r, budget):
    assert r.nfev <= budget and r.history[-1, 0] == r.nfev
    assert np.all(np.diff(r.history[:, 0]) > 0) and np.all(np.diff(r.history[:, 1]) <= 0)
    assert r.history[-1, 1] == r.fun and np.isfinite(r.fun)
    assert np.all(np.abs(r.x) <= 6.0)


def test_de_budget_and_seed(wb_problem):
    r = de_baseline(wb_problem, budget=360, seed=5)
    _check_run(r, 360)
    assert r.nfev == 360 and r.algorithm == "de" and r.seed == 5
    assert wb_problem.cost(r.x) == pytest.approx(r.fun, rel=1e-12)
    again = de_baseline(wb_problem, budget=360, seed=5)
    np.testing.assert_array_equal(again.x, r.x)
    np.testing.assert_array_equal(again.history, r.history)
    other = de_baseline(wb_problem, budget=360, seed=6)
    assert not np.array_equal(other.x, r.x)
    with pytest.raises(ValueError, match="budget"):
        de_baseline(wb_problem, budget=10, seed=1)


def test_cmaes_budget_and_seed(wb_problem):
    pytest.importorskip("cma")
    state = np.random.get_state()
    r = cmaes_baseline(wb_problem, budget=400, seed=5)
    assert np.array_equal(np.random.get_state()[1], state[1])     # global numpy state restored
    _check_run(r, 400)
    assert r.algorithm == "cmaes" and r.seed == 5 and r.options["popsize"] == 9
    assert wb_problem.cost(r.x) == pytest.approx(r.fun, rel=1e-12)
    again = cmaes_baseline(wb_problem, budget=400, seed=5)
    np.testing.assert_array_equal(again.x, r.x)
    np.testing.assert_array_equal(again.history, r.history)
    other = cmaes_baseline(wb_problem, budget=400, seed=6)
    assert not np.array_equal(other.x, r.x)
    # a budget that is not a multiple of the population: the last generation is truncated
    short = cmaes_baseline(wb_problem, budget=40, seed=1)
    assert short.nfev == 40
