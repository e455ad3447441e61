"""L_cm, per-loop margins and the worst-case cost."""

import math

import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.analysis.classical import blt, ultimate_gain
from toolkit.loop.graph import SampledLoop
from toolkit.analysis.robustness import (effective_return_ratio, loop_margins, luyben_lcm, perturbed_plant,
                                 corner_costs, sampled_cost, worst_case_cost)
from toolkit.stability import return_difference


def _siso(gain=2.0, lag=5.0, delay=1.0, horizon=50.0):
    return Plant(((Element.from_lags(gain, [lag], [], delay),),), name="siso", horizon=horizon)


def test_lcm_of_blt_wood_berry_is_4_db():
    pl = toolkit.load_plant("WB")
    b = blt(pl)
    L, wp = luyben_lcm(pl, b["gains"])
    assert L == pytest.approx(4.0, abs=1e-6)
    assert 0.1 < wp < 1.0


def test_lcm_siso_is_peak_complementary_sensitivity():
    pl = _siso()
    g = [2.0, 0.5, 0.0]                                   # resonant: peak well above 0 dB
    L, wp = luyben_lcm(pl, g)
    assert L > 3.0
    w = np.geomspace(1e-3, 1e2, 200001)
    l = pl.freqresp(w)[:, 0, 0] * (g[0] + g[1] / (1j * w))
    assert L == pytest.approx(20 * np.log10(np.max(np.abs(l / (1 + l)))), abs=1e-6)


def test_margins_siso_against_ultimate_gain():
    pl = _siso()
    Ku, wu = ultimate_gain(pl[0, 0])
    m, = loop_margins(pl, [0.5 * Ku, 0.0, 0.0])
    assert m["gain_margin"] == pytest.approx(2.0, rel=1e-8)
    assert m["gain_margin_db"] == pytest.approx(20 * math.log10(2.0), rel=1e-8)
    assert m["phase_crossover"] == pytest.approx(wu, rel=1e-8)
    # phase margin from the crossover found by hand
    wc = m["gain_crossover"]
    l = 0.5 * Ku * pl.freqresp([wc])[0, 0, 0]
    assert abs(l) == pytest.approx(1.0, rel=1e-9)
    assert m["phase_margin_deg"] == pytest.approx(180 + np.degrees(np.angle(l)), rel=1e-9)


def test_effective_return_ratio_identity(paper_gains):
    """1 + l_i = det(I + G C) / (1 + g_jj c_j) for a 2 x 2 loop."""
    pl = toolkit.load_plant("WB")
    g = paper_gains["WB"]["ca"]
    w = np.array([0.02, 0.4, 3.0])
    s = 1j * w
    F = return_difference(pl, g, s)
    G = pl.freqresp(w)
    c = np.array([g[3 * k] + g[3 * k + 1] / s + g[3 * k + 2] * s for k in range(2)]).T
    for i in range(2):
        j = 1 - i
        l = effective_return_ratio(pl, g, i, w)
        np.testing.assert_allclose(1 + l, F / (1 + G[:, j, j] * c[:, j]), rtol=1e-12)


@pytest.mark.parametrize("key", ("WB", "VL", "WW", "OR"))
def test_paper_ca_margins_positive(paper_gains, key):
    pl = toolkit.load_plant(key)
    for m in loop_margins(pl, paper_gains[key]["ca"]):
        assert m["gain_margin"] > 1.0 and m["phase_margin_deg"] > 0.0


def test_sampled_cost_matches_problem(paper_gains):
    p = toolkit.Problem("WB", backend="vm")
    g = paper_gains["WB"]["ca"]
    assert sampled_cost(p.loop, g) == pytest.approx(p.cost(g), rel=1e-12)
    pp = perturbed_plant(p.plant, {(0, 0, "gain"): 1.2, (1, 0, "delay"): 0.8})
    assert pp[0, 0].gain == pytest.approx(12.8 * 1.2) and pp[1, 0].delay == pytest.approx(5.6)
    q = toolkit.Problem(pp, step=p.step, horizon=p.horizon, backend="vm")
    assert sampled_cost(SampledLoop(pp, p.step, p.horizon), g) == pytest.approx(q.cost(g), rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("key", ["WB", "OR"])
def test_kernel_corners_agree_with_the_fold(paper_gains, key):
    """The default evaluator (every corner in the set's compiled cost) gives the per-corner VM
    fold's J to rounding, on the same corners, with the same stability verdicts."""
    p = toolkit.Problem(key)
    g = paper_gains[key]["ca"]
    kern = worst_case_cost(p, g, mode="sample", n=6, seed=3)
    fold = worst_case_cost(p, g, mode="sample", n=6, seed=3, evaluator="fold")
    np.testing.assert_array_equal(kern["signs"], fold["signs"])
    np.testing.assert_array_equal(kern["stable"], fold["stable"])
    np.testing.assert_allclose(kern["J"], fold["J"], rtol=1e-12)
    assert np.all(np.isfinite(kern["J"])) and kern["worst_signs"].tolist() == fold["worst_signs"].tolist()
    loops = [SampledLoop(perturbed_plant(p.plant, {(0, 0, "gain"): f}), p.step, p.horizon) for f in (0.8, 1.2)]
    J = corner_costs(loops, g, p.setpoints, p.weights)
    assert corner_costs(loops, g, p.setpoints, p.weights).tolist() == J.tolist()   # the cached set: same bits
    np.testing.assert_allclose(J, [sampled_cost(lp, g, p.setpoints, p.weights) for lp in loops], rtol=1e-12)


def test_worst_case_corners_siso_exhaustive():
    pl = _siso()
    p = toolkit.Problem(pl, step=0.1, horizon=20.0, backend="vm")
    g = [0.8, 0.15, 0.0]
    r = worst_case_cost(p, g, rel=0.2)
    assert r["parameters"] == [(0, 0, "gain"), (0, 0, "delay")]
    assert r["signs"].shape == (4, 2)
    brute = []
    for sg in r["signs"]:
        pp = perturbed_plant(pl, {(0, 0, "gain"): 1 + 0.2 * sg[0], (0, 0, "delay"): 1 + 0.2 * sg[1]})
        brute.append(toolkit.Problem(pp, step=0.1, horizon=20.0, backend="vm").cost(g))
    np.testing.assert_allclose(r["J"], brute, rtol=1e-12)
    assert r["worst_J"] == pytest.approx(max(brute)) and r["worst_J"] >= r["nominal_J"]
    assert r["worst_corner"] == {(0, 0, "gain"): 1 + 0.2 * r["worst_signs"][0],
                                 (0, 0, "delay"): 1 + 0.2 * r["worst_signs"][1]}
    assert r["fractional"] == [] and r["stable"].all()


def test_worst_case_sample_wood_berry(paper_gains):
    p = toolkit.Problem("WB", backend="vm")
    g = paper_gains["WB"]["ca"]
    r = worst_case_cost(p, g, mode="sample", n=5, seed=7)
    assert len(r["parameters"]) == 8 and r["signs"].shape == (5, 8)
    assert r["worst_J"] >= r["nominal_J"] == pytest.approx(p.cost(g))
    assert len({tuple(s) for s in r["signs"]}) == 5        # no repeated corner
    again = worst_case_cost(p, g, mode="sample", n=5, seed=7, check_stability=False)
    np.testing.assert_array_equal(again["signs"], r["signs"])
    np.testing.assert_array_equal(again["J"], r["J"])
    with pytest.raises(ValueError, match="max_corners"):
        worst_case_cost(p, g, max_corners=100)


@pytest.mark.slow
def test_stable_worst_case_excludes_unstable_corners(paper_gains):
    """WB with the paper's GA gains at +-20 %: some sampled corners are unstable and their
    finite-horizon J dwarfs the stable ones'; the stable-only worst J is the largest J of the
    stable corners, not of all, and the unstable ones are counted apart."""
    p = toolkit.Problem("WB", backend="vm")
    g = paper_gains["WB"]["ga"]
    r = worst_case_cost(p, g, mode="sample", n=8, seed=0)
    st = r["stable"] & np.isfinite(r["J"])
    assert 0 < r["n_unstable"] == int(np.sum(~st)) and r["n_stable"] == int(np.sum(st))
    assert r["n_stable"] + r["n_unstable"] == 8
    assert r["worst_J_stable"] == r["J"][st].max() < r["J"][~st].min()
    assert r["worst_J_stable"] < r["worst_J"] == r["J"].max()
    k = next(i for i, s in enumerate(r["signs"]) if np.array_equal(s, r["worst_stable_signs"]))
    assert st[k] and r["J"][k] == r["worst_J_stable"]
    assert r["worst_J_stable"] >= r["nominal_J"]
    a = toolkit.analyze(p, g, worst_case="sample", n=8, seed=0)   # what the robustness phase stores
    assert a["J_worst_stable_20pct"] == r["worst_J_stable"] and a["J_worst_20pct"] == r["worst_J"]
    assert a["worst_case_unstable"] == r["n_unstable"]


def test_stable_worst_case_of_no_stable_corner_is_nan():
    """A loop unstable at every sampled corner has no stable worst J (nan), all corners counted unstable."""
    pl = _siso()
    p = toolkit.Problem(pl, step=0.1, horizon=20.0, backend="vm")
    Ku, _ = ultimate_gain(pl[0, 0])  # five times the ultimate gain: unstable at every corner
    r = worst_case_cost(p, [5 * Ku, 0.0, 0.0], rel=0.2)
    assert r["n_stable"] == 0 and r["n_unstable"] == 4
    assert math.isnan(r["worst_J_stable"]) and r["worst_stable_signs"] is None


def test_det_sign_flip_corner_is_unstable(paper_gains):
    """Gains of the diagonal down 20 %, off-diagonal up 20 %: det G(0) changes sign (Niederlinski)."""
    from toolkit.stability import nyquist_stable
    pl = toolkit.load_plant("WB")
    pp = perturbed_plant(pl, {(0, 0, "gain"): 0.8, (1, 1, "gain"): 0.8, (0, 1, "gain"): 1.2, (1, 0, "gain"): 1.2})
    assert np.sign(np.linalg.det(pp.dcgain())) != np.sign(np.linalg.det(pl.dcgain()))
    for g in (paper_gains["WB"]["ca"], blt(pl)["gains"]):
        ny = nyquist_stable(pp, g)
        assert not ny["stable"] and ny["encirclements"] % 2 == 1     # one real pole (plus pairs)
