"""Validation of fixed gains on plant models they were not tuned on: unstable count, worst and median J.

:func:`validate_robust` draws a fresh Latin-hypercube sample of the box of
multiplicative perturbations around a problem's nominal plant
(:meth:`toolkit.ModelSet.box` with ``sample="lhs"``), leaves out the models no
decentralized controller with integral action can stabilize (their count is
reported; :mod:`toolkit.plants.model_set`, "Excluded models") and, for every
other drawn model, computes the closed-loop verdict (:func:`toolkit.is_stable`,
Nyquist with exact delays) and ``J`` at the problem's step, horizon, weights
and set-points.

Conventions
-----------
* The sample is the *drawn* models only: the nominal plant, which every
  :class:`~toolkit.ModelSet` holds as its model 0, is not one of them (its J is
  reported separately as ``nominal_J``).
* ``worst_J`` and ``median_J`` are over the *stable* stabilizable models only:
  the finite-horizon J of an unstable loop measures how far it diverged by T,
  not how well it performs. Unstable models are counted (``unstable``), and
  ``worst_J_all`` is the largest J over every evaluated model.
* ``J`` is evaluated by :func:`toolkit.analysis.robustness.sampled_cost` (the
  one-step map folded on the CasADi VM): nothing is compiled per model, and the
  result equals :meth:`toolkit.Problem.cost` of that model to rounding. A
  perturbed delay that is not a multiple of the step is sampled exactly but
  first order in the step (:mod:`toolkit.loop.sampling`).
* The validation seed must differ from the tuning set's: given a
  :class:`~toolkit.RobustProblem` whose set was drawn with the same seed (or
  refined from a search sample drawn with it, :attr:`ModelSet.seeds`), or a
  ``tuning_seeds`` containing it, :func:`validate_robust` refuses.

The cost is one fold evaluation and one stability verdict per drawn model; the
result's ``wall_time`` says what it took.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..loop.graph import SampledLoop
from ..stability import is_stable
from ..plants.model_set import ModelSet, drawn_index, parameter_key
from .robustness import sampled_cost

__all__ = ["validate_robust", "VALIDATION_SAMPLES", "VALIDATION_PERTURB"]

#: Default number of held-out models.
VALIDATION_SAMPLES = 200
#: Default perturbed kinds (every gain and delay).
VALIDATION_PERTURB = ("gain", "delay")


def _base_problem(problem):
    """``(the nominal Problem, the seeds that shaped its tuning set)`` of a Problem or RobustProblem."""
    models = getattr(problem, "models", None)
    if isinstance(models, ModelSet):
        return problem.nominal, models.seeds
    return problem, ()


def _factors_json(factors: dict | None) -> dict | None:
    if factors is None:
        return None
    return {parameter_key(par): float(v) for par, v in factors.items()}


def validate_robust(problem, gains, size=0.2, perturb=VALIDATION_PERTURB, *, n: int = VALIDATION_SAMPLES,
                    seed: int = 1, tuning_seeds=(), decay: float = 0.0) -> dict:
    """Stability and cost of fixed ``gains`` on ``n`` held-out models around the nominal plant.

    Parameters
    ----------
    problem : Problem or RobustProblem
        Gives the nominal plant (perturbed before pairing), pairing, step,
        horizon, weights, set-points and derivative filter; of a
        :class:`~toolkit.RobustProblem` its nominal problem (and its set's seeds,
        :attr:`ModelSet.seeds`, which ``seed`` must differ from).
    gains : array_like, shape (3n,)
        The decentralized PID gains to validate.
    size : float or dict
        Relative size of the box (as :meth:`toolkit.ModelSet.box`).
    perturb : sequence of str or str
        Perturbed kinds: any of ``"gain"``, ``"delay"``, ``"lag"``.
    n : int
        Number of models drawn (Latin hypercube).
    seed : int
        Seed of the Latin-hypercube draw.
    tuning_seeds : iterable of int
        Seeds the tuning used (its set's and its search samples', e.g. a
        :func:`toolkit.refine_robust` result's ``seeds``); ``seed`` must not be among them
        (ValueError).
    decay : float
        If > 0 (1 / plant time unit), also count the stable models with a mode
        decaying more slowly than ``exp(-decay t)`` (``unsettled``; one more
        verdict per stable model).

    Returns
    -------
    dict
        ``seed``, ``sizes`` (kind -> relative size), ``perturb``, ``drawn`` (n),
        ``excluded`` (count of non-stabilizable models), ``excluded_reasons``,
        ``evaluated`` (stabilizable models), ``unstable`` (count among them),
        ``stable_on_all`` (no unstable evaluated model), ``worst_J`` / ``median_J``
        (over the stable ones; ``nan`` if none), ``worst_J_all`` (every evaluated
        model), ``worst_model`` (``index`` in the sample, 1-based, ``label``,
        ``factors`` as ``"i,j,kind" -> factor``, ``J``; the worst stable model, or
        None), ``J`` and ``stable`` (per evaluated model; ``stable``: the verdict and a finite J), ``model_index`` (their
        1-based indices in the draw), ``nominal_J``, ``decay`` and ``unsettled``
        (None unless ``decay > 0``), ``step``, ``horizon``, ``wall_time`` (s) and
        ``seconds_per_model``.

    Raises
    ------
    ValueError
        Bad gains, size, kinds, ``n`` or ``seed``, or a seed the tuning used.
    """
    base, set_seeds = _base_problem(problem)
    g = base.check_gains(gains)
    used = {int(s) for s in tuning_seeds if s is not None} | {int(s) for s in set_seeds}
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and int(seed) in used:
        raise ValueError(f"validation seed {int(seed)} is a seed the tuning used; choose another")
    if isinstance(decay, bool) or not isinstance(decay, (int, float)) or not math.isfinite(decay) or decay < 0:
        raise ValueError(f"decay must be a non-negative number, got {decay!r}")
    t0 = time.perf_counter()
    ms = ModelSet.box(base.plant, size, perturb, sample="lhs", n=n, seed=seed, pairing=base.pairing)
    h, T, Tf = base.step, base.horizon, base.loop.derivative_filter
    Js, stable, index, unsettled = [], [], [], 0
    for k in range(1, len(ms)):
        loop = SampledLoop(ms.plants[k].paired(ms.pairing), h, T, Tf, block=1)
        ok = bool(is_stable(loop, g))
        J = sampled_cost(loop, g, base.setpoints, base.weights)
        if ok and decay and not is_stable(loop, g, decay):
            unsettled += 1
        Js.append(J)
        stable.append(ok)
        index.append(drawn_index(ms.plants[k].name, k))
    J = np.asarray(Js, dtype=float)
    st = np.asarray(stable, dtype=bool)
    good = st & np.isfinite(J)
    worst = None
    if good.any():
        kk = int(np.flatnonzero(good)[np.argmax(J[good])])
        worst = {"index": int(index[kk]), "label": ms.model_label(kk + 1),
                 "factors": _factors_json(ms.factors[kk + 1]), "J": float(J[kk])}
    reasons = ms.describe()["excluded_reasons"]
    wall = time.perf_counter() - t0
    return {"seed": int(seed), "sizes": dict(ms.sizes), "perturb": list(ms.sizes), "drawn": int(n),
            "excluded": len(ms.excluded), "excluded_reasons": reasons, "evaluated": int(J.size),
            "unstable": int(np.sum(~good)), "stable_on_all": bool(good.all()),
            "worst_J": float(J[good].max()) if good.any() else math.nan,
            "median_J": float(np.median(J[good])) if good.any() else math.nan,
            "worst_J_all": float(np.max(np.where(np.isfinite(J), J, np.inf))) if J.size else math.nan,
            "worst_model": worst, "J": J.tolist(), "stable": good.tolist(), "model_index": index,
            "nominal_J": float(base.cost(g)), "decay": float(decay) if decay else None,
            "unsettled": int(unsettled) if decay else None, "step": float(h), "horizon": float(T),
            "wall_time": wall, "seconds_per_model": wall / max(1, int(n))}

