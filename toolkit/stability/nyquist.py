"""The Nyquist count: continuous-time stability with exact delays, by the argument principle applied
to ``F(s) = det(I + G(s) C(s))`` (see :func:`nyquist_stable` for the contour and the count), and the
count on a shifted contour for a decay rate (:func:`nyquist_decay`).

:func:`winding_count` is the guard's count: one pass over the stacked contour
(:mod:`toolkit.stability.contour`), compiled where the library reproduces numpy's bits
(:mod:`toolkit.stability.contour_kernel`).
"""

from __future__ import annotations

import math

import numpy as np

from ..plants.model import Plant
from .contour import _contour, _contour_args, _controller_rows, _det_from_minors, _stacked_contour
from .frequency import return_difference
from .neutral import neutral_check, neutral_stable

__all__ = ["nyquist_stable", "nyquist_decay", "winding_count", "contour_samples", "contour_values", "CONTOUR_PASS",
           "STEP_RANGE"]

def _arg_change(f, t, dmax=math.pi / 4, max_pass=40, v=None):
    """Net change of ``arg f(t)`` along increasing/decreasing ``t``, adaptively refined.

    Intervals whose principal phase increment exceeds ``dmax`` are bisected
    (up to ``max_pass`` times). ``v``, if given, is ``f(t)`` on the initial ``t``.
    Returns ``(change, t, values, unresolved)``.
    """
    t = np.asarray(t, dtype=float)
    v = f(t) if v is None else v
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.angle(v[1:] / v[:-1])
    return _refine(f, t, v, d, dmax, max_pass)


def _refine(f, t, v, d, dmax=math.pi / 4, max_pass=40):
    """:func:`_arg_change` from the samples ``t``, their values ``v`` and principal increments
    ``d = angle(v[1:] / v[:-1])``.

    A bisected interval's two new increments are computed from its ends and its midpoint alone,
    and every other increment is kept: each is an elementwise function of its two samples, so
    ``d`` stays, bit for bit, what ``angle(v[1:] / v[:-1])`` on the refined samples would be.

    Each pass bisects every interval whose increment exceeds ``dmax`` and is longer than ``1e-13``
    of its end (``f`` once on all midpoints), up to ``max_pass`` passes; the intervals a pass makes
    depend only on the one they split, so the passes run over the pieces of the intervals that were
    bad at the start, not over all samples, and the midpoints are spliced in once at the end, in
    the order of the bisections (a midpoint's place in its interval is an exact binary fraction).
    """
    def splittable(ta, tb, dd):
        return ~(np.abs(dd) <= dmax) & (np.abs(tb - ta) > 1e-13 * np.maximum(np.abs(tb), 1.0))

    k = np.flatnonzero(~(np.abs(d) <= dmax))
    k = k[np.abs(t[k + 1] - t[k]) > 1e-13 * np.maximum(np.abs(t[k + 1]), 1.0)]
    if k.size == 0 or max_pass < 1:
        return float(np.nansum(d)), t, v, int(np.sum(~(np.abs(d) <= dmax)))
    # the pieces still to split: the interval they lie in, their place in it (start), width, ends
    owner, start, width = k, np.zeros(k.size), np.ones(k.size)
    ta, tb, va, vb = t[k], t[k + 1], v[k], v[k + 1]
    points, done = [], []          # (owner, place, t, v) of midpoints, (owner, place, d) of final pieces
    for _ in range(max_pass):
        tm = 0.5 * (ta + tb)
        vm = f(tm)
        with np.errstate(divide="ignore", invalid="ignore"):
            left, right = np.angle(vm / va), np.angle(vb / vm)
        half = 0.5 * width
        mid = start + half
        points.append((owner, mid, tm, vm))
        owner = np.concatenate([owner, owner])
        start = np.concatenate([start, mid])
        width = np.concatenate([half, half])
        ta, tb = np.concatenate([ta, tm]), np.concatenate([tm, tb])
        va, vb = np.concatenate([va, vm]), np.concatenate([vm, vb])
        dd = np.concatenate([left, right])
        go = splittable(ta, tb, dd)
        done.append((owner[~go], start[~go], dd[~go]))
        owner, start, width, ta, tb, va, vb = (x[go] for x in (owner, start, width, ta, tb, va, vb))
        if owner.size == 0:
            break
    else:
        done.append((owner, start, dd[go]))
    # splice: the midpoints after their interval's first sample and the final pieces' increments in
    # place of their interval's, both in the order of their places
    po, pp, pt, pv = (np.concatenate(x) for x in zip(*points))
    do, dp, dv = (np.concatenate(x) for x in zip(*done))
    order, dorder = np.lexsort((pp, po)), np.lexsort((dp, do))
    po, pt, pv, do, dv = po[order], pt[order], pv[order], do[dorder], dv[dorder]
    counts = np.bincount(po, minlength=t.size)
    shift = np.concatenate([[0], np.cumsum(counts)])            # midpoints before each sample
    old = np.arange(t.size) + shift[:-1]
    rank = np.arange(po.size) - np.searchsorted(po, po)         # place among its interval's midpoints
    new = old[po] + 1 + rank
    t2 = np.empty(t.size + po.size, dtype=np.result_type(t, pt))
    v2 = np.empty(t2.size, dtype=np.result_type(v, pv))
    t2[old], t2[new] = t, pt
    v2[old], v2[new] = v, pv
    d2 = np.empty(t2.size - 1, dtype=np.result_type(d, dv))
    d2[old[:-1]] = d
    d2[old[do] + np.arange(do.size) - np.searchsorted(do, do)] = dv
    unresolved = int(np.sum(~(np.abs(d2) <= dmax)))
    return float(np.nansum(d2)), t2, v2, unresolved


def nyquist_stable(plant: Plant, gains, derivative_filter: float = 0.0, w_min: float | None = None,
                   w_max: float | None = None) -> dict:
    """Continuous-time stability by the generalized Nyquist criterion, exact delays.

    The closed-loop poles are the zeros of ``F(s) = det(I + G(s) C(s))``
    (``plant`` already paired: loop ``i`` is output ``i``, input ``i``). The
    open loop ``G`` is stable (every element is, see :class:`~toolkit.Plant`)
    and ``C`` has a pole at ``s = 0`` in every loop with ``Ki != 0``, so the
    only open-loop poles of ``F`` on or right of the imaginary axis are at 0.

    Contour (clockwise around the region it encloses): up the imaginary axis
    from ``-jR`` to ``-j eps``, a small half circle ``eps e^{j phi}``,
    ``phi: -pi/2 -> pi/2``, into the right half plane around the pole at 0,
    up to ``+jR``, then the square's top edge ``sigma + jR`` (``sigma: 0 -> R``),
    right edge and bottom edge back to ``-jR``. It encloses no open-loop pole
    (``P = 0``), so the number ``Z`` of closed-loop poles in the right half
    plane equals the number of *clockwise* encirclements of the origin by
    ``F`` along it:

        Z = -(2 Phi + Delta_0 + 2 Delta_top + 2 Delta_right) / (2 pi)

    with ``Phi`` the net phase change of ``F(j w)`` for ``w: eps -> R`` (the
    negative half of the axis gives the same by conjugate symmetry),
    ``Delta_0`` that along the half circle and ``Delta_top``/``Delta_right``
    those along the top edge and the upper half of the right edge. Near 0,
    ``F ~ det(G(0) K_I) / s^{n_I}`` with ``n_I`` integrating loops, so
    ``Delta_0 = -n_I pi``; where ``F -> 1`` at high frequency (PI, or filtered
    derivative) the edges contribute nothing and the count reduces to the
    textbook rule ``Z = n_I/2 - Phi/pi``: the loop is stable iff the phase of
    ``det(I + G C)(j w)`` rises by exactly ``n_I * 90 deg`` from ``w = 0+``
    to ``infinity``. All four pieces are computed numerically (adaptive
    bisection wherever the phase jumps more than 45 deg between samples), so
    nothing is assumed about ``n_I`` or the high-frequency limit.

    With an ideal derivative the loop is of neutral type and ``F`` does not
    tend to 1; the edges at ``|s| = R`` then carry the phase of
    ``det(I + A(s))`` (see :func:`neutral_check`), which the edge integrals
    account for, provided the difference operator is stable; the verdict is
    therefore ``Z == 0`` *and* ``neutral_check(...)["stable"]``.

    Parameters
    ----------
    plant : Plant
        Square, paired plant.
    gains : array_like, shape (3n,)
    derivative_filter : float
        ``Tf`` (0: ideal derivative).
    w_min, w_max : float, optional
        ``eps`` and ``R``; default ``1e-4 / t_max`` (:func:`time_scales`) and
        :func:`default_w_max`.

    Returns
    -------
    dict
        ``stable`` (bool), ``encirclements`` (int: clockwise encirclements of
        the origin = right-half-plane closed-loop poles ``Z``), ``winding``
        (the unrounded count), ``n_integrators`` (``-Delta_0/pi``), ``phase_change``
        (``Phi``, rad), ``arc_correction`` (``2 Delta_top + 2 Delta_right``, rad),
        ``min_abs_F`` (smallest ``|F(j w)|`` on the grid: near 0 means a pole
        near the axis), ``neutral`` (the :func:`neutral_check` dict with ``abscissa=False``:
        the verdict without the roots, ``abscissa`` None),
        ``w`` (the final axis grid), ``unresolved`` (intervals the refinement
        could not resolve; nonzero makes the count unreliable).
    """
    plant = plant if isinstance(plant, Plant) else _as_plant(plant)
    n = plant.shape[0]
    g = np.asarray(gains, dtype=float).ravel()
    if g.size != 3 * n:
        raise ValueError(f"expected {3 * n} gains, got {g.size}")
    Tf = float(derivative_filter)

    def F(s, G=None):
        return return_difference(plant, g, s, Tf, G)

    pieces = []
    for param, to_s, t0, G0 in _contour(plant, w_min, w_max):
        pieces.append(_arg_change(lambda t, to_s=to_s: F(to_s(t)), t0, v=F(to_s(t0), G0)))
    (phi, w, Fw, un1), (d0, _, _, un2), (dtop, _, _, un3), (dright, _, _, un4) = pieces
    arc = 2 * dtop + 2 * dright
    winding = -(2 * phi + d0 + arc) / (2 * math.pi)
    Z = int(round(winding))
    neu = neutral_check(plant, g, Tf, abscissa=False)
    return {"stable": bool(Z == 0 and neu["stable"] and np.all(np.isfinite(Fw))),
            "encirclements": Z, "winding": float(winding), "n_integrators": float(-d0 / math.pi),
            "phase_change": phi, "arc_correction": arc,
            "min_abs_F": float(np.min(np.abs(Fw))), "neutral": neu, "w": w,
            "unresolved": un1 + un2 + un3 + un4}


def nyquist_decay(plant: Plant, gains, decay: float, derivative_filter: float = 0.0,
                  w_min: float | None = None, w_max: float | None = None) -> dict:
    """Do all closed-loop poles satisfy ``Re s < -decay``? The Nyquist count on a shifted contour.

    The same argument principle as :func:`nyquist_stable`, on the region
    ``Re s > -decay`` (``decay > 0``, 1 / plant time unit): up the line
    ``s = -decay + j w``, along the top edge ``sigma + j R`` (``sigma: -decay -> R``)
    and down the right edge, with the mirror image below. Inside lie the
    integrator poles of ``F = det(I + G C)`` at ``s = 0``, ``P = n_I`` of them (the
    loops with ``Ki != 0``; their pole order is ``n_I`` when ``det G(0) != 0``,
    which integral action in every loop needs anyway), so the closed-loop poles
    there are ``Z = P - (2 Phi + 2 Delta_top + 2 Delta_right) / (2 pi)``. The
    neutral chains (ideal derivative) must lie left of ``-decay`` too
    (:func:`neutral_check`'s ``abscissa``; with incommensurate delays only
    Hale's strong stability is checked).

    Every mode of a loop that passes decays at least as fast as ``exp(-decay t)``:
    with ``decay = 1 / T`` the slowest closed-loop time constant is at most the
    horizon, so the finite-horizon cost sees every mode settle.

    Raises
    ------
    ValueError
        ``decay <= 0``, or a plant pole (or the derivative filter's) lies right of
        ``-decay``: the region then holds poles of ``F`` besides the integrators',
        whose order this count does not track. (The study's ``decay = 1 / T`` is
        well below: every catalogue horizon is at least 2.5 open-loop settling
        times.)

    Returns
    -------
    dict
        ``settled`` (bool), ``encirclements`` (``Z``), ``winding``, ``n_integrators``
        (``P``), ``neutral``, ``min_abs_F``, ``unresolved``, ``decay``.
    """
    plant = plant if isinstance(plant, Plant) else _as_plant(plant)
    decay = float(decay)
    if not decay > 0:
        raise ValueError(f"decay must be positive, got {decay}")
    n = plant.shape[0]
    g = np.asarray(gains, dtype=float).ravel()
    if g.size != 3 * n:
        raise ValueError(f"expected {3 * n} gains, got {g.size}")
    Tf = float(derivative_filter)
    _nyquist_decay_plant_check(plant, decay, Tf)

    def F(s, G=None):
        return return_difference(plant, g, s, Tf, G)

    pieces = [_arg_change(lambda t, to_s=to_s: F(to_s(t)), t0, v=F(to_s(t0), G0))
              for _, to_s, t0, G0 in _contour(plant, w_min, w_max, shift=decay)]
    (phi, w, Fw, un1), (dtop, _, _, un2), (dright, _, _, un3) = pieces
    P = int(np.count_nonzero(g.reshape(-1, 3)[:, 1]))
    winding = P - (2 * phi + 2 * dtop + 2 * dright) / (2 * math.pi)
    Z = int(round(winding))
    neu = neutral_check(plant, g, Tf, abscissa=False)
    neutral_ok = neutral_stable(plant, g, Tf, decay)
    return {"settled": bool(Z == 0 and neutral_ok and np.all(np.isfinite(Fw))),
            "encirclements": Z, "winding": float(winding), "n_integrators": P, "neutral": neu,
            "min_abs_F": float(np.min(np.abs(Fw))), "unresolved": un1 + un2 + un3, "decay": decay}


def _nyquist_decay_plant_check(plant: Plant, decay: float, Tf: float) -> None:
    """ValueError when a plant pole (or the derivative filter's) lies right of ``-decay``."""
    slowest = max((float(np.max(np.roots(el.den).real)) for row in plant.elements for el in row
                   if not el.is_zero and len(el.den) > 1), default=-math.inf)
    if Tf > 0:
        slowest = max(slowest, -1.0 / Tf)
    if slowest >= -decay:
        raise ValueError(f"decay rate {decay:g} is not below {-slowest:g}, the rate of the slowest "
                         "open-loop pole: the shifted Nyquist count handles decay rates below it only")


def _as_plant(p):
    from ..plants.registry import load_plant
    return load_plant(p)


#: A block is skipped when ``|F - 1|`` is provably at most this on it: ``sin(pi/8)`` makes every
#: phase increment between two of its samples at most ``pi/4``, the refinement threshold.
_SKIP_BOUND = 0.38


def _needed_samples(blocks, g) -> np.ndarray | None:
    """Indices of the contour's samples (:func:`_stacked_contour`) the phase count needs at gains
    ``g`` (None: all).

    On a block where ``|F - 1| <= prod_i (1 + sup|c_i| sum_j sup|g_ij|) - 1 <= _SKIP_BOUND`` at
    every sample (``sup|c_i| <= |Kp| + |Ki| / min|s| + |Kd| max|s / (Tf s + 1)|``), every
    sample lies in the disk ``|F - 1| <= sin(pi/8)``: no interval there is refined and the
    principal phase increments telescope, so its first and last samples carry the block's
    whole phase change, as every sample would.
    """
    gsum, smin, q, size, interior = blocks
    b = None
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # one loop at a time (n is small, the blocks few): the operations of the broadcast bound
        # cmax = |Kp| + |Ki| / smin + |Kd| q (|Kp| + |Kd| q without integral action), and of
        # np.prod along the loops, in their order
        for i, (Kp, Ki, Kd) in enumerate(np.abs(np.asarray(g, dtype=float).reshape(-1, 3)).tolist()):
            cmax = Kp + Kd * q if Ki == 0.0 else Kp + Ki / smin + Kd * q
            factor = 1.0 + cmax * gsum[i]
            b = factor if b is None else b * factor
    skip = b - 1.0 <= _SKIP_BOUND
    if not skip.any():
        return None
    return np.flatnonzero(~(np.repeat(skip, size) & interior))


#: Smallest positive normal double: below it the classification of :func:`_small_increments` is left
#: to ``numpy.angle``.
_TINY = np.finfo(float).tiny


def _small_increments(q) -> np.ndarray:
    """``abs(numpy.angle(q)) <= pi / 4``, with ``numpy.angle`` only where the answer is in doubt.

    ``|Im q| < Re q (1 - 1e-9) - tiny`` puts the angle more than ``4e-10`` below ``pi / 4`` and
    ``|Im q| > Re q (1 + 1e-9) + tiny`` (or ``Re q < 0``) above it, far beyond the rounding of
    the division and of ``arctan2``; the subtracted and added smallest normal number keeps
    subnormal ``Re q`` (and its imprecise products) out of both; NaN parts, ``Re q = +-0`` and
    infinite ``Im q`` over infinite ``Re q`` fall in between and are decided by ``numpy.angle`` itself.
    """
    qr, aq = q.real, np.abs(q.imag)
    with np.errstate(invalid="ignore", over="ignore"):
        ok = aq < qr * (1.0 - 1e-9) - _TINY
        doubt = ~(ok | (aq > qr * (1.0 + 1e-9) + _TINY))
    if doubt.any():
        ok[doubt] = np.abs(np.angle(q[doubt])) <= math.pi / 4
    return ok


def _piece_ends(bounds) -> np.ndarray:
    """Indices of the pieces' first samples, then of their last ones."""
    return np.concatenate([bounds[:-1], bounds[1:] - 1])


#: :func:`_small_steps` classifies without dividing when every ``|F|`` on the contour is within these.
STEP_RANGE = (1e-100, 1e100)


def _small_steps(v) -> tuple:
    """``(_small_increments(v[1:] / v[:-1]), in_range)``, mostly without the complex division;
    ``in_range``: every ``|v|`` lies in :data:`STEP_RANGE` (so every ``v`` is finite).

    ``w = v[1:] conj(v[:-1])`` has the argument of the ratio and, with every ``|v|`` in
    :data:`STEP_RANGE`, normal parts whose rounding (a few ulps of ``|w|``) moves its angle by
    about ``1e-15``; the ratio computed by division is as close, and neither over- nor underflows.
    So outside the ``1e-9`` band of :func:`_small_increments`, ``w``'s side of ``pi / 4`` is the
    ratio's; in the band (and wherever ``|v|`` leaves the range) the ratio is divided and classified
    by :func:`_small_increments` itself. A complex division costs several multiplications.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        a = np.abs(v)
        if not (a.min() >= STEP_RANGE[0] and a.max() <= STEP_RANGE[1]):
            with np.errstate(divide="ignore"):
                return _small_increments(v[1:] / v[:-1]), False
        w = v[1:] * np.conj(v[:-1])
        wr, aw = w.real, np.abs(w.imag)
        ok = aw < wr * (1.0 - 1e-9)
        large = aw > wr * (1.0 + 1e-9)
    if np.count_nonzero(ok) + np.count_nonzero(large) < ok.size:     # some in the band
        k = np.flatnonzero(~(ok | large))
        ok[k] = _small_increments(v[1:][k] / v[:-1][k])
    return ok, True


#: Which pass evaluates ``F`` on the contour for :func:`winding_count`: ``"auto"`` the compiled one
#: (:mod:`toolkit.stability.contour_kernel`) where it reproduces numpy's bits, else numpy; ``"numpy"``
#: always numpy. The same values and verdicts either way.
CONTOUR_PASS = "auto"


def _contour_values(plant: Plant, g, Tf: float, shift: float) -> tuple:
    """``(F, telescoped, turns, in_range)`` on the stacked contour (:func:`_stacked_contour`) at gains
    ``g``: ``F = det(I + G C)`` on every sample; per piece whether its phase increments are all at
    most ``pi/4`` (the junctions' left out) and its signed crossings of the negative real axis
    (``+1`` downwards); whether every ``|F|`` lies in :data:`STEP_RANGE`. Compiled
    (:func:`toolkit.stability.contour_kernel.contour_pass`) or in numpy (:data:`CONTOUR_PASS`), the same bits."""
    t, s, d, recip, minors, bounds, blocks, maps = _stacked_contour(plant, Tf, shift)
    if CONTOUR_PASS == "auto":
        args = _contour_args(plant, Tf, shift)
        if args is not None:
            from .contour_kernel import contour_pass
            v, classified = contour_pass(args, g, len(maps), STEP_RANGE)
            if classified is None:
                return (v, *_classified(v, bounds))
            large, turns, band = classified
            telescoped = [k == 0 for k in large]
            if band.size:
                # the increments in the 1e-9 band, decided on the quotient as _small_steps decides them
                with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                    small = _small_increments(v[band + 1] / v[band])
                for j in np.searchsorted(bounds, band[~small], side="right").tolist():
                    telescoped[j - 1] = False
            return v, telescoped, turns, True
    v = _det_from_minors(minors, _controller_rows(g, s, d, recip))
    return (v, *_classified(v, bounds))


def _classified(v, bounds) -> tuple:
    """``(telescoped, turns, in_range)`` of :func:`_contour_values` from ``F`` on the samples, in numpy."""
    ok, in_range = _small_steps(v)
    # crossings of the negative real axis (both real parts negative, the sign bits of the imaginary
    # parts differ; downwards when the second one is set): looked for among the pairs of negative
    # real parts only
    neg = v.real < 0.0
    pairs = np.flatnonzero(neg[1:] & neg[:-1])
    if pairs.size:
        lower = np.signbit(v.imag[pairs + 1])
        crossing = lower != np.signbit(v.imag[pairs])
        pairs, lower = pairs[crossing], lower[crossing]
    # which pieces telescope: their increments all small (a junction's increment left out)
    ok[bounds[1:-1] - 1] = True
    telescoped = np.logical_and.reduceat(ok, bounds[:-1]).tolist()
    m = bounds.size - 1
    turns = [0] * m
    if pairs.size:
        # crossings per piece: pairs (and the downward ones) before each piece's start and last increment
        edges = np.searchsorted(pairs, np.concatenate([bounds[:-1], bounds[1:] - 1])).tolist()
        downs = np.concatenate([[0], np.cumsum(lower)]).tolist()
        for j in range(m):
            lo, hi = edges[j], edges[m + j]
            turns[j] = 2 * (downs[hi] - downs[lo]) - (hi - lo)
    return telescoped, turns, in_range


def contour_samples(plant: Plant, derivative_filter: float = 0.0, decay: float = 0.0) -> tuple:
    """The samples of the Nyquist contour that :func:`winding_count` evaluates ``F`` on.

    Parameters
    ----------
    plant : Plant
        Square, paired plant.
    derivative_filter : float
        ``Tf`` (0: ideal derivative).
    decay : float
        0: the contour of :func:`nyquist_stable`; ``> 0``: the shifted one of :func:`nyquist_decay`.

    Returns
    -------
    tuple
        ``(s, bounds)``: the complex samples of every piece end to end and the index of each
        piece's first sample, then the total (read-only views of the cached tables).
    """
    _, s, _, _, _, bounds, _, _ = _stacked_contour(plant, float(derivative_filter), float(decay))
    return _read_only(s), _read_only(bounds)


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def contour_values(plant: Plant, gains, derivative_filter: float = 0.0, decay: float = 0.0) -> np.ndarray:
    """``F = det(I + G C)`` on :func:`contour_samples`, as the guard computes it.

    Parameters
    ----------
    plant, gains, derivative_filter, decay
        As :func:`winding_count`.

    Returns
    -------
    ndarray of complex
        From the plant's principal minors on the contour (cached) and the controller's rows; the
        compiled pass and numpy's (:data:`CONTOUR_PASS`) give the same bits.
    """
    g = np.asarray(gains, dtype=float).ravel()
    return _contour_values(plant, g, float(derivative_filter), float(decay))[0]


def winding_count(plant: Plant, gains, derivative_filter: float = 0.0, decay: float = 0.0) -> tuple:
    """The guard's Nyquist count: the closed-loop poles in ``Re s > -decay`` before rounding.

    Parameters
    ----------
    plant : Plant
        Square, paired plant.
    gains : array_like, shape (3n,)
        Finite decentralized PID gains.
    derivative_filter : float
        ``Tf`` (0: ideal derivative).
    decay : float
        0: the count of :func:`nyquist_stable`; ``> 0``: of :func:`nyquist_decay` (a rate it accepts).

    Returns
    -------
    tuple
        ``(winding, finite, unresolved)``: the unrounded count (that of :func:`nyquist_stable` or
        :func:`nyquist_decay` to rounding), whether ``F`` is finite on the axis, and the intervals
        the refinement could not resolve (nonzero: the count is unreliable).

    Notes
    -----
    The same contour, refinement and count; ``F`` on the initial samples comes from the cached
    principal minors of ``G`` (:func:`_principal_minors`), on refined samples from
    :func:`return_difference`. The initial samples of all pieces are evaluated in one pass
    (:func:`_stacked_contour`): ``F`` is elementwise, so each piece's values are the bits a pass
    over that piece alone gives, and which increments exceed the threshold is decided exactly as
    there (:func:`_small_increments`); the increments across a junction of two pieces are left out.
    That pass (:func:`_contour_values`) runs compiled where the library reproduces numpy's bits
    (:mod:`toolkit.stability.contour_kernel`). A piece with an increment above the threshold is refined
    and summed as before (:func:`_refine`).

    On a piece whose principal increments ``d_k`` are all at most ``pi/4`` their sum telescopes:
    ``d_k = theta_{k+1} - theta_k + 2 pi c_k``, ``theta = arg F`` (``numpy.angle``) and ``c_k = +1``
    (``-1``) where ``F`` crosses the negative real axis downwards (upwards) between the two samples,
    i.e. both real parts are negative and the sign bits of the imaginary parts (the side
    ``numpy.angle`` puts ``+-0`` on) differ. So the sum is ``theta_last - theta_first + 2 pi C``
    without an ``arctan2`` per sample: the same number up to rounding, and the count, an integer
    up to rounding on a contour whose increments are all resolved, rounds the same.
    """
    g = np.asarray(gains, dtype=float).ravel()
    Tf, shift = float(derivative_filter), float(decay)
    t, s, d, recip, minors, bounds, blocks, maps = _stacked_contour(plant, Tf, shift)
    # The telescoped pieces are counted on every sample: the samples a skipped block leaves out
    # (_needed_samples) lie in the disk |F - 1| <= sin(pi/8), so their increments are small and they
    # cross no negative real axis, and the block's first and last samples, which are kept, are the
    # pieces' ends: which pieces telescope and their phase changes are the same bits as on the needed
    # samples alone, without gathering them. A refined piece gathers its needed samples.
    v, telescoped, turns, in_range = _contour_values(plant, g, Tf, shift)
    ends = np.angle(v[_piece_ends(bounds)]).reshape(2, -1)
    keep = None
    pieces = []
    for j, (to_s, a, b) in enumerate(zip(maps, bounds[:-1].tolist(), bounds[1:].tolist())):
        if telescoped[j]:
            pieces.append((float(ends[1, j] - ends[0, j] + 2 * math.pi * turns[j]), v[a:b], 0))
        else:
            def F(tt, to_s=to_s):
                return return_difference(plant, g, to_s(tt), Tf)
            if keep is None:
                keep = _needed_samples(blocks, g)
                if keep is None:
                    keep = np.arange(v.size)
            idx = keep[np.searchsorted(keep, a):np.searchsorted(keep, b)]
            tp, vp = t[idx], v[idx]
            with np.errstate(divide="ignore", invalid="ignore"):
                inc = np.angle(vp[1:] / vp[:-1])
            change, _, vp, unresolved = _refine(F, tp, vp, inc)
            pieces.append((change, vp, unresolved))
    # F finite on the first piece's samples: every |F| within STEP_RANGE says so for a telescoped one
    finite = True if (in_range and telescoped[0]) else bool(np.all(np.isfinite(pieces[0][1])))
    unresolved = sum(p[2] for p in pieces)
    if shift:
        phi, dtop, dright = (p[0] for p in pieces)
        P = int(np.count_nonzero(g.reshape(-1, 3)[:, 1]))
        winding = P - (2 * phi + 2 * dtop + 2 * dright) / (2 * math.pi)
        return float(winding), finite, unresolved
    phi, d0, dtop, dright = (p[0] for p in pieces)
    winding = -(2 * phi + d0 + 2 * dtop + 2 * dright) / (2 * math.pi)
    return float(winding), finite, unresolved
