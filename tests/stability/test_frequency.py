"""The loop in the frequency domain (toolkit.stability.frequency): G, C, det(I + G C), the grid."""

import numpy as np
import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.stability import (default_w_max, dynamic_time_scale, frequency_grid, return_difference,
                               time_scales)


def test_return_difference_matches_freqresp(problems, paper_gains):
    pl = problems["WB"].loop.plant
    g = paper_gains["WB"]["ca"]
    w = np.array([0.01, 0.3, 2.0])
    G = pl.freqresp(w)
    C = np.array([[g[3 * i] + g[3 * i + 1] / (1j * x) + g[3 * i + 2] * 1j * x for i in range(2)] for x in w])
    ref = np.linalg.det(np.eye(2) + G * C[:, None, :])
    np.testing.assert_allclose(return_difference(pl, g, 1j * w), ref, rtol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_closed_form_determinants_match_lapack(siso, n):
    """return_difference with a given G and C = I (Kp = 1): its closed-form det(I + G) up to 3 x 3, LAPACK's
    above, against numpy.linalg.det."""
    rng = np.random.default_rng(n)
    M = rng.normal(size=(50, n, n)) + 1j * rng.normal(size=(50, n, n))
    s = 1j * np.linspace(0.1, 5.0, 50)
    F = return_difference(siso(), np.tile([1.0, 0.0, 0.0], n), s, G=M)
    np.testing.assert_allclose(F, np.linalg.det(np.eye(n) + M), rtol=1e-12, atol=1e-12)


def test_contour_radius_is_set_by_the_fastest_lag_not_the_shortest_delay(siso):
    """Alatiqi's A1 has a 0.01 min delay; its fastest lag is ~4 min. The grid stays small."""
    a1 = toolkit.load_plant("A1")
    assert time_scales(a1)[0] == pytest.approx(0.01)
    assert 1.0 < dynamic_time_scale(a1) < 10.0
    assert default_w_max(a1) == pytest.approx(1e3 / dynamic_time_scale(a1))
    assert frequency_grid(a1).size < 100_000
    assert dynamic_time_scale(siso(lag=5.0, delay=1.0)) == pytest.approx(5.0)
    pure = Plant(((Element.from_lags(2.0, [], [], 1.5),),), name="pure", horizon=10.0)
    assert dynamic_time_scale(pure) == pytest.approx(1.5)            # no lag: the delay
