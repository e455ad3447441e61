"""The one builder of the loop block (toolkit.loop.block), used by the nominal and the parametric paths."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit.loop import block, graph, parametric
from toolkit.loop.block import loop_block, sampled_element
from toolkit.loop.graph import SampledLoop
from toolkit.loop.parametric import ParametricLoop
from toolkit.loop.sampling import MINUS, PLUS

PAPER = ("WB", "VL", "WW", "OR")


def _short(key, Tf=0.0):
    p = toolkit.Problem(key, backend="vm")
    return SampledLoop(p.plant, p.step, p.horizon / 4, Tf)


@pytest.mark.slow
@pytest.mark.parametrize("Tf", (0.0, 0.4))
def test_both_paths_build_their_block_with_the_one_builder(monkeypatch, Tf):
    calls = []

    def spy(*args, **kwargs):
        out = loop_block(*args, **kwargs)
        calls.append(out)
        return out

    monkeypatch.setattr(graph, "loop_block", spy)
    monkeypatch.setattr(parametric, "loop_block", spy)
    lp = _short("WB", Tf)
    lp.block_function()
    lp.block_function(trajectories=True)
    ParametricLoop([lp, _short("WB", Tf)]).block_function()
    assert len(calls) == 3
    # each path's block is the builder's: its next state and new inputs
    assert [c.s_next.shape[0] for c in calls] == [lp.n_state] * 3
    assert calls[0].u_new.shape[0] == calls[1].u_new.shape[0] == 2 * lp.n * lp.L
    assert len(calls[1].y) == lp.L and not calls[0].y


@pytest.mark.slow
def test_a_change_in_the_builder_reaches_both_paths(monkeypatch, paper_gains):
    """The controller's step patched once, in block.py: the nominal and the parametric costs both change.

    The patch doubles the gains inside the block, so each path's J at ``g`` must equal its
    unpatched J at ``2 g``, to the bit (doubling is exact).
    """
    g = paper_gains["WB"]["ca"]
    r, wJ = [1.0, 1.0], [1.0, 0.5]
    lp = _short("WB")
    pl = ParametricLoop([lp])
    P = pl.params[0]
    before = (float(lp.cost_function()(2 * g, r, wJ)[0]), float(pl.cost_function()(2 * g, P, r, wJ)[0]))
    real = block.pid_step
    monkeypatch.setattr(block, "pid_step", lambda n, L, h, Tf, gs, rs, w: real(n, L, h, Tf, 2 * gs, rs, w))
    lp2 = _short("WB")  # fresh: SampledLoop caches its block
    after = (float(lp2.cost_function()(g, r, wJ)[0]), float(ParametricLoop([lp2]).cost_function()(g, P, r, wJ)[0]))
    assert after == before
    assert float(lp.cost_function()(g, r, wJ)[0]) != before[0]  # the doubling matters


def _symbolic(de):
    """``de`` with each nonzero coefficient an SX symbol; the symbols and their values."""
    syms, vals = [], []

    def sym(c):
        c = float(c)
        if c == 0.0:
            return c
        syms.append(ca.SX.sym(f"c{len(syms)}"))
        vals.append(c)
        return syms[-1]

    def terms(ts):
        return [(sign, lag, sym(c)) for sign, lag, c in ts]

    return dataclasses.replace(
        de, Phi=[[sym(c) for c in row] for row in de.Phi], C=[sym(c) for c in de.C], CA=[sym(c) for c in de.CA],
        D=sym(de.D), CB=sym(de.CB), x_terms=[(sign, lag, [sym(c) for c in cs]) for sign, lag, cs in de.x_terms],
        v_terms={side: terms(de.v_terms[side]) for side in (PLUS, MINUS)},
        s_terms={side: terms(de.s_terms[side]) for side in (PLUS, MINUS)}), syms, vals


def _block_of_symbols(lp: SampledLoop) -> ca.Function:
    """lp's block built by the builder with the plant's coefficients as SX symbols, then fixed to their values."""
    n, L = lp.n, lp.L
    s, hist = ca.SX.sym("s", lp.n_state), ca.SX.sym("hist", lp.n_hist)
    g, r, w = ca.SX.sym("gains", 3 * n), ca.SX.sym("r", n), ca.SX.sym("w", 5 * L)
    hl = lp.hist_layout
    inputs = [{sign: [hist[k] for k in range(hl[j, sign].start, hl[j, sign].stop)] for sign in (PLUS, MINUS)}
              for j in range(n)]
    elements, syms, vals = [], [], []
    for key, de in lp.elements.items():
        sde, sy, va = _symbolic(de)
        elements.append(sampled_element(key, sde, inputs[key[1]], lp.history[key[1]]))
        syms += sy
        vals += va
    out = loop_block(s, lp.state_layout, elements, inputs, g, r, w, L, lp.h, lp.derivative_filter)
    f = ca.Function("sym_block", [s, hist, g, r, w, ca.vertcat(*syms)], [out.s_next, out.u_new])
    # evaluated at the values on SX: each operation with a value computed as SX computes it
    return ca.Function("block", [s, hist, g, r, w], f(s, hist, g, r, w, ca.DM(vals)),
                       ["s", "hist", "gains", "r", "w"], ["s_next", "u_new"], {"cse": True})


@pytest.mark.slow
@pytest.mark.parametrize("key", PAPER)
def test_coefficients_as_symbols_give_the_nominal_numbers_exactly(key, paper_gains):
    """The builder fed the plant's coefficients as symbols, at the nominal values: the nominal J and gradient, ==.

    (ParametricLoop's P holds the products D c and CB c per input slot and updates the state by one sum,
    so it rounds differently from the nominal graph: about 1e-15 relative in J, as before the builder.)
    """
    p = toolkit.Problem(key, backend="vm")
    lp = p.loop
    g, r, wJ = paper_gains[key]["ca"], np.ones(lp.n), [1.0, 0.5]
    G = ca.MX.sym("g", 3 * lp.n)
    J = lp.cost_function("c", block=_block_of_symbols(lp))(G, r, wJ)[0]
    J_sym, grad_sym = ca.Function("f", [G], [J, ca.gradient(J, G)])(g)
    J_nom, grad_nom = lp.gradient_function()(g, r, wJ)
    assert float(J_sym) == float(J_nom)
    assert np.array_equal(np.array(grad_sym), np.array(grad_nom))


@pytest.mark.slow
@pytest.mark.parametrize("key", PAPER)
def test_the_parametric_path_at_the_nominal_coefficients_is_the_nominal_path(key, paper_gains):
    """ParametricLoop of the nominal model alone against SampledLoop: J and gradient to rounding.

    Not ==: its P holds per input slot the products of the nominal graph's factors, the state
    takes their terms as one sum, and its gradient sums the adjoints of the gathered reads in
    another order. Measured on the four plants: J within 1.5e-15 relative, the gradient within
    1.4e-12 of its largest entry (WB).
    """
    lp = toolkit.Problem(key, backend="vm").loop
    pl = ParametricLoop([lp])
    g, r, wJ = paper_gains[key]["ca"], np.ones(lp.n), [1.0, 0.5]
    J_nom, grad_nom = (np.array(v, dtype=float).ravel() for v in lp.gradient_function()(g, r, wJ))
    out = pl.gradient_function()(g, pl.params[0], r, wJ)
    J_par, grad_par = float(out[0]), np.array(out[3]).ravel()
    assert float(pl.cost_function()(g, pl.params[0], r, wJ)[0]) == J_par
    assert J_par == pytest.approx(J_nom[0], rel=1e-14, abs=0)
    np.testing.assert_allclose(grad_par, grad_nom, rtol=0, atol=1e-11 * np.abs(grad_nom).max())
