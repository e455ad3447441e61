"""The set's SIMD kernel against ParametricCost's CasADi cost of the same sets: the same bits."""

import warnings

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.codegen import parametric_kernel
from toolkit.codegen.compile import CompilerWarning, compile_functions
from toolkit.codegen.parametric_kernel import (ParametricKernel, UnsupportedGraph, coefficient_patterns,
                                               parametric_kernel_source)
from toolkit.loop.graph import SampledLoop
from toolkit.loop.parametric import ParametricCost, ParametricLoop
from toolkit.plants.model_set import ModelSet

#: A stabilizing PI start for OLMR (not in the paper's gains), as tests/loop/test_parametric.py.
OLMR_GAINS = np.array([0.5, 0.02, 0.0, -0.1, -0.005, 0.0, 1.0, 0.1, 0.0])


def _bits(a):
    return np.ascontiguousarray(a, dtype=float).view(np.int64)


def _population(g, rng, m=9):
    """Gains around ``g``, two unstable rows and one that overflows on the way (inf and NaN)."""
    G = np.tile(g, (m, 1)) * (1 + 0.3 * rng.standard_normal((m, g.size)))
    G[0], G[1], G[2] = 6.0, -6.0, 1e100
    return G


def _casadi(pl: ParametricLoop, G, r, wJ):
    """Every model's raw J by CasADi's compiled parametric cost (ParametricCost's), shape (m, K)."""
    (f,), _ = compile_functions([pl.cost_function()])
    m, K = G.shape[0], pl.K
    out = f.map(m * K)(np.repeat(G, K, axis=0).T, np.tile(pl.params, (m, 1)).T, r, wJ)[0]
    return np.array(out).reshape(m, K)


def _box_set(key, kind, K=4, horizon=None):
    p = toolkit.Problem(key)
    drawn = ModelSet.box(p.plant, 0.2, ("gain", "delay"), sample=kind, n=3 * K, seed=1)
    T = horizon or p.horizon / 4  # a shorter horizon: the same loop, cheaper references
    loops = [SampledLoop(pl.paired(drawn.pairing), p.step, T) for pl in drawn.plants[:K]]
    return p, ParametricLoop(loops)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["corners", "lhs"])
@pytest.mark.parametrize("key", ["WB", "VL", "WW", "OR", "OLMR"])
def test_box_sets_bit_for_bit(key, kind, tmp_path, paper_gains):
    """Corners (delays on the step grid) and Latin-hypercube models (off it) on the paper plants and OLMR."""
    p, pl = _box_set(key, kind)
    if kind == "lhs":  # the sample's delays fall off the grid: gathered elements read four slots
        assert any(lp.elements[k].eps > 0 for lp in pl.loops for k in lp.elements)
    g = OLMR_GAINS if key == "OLMR" else paper_gains[key]["ca"]
    G = _population(g, np.random.default_rng(0))
    r, wJ = p.setpoints, p.weights
    k = ParametricKernel(pl, cache=tmp_path)
    J = k(G, pl.params, r, wJ, workers=2)
    ref = _casadi(pl, G, r, wJ)
    assert np.isfinite(ref).sum() >= 2 * pl.K and not np.all(np.isfinite(ref))  # both kinds of response
    np.testing.assert_array_equal(_bits(J), _bits(ref))


@pytest.mark.slow
@pytest.mark.parametrize("block", [8, 5])
def test_filtered_derivative_setpoints_tapped_delays_and_a_tail(block, tmp_path, odd_plant):
    """A filtered derivative, biproper and second-order elements, delays under a step and crossing one,
    and kernel blocks with a tail block or without."""
    E = Element.from_lags

    def plant(f):
        return Plant(((E(1.0 * f, [5.0 * f], [], 0.37 * f), E(-0.4, [3.0, 2.0 * f], [], 1.1 / f), Element(0.0)),
                      (E(0.3, [4.0], [2.0 * f], 0.5 * f), Element(0.8 * f, (1.0,), (4.0, 1.6, 1.0), 0.2),
                       E(0.2, [6.0], [], 0.04 * f)),
                      (Element(0.0), E(0.5, [2.0 / f], [], 0.3), E(1.2, [3.0], [], 1.3 * f))),
                     name="odd", horizon=20.0)
    loops = [SampledLoop(plant(f), 0.05, 20.0, derivative_filter=0.3) for f in (1.0, 1.15, 0.87)]
    pl = ParametricLoop(loops)
    lay = {x.key: x for x in pl._layout}
    assert lay[2, 2].gathered and not lay[0, 0].gathered and not lay[1, 2].gathered
    G = _population(np.array([0.8, 0.2, 0.1, 0.6, 0.15, 0.05, 0.7, 0.3, 0.02]), np.random.default_rng(3))
    r, wJ = np.array([1.0, -0.5, 0.3]), np.array([1.0, 0.7])
    k = ParametricKernel(pl, block, cache=tmp_path)
    assert k.layout["block"] == block and k.layout["blocks"] * block + k.layout["tail"] == pl.n_blocks * pl.L
    np.testing.assert_array_equal(_bits(k(G, pl.params, r, wJ)), _bits(_casadi(pl, G, r, wJ)))


@pytest.mark.slow
def test_a1_one_step_delay_is_tapped(tmp_path):
    p, pl = _box_set("A1", "lhs", K=3, horizon=30.0)
    assert not all(x.gathered for x in pl._layout)
    G = _population(np.tile([0.1, 0.01, 0.0], p.n), np.random.default_rng(4), m=6)
    k = ParametricKernel(pl, cache=tmp_path)
    np.testing.assert_array_equal(_bits(k(G, pl.params, p.setpoints, p.weights)),
                                  _bits(_casadi(pl, G, p.setpoints, p.weights)))


@pytest.mark.slow
def test_threads_and_lanes_split_the_units_only(tmp_path, paper_gains):
    p, pl = _box_set("WB", "lhs", K=5, horizon=30.0)
    k = ParametricKernel(pl, cache=tmp_path)
    G = _population(paper_gains["WB"]["ca"], np.random.default_rng(5), m=3 * k.lanes + 1)  # a partial vector
    one = k(G, pl.params, p.setpoints, p.weights, workers=1)
    np.testing.assert_array_equal(_bits(one), _bits(k(G, pl.params, p.setpoints, p.weights, workers=3)))
    np.testing.assert_array_equal(_bits(one[5:6, 2:4]), _bits(k(G[5:6], pl.params[2:4], p.setpoints, p.weights)))
    assert k(G[:0], pl.params, p.setpoints, p.weights).shape == (0, pl.K)
    with pytest.raises(ValueError, match=r"parameters \(K, "):
        k(G, pl.params[:, :-1], p.setpoints, p.weights)


def test_every_set_of_one_structure_shares_the_source():
    wb = toolkit.load_plant("WB")
    h, T = 0.05, 20.0

    def corner(fg, fd):
        return Plant(tuple(tuple(Element(el.gain * fg, el.num, el.den, el.delay * fd) for el in row)
                           for row in wb.elements), horizon=100.0)
    a = ParametricLoop([SampledLoop(pl, h, T) for pl in (wb, corner(1.2, 1.2), corner(0.8, 0.8))])
    b = ParametricLoop([SampledLoop(pl, h, T) for pl in (corner(1.1, 1.0), corner(0.9, 0.8), corner(1.05, 1.2))])
    assert a.structure == b.structure and not np.array_equal(a.params, b.params)
    pa, pb = coefficient_patterns(a, a.params), coefficient_patterns(b, b.params)
    assert pa == pb
    assert parametric_kernel_source(a, patterns=pa)[0] == parametric_kernel_source(b, patterns=pb)[0]


@pytest.mark.slow
def test_specialized_blocks_give_the_general_blocks_bits(tmp_path, paper_gains):
    """A Latin-hypercube set runs its off-grid models and its nominal one in blocks specialized to their
    zero and equal coefficients; the general block gives the same bits (finite and not)."""
    p, pl = _box_set("OR", "lhs", K=4, horizon=40.0)
    k = ParametricKernel(pl, cache=tmp_path)
    var = k.variants(pl.params)
    assert len(k.layout["patterns"]) == 2 and set(var) == {1, 2}  # the nominal model and the off-grid ones
    G = _population(paper_gains["OR"]["ca"], np.random.default_rng(6))
    J = k(G, pl.params, p.setpoints, p.weights)
    k.variants = lambda P: np.zeros(len(P), dtype=np.intc)
    np.testing.assert_array_equal(_bits(J), _bits(k(G, pl.params, p.setpoints, p.weights)))
    assert not np.all(np.isfinite(J))


def test_delayed_reads_are_the_cost_graphs_gather():
    """The kernel's description of the block's delayed reads is the index the CasADi cost gathers at."""
    _, pl = _box_set("OLMR", "lhs", K=3, horizon=30.0)
    off = pl._offsets(0)
    P = pl.params[1]
    idx = np.array(ca.evalf(pl._gather_index(ca.SX(P.tolist()), off))).ravel()
    want = [off[j, sign] + pl.window[j] + o - (0 if e is None else P[pl.lag_positions[e]])
            for j, sign, o, e in pl.delayed_reads()]
    np.testing.assert_array_equal(idx, want)


@pytest.mark.slow
def test_parametric_cost_and_robust_problem_run_in_the_kernel(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    p = toolkit.Problem("WB")
    rp = toolkit.RobustProblem(ModelSet.box(p.plant, 0.2, sample="lhs", n=3, seed=2), horizon=30.0)
    g = paper_gains["WB"]["ca"]
    G = np.vstack([g, 1.05 * g, np.full(6, 1e100), np.full(6, np.nan)])
    J = rp.costs(G)
    pc = rp._parametric()
    assert pc.kernel() is not None and rp.how == "compiled"
    assert np.all(J[2:] == np.inf) and np.all(np.isfinite(J[:2]))
    monkeypatch.setattr(pc, "_kern", False)  # CasADi's compiled cost, as before the kernel
    np.testing.assert_array_equal(pc.costs(G), J)
    vm = ParametricCost(pc.loop, weights=pc.weights, backend="vm")
    assert vm.kernel() is None
    np.testing.assert_array_equal(vm.costs(G[:2]), J[:2])


@pytest.mark.slow
def test_an_operation_the_kernel_does_not_emit_falls_back_to_casadi(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))

    def refuse(*args, **kw):
        raise UnsupportedGraph("SX operation 42 is not emitted by the kernel")
    monkeypatch.setattr(parametric_kernel, "emit_block", refuse)
    _, pl = _box_set("WB", "corners", K=3, horizon=20.0)
    pc = ParametricCost(pl)
    g = paper_gains["WB"]["ca"]
    J = pc.costs(g)
    assert pc.kernel() is None and pc.how == "compiled"
    np.testing.assert_array_equal(J, _casadi(pl, g[None], pc.setpoints, pc.weights))


def test_without_a_compiler_the_vm_runs_and_warns_once(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("PATH", "/nonexistent")
    _, pl = _box_set("WB", "corners", K=2, horizon=10.0)
    monkeypatch.setattr(toolkit.loop.parametric, "_LIBRARIES", {})
    pc = ParametricCost(pl)
    g = paper_gains["WB"]["ca"]
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        J = pc.costs(g)
        pc.costs_and_gradients(g)
    assert len([w for w in rec if issubclass(w.category, CompilerWarning)]) == 1
    assert pc.how == "vm" and pc.kernel() is None
    np.testing.assert_array_equal(J, ParametricCost(pl, backend="vm").costs(g))
    with pytest.raises(RuntimeError, match="no C compiler"):
        ParametricCost(pl, backend="compiled").costs(g)
