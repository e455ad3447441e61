"""Differential evolution (scipy's) with the package's optimizer signature and bookkeeping."""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult, differential_evolution

from .common import DEFAULT_BUDGET, BudgetedCost, Run, fill_doc

__all__ = ["de"]


@fill_doc
def de(fun, bounds, *, budget: int = DEFAULT_BUDGET, seed=None, callback=None, popsize: int = 15,
       strategy: str = "best1bin", mutation=(0.5, 1.0), recombination: float = 0.7, x0=None) -> OptimizeResult:
    """Differential evolution (:func:`scipy.optimize.differential_evolution`) on a box.

    Vectorized: each generation is one ``fun`` call with the population
    (scipy passes it as ``(d, S)``; it is transposed). ``polish=False``,
    ``tol=atol=0`` (no early convergence stop), Latin hypercube
    initialization, ``updating="deferred"`` (required by ``vectorized``),
    scipy's default strategy and constants.

    The population has ``S = max(5, m d)`` members with the multiplier
    ``m = clip(budget // (20 d), 1, popsize)`` (scipy's default 15 when the
    budget allows 20 generations, fewer members for small budgets), and
    ``maxiter = budget // S - 1`` generations follow the initial one, so
    ``nfev = S (maxiter + 1) <= budget`` (within ``S`` of it).

    Parameters
    ----------
    {signature_parameters}
    popsize, strategy, mutation, recombination
        As for :func:`scipy.optimize.differential_evolution` (``popsize`` is
        the largest multiplier ``m``).
    x0 : array_like, shape (d,), optional
        A start: it takes the place of the first member of the initial
        population (scipy's ``x0``, clipped to the box; to rounding, since scipy
        maps it to its unit cube and back). None: the Latin
        hypercube alone.

    Returns
    -------
    OptimizeResult
        ``x, fun, nfev, nit, message, success, seed, history, algorithm="de",
        options``.
    """
    run = Run("de", fun, bounds, budget, seed, callback, None, {})
    d = run.d
    m = int(np.clip(run.budget // (20 * d), 1, popsize))
    S = max(5, m * d)
    if run.budget < 2 * S:
        raise ValueError(f"budget {run.budget} is less than two generations of {S} for differential evolution")
    maxiter = run.budget // S - 1
    if x0 is not None:
        x0 = np.clip(np.asarray(x0, dtype=float).ravel(), run.lo, run.hi)
        if x0.size != d:
            raise ValueError(f"x0 must have {d} values, got {x0.size}")
    cost = BudgetedCost(run)
    caller = np.geterr()

    def evaluate(X):
        with np.errstate(**caller):  # the cost keeps the caller's floating-point error handling
            return cost(np.asarray(X).T)

    # scipy's convergence test takes the std and mean of the population's costs; with unstable
    # members (costs up to ~1e300) they overflow, and numpy would print a RuntimeWarning from
    # inside scipy. The test (std <= 0, as tol = atol = 0) is false with or without the
    # overflow, so ignoring it changes nothing.
    with np.errstate(over="ignore", invalid="ignore"):
        res = differential_evolution(evaluate, list(zip(run.lo, run.hi)), strategy=strategy,
                                     maxiter=maxiter, popsize=m, tol=0.0, atol=0.0, mutation=mutation,
                                     recombination=recombination, rng=run.rng, polish=False,
                                     init="latinhypercube", updating="deferred", vectorized=True, x0=x0,
                                     callback=None if callback is None else (lambda *_: cost.stopped))
    run.options = {"budget": run.budget, "popsize": m, "population": S, "maxiter": maxiter,
                   "strategy": strategy, "mutation": mutation, "recombination": recombination,
                   "polish": False, "tol": 0.0, "init": "latinhypercube", "updating": "deferred"}
    if not cost.stopped:
        run.stop = f"{res.message} ({run.nfev} of {run.budget} evaluations)"
    return cost.result(res.nit)
