"""CMA-ES (Hansen's ``cma`` package) with the package's optimizer signature and bookkeeping."""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult

from .common import DEFAULT_BUDGET, BudgetedCost, Run, fill_doc

__all__ = ["cmaes"]


@fill_doc
def cmaes(fun, bounds, *, budget: int = DEFAULT_BUDGET, seed=None, callback=None, sigma0: float = 2.0,
          popsize: int | None = None, x0=None) -> OptimizeResult:
    """CMA-ES on a box, ask/tell with one vectorized ``fun`` call per generation.

    * the box through cma's ``bounds`` option (its default ``BoundTransform``:
      every asked point is inside the box);
    * ``sigma0 = 2`` (one sixth of the paper's box width), cma's default
      population size ``4 + floor(3 ln d)`` (9 for ``d = 6``) unless
      ``popsize`` is given;
    * start point ``x0``: default drawn uniformly in the box from the run's
      generator;
    * the strategy is told ``log(1 + J)`` (``J >= 0``): rank preserving, so
      the CMA-ES update is unchanged, but its termination tests never see
      1e300-sized numbers; a non-finite ``J`` is told as ``1e3`` plus the
      squared scaled distance from the box centre (a constant would read as
      flat fitness and stop cma at once);
    * cma's own seed is ``seed mod (2**32 - 1) + 1`` (cma reads 0 as "seed
      from the clock"), plus the restart count; the global ``numpy.random``
      state that cma seeds and draws from is saved and restored around the run;
    * whenever cma stops on its own criteria it restarts from a new uniform
      point, so that the whole budget is used; the last generation is
      truncated to the budget and not told.

    Parameters
    ----------
    {signature_parameters}
    sigma0 : float
        Initial step size (box units).
    popsize : int, optional
        Population size (default cma's).
    x0 : array_like, shape (d,), optional
        First start point (clipped to the box).

    Returns
    -------
    OptimizeResult
        ``x, fun, nfev, nit, message, success, seed, history,
        algorithm="cmaes", options``.
    """
    import cma

    run = Run("cmaes", fun, bounds, budget, seed, callback, None, {})
    rng, recorded, lo, hi, d = run.rng, run.seed, run.lo, run.hi, run.d
    if x0 is None:
        x0 = lo + (hi - lo) * rng.random(d)
    x0 = np.clip(np.asarray(x0, dtype=float).ravel(), lo, hi)
    cma_seed = (int(recorded if recorded is not None else rng.integers(2 ** 31)) % (2 ** 32 - 1)) + 1
    opts = {"bounds": [lo.tolist(), hi.tolist()], "seed": cma_seed, "verbose": -9,
            "verb_disp": 0, "verb_log": 0}
    if popsize is not None:
        opts["popsize"] = int(popsize)
    cost = BudgetedCost(run)
    state = np.random.get_state()
    try:
        nit, restarts, stops = 0, 0, []
        center, width = (lo + hi) / 2, (hi - lo)
        while run.remaining > 0 and not cost.stopped:
            es = cma.CMAEvolutionStrategy(x0.tolist(), float(sigma0), dict(opts, seed=cma_seed + restarts))
            while run.remaining > 0 and not cost.stopped:
                X = np.array(es.ask())
                k = min(X.shape[0], run.remaining)
                f = cost(X)                     # evaluates the first k rows only
                if k < X.shape[0] or cost.stopped:
                    break                       # truncated last generation: not told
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
        popsize_used = int(es.popsize)
    finally:
        np.random.set_state(state)
    run.options = {"budget": run.budget, "sigma0": float(sigma0), "popsize": popsize_used,
                   "x0": x0, "bounds": (float(lo.min()), float(hi.max())),
                   "cma_seed": cma_seed, "cma_version": cma.__version__}
    if not cost.stopped:
        run.stop = (f"Budget of {run.budget} cost evaluations exhausted after {restarts} restart(s)"
                    + (f" (cma stops: {stops})" if stops else "") + ".")
    return cost.result(nit)
