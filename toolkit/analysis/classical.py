"""Classical baselines for the decentralized PID tuning problem.

* :func:`ziegler_nichols_pi` -- Ziegler-Nichols PI from each diagonal
  element's ultimate gain and period (exact delays).
* :func:`blt` -- Luyben's biggest-log-modulus tuning (BLT): the ZN settings
  detuned by one factor ``F`` until ``L_cm = 2n`` dB.
* :func:`de_baseline` -- scipy's differential evolution on ``problem.cost_batch``.
* :func:`cmaes_baseline` -- CMA-ES (the ``cma`` package) on the same cost.

The two optimizers return a :class:`~toolkit.optimize.result.OptimizeResult` with
the fields of the package's own EAs (``x, fun, nfev, nit, message, success,
seed, history, algorithm, options``), ``history`` being one row per
generation ``(evaluations used so far, best J so far)``; the budget counts
individual cost evaluations and is never exceeded.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq, differential_evolution

from ..optimize.common import DEFAULT_BUDGET, check_budget, clean_costs, make_rng
from ..plants.model import Element, Plant
from ..optimize.result import OptimizeResult
from .robustness import luyben_lcm
from ..loop.stability import frequency_grid, nyquist_stable

__all__ = ["ultimate_gain", "ziegler_nichols_pi", "blt", "de_baseline", "cmaes_baseline",
           "ZN_GAIN_DIVISOR", "ZN_PERIOD_DIVISOR"]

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


def ziegler_nichols_pi(plant: Plant, pairing=None) -> dict:
    """Ziegler-Nichols PI settings of each diagonal loop, each loop tuned alone.

    For loop ``i`` (element ``g_ii`` of the plant paired by ``pairing``):
    ultimate gain ``Ku`` and period ``Pu = 2 pi / wu`` (:func:`ultimate_gain`,
    exact delay), then ``Kc = sign(g_ii(0)) Ku / 2.2`` and ``tauI = Pu / 1.2``
    (the classical ZN PI rule, the starting point of Luyben's BLT), as
    parallel gains ``Kp = Kc``, ``Ki = Kc / tauI``, ``Kd = 0``.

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

    Starting from :func:`ziegler_nichols_pi`, every loop is detuned by the
    same factor ``F``: ``Kc_i = Kc_ZN,i / F``, ``tauI_i = tauI_ZN,i * F``, and
    ``F`` is the root of ``L_cm(F) = 2n`` dB (:func:`~toolkit.analysis.robustness.luyben_lcm`,
    ``n`` loops; ``target_db`` overrides). ``F`` is bracketed by scanning
    ``[1, F_max]`` geometrically for the first point with ``L_cm`` below the
    target and refined with ``brentq``. If ZN already meets the target,
    ``F = 1``. ``w_max`` caps the frequency grid of ``L_cm`` and of the
    stability verdict (default :func:`~toolkit.loop.stability.default_w_max`).

    Returns
    -------
    dict
        ``F``, ``Kc``, ``tauI``, ``gains`` (parallel ``(Kp, Ki, 0, ...)``),
        ``Lcm_db``, ``w_peak``, ``target_db``, ``stable`` (Nyquist verdict of
        the result) and ``zn`` (the :func:`ziegler_nichols_pi` dict).
    """
    p = plant.paired(pairing)
    n = p.shape[0]
    zn = ziegler_nichols_pi(p)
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


# ====================================================================== optimizers
def _bounds(problem):
    lo, hi = problem.bounds
    return np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)


class _Counter:
    """Budgeted, vectorized cost: counts evaluations, tracks the best, records history."""

    def __init__(self, problem, budget):
        self.problem = problem
        self.budget = budget
        self.nfev = 0
        self.x = None
        self.f = math.inf
        self.rows = []

    @property
    def remaining(self):
        return self.budget - self.nfev

    def __call__(self, X):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        k = max(0, min(X.shape[0], self.remaining))
        f = np.full(X.shape[0], np.inf)
        if k:
            f[:k] = clean_costs(self.problem.cost_batch(X[:k]), k)
            self.nfev += k
            i = int(np.argmin(f[:k]))
            if f[i] < self.f or self.x is None:
                self.x, self.f = X[i].copy(), float(f[i])
            self.rows.append((float(self.nfev), self.f))
        return f

    def history(self):
        return np.array(self.rows, dtype=float).reshape(-1, 2)


def de_baseline(problem, budget: int = DEFAULT_BUDGET, seed=None, popsize: int = 15,
                strategy: str = "best1bin", mutation=(0.5, 1.0), recombination: float = 0.7) -> OptimizeResult:
    """Differential evolution (``scipy.optimize.differential_evolution``) on the paper's box.

    Vectorized: each generation is one ``problem.cost_batch`` call with the
    population (scipy passes it as ``(d, S)``; it is transposed).
    ``polish=False``, ``tol=atol=0`` (no early convergence stop), Latin
    hypercube initialization, ``updating="deferred"`` (required by
    ``vectorized``), scipy's default strategy and constants.

    Budget: the population has ``S = m d`` members, ``d = 3n`` gains, with
    the multiplier ``m = clip(budget // (20 d), 1, popsize)`` (scipy's
    default 15 when the budget allows 20 generations, fewer members for
    small budgets), and ``maxiter = budget // S - 1`` generations after the
    initial one, so ``nfev = S (maxiter + 1) <= budget`` (within ``S`` of it).

    Parameters
    ----------
    problem : Problem
    budget : int
        Cost evaluations.
    seed : int or None
        Seeds ``numpy.random.default_rng`` passed to scipy as ``rng``; None
        draws fresh entropy, recorded in ``result.seed``.

    Returns
    -------
    OptimizeResult
        ``x, fun, nfev, nit, message, success, seed, history, algorithm="de",
        options``.
    """
    budget = check_budget(budget)
    rng, recorded = make_rng(seed)
    lo, hi = _bounds(problem)
    d = lo.size
    m = int(np.clip(budget // (20 * d), 1, popsize))
    S = max(5, m * d)
    if budget < 2 * S:
        raise ValueError(f"budget {budget} is less than two generations of {S} for differential evolution")
    maxiter = budget // S - 1
    cnt = _Counter(problem, budget)
    res = differential_evolution(lambda X: cnt(np.asarray(X).T), list(zip(lo, hi)), strategy=strategy,
                                 maxiter=maxiter, popsize=m, tol=0.0, atol=0.0, mutation=mutation,
                                 recombination=recombination, rng=rng, polish=False,
                                 init="latinhypercube", updating="deferred", vectorized=True)
    finite = math.isfinite(cnt.f)
    msg = f"{res.message} ({cnt.nfev} of {budget} evaluations)"
    return OptimizeResult(x=cnt.x.copy(), fun=cnt.f, nfev=cnt.nfev, nit=int(res.nit), message=msg,
                          success=bool(finite), seed=recorded, history=cnt.history(), algorithm="de",
                          options={"budget": budget, "popsize": m, "population": S, "maxiter": maxiter,
                                   "strategy": strategy, "mutation": mutation,
                                   "recombination": recombination, "polish": False, "tol": 0.0,
                                   "init": "latinhypercube", "updating": "deferred"})


def cmaes_baseline(problem, budget: int = DEFAULT_BUDGET, seed=None, sigma0: float = 2.0,
                   popsize: int | None = None, x0=None) -> OptimizeResult:
    """CMA-ES (Hansen's ``cma`` package) on the paper's box, ask/tell with ``cost_batch``.

    * box ``[-6, 6]`` per gain via cma's ``bounds`` option (its default
      ``BoundTransform``: every asked point is inside the box);
    * ``sigma0 = 2`` (one sixth of the box width), default population size
      ``4 + floor(3 ln d)`` (9 for ``d = 6``) unless ``popsize`` is given;
    * start point ``x0``: default drawn uniformly in the box from
      ``default_rng(seed)``;
    * the strategy is told ``log(1 + J)`` (``J >= 0``): rank preserving, so
      the CMA-ES update is unchanged, but its termination tests never see
      1e300-sized numbers; non-finite ``J`` is told as ``1e3``;
    * cma's own seed is ``seed mod (2**32 - 1) + 1`` (cma reads 0 as "seed
      from the clock"); the global ``numpy.random`` state that cma seeds and
      draws from is saved and restored around the run;
    * stops when the budget is used (the last generation is truncated: the
      points beyond the budget are not evaluated, and it is not told) or
      when cma's own termination criteria fire (``message`` says which).

    Returns
    -------
    OptimizeResult
        ``x, fun, nfev, nit, message, success, seed, history,
        algorithm="cmaes", options``.
    """
    import cma

    budget = check_budget(budget)
    rng, recorded = make_rng(seed)
    lo, hi = _bounds(problem)
    d = lo.size
    if x0 is None:
        x0 = lo + (hi - lo) * rng.random(d)
    x0 = np.clip(np.asarray(x0, dtype=float).ravel(), lo, hi)
    cma_seed = (int(recorded if recorded is not None else rng.integers(2 ** 31)) % (2 ** 32 - 1)) + 1
    opts = {"bounds": [lo.tolist(), hi.tolist()], "seed": cma_seed, "verbose": -9,
            "verb_disp": 0, "verb_log": 0}
    if popsize is not None:
        opts["popsize"] = int(popsize)
    state = np.random.get_state()
    try:
        cnt = _Counter(problem, budget)
        nit, restarts, stops = 0, 0, []
        center, width = (lo + hi) / 2, (hi - lo)
        while cnt.remaining > 0:
            # Restart (new start point, next seed) whenever cma stops on its own
            # criteria, so that every method gets the same evaluation budget.
            es = cma.CMAEvolutionStrategy(x0.tolist(), float(sigma0), dict(opts, seed=cma_seed + restarts))
            while cnt.remaining > 0:
                X = np.array(es.ask())
                k = min(X.shape[0], cnt.remaining)
                f = cnt(X)                      # evaluates the first k rows only
                if k < X.shape[0]:
                    break                       # truncated last generation: not told
                # Non-finite J (unstable loop) ranks worst, ordered by distance from the box
                # centre: a constant would read as flat fitness and stop cma at once.
                far = np.sum(((X - center) / width) ** 2, axis=1)
                told = np.where(np.isfinite(f), np.log1p(np.maximum(f, 0.0)), 1e3 + far)
                es.tell(list(X), told.tolist())
                nit += 1
                s = es.stop()
                if s:
                    stops.append(dict(s))
                    break
            restarts += 1
            x0 = lo + (hi - lo) * rng.random(d)
        restarts -= 1
        message = (f"Budget of {budget} cost evaluations exhausted after {restarts} restart(s)"
                   + (f" (cma stops: {stops})" if stops else "") + ".")
        popsize_used = int(es.popsize)
    finally:
        np.random.set_state(state)
    return OptimizeResult(x=cnt.x.copy(), fun=cnt.f, nfev=cnt.nfev, nit=nit, message=message,
                          success=bool(math.isfinite(cnt.f)), seed=recorded, history=cnt.history(),
                          algorithm="cmaes",
                          options={"budget": budget, "sigma0": float(sigma0), "popsize": popsize_used,
                                   "x0": x0, "bounds": (float(lo.min()), float(hi.max())),
                                   "cma_seed": cma_seed, "cma_version": cma.__version__})
