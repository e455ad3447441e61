"""The parametric loop (one compiled library for a set of models) against each model's own Problem."""

import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.loop import parametric
from toolkit.codegen import compile_functions
from toolkit.loop.graph import SampledLoop
from toolkit.loop.parametric import ParametricCost, ParametricLoop

PLANTS = ("WB", "VL", "WW", "OR", "OLMR")
#: A stabilizing PI(D) start for OLMR (not in the paper's gains): small gains, the signs of BLT's.
OLMR_GAINS = np.array([0.5, 0.02, 0.0, -0.1, -0.005, 0.0, 1.0, 0.1, 0.0])


def _scaled(el: Element, gain=1.0, delay=1.0, lags=1.0) -> Element:
    """``el`` with its gain, delay and every time constant (numerator and denominator) scaled."""
    def poly(c):
        deg = len(c) - 1
        return tuple(float(a) * lags ** (deg - i) for i, a in enumerate(c))
    return Element(el.gain * gain, poly(el.num), poly(el.den), el.delay * delay).validated()


def _perturbed(plant: Plant, rng, rel=0.2, lags=True) -> Plant:
    rows = tuple(tuple(el if el.is_zero else
                       _scaled(el, *(1 + rel * rng.uniform(-1, 1, 3) * np.array([1, 1, 1 if lags else 0]))) for el in row)
                 for row in plant.elements)
    return Plant(rows, name=plant.name + " perturbed", horizon=plant.horizon, time_unit=plant.time_unit)


def _corner(plant: Plant, fg: float, fd: float) -> Plant:
    rows = tuple(tuple(el if el.is_zero else _scaled(el, fg, fd) for el in row) for row in plant.elements)
    return Plant(rows, name=plant.name + " corner", horizon=plant.horizon, time_unit=plant.time_unit)


def _gains(key, paper_gains):
    return OLMR_GAINS if key == "OLMR" else paper_gains[key]["ca"]


def _set(key, K=4, seed=0, lags=True):
    """A nominal problem and K-1 perturbed plants (gains, delays off the step grid, time constants)."""
    p = toolkit.Problem(key)
    T = p.horizon / 4  # shorter horizon: the same loop, cheaper VM references
    rng = np.random.default_rng(seed)
    plants = [p.plant] + [_perturbed(p.plant, rng, lags=lags) for _ in range(K - 1)]
    return [toolkit.Problem(pl, step=p.step, horizon=T, backend="vm") for pl in plants]


@pytest.mark.slow
@pytest.mark.parametrize("key", PLANTS)
def test_every_model_matches_its_own_problem(key, paper_gains):
    probs = _set(key)
    pc = ParametricCost([q.loop for q in probs])
    g = _gains(key, paper_gains)
    J = pc.costs(np.vstack([g, 0.9 * g]))
    ref = np.array([[q.cost(x) for q in probs] for x in (g, 0.9 * g)])
    assert J.shape == (2, len(probs))
    assert np.all(np.isfinite(ref))
    # measured: at most 4e-14 relative on these plants
    np.testing.assert_allclose(J, ref, rtol=1e-12, atol=0)
    assert pc.how in ("compiled", "cached")


@pytest.mark.slow
@pytest.mark.parametrize("key", ("WB", "OLMR"))
def test_gradients_match_problem_and_finite_differences(key, paper_gains):
    probs = _set(key, K=3)
    pc = ParametricCost([q.loop for q in probs])
    g = _gains(key, paper_gains)
    J, dJ = pc.costs_and_gradients(g)
    assert dJ.shape == (3, 3 * probs[0].n)
    for k, q in enumerate(probs):
        Jq, dq = q.gradient(g)
        assert J[k] == pytest.approx(Jq, rel=1e-12)
        np.testing.assert_allclose(dJ[k], dq, rtol=1e-9, atol=1e-9 * np.abs(dq).max())
    # central differences of the compiled parametric cost itself
    eps = 1e-6 * np.maximum(np.abs(g), 1e-2)
    E = np.diag(eps)
    Jp, Jm = pc.costs(g + E), pc.costs(g - E)
    fd = ((Jp - Jm) / (2 * eps[:, None])).T
    np.testing.assert_allclose(dJ, fd, rtol=1e-5, atol=1e-6 * np.abs(dJ).max())


def test_both_input_stores_give_the_same_j_bit_for_bit(paper_gains):
    probs = _set("WW", K=2)
    pl = ParametricLoop([q.loop for q in probs])
    g = paper_gains["WW"]["ca"]
    for P in pl.params:
        a = pl.cost_function(store="buffer")(g, P, [1.0, 1.0], [1.0, 1.0])
        b = pl.cost_function(store="window")(g, P, [1.0, 1.0], [1.0, 1.0])
        assert float(a[0]) == float(b[0])
        assert np.array_equal(np.array(a[1]), np.array(b[1]))


@pytest.mark.slow
def test_filtered_derivative_and_setpoints(paper_gains):
    p = toolkit.Problem("WB")
    plants = [p.plant, _corner(p.plant, 1.1, 0.85), _corner(p.plant, 0.9, 1.13)]
    kw = dict(step=p.step, horizon=30.0, derivative_filter=0.4, setpoints=(1.0, -0.5), weights=(1.0, 0.3))
    probs = [toolkit.Problem(pl, backend="vm", **kw) for pl in plants]
    pc = ParametricCost([q.loop for q in probs], weights=kw["weights"], setpoints=kw["setpoints"])
    g = paper_gains["WB"]["ga"]
    np.testing.assert_allclose(pc.costs(g)[0], [q.cost(g) for q in probs], rtol=1e-12)


@pytest.mark.slow
def test_general_elements_biproper_second_order_and_sub_step_delays():
    """A biproper lead-lag (D != 0), a second-order element, a zero path, and delays under one step."""
    E = Element.from_lags

    def plant(f):
        return Plant(((E(1.0 * f, [5.0 * f], [], 0.37 * f), E(-0.4, [3.0, 2.0 * f], [], 1.1 / f), Element(0.0)),
                      (E(0.3, [4.0], [2.0 * f], 0.5 * f), Element(0.8 * f, (1.0,), (4.0, 1.6, 1.0), 0.2),
                       E(0.2, [6.0], [], 0.04 * f)),
                      (Element(0.0), E(0.5, [2.0 / f], [], 0.3), E(1.2, [3.0], [], 0.0))), name="odd", horizon=20.0)
    probs = [toolkit.Problem(plant(f), step=0.05, backend="vm") for f in (1.0, 1.15, 0.87)]
    pc = ParametricCost([q.loop for q in probs], backend="vm")
    g = np.array([0.8, 0.2, 0.1, 0.6, 0.15, 0.05, 0.7, 0.3, 0.02])
    np.testing.assert_allclose(pc.costs(g)[0], [q.cost(g) for q in probs], rtol=1e-12)
    J, dJ = pc.costs_and_gradients(g)
    for k, q in enumerate(probs):
        np.testing.assert_allclose(dJ[k], q.gradient(g)[1], rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_one_compile_serves_two_sets_of_one_structure(tmp_path, monkeypatch, paper_gains):
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    monkeypatch.setattr(parametric, "_LIBRARIES", {})
    p = toolkit.Problem("WB")
    h, T = p.step, 20.0

    def loops(plants):
        return [SampledLoop(pl, h, T) for pl in plants]
    # the same lag extremes (delays x 0.8 and x 1.2 present), other gains: the same structure
    a = ParametricLoop(loops([p.plant, _corner(p.plant, 1.2, 1.2), _corner(p.plant, 0.8, 0.8)]))
    b = ParametricLoop(loops([_corner(p.plant, 1.1, 1.0), _corner(p.plant, 0.9, 0.8), _corner(p.plant, 1.05, 1.2),
                              _corner(p.plant, 0.7, 1.1)]))
    assert a.structure == b.structure and hash(a.structure) == hash(b.structure)
    assert not np.array_equal(a.params[:3], b.params[:3])
    g = paper_gains["WB"]["ca"]
    ca_, cb = ParametricCost(a), ParametricCost(b)
    ca_.costs(g)
    assert ca_.how == "compiled"
    Jb = cb.costs(g)
    assert cb.how == "cached" and ca_.kernel() is not None  # the costs' SIMD kernel: one for both sets
    assert len(list(tmp_path.glob("*.so"))) == 1
    # CasADi's cost (the gradient's, and the fallback): a fresh process would find it on disk, the same C
    (_,), how = compile_functions([b.cost_function()], cache=tmp_path)
    assert how == "compiled" and len(list(tmp_path.glob("*.so"))) == 2
    (_,), how = compile_functions([a.cost_function()], cache=tmp_path)
    assert how == "cached" and len(list(tmp_path.glob("*.so"))) == 2
    ref = [toolkit.Problem(q.plant, step=h, horizon=T, backend="vm").cost(g) for q in b.loops]
    np.testing.assert_allclose(Jb[0], ref, rtol=1e-12)
    # other delays (a longer window): another structure
    c = ParametricLoop(loops([p.plant, _corner(p.plant, 1.0, 1.3), _corner(p.plant, 1.0, 0.8)]))
    assert c.structure != a.structure


@pytest.mark.parametrize("change, words", [
    (lambda pl, h: SampledLoop(pl, h / 2, 20.0), "step"),
    (lambda pl, h: SampledLoop(pl, h, 25.0), "horizon"),
    (lambda pl, h: SampledLoop(pl, h, 20.0, derivative_filter=0.1), "derivative filter"),
    (lambda pl, h: SampledLoop(Plant(((pl[0, 0], Element(0.0)), pl.elements[1]), horizon=100.0), h, 20.0),
     "element (1,2) is zero"),
    (lambda pl, h: SampledLoop(Plant(((Element.from_lags(12.8, [16.7, 1.0], [], 1.0), pl[0, 1]), pl.elements[1]),
                                     horizon=100.0), h, 20.0), "element (1,1) has order 2"),
])
def test_mixed_structures_are_refused_in_one_line(change, words):
    pl = toolkit.load_plant("WB")
    h = 0.05
    with pytest.raises(ValueError) as exc:
        ParametricLoop([SampledLoop(pl, h, 20.0), change(pl, h)])
    msg = str(exc.value)
    assert words in msg and "\n" not in msg


@pytest.mark.slow
def test_short_and_crossing_delays_are_tapped(paper_gains):
    """Delays of one step, under one step, and crossing from under a step to many: tapped, the same J."""
    wb = toolkit.load_plant("WB")
    h, T = 0.05, 20.0

    def with_11(delay):
        return Plant(((Element.from_lags(12.8, [16.7], [], delay), wb[0, 1]), wb.elements[1]), horizon=100.0)
    plants = [with_11(dl) for dl in (0.07, 0.0, 0.03, 0.05, 0.6)]
    loops = [SampledLoop(pl, h, T) for pl in plants]
    pl = ParametricLoop(loops)
    lay = {x.key: x for x in pl._layout}
    assert not lay[0, 0].gathered and lay[1, 0].gathered
    g = paper_gains["WB"]["ca"]
    pc = ParametricCost(pl, backend="vm")
    ref = [toolkit.Problem(p, step=h, horizon=T, backend="vm").cost(g) for p in plants]
    np.testing.assert_allclose(pc.costs(g)[0], ref, rtol=1e-12)
    # a block longer than the 1.0 delay (20 steps) allows gathering: that element is tapped instead
    loop = SampledLoop(wb, h, T)
    long = ParametricLoop([loop], block=40)
    assert long.L == 40 and not {x.key: x for x in long._layout}[0, 0].gathered
    assert ParametricLoop([loop]).L <= 19
    J = ParametricCost(long, backend="vm").costs(g)[0, 0]
    assert J == pytest.approx(toolkit.Problem(wb, step=h, horizon=T, backend="vm").cost(g), rel=1e-12)


def test_bad_input_is_refused():
    pl = toolkit.load_plant("WB")
    with pytest.raises(ValueError, match="at least one model"):
        ParametricLoop([])
    loop = SampledLoop(pl, 0.05, 20.0)
    with pytest.raises(ValueError, match="block must be a positive int"):
        ParametricLoop([loop], block=0)
    pc = ParametricCost([loop], backend="vm")
    with pytest.raises(ValueError, match=r"\(m, 6\)"):
        pc.costs(np.zeros((2, 5)))
    J = pc.costs(np.array([[np.nan] * 6, [0.2, 0.002, 0.2, -0.2, -0.01, -0.5]]))
    assert J.shape == (2, 1) and J[0, 0] == np.inf and np.isfinite(J[1, 0])
    with pytest.raises(ValueError, match="weights"):
        ParametricCost([loop], weights=(1.0, -1.0))
