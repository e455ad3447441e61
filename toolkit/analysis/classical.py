"""Classical baselines for the decentralized PID tuning problem.

* :func:`ziegler_nichols` -- Ziegler-Nichols PI from each diagonal
  element's ultimate gain and period (exact delays).
* :func:`blt` -- Luyben's biggest-log-modulus tuning (BLT): the ZN settings
  detuned by one factor ``F`` until ``L_cm = 2n`` dB.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ..plants.model import Element, Plant
from .robustness import luyben_lcm
from ..stability import frequency_grid, nyquist_stable

__all__ = ["ultimate_gain", "ziegler_nichols", "blt", "ZN_GAIN_DIVISOR", "ZN_PERIOD_DIVISOR"]

#: ZN PI: ``Kc = Ku / 2.2``, ``tauI = Pu / 1.2`` (the settings Luyben's BLT starts from).
ZN_GAIN_DIVISOR = 2.2
ZN_PERIOD_DIVISOR = 1.2


# ====================================================================== ZN and BLT
def _factor_angle(root: complex, w: np.ndarray) -> np.ndarray:
    """Continuous ``arg(1 - j w / root)`` for ``w >= 0`` (0 at ``w = 0``)."""
    jw = 1j * w
    if root.real < 0:
        return np.angle(jw - root) - np.angle(-root)
    return np.angle(root - jw) - np.angle(root)


def _phase(el: Element, w) -> np.ndarray:
    """Continuous phase of ``el(j w) / sign(el(0))`` (rad, 0 at ``w = 0``), exact delay."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    ph = -el.delay * w
    for z in (np.roots(el.num) if len(el.num) > 1 else []):
        ph = ph + _factor_angle(complex(z), w)
    for p in (np.roots(el.den) if len(el.den) > 1 else []):
        ph = ph - _factor_angle(complex(p), w)
    return ph


def ultimate_gain(el: Element) -> tuple[float, float]:
    """``(Ku, wu)`` of one element under proportional control with the sign of its gain.

    ``wu`` is the lowest frequency where the phase of ``el(j w)/sign(el(0))``
    (continuous, exact delay) reaches -180 deg (``brentq`` on the phase),
    ``Ku = 1 / |el(j wu)|``; the ultimate period is ``2 pi / wu``.

    Raises
    ------
    ValueError
        Zero steady-state gain, or the phase never reaches -180 deg.
    """
    if el.is_zero or el.dcgain == 0.0:
        raise ValueError("ultimate gain needs an element with a nonzero steady-state gain")
    ts = [t for t in (el.delay, *(1 / abs(p) for p in (np.roots(el.den) if len(el.den) > 1 else [])))
          if t > 0]
    tmin, tmax = (min(ts), max(ts)) if ts else (1.0, 1.0)
    w = np.geomspace(1e-4 / tmax, 1e4 / tmin, 20001)
    f = _phase(el, w) + math.pi
    k = np.flatnonzero((f[:-1] > 0) & (f[1:] <= 0))
    if k.size == 0:
        raise ValueError("the phase never reaches -180 deg: no ultimate gain (no delay, order < 3?)")
    k = int(k[0])
    wu = brentq(lambda x: float(_phase(el, x)[0]) + math.pi, w[k], w[k + 1], xtol=1e-14, rtol=1e-14)
    return float(1.0 / abs(el.freqresp(wu))), float(wu)


def ziegler_nichols(plant: Plant, pairing=None) -> dict:
    """Ziegler-Nichols PI settings of each diagonal loop, each loop tuned alone.

    For loop ``i`` (element ``g_ii`` of the plant paired by ``pairing``):
    ultimate gain ``Ku`` and period ``Pu = 2 pi / wu`` (:func:`ultimate_gain`,
    exact delay), then ``Kc = sign(g_ii(0)) Ku / 2.2`` and ``tauI = Pu / 1.2``
    (the classical ZN PI rule, the starting point of Luyben's BLT), as
    parallel gains ``Kp = Kc``, ``Ki = Kc / tauI``, ``Kd = 0``.

    Parameters
    ----------
    plant : Plant
        The plant.
    pairing : sequence of int, optional
        Input of each output's loop (default the diagonal).

    Returns
    -------
    dict
        ``Ku, Pu, wu, Kc, tauI`` (arrays, one entry per loop) and ``gains``
        ``(Kp1, Ki1, 0, Kp2, Ki2, 0, ...)``.
    """
    p = plant.paired(pairing)
    n = p.shape[0]
    Ku, wu = np.empty(n), np.empty(n)
    for i in range(n):
        Ku[i], wu[i] = ultimate_gain(p[i, i])
    sign = np.sign([p[i, i].dcgain for i in range(n)])
    Pu = 2 * math.pi / wu
    Kc = sign * Ku / ZN_GAIN_DIVISOR
    tauI = Pu / ZN_PERIOD_DIVISOR
    return {"Ku": Ku, "Pu": Pu, "wu": wu, "Kc": Kc, "tauI": tauI, "gains": _pi_gains(Kc, tauI)}


def _pi_gains(Kc, tauI) -> np.ndarray:
    return np.column_stack([Kc, Kc / tauI, np.zeros_like(Kc)]).ravel()


def blt(plant: Plant, pairing=None, target_db: float | None = None, F_max: float = 100.0,
        w_max: float | None = None) -> dict:
    """Luyben's biggest-log-modulus tuning of a decentralized PI loop.

    Starting from :func:`ziegler_nichols`, every loop is detuned by the
    same factor ``F``: ``Kc_i = Kc_ZN,i / F``, ``tauI_i = tauI_ZN,i * F``, and
    ``F`` is the root of ``L_cm(F) = 2n`` dB (:func:`~toolkit.analysis.robustness.luyben_lcm`,
    ``n`` loops; ``target_db`` overrides). ``F`` is bracketed by scanning
    ``[1, F_max]`` geometrically for the first point with ``L_cm`` below the
    target and refined with ``brentq``. If ZN already meets the target,
    ``F = 1``. ``w_max`` caps the frequency grid of ``L_cm`` and of the
    stability verdict (default :func:`~toolkit.stability.default_w_max`).

    Parameters
    ----------
    plant : Plant
        The plant.
    pairing : sequence of int, optional
        Input of each output's loop (default the diagonal).
    target_db : float, optional
        The ``L_cm`` to reach, dB (default ``2n``).
    F_max : float
        Largest detuning factor tried.
    w_max : float, optional
        Highest frequency of the grid (rad per plant time unit).

    Returns
    -------
    dict
        ``F``, ``Kc``, ``tauI``, ``gains`` (parallel ``(Kp, Ki, 0, ...)``),
        ``Lcm_db``, ``w_peak``, ``target_db``, ``stable`` (Nyquist verdict of
        the result) and ``zn`` (the :func:`ziegler_nichols` dict).
    """
    p = plant.paired(pairing)
    n = p.shape[0]
    zn = ziegler_nichols(p)
    target = 2.0 * n if target_db is None else float(target_db)
    w = frequency_grid(p, w_max=w_max)

    def gains(F):
        return _pi_gains(zn["Kc"] / F, zn["tauI"] * F)

    def f(F):
        return luyben_lcm(p, gains(F), 0.0, w)[0] - target

    Fs = np.geomspace(1.0, F_max, 61)
    vals = [f(Fs[0])]
    if vals[0] <= 0:
        F = 1.0
    else:
        F = None
        for a, b in zip(Fs[:-1], Fs[1:]):
            fb = f(b)
            if fb <= 0:
                F = brentq(f, a, b, xtol=1e-10, rtol=1e-12)
                break
        if F is None:
            raise ValueError(f"L_cm stays above {target} dB up to F = {F_max}")
    g = gains(F)
    L, wp = luyben_lcm(p, g, 0.0, w)
    return {"F": float(F), "Kc": zn["Kc"] / F, "tauI": zn["tauI"] * F, "gains": g, "Lcm_db": L,
            "w_peak": wp, "target_db": target, "stable": nyquist_stable(p, g, w_max=w_max)["stable"], "zn": zn}
