"""The neutral-type test (toolkit.stability.neutral): the high-frequency difference operator's
verdict without the roots, against the roots."""

import math
from fractions import Fraction

import numpy as np
import pytest

from toolkit.loop.graph import SampledLoop
from toolkit.plants.registry import load_plant
from toolkit.stability import (cache, neutral_check, neutral_verdict, nyquist_stable, sampled_spectral_radius,
                               zeros_inside_circle)


@pytest.mark.parametrize("a,stable", [(0.5, True), (-0.9, True), (1.5, False), (-1.1, False)])
def test_neutral_difference_operator(siso, a, stable):
    # c g -> Kd * gain/lag * exp(-s): the neutral chain is stable iff |a| < 1
    pl = siso()
    g = [0.1, 0.05, a * 5.0 / 2.0]
    neu = neutral_check(pl, g)
    assert neu["neutral"] and neu["A"][0, 0] == pytest.approx(a)
    assert neu["stable"] is stable
    assert neu["abscissa"] == pytest.approx(-np.log(1 / abs(a)), rel=1e-9)
    assert nyquist_stable(pl, g)["stable"] is stable
    assert (sampled_spectral_radius(SampledLoop(pl, 0.05, 50.0), g) < 1.0) is stable
    # a derivative filter removes the neutral part
    assert not neutral_check(pl, g, derivative_filter=0.1)["neutral"]


@pytest.mark.slow
def test_zeros_inside_circle_against_the_roots():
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


@pytest.mark.slow
def test_perron_bounds_agree_with_eigvals():
    """Where the power-step bounds decide, the Perron root is on that side of 1 (numpy.linalg.eigvals),
    on dense, sparse (zero rows and columns, reducible) and near-critical nonnegative matrices."""
    # private: bounds on arbitrary nonnegative matrices, beyond the ones plants' gains make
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


def _delay_base(delays) -> float:
    """The largest h0 with every delay a multiple of it (the delays as fractions of denominator <= 1000)."""
    fr = [Fraction(d).limit_denominator(1000) for d in delays if d]
    den = math.lcm(*(f.denominator for f in fr))
    return math.gcd(*(int(f * den) for f in fr)) / den


@pytest.mark.parametrize("key", ("WB", "OLMR", "TY"))
def test_real_verdict_of_the_neutral_test_is_a_real_zero_inside(key):
    """Where neutral_verdict refutes by a sign change on the real segment ("real"), P(z) = det(I + A z**P)
    has one there: found again here on the same 64 Chebyshev points and 4000 more, by numpy's det
    (plain stability and a decay rate; TY's P is of degree thousands)."""
    pl = load_plant(key)
    rng = np.random.default_rng(8)
    found = 0
    for _ in range(40):
        g = rng.uniform(-1, 1, 3 * pl.shape[0]) * rng.choice([0.3, 2.0, 10.0, 40.0])
        neu = neutral_check(pl, g, abscissa=False)
        A, theta = neu["A"], neu["theta"]
        if neu["improper"] or not A.any():
            continue
        h0 = _delay_base(theta[A != 0.0].tolist())
        P = np.rint(np.where(A != 0.0, theta / h0, 0)).astype(int)
        for decay in (0.0, 0.01):
            stable, how = neutral_verdict(pl, g, decay=decay)
            if how != "real":
                continue
            found += 1
            assert not stable
            r = math.exp(decay * h0)
            z = np.concatenate([r * np.cos(math.pi * (np.arange(64) + 0.5) / 64), np.linspace(-r, r, 4002)[1:-1]])
            vals = np.linalg.det(np.eye(A.shape[0]) + A * z[:, None, None] ** P)
            assert vals.min() < 0.0 < vals.max(), (g, decay)
    assert found > 10


@pytest.mark.slow
def test_real_segment_sign_change_is_a_zero_inside():
    """A sign change of the neutral polynomial on the real segment is a zero inside the circle."""
    # private: the screen on arbitrary polynomials, which no plant's neutral operator spans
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


@pytest.mark.slow
@pytest.mark.parametrize("key", ("WB", "OR", "OLMR", "A1"))
def test_neutral_verdict_is_the_roots_verdict(key):
    """Random gains (the neutral operator depends on Kd only): the root-free verdict equals the
    sign of the roots' abscissa, for plain stability and for a decay rate."""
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
    """The neutral operator depends on the gains through Kd only (ideal derivative): other Kp and Ki
    reuse a kept verdict, another Kd makes a new one."""
    pl = load_plant("OLMR")
    g = np.array([1.0, 0.1, 0.5, 2.0, 0.2, 0.4, 0.5, 0.1, 0.3])
    cache.clear()

    def kept():
        return cache.stats()["kinds"].get("neutral verdict", 0)
    a = neutral_verdict(pl, g)
    size = kept()
    g2 = g.copy()
    g2[0::3] *= 3.0                                    # other Kp and Ki, the same Kd
    g2[1::3] *= -1.0
    assert neutral_verdict(pl, g2) == a and kept() == size == 1
    g2[2] *= 2.0
    neutral_verdict(pl, g2)
    assert kept() == size + 1
