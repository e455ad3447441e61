"""Multi-membered evolution strategy (mu/rho + lambda) with the 1/5th success rule
(paper section III-B).

One generation, from ``mu`` evaluated parents:

1. **Recombination**: each of the ``lam`` offspring has ``rho = 2`` distinct
   parents drawn uniformly at random, recombined by a randomized real-valued
   crossover: per-coordinate random convex combination ``p1 + r (p2 - p1)``,
   ``r ~ U(0, 1)`` independently per coordinate.
2. **Mutation**: plus zero-mean Gaussian noise of standard deviation
   ``sigma * (ub_j - lb_j) / 12 * s_j`` along coordinate ``j``. ``sigma`` is a
   single strategy parameter shared by all individuals (the paper sets every
   individual's to the same 0.5 and adapts it with a population-wide rule). It
   is expressed in units of 1/12 of each bound width, so that on the paper's
   ``[-6, 6]`` gain box ``sigma`` is in gain units and ``sigma0 = 0.5`` means
   what the paper says; on another box it scales with the box. ``s`` is the
   **shape** of the step (``scaling="population"``, the default): the spread
   of the parents along each coordinate relative to the others, normalised to
   geometric mean 1 (:func:`~toolkit.optimize.common.spread_shape`). ``sigma``
   therefore sets the (geometric-mean) step length and the population its
   proportions; on the initial uniform population ``s ~ 1``.
   ``scaling="isotropic"`` (``s = 1``) is the literal reading.
3. Offspring are reflected into the bounds and evaluated in one call of ``fun``.
4. **1/5th success rule** (Rechenberg/Schwefel; the paper cites the modified
   rule of Greenwood and Zhu): a trial is one mutation, a success an offspring
   strictly better than the worse of its two parents (``success_parent =
   "worse"``; ``"better"``: than both). Trials are counted in
   offspring order across generations; after every ``n_trials = 9`` trials,
   with ``s`` successes among those 9: if ``s / 9 > 1/5`` (``s >= 2``),
   ``sigma /= c``; if ``s / 9 < 1/5`` (``s <= 1``), ``sigma *= c``; with
   ``c = 0.817`` (Schwefel's constant). Since a generation's offspring are
   evaluated as one batch with one ``sigma``, the updates falling due within a
   generation are applied together at its end; leftover trials carry over.
   A mutation whose offspring and reference parent (the one it must beat)
   both have a non-finite cost is **not a trial**: nothing can be judged from
   it (a success needs a finite cost; a failure would be counted although no
   finite cost was in reach).
   ``sigma`` is kept in ``[sigma_min, sigma_max] = [12e-8, 12]``, i.e. an
   absolute step between ``1e-8`` and ``1`` bound width.
5. **Plus selection**: the best ``mu`` of the ``mu + lam`` parents and
   offspring survive (ties favour parents).

Defaults: ``mu = lam = 30``, ``rho = 2``, ``sigma0 = 0.5``, ``n_trials = 9``,
``c = 0.817``, as in the paper.

Why the three departures from the literal text (chosen on the paper's plants
with ``studies/convergence.py``; the runs behind each are in the design notes,
docs/design.md, "Operator choices of the GA, ES and CA"):

* **Shape.** The PID costs are extremely badly scaled: the optimal integral
  gains are ~0.002 on Wood and Berry and the proportional and derivative
  gains ~0.3, the Hessian at the optimum is badly conditioned, and the
  search crawls along a long curved valley towards it. With one isotropic
  ``sigma`` the 1/5th rule shrinks ``sigma`` to the narrowest direction and
  the population then hardly moves along the others, so runs stop well
  above the optimum. Scaling the step by the parents' spread (the Hessian
  scaled by its diagonal is well conditioned) brings the runs to the
  optimum.
* **Non-finite trials.** On Ogunnaike and Ray almost all of the box gives an
  infinite cost; counted as failures, the inf offspring of inf parents
  would shrink ``sigma`` towards ``sigma_min`` before the first finite cost
  appears.
* **Success against the worse parent.** Counted against the better parent,
  a run can stall for good at a kink of the cost (seen on Ogunnaike and Ray,
  at unstable gains): no step size reaches a 1/5 success rate there, so
  ``sigma`` collapses while the population sits still, although a local
  search of moderate size started there reaches the optimum. An offspring of
  two parents beats the worse one far more often, which keeps ``sigma`` at
  the scale of the parents' spread. The price is a slower final contraction
  on smooth costs (e.g. the sphere).
"""

from __future__ import annotations

import numpy as np

from .common import (DEFAULT_BUDGET, Run, convex_crossover, fill_doc, initial_population,
                         rank_order, reflect, spread_shape)
from scipy.optimize import OptimizeResult

__all__ = ["es", "one_fifth_rule", "SIGMA_REFERENCE_WIDTH", "SCALINGS"]

#: ``sigma`` is measured in units of ``(ub - lb) / SIGMA_REFERENCE_WIDTH`` (the
#: paper's gain box ``[-6, 6]`` is 12 wide).
SIGMA_REFERENCE_WIDTH = 12.0

#: Accepted values of ``scaling``.
SCALINGS = ("population", "isotropic")


def one_fifth_rule(sigma: float, pending, successes, *, n_trials: int = 9, c: float = 0.817
                   ) -> tuple[float, np.ndarray]:
    """Apply the 1/5th success rule to the trials not yet used.

    Parameters
    ----------
    sigma : float
        Current strategy parameter.
    pending : ndarray of bool
        Outcomes of earlier trials not yet part of a complete window.
    successes : ndarray of bool
        Outcomes of the new trials, in order.
    n_trials : int
        Window length: ``sigma`` is updated once per ``n_trials`` trials.
    c : float
        For each complete window with success fraction ``> 1/5``,
        ``sigma /= c``; ``< 1/5``, ``sigma *= c``; exactly ``1/5``, unchanged.

    Returns
    -------
    sigma : float
        Updated strategy parameter (not clipped).
    pending : ndarray of bool
        Trials left over for the next call (fewer than ``n_trials``).
    """
    trials = np.concatenate([np.asarray(pending, bool), np.asarray(successes, bool)])
    k = trials.size // n_trials
    rate = trials[: k * n_trials].reshape(k, n_trials).mean(axis=1)
    factor = np.where(rate > 0.2, 1.0 / c, np.where(rate < 0.2, c, 1.0))
    return float(sigma * np.prod(factor)), trials[k * n_trials:]


@fill_doc
def es(fun, bounds, *, budget: int = DEFAULT_BUDGET, seed=None, mu: int = 30, lam: int = 30,
       sigma0: float = 0.5, callback=None, x0=None, n_trials: int = 9, c: float = 0.817,
       sigma_min: float = 1e-8 * SIGMA_REFERENCE_WIDTH, sigma_max: float = SIGMA_REFERENCE_WIDTH,
       scaling: str = "population", success_parent: str = "worse",
       target: float | None = None) -> OptimizeResult:
    """Minimise ``fun`` over a box with a (mu/2 + lambda) evolution strategy and the
    1/5th success rule (offspring are reflected into the box; see the module notes).

    Parameters
    ----------
    {common_parameters}
    mu : int, default 30
        Number of parents (>= 2); the initial population has ``mu``
        individuals, then each generation evaluates ``lam`` offspring.
    lam : int, default 30
        Number of offspring per generation.
    sigma0 : float, default 0.5
        Initial mutation strength, in units of ``(ub - lb) / 12`` (gain units
        on the paper's ``[-6, 6]`` box).
    n_trials : int, default 9
        Number of mutations between two applications of the 1/5th rule.
    c : float, default 0.817
        Step factor of the 1/5th rule (Schwefel).
    sigma_min, sigma_max : float, default 12e-8 and 12
        Limits of ``sigma`` (same units as ``sigma0``): ``1e-8`` and ``1``
        bound width.
    scaling : {"population", "isotropic"}, default "population"
        ``"population"``: the step along each coordinate is ``sigma`` times
        the parents' relative spread along it (geometric mean 1);
        ``"isotropic"``: the same ``sigma`` along every coordinate.
    success_parent : {"worse", "better"}, default "worse"
        A trial is a success when the offspring is strictly better than the
        worse (default: than at least one) or the better (than both) of its
        two parents.

    Returns
    -------
    {common_returns}
        Here ``algorithm = "es"``, with ``sigma`` (final),
        ``sigma_history`` (shape ``(nit + 1,)``: ``sigma0``, then the value
        after each generation) and ``success_history`` (fraction of
        successful trials in each generation, NaN for the initial population
        and for generations without a trial).
    """
    if not (isinstance(mu, (int, np.integer)) and mu >= 2):
        raise ValueError(f"mu must be an int >= 2 (two distinct parents per offspring), got {mu!r}")
    if not (isinstance(lam, (int, np.integer)) and lam >= 1):
        raise ValueError(f"lam must be a positive int, got {lam!r}")
    if not (sigma0 > 0 and 0 < sigma_min <= sigma_max and 0 < c < 1 and n_trials >= 1):
        raise ValueError("need sigma0 > 0, 0 < sigma_min <= sigma_max, 0 < c < 1, n_trials >= 1")
    if scaling not in SCALINGS:
        raise ValueError(f"scaling must be one of {SCALINGS}, got {scaling!r}")
    if success_parent not in ("worse", "better"):
        raise ValueError(f"success_parent must be 'worse' or 'better', got {success_parent!r}")
    options = dict(mu=mu, lam=lam, rho=2, sigma0=sigma0, n_trials=n_trials, c=c,
                   sigma_min=sigma_min, sigma_max=sigma_max, sigma_units="(ub - lb) / 12",
                   scaling=scaling, success_parent=success_parent)
    run = Run("es", fun, bounds, budget, seed, callback, target, options)
    rng, lo, hi = run.rng, run.lo, run.hi
    unit = (hi - lo) / SIGMA_REFERENCE_WIDTH

    P, fP = run.evaluate(initial_population(rng, lo, hi, mu, x0))
    sigma = float(np.clip(sigma0, sigma_min, sigma_max))
    sigmas, rates, pending = [sigma], [np.nan], np.zeros(0, bool)
    run.end_generation(population=P, population_fun=fP, sigma=sigma,
                       sigma_history=np.array(sigmas), success_history=np.array(rates))
    while run.stop is None:
        n = min(lam, run.remaining)
        i = rng.integers(P.shape[0], size=n)
        j = rng.integers(P.shape[0] - 1, size=n)
        j += j >= i
        step = sigma * unit * (spread_shape(P, lo, hi) if scaling == "population" else 1.0)
        kids = convex_crossover(rng, P[i], P[j]) + step * rng.standard_normal((n, run.d))
        kids, fk = run.evaluate(reflect(kids, lo, hi))
        f_par = (np.maximum if success_parent == "worse" else np.minimum)(fP[i], fP[j])
        success = fk < f_par
        judged = np.isfinite(fk) | np.isfinite(f_par)
        sigma, pending = one_fifth_rule(sigma, pending, success[judged], n_trials=n_trials, c=c)
        sigma = float(np.clip(sigma, sigma_min, sigma_max))
        pool, fpool = np.vstack([P, kids]), np.concatenate([fP, fk])
        keep = rank_order(fpool)[:mu]
        P, fP = pool[keep], fpool[keep]
        sigmas.append(sigma)
        rates.append(float(success[judged].mean()) if judged.any() else np.nan)
        run.end_generation(population=P, population_fun=fP, sigma=sigma,
                           sigma_history=np.array(sigmas), success_history=np.array(rates))
    return run.result()
