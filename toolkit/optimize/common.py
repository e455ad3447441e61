"""Helpers shared by the evolutionary optimizers :func:`ga`, :func:`es` and :func:`ca`.

Conventions common to all three algorithms
------------------------------------------
* ``fun`` is vectorized: ``fun(X)`` with ``X`` of shape ``(m, d)`` returns ``m``
  costs. It is called once per generation with the whole batch of new
  individuals; individuals already evaluated (elites, surviving parents) are
  never re-evaluated, so ``nfev`` counts distinct evaluations exactly.
* Costs are minimised. A cost that is NaN, ``+-inf`` or larger in magnitude
  than :data:`COST_CEILING` is replaced by ``+inf`` as soon as it is returned
  (:func:`clean_costs`): it ranks worst, gets zero selection probability and
  never enters a mean, a standard deviation or a comparison as NaN.
* Individuals never leave the box. The GA and the ES fold children back by
  **reflection** at the walls (:func:`reflect`), which, unlike clipping, does
  not pile individuals up on the bounds; the cultural algorithm resamples
  them inside its normative region, itself inside the box. ``x0`` rows are
  reflected into the box.
* Randomness comes only from one :class:`numpy.random.Generator`
  (:func:`make_rng`); the same integer seed gives bit-identical runs.
* The budget counts individual evaluations; the last generation is truncated
  so that ``nfev <= budget`` exactly (:class:`Run`).
"""

from __future__ import annotations

import copy
import numbers
import re

import numpy as np

from scipy.optimize import OptimizeResult

__all__ = ["DEFAULT_BUDGET", "COST_CEILING", "make_rng", "check_bounds", "reflect",
           "clean_costs", "rank_order", "rank_scaling", "sus", "convex_crossover", "spread_shape",
           "initial_population", "check_budget", "fill_doc", "COMMON_PARAMETERS", "SIGNATURE_PARAMETERS",
           "COMMON_RETURNS", "Run"]

#: Default number of cost evaluations, the same for every algorithm: 8000.
#:
#: Chosen from the convergence curves of ``studies/convergence.py`` (runs of
#: each EA on each of the paper's plants, with the seeds ``studies/reproduce.py``
#: gives its units, so the first five runs are the paper study's) as the
#: smallest round number at which, on every plant and for every algorithm, both
#: the median and the mean over the runs of the best J are within 1 % of the
#: paper's Table III mean for that algorithm. On VL some runs meet the criterion
#: on slowly unstable gains, whose finite-horizon cost is lower than the stable
#: optimum (see :mod:`toolkit.optimize.stable_cost`). The per-plant budgets
#: behind the choice and the CPU time per evaluation are in the design notes
#: (docs/design.md, "Default budget").
DEFAULT_BUDGET = 8000

#: Costs with ``|J| > COST_CEILING`` (and NaN, +-inf) are treated as ``+inf``.
#: Kept close to the float limit on purpose: all selection is rank based, so a
#: huge finite cost cannot distort it, and the ordering among huge costs is
#: what leads the search out of the unstable region (random gains on the paper's
#: plants give J of many orders of magnitude above any stable optimum; a low
#: ceiling would make them all equal, +inf, and leave the search blind there).
COST_CEILING = 1e300


# ----------------------------------------------------------------- arguments
def make_rng(seed) -> tuple[np.random.Generator, int | None]:
    """Generator for ``seed`` and the integer to record in the result.

    Parameters
    ----------
    seed : int, None or numpy.random.Generator
        An int seeds ``default_rng(seed)``. ``None`` draws fresh entropy and
        records it, so that passing the recorded value back reproduces the run.
        A Generator is used as it is (and advanced); its state cannot be
        summarised by one integer, so None is recorded.

    Returns
    -------
    rng : numpy.random.Generator
    recorded : int or None
    """
    if isinstance(seed, np.random.Generator):
        return seed, None
    if seed is None:
        seed = int(np.random.SeedSequence().entropy)
    elif isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"seed must be a non-negative int, None or a numpy Generator, got {seed!r}")
    elif seed < 0:  # the right type, a wrong value
        raise ValueError(f"seed must be a non-negative int, got {seed}")
    seed = int(seed)
    return np.random.default_rng(seed), seed


def check_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` float vectors from either accepted form of ``bounds``.

    Parameters
    ----------
    bounds : (lower, upper) pair of length-d arrays, or sequence of d (lo, hi) pairs
        A 2 x d array (d != 2) is read as ``(lower, upper)``, a d x 2 array as
        ``d`` pairs. In the ambiguous 2 x 2 case, a pair whose first item is a
        numpy array is read as ``(lower, upper)`` and anything else (lists,
        tuples of numbers) as scipy-style ``(lo, hi)`` pairs.

    Raises
    ------
    ValueError
        Wrong shape, non-finite bounds or ``lower >= upper`` anywhere.
    """
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or 2 not in b.shape:
        raise ValueError(f"bounds must be (lower, upper) or a sequence of (lo, hi) pairs, "
                         f"got shape {b.shape}")
    as_pair = b.shape[1] != 2 or (b.shape[0] == 2 and isinstance(bounds[0], np.ndarray))
    lo, hi = (b[0], b[1]) if as_pair else (b[:, 0], b[:, 1])
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("bounds must be finite")
    if np.any(lo >= hi):
        raise ValueError("each lower bound must be smaller than its upper bound")
    return lo.copy(), hi.copy()


def check_budget(budget) -> int:
    """The budget as a positive int."""
    if isinstance(budget, bool) or not isinstance(budget, numbers.Integral) or budget < 1:
        raise ValueError(f"budget must be a positive int, got {budget!r}")
    return int(budget)


# ------------------------------------------------------------------- bounds
def reflect(X, lo, hi) -> np.ndarray:
    """Fold ``X`` into ``[lo, hi]`` by mirror reflection at the bounds.

    Repeated reflection (period ``2 (hi - lo)``), so any finite point, however
    far out, lands inside; points already inside are returned unchanged.
    Non-finite coordinates are replaced by the midpoint.
    """
    X = np.asarray(X, dtype=float)
    w = hi - lo
    y = np.mod(X - lo, 2 * w)
    y = np.where(y > w, 2 * w - y, y)
    out = np.where((X >= lo) & (X <= hi), X, lo + y)
    return np.where(np.isfinite(out), out, 0.5 * (lo + hi))


# -------------------------------------------------------------------- costs
def clean_costs(f, m: int) -> np.ndarray:
    """Costs as ``m`` floats, with NaN, ``+-inf`` and ``|J| > COST_CEILING`` set to ``+inf``."""
    f = np.asarray(f, dtype=float).reshape(-1)
    if f.size != m:
        raise ValueError(f"fun returned {f.size} costs for {m} individuals")
    return np.where(np.isfinite(f) & (np.abs(f) <= COST_CEILING), f, np.inf)


def rank_order(f) -> np.ndarray:
    """Indices sorting ``f`` best first; non-finite costs last, ties by position (stable)."""
    f = np.asarray(f, dtype=float)
    return np.argsort(np.where(np.isfinite(f), f, np.inf), kind="stable")


def rank_scaling(f) -> np.ndarray:
    """Selection probabilities by MATLAB's rank scaling (``fitscalingrank``).

    The individual of rank ``r`` (1 = best, ties broken by position) gets a
    weight ``1 / sqrt(r)``. Individuals with a non-finite cost get weight 0
    unless every cost is non-finite, in which case all weights are equal.
    The weights are normalised to sum to 1.
    """
    f = np.asarray(f, dtype=float)
    finite = np.isfinite(f)
    w = np.empty(f.size)
    w[rank_order(f)] = 1.0 / np.sqrt(np.arange(1, f.size + 1))
    if finite.any():
        w[~finite] = 0.0
    else:
        w[:] = 1.0
    return w / w.sum()


def sus(rng: np.random.Generator, p, n: int) -> np.ndarray:
    """Stochastic uniform sampling: ``n`` indices drawn with probabilities ``p``.

    One random start ``r ~ U(0, 1/n)`` and ``n`` equally spaced pointers
    ``r + k/n`` on the wheel of cumulative probabilities (Baker's SUS, MATLAB's
    ``selectionstochunif``). Index ``i`` is drawn ``floor(n p_i)`` or
    ``ceil(n p_i)`` times; indices with ``p_i = 0`` are never drawn. The
    indices come out in increasing order: shuffle them if order matters.
    """
    p = np.asarray(p, dtype=float)
    wheel = np.cumsum(p)
    wheel /= wheel[-1]
    pointers = (rng.random() + np.arange(n)) / n
    idx = np.searchsorted(wheel, pointers, side="right")
    return np.minimum(idx, np.flatnonzero(p > 0)[-1])


def convex_crossover(rng: np.random.Generator, p1, p2) -> np.ndarray:
    """Randomized real-valued crossover: per-coordinate random convex combination
    ``p1 + r (p2 - p1)`` with ``r ~ U(0, 1)`` drawn independently for every
    coordinate (MATLAB's ``crossoverintermediate`` with ratio 1)."""
    return p1 + rng.random(p1.shape) * (p2 - p1)


def spread_shape(X, lo, hi, floor: float = 1e-12) -> np.ndarray:
    """Per-coordinate spread of the rows of ``X``, relative to the box, normalised to
    geometric mean 1.

    ``s_j = r_j / exp(mean_k log r_k)`` with ``r_j = max(std_j(X) / (hi_j - lo_j), floor)``.
    Multiplying a step of ``sigma * (hi - lo)`` by ``s`` keeps its geometric-mean
    size and gives each coordinate the proportion the population spread has
    along it: a coordinate in which the population is ten times narrower (in
    box units) than in the others is mutated ten times less. On a uniform
    population ``s`` is close to 1 (an isotropic step); a single row or a
    population collapsed on every coordinate gives ``s = 1`` (every spread
    is at the floor).

    The ES and the GA's adaptive mutation use it to
    cope with badly scaled costs: on the PID-tuning costs the optimal gains
    differ by two orders of magnitude (integral gains ~0.002, proportional and
    derivative gains ~0.3 on Wood and Berry) and so do the widths of the
    valley along them (the Hessian at the optimum is badly conditioned in the
    raw gains and well conditioned after scaling the coordinates by their
    curvature).
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    r = np.maximum(X.std(axis=0) / (hi - lo), floor)
    return r / np.exp(np.mean(np.log(r)))


def initial_population(rng: np.random.Generator, lo, hi, n: int, x0=None) -> np.ndarray:
    """``n`` individuals: the rows of ``x0`` first (reflected into the bounds),
    the rest uniform in the box.

    Raises
    ------
    ValueError
        ``x0`` has the wrong number of columns or more than ``n`` rows.
    """
    X = lo + (hi - lo) * rng.random((n, lo.size))
    if x0 is not None:
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
        if x0.ndim != 2 or x0.shape[1] != lo.size:
            raise ValueError(f"x0 must have shape (k, {lo.size}), got {x0.shape}")
        if x0.shape[0] > n:
            raise ValueError(f"x0 has {x0.shape[0]} rows, more than the population size {n}")
        X[: x0.shape[0]] = reflect(x0, lo, hi)
    return X


# ------------------------------------------------------------ docstrings
#: The parameters every optimizer of :data:`toolkit.OPTIMIZERS` shares (its signature).
SIGNATURE_PARAMETERS = """\
fun : callable
    Vectorized cost: ``fun(X)``, ``X`` of shape ``(m, d)``, returns ``(m,)``
    costs. Called once per generation with all new individuals. NaN, +-inf
    and ``|J| > 1e300`` count as worst (+inf).
bounds : (lower, upper) or sequence of (lo, hi) pairs
    The search box; individuals never leave it.
budget : int, default DEFAULT_BUDGET (8000)
    Total number of cost evaluations; the last generation is truncated so
    that ``nfev <= budget`` exactly.
seed : int, None or numpy.random.Generator, default None
    Seed of the ``numpy.random.Generator``; the same int gives the same
    result bit for bit. The int to pass again is recorded in ``result.seed``.
callback : callable, optional
    ``callback(result_so_far)`` after every generation, the initial
    population included; returning True stops the run."""

#: The package's own EAs (GA, ES, CA) take two more.
COMMON_PARAMETERS = SIGNATURE_PARAMETERS + """
x0 : array_like, shape (k, d), optional
    Individuals placed first in the initial population (``k`` at most the
    population size; reflected into the bounds); the rest is uniform in the
    box.
target : float, optional
    Stop as soon as the best cost is ``<= target``."""

COMMON_RETURNS = """\
OptimizeResult
    ``x, fun, nfev, nit, message, success, seed, history, algorithm,
    options`` (a :class:`scipy.optimize.OptimizeResult`), plus
    ``population`` and ``population_fun`` (last population and its costs)."""


def fill_doc(func):
    """Decorator: put :data:`COMMON_PARAMETERS`, :data:`SIGNATURE_PARAMETERS` and :data:`COMMON_RETURNS` in
    place of ``{common_parameters}``, ``{signature_parameters}`` and ``{common_returns}`` at the start of
    a docstring line, with that line's indentation."""
    def fill(doc, key, text):
        return re.sub(r"^( *)\{%s\}" % key,
                      lambda m: "\n".join(m.group(1) + line if line else line
                                          for line in text.splitlines()),
                      doc, flags=re.M)

    doc = fill(func.__doc__, "common_parameters", COMMON_PARAMETERS)
    func.__doc__ = fill(fill(doc, "signature_parameters", SIGNATURE_PARAMETERS), "common_returns", COMMON_RETURNS)
    return func


# ------------------------------------------------------------- bookkeeping
class Run:
    """Budget, best-so-far, history, callback and result of one optimizer run.

    The algorithm calls :meth:`evaluate` once per generation with the batch of
    new individuals, then :meth:`end_generation`, and loops while
    :attr:`stop` is None. :meth:`result` builds the :class:`OptimizeResult`.

    Parameters
    ----------
    algorithm : str
        Name recorded in the result.
    fun, bounds, budget, seed, callback, target
        As documented for the optimizers.
    options : dict
        Algorithm settings actually used, recorded in ``result.options``
        (``budget`` and ``target`` are added).

    Attributes
    ----------
    stop : str or None
        None while the run goes on; the result's message once it must stop.
    nfev : int
        Cost evaluations so far (never more than the budget).
    x, f : ndarray, float
        Best point so far and its cost (first best wins ties).
    """

    CALLBACK_STOP = "Stopped by the callback."

    def __init__(self, algorithm: str, fun, bounds, budget, seed, callback, target, options):
        self.algorithm = algorithm
        self.fun = fun
        self.lo, self.hi = check_bounds(bounds)
        self.budget = check_budget(budget)
        self.rng, self.seed = make_rng(seed)
        self.callback = callback
        self.target = None if target is None else float(target)
        self.options = dict(options, budget=self.budget, target=self.target)
        self.nfev = 0
        self.x = 0.5 * (self.lo + self.hi)
        self.f = np.inf
        self.rows: list[tuple[float, float]] = []
        self.extra: dict = {}
        self.stop: str | None = None
        self.success = True

    @property
    def d(self) -> int:
        return self.lo.size

    @property
    def remaining(self) -> int:
        return self.budget - self.nfev

    def evaluate(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate as many rows of ``X`` as the budget allows (one call to ``fun``).

        Returns the evaluated rows and their cleaned costs; updates ``nfev``
        and the best so far (first best wins ties).
        """
        X = X[: max(self.remaining, 0)]
        if X.shape[0] == 0:
            return X, np.empty(0)
        f = clean_costs(self.fun(X.copy()), X.shape[0])
        self.nfev += X.shape[0]
        i = int(rank_order(f)[0])
        if f[i] < self.f:
            self.x, self.f = X[i].copy(), float(f[i])
        return X, f

    def end_generation(self, **extra) -> None:
        """Record a history row, store ``extra`` result fields, call the callback
        and decide whether to stop (sets :attr:`stop` to the message)."""
        self.rows.append((float(self.nfev), self.f))
        self.extra.update(extra)
        if self.callback is not None and self.callback(self.result()) is True:
            self.stop, self.success = self.CALLBACK_STOP, False
        elif self.target is not None and self.f <= self.target:
            self.stop = f"Target cost {self.target:g} reached."
        elif self.remaining <= 0:
            self.stop = f"Budget of {self.budget} cost evaluations exhausted."

    def result(self) -> OptimizeResult:
        """The result so far (also what the callback receives)."""
        message = self.stop or "In progress."
        finite = np.isfinite(self.f)
        if self.stop and not finite:
            message += " No finite cost was found."
        return OptimizeResult(
            x=self.x.copy(), fun=self.f, nfev=self.nfev, nit=max(len(self.rows) - 1, 0),
            message=message, success=bool(self.stop) and self.success and bool(finite),
            seed=self.seed, history=np.array(self.rows, dtype=float).reshape(-1, 2),
            algorithm=self.algorithm, options=dict(self.options),
            **copy.deepcopy(self.extra))


class BudgetedCost:
    """``fun`` of a :class:`Run` for a library optimizer (scipy's DE, cma) that calls the cost
    with whole generations: each call evaluates the rows the budget allows (the rest cost
    ``inf`` and are not counted) and ends one generation of the run.

    Parameters
    ----------
    run : Run
        The run whose budget, best-so-far, history and callback are kept.
    """

    def __init__(self, run: Run):
        self.run = run

    def __call__(self, X) -> np.ndarray:
        """Costs of the rows of ``X`` (shape ``(m, d)``): ``(m,)``, ``inf`` beyond the budget."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        f = np.full(X.shape[0], np.inf)
        _, fe = self.run.evaluate(X)
        if fe.size:
            if not self.run.rows and not np.isfinite(self.run.f):
                # the first generation found no finite cost: the best so far is the first point
                # evaluated (not the box centre, which the run has never evaluated)
                self.run.x = X[0].copy()
            f[: fe.size] = fe
            self.run.end_generation()
        return f

    @property
    def stopped(self) -> bool:
        """True once the run's callback asked to stop."""
        return self.run.stop == Run.CALLBACK_STOP

    def result(self, nit: int) -> OptimizeResult:
        """The run's result with the library's generation count and its stop reason alone as the
        message (recorded messages keep the form they always had).

        Parameters
        ----------
        nit : int
            Generations the library ran.

        Returns
        -------
        OptimizeResult
        """
        out = self.run.result()
        out.message, out.nit = self.run.stop, int(nit)
        return out
