"""The CasADi graph (VM and compiled) against the independent NumPy step loop and the plain C loop."""

import numpy as np
import pytest

import toolkit
from toolkit.loop.graph import SampledLoop
from toolkit.testing.cloop import CLoop
from toolkit.testing.reference import simulate_reference

PAPER = ("WB", "VL", "WW", "OR")


def _vm_cost(loop, g, r=None):
    f = loop.cost_function()
    r = np.ones(loop.n) if r is None else r
    J, itse, isco = f(g, r, [1.0, 1.0])
    return float(J), np.array(itse).ravel(), np.array(isco).ravel()


@pytest.mark.parametrize("key", PAPER)
def test_vm_equals_numpy_reference(key, paper_gains):
    p = toolkit.load_plant(key)
    loop = SampledLoop(p, 0.1 if key != "OR" else 0.02, p.horizon / 4)
    g = paper_gains[key]["ca"]
    J, itse, isco = _vm_cost(loop, g)
    ref = simulate_reference(loop, g)
    assert J == pytest.approx(ref["J"], rel=1e-12)
    np.testing.assert_allclose(itse, ref["itse"], rtol=1e-12)
    np.testing.assert_allclose(isco, ref["isco"], rtol=1e-12)


@pytest.mark.parametrize("Tf", [0.0, 0.3])
def test_general_plant_vm_numpy_and_c_agree(Tf, odd_plant):
    loop = SampledLoop(odd_plant, 0.05, 20.0, derivative_filter=Tf, block=16)
    g = np.array([0.8, 0.2, 0.1, 0.6, 0.15, 0.05, 0.7, 0.3, 0.02])
    r = np.array([1.0, -0.5, 0.3])
    J, itse, isco = _vm_cost(loop, g, r)
    ref = simulate_reference(loop, g, r)
    assert J == pytest.approx(ref["J"], rel=1e-11)
    np.testing.assert_allclose(itse, ref["itse"], rtol=1e-11)
    Jc, itse_c, _ = CLoop(loop)(g, r)
    assert Jc == pytest.approx(ref["J"], rel=1e-11)


@pytest.mark.slow
def test_block_length_does_not_change_result(paper_gains):
    p = toolkit.load_plant("WB")
    g = paper_gains["WB"]["ga"]
    Js = [_vm_cost(SampledLoop(p, 0.1, 100.0, block=b), g)[0] for b in (7, 50, 1001)]
    assert Js[0] == pytest.approx(Js[1], rel=1e-13) and Js[1] == pytest.approx(Js[2], rel=1e-13)


@pytest.mark.slow
def test_trajectories_match_cost(paper_gains):
    prob = toolkit.Problem("OR", backend="vm")
    g = paper_gains["OR"]["ca"]
    sim = prob.simulate(g)
    assert sim.J == pytest.approx(prob.cost(g), rel=1e-12)
    ref = simulate_reference(prob.loop, g)
    np.testing.assert_allclose(sim.y, ref["y"], atol=1e-12)
    np.testing.assert_allclose(sim.u, ref["u"], atol=1e-12)
    assert sim.y.shape == (2, prob.loop.N + 1) and abs(sim.y[:, -1] - 1).max() < 1e-3


def test_rest_before_step_and_no_kick():
    prob = toolkit.Problem("WB", backend="vm", horizon=5.0)
    sim = prob.simulate([0.5, 0.0, 2.0, -0.3, 0.0, -1.0])
    # u(0+) = Kp r exactly: the derivative sees e(0-) = e(0)
    np.testing.assert_allclose(sim.u[:, 0], [0.5, -0.3])
    assert np.all(sim.y[:, 0] == 0)
