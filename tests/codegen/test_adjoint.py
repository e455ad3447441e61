"""The toolkit's own C of the gradient against CasADi's reverse mode on the same graph."""

import ctypes

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.codegen import adjoint
from toolkit.codegen.adjoint import GradientKernel, gradient_source
from toolkit.loop.graph import SampledLoop


def _plant():
    E = Element.from_lags
    return Plant(((E(1.0, [5.0], [], 0.37), E(-0.4, [3.0, 2.0], [], 1.1)),
                  (E(0.3, [4.0], [2.0], 0.5), Element(0.8, (1.0,), (4.0, 1.6, 1.0), 0.2))),
                 name="odd2", horizon=15.0)


@pytest.mark.slow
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


@pytest.mark.slow
def test_problem_gradient_uses_it(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    p = toolkit.Problem("WB", horizon=20.0)
    g = paper_gains["WB"]["ca"]
    J, dJ = p.gradient(g)
    Jv, dJv = p.loop.gradient_function()(g, ca.DM(p.setpoints), ca.DM(p.weights))
    assert J == float(Jv) == p.cost(g)
    np.testing.assert_array_equal(dJ, np.array(dJv).ravel())


@pytest.mark.slow
def test_the_adjoint_is_a_program_and_the_forward_pass_short_code():
    """The adjoint block runs as data (no C of its own); only the short forward block is emitted."""
    loop = SampledLoop(toolkit.load_plant("WB"), 0.05, 100.0)
    src, _, code, consts = gradient_source(loop)
    adj = loop._block.reverse(1)
    assert "tk_fwd_0(" in src and "tk_rev" not in src and src.count("translation unit") == 2
    # one row per instruction but the adjoints of r and w (dropped outputs), then END
    assert code.shape[1] == 4 and code.dtype == np.uint16 and code[-1, 0] == adjoint.END
    assert len(code) == adj.n_instructions() - loop.n - 5 * loop.L + 1
    assert len(src) < 10 * adj.n_instructions() and consts.size == sum(
        adj.instruction_id(k) == ca.OP_CONST for k in range(adj.n_instructions()))


@pytest.mark.slow
def test_wide_indices_use_the_32_bit_interpreter(tmp_path):
    """A program whose fields do not fit in 16 bits runs on the 32-bit interpreter, with the same values."""
    loop = SampledLoop(_plant(), 0.05, 15.0, block=7)
    k = GradientKernel(loop, cache=tmp_path)
    g, r, wJ = np.array([0.3, 0.05, 0.01, -0.2, -0.02, 0.0]), np.array([1.0, -0.4]), np.array([1.0, 0.5])
    J16, dJ16 = k(g, r, wJ)
    k._code = k._code.astype(np.int32)
    k._adjoint = ctypes.cast(k._interp.tk_adjoint32, ctypes.c_void_p)
    J32, dJ32 = k(g, r, wJ)
    assert J16 == J32 and np.array_equal(dJ16, dJ32)
