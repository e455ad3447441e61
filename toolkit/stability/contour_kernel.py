"""The Nyquist count's pass over the contour, compiled: ``F = det(I + G C)`` on every sample and
the classification of its phase increments, in one loop over the samples.

:func:`toolkit.stability.nyquist.winding_count` evaluates ``F`` on the contour's samples from the cached
principal minors of ``G`` and the controller's rows (:func:`~toolkit.stability.contour._controller_rows`,
:func:`~toolkit.stability.contour._det_from_minors`), then classifies each phase increment
(:func:`~toolkit.stability.nyquist._small_steps`) and counts the crossings of the negative real axis.
In numpy that is a dozen passes over arrays of up to 129,078 samples, each writing a temporary.
:func:`contour_pass` does the same per sample, in registers, and returns ``F`` and, per piece of
the contour, whether every increment is small and its crossings.

The bits of ``F`` are numpy's: the same IEEE operations in the same order, with numpy's complex
product as numpy computes it on this machine (its SIMD kernel fuses each part's second product
into a multiply-add, ``re = fma(a.re, b.re, -(a.im b.im))``, ``im = fma(a.re, b.im, a.im b.re)``)
and its complex division (Smith's rule). That the library reproduces numpy here is not assumed:
before its first use a probe of its products and quotients is compared with numpy's
bit for bit (:func:`kernel`), and on a mismatch (another numpy kernel, a CPU without FMA) the guard
keeps its numpy pass. The classification needs no bit equality: outside the ``1e-9`` band of
:func:`~toolkit.stability.nyquist._small_steps` the rounding of ``F[k+1] conj(F[k])`` cannot change
an increment's side of ``pi / 4``, and the increments in the band are returned for the division
there, as before. ``|F|`` against :data:`~toolkit.stability.nyquist.STEP_RANGE` is decided only
where it is certain (``max(|Re F|, |Im F|)`` bounds ``|F|`` within a factor ``sqrt 2``); otherwise
:func:`contour_pass` returns ``F`` alone and the numpy classification runs on it.

The library is built once per machine by :func:`toolkit.codegen.build_library` (a short C
file, cached) the first time a verdict needs it; without a compiler the guard runs in numpy,
with the same verdicts.
"""

from __future__ import annotations

import ctypes
import math
import threading
import warnings

import numpy as np

from ..codegen import build_library

__all__ = ["contour_pass", "kernel", "kernel_args", "probe_library", "SOURCE", "CONTOUR_CFLAGS", "MAX_LOOPS"]

#: Loops the compiled pass serves (its per-block arrays hold the 2**6 subset products); more run in numpy.
MAX_LOOPS = 6

#: ``-O3`` and the CPU's vector width for the loops over a block of samples, no contraction, and
#: no SLP vectorization: gcc 12's SLP pass turns the two parts of a written-out complex product or
#: quotient into one ``vfmsubadd`` (fused) even with ``-ffp-contract=off``. Every fused operation
#: here is an explicit ``fma``, numpy's.
CONTOUR_CFLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-tree-slp-vectorize", "-fno-math-errno",
                  "-fPIC", "-shared")

SOURCE = r"""
#include <math.h>
typedef struct { double re, im; } cx;

/* numpy's complex product (its FMA kernel): the second product of each part rounded, the first fused */
static inline cx cmul(cx a, cx b) {
    cx r; double q = a.im * b.im, p = a.im * b.re;
    r.re = fma(a.re, b.re, -q); r.im = fma(a.re, b.im, p); return r;
}
/* numpy's complex quotient (Smith's rule) */
static inline cx cdiv(cx a, cx b) {
    double br = fabs(b.re), bi = fabs(b.im); cx r;
    if (br >= bi) {
        if (br == 0 && bi == 0) { r.re = a.re / br; r.im = a.im / br; }
        else { double rat = b.im / b.re, scl = 1.0 / (b.re + b.im * rat);
               r.re = (a.re + a.im * rat) * scl; r.im = (a.im - a.re * rat) * scl; }
    } else { double rat = b.re / b.im, scl = 1.0 / (b.im + b.re * rat);
             r.re = (a.re * rat + a.im) * scl; r.im = (a.im * rat - a.re) * scl; }
    return r;
}
void tk_cmul(long N, const cx *a, const cx *b, cx *o) { for (long k = 0; k < N; k++) o[k] = cmul(a[k], b[k]); }
void tk_cdiv(long N, const cx *a, const cx *b, cx *o) { for (long k = 0; k < N; k++) o[k] = cdiv(a[k], b[k]); }

/* F = det(I + G C) on the N samples s (stability._controller_rows and _det_from_minors, per sample);
   then, unless some |F| may leave [lo, hi], per piece j (samples bounds[j] .. bounds[j+1] - 1, the
   increment across a junction left out): info[2j] the increments above pi/4 (outside the band),
   info[2j+1] the crossings of the negative real axis (+1 downwards); band[] the increments k
   (F[k] -> F[k+1]) in the band, their count in *nband. Returns 0, or 1 when the range is uncertain
   (F written, nothing else). */
#define BLK 64
#define MAXM 64   /* 2**MAX_LOOPS */

int tk_contour(long N, long n, long m, const double *g, double scl_min, const cx *s,
               const double *a1, const double *b1, const double *a2, const double *b2, const double *scl,
               const cx *d, const cx *minors, long npieces, const long *bounds, double lo, double hi,
               cx *v, long *band, long *nband, long *info)
{
    long M = 1L << n;
    int under[8];
    for (long i = 0; i < n; i++) under[i] = !(fabs(g[3 * i + 1]) * scl_min > 1e-290);
    double mx = 0.0, mn = INFINITY;
    int nan = 0;
    /* per block of samples, as separate real and imaginary rows: the controller's rows, the products
       over the loops' subsets, F */
    double pr[MAXM][BLK], pi[MAXM][BLK], Fr[BLK], Fi[BLK];
    for (long k0 = 0; k0 < N; k0 += BLK) {
        long nb = N - k0 < BLK ? N - k0 : BLK;
        for (long i = 0; i < n; i++) {
            double Kp = g[3 * i], Ki = g[3 * i + 1], Kd = g[3 * i + 2];
            double *cr = pr[1L << i], *ci = pi[1L << i];
            int dkd = d == 0 && Kd != 0.0 && isfinite(Kd), und = under[i];
            /* the samples on the imaginary axis (the first m): Re c = Kp + 0, Im c = (-Ki) scl (+ 0
               where a product may underflow to -0), + Kd w (stability._controller_rows) */
            long ja = m - k0 < 0 ? 0 : (m - k0 < nb ? m - k0 : nb);
            double re0 = Kp + 0.0, mKi = -Ki;
            for (long j = 0; j < ja; j++) cr[j] = re0;
            if (Ki == 0.0) for (long j = 0; j < ja; j++) ci[j] = 0.0;
            else if (und) for (long j = 0; j < ja; j++) ci[j] = mKi * scl[k0 + j] + 0.0;
            else for (long j = 0; j < ja; j++) ci[j] = mKi * scl[k0 + j];
            if (dkd) for (long j = 0; j < ja; j++) ci[j] += s[k0 + j].im * Kd;
            else if (d != 0)
                for (long j = 0; j < ja; j++) {
                    cx K = {Kd, 0.0}, x = cdiv(cmul(K, s[k0 + j]), d[k0 + j]);
                    cr[j] += x.re; ci[j] += x.im;
                }
            for (long j = ja; j < nb; j++) {
                long k = k0 + j;
                double t = Ki * a1[k]; t += b1[k]; t *= scl[k];
                double re = t + Kp;
                t = Ki * a2[k]; t = b2[k] - t; t *= scl[k];
                double im = t + 0.0;
                cx K = {Kd, 0.0};
                if (dkd) { cx x = cmul(K, s[k]); re += x.re; im += x.im; }
                else if (d == 0) {
                    cx zero = {0.0, 0.0}, den = cmul(zero, s[k]);
                    den.re += 1.0; den.im += 0.0;
                    cx x = cdiv(cmul(K, s[k]), den); re += x.re; im += x.im;
                } else { cx x = cdiv(cmul(K, s[k]), d[k]); re += x.re; im += x.im; }
                cr[j] = re; ci[j] = im;
            }
        }
        for (long j = 0; j < nb; j++) { Fr[j] = 1.0; Fi[j] = 0.0; }
        for (long mask = 1; mask < M; mask++) {
            long low = __builtin_ctzl(mask), rest = mask & (mask - 1);
            double *xr = pr[mask], *xi = pi[mask];
            if (rest) {
                const double *ar = pr[rest], *ai = pi[rest], *br = pr[1L << low], *bi = pi[1L << low];
                for (long j = 0; j < nb; j++) {
                    double q = ai[j] * bi[j], p = ai[j] * br[j];
                    xr[j] = fma(ar[j], br[j], -q); xi[j] = fma(ar[j], bi[j], p);
                }
            }
            const cx *mk = minors + (mask - 1) * N + k0;
            for (long j = 0; j < nb; j++) {
                double q = mk[j].im * xi[j], p = mk[j].im * xr[j];
                Fr[j] += fma(mk[j].re, xr[j], -q); Fi[j] += fma(mk[j].re, xi[j], p);
            }
        }
        for (long j = 0; j < nb; j++) {
            v[k0 + j].re = Fr[j]; v[k0 + j].im = Fi[j];
            double a = fabs(Fr[j]) > fabs(Fi[j]) ? fabs(Fr[j]) : fabs(Fi[j]);   /* |F| in [a, a sqrt 2] */
            nan |= Fr[j] != Fr[j] || Fi[j] != Fi[j];
            mx = a > mx ? a : mx;
            mn = a < mn ? a : mn;
        }
    }
    if (nan || !(mn >= lo * (1.0 + 1e-12) && mx * 1.4142135623730951 * (1.0 + 1e-12) <= hi)) return 1;
    long nb = 0;
    for (long j = 0; j < npieces; j++) {
        long large = 0, turns = 0, end = bounds[j + 1] - 1;
        for (long k = bounds[j]; k < end; k++) {
            cx a = v[k + 1], b = {v[k].re, -v[k].im}, w = cmul(a, b);
            double aw = fabs(w.im);
            int ok = aw < w.re * (1.0 - 1e-9), big = aw > w.re * (1.0 + 1e-9);
            if (big) large++;
            else if (!ok) band[nb++] = k;
            if (v[k].re < 0.0 && v[k + 1].re < 0.0) {
                int down = signbit(v[k + 1].im) != 0;
                if (down != (signbit(v[k].im) != 0)) turns += down ? 1 : -1;
            }
        }
        info[2 * j] = large; info[2 * j + 1] = turns;
    }
    *nband = nb;
    return 0;
}
"""

_LOCK = threading.Lock()
_STATE: dict = {}


def kernel():
    """The loaded library's ``tk_contour`` (a ctypes function), or None: no compiler, a failed
    build, or a probe whose bits differ from numpy's (module notes). Built and probed once per
    process."""
    if "fn" in _STATE:
        return _STATE["fn"]
    with _LOCK:
        if "fn" not in _STATE:
            _STATE["fn"] = _load()
    return _STATE["fn"]


def _load():
    with warnings.catch_warnings():
        # without a compiler the guard's numpy pass gives the same verdicts: nothing to warn about
        warnings.simplefilter("ignore")
        lib, _ = build_library(SOURCE, CONTOUR_CFLAGS, what="the stability guard's contour pass")
    if lib is None:
        return None
    try:
        handle = ctypes.CDLL(str(lib))
    except OSError:
        return None
    _declare(handle)
    _STATE["handle"] = handle
    return handle.tk_contour if _probe(handle) else None


def probe_library(path) -> bool:
    """Does the library at ``path`` (built from :data:`SOURCE`, or a variant of it) reproduce numpy's
    complex products and quotients bit for bit, as :func:`kernel` requires before it serves?

    Parameters
    ----------
    path : str or Path
        A shared library with the entry points of :data:`SOURCE`.

    Returns
    -------
    bool
    """
    handle = ctypes.CDLL(str(path))
    _declare(handle)
    return _probe(handle)


def _declare(handle) -> None:
    """The ctypes signatures of the library's entry points (``tk_cmul``, ``tk_cdiv``, ``tk_contour``)."""
    vp, cl = ctypes.c_void_p, ctypes.c_long
    for name in ("tk_cmul", "tk_cdiv"):
        getattr(handle, name).argtypes = [cl, vp, vp, vp]
        getattr(handle, name).restype = None
    fn = handle.tk_contour
    fn.argtypes = [cl, cl, cl, vp, ctypes.c_double, vp, vp, vp, vp, vp, vp, vp, vp, cl, vp, ctypes.c_double,
                   ctypes.c_double, vp, vp, vp, vp]
    fn.restype = ctypes.c_int


def _probe(handle) -> bool:
    """Do the library's complex product and quotient give numpy's bits, on ordinary values, signed
    zeros, infinities and NaN, with the scalar operand first (``Kd * s``) as well as arrays?"""
    rng = np.random.default_rng(0)
    x = rng.standard_normal(4000) * 10.0 ** rng.uniform(-30, 30, 4000)
    z = (x[:2000] + 1j * x[2000:]).astype(complex)
    special = np.array([0.0, -0.0, 1.0, -1.5, np.inf, -np.inf, np.nan, 5e-324, 1e308])
    e = np.array([complex(a, b) for a in special for b in special])
    a = np.concatenate([z, np.repeat(e, e.size), z[::-1]])
    b = np.concatenate([z[::-1], np.tile(e, e.size), z])
    with np.errstate(all="ignore"):
        want = {"tk_cmul": a * b, "tk_cdiv": a / b}
        scalar = 1.7 * b, (1.7 + 0j) * b
    for name, ref in want.items():
        out = np.empty_like(a)
        getattr(handle, name)(a.size, a.ctypes.data, b.ctypes.data, out.ctypes.data)
        if not np.array_equal(out.view(np.float64), ref.view(np.float64), equal_nan=True):
            return False
    out = np.empty_like(b)
    k = np.full(b.size, 1.7 + 0j)
    handle.tk_cmul(b.size, k.ctypes.data, b.ctypes.data, out.ctypes.data)
    return all(np.array_equal(out.view(np.float64), r.view(np.float64), equal_nan=True) for r in scalar)


def contour_pass(args: tuple, g: np.ndarray, npieces: int, step_range: tuple):
    """One verdict's pass over the contour.

    Parameters
    ----------
    args : tuple
        :func:`kernel_args` of the stacked contour.
    g : ndarray, shape (3n,)
        The gains (finite).
    npieces : int
        The contour's pieces.
    step_range : (float, float)
        :data:`toolkit.stability.nyquist.STEP_RANGE`.

    Returns
    -------
    tuple or None
        None without the library; else ``(F, classified)``, ``F`` the complex samples and
        ``classified`` None (some ``|F|`` may lie outside ``step_range``) or ``(large, turns,
        band)``: per piece the increments above ``pi / 4`` and the signed crossings, and the
        increments in the band.
    """
    fn = kernel()
    if fn is None:
        return None
    N, n, m, scl_min, ptrs, bounds, _ = args
    g = np.ascontiguousarray(g, dtype=float)
    v = np.empty(N, dtype=complex)
    band = np.empty(max(N - 1, 1), dtype=np.int64)
    nband = np.zeros(1, dtype=np.int64)
    info = np.empty(2 * npieces, dtype=np.int64)
    rc = fn(N, n, m, g.ctypes.data, scl_min, *ptrs, npieces, bounds.ctypes.data, step_range[0], step_range[1],
            v.ctypes.data, band.ctypes.data, nband.ctypes.data, info.ctypes.data)
    if rc:
        return v, None
    info = info.reshape(-1, 2)
    return v, (info[:, 0].tolist(), info[:, 1].tolist(), band[:int(nband[0])])


def kernel_args(s, d, recip, minors, bounds) -> tuple:
    """The gain-independent arguments of :func:`contour_pass` for a stacked contour
    (:func:`toolkit.stability.contour._stacked_contour`), or None for more than :data:`MAX_LOOPS`
    loops: pointers to contiguous arrays, which the tuple's last item keeps alive."""
    a1, b1, a2, b2, scl = (np.ascontiguousarray(x, dtype=float) for x in recip[:5])
    m, _, scl_min = recip[5]
    s = np.ascontiguousarray(s, dtype=complex)
    d = None if d is None else np.ascontiguousarray(d, dtype=complex)
    minors = np.ascontiguousarray(minors, dtype=complex)
    bounds = np.ascontiguousarray(bounds, dtype=np.int64)
    n = int(round(math.log2(minors.shape[0] + 1)))
    if n > MAX_LOOPS:
        return None
    keep = (s, a1, b1, a2, b2, scl, d, minors)
    ptrs = tuple(None if x is None else x.ctypes.data for x in keep)
    return int(s.size), n, int(m), float(scl_min), ptrs, bounds, keep
