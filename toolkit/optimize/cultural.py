"""Genetic-algorithm-based cultural algorithm, GACA (paper section III-C).

The **population space** is evolved by the genetic algorithm of
:mod:`toolkit.optimize.genetic` (same elitism, rank scaling, stochastic uniform selection,
crossover and crossover fraction, through :func:`toolkit.optimize.genetic.evolve`), with
its mutation and bound handling replaced by the influence of the
**belief space**, which holds

* normative knowledge: per-variable interval ``[nlo, nhi]`` spanned by the
  individuals accepted in the last generation;
* situational knowledge: the ``n_situational = 3`` best distinct individuals
  seen so far (exact duplicates are kept once).

Each generation (the initial population included), after evaluation:

1. **Acceptance** (:func:`accept`): ``ceil(accept_fraction * m)`` individuals,
   ``accept_fraction = 0.25``, drawn by stochastic uniform sampling on rank
   weights ``1/sqrt(rank)`` over the whole population (so the best quarter in
   expectation; a good individual may be drawn several times). Non-finite
   costs rank last but keep their weight; if no cost is finite, the belief
   space is left unchanged.
2. **Update** (:func:`normative_bounds`, :func:`update_situational`): the
   normative interval is *replaced* by the per-variable min and max of the
   accepted individuals, widened symmetrically (and kept inside the box)
   where it is narrower than ``min_width = 1e-8`` bound widths so that it is
   never degenerate; the situational set is merged with the population and
   its best ``n_situational`` kept.
3. **Influence** on the next generation:

   * mutation: the situational knowledge gives the exemplar, the normative
     knowledge the range of each variable. Default
     ``influence="situational"`` (:func:`situational_mutation`): each
     mutation child is ``b + step * mutation_scale * w * N(0, I)``, with
     ``b`` the situational best, ``w_j = nhi_j - nlo_j`` the normative width
     and ``mutation_scale = 0.5``; ``influence="directed"``
     (:func:`directed_mutation`): each coordinate of the parent moves towards
     the best, ``x_j + step * mutation_scale * w_j * |N(0, 1)| * sign(b_j - x_j)``
     (random sign where ``x_j = b_j``). ``step`` in ``(0, 1]`` is adapted
     after every generation exactly as the GA's
     (:class:`toolkit.optimize.genetic.AdaptiveStep`, ``adapt_factor = 0.85``: more than
     1/5 of the mutation children better than the parent whose place they
     take, larger; fewer, smaller);
   * every child, from crossover or mutation, is **forced back**
     (:func:`force_back`) into the region the normative knowledge dictates:
     each coordinate outside ``[nlo_j - m w_j, nhi_j + m w_j]`` (intersected
     with the box), ``m = margin = 0.5``, is resampled uniformly inside that
     interval (resampling rather than clipping, so that children do not pile
     up on its ends).

The paper gives none of these numbers except the 25 % acceptance; the GA
settings default to those of :func:`toolkit.ga` (blend crossover included).
``mutation_scale`` and ``margin`` were chosen on the 6-D sphere, Rosenbrock
and Rastrigin benchmarks; the margin is the one choice that goes beyond the
literal text: with ``margin = 0`` every child lies inside the hull of the
last accepted individuals, the next hull lies inside it, and the region can
only contract; it then collapses within a few generations, usually away
from the optimum. ``margin = 0.5`` lets the region follow the population;
``margin = 0`` remains available.

Three choices were made on the paper's plants (``studies/convergence.py``;
a run counts "above" when more than 1 % above the paper's mean; the runs
behind each choice are in the design notes, docs/design.md, "Operator
choices of the GA, ES and CA"):

* **Acceptance of non-finite individuals.** On Ogunnaike and Ray almost all
  of the box has an infinite cost; when the first finite individuals appear,
  drawing the accepted quarter among them alone gives a normative interval
  of one point, and the force-back region then holds the population there,
  so many runs end above. Ranking non-finite costs last, with weight, keeps
  the interval wide until a quarter of the population is finite.
* **Situational influence.** With the directed mutation, Ogunnaike and Ray
  runs can stall in the unstable region: the mutants only move towards the
  best, so nothing explores beyond it and the normative interval shrinks
  around a kink of the cost. Sampling around the best avoided those stalls.
* **Adaptive step**, shared with the GA: fewer runs end above at a given
  budget than with a fixed step.
"""

from __future__ import annotations

import numpy as np

from .common import DEFAULT_BUDGET, Run, fill_doc, rank_order, sus
from .genetic import AdaptiveStep, check_ga_options, evolve, mutation_successes
from scipy.optimize import OptimizeResult

__all__ = ["ca", "accept", "normative_bounds", "update_situational", "directed_mutation",
           "situational_mutation", "force_back", "force_back_region", "INFLUENCES"]


def accept(rng: np.random.Generator, f, fraction: float = 0.25) -> np.ndarray:
    """Indices of the accepted individuals: ``ceil(fraction * m)`` SUS draws on
    rank weights ``1/sqrt(rank)`` over the whole population, non-finite costs
    ranked last (empty if no cost is finite).

    Non-finite individuals keep their rank weight (unlike GA selection, where
    they get none): while fewer than ``fraction`` of the population have a
    finite cost, the accepted set, and so the normative interval, stays wide
    instead of collapsing onto the first one or two finite individuals found.
    """
    f = np.asarray(f, dtype=float)
    if not np.isfinite(f).any():
        return np.zeros(0, dtype=int)
    w = np.empty(f.size)
    w[rank_order(f)] = 1.0 / np.sqrt(np.arange(1, f.size + 1))
    return sus(rng, w / w.sum(), max(1, int(np.ceil(fraction * f.size))))


def normative_bounds(accepted, lo, hi, min_width: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Normative interval of the ``accepted`` individuals (rows), inside ``[lo, hi]``.

    Per-variable min and max; where narrower than ``min_width * (hi - lo)`` the
    interval is widened about its centre to that width and shifted back
    inside ``[lo, hi]``. It always contains every accepted individual that
    lies in the box.
    """
    accepted = np.atleast_2d(accepted)
    nlo, nhi = accepted.min(axis=0), accepted.max(axis=0)
    need = np.maximum(min_width * (hi - lo) - (nhi - nlo), 0.0)
    nlo, nhi = nlo - need / 2, nhi + need / 2
    shift = np.maximum(lo - nlo, 0.0) - np.maximum(nhi - hi, 0.0)
    return np.maximum(nlo + shift, lo), np.minimum(nhi + shift, hi)


def update_situational(S, fS, X, f, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Best ``size`` distinct rows of ``S`` and ``X`` (costs ``fS``, ``f``), best first.

    Rows of ``S`` come first, so an old individual wins a tie; exact duplicate
    rows are kept once; non-finite costs are kept only to fill the set.
    """
    pool, fpool = np.vstack([S, X]), np.concatenate([fS, f])
    _, first = np.unique(pool, axis=0, return_index=True)
    first = np.sort(first)
    keep = first[rank_order(fpool[first])[:size]]
    return pool[keep], fpool[keep]


def directed_mutation(rng: np.random.Generator, X, best, width, scale: float) -> np.ndarray:
    """Move every coordinate of ``X`` towards ``best`` by ``scale * width * |N(0, 1)|``
    (random direction where the coordinate already equals ``best``)."""
    direction = np.sign(best - X)
    direction = np.where(direction == 0, rng.choice([-1.0, 1.0], size=X.shape), direction)
    return X + direction * scale * width * np.abs(rng.standard_normal(X.shape))


def situational_mutation(rng: np.random.Generator, n: int, best, width, scale: float) -> np.ndarray:
    """``n`` points ``best + scale * width * N(0, I)``: Gaussian around the situational
    best, with the normative widths as per-coordinate scales."""
    best = np.asarray(best, dtype=float)
    return best + scale * np.asarray(width) * rng.standard_normal((n, best.size))


def force_back(rng: np.random.Generator, X, nlo, nhi) -> np.ndarray:
    """Resample uniformly in ``[nlo_j, nhi_j]`` each coordinate of ``X`` outside it."""
    outside = (X < nlo) | (X > nhi) | ~np.isfinite(X)
    return np.where(outside, nlo + (nhi - nlo) * rng.random(X.shape), X)


def force_back_region(nlo, nhi, lo, hi, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The interval children are forced into: ``[nlo, nhi]`` widened by
    ``margin`` times its width on each side, intersected with ``[lo, hi]``."""
    m = margin * (nhi - nlo)
    return np.maximum(nlo - m, lo), np.minimum(nhi + m, hi)


class _BeliefSpace:
    """Normative interval and situational set, updated from each evaluated population."""

    def __init__(self, run: Run, accept_fraction: float, n_situational: int, min_width: float,
                 margin: float):
        self.run, self.fraction, self.size = run, accept_fraction, n_situational
        self.min_width, self.margin = min_width, margin
        self.lo, self.hi = run.lo.copy(), run.hi.copy()
        self.region = (run.lo.copy(), run.hi.copy())
        self.S, self.fS = np.empty((0, run.d)), np.empty(0)

    def observe(self, pop, f) -> dict:
        """Acceptance and update from an evaluated population; the belief fields of the result."""
        idx = accept(self.run.rng, f, self.fraction)
        if idx.size:
            self.lo, self.hi = normative_bounds(pop[idx], self.run.lo, self.run.hi, self.min_width)
            self.region = force_back_region(self.lo, self.hi, self.run.lo, self.run.hi, self.margin)
        self.S, self.fS = update_situational(self.S, self.fS, pop, f, self.size)
        return {"belief": {"normative": (self.lo, self.hi), "region": self.region,
                           "situational": self.S, "situational_fun": self.fS,
                           "accepted": pop[idx]}}


#: Accepted values of ``influence``.
INFLUENCES = ("situational", "directed")


@fill_doc
def ca(fun, bounds, *, budget: int = DEFAULT_BUDGET, seed=None, pop_size: int = 50,
       callback=None, x0=None, elite_count: int = 2, crossover_fraction: float = 0.8,
       crossover: str = "blend", accept_fraction: float = 0.25, n_situational: int = 3,
       influence: str = "situational", mutation_scale: float = 0.5, adapt_factor: float = 0.85,
       margin: float = 0.5, min_width: float = 1e-8,
       target: float | None = None) -> OptimizeResult:
    """Minimise ``fun`` over a box with the GA-based cultural algorithm (GACA).

    Every child is forced into the force-back region, which lies in the box.

    Parameters
    ----------
    {common_parameters}
    pop_size, elite_count, crossover_fraction, crossover
        GA settings, as in :func:`toolkit.optimize.genetic.ga` (defaults 50, 2, 0.8,
        "blend").
    accept_fraction : float, default 0.25
        Fraction of the population accepted into the belief space.
    n_situational : int, default 3
        Size of the situational set (best distinct individuals seen so far);
        its best member is the exemplar of the mutation.
    influence : {"situational", "directed"}, default "situational"
        How the belief space makes the mutation children (see the module
        notes): ``"situational"``, Gaussian around the situational best with
        the normative widths as scales (:func:`situational_mutation`);
        ``"directed"``, each coordinate of the parent moved towards the best
        by a half-normal step of the normative width (:func:`directed_mutation`).
    mutation_scale : float, default 0.5
        Largest mutation step, as a multiple of the normative width.
    adapt_factor : float, default 0.85
        The step is ``step * mutation_scale * width`` with ``step`` in
        ``(0, 1]`` adapted once per generation by the success of the mutation
        children, as in the GA (:class:`toolkit.optimize.genetic.AdaptiveStep`).
    margin : float, default 0.5
        Children are forced back into the normative interval widened by
        ``margin`` times its width on each side (and intersected with the
        box); 0 is the literal reading of the paper (see the module notes).
    min_width : float, default 1e-8
        Smallest normative width, as a fraction of the bound width.

    Returns
    -------
    {common_returns}
        Here ``algorithm = "ca"``, with ``belief``: a dict with
        ``normative`` (``(nlo, nhi)``), ``region`` (the force-back interval the
        next children are put into), ``situational`` (rows, best first),
        ``situational_fun`` and ``accepted`` (the individuals accepted in the
        last generation, with repeats); and ``step_history`` (the step factor
        used in each generation, 1 for the initial population).
    """
    check_ga_options(pop_size, elite_count, crossover_fraction, crossover)
    if not 0.0 < accept_fraction <= 1.0:
        raise ValueError(f"accept_fraction must be in (0, 1], got {accept_fraction!r}")
    if not (isinstance(n_situational, (int, np.integer)) and n_situational >= 1):
        raise ValueError(f"n_situational must be a positive int, got {n_situational!r}")
    if influence not in INFLUENCES:
        raise ValueError(f"influence must be one of {INFLUENCES}, got {influence!r}")
    if not 0.0 < adapt_factor < 1.0:
        raise ValueError(f"adapt_factor must be in (0, 1), got {adapt_factor!r}")
    options = dict(pop_size=pop_size, elite_count=elite_count,
                   crossover_fraction=crossover_fraction, crossover=crossover,
                   accept_fraction=accept_fraction, n_situational=n_situational,
                   influence=influence, mutation_scale=mutation_scale,
                   adapt_factor=adapt_factor, margin=margin, min_width=min_width)
    run = Run("ca", fun, bounds, budget, seed, callback, target, options)
    belief = _BeliefSpace(run, accept_fraction, n_situational, min_width, margin)
    control = AdaptiveStep(adapt_factor)
    steps = [1.0]

    def mutate(parents, g, pool):
        scale = control.step * mutation_scale
        if influence == "situational":
            return situational_mutation(run.rng, parents.shape[0], belief.S[0],
                                        belief.hi - belief.lo, scale)
        return directed_mutation(run.rng, parents, belief.S[0], belief.hi - belief.lo, scale)

    def adapt(f_mutants, f_parents):
        steps.append(control.step)
        control.update(mutation_successes(f_mutants, f_parents))

    def observe(pop, f):
        return dict(belief.observe(pop, f), step_history=np.array(steps))

    evolve(run, pop_size=pop_size, x0=x0, elite_count=elite_count,
           crossover_fraction=crossover_fraction, crossover=crossover, mutate=mutate,
           repair=lambda kids: force_back(run.rng, kids, *belief.region),
           observe=observe, adapt=adapt)
    return run.result()
