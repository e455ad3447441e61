"""The cost restricted to stabilizing gains: what the optimizers minimize by default.

The paper's cost is a finite-horizon integral, so gains whose closed loop is
slowly unstable (a mode that grows, but only past the horizon ``T``) can have
a *lower* J than every stabilizing controller. This happens on the paper's
plants (Vinante-Luyben) and on the larger benchmarks (the 3 x 3 OLMR plant),
so an optimizer on the plain cost can return such gains; they are no answer
to the design problem (docs/design.md, "Stability guard").

:class:`StableCost` wraps :meth:`Problem.cost_batch <toolkit.Problem.cost_batch>`
and makes unstable gains infeasible -- lazily, because a stability verdict
(:func:`toolkit.stability.is_stable`) costs as much as many cost
evaluations. Only a point that would become the best so far is
checked: within each batch the candidates are visited in increasing J while
``J`` is below the lowest J seen at a stable point; unstable ones get the
penalty below, and the first stable one becomes the new incumbent. An optimizer that
returns its best evaluated point (all of ours do) therefore returns a stable
one, and the number of checks is the number of improvements plus the
rejections. Points with ``J > PRESUMED_UNSTABLE`` (1e20) are penalized
without a verdict (a response that has grown by ~1e9 over the horizon): the
guarantee is that the returned point is stable whenever some stable point
with a smaller J was evaluated. The verdict is deterministic, so a seeded
run is reproducible bit for bit.

Penalty
-------
A rejected point ``x`` whose plain cost is ``J`` gets (:meth:`StableCost.penalty`) ::

    UNSTABLE_COST * (1 + (ln(1 + J) + DISTANCE_WEIGHT * d) / LOG_SCALE)

with ``d = sqrt(mean_k ((x_k - c_k) / w_k)**2)``, the RMS distance of ``x``
from the centre ``c`` of the box ``problem.bounds`` in half-widths ``w``
(``J < 0`` counts as 0). It is worse than any stabilizing gains (their J is
far below :data:`UNSTABLE_COST`), and orders rejected points among
themselves by two signs of how far they are from stability. ``d``: with
all-zero gains the loop is open (stable plant) and small gains of the right
signs stabilize it. ``ln(1 + J)`` is the plain cost, which grows with the
growth rate of the response: for grossly unstable points (J of many orders
of magnitude) that term dominates, while for slowly unstable ones (J of the
order of the stable optimum, ``ln J ~ 10``) the distance does. Both terms
are needed at the study's budgets: with rejected points at ``+inf`` the
optimizer has nothing to descend on a plant whose finite-horizon optimum is
slowly unstable (OLMR), and with the distance alone it loses the plain
cost's guidance out of the unstable region (WB, OR); the runs behind this
choice are in the design notes, docs/design.md, "Stability guard".
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..stability import VerdictLog, is_stable, prepare, verdict_log

__all__ = ["StableCost", "UNSTABLE_COST", "STABILITY_MODES", "guarded_cost"]

#: What a tuning run may require of its controller: closed-loop stability, every mode settling
#: within the horizon (decay rate 1 / T), or nothing (the paper's plain cost).
STABILITY_MODES = ("require", "settle", "ignore")

#: Base cost of a rejected (unstable) point; below ``COST_CEILING`` (1e300) of the EAs.
UNSTABLE_COST = 1e250
#: ``ln(1 + J) / LOG_SCALE`` is the plain cost's share of the penalty (module notes).
LOG_SCALE = 1000.0
#: Points with a plain cost above this are penalized without a verdict: on the paper's plants
#: the stable optima are J = 2..2.3e4 and J > 1e20 means a response grown by ~1e9 over the
#: horizon. Saves most of the verdicts of a run's first generations, whose random gains are
#: mostly grossly unstable.
PRESUMED_UNSTABLE = 1e20
#: Weight of the distance from the box centre against ``ln(1 + J)`` in the penalty.
DISTANCE_WEIGHT = 2.0


class StableCost:
    """Vectorized cost ``(m, 3n) -> (m,)`` of ``problem`` with unstable gains made infeasible.

    Parameters
    ----------
    problem : Problem
        The compiled cost; ``problem.cost_batch(X, workers=workers)`` is called once a batch.
    workers : int, optional
        CasADi threads for each batch (default: the problem's).
    decay : float
        With ``decay > 0`` (1 / plant time unit) a point counts as stable only if every
        closed-loop mode decays at least as fast as ``exp(-decay t)``
        (:func:`toolkit.stability.nyquist_decay`); ``1 / T`` asks that the loop settle
        within the horizon the cost is measured over.

    Attributes
    ----------
    best : float
        Lowest J seen at gains verified stable (``inf`` before the first).
    best_x : ndarray or None
        Those gains.
    checks, rejected : int
        Stability verdicts computed, and how many said unstable.
    presumed : int
        Points penalized unchecked because ``J > PRESUMED_UNSTABLE``.
    cost_seconds, evaluations : float, int
        Wall time spent in ``problem.cost_batch`` and the points it evaluated.
    verdicts : toolkit.stability.VerdictLog
        The verdicts by the step that decided them, with their seconds.
    setup_seconds : float
        Seconds of :func:`toolkit.stability.prepare` at construction: the tables and library the
        verdicts share, which the first verdict would otherwise build.

    Notes
    -----
    The rule depends on the order of the batches (a point is checked only if
    it beats the incumbent), so one instance serves one optimizer run; it is
    picklable (its problem is) and carries its counters with it.
    """

    def __init__(self, problem, workers: int | None = None, decay: float = 0.0):
        self.problem = problem
        self.workers = workers
        self.decay = float(decay)
        self.best = math.inf
        self.best_x = None
        self.checks = 0
        self.rejected = 0
        self.presumed = 0
        self.cost_seconds = 0.0
        self.evaluations = 0
        self.verdicts = VerdictLog()
        # the verdicts' shared tables and library, built here rather than by the run's first verdict
        self.setup_seconds = prepare(problem, self.decay)
        lo, hi = (np.asarray(b, dtype=float) for b in problem.bounds)
        self._centre, self._half = 0.5 * (lo + hi), 0.5 * (hi - lo)

    def penalty(self, x, J: float = 0.0) -> float:
        """Cost given to a rejected point ``x`` whose plain cost is ``J`` (module notes, "Penalty").

        Parameters
        ----------
        x : array_like, shape (3n,)
            The rejected gains.
        J : float
            Their plain cost (negative values count as 0).

        Returns
        -------
        float
            ``UNSTABLE_COST * (1 + (ln(1 + J) + DISTANCE_WEIGHT * d) / LOG_SCALE)``, ``d`` the
            RMS distance of ``x`` from the box centre in half-widths.
        """
        d = np.sqrt(np.mean(((np.asarray(x, dtype=float) - self._centre) / self._half) ** 2))
        return float(UNSTABLE_COST * (1.0 + (math.log1p(max(float(J), 0.0)) + DISTANCE_WEIGHT * d) / LOG_SCALE))

    def __call__(self, X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        t0 = time.perf_counter()
        J = np.array(self.problem.cost_batch(X, workers=self.workers), dtype=float)
        self.cost_seconds += time.perf_counter() - t0
        self.evaluations += X.shape[0]
        with verdict_log() as log:
            for k in np.argsort(J, kind="stable"):       # inf and nan sort last
                if not J[k] < self.best:
                    break
                if J[k] > PRESUMED_UNSTABLE:
                    J[k] = self.penalty(X[k], J[k])
                    self.presumed += 1
                    continue
                self.checks += 1
                if is_stable(self.problem, X[k], self.decay):
                    self.best, self.best_x = float(J[k]), X[k].copy()
                    break
                J[k] = self.penalty(X[k], J[k])
                self.rejected += 1
        self.verdicts.merge(log)
        return J

    def stats(self) -> dict:
        """``{"checks", "rejected", "presumed", "best"}`` for the record of a run."""
        return {"checks": int(self.checks), "rejected": int(self.rejected), "presumed": int(self.presumed),
                "best": float(self.best) if math.isfinite(self.best) else None}

    def timings(self) -> dict:
        """Where the guarded cost's time went: ``{"cost": {"seconds", "evaluations"}, "guard": ...}``,
        ``guard`` the :meth:`VerdictLog.stats <toolkit.stability.VerdictLog.stats>` of its verdicts
        and ``setup_seconds``, the tables built before the run (:func:`toolkit.stability.prepare`)."""
        return {"cost": {"seconds": float(self.cost_seconds), "evaluations": int(self.evaluations)},
                "guard": {**self.verdicts.stats(), "setup_seconds": float(self.setup_seconds)}}


def guarded_cost(problem, mode: str, workers: int | None = None) -> StableCost | None:
    """The :class:`StableCost` of a stability mode (:data:`STABILITY_MODES`), None for ``"ignore"``.

    ``"require"``: plain closed-loop stability; ``"settle"``: ``decay = 1 / problem.horizon``.
    """
    if mode not in STABILITY_MODES:
        raise ValueError(f"stability must be one of {', '.join(STABILITY_MODES)}, got {mode!r}")
    if mode == "ignore":
        return None
    return StableCost(problem, workers=workers, decay=1.0 / problem.horizon if mode == "settle" else 0.0)
