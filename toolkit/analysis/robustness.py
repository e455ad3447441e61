"""Robustness measures of a decentralized PID loop: Luyben's L_cm, per-loop margins, worst-case J.

* :func:`luyben_lcm` -- Luyben's biggest log modulus (the BLT criterion).
* :func:`loop_margins` -- gain and phase margin of each loop with the other
  loops closed.
* :func:`worst_case_cost` -- the cost ``J`` of fixed gains when every gain
  and delay of the plant is off by ``+-rel``.

Conventions as in :mod:`toolkit.stability`: the plant passed to the
frequency-domain functions is square and already paired (loop ``i`` = output
``i`` driven by input ``i``), gains are ``(Kp1, Ki1, Kd1, Kp2, ...)``.
"""

from __future__ import annotations

import functools
import itertools
import math

import casadi as ca
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ..loop.graph import SampledLoop
from ..loop.sampling import split_delay
from ..plants.model import Plant
from ..plants.model_set import perturbed, random_corners
from ..stability import (controller_response, frequency_grid, one_step_function, plant_response,
                         return_difference)

__all__ = ["luyben_lcm", "loop_margins", "effective_return_ratio", "worst_case_cost",
           "perturbed_plant", "sampled_cost", "corner_costs"]

_CHUNK = 100


# ====================================================================== L_cm
def luyben_lcm(plant: Plant, gains, derivative_filter: float = 0.0, w=None) -> tuple[float, float]:
    """Luyben's biggest log modulus ``L_cm`` (dB) and the frequency of the peak.

    ``W(j w) = -1 + det(I + G(j w) C(j w))`` and
    ``L_cm = 20 log10 max_w |W / (1 + W)|`` (Luyben 1986). For a single loop
    it is the peak of the complementary sensitivity ``|GC/(1+GC)|``; the BLT
    rule detunes until ``L_cm = 2n`` dB.

    Parameters
    ----------
    plant : Plant
        Square, paired plant.
    gains : array_like, shape (3n,)
    derivative_filter : float
        ``Tf`` of ``Kd s / (Tf s + 1)``.
    w : array_like, optional
        Frequencies (rad per plant time unit); default
        :func:`~toolkit.stability.frequency_grid`. The grid maximum is refined
        by a bounded scalar search between its neighbours.

    Returns
    -------
    (float, float)
        ``(L_cm in dB, w_peak)``.
    """
    g = np.asarray(gains, dtype=float).ravel()
    w = frequency_grid(plant) if w is None else np.sort(np.asarray(w, dtype=float).ravel())

    def mag(wv):
        F = return_difference(plant, g, 1j * np.atleast_1d(wv), derivative_filter)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs((F - 1.0) / F)

    m = mag(w)
    if not np.any(np.isfinite(m)):
        return math.inf, float("nan")
    k = int(np.nanargmax(np.where(np.isfinite(m), m, -np.inf)))
    best_w, best = float(w[k]), float(m[k])
    if 0 < k < w.size - 1:
        res = minimize_scalar(lambda x: -float(mag(x)[0]), bounds=(w[k - 1], w[k + 1]), method="bounded",
                              options={"xatol": 1e-10 * w[k]})
        if res.success and -res.fun > best:
            best_w, best = float(res.x), float(-res.fun)
    return (20.0 * math.log10(best) if best > 0 else -math.inf), best_w


# ====================================================================== margins
def effective_return_ratio(plant: Plant, gains, i: int, w, derivative_filter: float = 0.0) -> np.ndarray:
    """Return ratio of loop ``i`` with every other loop closed, at ``s = j w``.

    ``l_i = c_i * g_ii_eff`` with the effective plant seen by loop ``i``::

        g_ii_eff = g_ii - G[i, o] C_o (I + G[o, o] C_o)^-1 G[o, i],  o = the other loops

    (loop ``i`` broken at its controller output). Then
    ``1 + l_i = det(I + G C) / det(I + G_oo C_o)``.
    """
    g = np.asarray(gains, dtype=float).ravel()
    s = 1j * np.atleast_1d(np.asarray(w, dtype=float))
    G = plant_response(plant, s)
    c = controller_response(g, s, derivative_filter)
    n = G.shape[1]
    o = [k for k in range(n) if k != i]
    gii = G[:, i, i]
    if o:
        Go = G[:, o][:, :, o] * c[:, None, o]                      # G_oo C_o
        rhs = G[:, o, i][:, :, None]                               # G[o, i]
        X = np.linalg.solve(np.eye(len(o)) + Go, rhs)[:, :, 0]     # (I + G_oo C_o)^-1 G[o, i]
        gii = gii - np.einsum("kj,kj->k", G[:, i, o] * c[:, o], X)
    return c[:, i] * gii


def _crossings(f, w, values):
    """Roots of real ``f`` between grid points where ``values`` changes sign (brentq)."""
    out = []
    sgn = np.sign(values)
    for k in np.flatnonzero(sgn[:-1] * sgn[1:] < 0):
        try:
            out.append(brentq(f, w[k], w[k + 1], xtol=1e-12 * w[k], rtol=1e-12))
        except ValueError:
            pass
    return np.array(out)


def loop_margins(plant: Plant, gains, derivative_filter: float = 0.0, w=None) -> list[dict]:
    """Gain and phase margin of each loop with all the other loops closed.

    For loop ``i`` the return ratio ``l_i(j w)`` of
    :func:`effective_return_ratio` is scanned on ``w`` (default
    :func:`~toolkit.stability.frequency_grid`) and its crossings are
    refined with ``brentq``:

    * phase crossovers: ``Im l_i = 0`` with ``Re l_i < 0``; the gain margin
      is ``min 1/|l_i|`` over them (linear and dB; ``inf`` if there are none);
    * gain crossovers: ``|l_i| = 1``; the phase margin is
      ``min (180 + arg l_i)`` in degrees, ``arg`` in ``(-180, 180]``
      (``inf`` if ``|l_i|`` never reaches 1).

    The margins are those of loop ``i`` alone with the others kept at their
    gains (the classical multiloop reading; they are meaningful when the
    loop with ``i`` open is stable). With an ideal derivative ``|l_i|`` does
    not roll off and phase crossovers recur up to the end of the grid.

    Parameters
    ----------
    plant : Plant
        The (paired) plant.
    gains : array_like, shape (3n,)
        Decentralized PID gains.
    derivative_filter : float
        Time constant of the derivative filter (plant time unit; 0: ideal).
    w : array_like, optional
        Frequency grid (rad per plant time unit).

    Returns
    -------
    list of dict
        One per loop: ``loop``, ``gain_margin``, ``gain_margin_db``,
        ``phase_margin_deg``, ``phase_crossover`` (frequency of the gain
        margin), ``gain_crossover`` (frequency of the phase margin), and all
        ``phase_crossovers`` / ``gain_crossovers``.
    """
    g = np.asarray(gains, dtype=float).ravel()
    w = frequency_grid(plant) if w is None else np.sort(np.asarray(w, dtype=float).ravel())
    out = []
    for i in range(plant.shape[0]):
        def l(x):
            return effective_return_ratio(plant, g, i, x, derivative_filter)

        lw = l(w)
        pcs = _crossings(lambda x: float(l(x)[0].imag), w, lw.imag)
        pcs = pcs[np.array([l(x)[0].real < 0 for x in pcs], dtype=bool)] if pcs.size else pcs
        gcs = _crossings(lambda x: float(abs(l(x)[0])) - 1.0, w, np.abs(lw) - 1.0)
        gm, w_pc = math.inf, float("nan")
        if pcs.size:
            inv = 1.0 / np.abs(l(pcs))
            k = int(np.argmin(inv))
            gm, w_pc = float(inv[k]), float(pcs[k])
        pm, w_gc = math.inf, float("nan")
        if gcs.size:
            marg = 180.0 + np.degrees(np.angle(l(gcs)))
            k = int(np.argmin(marg))
            pm, w_gc = float(marg[k]), float(gcs[k])
        out.append({"loop": i, "gain_margin": gm,
                    "gain_margin_db": 20 * math.log10(gm) if 0 < gm < math.inf else (math.inf if gm == math.inf else -math.inf),
                    "phase_margin_deg": pm, "phase_crossover": w_pc, "gain_crossover": w_gc,
                    "phase_crossovers": pcs, "gain_crossovers": gcs})
    return out


# ====================================================================== worst case J
def perturbed_plant(plant: Plant, factors: dict) -> Plant:
    """``plant`` with ``factors[(i, j, "gain"|"delay")]`` multiplying that element's gain or delay.

    The gain/delay case of :func:`toolkit.plants.model_set.perturbed` (which also scales time constants).
    """
    return perturbed(plant, factors)


@functools.lru_cache(maxsize=256)
def _fold(plant, h, horizon, Tf):
    """``(l1, run, W)``: the block=1 loop, its two-level fold over the horizon and the padded step weights.

    Cached per process: a robustness study evaluates the same perturbed corners for every
    controller of a plant, and building a fold costs tens of milliseconds where evaluating
    it costs a few.
    """
    l1 = SampledLoop(plant, h, horizon, Tf, block=1)
    F = one_step_function(l1)
    N1 = l1.n_blocks
    # Two-level mapaccum (chunks of up to _CHUNK steps): CasADi builds a long one-level
    # mapaccum/fold orders of magnitude more slowly than two short levels.
    Lc = min(_CHUNK, N1)
    nc = -(-N1 // Lc)
    z = ca.MX.sym("z", F.size1_in(0))
    g = ca.MX.sym("g", F.size1_in(1))
    r = ca.MX.sym("r", l1.n)
    Wc = ca.MX.sym("W", 5, Lc)
    inner = F.mapaccum("steps", Lc)
    chunk = ca.Function("chunk", [z, g, r, Wc], [inner(z, g, r, Wc)[:, -1]])
    run = chunk.mapaccum("chunks", nc)
    # padded steps: no cost weight, rest mask 1 (as the padded tail of SampledLoop's blocks)
    pad = np.zeros((5, nc * Lc - N1))
    pad[4] = 1.0
    W = np.hstack([l1.weights, pad])
    return l1, run, W


def sampled_cost(loop: SampledLoop, gains, setpoints=None, weights=(1.0, 1.0)) -> float:
    """``J`` of ``loop`` at ``gains`` by a CasADi ``fold`` of the one-step map (VM, no compiler).

    Same arithmetic as :meth:`SampledLoop.cost_function` (the block length
    does not change ``J``; tests check it against :meth:`Problem.cost`), but
    the SX graph is one step long, so building it is orders of magnitude
    cheaper than building a full :class:`~toolkit.Problem`: what makes
    hundreds of perturbed plants affordable.
    """
    l1, run, W = _fold(loop.plant, loop.h, loop.horizon, loop.derivative_filter)
    r0 = np.ones(l1.n) if setpoints is None else np.asarray(setpoints, dtype=float)
    z0 = ca.vertcat(l1.initial_state(ca.DM(r0)), ca.DM.zeros(l1.n_hist))
    zN = np.array(run(z0, np.asarray(gains, dtype=float), r0, W)[:, -1]).ravel()
    lay = l1.state_layout
    wJ = np.asarray(weights, dtype=float)
    J = wJ[0] * zN[lay["itse"]].sum() + wJ[1] * zN[lay["isco"]].sum()
    return float(J) if math.isfinite(J) else math.inf


@functools.lru_cache(maxsize=16)
def _corner_cost(loops: tuple, weights: tuple, setpoints):
    """The compiled set cost of ``loops``, built once per process and set of corners (the same
    corners serve every controller of a plant)."""
    from ..loop.parametric import ParametricCost
    return ParametricCost(list(loops), weights, setpoints, workers=1)


def corner_costs(loops, gains, setpoints=None, weights=(1.0, 1.0)) -> np.ndarray:
    """``J`` at ``gains`` on every loop of ``loops`` (perturbed models of one plant), in one call.

    The models' compiled set cost (:class:`~toolkit.loop.parametric.ParametricCost`:
    the plant numbers are inputs, so one library serves every set of the same
    structure), built once per process for a given set. It differs from the
    per-model :func:`sampled_cost` only by rounding (the set's arithmetic reads the
    coefficients as inputs instead of folding them into constants). Without a C
    compiler the set cost runs on CasADi's VM.

    Parameters
    ----------
    loops : sequence of SampledLoop
        The models, sampled at one step and horizon.
    gains : array_like, shape (3n,)
    setpoints, weights
        As for :func:`sampled_cost`.

    Returns
    -------
    ndarray, shape (len(loops),)
        ``J`` per model; ``inf`` where it is not finite.
    """
    w = tuple(float(x) for x in weights)
    r = None if setpoints is None else tuple(float(x) for x in np.ravel(setpoints))
    return _corner_cost(tuple(loops), w, r).costs(np.asarray(gains, dtype=float))[0]


def worst_case_cost(problem, gains, rel: float = 0.2, mode: str = "corners", n: int | None = None,
                    seed: int = 0, max_corners: int = 4096, evaluator: str = "kernel",
                    check_stability: bool = True) -> dict:
    """``J`` at fixed ``gains`` when every gain and delay of the plant is off by ``+-rel``.

    Parameters
    ----------
    problem : Problem
        Gives the plant (perturbed before pairing), step, horizon, weights,
        set-points, pairing and derivative filter; every perturbed plant is
        evaluated at the problem's step.
    gains : array_like, shape (3n,)
    rel : float
        Relative perturbation: each parameter is multiplied by ``1 - rel`` or
        ``1 + rel``. The parameters are the gain of every nonzero element and
        the delay of every element with a nonzero delay (2 x 2 paper plants:
        8 parameters, 256 corners). Time constants are not perturbed.
    mode : {"corners", "sample"}
        ``"corners"``: all ``2**p`` corners (refused above ``max_corners``);
        ``"sample"``: ``n`` corners drawn at random (each sign a fair coin)
        from ``numpy.random.default_rng(seed)``, without repetition.
    n : int, optional
        Sample size for ``mode="sample"`` (default 64).
    evaluator : {"kernel", "fold", "problem"}
        ``"kernel"``: every corner in one call of :func:`corner_costs` (the
        corners' compiled set cost, one library per plant structure; the
        fold's J to within rounding, a few 1e-14 relative on the paper's
        plants); ``"fold"``: :func:`sampled_cost` per corner (one-step map
        folded on the CasADi VM, cheap to build, no compiler); ``"problem"``: a
        fresh ``Problem(..., backend="vm")`` per corner (much more expensive
        to build; the fold's number).
    check_stability : bool
        Also run :func:`~toolkit.stability.nyquist_stable` on every corner
        (one verdict each, comparable in time to the ``"fold"`` cost): an
        unstable corner can still have a finite (huge) J over the finite
        horizon.

    Notes
    -----
    On the paper's plants ``0.8`` and ``1.2`` times every delay are still
    multiples of the default step. Where a perturbed delay is not, the
    sampled loop treats the fraction exactly but first-order accurate in the
    step (see :mod:`toolkit.loop.sampling`); such corners are listed in
    ``fractional``.

    Returns
    -------
    dict
        ``worst_J`` (over every corner, unstable ones included), ``worst_corner``
        (dict parameter -> factor), ``worst_signs``, ``worst_J_stable`` (the largest J over
        the stable corners only: finite J and, with ``check_stability``, Nyquist-stable;
        ``nan`` if none is), ``worst_stable_signs`` (its corner, or None), ``n_stable``
        (those corners; ``n_stable + n_unstable`` is the number evaluated),
        ``nominal_J`` (``problem.cost(gains)``), ``J`` (per evaluated corner),
        ``signs`` (``(k, p)`` array of +-1), ``parameters`` (list of
        ``(i, j, "gain"|"delay")``, plant indices before pairing),
        ``n_unstable`` (corners with ``J = inf`` or, with ``check_stability``,
        Nyquist-unstable), ``stable`` (per corner bool array, or None),
        ``det_sign_flip`` (per corner: ``det G(0)`` changed sign; with
        integral action in every loop, ``F(sigma) = det(I + G C)(sigma)``
        then goes from ``det(G(0) K_I) / sigma^n`` (sign flipped) near 0 to
        ``+1`` at ``+inf`` on the real axis, so the loop has a real
        right-half-plane pole whatever the integral gains of the same signs:
        Niederlinski's condition),
        ``fractional`` (indices of
        corners with a delay off the step grid), ``mode``, ``seed``.
    """
    g = problem.check_gains(gains)
    plant = problem.plant
    params = []
    for i, row in enumerate(plant.elements):
        for j, el in enumerate(row):
            if el.is_zero:
                continue
            params.append((i, j, "gain"))
            if el.delay > 0:
                params.append((i, j, "delay"))
    p = len(params)
    if mode == "corners":
        if 2 ** p > max_corners:
            raise ValueError(f"{2 ** p} corners for {p} parameters is more than max_corners={max_corners}; "
                             f"use mode='sample'")
        signs = np.array(list(itertools.product((-1, 1), repeat=p)), dtype=int).reshape(-1, p)
    elif mode == "sample":
        n = 64 if n is None else int(n)
        rng = np.random.default_rng(seed)
        if 2 ** p <= n:
            signs = np.array(list(itertools.product((-1, 1), repeat=p)), dtype=int)
        else:
            signs = random_corners(rng, p, n).astype(int)
    else:
        raise ValueError(f"mode must be 'corners' or 'sample', got {mode!r}")
    if evaluator not in ("kernel", "fold", "problem"):
        raise ValueError(f"evaluator must be 'kernel', 'fold' or 'problem', got {evaluator!r}")

    h = problem.step
    Tf = problem.loop.derivative_filter
    Js = np.empty(len(signs))
    stable = np.ones(len(signs), dtype=bool) if check_stability else None
    flip = np.zeros(len(signs), dtype=bool)
    sign0 = np.sign(np.linalg.det(plant.paired(problem.pairing).dcgain()))
    fractional = []
    loops = []
    for k, sg in enumerate(signs):
        factors = {par: 1.0 + rel * s for par, s in zip(params, sg)}
        pp = perturbed_plant(plant, factors)
        if any(split_delay(el.delay, h)[1] > 0 for row in pp.elements for el in row if not el.is_zero):
            fractional.append(k)
        paired = pp.paired(problem.pairing)
        flip[k] = np.sign(np.linalg.det(paired.dcgain())) != sign0
        if check_stability:
            from ..stability import nyquist_stable
            stable[k] = nyquist_stable(paired, g, Tf)["stable"]
        if evaluator == "kernel":
            loops.append(SampledLoop(paired, h, problem.horizon, Tf))
        elif evaluator == "fold":
            loop = SampledLoop(paired, h, problem.horizon, Tf, block=1)
            Js[k] = sampled_cost(loop, g, problem.setpoints, problem.weights)
        else:
            from ..loop.problem import Problem
            q = Problem(pp, step=h, horizon=problem.horizon, weights=problem.weights,
                        setpoints=problem.setpoints, pairing=problem.pairing, derivative_filter=Tf,
                        backend="vm")
            Js[k] = q.cost(g)
    if evaluator == "kernel":
        Js = corner_costs(loops, g, problem.setpoints, problem.weights)
    Jc = np.where(np.isfinite(Js), Js, np.inf)
    kw = int(np.argmax(Jc))
    # An unstable corner's finite-horizon J measures how far the loop diverged by T, not how well
    # it performs: the stable-only worst case leaves those corners out (and they are counted).
    ok = np.isfinite(Jc) & (stable if stable is not None else True)
    ks = int(np.flatnonzero(ok)[np.argmax(Jc[ok])]) if ok.any() else None
    return {"worst_J": float(Jc[kw]), "worst_signs": signs[kw].copy(),
            "worst_corner": {par: float(1.0 + rel * s) for par, s in zip(params, signs[kw])},
            "worst_J_stable": float(Jc[ks]) if ks is not None else math.nan,
            "worst_stable_signs": signs[ks].copy() if ks is not None else None,
            "nominal_J": problem.cost(g), "J": Jc, "signs": signs, "parameters": params,
            "n_unstable": int(np.sum(~ok)), "n_stable": int(np.sum(ok)),
            "stable": stable, "det_sign_flip": flip, "fractional": fractional, "mode": mode,
            "seed": seed if mode == "sample" else None, "rel": rel}
