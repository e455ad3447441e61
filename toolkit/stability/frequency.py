"""The loop in the frequency domain: time scales, the frequency grid, ``G(s)``, ``C(s)`` and
``det(I + G C)``, exact delays.

Conventions: ``gains = (Kp1, Ki1, Kd1, Kp2, ...)``, loop ``i`` drives input ``i`` of the (paired,
square) plant from output ``i``; ``C(s) = diag(Kp_i + Ki_i/s + Kd_i s/(Tf s + 1))`` (``Tf = 0``:
ideal derivative); negative feedback ``u = C (r - y)``.
"""

from __future__ import annotations

import math

import numpy as np

from ..plants.model import Plant
from .tables import cache

__all__ = ["time_scales", "dynamic_time_scale", "default_w_max", "delay_rate", "frequency_grid",
           "plant_response", "controller_response", "return_difference"]

def time_scales(plant: Plant) -> tuple[float, float]:
    """``(t_min, t_max)``: shortest and longest nonzero delay or (lead/lag) time constant."""
    ts = []
    for row in plant.elements:
        for el in row:
            if el.is_zero:
                continue
            if el.delay > 0:
                ts.append(el.delay)
            for poly in (el.den, el.num):
                if len(poly) > 1:
                    ts += [1.0 / abs(p) for p in np.roots(poly) if abs(p) > 0]
    if not ts:
        return 1.0, 1.0
    return min(ts), max(ts)


def dynamic_time_scale(plant: Plant) -> float:
    """Shortest lag or lead time constant of ``plant`` (delays left out); the shortest delay when
    there is none, and 1 for a plant of pure gains."""
    ts = []
    for row in plant.elements:
        for el in row:
            if el.is_zero:
                continue
            for poly in (el.den, el.num):
                if len(poly) > 1:
                    ts += [1.0 / abs(p) for p in np.roots(poly) if abs(p) > 0]
    return min(ts) if ts else time_scales(plant)[0]


def default_w_max(plant: Plant) -> float:
    """Radius ``R`` of the Nyquist contour: ``1e3 / dynamic_time_scale(plant)``.

    Beyond a thousand times the fastest lag or lead corner every element is on its
    high-frequency asymptote (magnitudes within 1e-6 of it); what the delays do there is
    periodic and is counted by the contour's edges at ``|s| = R`` and by
    :func:`neutral_check`. The delays do not set ``R``: ``1e3 / t_min`` over the delays too
    would make the grid, and the time of a verdict, grow with the inverse of the shortest delay,
    which on a plant with one very short delay (Alatiqi's 4 x 4 A1, a 0.01 min delay) is orders of
    magnitude more frequencies.
    """
    return 1e3 / dynamic_time_scale(plant)


def delay_rate(plant: Plant) -> float:
    """Upper bound of d(phase)/d(omega) from the delays in ``det(I + G C)``: the
    sum over rows of the largest delay in the row (one element per row per term)."""
    return sum(max((el.delay for el in row if not el.is_zero), default=0.0) for row in plant.elements)


def frequency_grid(plant: Plant, w_min: float | None = None, w_max: float | None = None,
                   n_log: int = 3000, per_radian: float = 8.0) -> np.ndarray:
    """Angular-frequency grid for ``plant``'s loop, rad per plant time unit.

    A log grid from ``w_min`` (default ``1e-4 / t_max``, see :func:`time_scales`) to ``w_max``
    (default :func:`default_w_max`) merged with a linear grid whose
    spacing is ``pi / (per_radian * Theta)`` above ``1/Theta``, ``Theta`` the
    largest total delay in one term of ``det(I + G C)``, so that the
    delay-driven phase moves less than ``pi/8`` per step.
    """
    tmin, tmax = time_scales(plant)
    w_min = 1e-4 / tmax if w_min is None else float(w_min)
    w_max = default_w_max(plant) if w_max is None else float(w_max)
    grids = [np.geomspace(w_min, w_max, n_log)]
    theta = delay_rate(plant)
    if theta > 0 and w_max > 1.0 / theta:
        dw = math.pi / (per_radian * theta)
        grids.append(np.arange(1.0 / theta, w_max, dw))
    return np.unique(np.concatenate(grids))


def _element_groups(plant: Plant) -> list:
    """The plant's nonzero elements grouped by the lengths of their numerator and denominator:
    ``(rows, cols, gain, delay, num, den)`` per group, one row of ``num`` / ``den`` per element
    (cached per plant)."""
    return cache.get(plant, "element groups", (), _build_element_groups, plant)


def _build_element_groups(plant: Plant) -> list:
    groups: dict = {}
    n, m = plant.shape
    for i in range(n):
        for j in range(m):
            el = plant[i, j]
            if not el.is_zero:
                groups.setdefault((len(el.num), len(el.den)), []).append((i, j, el))
    out = [(np.array([i for i, _, _ in g]), np.array([j for _, j, _ in g]),
            np.array([el.gain for _, _, el in g], dtype=float)[:, None],
            np.array([el.delay for _, _, el in g], dtype=float)[:, None],
            np.array([el.num for _, _, el in g], dtype=float), np.array([el.den for _, _, el in g], dtype=float))
           for g in groups.values()]
    return out


def plant_response(plant: Plant, s) -> np.ndarray:
    """``G(s)`` at complex ``s`` (exact delays), shape ``(len(s), n, m)``.

    Each element is ``gain * polyval(num, s) / polyval(den, s) * exp(-delay * s)``, evaluated for
    all elements of one polynomial degree at once: the same operations as ``numpy.polyval`` (Horner
    from zero) element by element, so the same bits as one element at a time.
    """
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n, m = plant.shape
    out = np.zeros((s.size, n, m), dtype=complex)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        for rows, cols, gain, delay, num, den in _element_groups(plant):
            N = np.zeros((rows.size, s.size), dtype=complex)
            for pv in num.T:
                N = N * s + pv[:, None]
            D = np.zeros((rows.size, s.size), dtype=complex)
            for pv in den.T:
                D = D * s + pv[:, None]
            out[:, rows, cols] = (gain * N / D * np.exp(-delay * s)).T
    return out


def controller_response(gains, s, derivative_filter: float = 0.0) -> np.ndarray:
    """Diagonal of ``C(s)``: ``Kp + Ki/s + Kd s/(Tf s + 1)``, shape ``(len(s), n)``."""
    g = np.asarray(gains, dtype=float).reshape(-1, 3)
    s = np.atleast_1d(np.asarray(s, dtype=complex))[:, None]
    Kp, Ki, Kd = g[:, 0], g[:, 1], g[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return Kp + Ki / s + Kd * s / (derivative_filter * s + 1.0)


def return_difference(plant: Plant, gains, s, derivative_filter: float = 0.0, G=None) -> np.ndarray:
    """``det(I + G(s) C(s))`` at complex ``s``, shape ``(len(s),)``.

    ``G``, if given, is ``plant_response(plant, s)`` computed beforehand (it does
    not depend on the gains, so a contour's values can be reused across gains).
    """
    G = plant_response(plant, s) if G is None else G
    c = controller_response(gains, s, derivative_filter)
    return _det_identity_plus(G * c[:, None, :])


def _det_identity_plus(M: np.ndarray) -> np.ndarray:
    """``det(I + M[k])`` for a stack of square matrices; closed forms up to 3 x 3
    (several times faster than the batched LU of ``numpy.linalg.det``)."""
    n = M.shape[1]
    if n == 1:
        return 1.0 + M[:, 0, 0]
    a = M + np.eye(n)
    if n == 2:
        return a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    if n == 3:
        return (a[:, 0, 0] * (a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1])
                - a[:, 0, 1] * (a[:, 1, 0] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 0])
                + a[:, 0, 2] * (a[:, 1, 0] * a[:, 2, 1] - a[:, 1, 1] * a[:, 2, 0]))
    return np.linalg.det(a)
