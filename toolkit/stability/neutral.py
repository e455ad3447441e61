"""The neutral-type test: is the loop's high-frequency difference operator stable?

With an ideal derivative the loop is a neutral delay system; its characteristic roots include
chains near the zeros of ``det(I + A(s))``, ``A_ij(s) = a_ij exp(-theta_ij s)``
(:func:`neutral_check`). :func:`neutral_stable` decides whether they lie in ``Re s < -decay``
without the roots: Hale's strong stability (a Perron root, :func:`_perron_side`), the product of
the roots' moduli, a sign change on the real segment, or the zero count of
:func:`zeros_inside_circle`.
"""

from __future__ import annotations

import math
from fractions import Fraction
from functools import reduce

import numpy as np

from ..plants.model import Plant
from .frequency import _det_identity_plus
from .tables import cache

__all__ = ["neutral_check", "neutral_stable", "neutral_verdict", "zeros_inside_circle", "WINDING_PASSES",
           "PERRON_STEPS", "REAL_SEGMENT_POINTS", "REAL_SEGMENT_MAX_DEGREE"]


def _high_frequency_structure(plant: Plant) -> tuple:
    """Per row ``i`` of ``plant``: ``(j, relative degree, gain, num[0], den[0], delay)`` of its nonzero
    elements, as plain numbers (cached per plant) for :func:`_high_frequency_terms`."""
    return cache.get(plant, "high-frequency structure", (), _build_high_frequency_structure, plant)


def _build_high_frequency_structure(plant: Plant) -> tuple:
    n = plant.shape[0]
    return tuple(tuple((j, len(el.den) - len(el.num), el.gain, el.num[0], el.den[0], el.delay)
                       for j in range(n) for el in (plant[i, j],) if not el.is_zero) for i in range(n))


def _high_frequency_terms(plant: Plant, gains, derivative_filter: float):
    """``a_ij, theta_ij``: ``c_i(s) g_ij(s) -> a_ij exp(-theta_ij s)`` as ``|s| -> inf``.

    Returns ``(A, Theta, improper)``; ``improper`` when some ``c_i g_ij`` grows
    like ``s`` (ideal derivative on a biproper element). ``a_ij = c_inf gain num_0 / den_0``, in that
    order, from the elements' numbers cached per plant (:func:`_high_frequency_structure`).
    """
    n = plant.shape[0]
    g = np.asarray(gains, dtype=float).tolist()
    A = [[0.0] * n for _ in range(n)]
    Th = [[0.0] * n for _ in range(n)]
    improper = False
    for i, row in enumerate(_high_frequency_structure(plant)):
        Kp, Kd = g[3 * i], g[3 * i + 2]
        ideal = derivative_filter == 0.0 and Kd != 0.0
        c_inf = Kd if ideal else (Kp + (Kd / derivative_filter if derivative_filter else 0.0))
        for j, reldeg, gain, num0, den0, delay in row:
            p = (1 if ideal else 0) - reldeg
            if p > 0:
                improper = True
            elif p == 0:
                A[i][j] = c_inf * gain * num0 / den0
                Th[i][j] = delay
    return np.array(A), np.array(Th), improper


def _common_base(delays, max_den=1000):
    """Largest ``h0`` with every delay an integer multiple of it (rational approximation), or None."""
    fr = []
    for d in delays:
        f = Fraction(d).limit_denominator(max_den)
        if abs(float(f) - d) > 1e-9 * max(1.0, d):
            return None
        fr.append(f)
    fr = [f for f in fr if f != 0]
    if not fr:
        return 1.0
    num = reduce(math.gcd, [f.numerator * (reduce(_lcm, [q.denominator for q in fr]) // f.denominator)
                            for f in fr])
    den = reduce(_lcm, [q.denominator for q in fr])
    return num / den


def _lcm(a, b):
    return a * b // math.gcd(a, b)



def _neutral_exponents(A, Th):
    """``(h0, P, degree)`` of :func:`_neutral_polynomial` without its coefficients: the common base
    of the delays of the nonzero ``a_ij``, the exponents ``theta_ij / h0`` and the degree of ``P``
    (``(None, None, None)`` for incommensurate delays). They depend on the delays and on which
    ``a_ij`` are nonzero only, so they are cached on those (the guard asks once per gain vector)."""
    nz = A != 0.0
    return cache.get(None, "exponents", (Th.tobytes(), nz.tobytes(), Th.shape), _build_exponents, Th, nz)


def _build_exponents(Th, nz) -> tuple:
    h0 = _common_base(Th[nz].tolist())
    n = Th.shape[0]
    if h0 is None:
        return None, None, None
    P = np.rint(np.where(nz, Th / h0, 0)).astype(int)
    return h0, P, int(sum(P[i][nz[i]].max() if nz[i].any() else 0 for i in range(n)))



def _neutral_coefficients(A, P, deg):
    """Ascending coefficients of ``P(z) = det(I + A(z))`` of degree ``deg`` (exponents ``P``), by FFT
    of its values on the unit circle; coefficients below ``1e-13`` of the largest are set to 0."""
    nz = A != 0.0
    n = A.shape[0]
    N = deg + 1

    def build():
        # z_k ** P_ij on the N-th roots of unity: gain-independent (the exponents are), cached
        z = np.exp(2j * math.pi * np.arange(N) / N)
        return z[:, None, None] ** P[None]
    zP = cache.get(None, "powers", (P.tobytes(), P.shape, N), build)
    M = np.where(nz[None], A[None] * zP, 0.0)
    vals = np.linalg.det(np.eye(n) + M)
    c = np.fft.fft(vals).real / N                   # ascending powers of z
    scale = np.max(np.abs(c))
    return np.where(np.abs(c) > 1e-13 * scale, c, 0.0)


def _neutral_polynomial(A, Th, max_degree):
    """``(c, h0, P, degree)``: ascending coefficients of ``P(z) = det(I + A(z))`` in ``z = exp(-h0 s)``.

    ``c`` is None when the delays are not commensurate or the degree exceeds ``max_degree``;
    an all-zero ``c`` (after dropping coefficients below ``1e-13`` of the largest) means
    ``D == 0`` identically. ``P`` is the matrix of exponents ``theta_ij / h0``.
    """
    h0, P, deg = _neutral_exponents(A, Th)
    if h0 is None:
        return None, None, None, None
    if deg > max_degree:
        return None, h0, P, deg
    return _neutral_coefficients(A, P, deg), h0, P, deg


def _roots_abscissa(c, h0) -> float:
    """Largest ``Re s = -ln|z| / h0`` over the roots of the (trimmed, nonzero) polynomial ``c``."""
    top = np.flatnonzero(c)
    c = c[: top[-1] + 1]
    roots = np.roots(c[::-1]) if c.size > 1 else np.array([])
    if roots.size == 0:
        return -math.inf
    mod = np.abs(roots)
    return math.inf if np.any(mod == 0) else float(np.max(-np.log(mod) / h0))


#: Refinement passes of :func:`zeros_inside_circle` before it gives up (a zero on the circle).
WINDING_PASSES = 60


def zeros_inside_circle(c, radius: float = 1.0) -> int | None:
    """How many zeros the polynomial ``sum_k c[k] z**k`` has in ``|z| < radius``, counted without its roots.

    Parameters
    ----------
    c : array_like of float
        Coefficients in ascending powers of ``z``, not all zero.
    radius : float
        Radius of the circle (``> 0``).

    Returns
    -------
    int or None
        The zero count (with multiplicity); None when the count could not be certified
        (a zero on, or within rounding of, the circle).

    Notes
    -----
    The argument principle: the count is the winding number of ``p(radius e^{i t})``,
    ``t: 0 -> 2 pi``. Each sampled interval is certified before its principal phase
    increment is used: with ``L = sum_k k |c_k| radius^k`` (a bound on ``|dp/dt|``),
    ``|p(t) - p(t_a)| <= L |t - t_a|``, so when ``|p(t_a)| > L (t_b - t_a)`` (or the same at
    ``t_b``) the curve stays in a disk about that end that excludes 0, and the increment
    between the ends is the principal one. Uncertified intervals are bisected (values by
    direct evaluation over the nonzero coefficients) up to :data:`WINDING_PASSES` times.
    The initial samples are an FFT of the coefficients on ``8 (degree + 1)`` points or more.
    """
    c = np.asarray(c, dtype=float)
    k = np.flatnonzero(c)
    if k.size == 0:
        raise ValueError("zeros_inside_circle: the zero polynomial")
    if k[-1] == 0:
        return 0
    with np.errstate(over="ignore"):
        ck = c[k] * float(radius) ** k.astype(float)
    if not np.all(np.isfinite(ck)):
        return None
    L = float(np.sum(k * np.abs(ck)))
    tol = 64 * np.finfo(float).eps * float(np.sum(np.abs(ck)))
    M = 1 << max(6, int(math.ceil(math.log2(8 * (int(k[-1]) + 1)))))
    full = np.zeros(M, dtype=complex)
    full[k] = ck
    v = np.fft.ifft(full) * M                       # p(e^{2 pi i j / M}), counterclockwise
    t = np.arange(M + 1) * (2 * math.pi / M)
    v = np.append(v, v[0])
    for _ in range(WINDING_PASSES):
        a = np.abs(v)
        ok = np.maximum(a[:-1], a[1:]) > L * np.diff(t) + tol
        if ok.all():
            break
        bad = np.flatnonzero(~ok)
        tm = 0.5 * (t[bad] + t[bad + 1])
        vm = np.exp(1j * np.outer(tm, k)) @ ck
        t = np.insert(t, bad + 1, tm)
        v = np.insert(v, bad + 1, vm)
    else:
        return None
    winding = float(np.sum(np.angle(v[1:] / v[:-1]))) / (2 * math.pi)
    count = int(round(winding))
    return count if abs(winding - count) < 0.25 else None


#: Power steps of :func:`_perron_side` before it leaves the question to ``numpy.linalg.eigvals``.
PERRON_STEPS = 12

#: :func:`_perron_side` answers only when its bounds put the Perron root this far (relative) from 1.
_PERRON_MARGIN = 1e-6


def _perron_side(B) -> bool | None:
    """Is the Perron root of the nonnegative matrix ``B`` below 1? None when not clearly decided.

    Collatz-Wielandt: for every positive ``x``, ``min_i (B x)_i / x_i <= rho(B) <= max_i (B x)_i / x_i``.
    Zero rows and columns are dropped first (the Perron root is the rest's). From ``x = 1``, up to
    :data:`PERRON_STEPS` power steps ``x <- B x / max(B x)`` in plain floats (``B`` is n x n, n the
    loops) until the upper bound is below ``1 - 1e-6`` (True) or the lower one above ``1 + 1e-6``
    (False); None when neither happens (a reducible ``B`` can keep the lower bound down) or a value
    is not finite: then ``numpy.linalg.eigvals`` decides, as it did for every matrix. The margin is
    far above the rounding of the bounds and of ``eigvals`` on a small nonnegative matrix, so where
    this answers, ``max |eigvals(B)| < 1`` gives the same answer.
    """
    rows = B.tolist()
    # a zero row or column leaves rho to the rest (block triangular): drop it, so the bounds are
    # those of the part that carries the Perron root
    idx = list(range(len(rows)))
    while True:
        keep = [i for i in idx if any(rows[i][j] for j in idx) and any(rows[j][i] for j in idx)]
        if len(keep) == len(idx):
            break
        idx = keep
    if not idx:
        return True
    rows = [[rows[i][j] for j in idx] for i in idx]
    x = [1.0] * len(rows)
    for _ in range(PERRON_STEPS):
        y = [sum(b * xj for b, xj in zip(row, x)) for row in rows]
        ratios = [yi / xi for yi, xi in zip(y, x)]
        hi, lo = max(ratios), min(ratios)
        if not (math.isfinite(hi) and math.isfinite(lo)):
            return None
        if hi < 1.0 - _PERRON_MARGIN:
            return True
        if lo > 1.0 + _PERRON_MARGIN:
            return False
        top = max(y)
        x = [max(yi / top, 1e-150) for yi in y]       # positive, also where y_i underflows
    return None


#: Points of the real segment ``(-r, r)`` where :func:`_real_zero_inside` evaluates the neutral polynomial.
REAL_SEGMENT_POINTS = 64

#: Above this degree :func:`_real_zero_inside` is skipped (its matrix of powers would be large).
REAL_SEGMENT_MAX_DEGREE = 1024


def _real_zero_inside(c, radius: float) -> bool:
    """Whether the real polynomial ``sum_k c[k] z**k`` certainly changes sign on ``(-radius, radius)``.

    Parameters
    ----------
    c : ndarray of float
        Ascending coefficients (degree at most :data:`REAL_SEGMENT_MAX_DEGREE`; above it False).
    radius : float
        ``r > 0``.

    Returns
    -------
    bool
        True: a real zero with ``|z| < r`` lies between two samples of opposite signs, so
        :func:`zeros_inside_circle` would count at least one. False says nothing.

    Notes
    -----
    :data:`REAL_SEGMENT_POINTS` Chebyshev points ``r cos(pi (k + 1/2) / m)``, all inside the segment;
    the values are one product with the cached powers ``z_k**j`` (``numpy.power``, within an ulp). A
    value counts only when it exceeds ``8 (degree + 2) eps sum_j |c_j z**j|``, above the rounding
    of the powers and of the sum in any order. A neutral operator with a loop whose own ``|a_ii| > 1``
    has such a zero (``1 + a_ii z**p`` dominates near ``z = -1 / a_ii``): this decides it without the
    winding count of :func:`zeros_inside_circle`.
    """
    d = c.size - 1
    if d > REAL_SEGMENT_MAX_DEGREE:
        return False

    def build():
        m = REAL_SEGMENT_POINTS
        z = float(radius) * np.cos(math.pi * (np.arange(m) + 0.5) / m)
        with np.errstate(under="ignore", over="ignore"):
            return np.power(z[:, None], np.arange(d + 1, dtype=float)[None, :])
    V = cache.get(None, "real segment", (d, float(radius)), build)
    with np.errstate(over="ignore", invalid="ignore"):
        vals = V @ c
        bound = (np.abs(V) @ np.abs(c)) * (8 * (d + 2) * np.finfo(float).eps)
    positive = vals[np.abs(vals) > bound] > 0.0
    return bool(np.any(positive[1:] != positive[:-1]))



def _real_det_zero_inside(A, P, radius: float, degree: int) -> bool:
    """:func:`_real_zero_inside` on ``P(z) = det(I + A(z))`` itself, before its coefficients are computed.

    Parameters
    ----------
    A, P : ndarray, shape (n, n)
        The high-frequency gains ``a_ij`` and the exponents ``theta_ij / h0`` (:func:`_neutral_exponents`).
    radius : float
        ``r = exp(decay h0) >= 1``.
    degree : int
        The degree ``d`` of ``P``.

    Returns
    -------
    bool
        True: ``P`` has opposite signs, both far beyond rounding, at two of the
        :data:`REAL_SEGMENT_POINTS` Chebyshev points of ``(-r, r)``: a real zero inside the circle, of
        ``P`` and of the polynomial of its computed coefficients (:func:`_neutral_coefficients`), whose
        zeros :func:`zeros_inside_circle` counts. False says nothing.

    Notes
    -----
    ``det(I + A z**P)`` at the points (powers cached on the exponents and ``r``) costs a few small
    array operations where the coefficients take a determinant per root of unity and an FFT. A value
    counts when it exceeds ``1e-10 (d + 2) r**d S``, ``S = prod_i (1 + sum_j |a_ij| r**p_ij)``: above
    the rounding of the determinant (a few ulps of ``S``) and above the distance between ``P`` and
    the coefficients' polynomial on the disk (each coefficient within about ``1e-13 S`` after the
    FFT and the trimming below ``1e-13`` of the largest, ``|c_k| <= S``), so both have that sign there.
    """
    def build():
        m = REAL_SEGMENT_POINTS
        z = float(radius) * np.cos(math.pi * (np.arange(m) + 0.5) / m)
        with np.errstate(under="ignore", over="ignore"):
            return z[:, None, None] ** P[None].astype(float), float(radius) ** P.astype(float)
    powers, rP = cache.get(None, "determinant segment", (P.tobytes(), P.shape, float(radius)), build)
    absA = np.abs(A)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        vals = _det_identity_plus(A[None] * powers)
        S = float(np.prod(1.0 + np.sum(absA * rP, axis=1)))
        threshold = 1e-10 * (degree + 2) * float(radius) ** degree * S
    if not math.isfinite(threshold):
        return False
    return bool(np.any(vals > threshold) and np.any(vals < -threshold))



def _neutral_verdict(plant, A, Th, improper, max_degree, decay):
    """``(stable, how)`` of the neutral chains against ``Re s < -decay`` (see :func:`neutral_stable`)."""
    stable, how, _ = _neutral_details(plant, A, Th, improper, max_degree, decay)
    return bool(stable), how


def _neutral_details(plant, A, Th, improper, max_degree, decay):
    """``(stable, how, details)`` of :func:`_neutral_verdict`."""
    if improper:
        return False, "improper", {}
    if not np.any(A != 0.0):
        return True, "retarded", {}
    h0, P, deg = _neutral_exponents(A, Th)
    if h0 is None or deg > max_degree:
        # incommensurate delays (or too high a degree): Hale's strong stability
        side = _perron_side(np.abs(A))
        if side is None:
            side = bool(max(abs(np.linalg.eigvals(np.abs(A)))) < 1.0)
        return side, "strong", {"h0": h0}
    info = {"h0": h0, "degree": deg}
    r = math.exp(decay * h0)
    # strong stability at radius r: |A(z)| <= B entrywise on |z| <= r, so rho(B) < 1 keeps
    # det(I + A(z)) away from 0 there. Tested before the coefficients are computed (an FFT of
    # degree 6775 on TY): it needs only the exponents, and it decides most verdicts. (When it
    # holds, P(1) = det(I + A) != 0, so P is not the zero polynomial: the order of the two
    # tests does not change a verdict.)
    B = np.abs(A) * r ** np.where(A != 0.0, P, 0)
    side = _perron_side(B)
    if side is None:
        side = float(max(abs(np.linalg.eigvals(B)))) < 1.0
    if side:
        return True, "strong", info
    if _real_det_zero_inside(A, P, r, deg):
        return False, "real", info
    c = _neutral_coefficients(A, P, deg)
    top = np.flatnonzero(c)
    if top.size == 0:                               # D == 0 identically: ill-posed
        return False, "ill-posed", info
    # the product of the roots' moduli is |c_0 / c_top|: at most r**degree means one is inside
    d = int(top[-1])
    if abs(c[0]) <= abs(c[d]) * r ** d:
        return False, "product", info
    if _real_zero_inside(c[: d + 1], r):
        return False, "real", info
    count = zeros_inside_circle(c[: d + 1], r)
    if count is not None:
        return count == 0, "winding", info
    absc = _roots_abscissa(c, h0)
    return bool(absc < -decay), "roots", dict(info, abscissa=absc)


def neutral_stable(plant: Plant, gains, derivative_filter: float = 0.0, decay: float = 0.0,
                   max_degree: int = 20000) -> bool:
    """Do all chains of the neutral difference operator lie in ``Re s < -decay``? (cached)

    The verdict of :func:`neutral_check` (``decay = 0``) and of the neutral part of
    :func:`nyquist_decay` (``decay > 0``: ``abscissa < -decay``), without the roots of
    the high-degree polynomial ``P(z)``: Hale's strong stability at ``|z| = exp(decay h0)``
    proves it (bounded by power steps, :func:`_perron_side`, or ``numpy.linalg.eigvals``), the
    product of the roots' moduli (``|c_0 / c_top|``) or a sign change of ``P`` on the real segment
    inside the circle refutes it, and otherwise :func:`zeros_inside_circle` counts the zeros of
    ``P`` inside that circle (the roots are computed only when the count cannot be certified).
    The operator depends on the gains only through each loop's high-frequency controller gain
    (``Kd`` with an ideal derivative, ``Kp + Kd / Tf`` with a filter), so verdicts are cached on
    those.

    Parameters
    ----------
    plant : Plant
        Square, paired plant.
    gains : array_like, shape (3n,)
    derivative_filter : float
        ``Tf`` (0: ideal derivative).
    decay : float
        Required decay rate (1 / plant time unit), ``>= 0``.
    max_degree : int
        Above this degree of ``P`` (or with incommensurate delays) the verdict is strong
        stability, as in :func:`neutral_check`.

    Returns
    -------
    bool
    """
    return neutral_verdict(plant, gains, derivative_filter, decay, max_degree)[0]


def neutral_verdict(plant: Plant, gains, derivative_filter: float = 0.0, decay: float = 0.0,
                    max_degree: int = 20000) -> tuple:
    """:func:`neutral_stable` with the test that decided it: ``(stable, how)``.

    Parameters
    ----------
    plant : Plant
    gains : array_like, shape (3n,)
    derivative_filter : float
    decay : float
    max_degree : int
        As :func:`neutral_stable`.

    Returns
    -------
    tuple
        ``(bool, str)``, ``how`` one of ``"retarded"`` (no neutral terms), ``"improper"``,
        ``"ill-posed"``, ``"strong"``, ``"product"``, ``"real"`` (a sign change of ``P`` on the real
        segment inside the circle, :func:`_real_zero_inside`), ``"winding"``, ``"roots"``.
    """
    A, Th, improper = _high_frequency_terms(plant, gains, derivative_filter)
    key = (float(derivative_filter), A.tobytes(), bool(improper), float(decay), int(max_degree))
    return cache.get(plant, "neutral verdict", key, _neutral_verdict, plant, A, Th, improper, int(max_degree),
                     float(decay))


def neutral_check(plant: Plant, gains, derivative_filter: float = 0.0, max_degree: int = 20000,
                  abscissa: bool = True) -> dict:
    """Stability of the high-frequency difference operator (neutral-type loops).

    With an ideal derivative (``Tf = 0``, ``Kd_i != 0``) and elements of
    relative degree one, ``c_i(s) g_ij(s) -> a_ij exp(-theta_ij s)`` as
    ``|s| -> inf`` (``a_ij = Kd_i * gain_ij * num_ij[0] / den_ij[0]``): the loop
    is a *neutral* delay system, ``u(t) + sum_j a_ij u_j(t - theta_ij) = ...``.
    Its characteristic roots include chains that approach the zeros of
    ``D(s) = det(I + A(s))``, ``A_ij(s) = a_ij exp(-theta_ij s)``; the loop can
    only be stable if all of them lie in ``Re s < 0`` (and then ``D`` stays
    away from 0 on the closed right half plane, which the Nyquist count needs).

    Checks, in order:

    * ``improper``: some ``c_i g_ij`` grows like ``s`` (ideal derivative on a
      biproper element): ``F`` has zeros with unbounded real part -> unstable.
    * exact, commensurate delays: with all ``theta_ij`` integer multiples of
      ``h0``, ``D`` is a polynomial ``P(z)`` in ``z = exp(-h0 s)``
      (coefficients by FFT of its values on the unit circle); the operator is
      stable iff every root has ``|z| > 1``. ``abscissa`` = the largest
      ``Re s = -ln|z| / h0`` of its root chains.
    * ``strong_radius`` = ``rho(|A|)`` (Perron root of the moduli). ``< 1``
      is Hale's *strong* stability: stable for every choice of the delays,
      which is also what is needed to survive arbitrarily small independent
      perturbations of the element delays. Used as the verdict when the
      delays are not commensurate (``abscissa`` is then None).

    Parameters
    ----------
    plant : Plant
    gains : array_like, shape (3n,)
    derivative_filter : float
        ``Tf`` (0: ideal derivative).
    max_degree : int
        Above this degree of ``P`` the verdict is strong stability.
    abscissa : bool
        Compute ``abscissa`` from the roots of ``P`` (degree up to thousands: seconds). False:
        ``stable`` is :func:`neutral_stable`'s verdict (the same, without the roots) and
        ``abscissa`` is None.

    Returns
    -------
    dict
        ``{"neutral": bool, "stable": bool, "improper", "strong_radius", "abscissa", "h0", "A",
        "theta"}``; ``neutral`` False (no ``a_ij``) means the loop is retarded and the check
        is void (``stable`` True).
    """
    A, Th, improper = _high_frequency_terms(plant, gains, derivative_filter)
    out = {"neutral": bool(np.any(A != 0.0)) or improper, "improper": improper, "A": A, "theta": Th,
           "strong_radius": float(max(abs(np.linalg.eigvals(np.abs(A))))) if A.size else 0.0,
           "abscissa": None, "h0": None}
    if improper:
        out["stable"] = False
        return out
    if not np.any(A != 0.0):
        out.update(stable=True, abscissa=-math.inf)
        return out
    if not abscissa:
        out["stable"] = neutral_stable(plant, gains, derivative_filter, 0.0, max_degree)
        return out
    c, h0, _, deg = _neutral_polynomial(A, Th, max_degree)
    if c is not None:
        if not np.any(c):                               # D == 0 identically: ill-posed
            out.update(stable=False, abscissa=math.inf, h0=h0)
            return out
        absc = _roots_abscissa(c, h0)
        out.update(stable=bool(absc < 0.0), abscissa=absc, h0=h0, degree=deg)
        return out
    out["stable"] = bool(out["strong_radius"] < 1.0)
    return out
