"""Closed-loop stability of the decentralized PID loop: sampled and continuous time.

Two independent tests of the same question, "is the closed loop stable at
these gains?":

* :func:`sampled_spectral_radius` -- the sampled loop of
  :mod:`toolkit.loop.graph` is linear in its state. Its one-step map (one
  step of :class:`~toolkit.loop.graph.SampledLoop` with ``block=1``,
  followed by the shift of the input history) is differentiated by CasADi
  and the largest ``|eigenvalue|`` of that Jacobian is the spectral radius.
  The sampled loop is stable iff it is ``< 1``.
* :func:`nyquist_stable` -- the continuous loop with exact delays, by the
  argument principle applied to ``F(s) = det(I + G(s) C(s))`` (see
  :func:`nyquist_stable` for the contour and the count).

:func:`closed_loop_stable` runs both on a :class:`~toolkit.Problem` and says
whether they agree.

:func:`is_stable` is the guard's verdict: the Nyquist one, reached in the cheapest
order (a real right-half-plane pole from opposite signs of ``F`` at the two ends of the
real-axis screen; the neutral operator without the roots of its polynomial, cached on the
derivative gains; then the count on the contour, skipping samples where ``|F - 1|`` is
provably small; a sign change anywhere on the real axis where the count is unresolved). Which step decided
each verdict, and its time, is counted by :func:`verdict_log`.

Conventions: ``gains = (Kp1, Ki1, Kd1, Kp2, ...)``, loop ``i`` drives input
``i`` of the (paired, square) plant from output ``i``;
``C(s) = diag(Kp_i + Ki_i/s + Kd_i s/(Tf s + 1))`` (``Tf = 0``: ideal
derivative); negative feedback ``u = C (r - y)``.
"""

from __future__ import annotations

import contextlib
import contextvars
import itertools
import math
import threading
import time
from collections import OrderedDict
from fractions import Fraction
from functools import reduce

import casadi as ca
import numpy as np

from .graph import SampledLoop
from ..plants.model import Plant

__all__ = ["sampled_closed_loop_matrix", "sampled_spectral_radius", "nyquist_stable",
           "closed_loop_stable", "neutral_check", "return_difference", "plant_response",
           "controller_response", "frequency_grid", "time_scales", "dynamic_time_scale", "default_w_max",
           "one_step_function",
           "DENSE_LIMIT", "STABILITY_TOL", "is_stable", "nyquist_decay", "neutral_stable", "neutral_verdict",
           "zeros_inside_circle", "real_axis_root", "real_axis_ends_differ", "verdict_log", "VerdictLog",
           "WINDING_PASSES", "prepare",
           "REAL_AXIS_POINTS"]

#: Closed-loop matrices up to this size go to ``numpy.linalg.eigvals``; larger ones to
#: ``scipy.sparse.linalg.eigs`` (largest magnitude).
DENSE_LIMIT = 4000
#: The sampled loop counts as stable when its spectral radius is ``< 1 - STABILITY_TOL``.
STABILITY_TOL = 1e-10


#: Plants whose gain-independent values are kept (:func:`_memo`, and the caches keyed on plants): more
#: than the models a robust problem asks in turn (the robust study's 33).
MEMO_PLANTS = 256
_BY_ID: dict = {}
_TOKENS = itertools.count()


def _memo(plant) -> dict:
    """A dict kept per plant *object* (looked up by identity) for the gain-independent values the
    verdict reads on every call: a :class:`~toolkit.Plant` is a frozen dataclass whose hash walks
    all its elements, several times per verdict through the caches keyed on it. Its ``"token"`` is
    unique to the object for the life of the process (it stands for the plant in cache keys)."""
    hit = _BY_ID.get(id(plant))
    if hit is None or hit[0] is not plant:
        if len(_BY_ID) > MEMO_PLANTS:
            _BY_ID.clear()
        hit = (plant, {"token": next(_TOKENS)})
        _BY_ID[id(plant)] = hit
    return hit[1]


def _keep(cache: dict, key, value, limit: int):
    """Put ``value`` in one of this module's caches, emptied first when it holds more than ``limit``
    entries (the verdicts ask for the values of a few plants at a time); returns ``value``."""
    if len(cache) > limit:
        cache.clear()
    cache[key] = value
    return value


# ====================================================================== sampled loop
def _loop_of(problem_or_loop) -> SampledLoop:
    """The one-step (``block=1``) copy of a Problem's or a SampledLoop's loop."""
    loop = problem_or_loop if isinstance(problem_or_loop, SampledLoop) else problem_or_loop.loop
    return SampledLoop(loop.plant, loop.h, loop.horizon, loop.derivative_filter, block=1)


_ONE_STEP_CACHE: dict = {}


def one_step_function(loop: SampledLoop) -> ca.Function:
    """SX function ``(z, gains, r, w) -> z_next`` of one sampled step, ``z = [s; hist]``.

    ``loop`` must have ``block=1`` (``loop.L == 1``). ``s`` is the full block
    state of :attr:`SampledLoop.state_layout` (cost accumulators included),
    ``hist`` the input history of :attr:`SampledLoop.hist_layout`; the new
    history is the old one shifted by one step with the new ``u+-`` appended,
    exactly as :meth:`SampledLoop._chain` does between blocks.
    """
    if loop.L != 1:
        raise ValueError(f"one_step_function needs a block=1 loop, got L={loop.L}")
    blk = loop.block_function()
    ns, nh = loop.n_state, loop.n_hist
    z = ca.SX.sym("z", ns + nh)
    g = ca.SX.sym("gains", 3 * loop.n)
    r = ca.SX.sym("r", loop.n)
    w = ca.SX.sym("w", 5)
    s, hist = z[:ns], z[ns:]
    s_next, u_new = blk(s, hist, g, r, w)
    segs = [s_next]
    for m, (_, sl) in enumerate(loop.hist_layout.items()):
        segs.append(ca.vertcat(hist[sl.start + 1:sl.stop], u_new[m]))
    return ca.Function("one_step", [z, g, r, w], [ca.vertcat(*segs)], ["z", "gains", "r", "w"], ["z_next"])


def _jacobian_function(loop: SampledLoop) -> ca.Function:
    key = (loop.plant, loop.h, loop.derivative_filter)
    f = _ONE_STEP_CACHE.get(key)
    if f is None:
        F = one_step_function(loop)
        z = ca.SX.sym("z", F.size1_in(0))
        g = ca.SX.sym("gains", F.size1_in(1))
        zn = F(z, g, ca.DM.zeros(loop.n), ca.DM([0, 0, 0, 0, 1]))
        f = ca.Function("one_step_jac", [g], [ca.jacobian(zn, z)])
        _keep(_ONE_STEP_CACHE, key, f, 32)
    return f


def _dynamic_indices(loop: SampledLoop, gains) -> np.ndarray:
    """Indices of ``z`` that are closed-loop dynamics.

    Left out: the cost accumulators ``itse``/``isco`` (outputs, not
    dynamics); ``xi`` when ``Tf = 0`` (never updated: an exact eigenvalue 1);
    ``I_i`` of a loop with ``Ki_i = 0`` (an integrator the controller never
    reads: unobservable, eigenvalue exactly 1).
    """
    lay = loop.state_layout
    drop = set()
    for key in ("itse", "isco"):
        drop.update(range(lay[key].start, lay[key].stop))
    if loop.derivative_filter == 0.0:
        drop.update(range(lay["xi"].start, lay["xi"].stop))
    g = np.asarray(gains, dtype=float)
    for i in range(loop.n):
        if g[3 * i + 1] == 0.0:
            drop.add(lay["I"].start + i)
    return np.array([k for k in range(loop.n_state + loop.n_hist) if k not in drop], dtype=int)


def sampled_closed_loop_matrix(problem_or_loop, gains):
    """Transition matrix ``A`` of the sampled closed loop, ``z[k+1] = A z[k] + b r``.

    Parameters
    ----------
    problem_or_loop : Problem or SampledLoop
        The loop (plant, step, derivative filter) to linearize; its block
        length does not matter (the one-step map is rebuilt with ``block=1``).
    gains : array_like, shape (3n,)

    Returns
    -------
    A : scipy.sparse.csc_matrix
        Over the dynamic part of ``z = [s; hist]`` (see :func:`_dynamic_indices`):
        element states, ``I``, ``eprev``, ``xi`` (filtered derivative only) and
        the delay-line history ``u+-``.
    index : ndarray of int
        Positions of those rows/columns in ``z``.
    """
    loop = _loop_of(problem_or_loop)
    g = np.asarray(gains, dtype=float).ravel()
    if g.size != 3 * loop.n:
        raise ValueError(f"expected {3 * loop.n} gains, got {g.size}")
    J = _jacobian_function(loop)(g).sparse().tocsc()
    idx = _dynamic_indices(loop, g)
    return J[idx][:, idx], idx


def sampled_spectral_radius(problem_or_loop, gains) -> float:
    """Spectral radius of the sampled closed loop's one-step map.

    Parameters
    ----------
    problem_or_loop : Problem or SampledLoop
        The plant, step ``h`` and derivative filter.
    gains : array_like, shape (3n,)
        Decentralized PID gains.

    Returns
    -------
    float
        The largest eigenvalue magnitude; ``< 1 - STABILITY_TOL`` means stable;
        ``inf`` for non-finite gains.

    Notes
    -----
    The loop (same plant, step ``h`` and derivative filter as the problem) is
    linear in ``z = [element states, I, eprev, (xi), input history u+-]``; its
    one-step Jacobian (CasADi, exact) is the transition matrix. Its size is a
    few hundred for the paper's plants at their default steps (WB 412, VL 442,
    WW 213, OR 132; the 3 x 3 OLMR 814), so the eigenvalues are computed densely
    (``numpy.linalg.eigvals``, LAPACK ``geev`` with balancing); above
    :data:`DENSE_LIMIT` the largest-magnitude eigenvalue comes from
    ``scipy.sparse.linalg.eigs``.

    The sampled loop is stable iff the value is ``< 1`` (we use
    ``< 1 - STABILITY_TOL``). The integrators put slow closed-loop modes just
    inside the unit circle (``exp(-h/T_slow)``), never on it, when the loop is
    stable. The history shift is nilpotent, so its long Jordan chains make
    ``geev`` return a ring of spurious eigenvalues of radius about
    ``eps**(1/H)`` (~0.8): harmless here, but the radius is meaningful only
    above that ring.
    Returns ``inf`` for non-finite gains.
    """
    g = np.asarray(gains, dtype=float).ravel()
    if not np.all(np.isfinite(g)):
        return math.inf
    A, _ = sampled_closed_loop_matrix(problem_or_loop, g)
    if A.shape[0] == 0:
        return 0.0
    if A.shape[0] <= DENSE_LIMIT:
        ev = np.linalg.eigvals(A.toarray())
    else:
        from scipy.sparse.linalg import eigs
        ev = eigs(A, k=6, which="LM", return_eigenvectors=False, maxiter=20000, tol=1e-12)
    return float(np.max(np.abs(ev)))


# ====================================================================== frequency domain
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


def _delay_rate(plant: Plant) -> float:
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
    theta = _delay_rate(plant)
    if theta > 0 and w_max > 1.0 / theta:
        dw = math.pi / (per_radian * theta)
        grids.append(np.arange(1.0 / theta, w_max, dw))
    return np.unique(np.concatenate(grids))


_ELEMENT_GROUPS_CACHE: dict = {}


def _element_groups(plant: Plant) -> list:
    """The plant's nonzero elements grouped by the lengths of their numerator and denominator:
    ``(rows, cols, gain, delay, num, den)`` per group, one row of ``num`` / ``den`` per element
    (cached per plant)."""
    out = _ELEMENT_GROUPS_CACHE.get(plant)
    if out is None:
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
        _keep(_ELEMENT_GROUPS_CACHE, plant, out, MEMO_PLANTS)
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


_HF_CACHE: dict = {}


def _high_frequency_structure(plant: Plant) -> tuple:
    """Per row ``i`` of ``plant``: ``(j, relative degree, gain, num[0], den[0], delay)`` of its nonzero
    elements, as plain numbers (cached per plant) for :func:`_high_frequency_terms`."""
    memo = _memo(plant)
    out = memo.get("hf")
    if out is not None:
        return out
    out = _HF_CACHE.get(plant)
    if out is None:
        n = plant.shape[0]
        out = tuple(tuple((j, len(el.den) - len(el.num), el.gain, el.num[0], el.den[0], el.delay)
                          for j in range(n) for el in (plant[i, j],) if not el.is_zero) for i in range(n))
        _keep(_HF_CACHE, plant, out, MEMO_PLANTS)
    memo["hf"] = out
    return out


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


_EXPONENTS_CACHE: dict = {}


def _neutral_exponents(A, Th):
    """``(h0, P, degree)`` of :func:`_neutral_polynomial` without its coefficients: the common base
    of the delays of the nonzero ``a_ij``, the exponents ``theta_ij / h0`` and the degree of ``P``
    (``(None, None, None)`` for incommensurate delays). They depend on the delays and on which
    ``a_ij`` are nonzero only, so they are cached on those (the guard asks once per gain vector)."""
    nz = A != 0.0
    key = (Th.tobytes(), nz.tobytes(), Th.shape)
    hit = _EXPONENTS_CACHE.get(key)
    if hit is None:
        h0 = _common_base(Th[nz].tolist())
        n = A.shape[0]
        if h0 is None:
            hit = (None, None, None)
        else:
            P = np.rint(np.where(nz, Th / h0, 0)).astype(int)
            hit = (h0, P, int(sum(P[i][nz[i]].max() if nz[i].any() else 0 for i in range(n))))
        _keep(_EXPONENTS_CACHE, key, hit, 256)
    return hit


_POWERS_CACHE: dict = {}


def _neutral_coefficients(A, P, deg):
    """Ascending coefficients of ``P(z) = det(I + A(z))`` of degree ``deg`` (exponents ``P``), by FFT
    of its values on the unit circle; coefficients below ``1e-13`` of the largest are set to 0."""
    nz = A != 0.0
    n = A.shape[0]
    N = deg + 1
    key = (P.tobytes(), P.shape, N)
    zP = _POWERS_CACHE.get(key)
    if zP is None:
        # z_k ** P_ij on the N-th roots of unity: gain-independent (the exponents are), cached
        z = np.exp(2j * math.pi * np.arange(N) / N)
        zP = z[:, None, None] ** P[None]
        _keep(_POWERS_CACHE, key, zP, 64)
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
_SEGMENT_CACHE: dict = {}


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
    key = (d, float(radius))
    V = _SEGMENT_CACHE.get(key)
    if V is None:
        m = REAL_SEGMENT_POINTS
        z = float(radius) * np.cos(math.pi * (np.arange(m) + 0.5) / m)
        with np.errstate(under="ignore", over="ignore"):
            V = np.power(z[:, None], np.arange(d + 1, dtype=float)[None, :])
        _keep(_SEGMENT_CACHE, key, V, 16)
    with np.errstate(over="ignore", invalid="ignore"):
        vals = V @ c
        bound = (np.abs(V) @ np.abs(c)) * (8 * (d + 2) * np.finfo(float).eps)
    positive = vals[np.abs(vals) > bound] > 0.0
    return bool(np.any(positive[1:] != positive[:-1]))


_DET_SEGMENT_CACHE: dict = {}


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
    key = (P.tobytes(), P.shape, float(radius))
    Z = _DET_SEGMENT_CACHE.get(key)
    if Z is None:
        m = REAL_SEGMENT_POINTS
        z = float(radius) * np.cos(math.pi * (np.arange(m) + 0.5) / m)
        with np.errstate(under="ignore", over="ignore"):
            Z = (z[:, None, None] ** P[None].astype(float),
                 float(radius) ** P.astype(float))
        _keep(_DET_SEGMENT_CACHE, key, Z, 64)
    powers, rP = Z
    absA = np.abs(A)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        vals = _det_identity_plus(A[None] * powers)
        S = float(np.prod(1.0 + np.sum(absA * rP, axis=1)))
        threshold = 1e-10 * (degree + 2) * float(radius) ** degree * S
    if not math.isfinite(threshold):
        return False
    return bool(np.any(vals > threshold) and np.any(vals < -threshold))


_NEUTRAL_CACHE: dict = {}


def _neutral_verdict(plant, A, Th, improper, max_degree, decay):
    """``(stable, how, details)`` of the neutral chains against ``Re s < -decay`` (see :func:`neutral_stable`)."""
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
    key = (_memo(plant)["token"], float(derivative_filter), A.tobytes(), bool(improper), float(decay),
           int(max_degree))
    hit = _NEUTRAL_CACHE.get(key)
    if hit is None:
        stable, how, _ = _neutral_verdict(plant, A, Th, improper, max_degree, float(decay))
        hit = (bool(stable), how)
        _keep(_NEUTRAL_CACHE, key, hit, 4096)
    return hit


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


_CONTOUR_CACHE: dict = {}


def _contour(plant: Plant, w_min, w_max, shift: float = 0.0, keep: bool = True) -> list:
    """The pieces of the Nyquist contour (see :func:`nyquist_stable`), with ``G`` on them.

    Each piece is ``(name, t -> s, t0, G(s(t0)))``: the positive imaginary
    axis ``s = j w`` on :func:`frequency_grid`, the half circle ``eps e^{j t}``,
    the top edge ``t + j R`` and the right edge ``R + j (R - t)``; with
    ``shift > 0`` (:func:`nyquist_decay`) the line ``-shift + j w``, the top
    edge from ``-shift`` and the right edge. The plant's
    response there does not depend on the gains, so it is computed once per
    plant and grid (cached; ``keep=False`` computes it without keeping it, for a caller that keeps
    what it derives) and only ``C(s)`` is evaluated per verdict.
    """
    key = (plant, w_min, w_max, shift)
    out = _CONTOUR_CACHE.get(key)
    if out is not None:
        return out
    pieces = _contour_pieces(plant, w_min, w_max, shift)
    out = [(name, to_s, t0, plant_response(plant, to_s(t0))) for name, to_s, t0 in pieces]
    if keep:
        _keep(_CONTOUR_CACHE, key, out, 16)
    return out


def _contour_pieces(plant: Plant, w_min, w_max, shift: float = 0.0) -> list:
    """The pieces of :func:`_contour` without ``G``: ``(name, t -> s, t0)`` each."""
    if shift:
        # the shifted contour of nyquist_decay: no indentation (s = 0 lies inside)
        w = np.concatenate([[0.0], frequency_grid(plant, w_min, w_max)])
        R = float(w[-1])
        pieces = [("line", lambda t, a=shift: -a + 1j * t, w),
                  ("top", lambda t, R=R: t + 1j * R,
                   np.concatenate([np.linspace(-shift, 0.0, 50)[:-1], [0.0], np.geomspace(w[1], R, 1500)]))]
    else:
        w = frequency_grid(plant, w_min, w_max)
        eps, R = float(w[0]), float(w[-1])
        pieces = [("axis", lambda t: 1j * t, w),
                  ("half circle", lambda t, eps=eps: eps * np.exp(1j * t),
                   np.linspace(-math.pi / 2, math.pi / 2, 721)),
                  ("top", lambda t, R=R: t + 1j * R, np.concatenate([[0.0], np.geomspace(eps, R, 1500)]))]
    pieces.append(("right", lambda t, R=R: R + 1j * (R - t), np.linspace(0.0, R, 2001)))
    return pieces


def _as_plant(p):
    from ..plants.registry import load_plant
    return load_plant(p)


# ====================================================================== both
def closed_loop_stable(problem, gains) -> dict:
    """Both stability tests on a :class:`~toolkit.Problem` (its paired plant, step and filter).

    Returns ``{"stable", "spectral_radius", "sampled_stable", "nyquist", "agree"}``:
    ``stable`` is the continuous-time (Nyquist) verdict, ``sampled_stable``
    is ``spectral_radius < 1 - STABILITY_TOL``, ``agree`` whether the two match.
    """
    g = problem.check_gains(gains) if hasattr(problem, "check_gains") else np.asarray(gains, float)
    loop = problem.loop if hasattr(problem, "loop") else problem
    rho = sampled_spectral_radius(loop, g)
    nyq = nyquist_stable(loop.plant, g, loop.derivative_filter)
    sampled = bool(rho < 1.0 - STABILITY_TOL)
    return {"stable": nyq["stable"], "spectral_radius": rho, "sampled_stable": sampled,
            "nyquist": nyq, "agree": sampled == nyq["stable"]}


def is_stable(problem_or_loop, gains, decay: float = 0.0) -> bool:
    """Fast verdict: is the closed loop stable at ``gains``?

    Parameters
    ----------
    problem_or_loop : Problem, RobustProblem or SampledLoop
        The plant, step and derivative filter; for a :class:`~toolkit.loop.robust_problem.RobustProblem`,
        every model of its set (:meth:`~toolkit.loop.robust_problem.RobustProblem.stable_on_all`).
    gains : array_like, shape (3n,)
        Decentralized PID gains ``(Kp1, Ki1, Kd1, ...)``.
    decay : float
        0: plain asymptotic stability. ``> 0`` (1 / plant time unit): every mode
        must decay at least as fast as ``exp(-decay t)``.

    Returns
    -------
    bool

    Notes
    -----
    With ``decay > 0`` (1 / plant time unit): do all its modes decay at least as fast
    as ``exp(-decay t)`` (:func:`nyquist_decay`; the fallback is the sampled spectral
    radius against ``exp(-decay h)``)?

    The verdict of :func:`nyquist_stable` (:func:`nyquist_decay`), exact delays, reached
    in the cheapest order, each step exact: a sign change of the real function
    ``F(sigma) = det(I + G C)(sigma)`` on the positive real axis is a real closed-loop pole in
    the right half plane, looked for first between the two ends of the screen's samples
    (:func:`real_axis_ends_differ`, a few dozen float operations); the neutral operator
    (:func:`neutral_stable`, cached on the high-frequency controller gains) must be stable;
    then the Nyquist count; where its phase is unresolved, the sign change on all the screen's
    samples (:func:`real_axis_root`: a real zero, which a resolved count counts too). It falls
    back to the sampled spectral radius (:func:`sampled_spectral_radius`, much slower) when the
    Nyquist phase could not be resolved on some frequency interval.
    The two agree on the paper's gain sets and on the Kp-scaling stability boundary to
    about 1e-4 (``tests/loop/test_stability.py``). Non-finite gains are unstable. Which
    step decided, and its time, go to every active :func:`verdict_log`.
    """
    on_all = getattr(problem_or_loop, "stable_on_all", None)
    if on_all is not None:  # a RobustProblem: stable on every model of its set
        return bool(on_all(gains, decay))  # each model's verdict is logged by its own call
    t0 = time.perf_counter()
    stable, how = _verdict(problem_or_loop, gains, float(decay))
    dt = time.perf_counter() - t0
    logs = _VERDICT_LOGS.get()
    call = None
    if any(log.calls is not None for log in logs):
        loop = problem_or_loop.loop if hasattr(problem_or_loop, "loop") else problem_or_loop
        call = (loop, np.array(gains, dtype=float).ravel(), float(decay))
    for log in logs:
        log.add(how, stable, dt, call)
    return stable


def _verdict(problem_or_loop, gains, decay: float) -> tuple[bool, str]:
    loop = problem_or_loop.loop if hasattr(problem_or_loop, "loop") else problem_or_loop
    g = np.asarray(gains, dtype=float).ravel()
    if not np.all(np.isfinite(g)):
        return False, "nonfinite"
    plant, Tf = loop.plant, float(loop.derivative_filter)
    # the two ends of the real-axis screen first: a few dozen float operations that decide most
    # grossly unstable gains, before the neutral test and the full screen
    if real_axis_ends_differ(plant, g, Tf):
        return False, "screen"
    if not neutral_stable(plant, g, Tf, decay):
        return False, "neutral"
    if decay:
        try:
            _nyquist_decay_plant_check(plant, decay, Tf)
        except ValueError:
            if real_axis_root(plant, g, Tf):            # as when the screen came first
                return False, "screen"
            raise
    # The sign change on all the screen's samples decides about 1 in 100 of the gains that get this
    # far and costs a sixth of a count: it comes after a resolved count (which counts the real
    # zero it would find, so says unstable too) and before the fallback.
    winding, finite, unresolved = _winding(plant, g, Tf, decay)
    if unresolved == 0 and math.isfinite(winding):
        return bool(int(round(winding)) == 0 and finite), "nyquist"
    if real_axis_root(plant, g, Tf):
        return False, "screen"
    if decay:
        return bool(sampled_spectral_radius(loop, g) < math.exp(-decay * loop.h)), "fallback"
    return bool(sampled_spectral_radius(loop, g) < 1.0 - STABILITY_TOL), "fallback"


_MINORS_CACHE: dict = {}


def _principal_minors(plant: Plant, w_min, w_max, shift: float, Tf: float = 0.0, contour=None) -> list:
    """Per contour piece (:func:`_contour`): ``(minors, s, d)`` with ``minors[k - 1] = det(G_SS)``
    for every nonempty subset ``S`` of the loops (bit ``i`` of ``k`` set: loop ``i`` in ``S``),
    shape ``(2**n - 1, len(t0))``, the piece's ``s`` and ``d = Tf s + 1``; gain-independent,
    cached with the contour. One contiguous row per minor: the verdict's sums run along rows. Given
    ``contour`` (:func:`_contour` of the same arguments), computed from it and not kept."""
    key = (plant, w_min, w_max, shift, float(Tf))
    out = None if contour is not None else _MINORS_CACHE.get(key)
    if out is None:
        n = plant.shape[0]
        out = []
        for _, to_s, t0, G0 in (contour if contour is not None else _contour(plant, w_min, w_max, shift)):
            m = np.empty((2 ** n - 1, t0.size), dtype=complex)
            for mask in range(1, 2 ** n):
                idx = np.array([i for i in range(n) if mask >> i & 1])
                if idx.size == 1:
                    m[mask - 1] = G0[:, idx[0], idx[0]]
                    continue
                sub = G0[:, idx[:, None], idx]      # one gather (G_SS per sample), not two copies
                with np.errstate(invalid="ignore", over="ignore"):
                    m[mask - 1] = np.linalg.det(sub)
            sv = np.atleast_1d(np.asarray(to_s(t0), dtype=complex))
            # With Tf = 0, d = 1 + 0j and numpy's x / d (Smith's rule: (x.re + x.im * 0) * 1, ...)
            # returns x itself, signed zeros included, whenever x = Kd s has Kd != 0 and no
            # sample has a real part of -0 (the contour's never do): d = None then skips it.
            plain = Tf == 0.0 and not np.any((sv.real == 0.0) & np.signbit(sv.real))
            out.append((m, sv, None if plain else float(Tf) * sv + 1.0))
        if contour is None:
            _keep(_MINORS_CACHE, key, out, 16)
    return out


#: Samples per block of a contour piece for :func:`_needed_samples`.
CONTOUR_BLOCK = 32
#: A block is skipped when ``|F - 1|`` is provably at most this on it: ``sin(pi/8)`` makes every
#: phase increment between two of its samples at most ``pi/4``, the refinement threshold.
_SKIP_BOUND = 0.38


#: Bytes of stacked contours (:func:`_stacked_contour`) kept in memory, least recently used dropped first:
#: a robust problem asks for the verdicts of tens of model plants in turn (33 in the robust study), each
#: with tables of its own (about 1 MB on the paper's plants, 25 MB on TY).
STACK_CACHE_BYTES = 256 * 2 ** 20
#: ``(plant token, Tf, shift) -> [stack, bytes, contour-pass arguments or False before they are asked]``.
_STACK_CACHE: OrderedDict = OrderedDict()
_STACK_LOCK = threading.Lock()


def _stacked_contour(plant: Plant, Tf: float, shift: float) -> tuple:
    """The contour's pieces (:func:`_contour`, :func:`_principal_minors`) end to end, for one pass
    of the verdict over all of them: ``(t, s, d, recip, minors, bounds, blocks, to_s)`` (gain-independent,
    cached; ``to_s`` the pieces' maps ``t -> s``).

    ``t``, ``s`` and ``minors`` are the pieces' samples, ``s`` and minors concatenated; ``d`` is
    ``Tf s + 1`` on every sample, or None when every piece may skip the division by it
    (:func:`_principal_minors`: with ``Tf = 0`` dividing by ``0 s + 1`` returns the same bits there
    as not dividing); ``recip`` the :func:`_reciprocal_parts` of ``s``; ``bounds`` the pieces' first
    sample indices and the total. ``blocks`` cuts each piece in blocks of :data:`CONTOUR_BLOCK`
    samples: ``(gsum, smin, q, size, interior)``, ``gsum[i, b]`` the sum over ``j`` of the largest
    ``|g_ij|`` on block ``b``, ``smin[b]`` the smallest ``|s|`` and ``q[b]`` the largest
    ``|s / (Tf s + 1)|`` there, ``size[b]`` its sample count and ``interior`` whether a sample is
    neither the first nor the last of its block (a skipped block keeps those two).
    """
    return _stack_entry(plant, Tf, shift)[0]


def _stack_entry(plant: Plant, Tf: float, shift: float) -> list:
    """The entry of :data:`_STACK_CACHE` for the stacked contour of ``plant`` (built on a miss)."""
    key = (_memo(plant)["token"], float(Tf), shift)
    with _STACK_LOCK:
        entry = _STACK_CACHE.get(key)
        if entry is not None:
            _STACK_CACHE.move_to_end(key)
            return entry
    out = _build_stack(plant, float(Tf), shift)
    nbytes = sum(x.nbytes for x in (*out[:2], *out[3][:5], out[4], out[5], *out[6]))
    nbytes += 0 if out[2] is None else out[2].nbytes
    entry = [out, nbytes, False]
    with _STACK_LOCK:
        _STACK_CACHE[key] = entry
        total = sum(e[1] for e in _STACK_CACHE.values())
        while total > STACK_CACHE_BYTES and len(_STACK_CACHE) > 1:
            total -= _STACK_CACHE.popitem(last=False)[1][1]
    return entry


def _build_stack(plant: Plant, Tf: float, shift: float) -> tuple:
    """:func:`_stacked_contour` built: its tables from the disk where stored, else computed."""
    pieces = _contour_pieces(plant, None, None, shift)
    stored = _stored_tables(plant, shift, pieces)
    if stored is None:
        t_build = time.perf_counter()
        # the plant's response and its principal minors on the contour: the costly part, stored; not
        # kept beside the stack (a robust set's many plants would keep twice their memory)
        contour = _contour(plant, None, None, shift, keep=False)
        minors = np.concatenate([m for m, _, _ in _principal_minors(plant, None, None, shift, Tf, contour)],
                                axis=1)
        gsum = []
        for _, _, t0, G0 in contour:
            start = np.arange(0, t0.size, CONTOUR_BLOCK)
            with np.errstate(invalid="ignore", over="ignore"):
                absG = np.abs(G0)
                gmax = np.maximum.reduceat(np.where(np.isfinite(absG), absG, np.inf), start, axis=0)
                gsum.append(np.sum(gmax, axis=2))
        gsum = np.ascontiguousarray(np.concatenate(gsum).T)
        if time.perf_counter() - t_build >= STORE_SECONDS:
            _store_tables(plant, shift, pieces, minors, gsum)
    else:
        minors, gsum = stored
    return _assemble_stack(pieces, minors, gsum, float(Tf))


def _assemble_stack(pieces, minors, gsum, Tf: float) -> tuple:
    """:func:`_stacked_contour` from the contour's pieces (:func:`_contour_pieces`), the minors
    end to end and the blocks' ``gsum``: the rest is cheap arithmetic on the samples, the same
    operations as :func:`_principal_minors` (``s``, ``d``) and as the blocks were first computed."""
    svs, plain = [], True
    for _, to_s, t0 in pieces:
        sv = np.atleast_1d(np.asarray(to_s(t0), dtype=complex))
        plain = plain and Tf == 0.0 and not np.any((sv.real == 0.0) & np.signbit(sv.real))
        svs.append(sv)
    sizes = [sv.size for sv in svs]
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    s = np.concatenate(svs)
    d = None if plain else float(Tf) * s + 1.0
    smin, q, size, interior = [], [], [], []
    for sv in svs:
        start = np.arange(0, sv.size, CONTOUR_BLOCK)
        with np.errstate(invalid="ignore", over="ignore"):
            smin.append(np.minimum.reduceat(np.abs(sv), start))
            q.append(np.maximum.reduceat(np.abs(sv / (Tf * sv + 1.0)), start))
        size.append(np.diff(np.append(start, sv.size)))
        local = np.repeat(np.arange(start.size), size[-1])
        pos = np.arange(sv.size) - start[local]
        interior.append((pos >= 1) & (pos <= size[-1][local] - 2))
    blocks = (gsum, np.concatenate(smin), np.concatenate(q), np.concatenate(size), np.concatenate(interior))
    return (np.concatenate([t0 for _, _, t0 in pieces]), s, d, _reciprocal_parts(s), minors, bounds, blocks,
            [to_s for _, to_s, _ in pieces])


#: The contour's tables are stored on disk (:mod:`toolkit.loop.table_store`) only where computing them
#: took at least this long (the larger catalogue plants): loading a file costs a few milliseconds, and a
#: robust study's many model plants, each with tables of its own, would fill the cache for nothing.
STORE_SECONDS = 0.05


def prepare(problem_or_loop, decay: float = 0.0) -> float:
    """Build what the guard's verdicts on ``problem_or_loop`` share, before the first one asks: the
    contour's tables (:func:`_stacked_contour`, from the disk where stored), the compiled contour
    pass (:mod:`toolkit.loop.contour_kernel`, compiled once per machine) and the real-axis screen's
    samples; for a :class:`~toolkit.loop.robust_problem.RobustProblem`, of every model it asks.

    Parameters
    ----------
    problem_or_loop : Problem, RobustProblem or SampledLoop
    decay : float
        The verdicts' decay rate (:func:`is_stable`); a rate the plant's poles refuse
        (:func:`nyquist_decay`) prepares nothing.

    Returns
    -------
    float
        Seconds spent (a :class:`~toolkit.StableCost` records them as its ``setup_seconds``).
    """
    t0 = time.perf_counter()
    loops = getattr(problem_or_loop, "_stability_loops", None)
    if loops is None:
        loops = [problem_or_loop.loop if hasattr(problem_or_loop, "loop") else problem_or_loop]
    for loop in loops:
        plant, Tf = loop.plant, float(loop.derivative_filter)
        _real_axis_ends(plant, Tf)
        if decay:
            try:
                _nyquist_decay_plant_check(plant, float(decay), Tf)
            except ValueError:
                continue
        _stacked_contour(plant, Tf, float(decay))
        if CONTOUR_PASS == "auto":
            _contour_args(plant, Tf, float(decay))
    return time.perf_counter() - t0


def _tables_key(plant: Plant, shift: float) -> str:
    """The tables' key: the plant and the contour's shift (the minors and ``gsum`` do not depend on ``Tf``)."""
    from .table_store import table_key
    return table_key("contour minors", plant, shift, source=__file__)


def _grid_digest(pieces) -> np.ndarray:
    """A digest of the pieces' samples (their bytes): stored tables must be of the same grid."""
    import hashlib
    h = hashlib.sha256()
    for _, _, t0 in pieces:
        h.update(np.ascontiguousarray(t0, dtype=float).tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8)


def _stored_tables(plant: Plant, shift: float, pieces) -> tuple | None:
    """``(minors, gsum)`` of :func:`_stacked_contour` from the disk (:mod:`toolkit.loop.table_store`),
    or None (absent, unreadable, or of another grid)."""
    from .table_store import load_tables
    z = load_tables(_tables_key(plant, shift))
    if z is None or not {"minors", "gsum", "grid"} <= set(z):
        return None
    n = plant.shape[0]
    total = sum(t0.size for _, _, t0 in pieces)
    blocks = sum(-(-t0.size // CONTOUR_BLOCK) for _, _, t0 in pieces)
    if (z["minors"].shape != (2 ** n - 1, total) or z["gsum"].shape != (n, blocks)
            or not np.array_equal(z["grid"], _grid_digest(pieces))):
        return None
    return np.ascontiguousarray(z["minors"]), np.ascontiguousarray(z["gsum"])


def _store_tables(plant: Plant, shift: float, pieces, minors, gsum) -> None:
    from .table_store import save_tables
    save_tables(_tables_key(plant, shift), {"minors": minors, "gsum": gsum, "grid": _grid_digest(pieces)})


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


def _reciprocal_parts(s) -> tuple:
    """``(a1, b1, a2, b2, scl, axis)`` with ``x / s == (x a1 + b1) scl + 1j (b2 - x a2) scl`` bit for bit
    for every real ``x`` (``s != 0``): numpy's complex division of ``x + 0j`` by ``s`` (Smith's rule,
    ``rat = Im s / Re s``, ``scl = 1 / (Re s + Im s rat)`` when ``|Re s| >= |Im s|``, the mirror image
    otherwise) with the gain-independent operations done once. ``x 1 = x`` and ``x + 0 * rat``,
    ``0 - x rat``, ... are the operations numpy does, in its order.

    ``axis = (m, w, scl_min)``: the first ``m`` samples lie on the positive imaginary axis
    (``s = +0 + j w``, ``w > 0`` finite), where ``rat = +0``, ``a1 = +0``, ``b1 = 0``, ``a2 = 1``,
    ``b2 = +0`` and ``scl = 1 / w`` (``scl_min`` its least value), for :func:`_controller_rows`."""
    sr, si = s.real, s.imag
    first = np.abs(sr) >= np.abs(si)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        rat = np.where(first, si / sr, sr / si)
        scl = 1.0 / np.where(first, sr + si * rat, si + sr * rat)
        zero = 0.0 * rat                            # +-0, or NaN where rat is not finite
    on = (sr == 0.0) & ~np.signbit(sr) & (si > 0.0) & np.isfinite(si)
    m = int(on.size if on.all() else np.argmin(on))
    axis = (m, np.ascontiguousarray(si[:m]), float(scl[:m].min()) if m else 1.0)
    return (np.where(first, 1.0, rat), np.where(first, zero, 0.0), np.where(first, rat, 1.0),
            np.where(first, 0.0, zero), scl, axis)


def _controller_rows(g, s, d, recip) -> np.ndarray:
    """:func:`controller_response` as rows, shape ``(n, len(s))``, with ``d = Tf s + 1`` given (None:
    ``Tf = 0`` on samples where dividing by it is exact, :func:`_principal_minors`) and ``recip`` the
    :func:`_reciprocal_parts` of ``s``: the same operations in the same order, so the same bits, on
    contiguous rows, with ``Ki / s`` in real arithmetic (a complex division costs several real
    operations per sample).

    On the leading samples on the imaginary axis (``recip``'s ``axis``, most of a Nyquist contour)
    those operations reduce, bit for bit, to ``Re c = Kp + 0`` and ``Im c = (-Ki) / w + 0`` (then
    ``+ Kd w`` with ``d`` None): ``Ki a1 + b1 = +-0 + 0 = +0``, ``+0 scl + Kp = Kp + 0``,
    ``(+0 - Ki) scl = (-Ki) scl`` (``+0`` for ``Ki = +-0``, which the ``+ 0`` makes of ``-0``); the
    complex product ``(Kd + 0j)(+0 + j w)`` is ``(+-0, Kd w)`` and adds ``+-0`` to a real part that
    is never ``-0``; with ``Kd = +-0`` the term ``Kd s / (0 s + 1)`` is ``(+0, +0)`` and changes
    nothing. The ``+ 0`` of the imaginary part is left out where ``(-Ki) scl`` cannot be zero."""
    k = np.asarray(g, dtype=float).reshape(-1, 3)
    a1, b1, a2, b2, scl = recip[:5]
    m, w, scl_min = recip[5] if len(recip) > 5 else (0, None, 1.0)
    out = np.empty((k.shape[0], s.size), dtype=complex)
    tmp = np.empty(s.size)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for i, (Kp, Ki, Kd) in enumerate(k.tolist()):
            row = out[i]
            if m:
                row.real[:m] = Kp + 0.0
                if Ki == 0.0:
                    row.imag[:m] = 0.0
                else:
                    np.multiply(-Ki, scl[:m], out=row.imag[:m])
                    if not abs(Ki) * scl_min > 1e-290:     # a product may underflow to -0
                        row.imag[:m] += 0.0
            if m < s.size:
                # Kp + Ki / s: numpy adds Kp + 0j, so the imaginary part is 0 + Im(Ki / s)
                t = tmp[m:]
                np.multiply(Ki, a1[m:], out=t)
                t += b1[m:]
                t *= scl[m:]
                np.add(t, Kp, out=row.real[m:])
                np.multiply(Ki, a2[m:], out=t)
                np.subtract(b2[m:], t, out=t)
                t *= scl[m:]
                np.add(t, 0.0, out=row.imag[m:])
            if d is None and Kd != 0.0 and math.isfinite(Kd):
                if m:
                    np.multiply(w, Kd, out=tmp[:m])
                    row.imag[:m] += tmp[:m]
                if m < s.size:
                    row[m:] += Kd * s[m:]
            elif d is None:
                if m < s.size:
                    row[m:] += Kd * s[m:] / (0.0 * s[m:] + 1.0)
            else:
                row += Kd * s / d
    return out


def _det_from_minors(minors: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``det(I + G diag(c)) = 1 + sum_S det(G_SS) prod_{i in S} c_i`` on a contour piece
    (``minors`` and ``c`` as rows, :func:`_principal_minors` and :func:`_controller_rows`)."""
    n = c.shape[0]
    prods = [None] * (2 ** n)
    F = np.ones(c.shape[1], dtype=complex)
    term = np.empty_like(F)
    with np.errstate(invalid="ignore", over="ignore"):
        for mask in range(1, 2 ** n):
            low = (mask & -mask).bit_length() - 1
            rest = mask & (mask - 1)
            prods[mask] = c[low] if rest == 0 else prods[rest] * c[low]
            F += np.multiply(minors[mask - 1], prods[mask], out=term)
    return F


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


_ENDS_CACHE: dict = {}


def _piece_ends(bounds) -> np.ndarray:
    """Indices of the pieces' first samples, then of their last ones (cached on ``bounds``)."""
    key = bounds.tobytes()
    out = _ENDS_CACHE.get(key)
    if out is None:
        out = np.concatenate([bounds[:-1], bounds[1:] - 1])
        _keep(_ENDS_CACHE, key, out, 64)
    return out


#: :func:`_small_steps` classifies without dividing when every ``|F|`` on the contour is within these.
_STEP_RANGE = (1e-100, 1e100)


def _small_steps(v) -> tuple:
    """``(_small_increments(v[1:] / v[:-1]), in_range)``, mostly without the complex division;
    ``in_range``: every ``|v|`` lies in :data:`_STEP_RANGE` (so every ``v`` is finite).

    ``w = v[1:] conj(v[:-1])`` has the argument of the ratio and, with every ``|v|`` in
    :data:`_STEP_RANGE`, normal parts whose rounding (a few ulps of ``|w|``) moves its angle by
    about ``1e-15``; the ratio computed by division is as close, and neither over- nor underflows.
    So outside the ``1e-9`` band of :func:`_small_increments`, ``w``'s side of ``pi / 4`` is the
    ratio's; in the band (and wherever ``|v|`` leaves the range) the ratio is divided and classified
    by :func:`_small_increments` itself. A complex division costs several multiplications.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        a = np.abs(v)
        if not (a.min() >= _STEP_RANGE[0] and a.max() <= _STEP_RANGE[1]):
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


#: Which pass evaluates ``F`` on the contour for :func:`_winding`: ``"auto"`` the compiled one
#: (:mod:`toolkit.loop.contour_kernel`) where it reproduces numpy's bits, else numpy; ``"numpy"``
#: always numpy. The same values and verdicts either way.
CONTOUR_PASS = "auto"


def _contour_values(plant: Plant, g, Tf: float, shift: float) -> tuple:
    """``(F, telescoped, turns, in_range)`` on the stacked contour (:func:`_stacked_contour`) at gains
    ``g``: ``F = det(I + G C)`` on every sample; per piece whether its phase increments are all at
    most ``pi/4`` (the junctions' left out) and its signed crossings of the negative real axis
    (``+1`` downwards); whether every ``|F|`` lies in :data:`_STEP_RANGE`. Compiled
    (:func:`toolkit.loop.contour_kernel.contour_pass`) or in numpy (:data:`CONTOUR_PASS`), the same bits."""
    t, s, d, recip, minors, bounds, blocks, maps = _stacked_contour(plant, Tf, shift)
    if CONTOUR_PASS == "auto":
        args = _contour_args(plant, Tf, shift)
        if args is not None:
            from .contour_kernel import contour_pass
            v, classified = contour_pass(args, g, len(maps), _STEP_RANGE)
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


def _contour_args(plant: Plant, Tf: float, shift: float):
    """The compiled pass's arguments for the stacked contour (kept with it), None without the library."""
    entry = _stack_entry(plant, Tf, shift)
    if entry[2] is False:
        from .contour_kernel import kernel, kernel_args
        _, s, d, recip, minors, bounds, _, _ = entry[0]
        entry[2] = kernel_args(s, d, recip, minors, bounds) if kernel() is not None else None
    return entry[2]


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


def _winding(plant: Plant, g, Tf: float, shift: float = 0.0) -> tuple[float, bool, int]:
    """The closed-loop right-half-plane (``Re s > -shift``) pole count of :func:`nyquist_stable`
    (:func:`nyquist_decay`) before rounding: ``(winding, finite, unresolved)``.

    The same contour, refinement and count; ``F`` on the initial samples comes from the cached
    principal minors of ``G`` (:func:`_principal_minors`), on refined samples from
    :func:`return_difference`. The initial samples of all pieces are evaluated in one pass
    (:func:`_stacked_contour`): ``F`` is elementwise, so each piece's values are the bits a pass
    over that piece alone gives, and which increments exceed the threshold is decided exactly as
    there (:func:`_small_increments`); the increments across a junction of two pieces are left out.
    That pass (:func:`_contour_values`) runs compiled where the library reproduces numpy's bits
    (:mod:`toolkit.loop.contour_kernel`). A piece with an increment above the threshold is refined
    and summed as before (:func:`_refine`).

    On a piece whose principal increments ``d_k`` are all at most ``pi/4`` their sum telescopes:
    ``d_k = theta_{k+1} - theta_k + 2 pi c_k``, ``theta = arg F`` (``numpy.angle``) and ``c_k = +1``
    (``-1``) where ``F`` crosses the negative real axis downwards (upwards) between the two samples,
    i.e. both real parts are negative and the sign bits of the imaginary parts (the side
    ``numpy.angle`` puts ``+-0`` on) differ. So the sum is ``theta_last - theta_first + 2 pi C``
    without an ``arctan2`` per sample: the same number up to rounding, and the count, an integer
    up to rounding on a contour whose increments are all resolved, rounds the same.
    """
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
    # F finite on the first piece's samples: every |F| within _STEP_RANGE says so for a telescoped one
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


_REAL_AXIS_CACHE: dict = {}
#: Points of the positive real axis (log spaced over the Nyquist contour's ``eps .. R``) that
#: :func:`real_axis_root` samples.
REAL_AXIS_POINTS = 200


def _real_axis_samples(plant: Plant, derivative_filter: float) -> tuple:
    """``(G(sigma).real, sigma, 1 / sigma, 1 / (Tf sigma + 1))`` on the :data:`REAL_AXIS_POINTS`
    samples of :func:`real_axis_root` (gain-independent, cached per plant and ``Tf``)."""
    memo, mkey = _memo(plant), ("real axis", float(derivative_filter))
    hit = memo.get(mkey)
    if hit is not None:
        return hit
    key = (plant, float(derivative_filter))
    hit = _REAL_AXIS_CACHE.get(key)
    if hit is None:
        w = frequency_grid(plant)
        sig = np.geomspace(float(w[0]), float(w[-1]), REAL_AXIS_POINTS)
        # G(sigma) and the reciprocals numpy's complex division of C(sigma) multiplies by
        hit = (plant_response(plant, sig.astype(complex)).real, sig, 1.0 / sig,
               1.0 / (float(derivative_filter) * sig + 1.0))
        _keep(_REAL_AXIS_CACHE, key, hit, MEMO_PLANTS)
    memo[mkey] = hit
    return hit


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
    ``(False, (Gs, sig, inv, inv_d))`` on those two samples above (kept per plant object and ``Tf``,
    :func:`_memo`)."""
    memo, mkey = _memo(plant), ("real ends", float(derivative_filter))
    hit = memo.get(mkey)
    if hit is None:
        Gs, sig, inv, inv_d = _real_axis_samples(plant, derivative_filter)
        if plant.shape[0] <= 3:
            hit = (True, tuple((Gs[k].tolist(), float(sig[k]), float(inv[k]), float(inv_d[k])) for k in (0, -1)))
        else:
            ends = np.array([0, sig.size - 1])
            hit = (False, (Gs[ends], sig[ends], inv[ends], inv_d[ends]))
        memo[mkey] = hit
    return hit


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


class VerdictLog:
    """What :func:`is_stable` decided inside a :func:`verdict_log` block: counts and seconds by step.

    Attributes
    ----------
    counts, seconds : dict
        ``{step: number of verdicts}`` and ``{step: seconds}``; steps ``"nonfinite"``,
        ``"neutral"`` (the neutral operator is unstable), ``"screen"`` (a real closed-loop
        pole, :func:`real_axis_root`), ``"nyquist"`` (the Nyquist count) and ``"fallback"``
        (the sampled spectral radius).
    unstable : int
        Verdicts that said unstable.
    calls : list or None
        With ``record=True``: ``(loop, gains, decay, stable, step)`` of every verdict, in order.
    """

    STEPS = ("nonfinite", "neutral", "screen", "nyquist", "fallback")

    def __init__(self, record: bool = False):
        self.counts = dict.fromkeys(self.STEPS, 0)
        self.seconds = dict.fromkeys(self.STEPS, 0.0)
        self.unstable = 0
        self.calls = [] if record else None

    def add(self, step: str, stable: bool, seconds: float, call: tuple | None = None) -> None:
        """Count one verdict.

        Parameters
        ----------
        step : str
            One of :attr:`STEPS`.
        stable : bool
            The verdict.
        seconds : float
            Its wall time.
        call : tuple, optional
            ``(loop, gains, decay)`` of the verdict, kept when the log records.
        """
        self.counts[step] = self.counts.get(step, 0) + 1
        self.seconds[step] = self.seconds.get(step, 0.0) + float(seconds)
        self.unstable += not stable
        if self.calls is not None and call is not None:
            self.calls.append((*call, bool(stable), step))

    def merge(self, other: "VerdictLog") -> None:
        """Add the counts and seconds of ``other``.

        Parameters
        ----------
        other : VerdictLog
        """
        for k, c in other.counts.items():
            self.counts[k] = self.counts.get(k, 0) + c
            self.seconds[k] = self.seconds.get(k, 0.0) + other.seconds[k]
        self.unstable += other.unstable

    @property
    def total(self) -> int:
        """Number of verdicts."""
        return int(sum(self.counts.values()))

    def stats(self) -> dict:
        """``{"verdicts", "unstable", "seconds", "by_step": {step: {"count", "seconds"}}}``."""
        return {"verdicts": self.total, "unstable": int(self.unstable),
                "seconds": float(sum(self.seconds.values())),
                "by_step": {k: {"count": int(self.counts[k]), "seconds": float(self.seconds[k])}
                            for k in self.counts}}


_VERDICT_LOGS: contextvars.ContextVar = contextvars.ContextVar("verdict_logs", default=())


@contextlib.contextmanager
def verdict_log(record: bool = False):
    """Context manager: every :func:`is_stable` verdict inside the block is counted in the
    :class:`VerdictLog` it yields (nested blocks each count what happens inside them).

    Parameters
    ----------
    record : bool
        Also keep every verdict's loop, gains and decay (:attr:`VerdictLog.calls`), e.g. to
        replay the guard's workload (:func:`toolkit.bench.breakdown.guard_replay_rows`).

    Yields
    ------
    VerdictLog
    """
    log = VerdictLog(record)
    token = _VERDICT_LOGS.set(_VERDICT_LOGS.get() + (log,))
    try:
        yield log
    finally:
        _VERDICT_LOGS.reset(token)
