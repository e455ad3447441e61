"""The toolkit's own C of the gradient against CasADi's reverse mode on the same graph."""

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.loop.adjoint import GradientKernel, gradient_source
from toolkit.loop.graph import SampledLoop


def _plant():
    E = Element.from_lags
    return Plant(((E(1.0, [5.0], [], 0.37), E(-0.4, [3.0, 2.0], [], 1.1)),
                  (E(0.3, [4.0], [2.0], 0.5), Element(0.8, (1.0,), (4.0, 1.6, 1.0), 0.2))),
                 name="odd2", horizon=15.0)


@pytest.mark.parametrize("Tf,block", [(0.0, 40), (0.3, 7), (0.0, 2)])
def test_gradient_is_casadis_bit_for_bit(Tf, block, tmp_path):
    """Blocks longer and shorter than the delay lines (the history then shifts in part or in whole)."""
    loop = SampledLoop(_plant(), 0.05, 15.0, derivative_filter=Tf, block=block)
    k = GradientKernel(loop, cache=tmp_path)
    f = loop.gradient_function()
    rng = np.random.default_rng(0)
    r, wJ = np.array([1.0, -0.4]), np.array([1.0, 0.5])
    for _ in range(4):
        g = rng.uniform(-1, 1, 6) * rng.choice([0.01, 0.1, 1.0], 6)
        J, dJ = k(g, r, wJ)
        Jv, dJv = f(g, r, wJ)
        assert J == float(Jv)
        np.testing.assert_array_equal(dJ, np.array(dJv).ravel())


def test_problem_gradient_uses_it(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    p = toolkit.Problem("WB", horizon=20.0)
    g = paper_gains["WB"]["ca"]
    J, dJ = p.gradient(g)
    Jv, dJv = p.loop.gradient_function()(g, ca.DM(p.setpoints), ca.DM(p.weights))
    assert J == float(Jv) == p.cost(g)
    np.testing.assert_array_equal(dJ, np.array(dJv).ravel())


def test_long_blocks_are_emitted_in_pieces():
    src, _ = gradient_source(SampledLoop(toolkit.load_plant("WB"), 0.05, 100.0))
    assert "tk_rev_1(" in src and "tk_fwd_0(" in src and src.count("translation unit") == 3
