"""The polish's External block against CasADi's SX block and its derivatives, bit for bit."""

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.codegen import external
from toolkit.codegen.external import BlockLibrary, program
from toolkit.loop.graph import SampledLoop
from toolkit.optimize import ipopt_polish


def _plant():
    E = Element.from_lags
    return Plant(((E(1.0, [5.0], [], 0.37), E(-0.4, [3.0, 2.0], [], 1.1)),
                  (E(0.3, [4.0], [2.0], 0.5), Element(0.8, (1.0,), (4.0, 1.6, 1.0), 0.2))),
                 name="odd2", horizon=15.0)


def _same(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def _inputs(F, rng):
    return [rng.uniform(-1, 1, F.sparsity_in(i).shape) if F.nnz_in(i) else ca.DM(F.sparsity_in(i))
            for i in range(F.n_in())]


@pytest.mark.slow
@pytest.mark.parametrize("Tf,block", [(0.0, 40), (0.3, 7)])
def test_block_and_derivatives_are_the_sx_ones(Tf, block, tmp_path):
    """block, adj1_block, and their tangents in 1, 2, 4 directions (native) and 3 (CasADi's map of fwd1)."""
    loop = SampledLoop(_plant(), 0.05, 15.0, derivative_filter=Tf, block=block)
    b = loop._block
    E = BlockLibrary(b, cache=tmp_path).function
    assert E.is_a("External")
    pairs = [(b, E), (b.reverse(1), E.reverse(1))]
    for N in (1, 2, 3, 4):
        pairs += [(b.forward(N), E.forward(N)), (b.reverse(1).forward(N), E.reverse(1).forward(N))]
    rng = np.random.default_rng(0)
    for F, G in pairs:
        assert (F.n_in(), F.n_out()) == (G.n_in(), G.n_out())
        for _ in range(2):
            x = _inputs(F, rng)
            for u, v in zip(F.call(x), G.call(x)):
                assert _same(u, v), F.name()
    # the powers of two are the library's own entry points, not CasADi's map of fwd1
    assert E.forward(4).is_a("External") and E.reverse(1).forward(2).is_a("External")


def test_program_runs_group_independent_instructions():
    loop = SampledLoop(_plant(), 0.05, 15.0, block=20)
    F = loop._block.reverse(1)
    code, K, nv, nt = program(F)
    assert code.dtype == np.uint16 and code[-2] == external.END and nt == 0
    runs, k, ops = 0, 0, 0
    while code[k] != external.END:
        runs, ops, k = runs + 1, ops + code[k + 1], k + 2 + 3 * code[k + 1]
    assert ops == F.n_instructions() and runs < ops / 4 and nv <= F.sz_w() * 4


@pytest.mark.slow
def test_polish_is_the_vms_bit_for_bit(tmp_path, monkeypatch, paper_gains):
    """The solver on the External and on the SX block (backend='vm'): the same Hessian and the same polish."""
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    g = np.asarray(paper_gains["WB"]["ca"], dtype=float)
    fast = toolkit.Problem("WB", horizon=20.0)
    vm = toolkit.Problem("WB", horizon=20.0, backend="vm")
    opts = dict(max_iter=200, tol=1e-10, hessian="exact", print_level=0, ipopt_options={})
    (fe, se), (fv, sv) = (ipopt_polish._problem_solver(p, **opts) for p in (fast, vm))
    assert ipopt_polish._external_block(fast) is not None and ipopt_polish._external_block(vm) is None
    called = set()

    def walk(F):
        for k in range(F.n_instructions()):
            if F.instruction_id(k) == ca.OP_CALL:
                h = F.instruction_MX(k).which_function()
                called.add((h.name(), h.class_name()))
                if h.is_a("MXFunction"):
                    walk(h)
    walk(se.get_function("nlp_hess_l"))
    # the six directions as one sweep, reaching the blocks as calls of four and two directions of the library
    assert {("fwd4_adj1_block", "External"), ("fwd2_adj1_block", "External")} <= called
    assert not any(c == "Map" or n.startswith("fwd6") and c != "MXFunction" for n, c in called)
    s = ipopt_polish.variable_scale(g, *fast.bounds)
    rng = np.random.default_rng(1)
    for _ in range(3):
        z = g / s * (1 + 1e-3 * rng.standard_normal(g.size))
        args = [z, np.append(s, 15.0), 1.0, ca.DM(0, 1)]
        for name, n in (("nlp_f", 2), ("nlp_grad_f", 2), ("nlp_hess_l", 4)):
            for u, v in zip(se.get_function(name).call(args[:n]), sv.get_function(name).call(args[:n])):
                assert _same(u, v), name
    a, b = (toolkit.polish(p, g, require_stable=True) for p in (fast, vm))
    assert a.fun == b.fun and np.array_equal(a.x, b.x) and (a.nit, a.status) == (b.nit, b.status)


@pytest.mark.slow
@pytest.mark.parametrize("aggregate", ["max", "mean"])
def test_robust_polish_is_the_vms_bit_for_bit(tmp_path, monkeypatch, paper_gains, aggregate):
    """A RobustProblem's polish (the epigraph NLP of every model's J, or their mean) on the External of
    its set's parametric block and on the VM (backend='vm'): the same Ipopt run, bit for bit."""
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    g = np.asarray(paper_gains["WB"]["ca"], dtype=float)
    models = toolkit.ModelSet.box("WB", 0.2, sample="lhs", n=3, seed=0)
    fast = toolkit.RobustProblem(models, aggregate=aggregate, horizon=20.0)
    vm = toolkit.RobustProblem(models, aggregate=aggregate, horizon=20.0, backend="vm")
    assert ipopt_polish._external_block(fast) is not None and ipopt_polish._external_block(vm) is None
    a, b = (toolkit.polish(p, g, max_iter=8) for p in (fast, vm))
    assert a.fun == b.fun and np.array_equal(a.x, b.x) and (a.nit, a.status) == (b.nit, b.status)
    assert a.nit > 1


@pytest.mark.slow
def test_no_compiler_polishes_on_the_vm(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    p = toolkit.Problem("WB", horizon=20.0)
    g = np.asarray(paper_gains["WB"]["ca"], dtype=float)
    ref = toolkit.polish(p, g)
    q = toolkit.Problem("WB", horizon=20.0)
    monkeypatch.setattr(external, "build_library", lambda *a, **k: (None, "vm"))
    assert ipopt_polish._external_block(q) is None
    r = toolkit.polish(q, g)
    assert r.fun == ref.fun and np.array_equal(r.x, ref.x)


@pytest.mark.slow
def test_32_bit_programs_run_the_same(tmp_path):
    """A program whose fields do not fit 16 bits runs on the 32-bit interpreter: the same values."""
    loop = SampledLoop(_plant(), 0.05, 15.0, block=40)
    b = loop._block
    lib = BlockLibrary(b, cache=tmp_path)
    handle, programs = external._LOADED[str(lib.path)]
    x = _inputs(b, np.random.default_rng(2))
    ref = lib.function.call(x)
    code, K, nv, nt, sin, sout = programs[0]
    wide = np.ascontiguousarray(code.astype(np.int32))
    handle.tk_set(0, wide.ctypes.data, 1, K.ctypes.data, nv, nt, sin.ctypes.data, sout.ctypes.data)
    try:
        assert all(_same(u, v) for u, v in zip(ref, lib.function.call(x)))
    finally:
        handle.tk_set(0, code.ctypes.data, 0, K.ctypes.data, nv, nt, sin.ctypes.data, sout.ctypes.data)
