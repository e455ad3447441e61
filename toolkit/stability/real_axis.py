"""The real-axis screen: a sign change of ``F(sigma) = det(I + G C)(sigma)`` on ``sigma > 0`` is a
real closed-loop pole in the right half plane.

:func:`real_axis_ends_differ` looks at the screen's two ends only (a few dozen float operations,
the guard's first step); :func:`real_axis_root` at all its :data:`REAL_AXIS_POINTS` samples.
"""

from __future__ import annotations

import numpy as np

from ..plants.model import Plant
from .frequency import _det_identity_plus, frequency_grid, plant_response
from .tables import cache

__all__ = ["REAL_AXIS_POINTS", "real_axis_root", "real_axis_ends_differ"]


#: Points of the positive real axis (log spaced over the Nyquist contour's ``eps .. R``) that
#: :func:`real_axis_root` samples.
REAL_AXIS_POINTS = 200


def _real_axis_samples(plant: Plant, derivative_filter: float) -> tuple:
    """``(G(sigma).real, sigma, 1 / sigma, 1 / (Tf sigma + 1))`` on the :data:`REAL_AXIS_POINTS`
    samples of :func:`real_axis_root` (gain-independent, cached per plant and ``Tf``)."""
    Tf = float(derivative_filter)
    return cache.get(plant, "real-axis samples", (Tf,), _build_real_axis_samples, plant, Tf)


def _build_real_axis_samples(plant: Plant, Tf: float) -> tuple:
    w = frequency_grid(plant)
    sig = np.geomspace(float(w[0]), float(w[-1]), REAL_AXIS_POINTS)
    # G(sigma) and the reciprocals numpy's complex division of C(sigma) multiplies by
    return plant_response(plant, sig.astype(complex)).real, sig, 1.0 / sig, 1.0 / (Tf * sig + 1.0)


def _real_axis_values(Gs, sig, inv, inv_d, gains) -> tuple:
    """``(F, scale)`` of :func:`real_axis_root` on the samples ``(Gs, sig, inv, inv_d)``
    (:func:`_real_axis_samples`, or some of them: elementwise, so the same bits on each sample)."""
    # C(sigma) in real arithmetic, the operations of controller_response on s = sigma + 0j: the
    # same bits (numpy divides by a real complex number as x * (1 / sigma)), several times faster
    k = np.asarray(gains, dtype=float).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        c = (k[:, 0] + k[:, 1] * inv[:, None]) + (k[:, 2] * sig[:, None]) * inv_d[:, None]
        M = Gs * c[:, None, :]
        F = _det_identity_plus(M)
        scale = np.prod(1.0 + np.sum(np.abs(M), axis=2), axis=1)
    return F, scale


def real_axis_root(plant: Plant, gains, derivative_filter: float = 0.0) -> bool:
    """Whether ``F(sigma) = det(I + G(sigma) C(sigma))`` certainly changes sign on ``sigma > 0``.

    Parameters
    ----------
    plant : Plant
        Square, paired plant.
    gains : array_like, shape (3n,)
    derivative_filter : float
        ``Tf`` (0: ideal derivative).

    Returns
    -------
    bool
        True: ``F`` has a real zero in the open right half plane, a closed-loop pole
        there, so the loop is unstable. False says nothing.

    Notes
    -----
    ``F`` is real and continuous for real ``sigma > 0`` (stable ``G``; ``C`` has poles at 0
    and ``-1/Tf`` only), so opposite signs at two samples bracket a zero. A sample counts
    only when ``|F|`` exceeds ``1e-10 prod_i (1 + sum_j |c_i g_ij|)``, far above the
    rounding of the determinant. The samples are :data:`REAL_AXIS_POINTS` log-spaced points
    over the Nyquist contour's ``eps .. R``; ``G`` there is cached per plant.
    """
    F, scale = _real_axis_values(*_real_axis_samples(plant, derivative_filter), gains)
    # two consecutive counted samples of opposite signs exist iff counted samples of both signs do
    threshold = 1e-10 * scale
    return bool(np.any(F > threshold) and np.any(F < -threshold))


def _real_axis_ends(plant: Plant, derivative_filter: float) -> tuple:
    """The first and last samples of :func:`real_axis_root`, for :func:`real_axis_ends_differ`:
    ``(True, ((G rows, sigma, 1 / sigma, 1 / (Tf sigma + 1)), ...))`` in plain floats up to 3 x 3,
    ``(False, (Gs, sig, inv, inv_d))`` on those two samples above (kept per plant and ``Tf``)."""
    Tf = float(derivative_filter)
    return cache.get(plant, "real-axis ends", (Tf,), _build_real_axis_ends, plant, Tf)


def _build_real_axis_ends(plant: Plant, Tf: float) -> tuple:
    Gs, sig, inv, inv_d = _real_axis_samples(plant, Tf)
    if plant.shape[0] <= 3:
        return True, tuple((Gs[k].tolist(), float(sig[k]), float(inv[k]), float(inv_d[k])) for k in (0, -1))
    ends = np.array([0, sig.size - 1])
    return False, (Gs[ends], sig[ends], inv[ends], inv_d[ends])


def _real_axis_end_values(plant: Plant, gains, derivative_filter: float) -> list:
    """``[(F, scale), (F, scale)]`` of :func:`_real_axis_values` on the first and last samples of
    :func:`real_axis_root`, bit for bit: up to 3 x 3 the same operations in plain floats (``M = G c``
    column by column, ``a = M + I``, the closed-form determinant, each row's sum of ``|M_ij|`` and
    the product of ``1 + sum`` from the left, as numpy reduces a short axis), numpy on the two
    samples above."""
    floats, ends = _real_axis_ends(plant, derivative_filter)
    if not floats:
        F, scale = _real_axis_values(*ends, gains)
        return [(float(F[0]), float(scale[0])), (float(F[1]), float(scale[1]))]
    k = np.asarray(gains, dtype=float).tolist()
    n = len(k) // 3
    out = []
    for G, sig, inv, inv_d in ends:
        c = [(k[3 * j] + k[3 * j + 1] * inv) + (k[3 * j + 2] * sig) * inv_d for j in range(n)]
        M = [[G[i][j] * c[j] for j in range(n)] for i in range(n)]
        if n == 1:
            F = 1.0 + M[0][0]
        else:
            a = [[M[i][j] + (1.0 if i == j else 0.0) for j in range(n)] for i in range(n)]
            if n == 2:
                F = a[0][0] * a[1][1] - a[0][1] * a[1][0]
            else:
                F = (a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
                     - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
                     + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]))
        scale = None
        for row in M:
            total = abs(row[0])
            for x in row[1:]:
                total += abs(x)
            scale = 1.0 + total if scale is None else scale * (1.0 + total)
        out.append((F, scale))
    return out


def real_axis_ends_differ(plant: Plant, gains, derivative_filter: float = 0.0) -> bool:
    """:func:`real_axis_root` on its first and last samples only: True implies that it is True.

    Parameters
    ----------
    plant : Plant
        Square, paired plant.
    gains : array_like, shape (3n,)
    derivative_filter : float
        ``Tf`` (0: ideal derivative).

    Returns
    -------
    bool
        True when ``F`` counts (``|F| > 1e-10 scale``) at both ends of the screen's samples
        with opposite signs: a real closed-loop pole in the right half plane. False says nothing.

    Notes
    -----
    Two counted samples of opposite signs make some two consecutive counted samples differ, so
    :func:`real_axis_root` says True too; the values are its bits on those samples
    (:func:`_real_axis_end_values`). Integral action of the wrong sign makes ``F(0+)`` and ``F(R)``
    differ in sign, so this decides most grossly unstable gains for a few dozen float operations,
    a fraction of the neutral test or of the full screen.
    """
    (F0, s0), (F1, s1) = _real_axis_end_values(plant, gains, derivative_filter)
    return bool(abs(F0) > 1e-10 * s0 and abs(F1) > 1e-10 * s1 and (F0 > 0.0) != (F1 > 0.0))
