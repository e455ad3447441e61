"""Refinement of a robust tuning set from the controller's own worst models.

A controller tuned for the worst case over a finite set of models (16 random corners of a box, say)
is robust on those models, not on the box: a model between them, or towards a corner the set does
not hold, can cost more, or be unstable. :func:`toolkit.refine_robust` closes that gap the way MATLAB's
``systune`` does with model arrays: after the tuning it draws a *search sample* of the same box,
evaluates the controller on it, adds the worst search models to the tuning set and retunes from the
current controller, for a few rounds, until the search finds nothing worse than the set's own worst
case.

One round
---------
1. Draw the search sample: :meth:`ModelSet.box` of the set's box (its sizes and kinds), a
   Latin-hypercube sample (``search="lhs"``, as the validation draws) or random corners, of
   ``n_search`` models, with seed :func:`search_seed` ``(tuning seed, round)``: from the tuning
   seed, never a validation seed. Models no controller with integral action can stabilize are
   left out (:mod:`toolkit.plants.model_set`, "Excluded models").
2. Evaluate the controller ``x`` on it: every model's J through one
   :class:`~toolkit.loop.robust_problem.RobustProblem` of the search sample (one parametric library
   for the sample, as for the set) and every model's Nyquist verdict with exact delays
   (:func:`toolkit.is_stable`, with the decay of the stability mode: ``"settle"`` asks every mode to
   decay within the horizon).
3. Pick the models to add, at most ``add``: first the search models ``x`` does not stabilize (or
   on which a mode does not settle), the costliest first, then the stable ones whose J exceeds the
   set's worst J at ``x`` by more than the relative tolerance ``tol``, the costliest first. None:
   the refinement has converged (``converged``) and stops.
4. Append them to the set (:meth:`ModelSet.extended`), build the refined set's
   :class:`~toolkit.loop.robust_problem.RobustProblem` (same step, horizon, weights, set-points,
   aggregate, filter, backend) and retune from ``x`` (``retune``; default :func:`toolkit.tune`
   with ``x0=x``: the optimizer from the current controller, then the polish). The better of the
   retuned point and ``x`` on the refined set is kept (stable on every model first, then the lower
   aggregate). If neither is stable on every model of the refined set the refinement stops there
   (``stable_on_all`` False): the box holds models the controller cannot be made robust to from
   there.

At most ``rounds`` retunes; after the last one a final search checks it (so ``rounds`` retunes
cost ``rounds + 1`` searches). Every search seed, whether or not it added models, is in the
result's ``seeds`` and in the final set's :attr:`ModelSet.seeds`, which
:func:`toolkit.validate_robust` refuses as validation seeds.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np
from scipy.optimize import OptimizeResult

__all__ = ["refine_rounds", "RefineResult", "search_seed", "REFINE_ROUNDS", "SEARCH_MODELS", "REFINE_ADD",
           "REFINE_TOL", "SEARCH_SAMPLES"]

#: Default number of retunes.
REFINE_ROUNDS = 3
#: Default models of each search sample.
SEARCH_MODELS = 64
#: Default most models added per round.
REFINE_ADD = 4
#: A stable search model is "worse" when its J exceeds the set's worst J by more than this fraction.
REFINE_TOL = 1e-3
#: How a search sample draws from the box.
SEARCH_SAMPLES = ("lhs", "corners")


class RefineResult(OptimizeResult):
    """Result of :func:`toolkit.refine_robust`.

    Attributes
    ----------
    x : ndarray, shape (3n,)
        The refined controller.
    fun : float
        Its aggregate J over the final set.
    problem : RobustProblem
        The final set's problem (its ``models`` the refined set, with every search seed in
        :attr:`ModelSet.seeds`).
    models : ModelSet
        ``problem.models``.
    rounds : list of dict
        One per search (JSON-ready): ``round`` (0-based), ``search_seed``, ``search_drawn``,
        ``search_excluded``, ``search_evaluated``, ``set_size`` (models before this round's
        additions), ``set_worst_J`` (the set's worst J at the controller searched), ``search_worst_J``
        (the largest J over the stable search models, nan if none), ``search_worst_label``,
        ``unstable`` (search models not stabilized, or not settling), ``worse`` (search models
        unstable or above the set's worst J by more than ``tol``), ``added`` (per added model:
        ``index`` in the refined set, ``drawn_index`` in the search sample, 1-based, ``label``,
        ``J`` and ``stable`` at the controller searched), and for a round that retuned ``J_set``
        (the kept controller's aggregate over the refined set), ``J_nominal``, ``stable_on_all``,
        ``kept`` (``"retuned"`` or ``"previous"``) and ``retune`` (what ``retune`` reported);
        ``seconds`` (search) and ``retune_seconds``.
    added : list of dict
        Every added model (:attr:`ModelSet.added` of the final set).
    seeds : list of int
        The tuning set's seeds and every search seed.
    converged : bool
        The last search found nothing to add.
    stable_on_all : bool
        ``x`` is stable (settles, with ``"settle"``) on every model of the final set.
    message : str
        Why it stopped.
    wall_time : float
        Seconds.
    """


def search_seed(seed: int, round_: int) -> int:
    """The seed of search sample ``round_`` of a tuning set drawn with ``seed`` (0 for a set without one).

    A 63-bit value of :class:`numpy.random.SeedSequence` of ``(seed, round_)`` and a constant of this
    module: the same tuning seed gives the same searches, and no small seed a user would pick for a
    validation sample comes out.

    Parameters
    ----------
    seed : int or None
    round_ : int

    Returns
    -------
    int
    """
    ss = np.random.SeedSequence([0 if seed is None else int(seed), 0x5EA2C4, int(round_)])
    return int(ss.generate_state(1, np.uint64)[0] % np.uint64(2 ** 63))


def _like(problem, models, guard: bool = True):
    """A RobustProblem of ``models`` with ``problem``'s step, horizon, weights, set-points, aggregate, filter
    and (``guard``) guard models."""
    from ..loop.robust_problem import RobustProblem
    nom = problem.nominal
    return RobustProblem(models, step=nom.step, horizon=nom.horizon, weights=tuple(nom.weights),
                         setpoints=nom.setpoints, aggregate=problem.aggregate,
                         derivative_filter=nom.loop.derivative_filter, backend=nom.backend, workers=nom.workers,
                         guard_models=problem.guard_models if guard else None)


def _check(problem, x, rounds, n_search, add, tol, search, stability):
    from ..loop.robust_problem import RobustProblem
    from .stable_cost import STABILITY_MODES
    if not isinstance(problem, RobustProblem):
        raise ValueError(f"refinement needs a RobustProblem, got {type(problem).__name__}")
    if problem.models.kind == "list":
        raise ValueError("refinement draws search models from the set's box; a list of models has none")
    for name, v, low in (("rounds", rounds, 0), ("n_search", n_search, 1), ("add", add, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol < 0:
        raise ValueError(f"tol must be a non-negative number, got {tol!r}")
    if search not in SEARCH_SAMPLES:
        raise ValueError(f"search must be one of {', '.join(SEARCH_SAMPLES)}, got {search!r}")
    if stability not in STABILITY_MODES:
        raise ValueError(f"stability must be one of {', '.join(STABILITY_MODES)}, got {stability!r}")
    return problem.check_gains(x)


def _search(problem, x, kind, n, seed, decay):
    """``(search set, J per drawn model, verdict per drawn model)``: the controller on a search sample."""
    from ..stability import is_stable
    from ..plants.model_set import ModelSet
    ms = problem.models
    search = ModelSet.box(ms.nominal, ms.sizes, list(ms.sizes), sample=kind, n=n, seed=seed, pairing=ms.pairing)
    sp = _like(problem, search, guard=False)
    J = sp.model_costs(x)[1:] if len(search) > 1 else np.zeros(0)
    ok = np.array([bool(is_stable(loop, x, decay)) for loop in sp.loops[1:]], dtype=bool)
    return search, np.asarray(J, dtype=float), ok & np.isfinite(J)


def _worse(J, ok, worst, tol) -> list[int]:
    """Indices (0-based, into the drawn models) worse than the set: unstable first, then J above
    ``worst (1 + tol)``, each group the costliest first."""
    key = np.where(np.isfinite(J), J, np.inf)
    bad = [int(k) for k in np.argsort(-key, kind="stable") if not ok[k]]
    worse = [int(k) for k in np.argsort(-key, kind="stable") if ok[k] and J[k] > worst * (1.0 + tol)]
    return bad + worse


def refine_rounds(problem, x, retune, *, rounds: int = REFINE_ROUNDS, n_search: int = SEARCH_MODELS,
                  add: int = REFINE_ADD, tol: float = REFINE_TOL, search: str = "lhs",
                  stability: str = "require") -> RefineResult:
    """The rounds of :func:`toolkit.refine_robust` with a given ``retune(refined_problem, x) -> (gains, info)``.

    :func:`toolkit.refine_robust` (in :mod:`toolkit.optimize.tuning`, since its default retune is
    :func:`toolkit.tune`, which in turn calls it for ``tune(..., refine=)``) checks the arguments the
    same way and documents them; this is the algorithm of the module notes.
    """
    from ..stability import stable_on_all
    t0 = time.perf_counter()
    x = _check(problem, x, rounds, n_search, add, tol, search, stability)
    decay = 1.0 / problem.horizon if stability == "settle" else 0.0
    rp, log, converged, failed = problem, [], False, False
    base_seed = problem.models.seed
    for r in range(rounds + 1):
        t1 = time.perf_counter()
        s = search_seed(base_seed, r)
        drawn, J, ok = _search(rp, x, search, n_search, s, decay)
        Jset = rp.model_costs(x)
        worst = float(np.max(Jset))
        found = _worse(J, ok, worst, tol)
        picks = found[:add]
        good = np.flatnonzero(ok)
        kw = int(good[np.argmax(J[good])]) if good.size else None
        entry = {"round": r, "search_seed": s, "search_drawn": int(n_search), "search_excluded": len(drawn.excluded),
                 "search_evaluated": int(J.size), "set_size": rp.K, "set_worst_J": worst,
                 "search_worst_J": float(J[kw]) if kw is not None else math.nan,
                 "search_worst_label": None if kw is None else drawn.model_label(kw + 1),
                 "unstable": int(np.sum(~ok)), "worse": len(found),
                 "added": [{"index": rp.K + m, "drawn_index": int(k + 1), "label": drawn.model_label(k + 1),
                            "J": float(J[k]), "stable": bool(ok[k])} for m, k in enumerate(picks)]}
        log.append(entry)
        if not picks or r == rounds:
            if not picks:
                converged = True
            else:
                entry["added"] = []  # no retune left: the models stay out
            rp = copy.copy(rp)  # the same models, this search's seed recorded (not the caller's object)
            rp.models = rp.models.extended(drawn, [])
            entry["seconds"] = time.perf_counter() - t1
            break
        rp = _like(rp, rp.models.extended(drawn, [k + 1 for k in picks]))
        entry["seconds"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        x_new, info = retune(rp, x)
        x_new = rp.check_gains(x_new)
        cands = []
        for tag, g in (("retuned", x_new), ("previous", x)):
            J_all = rp.model_costs(g)
            agg = float(rp.cost(g))
            cands.append((not stable_on_all(rp, g, decay), agg if math.isfinite(agg) else math.inf, tag, g, J_all))
        bad, agg, tag, g, J_all = min(cands, key=lambda c: (c[0], c[1], c[2] != "retuned"))
        x = np.array(g, dtype=float)
        entry.update(J_set=agg, J_nominal=float(J_all[0]), stable_on_all=not bad, kept=tag, retune=info,
                     retune_seconds=time.perf_counter() - t2)
        if bad:
            failed = True
            break
    stable = bool(stable_on_all(rp, x, decay))
    if converged:
        msg = f"converged after {len(log) - 1} retune(s): the last search found nothing worse than the set"
    elif failed:
        msg = f"stopped in round {len(log) - 1}: no controller found stable on every model of the refined set"
    else:
        msg = f"{rounds} retune(s) done; the last search still found models worse than the set"
    return RefineResult(x=x, fun=float(rp.cost(x)), problem=rp, models=rp.models, rounds=log,
                        added=[dict(a) for a in rp.models.added], seeds=list(rp.models.seeds),
                        converged=converged, stable_on_all=stable, message=msg,
                        wall_time=time.perf_counter() - t0)
