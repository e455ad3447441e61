"""Closed-loop stability: sampled spectral radius against the continuous Nyquist count."""

import math

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.analysis.classical import ultimate_gain
from toolkit.loop.graph import SampledLoop
from toolkit.stability import closed_loop_stable, neutral_check, nyquist_stable, one_step_function, return_difference, sampled_closed_loop_matrix, sampled_spectral_radius

PAPER = ("WB", "VL", "WW", "OR")


@pytest.fixture(scope="module")
def problems():
    # backend="vm": nothing here evaluates J through the compiled path
    return {k: toolkit.Problem(k, backend="vm") for k in PAPER}


def _siso(gain=2.0, lag=5.0, delay=1.0):
    return Plant(((Element.from_lags(gain, [lag], [], delay),),), name="siso", horizon=50.0)


@pytest.mark.parametrize("key", PAPER)
@pytest.mark.parametrize("alg", ("ga", "es", "ca"))
def test_paper_gains_stable_both_ways(problems, paper_gains, key, alg):
    r = closed_loop_stable(problems[key], paper_gains[key][alg])
    assert r["stable"] and r["sampled_stable"] and r["agree"]
    assert 0.99 < r["spectral_radius"] < 1.0          # slow integrating modes just inside
    ny = r["nyquist"]
    assert ny["encirclements"] == 0 and abs(ny["winding"]) < 1e-3
    assert ny["n_integrators"] == pytest.approx(2.0, abs=0.01)
    assert ny["neutral"]["stable"] and ny["unresolved"] == 0


@pytest.mark.parametrize("name,scale", [
    ("10x", np.full(6, 10.0)),
    ("flip loop 1", np.array([-1, -1, -1, 1, 1, 1.0])),
    ("flip loop 2", np.array([1, 1, 1, -1, -1, -1.0])),
    ("flip both", -np.ones(6)),
    ("3x derivative", np.array([1, 1, 3, 1, 1, 3.0])),
])
def test_unstable_gains_both_ways(problems, paper_gains, name, scale):
    r = closed_loop_stable(problems["WB"], paper_gains["WB"]["ca"] * scale)
    assert not r["stable"] and not r["sampled_stable"] and r["agree"]
    assert r["spectral_radius"] > 1.0
    assert r["nyquist"]["encirclements"] >= 1 or not r["nyquist"]["neutral"]["stable"]


def test_sign_flip_counts_one_real_pole(problems, paper_gains):
    # positive feedback in one integrating loop: one real right-half-plane pole
    g = paper_gains["WB"]["ca"] * np.array([-1, -1, -1, 1, 1, 1.0])
    ny = nyquist_stable(problems["WB"].loop.plant, g)
    assert ny["encirclements"] == 1 and ny["neutral"]["stable"]


@pytest.mark.parametrize("key", ("WB", "OR"))
def test_marginal_family_boundaries_agree(problems, paper_gains, key):
    """Scale both Kp until instability: the Nyquist boundary brackets the sampled one within 1 %."""
    p = problems[key]
    g0 = paper_gains[key]["ca"]

    def fam(k):
        g = g0.copy()
        g[[0, 3]] *= k
        return g

    a, b = 1.0, 1.0
    while nyquist_stable(p.loop.plant, fam(b))["stable"]:
        a, b = b, 2 * b
    for _ in range(25):
        m = 0.5 * (a + b)
        if nyquist_stable(p.loop.plant, fam(m))["stable"]:
            a = m
        else:
            b = m
    k_nyq = 0.5 * (a + b)
    assert sampled_spectral_radius(p, fam(0.99 * k_nyq)) < 1.0
    assert sampled_spectral_radius(p, fam(1.01 * k_nyq)) > 1.0


def test_siso_proportional_boundary_is_ultimate_gain():
    pl = _siso()
    Ku, wu = ultimate_gain(pl[0, 0])
    loop = SampledLoop(pl, 0.05, 50.0)
    for f, stable in ((0.98, True), (1.02, False)):
        g = [f * Ku, 0.0, 0.0]                      # Ki = 0: the unread integrator is left out
        assert (sampled_spectral_radius(loop, g) < 1.0) is stable
        ny = nyquist_stable(pl, g)
        assert ny["stable"] is stable
        assert ny["encirclements"] == (0 if stable else 2)   # a complex pair crosses
        assert ny["n_integrators"] == pytest.approx(0.0, abs=1e-3)


def test_siso_integrator_sign():
    pl = _siso()
    ok = nyquist_stable(pl, [0.5, 0.05, 0.0])
    bad = nyquist_stable(pl, [0.5, -0.05, 0.0])        # integral action of the wrong sign
    assert ok["stable"] and ok["n_integrators"] == pytest.approx(1.0, abs=1e-3)
    assert not bad["stable"] and bad["encirclements"] == 1
    loop = SampledLoop(pl, 0.05, 50.0)
    assert sampled_spectral_radius(loop, [0.5, 0.05, 0.0]) < 1 < sampled_spectral_radius(loop, [0.5, -0.05, 0.0])


@pytest.mark.parametrize("a,stable", [(0.5, True), (-0.9, True), (1.5, False), (-1.1, False)])
def test_neutral_difference_operator(a, stable):
    # c g -> Kd * gain/lag * exp(-s): the neutral chain is stable iff |a| < 1
    pl = _siso()
    g = [0.1, 0.05, a * 5.0 / 2.0]
    neu = neutral_check(pl, g)
    assert neu["neutral"] and neu["A"][0, 0] == pytest.approx(a)
    assert neu["stable"] is stable
    assert neu["abscissa"] == pytest.approx(-np.log(1 / abs(a)), rel=1e-9)
    assert nyquist_stable(pl, g)["stable"] is stable
    assert (sampled_spectral_radius(SampledLoop(pl, 0.05, 50.0), g) < 1.0) is stable
    # a derivative filter removes the neutral part
    assert not neutral_check(pl, g, derivative_filter=0.1)["neutral"]


def test_filtered_derivative_agrees(paper_gains):
    p = toolkit.Problem("WB", derivative_filter=0.1, backend="vm")
    for scale, stable in ((1.0, True), (3.0, False)):
        r = closed_loop_stable(p, paper_gains["WB"]["ca"] * scale)
        assert r["agree"] and r["stable"] is stable


def test_jacobian_is_the_one_step_map(problems, paper_gains):
    """A z equals the one-step map on the dynamic coordinates (r = 0, linear)."""
    p = problems["OR"]
    g = paper_gains["OR"]["ca"]
    A, idx = sampled_closed_loop_matrix(p, g)
    l1 = SampledLoop(p.loop.plant, p.step, p.horizon, block=1)
    F = one_step_function(l1)
    rng = np.random.default_rng(0)
    z = np.zeros(l1.n_state + l1.n_hist)
    z[idx] = rng.standard_normal(idx.size)
    zn = np.array(F(z, g, ca.DM.zeros(2), ca.DM([0, 0, 0, 0, 1]))).ravel()
    np.testing.assert_allclose(A @ z[idx], zn[idx], rtol=1e-12, atol=1e-12)
    # accumulators and the unused filter state are not in the matrix
    lay = l1.state_layout
    for key in ("itse", "isco", "xi"):
        assert not set(range(lay[key].start, lay[key].stop)) & set(idx.tolist())


def test_return_difference_matches_freqresp(problems, paper_gains):
    pl = problems["WB"].loop.plant
    g = paper_gains["WB"]["ca"]
    w = np.array([0.01, 0.3, 2.0])
    G = pl.freqresp(w)
    C = np.array([[g[3 * i] + g[3 * i + 1] / (1j * x) + g[3 * i + 2] * 1j * x for i in range(2)] for x in w])
    ref = np.linalg.det(np.eye(2) + G * C[:, None, :])
    np.testing.assert_allclose(return_difference(pl, g, 1j * w), ref, rtol=1e-12)


@pytest.mark.parametrize("scale", [1.0, 10.0, -1.0])
@pytest.mark.parametrize("key", PAPER)
def test_is_stable_is_the_nyquist_verdict(problems, paper_gains, key, scale):
    from toolkit.stability import is_stable
    g = paper_gains[key]["ca"] * scale
    assert is_stable(problems[key], g) == closed_loop_stable(problems[key], g)["stable"]
    if scale != 10.0:                                # 10x is stable on WW, unstable elsewhere
        assert is_stable(problems[key], g) == (scale == 1.0)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_closed_form_determinants_match_lapack(n):
    from toolkit.stability.frequency import _det_identity_plus
    rng = np.random.default_rng(n)
    M = rng.normal(size=(50, n, n)) + 1j * rng.normal(size=(50, n, n))
    np.testing.assert_allclose(_det_identity_plus(M), np.linalg.det(np.eye(n) + M), rtol=1e-12, atol=1e-12)


def test_contour_cache_does_not_change_the_verdict(problems, paper_gains):
    """The plant's response on the contour is cached per plant: a second call, and a call after
    clearing the cache, give the same count to the last bit."""
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    plant, g = problems["OR"].loop.plant, paper_gains["OR"]["ga"]
    a = nyquist_stable(plant, g)
    contour._CONTOUR_CACHE.clear()
    b = nyquist_stable(plant, g)
    c = nyquist_stable(plant, g)
    assert a["winding"] == b["winding"] == c["winding"] and np.array_equal(a["w"], c["w"])


def test_contour_radius_is_set_by_the_fastest_lag_not_the_shortest_delay():
    """Alatiqi's A1 has a 0.01 min delay; its fastest lag is ~4 min. The grid stays small."""
    from toolkit.stability import default_w_max, dynamic_time_scale, frequency_grid, time_scales
    a1 = toolkit.load_plant("A1")
    assert time_scales(a1)[0] == pytest.approx(0.01)
    assert 1.0 < dynamic_time_scale(a1) < 10.0
    assert default_w_max(a1) == pytest.approx(1e3 / dynamic_time_scale(a1))
    assert frequency_grid(a1).size < 100_000
    siso = _siso(lag=5.0, delay=1.0)
    assert dynamic_time_scale(siso) == pytest.approx(5.0)
    pure = Plant(((Element.from_lags(2.0, [], [], 1.5),),), name="pure", horizon=10.0)
    assert dynamic_time_scale(pure) == pytest.approx(1.5)            # no lag: the delay


@pytest.mark.parametrize("key", ["WB", "WW"])
def test_shifted_count_matches_the_sampled_slowest_mode(problems, paper_gains, key):
    """nyquist_decay(sigma) says 'settled' iff sigma is below 1/tau, tau = -h/ln(rho) from the
    sampled loop (an independent computation), on either side of it by 10 %."""
    import math
    from toolkit.stability import is_stable, nyquist_decay
    p, g = problems[key], paper_gains[key]["ca"]
    tau = -p.step / math.log(sampled_spectral_radius(p, g))
    assert tau > p.horizon                       # these optima have a mode slower than T
    below, above = nyquist_decay(p.loop.plant, g, 0.9 / tau), nyquist_decay(p.loop.plant, g, 1.1 / tau)
    assert below["settled"] and below["encirclements"] == 0 and below["unresolved"] == 0
    assert not above["settled"] and above["encirclements"] >= 1
    assert not is_stable(p, g, 1.0 / p.horizon) and is_stable(p, g)


def test_shifted_count_refuses_a_rate_beyond_the_plant_poles(problems, paper_gains):
    from toolkit.stability import nyquist_decay
    with pytest.raises(ValueError, match="slowest"):
        nyquist_decay(problems["VL"].loop.plant, paper_gains["VL"]["ca"], 1.0)
    with pytest.raises(ValueError, match="positive"):
        nyquist_decay(problems["VL"].loop.plant, paper_gains["VL"]["ca"], 0.0)


# ---------------------------------------------------------------------- the cheap guard
def _reference_is_stable(problem, g, decay=0.0):
    """``is_stable`` as it was computed before the guard was made cheap: the roots of the neutral
    polynomial, the Nyquist count on the full contour, the sampled radius when unresolved."""
    import math
    from toolkit.stability import STABILITY_TOL, nyquist_decay
    loop = problem.loop
    plant, Tf = loop.plant, loop.derivative_filter
    neu = neutral_check(plant, g, Tf)                  # abscissa=True: numpy.roots
    if decay:
        r = nyquist_decay(plant, g, decay, Tf)
        ok = (not neu["neutral"]) or (not neu["improper"] and (neu["abscissa"] < -decay if neu["abscissa"]
                                                               is not None else neu["stable"]))
        if r["unresolved"] == 0:
            return bool(r["encirclements"] == 0 and ok)
        return sampled_spectral_radius(loop, g) < math.exp(-decay * loop.h)
    r = nyquist_stable(plant, g, Tf)
    if r["unresolved"] == 0:
        return bool(r["encirclements"] == 0 and neu["stable"])
    return sampled_spectral_radius(loop, g) < 1.0 - STABILITY_TOL


@pytest.fixture(scope="module")
def recorded_verdicts():
    import json
    from pathlib import Path
    return json.loads((Path(__file__).parent / "data" / "guard_verdicts.json").read_text())["plants"]


def test_is_stable_matches_the_verdicts_recorded_before_the_cheap_guard(recorded_verdicts):
    """Gains from real EA runs on the catalogue plants: the verdicts stored when is_stable still
    took the roots of the neutral polynomial and the whole contour, for plain stability and decay 1/T."""
    from toolkit.stability import is_stable
    assert {"WB", "VL", "WW", "OR", "OLMR"} <= set(recorded_verdicts)
    for key, rec in recorded_verdicts.items():
        p = toolkit.Problem(key, step=rec["step"], backend="vm")
        assert 0 < sum(rec["stable"]) < len(rec["stable"])       # both verdicts occur
        for g, stable, settled in zip(rec["gains"], rec["stable"], rec["settled"]):
            assert is_stable(p, g) is stable, (key, g)
            assert is_stable(p, g, 1.0 / p.horizon) is settled, (key, g)


@pytest.mark.parametrize("key", ("VL", "OR", "OLMR"))
def test_is_stable_matches_the_old_computation_on_perturbed_gains(paper_gains, key):
    """Around a stabilizing controller (Kp and Kd scaled, including into the neutral-unstable
    region): the cheap verdict is the one of the roots and the full contour."""
    from toolkit.stability import is_stable
    p = toolkit.Problem(key, backend="vm")
    base = np.asarray(paper_gains[key]["ca"] if key in paper_gains else [], dtype=float)
    if base.size == 0:
        base = np.tile([0.5, 0.01, 0.1], p.loop.n) * np.sign(np.repeat([p.plant[i, i].gain
                                                                         for i in range(p.loop.n)], 3))
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(16):
        g = base * np.exp(rng.normal(0.0, 1.5, base.size))
        ref = _reference_is_stable(p, g)
        assert is_stable(p, g) is ref
        seen.add(ref)
    assert seen == {True, False}


def test_zeros_inside_circle_against_the_roots():
    from toolkit.stability import zeros_inside_circle
    rng = np.random.default_rng(0)
    for trial in range(60):
        deg = int(rng.integers(1, 300))
        c = np.zeros(deg + 1)
        k = rng.choice(deg + 1, size=min(deg + 1, 6), replace=False)
        c[k] = rng.normal(size=k.size)
        c[0], c[deg] = rng.normal(), rng.normal()
        r = float(rng.choice([1.0, 1.01, 0.99]))
        m = np.abs(np.roots(c[::-1]))
        if np.min(np.abs(m - r)) < 1e-6:                 # a root on the circle: the count may refuse
            continue
        assert zeros_inside_circle(c, r) == int(np.sum(m < r)), (trial, deg)
    # 1 + a z^p: every root at |a|^(-1/p), just outside (|a| < 1) or inside the unit circle
    for a, inside in ((0.9, 0), (1.1, 4000)):
        c = np.zeros(4001)
        c[0], c[-1] = 1.0, a
        assert zeros_inside_circle(c) == inside
    with pytest.raises(ValueError):
        zeros_inside_circle(np.zeros(3))


def test_perron_bounds_agree_with_eigvals():
    """Where the power-step bounds decide, the Perron root is on that side of 1 (numpy.linalg.eigvals),
    on dense, sparse (zero rows and columns, reducible) and near-critical nonnegative matrices."""
    from toolkit.stability.neutral import _perron_side
    rng = np.random.default_rng(4)
    decided = 0
    for k in range(3000):
        n = int(rng.integers(1, 5))
        B = np.abs(rng.standard_normal((n, n))) * 10.0 ** rng.uniform(-2, 1, (n, n))
        B[rng.random((n, n)) < 0.3] = 0.0
        rho = float(max(abs(np.linalg.eigvals(B)))) if B.any() else 0.0
        if k % 3 == 0 and rho > 0:
            B *= (1.0 + rng.normal(0, 1e-4)) / rho        # near the boundary
            rho = float(max(abs(np.linalg.eigvals(B))))
        side = _perron_side(B)
        if side is not None:
            decided += 1
            assert side is (rho < 1.0), (B, rho)
    assert decided > 2000
    assert _perron_side(np.zeros((3, 3))) is True and _perron_side(np.array([[np.inf]])) is None


@pytest.mark.parametrize("key", ("WB", "OLMR", "TY"))
def test_real_sign_change_of_the_determinant_is_a_counted_zero(key):
    """A sign change of det(I + A z**P) on the real segment, before the coefficients: the winding count
    of the coefficients' polynomial finds a zero inside too (plain stability and a decay rate)."""
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    from toolkit.plants.registry import load_plant
    pl = load_plant(key)
    rng = np.random.default_rng(8)
    found = 0
    for _ in range(40):
        g = rng.uniform(-1, 1, 3 * pl.shape[0]) * rng.choice([0.3, 2.0, 10.0, 40.0])
        A, Th, improper = neutral._high_frequency_terms(pl, g, 0.0)
        h0, P, deg = neutral._neutral_exponents(A, Th)
        if improper or not A.any() or h0 is None:
            continue
        for r in (1.0, math.exp(0.01 * h0)):
            if neutral._real_det_zero_inside(A, P, r, deg):
                found += 1
                c = neutral._neutral_coefficients(A, P, deg)
                c = c[: np.flatnonzero(c)[-1] + 1]
                assert stability_api.zeros_inside_circle(c, r) != 0, (g, r)
    assert found > 10


def test_real_segment_sign_change_is_a_zero_inside():
    """A sign change of the neutral polynomial on the real segment is a zero inside the circle."""
    from toolkit.stability import zeros_inside_circle
    from toolkit.stability.neutral import _real_zero_inside
    rng = np.random.default_rng(6)
    found = 0
    for trial in range(300):
        deg = int(rng.integers(1, 200))
        c = np.zeros(deg + 1)
        k = rng.choice(deg + 1, size=min(deg + 1, 5), replace=False)
        c[k] = rng.normal(size=k.size) * 10.0 ** rng.uniform(-1, 1, k.size)
        c[0], c[deg] = 1.0, rng.normal()
        r = float(rng.choice([1.0, 1.01, 0.99]))
        if _real_zero_inside(c, r):
            found += 1
            assert np.min(np.abs(np.roots(c[::-1]))) < r
            assert zeros_inside_circle(c, r) != 0
    assert found > 50
    assert not _real_zero_inside(np.array([1.0, 0.5]), 1.0)       # its zero -2 is outside
    assert _real_zero_inside(np.array([1.0, 2.0]), 1.0)            # -1/2 inside


@pytest.mark.parametrize("key", ("WB", "OR", "OLMR", "A1"))
def test_neutral_verdict_is_the_roots_verdict(key):
    """Random gains (the neutral operator depends on Kd only): the root-free verdict equals the
    sign of the roots' abscissa, for plain stability and for a decay rate."""
    from toolkit.stability import neutral_verdict
    from toolkit.plants.registry import load_plant
    pl = load_plant(key)
    rng = np.random.default_rng(11)
    hows = set()
    for _ in range(25):
        g = rng.uniform(-1, 1, 3 * pl.shape[0]) * rng.choice([0.3, 2.0, 10.0])
        ref = neutral_check(pl, g)
        stable, how = neutral_verdict(pl, g)
        hows.add(how)
        assert stable is ref["stable"], (g, how)
        if ref["abscissa"] is not None and abs(ref["abscissa"]) > 1e-9:
            decay = 0.5 * abs(ref["abscissa"])
            assert neutral_verdict(pl, g, decay=decay)[0] is bool(ref["abscissa"] < -decay)
    assert "strong" in hows and hows - {"strong"}      # the count, not only the screen, was used


def test_neutral_verdict_is_cached_on_the_derivative_gains():
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    from toolkit.plants.registry import load_plant
    pl = load_plant("OLMR")
    g = np.array([1.0, 0.1, 0.5, 2.0, 0.2, 0.4, 0.5, 0.1, 0.3])
    neutral._NEUTRAL_CACHE.clear()
    a = stability_api.neutral_verdict(pl, g)
    size = len(neutral._NEUTRAL_CACHE)
    g2 = g.copy()
    g2[0::3] *= 3.0                                    # other Kp and Ki, the same Kd
    g2[1::3] *= -1.0
    assert stability_api.neutral_verdict(pl, g2) == a and len(neutral._NEUTRAL_CACHE) == size
    g2[2] *= 2.0
    stability_api.neutral_verdict(pl, g2)
    assert len(neutral._NEUTRAL_CACHE) == size + 1


def test_real_axis_screen_finds_the_real_pole_and_nothing_else(problems, paper_gains):
    from toolkit.stability import real_axis_root
    for key in PAPER:
        plant = problems[key].loop.plant
        g = np.asarray(paper_gains[key]["ca"], dtype=float)
        assert not real_axis_root(plant, g)             # stable: no real zero
        flip = g.copy()
        flip[:3] *= -1.0                                # one loop's signs: det(G(0) K_I) changes sign
        assert real_axis_root(plant, flip)
        assert nyquist_stable(plant, flip)["encirclements"] != 0


@pytest.mark.parametrize("Tf", [0.0, 0.1])
def test_real_axis_ends_are_the_screen_bits(Tf):
    """The plain-float ends of the screen are its numpy values on those samples, bit for bit (signed
    zeros, infinities and NaN included, 1 x 1 to 4 x 4), and a sign change between them is one the
    full screen finds."""
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    from toolkit.plants.registry import load_plant
    rng = np.random.default_rng(2)
    plants = [load_plant(k) for k in ("WB", "OLMR", "A1")] + [_siso()]
    found = 0
    for plant in plants:
        n = plant.shape[0]
        Gs, sig, inv, inv_d = real_axis._real_axis_samples(plant, Tf)
        for k in range(300):
            g = rng.standard_normal(3 * n) * 10.0 ** rng.uniform(-4, 4, 3 * n)
            if k % 5 == 0:
                g[rng.integers(3 * n)] = rng.choice([0.0, -0.0, 1e300, -1e300, 1e155])
            F, scale = real_axis._real_axis_values(Gs, sig, inv, inv_d, g)
            ref = np.array([[F[0], scale[0]], [F[-1], scale[-1]]])
            got = np.array(real_axis._real_axis_end_values(plant, g, Tf))
            assert np.array_equal(got.view(np.int64), ref.view(np.int64)), (plant.name, g)
            if stability_api.real_axis_ends_differ(plant, g, Tf):
                found += 1
                assert stability_api.real_axis_root(plant, g, Tf)
    assert found > 100


def test_verdict_log_counts_the_deciding_step(problems, paper_gains):
    from toolkit.stability import is_stable, verdict_log
    p, g = problems["WB"], np.asarray(paper_gains["WB"]["ca"], dtype=float)
    flip = g * np.repeat([-1.0, 1.0], 3)               # F(0+) and F(R) of opposite signs
    with verdict_log() as outer:
        with verdict_log() as inner:
            assert is_stable(p, g)                      # the Nyquist count
            assert not is_stable(p, flip)               # a real right-half-plane pole
            assert not is_stable(p, -g)                 # one the screen's ends miss: the count
        assert not is_stable(p, [np.nan] * 6)
    assert inner.counts["nyquist"] == 2 and inner.counts["screen"] == 1 and inner.total == 3
    assert outer.total == 4 and outer.counts["nonfinite"] == 1 and outer.unstable == 3
    st = outer.stats()
    assert st["verdicts"] == 4 and st["seconds"] >= sum(v["seconds"] for v in inner.stats()["by_step"].values())
    assert is_stable(p, g) and outer.total == 4        # outside the block: not counted


def test_verdict_log_records_the_calls_when_asked(problems, paper_gains):
    from toolkit.stability import is_stable, verdict_log
    p, g = problems["WB"], np.asarray(paper_gains["WB"]["ca"], dtype=float)
    with verdict_log(record=True) as rec, verdict_log() as plain:
        is_stable(p, g)
        flip = g * np.repeat([-1.0, 1.0], 3)
        is_stable(p, flip, 0.01)
    assert plain.calls is None and len(rec.calls) == 2
    (loop, g1, d1, s1, how1), (_, g2, d2, s2, how2) = rec.calls
    assert loop is p.loop and np.array_equal(g1, g) and d1 == 0.0 and s1 and how1 == "nyquist"
    assert np.array_equal(g2, flip) and d2 == 0.01 and not s2 and how2 == "screen"


def test_skipped_samples_leave_the_count_unchanged(problems, paper_gains):
    """On PI gains |F - 1| is small at high frequency: blocks are skipped, and the count is that of
    the full contour (nyquist_stable) to rounding."""
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    for key in PAPER:
        plant = problems[key].loop.plant
        g = np.asarray(paper_gains[key]["ca"], dtype=float).copy()
        g[2::3] = 0.0
        full = nyquist_stable(plant, g)
        winding, finite, unresolved = nyquist._winding(plant, g, 0.0)
        assert abs(winding - full["winding"]) < 1e-9 and unresolved == full["unresolved"] and finite
        keep = nyquist._needed_samples(contour._stacked_contour(plant, 0.0, 0.0)[6], g)
        total = sum(t0.size for _, _, t0, _ in contour._contour(plant, None, None, 0.0))
        assert keep is not None and keep.size < total


def _bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.float64) if np.iscomplexobj(a) else a


@pytest.mark.parametrize("Tf", [0.0, 0.1])
def test_contour_values_are_the_reference_bits(problems, paper_gains, Tf):
    """The guard's contour values (minors and controller rows, the real-axis screen's real
    arithmetic) are bit for bit those of the plain formulas: controller_response (broadcast),
    the sum over principal minors in that order, and C(sigma + 0j) in complex arithmetic; signed
    zeros and Kd = -0 included."""
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    from toolkit.stability import controller_response
    rng = np.random.default_rng(3)
    for key in PAPER:
        plant = problems[key].loop.plant
        n = plant.shape[0]
        base = np.asarray(paper_gains[key]["ca"], dtype=float)
        gains = [base, base * np.exp(0.5 * rng.standard_normal(base.size))]
        g = base.copy()
        g[2] = -0.0
        g[1] = 0.0
        gains.append(g)
        for g in gains:
            for (_, to_s, t0, G0), (minors, sv, d) in zip(contour._contour(plant, None, None, 0.0),
                                                          contour._principal_minors(plant, None, None, 0.0, Tf)):
                c_ref = controller_response(g, to_s(t0), Tf)
                c = contour._controller_rows(g, sv, d, contour._reciprocal_parts(sv))
                assert np.array_equal(_bits(c.T), _bits(c_ref))
                assert np.array_equal(np.signbit(_bits(c.T)), np.signbit(_bits(c_ref)))
                # the sum over the principal minors as it was written before, on (samples, n)
                prods, F_ref = [None] * 2 ** n, np.ones(t0.size, dtype=complex)
                for mask in range(1, 2 ** n):
                    low, rest = (mask & -mask).bit_length() - 1, mask & (mask - 1)
                    prods[mask] = c_ref[:, low] if rest == 0 else prods[rest] * c_ref[:, low]
                    F_ref += minors.T[:, mask - 1] * prods[mask]
                assert np.array_equal(_bits(contour._det_from_minors(minors, c)), _bits(F_ref))
            # the screen's real C(sigma) against the complex formula
            stability_api.real_axis_root(plant, g, Tf)
            Gs, sig, inv, inv_d = real_axis._real_axis_samples(plant, Tf)
            k = g.reshape(-1, 3)
            c_real = (k[:, 0] + k[:, 1] * inv[:, None]) + (k[:, 2] * sig[:, None]) * inv_d[:, None]
            assert np.array_equal(c_real, controller_response(g, sig.astype(complex), Tf).real)


def _arg_change_reference(f, t, v, dmax=np.pi / 4, max_pass=40):
    """The refinement as first written: every pass inserts the midpoints and recomputes every increment."""
    d = np.angle(v[1:] / v[:-1])
    for _ in range(max_pass):
        bad = ~(np.abs(d) <= dmax)
        if not bad.any():
            break
        bad &= np.abs(t[1:] - t[:-1]) > 1e-13 * np.maximum(np.abs(t[1:]), 1.0)
        if not bad.any():
            break
        tm = 0.5 * (t[:-1][bad] + t[1:][bad])
        pos = np.flatnonzero(bad) + 1
        t, v = np.insert(t, pos, tm), np.insert(v, pos, f(tm))
        d = np.angle(v[1:] / v[:-1])
    return float(np.nansum(d)), t, v, int(np.sum(~(np.abs(d) <= dmax)))


@pytest.mark.parametrize("rate", [3.0, 40.0, 1e4])
def test_incremental_refinement_is_the_full_recomputation(rate):
    """_arg_change recomputes only the bisected intervals' increments: the same samples, values,
    unresolved count and phase change, bit for bit, as recomputing all of them every pass (a chirp
    needs many passes; the fastest one exhausts them)."""
    from toolkit.stability.nyquist import _arg_change

    def f(t):
        return np.exp(1j * rate * t ** 2) * (1.5 + np.cos(7 * t))

    t0 = np.linspace(0.0, 3.0, 40)
    ref = _arg_change_reference(f, t0, f(t0))
    got = _arg_change(f, t0, v=f(t0))
    assert got[0] == ref[0] and got[3] == ref[3]
    assert np.array_equal(got[1], ref[1]) and np.array_equal(_bits(got[2]), _bits(ref[2]))
    assert got[1].size > t0.size                            # it did refine


@pytest.mark.parametrize("key", PAPER)
def test_one_pass_verdict_is_the_reference_verdict_around_the_paper_gains(problems, paper_gains, key):
    """80 gain vectors around the paper's gain sets (log-normal scalings of every gain, some with
    a loop's sign flipped): is_stable gives the verdict of the straightforward computation (roots of
    the neutral polynomial, the Nyquist count on the whole contour), and its winding number is the
    whole contour's to rounding."""
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    from toolkit.stability import is_stable
    p = problems[key]
    plant = p.loop.plant
    rng = np.random.default_rng(hash(key) % 2 ** 32)
    seen = set()
    for k in range(80):
        base = paper_gains[key][("ga", "es", "ca")[k % 3]]
        g = base * np.exp(rng.normal(0.0, 0.2 if k % 2 else 0.8, base.size))
        if k % 10 == 9:
            g[3 * (k % 2):3 * (k % 2) + 3] *= -1.0
        ref = _reference_is_stable(p, g)
        assert is_stable(p, g) is ref, (key, g)
        seen.add(ref)
        if stability_api.neutral_stable(plant, g) and not stability_api.real_axis_root(plant, g):
            winding, _, unresolved = nyquist._winding(plant, g, 0.0)
            full = nyquist_stable(plant, g)
            assert abs(winding - full["winding"]) < 1e-9 and unresolved == full["unresolved"]
    assert seen == {True, False}


def test_small_increments_is_the_angle_test():
    """The cheap classification of the phase increments is numpy.angle's, on ratios at the threshold,
    on the axes, at signed zeros, infinities, NaN and subnormal real parts."""
    from toolkit.stability.nyquist import _small_increments
    rng = np.random.default_rng(5)
    r = 10.0 ** rng.uniform(-300, 300, 4000)
    phase = np.concatenate([rng.uniform(-np.pi, np.pi, 2000), np.pi / 4 + rng.normal(0, 1e-15, 1000),
                            -np.pi / 4 + rng.normal(0, 1e-15, 1000)])
    q = r * np.exp(1j * phase)
    special = [0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, 2e-308, 1e308]
    edge = np.array([complex(a, b) for a in special for b in special])
    tiny = np.array([complex(3e-320, 2e-320), complex(3e-320, 3e-320), complex(2e-320, 3e-320),
                     complex(2.3e-308, 2.3e-308 * (1 - 1e-16)), complex(1.0, np.nextafter(1.0, 2.0))])
    for z in (q, edge, tiny):
        with np.errstate(invalid="ignore"):
            assert np.array_equal(_small_increments(z), np.abs(np.angle(z)) <= np.pi / 4)


def test_telescoped_phase_change_is_the_sum_of_increments(problems, paper_gains):
    """Where every increment is small the winding is theta_last - theta_first plus the crossings of
    the negative real axis: the sum of the increments to rounding, also on loops that circle the
    origin (a Kp scaling beyond the stability boundary)."""
    from toolkit.stability import contour, neutral, nyquist, real_axis
    import toolkit.stability as stability_api
    plant = problems["WB"].loop.plant
    g0 = np.asarray(paper_gains["WB"]["ca"], dtype=float)
    counts = set()
    for k in (0.5, 1.0, 3.0, 6.0):
        g = g0.copy()
        g[[0, 3]] *= k
        winding, _, unresolved = nyquist._winding(plant, g, 0.0)
        full = nyquist_stable(plant, g)
        assert unresolved == full["unresolved"] == 0 and abs(winding - full["winding"]) < 1e-9
        counts.add(int(round(winding)))
    assert len(counts) > 1                              # stable and unstable counts both occur
