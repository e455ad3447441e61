"""The Nyquist count (toolkit.stability.nyquist): the argument principle on the contour, the
shifted count for a decay rate, and the guard's one-pass count against the plain computation."""

import math

import numpy as np
import pytest

from toolkit.analysis.classical import ultimate_gain
from toolkit.loop.graph import SampledLoop
from toolkit.stability import (REAL_AXIS_POINTS, contour_samples, contour_values, controller_response,
                               frequency_grid, is_stable, nyquist, nyquist_decay, nyquist_stable, plant_response,
                               sampled_spectral_radius, winding_count)

PAPER = ("WB", "VL", "WW", "OR")


def test_sign_flip_counts_one_real_pole(problems, paper_gains):
    # positive feedback in one integrating loop: one real right-half-plane pole
    g = paper_gains["WB"]["ca"] * np.array([-1, -1, -1, 1, 1, 1.0])
    ny = nyquist_stable(problems["WB"].loop.plant, g)
    assert ny["encirclements"] == 1 and ny["neutral"]["stable"]


@pytest.mark.slow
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


def test_siso_proportional_boundary_is_ultimate_gain(siso):
    pl = siso()
    Ku, wu = ultimate_gain(pl[0, 0])
    loop = SampledLoop(pl, 0.05, 50.0)
    for f, stable in ((0.98, True), (1.02, False)):
        g = [f * Ku, 0.0, 0.0]                      # Ki = 0: the unread integrator is left out
        assert (sampled_spectral_radius(loop, g) < 1.0) is stable
        ny = nyquist_stable(pl, g)
        assert ny["stable"] is stable
        assert ny["encirclements"] == (0 if stable else 2)   # a complex pair crosses
        assert ny["n_integrators"] == pytest.approx(0.0, abs=1e-3)


def test_siso_integrator_sign(siso):
    pl = siso()
    ok = nyquist_stable(pl, [0.5, 0.05, 0.0])
    bad = nyquist_stable(pl, [0.5, -0.05, 0.0])        # integral action of the wrong sign
    assert ok["stable"] and ok["n_integrators"] == pytest.approx(1.0, abs=1e-3)
    assert not bad["stable"] and bad["encirclements"] == 1
    loop = SampledLoop(pl, 0.05, 50.0)
    assert sampled_spectral_radius(loop, [0.5, 0.05, 0.0]) < 1 < sampled_spectral_radius(loop, [0.5, -0.05, 0.0])


@pytest.mark.slow
@pytest.mark.parametrize("key", ["WB", "WW"])
def test_shifted_count_matches_the_sampled_slowest_mode(problems, paper_gains, key):
    """nyquist_decay(sigma) says 'settled' iff sigma is below 1/tau, tau = -h/ln(rho) from the
    sampled loop (an independent computation), on either side of it by 10 %."""
    p, g = problems[key], paper_gains[key]["ca"]
    tau = -p.step / math.log(sampled_spectral_radius(p, g))
    assert tau > p.horizon                       # these optima have a mode slower than T
    below, above = nyquist_decay(p.loop.plant, g, 0.9 / tau), nyquist_decay(p.loop.plant, g, 1.1 / tau)
    assert below["settled"] and below["encirclements"] == 0 and below["unresolved"] == 0
    assert not above["settled"] and above["encirclements"] >= 1
    assert not is_stable(p, g, 1.0 / p.horizon) and is_stable(p, g)


def test_shifted_count_refuses_a_rate_beyond_the_plant_poles(problems, paper_gains):
    with pytest.raises(ValueError, match="slowest"):
        nyquist_decay(problems["VL"].loop.plant, paper_gains["VL"]["ca"], 1.0)
    with pytest.raises(ValueError, match="positive"):
        nyquist_decay(problems["VL"].loop.plant, paper_gains["VL"]["ca"], 0.0)


def test_skipped_samples_leave_the_count_unchanged(problems, paper_gains):
    """On PI gains |F - 1| is small at high frequency: blocks are skipped, and the count is that of
    the full contour (nyquist_stable) to rounding."""
    # private: which samples a refined piece keeps (none of it is public), and the tables it reads
    from toolkit.stability.contour import _stacked_contour
    from toolkit.stability.nyquist import _needed_samples   # private: as above
    for key in PAPER:
        plant = problems[key].loop.plant
        g = np.asarray(paper_gains[key]["ca"], dtype=float).copy()
        g[2::3] = 0.0
        full = nyquist_stable(plant, g)
        winding, finite, unresolved = winding_count(plant, g)
        assert abs(winding - full["winding"]) < 1e-9 and unresolved == full["unresolved"] and finite
        keep = _needed_samples(_stacked_contour(plant, 0.0, 0.0)[6], g)
        assert keep is not None and keep.size < contour_samples(plant)[0].size


def _bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.float64) if np.iscomplexobj(a) else a


@pytest.mark.parametrize("Tf", [0.0, 0.1])
def test_contour_values_are_the_reference_bits(problems, paper_gains, monkeypatch, Tf):
    """The guard's F on the contour (principal minors and controller rows, compiled or numpy's pass)
    is bit for bit that of the plain formulas on its samples: G by plant_response, the minors by
    numpy.linalg.det, controller_response (broadcast) and the sum over principal minors in that
    order; signed zeros and Kd = -0 included. The real-axis screen's real C(sigma) is the complex
    formula's real part."""
    rng = np.random.default_rng(3)
    for key in PAPER:
        plant = problems[key].loop.plant
        n = plant.shape[0]
        s, _ = contour_samples(plant, Tf)
        G = plant_response(plant, s)
        minors = np.empty((2 ** n - 1, s.size), dtype=complex)
        for mask in range(1, 2 ** n):
            idx = np.array([i for i in range(n) if mask >> i & 1])
            with np.errstate(invalid="ignore", over="ignore"):
                minors[mask - 1] = G[:, idx[0], idx[0]] if idx.size == 1 else np.linalg.det(G[:, idx[:, None], idx])
        base = np.asarray(paper_gains[key]["ca"], dtype=float)
        gains = [base, base * np.exp(0.5 * rng.standard_normal(base.size))]
        g = base.copy()
        g[2] = -0.0
        g[1] = 0.0
        gains.append(g)
        for g in gains:
            c_ref = controller_response(g, s, Tf)
            prods, F_ref = [None] * 2 ** n, np.ones(s.size, dtype=complex)
            for mask in range(1, 2 ** n):
                low, rest = (mask & -mask).bit_length() - 1, mask & (mask - 1)
                prods[mask] = c_ref[:, low] if rest == 0 else prods[rest] * c_ref[:, low]
                F_ref += minors[mask - 1] * prods[mask]
            for mode in ("auto", "numpy"):
                monkeypatch.setattr(nyquist, "CONTOUR_PASS", mode)
                F = contour_values(plant, g, Tf)
                assert np.array_equal(_bits(F).view(np.int64), _bits(F_ref).view(np.int64)), (key, mode)
            # the screen's real C(sigma) against the complex formula
            w = frequency_grid(plant)
            sig = np.geomspace(float(w[0]), float(w[-1]), REAL_AXIS_POINTS)
            inv, inv_d = 1.0 / sig, 1.0 / (Tf * sig + 1.0)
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
    # private: the refinement on an arbitrary chirp, which no plant's F is
    from toolkit.stability.nyquist import _arg_change

    def f(t):
        return np.exp(1j * rate * t ** 2) * (1.5 + np.cos(7 * t))

    t0 = np.linspace(0.0, 3.0, 40)
    ref = _arg_change_reference(f, t0, f(t0))
    got = _arg_change(f, t0, v=f(t0))
    assert got[0] == ref[0] and got[3] == ref[3]
    assert np.array_equal(got[1], ref[1]) and np.array_equal(_bits(got[2]), _bits(ref[2]))
    assert got[1].size > t0.size                            # it did refine


def test_small_increments_is_the_angle_test():
    """The cheap classification of the phase increments is numpy.angle's, on ratios at the threshold,
    on the axes, at signed zeros, infinities, NaN and subnormal real parts."""
    # private: the classification on arbitrary quotients (signed zeros, NaN, subnormals), beyond any contour's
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
    plant = problems["WB"].loop.plant
    g0 = np.asarray(paper_gains["WB"]["ca"], dtype=float)
    counts = set()
    for k in (0.5, 1.0, 3.0, 6.0):
        g = g0.copy()
        g[[0, 3]] *= k
        winding, _, unresolved = winding_count(plant, g)
        full = nyquist_stable(plant, g)
        assert unresolved == full["unresolved"] == 0 and abs(winding - full["winding"]) < 1e-9
        counts.add(int(round(winding)))
    assert len(counts) > 1                              # stable and unstable counts both occur
