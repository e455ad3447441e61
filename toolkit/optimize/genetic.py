"""Real-coded genetic algorithm in the style of MATLAB's ``ga`` (paper section III-A).

One generation, from a population of ``pop_size`` evaluated individuals:

1. **Elitism**: the ``elite_count = 2`` best individuals survive unchanged
   (and are not re-evaluated).
2. **Fitness scaling**: rank scaling, weight ``1/sqrt(rank)``
   (:func:`~toolkit.optimize.common.rank_scaling`); non-finite costs get weight 0.
3. **Selection**: stochastic uniform sampling (:func:`~toolkit.optimize.common.sus`)
   of the parents (the *mating pool*), which are then shuffled.
4. **Crossover**: ``round(crossover_fraction * (pop_size - elite_count))``
   children, ``crossover_fraction = 0.8``, each from two parents. Default
   ``"blend"`` (BLX-0.5, :func:`blend_crossover`): per coordinate
   ``p1 + r (p2 - p1)`` with ``r ~ U(-0.5, 1.5)``; ``"arithmetic"``:
   ``r ~ U(0, 1)`` (MATLAB's ``crossoverintermediate``); ``"scattered"``
   (MATLAB's default): each coordinate copied from either parent with
   probability 1/2.
5. **Mutation**: the remaining children are parents plus Gaussian noise.
   Default ``"adaptive"``: standard deviation
   ``step * mutation_scale * (ub_j - lb_j) * s_j`` along coordinate ``j``,
   where ``s`` is the shape of the mating pool (its spread per coordinate
   relative to the others, geometric mean 1,
   :func:`~toolkit.optimize.common.spread_shape`) and ``step`` in ``(0, 1]``
   starts at 1 and is adapted after every generation from its mutation
   children (:class:`AdaptiveStep`): divided by ``adapt_factor = 0.85`` when
   more than 1/5 of them beat their parent, multiplied by it when fewer do.
   ``"gaussian"``: MATLAB's ``mutationgaussian`` with its "shrink" schedule,
   standard deviation ``mutation_scale * (ub - lb) * (1 - shrink * g / G)``
   (``g`` generations completed, ``G`` the number the budget allows).
   ``mutation_scale = 0.1``.
6. Children are reflected into the bounds and evaluated in one call of ``fun``;
   the new population is the elites plus the children (generational
   replacement).

The paper does not give its GA settings. Population 50, elite count 2,
crossover fraction 0.8, rank scaling and stochastic uniform selection are
MATLAB's defaults. The operators were chosen on the paper's plants
(``studies/convergence.py``; the runs behind each choice are in the design
notes, docs/design.md, "Operator choices of the GA, ES and CA"):

* **Adaptive mutation.** For a problem with constraints MATLAB's ``ga``
  itself does not default to ``mutationgaussian`` but to an adaptive
  mutation (``mutationadaptfeasible``, "directions that are adaptive with
  respect to the last successful or unsuccessful generation"); the rule here
  is in that spirit, not a port of it. With the Gaussian shrink schedule the
  mutants are far too large for most of the run: on Wood and Berry, whose
  optimum has integral gains of ~0.002 in a valley ~0.001 wide along them,
  mutation children almost never improve on the population, and runs stop
  well above the optimum. The shape ``s`` gives the integral gains the small
  steps they need while the others keep large ones (the Hessian at the
  optimum is badly conditioned in the raw gains, well conditioned after
  scaling the coordinates by their curvature); the success rule keeps the
  mutants useful as the population closes in.
* **Blend crossover.** The convex combination shrinks a randomly mated
  population's variance to 2/3 at every generation, so the population
  collapses onto a point of the long curved valley of the PID costs and then
  crawls along it, and runs end above the paper's mean even with the
  adaptive mutation; BLX-0.5 keeps the spread along the valley (smaller
  ``alpha`` leaves more runs above).
* ``mutation_scale = 0.1`` instead of MATLAB's 1: one full bound width makes
  every mutant a near-uniform random point in the box.

The generation loop (:func:`evolve`) takes the mutation, its adaptation and
the repair of the children as functions so that the cultural algorithm
(:mod:`toolkit.optimize.cultural`) reuses it with belief-space influence.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .common import (DEFAULT_BUDGET, Run, convex_crossover, fill_doc, initial_population,
                         rank_order, rank_scaling, reflect, spread_shape, sus)
from scipy.optimize import OptimizeResult

__all__ = ["ga", "evolve", "blend_crossover", "BLEND_ALPHA", "select_parents", "make_children",
           "crossover_children", "mutation_successes", "generation_count", "AdaptiveStep",
           "CROSSOVERS", "MUTATIONS"]


def scattered_crossover(rng: np.random.Generator, p1, p2) -> np.ndarray:
    """Each coordinate from ``p1`` or ``p2`` with probability 1/2
    (MATLAB's ``crossoverscattered``)."""
    return np.where(rng.random(p1.shape) < 0.5, p1, p2)


#: ``alpha`` of the blend crossover (Eshelman and Schaffer's BLX-0.5).
BLEND_ALPHA = 0.5


def blend_crossover(rng: np.random.Generator, p1, p2, alpha: float = BLEND_ALPHA) -> np.ndarray:
    """BLX-alpha: per coordinate ``p1 + r (p2 - p1)`` with ``r ~ U(-alpha, 1 + alpha)``
    drawn independently per coordinate, i.e. uniform on the parents' interval
    widened by ``alpha`` times its length at both ends (Eshelman and Schaffer,
    1993). Unlike the convex combination (``alpha = 0``), which shrinks the
    variance of a randomly mated population to 2/3 of its value at every
    generation, ``alpha = 0.5`` slightly increases it (factor 7/6), so
    selection, not the operator, decides where the population contracts."""
    return p1 + (rng.random(p1.shape) * (1 + 2 * alpha) - alpha) * (p2 - p1)


#: Crossover operators by name: ``fn(rng, parents1, parents2) -> children``.
CROSSOVERS = {"blend": blend_crossover, "arithmetic": convex_crossover,
              "scattered": scattered_crossover}


def generation_count(budget: int, pop_size: int, n_children: int) -> int:
    """Generations after the initial population that ``budget`` allows (at least 1)."""
    return max(1, -(-(budget - pop_size) // n_children))


def select_parents(rng, f, n: int, crossover_fraction: float) -> tuple[np.ndarray, int]:
    """Indices of the parents of ``n`` children, and the number ``n_x`` of crossover children.

    ``2 n_x + (n - n_x)`` parents, ``n_x = round(crossover_fraction * n)``, drawn by
    stochastic uniform sampling on rank-scaled fitness and shuffled: the first
    ``n_x`` and the next ``n_x`` are the crossover pairs, the last ``n - n_x``
    the parents of the mutation children.
    """
    n_x = int(round(crossover_fraction * n))
    return rng.permutation(sus(rng, rank_scaling(f), n + n_x)), n_x


def make_children(rng, parents, n_x: int, crossover: str,
                  mutate: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Children of the drawn ``parents`` (see :func:`select_parents`): ``n_x`` by
    ``crossover`` of the pairs, then ``mutate(rest)``. No bound handling."""
    kids_x = CROSSOVERS[crossover](rng, parents[:n_x], parents[n_x:2 * n_x])
    return np.vstack([kids_x, mutate(parents[2 * n_x:])])


def crossover_children(rng, pop, f, n: int, crossover_fraction: float, crossover: str,
                       mutate: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``n`` children of the population ``pop`` with costs ``f`` (steps 2-5).

    Parents are drawn by stochastic uniform sampling on rank-scaled fitness and
    shuffled; the first ``round(crossover_fraction * n)`` children come from
    pairs of parents through ``crossover``, the others from ``mutate(parents)``.
    No bound handling is done here.
    """
    idx, n_x = select_parents(rng, f, n, crossover_fraction)
    return make_children(rng, pop[idx], n_x, crossover, mutate)


def mutation_successes(f_kids, f_parents) -> np.ndarray:
    """Outcome of each judged mutation: child strictly better than its parent.

    A mutation whose child and parent both have a non-finite cost is not
    judged (left out), so that a search still looking for its first finite
    cost does not count failures."""
    f_kids, f_parents = np.asarray(f_kids, float), np.asarray(f_parents, float)
    judged = np.isfinite(f_kids) | np.isfinite(f_parents)
    return (f_kids < f_parents)[judged]


class AdaptiveStep:
    """Mutation step size adapted once per generation from the mutation children.

    ``factor`` in ``(0, 1)``: after a generation in which more than
    ``target`` (1/5) of the judged mutation children beat their parent the
    step is divided by ``factor``, after one with fewer it is multiplied by
    it; it stays in ``[step_min, 1]`` and starts at 1. A generation without a
    judged mutation leaves it unchanged.
    """

    def __init__(self, factor: float, target: float = 0.2, step_min: float = 1e-8):
        self.factor, self.target, self.step_min = factor, target, step_min
        self.step = 1.0

    def update(self, success) -> None:
        success = np.asarray(success, bool)
        if success.size == 0:
            return
        rate = success.mean()
        if rate > self.target:
            self.step = min(self.step / self.factor, 1.0)
        elif rate < self.target:
            self.step = max(self.step * self.factor, self.step_min)


def evolve(run: Run, *, pop_size: int, x0, elite_count: int, crossover_fraction: float,
           crossover: str, mutate: Callable[[np.ndarray, int, np.ndarray], np.ndarray],
           repair: Callable[[np.ndarray], np.ndarray],
           observe: Callable[[np.ndarray, np.ndarray], dict] | None = None,
           adapt: Callable[[np.ndarray, np.ndarray], None] | None = None) -> None:
    """Run the generational GA loop until ``run.stop`` is set.

    Parameters
    ----------
    run : Run
        Budget, best-so-far and history bookkeeping (also holds the rng).
    mutate : callable ``(parents, g, pool) -> mutants``
        ``g`` = generations completed so far, ``pool`` = all the parents drawn
        for this generation (the mating pool, with repeats).
    repair : callable ``children -> children``
        Applied to all children before evaluation; must return points inside
        the bounds.
    observe : callable ``(population, costs) -> dict``, optional
        Called after every evaluation of a population (initial one included),
        before the callback; the returned fields are added to the result.
    adapt : callable ``(f_mutants, f_parents) -> None``, optional
        Called after every generation with the costs of its mutation children
        and of their parents.
    """
    rng = run.rng
    observe = observe or (lambda pop, f: {})
    pop, f = run.evaluate(initial_population(rng, run.lo, run.hi, pop_size, x0))
    run.end_generation(population=pop, population_fun=f, **observe(pop, f))
    g = 0
    while run.stop is None:
        n = min(pop_size - elite_count, run.remaining)
        idx, n_x = select_parents(rng, f, n, crossover_fraction)
        pool = pop[idx]
        kids = repair(make_children(rng, pool, n_x, crossover,
                                    lambda parents, g=g: mutate(parents, g, pool)))
        kids, fk = run.evaluate(kids)
        if adapt is not None:
            adapt(fk[n_x:], f[idx[n_x * 2:]])
        elite = rank_order(f)[:elite_count]
        pop, f = np.vstack([pop[elite], kids]), np.concatenate([f[elite], fk])
        g += 1
        run.end_generation(population=pop, population_fun=f, **observe(pop, f))


def check_ga_options(pop_size, elite_count, crossover_fraction, crossover) -> None:
    """Raise ValueError for inconsistent GA settings."""
    if not (isinstance(pop_size, (int, np.integer)) and pop_size >= 2):
        raise ValueError(f"pop_size must be an int >= 2, got {pop_size!r}")
    if not (isinstance(elite_count, (int, np.integer)) and 0 <= elite_count < pop_size):
        raise ValueError(f"elite_count must be an int in [0, pop_size), got {elite_count!r}")
    if not 0.0 <= crossover_fraction <= 1.0:
        raise ValueError(f"crossover_fraction must be in [0, 1], got {crossover_fraction!r}")
    if crossover not in CROSSOVERS:
        raise ValueError(f"crossover must be one of {sorted(CROSSOVERS)}, got {crossover!r}")


#: Mutation operators of :func:`ga`.
MUTATIONS = ("adaptive", "gaussian")


@fill_doc
def ga(fun, bounds, *, budget: int = DEFAULT_BUDGET, seed=None, pop_size: int = 50,
       callback=None, x0=None, elite_count: int = 2, crossover_fraction: float = 0.8,
       crossover: str = "blend", mutation: str = "adaptive", mutation_scale: float = 0.1,
       adapt_factor: float = 0.85, shrink: float = 1.0,
       target: float | None = None) -> OptimizeResult:
    """Minimise ``fun`` over a box with a real-coded, MATLAB-like genetic algorithm.

    Children are kept in the box by reflection at the bounds.

    Parameters
    ----------
    {common_parameters}
    pop_size : int, default 50
        Population size; each generation evaluates ``pop_size - elite_count``
        new individuals.
    elite_count : int, default 2
        Best individuals copied unchanged to the next generation.
    crossover_fraction : float, default 0.8
        Fraction of the non-elite children produced by crossover.
    crossover : {"blend", "arithmetic", "scattered"}, default "blend"
        ``"blend"``: BLX-0.5 (:func:`blend_crossover`); ``"arithmetic"``:
        per-coordinate random convex combination; ``"scattered"``: each
        coordinate from either parent with probability 1/2.
    mutation : {"adaptive", "gaussian"}, default "adaptive"
        ``"adaptive"``: Gaussian mutation of standard deviation
        ``step * mutation_scale * (ub - lb) * s`` with ``s`` the shape of the
        mating pool (its relative spread per coordinate, geometric mean 1)
        and ``step`` adapted once per generation by the success of the
        mutation children (:class:`AdaptiveStep`); ``"gaussian"``: fixed
        shrink schedule ``mutation_scale * (ub - lb) * (1 - shrink * g / G)``.
    mutation_scale : float, default 0.1
        Largest (adaptive) or initial (gaussian) standard deviation of the
        mutation, as a fraction of each bound width.
    adapt_factor : float, default 0.85
        Factor of the adaptive step (``"adaptive"`` only).
    shrink : float, default 1.0
        ``"gaussian"`` only: the mutation standard deviation is multiplied by
        ``1 - shrink * g / G`` at generation ``g`` of the ``G`` the budget
        allows.

    Returns
    -------
    {common_returns}
        Here ``algorithm = "ga"``, with ``step_history`` (``"adaptive"``: the
        step factor used in each generation, 1 for the initial population).
    """
    check_ga_options(pop_size, elite_count, crossover_fraction, crossover)
    if mutation not in MUTATIONS:
        raise ValueError(f"mutation must be one of {MUTATIONS}, got {mutation!r}")
    if not 0.0 < adapt_factor < 1.0:
        raise ValueError(f"adapt_factor must be in (0, 1), got {adapt_factor!r}")
    options = dict(pop_size=pop_size, elite_count=elite_count,
                   crossover_fraction=crossover_fraction, crossover=crossover,
                   mutation=mutation, mutation_scale=mutation_scale)
    if mutation == "adaptive":
        options.update(adapt_factor=adapt_factor)
    else:
        options.update(shrink=shrink)
    run = Run("ga", fun, bounds, budget, seed, callback, target, options)
    lo, hi = run.lo, run.hi
    width = hi - lo
    steps = [1.0]

    if mutation == "adaptive":
        control = AdaptiveStep(adapt_factor)

        def mutate(parents, g, pool):
            scale = control.step * mutation_scale * width * spread_shape(pool, lo, hi)
            return parents + scale * run.rng.standard_normal(parents.shape)

        def adapt(f_mutants, f_parents):
            steps.append(control.step)
            control.update(mutation_successes(f_mutants, f_parents))
    else:
        n_gen = generation_count(run.budget, pop_size, pop_size - elite_count)

        def mutate(parents, g, pool):
            scale = mutation_scale * width * max(1.0 - shrink * g / n_gen, 0.0)
            return parents + scale * run.rng.standard_normal(parents.shape)

        adapt = None

    evolve(run, pop_size=pop_size, x0=x0, elite_count=elite_count,
           crossover_fraction=crossover_fraction, crossover=crossover, mutate=mutate,
           repair=lambda kids: reflect(kids, lo, hi), adapt=adapt,
           observe=lambda pop, f: {"step_history": np.array(steps)} if adapt else {})
    return run.result()
