import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp

from toolkit import Element
from toolkit.loop.sampling import MINUS, PLUS, discretize, foh_integrals, split_delay


def test_split_delay_whole_and_fractional():
    assert split_delay(1.0, 0.01) == (100, 0.0)
    assert split_delay(0.35, 0.05) == (7, 0.0)
    d, eps = split_delay(0.37, 0.1)
    assert d == 3 and eps == pytest.approx(0.07)


def test_foh_integrals_against_quadrature():
    A = np.array([[-0.5, 0.2], [0.0, -1.5]])
    B = np.array([[1.0], [0.5]])
    t = 0.7
    E, F1, F2 = foh_integrals(A, B, t)
    from scipy.linalg import expm
    np.testing.assert_allclose(E, expm(A * t), rtol=1e-12)
    np.testing.assert_allclose(F1, quad_vec(lambda s: expm(A * s) @ B[:, 0], 0, t)[0], rtol=1e-10)
    np.testing.assert_allclose(F2, quad_vec(lambda s: expm(A * (t - s)) @ B[:, 0] * s, 0, t)[0], rtol=1e-10)


@pytest.mark.parametrize("delay", [0.3, 0.37, 1.0])
@pytest.mark.parametrize("num, den", [((1.0,), (3.0, 1.0)), ((2.0, 1.0), (2.0, 3.0, 1.0))])
def test_element_exact_for_piecewise_linear_input(delay, num, den):
    """The sampled states equal an ODE solution driven by the same delayed, jumping input."""
    h, K = 0.1, 40
    el = Element(1.7, num, den, delay).validated()
    de = discretize(el, h)
    rng = np.random.default_rng(1)
    up, um = rng.standard_normal(K + 2), rng.standard_normal(K + 2)
    um[0] = 0.0  # the input is at rest before t = 0

    def u_at(sign, k):
        return (up if sign == PLUS else um)[k] if k >= 0 else 0.0

    x = np.zeros(de.order)
    xs = [x]
    for k in range(K):
        x = de.Phi @ x + sum(c * u_at(s, k - lag) for s, lag, c in de.x_terms)
        xs.append(x)
    A, B, C, D = el.realization()

    # u is the line from u+[m] to u-[m+1] on [m h, (m+1) h), zero before 0
    # integrate piece by piece between all kinks (nodes and delayed nodes)
    knots = sorted(set(np.round(np.concatenate([np.arange(K + 1) * h, np.arange(K + 1) * h + delay]), 12)))
    knots = [t for t in knots if t <= K * h]
    xc, out = np.zeros(de.order), {0.0: np.zeros(de.order)}
    for a, b in zip(knots[:-1], knots[1:]):
        mid = 0.5 * (a + b)
        m = int(np.floor((mid - delay) / h)) if mid >= delay else None

        def rhs(t, z, m=m):  # the segment active on this piece, evaluated without re-flooring
            v = 0.0 if m is None else up[m] + (um[m + 1] - up[m]) * (t - delay - m * h) / h
            return A @ z + B[:, 0] * v

        xc = solve_ivp(rhs, (a, b), xc, rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
        out[round(b, 12)] = xc
    for k in range(1, K + 1):
        np.testing.assert_allclose(xs[k], out[round(k * h, 12)], rtol=1e-7, atol=1e-9)


def test_short_delay_uses_held_input():
    de = discretize(Element.from_lags(1.0, [2.0], [], 0.03), 0.1)
    assert de.d == 0 and all(s == PLUS for s, _, _ in de.x_terms)
    assert de.v_terms[PLUS] == [(PLUS, 1, 1.0)] and de.s_terms[MINUS] == []
