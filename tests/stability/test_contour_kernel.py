"""The compiled pass of the Nyquist count over the contour: numpy's bits, and numpy where it cannot be had."""

import numpy as np
import pytest

from toolkit.codegen import build_library, find_compiler
from toolkit.plants.registry import load_plant, plant_names
from toolkit.stability import STEP_RANGE, cache, contour_kernel, nyquist, winding_count
# private: the compiled pass's F and classification, compared with numpy's (not public: the count is)
from toolkit.stability.nyquist import _contour_values

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def _bits(a):
    return np.ascontiguousarray(a).view(np.float64)


def _both(plant, g, Tf, shift):
    """``_contour_values`` compiled and in numpy, and the two windings."""
    out = {}
    for mode in ("auto", "numpy"):
        nyquist.CONTOUR_PASS = mode
        try:
            out[mode] = (_contour_values(plant, g, Tf, shift), winding_count(plant, g, Tf, shift))
        finally:
            nyquist.CONTOUR_PASS = "auto"
    return out["auto"], out["numpy"]


def _gains(n, rng, count):
    """Random gains in the box, and the edge cases of the controller's rows: Kd = +-0, Ki = 0, Kp = -0."""
    out = [rng.uniform(-6.0, 6.0, 3 * n) for _ in range(count)]
    g = rng.uniform(-2.0, 2.0, 3 * n)
    g[2], g[1], g[0] = -0.0, 0.0, -0.0
    g[3 * n - 1] = 0.0
    out.append(g)
    return out


def _numpy_fuses() -> bool:
    """Does numpy run its AVX2/FMA3 kernels here (where its complex product is the fused one)?"""
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:
        return False
    return bool(__cpu_features__.get("FMA3") and __cpu_features__.get("AVX2"))


@needs_cc
def test_the_library_serves_where_numpy_fuses():
    """Where numpy dispatches its FMA kernels (its complex product fused) the probe passes."""
    if not _numpy_fuses():
        pytest.skip("numpy runs no FMA kernels here: its complex product is not the library's")
    assert contour_kernel.kernel() is not None


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("key", plant_names())
def test_compiled_pass_is_numpys_bits(key):
    """On every catalogue plant, ideal and filtered derivative, plain and shifted contour: F bit for
    bit, the same telescoped pieces, crossings and range, and the same winding."""
    if contour_kernel.kernel() is None:
        pytest.skip("the library does not reproduce numpy's complex arithmetic on this machine")
    plant = load_plant(key)
    rng = np.random.default_rng(11)
    for Tf, shift in ((0.0, 0.0), (0.1, 0.0), (0.0, 1.0 / plant.horizon)):
        for g in _gains(plant.shape[0], rng, 6):
            (va, *ra), wa = (got := _both(plant, g, Tf, shift))[0]
            (vb, *rb), wb = got[1]
            assert np.array_equal(_bits(va), _bits(vb), equal_nan=True), (key, Tf, shift, g)
            assert ra == rb and repr(wa) == repr(wb), (key, Tf, shift, g)


@needs_cc
def test_compiled_pass_leaves_an_uncertain_range_to_numpy():
    """Gains so large that |F| passes 1e100: the pass returns F alone and numpy classifies it."""
    if contour_kernel.kernel() is None:
        pytest.skip("the library does not reproduce numpy's complex arithmetic on this machine")
    plant = load_plant("WB")
    g = np.tile([1e60, 1e58, 1e61], 2)
    # private: the compiled pass's arguments, to call it where |F| leaves STEP_RANGE
    from toolkit.stability.contour import _contour_args
    v, classified = contour_kernel.contour_pass(_contour_args(plant, 0.0, 0.0), g, 4, STEP_RANGE)
    assert classified is None
    (va, *ra), wa = (got := _both(plant, g, 0.0, 0.0))[0]
    (vb, *rb), wb = got[1]
    assert np.array_equal(_bits(va), _bits(vb)) and ra == rb and ra[-1] is False and repr(wa) == repr(wb)


@pytest.mark.slow
@needs_cc
def test_probe_rejects_a_library_that_is_not_numpys(tmp_path):
    """A library whose complex product rounds each of its four products (not numpy's fused kernel)
    fails the probe, so the guard keeps numpy's pass."""
    plain = contour_kernel.SOURCE.replace("r.re = fma(a.re, b.re, -q); r.im = fma(a.re, b.im, p);",
                                          "volatile double x = a.re * b.re, y = a.re * b.im; "
                                          "r.re = x - q; r.im = y + p;")
    assert plain != contour_kernel.SOURCE
    lib, _ = build_library(plain, contour_kernel.CONTOUR_CFLAGS, cache=tmp_path)
    assert contour_kernel.probe_library(lib) is False
    good, _ = build_library(contour_kernel.SOURCE, contour_kernel.CONTOUR_CFLAGS, cache=tmp_path)
    assert contour_kernel.probe_library(good) is True


def test_without_the_library_the_verdict_runs_in_numpy(monkeypatch):
    """No compiler (kernel() None): the same count, from the numpy pass."""
    plant = load_plant("OR")
    g = np.array([0.8, 0.05, 0.3, -0.2, -0.01, -0.1])
    want = winding_count(plant, g)
    monkeypatch.setattr(contour_kernel, "kernel", lambda: None)
    cache.clear()                                   # the pass's arguments are asked again: none
    try:
        assert contour_kernel.contour_pass((0,) * 7, g, 4, STEP_RANGE) is None
        assert repr(winding_count(plant, g)) == repr(want)
    finally:
        monkeypatch.undo()
        cache.clear()


def test_more_loops_than_the_pass_serves_stay_in_numpy():
    """kernel_args declines a contour with more than MAX_LOOPS loops (2**n - 1 minor rows)."""
    n = contour_kernel.MAX_LOOPS + 1
    s = 1j * np.linspace(0.1, 1.0, 8)
    ones = np.ones(s.size)
    recip = (ones, ones, ones, ones, ones, (0, None, 1.0))      # only their layout matters here
    assert contour_kernel.kernel_args(s, None, recip, np.zeros((2 ** n - 1, 8), complex), np.array([0, 8])) is None
    assert contour_kernel.kernel_args(s, None, recip, np.zeros((2 ** (n - 1) - 1, 8), complex),
                                      np.array([0, 8])) is not None
