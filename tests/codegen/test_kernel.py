"""The SIMD population kernel against CasADi's cost of the same graph: the same bits."""

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit.codegen.kernel import CostKernel, UnsupportedGraph, emit_block, kernel_source
from toolkit.loop.graph import SampledLoop


def _population(rng, m, d):
    G = rng.uniform(-0.5, 0.5, (m, d)) * rng.choice([0.01, 0.1, 1.0, 10.0], (m, d))
    G[0], G[1] = 6.0, -6.0  # unstable
    G[2] = 1e4  # violently unstable: inf and NaN on the way
    return G


def _vm(loop, G, r, wJ=(1.0, 1.0)):
    J, itse, isco = loop.cost_function().map(G.shape[0])(G.T, r, ca.DM(wJ))
    return np.array(J).ravel(), np.array(itse).T, np.array(isco).T


def _bits(a):
    return np.ascontiguousarray(a, dtype=float).view(np.int64)


@pytest.mark.slow
@pytest.mark.parametrize("Tf", [0.0, 0.3])
@pytest.mark.parametrize("block", [16, 7])
def test_kernel_is_the_casadi_cost_bit_for_bit(Tf, block, tmp_path, odd_plant):
    """Any kernel block length (with a tail block or without) gives CasADi's bits, non-finite ones too."""
    loop = SampledLoop(odd_plant, 0.05, 20.0, derivative_filter=Tf, block=16)
    G = _population(np.random.default_rng(0), 21, 9)
    r, wJ = np.array([1.0, -0.5, 0.3]), np.array([1.0, 0.7])
    k = CostKernel(loop, block, cache=tmp_path)
    assert k.lanes in (2, 4, 8) and k.layout["block"] == block
    J, itse, isco = k(G, r, wJ, terms=True)
    Jv, itv, isv = _vm(loop, G, r, wJ)
    assert not np.all(np.isfinite(J))  # the test covers blown-up responses
    np.testing.assert_array_equal(_bits(J), _bits(Jv))
    np.testing.assert_array_equal(_bits(itse), _bits(itv))
    np.testing.assert_array_equal(_bits(isco), _bits(isv))


@pytest.mark.slow
@pytest.mark.parametrize("key", ["WB", "VL", "WW", "OR", "OLMR", "TY", "A1"])
def test_catalogue_plants_bit_for_bit(key, tmp_path):
    plant = toolkit.load_plant(key)
    p = toolkit.Problem(plant, horizon=min(plant.horizon, 30.0), backend="vm")
    G = _population(np.random.default_rng(1), 11, p.n_gains)
    J = CostKernel(p.loop, cache=tmp_path)(G, p.setpoints, p.weights, workers=2)
    np.testing.assert_array_equal(_bits(J), _bits(_vm(p.loop, G, p.setpoints)[0]))


def test_threads_and_lanes_split_the_rows_only(tmp_path):
    loop = SampledLoop(toolkit.load_plant("WB"), 0.1, 30.0)
    k = CostKernel(loop, cache=tmp_path)
    G = _population(np.random.default_rng(2), 3 * k.lanes + 1, 6)  # a partly filled last vector
    one = k(G, np.ones(2), np.ones(2), workers=1)
    np.testing.assert_array_equal(_bits(one), _bits(k(G, np.ones(2), np.ones(2), workers=3)))
    np.testing.assert_array_equal(_bits(one[5:6]), _bits(k(G[5:6], np.ones(2), np.ones(2))))


@pytest.mark.slow
def test_problem_costs_run_in_the_kernel(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    p = toolkit.Problem("WB")
    g = paper_gains["WB"]["ca"]
    G = np.vstack([g, 1.01 * g, np.full(6, 1e4)])
    J = p.cost_batch(G, workers=2)
    assert p._kern and p.how == "compiled" and J[2] == np.inf
    assert p.cost(g) == J[0]
    itse, isco = p.terms(g)
    assert itse.sum() + isco.sum() == pytest.approx(J[0], rel=1e-15)
    vm = toolkit.Problem("WB", backend="vm")
    np.testing.assert_array_equal(vm.cost_batch(G), J)
    assert not vm._kern and vm.how == "vm"


def test_source_is_a_short_loop():
    loop = SampledLoop(toolkit.load_plant("WB"), 0.01, 100.0)  # 10 000 steps
    src, lay = kernel_source(loop, 8)
    assert lay["block"] == 8 and lay["blocks"] * 8 + lay["tail"] == loop.n_blocks * loop.L
    assert len(src) < 100_000 and "memmove" in src and "vector_size" in src


def test_unknown_operation_is_refused():
    x = ca.SX.sym("x")
    with pytest.raises(UnsupportedGraph, match="SX operation"):
        emit_block(ca.Function("f", [x], [ca.sin(x)]), lambda i, nz: "x", lambda i, nz: "y")


def test_without_a_compiler_the_vm_runs_and_warns_once(tmp_path, monkeypatch, paper_gains):
    from toolkit.codegen import CompilerWarning
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("PATH", "/nonexistent")
    p = toolkit.Problem("WB", horizon=10.0)
    g = paper_gains["WB"]["ca"]
    with pytest.warns(CompilerWarning, match="virtual machine") as rec:
        J = p.cost_batch(np.vstack([g, g]))
        p.gradient(g)
    assert len([w for w in rec if issubclass(w.category, CompilerWarning)]) == 1
    assert p.how == "vm" and J[0] == toolkit.Problem("WB", horizon=10.0, backend="vm").cost(g)
