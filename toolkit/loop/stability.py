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

Conventions: ``gains = (Kp1, Ki1, Kd1, Kp2, ...)``, loop ``i`` drives input
``i`` of the (paired, square) plant from output ``i``;
``C(s) = diag(Kp_i + Ki_i/s + Kd_i s/(Tf s + 1))`` (``Tf = 0``: ideal
derivative); negative feedback ``u = C (r - y)``.
"""

from __future__ import annotations

import math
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
           "DENSE_LIMIT", "STABILITY_TOL", "is_stable", "nyquist_decay"]

#: Closed-loop matrices up to this size go to ``numpy.linalg.eigvals``; larger ones to
#: ``scipy.sparse.linalg.eigs`` (largest magnitude).
DENSE_LIMIT = 4000
#: The sampled loop counts as stable when its spectral radius is ``< 1 - STABILITY_TOL``.
STABILITY_TOL = 1e-10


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
        if len(_ONE_STEP_CACHE) > 32:
            _ONE_STEP_CACHE.clear()
        _ONE_STEP_CACHE[key] = f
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


def plant_response(plant: Plant, s) -> np.ndarray:
    """``G(s)`` at complex ``s`` (exact delays), shape ``(len(s), n, m)``."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n, m = plant.shape
    out = np.zeros((s.size, n, m), dtype=complex)
    for i in range(n):
        for j in range(m):
            el = plant[i, j]
            if el.is_zero:
                continue
            with np.errstate(over="ignore", under="ignore", invalid="ignore"):
                out[:, i, j] = (el.gain * np.polyval(el.num, s) / np.polyval(el.den, s)
                                * np.exp(-el.delay * s))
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
    for _ in range(max_pass):
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.angle(v[1:] / v[:-1])
        bad = ~(np.abs(d) <= dmax)
        bad &= np.abs(t[1:] - t[:-1]) > 1e-13 * np.maximum(np.abs(t[1:]), 1.0)
        if not bad.any():
            break
        tm = 0.5 * (t[:-1][bad] + t[1:][bad])
        vm = f(tm)
        pos = np.flatnonzero(bad) + 1
        t = np.insert(t, pos, tm)
        v = np.insert(v, pos, vm)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.angle(v[1:] / v[:-1])
    unresolved = int(np.sum(~(np.abs(d) <= dmax)))
    return float(np.nansum(d)), t, v, unresolved


def _high_frequency_terms(plant: Plant, gains, derivative_filter: float):
    """``a_ij, theta_ij``: ``c_i(s) g_ij(s) -> a_ij exp(-theta_ij s)`` as ``|s| -> inf``.

    Returns ``(A, Theta, improper)``; ``improper`` when some ``c_i g_ij`` grows
    like ``s`` (ideal derivative on a biproper element).
    """
    n = plant.shape[0]
    g = np.asarray(gains, dtype=float).reshape(-1, 3)
    A = np.zeros((n, n))
    Th = np.zeros((n, n))
    improper = False
    for i in range(n):
        Kp, _, Kd = g[i]
        ideal = derivative_filter == 0.0 and Kd != 0.0
        c_inf = Kd if ideal else (Kp + (Kd / derivative_filter if derivative_filter else 0.0))
        for j in range(n):
            el = plant[i, j]
            if el.is_zero:
                continue
            reldeg = len(el.den) - len(el.num)
            p = (1 if ideal else 0) - reldeg
            if p > 0:
                improper = True
            elif p == 0:
                A[i, j] = c_inf * el.gain * el.num[0] / el.den[0]
                Th[i, j] = el.delay
    return A, Th, improper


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


def neutral_check(plant: Plant, gains, derivative_filter: float = 0.0, max_degree: int = 20000) -> dict:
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

    Returns ``{"neutral": bool, "stable": bool, "improper", "strong_radius",
    "abscissa", "h0", "A", "theta"}``; ``neutral`` False (no ``a_ij``) means
    the loop is retarded and the check is void (``stable`` True).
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
    nz = A != 0.0
    h0 = _common_base(Th[nz].tolist())
    n = A.shape[0]
    if h0 is not None:
        P = np.rint(np.where(nz, Th / h0, 0)).astype(int)
        deg = int(sum(P[i][nz[i]].max() if nz[i].any() else 0 for i in range(n)))
        if deg <= max_degree:
            N = deg + 1
            z = np.exp(2j * math.pi * np.arange(N) / N)
            M = np.where(nz[None], A[None] * z[:, None, None] ** P[None], 0.0)
            vals = np.linalg.det(np.eye(n) + M)
            c = np.fft.fft(vals).real / N                   # ascending powers of z
            scale = np.max(np.abs(c))
            c = np.where(np.abs(c) > 1e-13 * scale, c, 0.0)
            top = np.flatnonzero(c)
            if top.size == 0:                               # D == 0 identically: ill-posed
                out.update(stable=False, abscissa=math.inf, h0=h0)
                return out
            c = c[: top[-1] + 1]
            roots = np.roots(c[::-1]) if c.size > 1 else np.array([])
            if roots.size == 0:
                absc = -math.inf
            else:
                mod = np.abs(roots)
                absc = math.inf if np.any(mod == 0) else float(np.max(-np.log(mod) / h0))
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
        near the axis), ``neutral`` (the :func:`neutral_check` dict),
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
    neu = neutral_check(plant, g, Tf)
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
    slowest = max((float(np.max(np.roots(el.den).real)) for row in plant.elements for el in row
                   if not el.is_zero and len(el.den) > 1), default=-math.inf)
    Tf = float(derivative_filter)
    if Tf > 0:
        slowest = max(slowest, -1.0 / Tf)
    if slowest >= -decay:
        raise ValueError(f"decay rate {decay:g} is not below {-slowest:g}, the rate of the slowest "
                         "open-loop pole: the shifted Nyquist count handles decay rates below it only")

    def F(s, G=None):
        return return_difference(plant, g, s, Tf, G)

    pieces = [_arg_change(lambda t, to_s=to_s: F(to_s(t)), t0, v=F(to_s(t0), G0))
              for _, to_s, t0, G0 in _contour(plant, w_min, w_max, shift=decay)]
    (phi, w, Fw, un1), (dtop, _, _, un2), (dright, _, _, un3) = pieces
    P = int(np.count_nonzero(g.reshape(-1, 3)[:, 1]))
    winding = P - (2 * phi + 2 * dtop + 2 * dright) / (2 * math.pi)
    Z = int(round(winding))
    neu = neutral_check(plant, g, Tf)
    if not neu["neutral"]:
        neutral_ok = True
    elif neu["improper"]:
        neutral_ok = False
    elif neu["abscissa"] is not None:
        neutral_ok = bool(neu["abscissa"] < -decay)
    else:
        neutral_ok = bool(neu["stable"])
    return {"settled": bool(Z == 0 and neutral_ok and np.all(np.isfinite(Fw))),
            "encirclements": Z, "winding": float(winding), "n_integrators": P, "neutral": neu,
            "min_abs_F": float(np.min(np.abs(Fw))), "unresolved": un1 + un2 + un3, "decay": decay}


_CONTOUR_CACHE: dict = {}


def _contour(plant: Plant, w_min, w_max, shift: float = 0.0) -> list:
    """The pieces of the Nyquist contour (see :func:`nyquist_stable`), with ``G`` on them.

    Each piece is ``(name, t -> s, t0, G(s(t0)))``: the positive imaginary
    axis ``s = j w`` on :func:`frequency_grid`, the half circle ``eps e^{j t}``,
    the top edge ``t + j R`` and the right edge ``R + j (R - t)``; with
    ``shift > 0`` (:func:`nyquist_decay`) the line ``-shift + j w``, the top
    edge from ``-shift`` and the right edge. The plant's
    response there does not depend on the gains, so it is computed once per
    plant and grid (cached) and only ``C(s)`` is evaluated per verdict.
    """
    key = (plant, w_min, w_max, shift)
    out = _CONTOUR_CACHE.get(key)
    if out is not None:
        return out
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
    out = [(name, to_s, t0, plant_response(plant, to_s(t0))) for name, to_s, t0 in pieces]
    if len(_CONTOUR_CACHE) > 16:
        _CONTOUR_CACHE.clear()
    _CONTOUR_CACHE[key] = out
    return out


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

    The Nyquist test (:func:`nyquist_stable`, exact delays), falling back to the
    sampled spectral radius (:func:`sampled_spectral_radius`, much slower) when the
    Nyquist phase could not be resolved on some frequency interval. The two agree on the paper's gain sets
    and on the Kp-scaling stability boundary to about 1e-4 (``tests/loop/test_stability.py``).
    Non-finite gains are unstable.
    """
    on_all = getattr(problem_or_loop, "stable_on_all", None)
    if on_all is not None:  # a RobustProblem: stable on every model of its set
        return bool(on_all(gains, decay))
    loop = problem_or_loop.loop if hasattr(problem_or_loop, "loop") else problem_or_loop
    g = np.asarray(gains, dtype=float).ravel()
    if not np.all(np.isfinite(g)):
        return False
    if decay:
        r = nyquist_decay(loop.plant, g, decay, loop.derivative_filter)
        if r["unresolved"] == 0 and math.isfinite(r["winding"]):
            return bool(r["settled"])
        return bool(sampled_spectral_radius(loop, g) < math.exp(-decay * loop.h))
    nyq = nyquist_stable(loop.plant, g, loop.derivative_filter)
    if nyq["unresolved"] == 0 and math.isfinite(nyq["winding"]):
        return bool(nyq["stable"])
    return bool(sampled_spectral_radius(loop, g) < 1.0 - STABILITY_TOL)
