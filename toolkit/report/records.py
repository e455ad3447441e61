"""What the report sections share about study records: float coercion, relative differences and the run statistics per plant and algorithm
(:func:`run_statistics`) that the paper and the n x n sections both tabulate.

Pure functions (records in, plain data out); imports only :mod:`toolkit.plants` and
:mod:`toolkit.study` constants.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..plants import paper as paper
from ..plants.paper import ALGORITHMS
from ..study.store import as_float
# which runs may be "best": one rule for the tables and the study's robustness phase
from ..study.tuning_study import best_index as _best, may_be_best as _ok, plant_order

__all__ = ["NEAR", "cost_float", "rel_pct", "slowest_tau", "corner_parameters", "plant_order",
           "run_statistics"]

#: A run "reaches" the optimum when its J is within this relative distance.
NEAR = 0.01


# ================================================================== numbers
#: A record's cost as a float, None (JSON null: a non-finite value) as ``inf``: the one
#: :func:`toolkit.study.store.as_float` with ``default=inf``.
cost_float = functools.partial(as_float, default=math.inf)


def rel_pct(a, b):
    """``100 (a - b) / |b|``, or None when either is missing or not finite, or ``b`` is 0."""
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return 100.0 * (a - b) / abs(b)


def slowest_tau(rho, h):
    """The slowest closed-loop time constant ``-h / ln rho`` of a stable sampled loop of step ``h``
    (None if ``rho`` is unknown or ``rho >= 1``)."""
    if rho is None or not (0.0 < float(rho) < 1.0):
        return None
    return -float(h) / math.log(float(rho))


def corner_parameters(plant) -> int:
    """Number of parameters a worst case perturbs (nonzero gains and nonzero delays of ``plant``,
    as in :func:`toolkit.worst_case_cost`): the worst case has ``2 ** n`` corners."""
    return sum(1 + (el.delay > 0) for row in plant.elements for el in row if not el.is_zero)


# ================================================================== run statistics
def run_statistics(records: list[dict], *, stable_best: bool = False) -> dict:
    """Statistics per plant and algorithm of a study's unit records (what the tables, figures and
    macros of the paper and n x n sections show).

    Parameters
    ----------
    records : list of dict
        Unit records (:func:`toolkit.load_results`): ``plant``, ``algorithm``, ``run``, ``J``,
        ``J_polished``, ``gains``, ``polished_gains``, ``step``, ``horizon``, optionally
        ``stable``, ``stable_ea``, ``polish``, ``plant_name``, ``time_unit``.
    stable_best : bool
        A run whose controller is unstable (``stable_ea`` / ``stable`` False) is no "best" value:
        the best run, the best polished run, the optimum and the near-optimum counts are taken
        over the other runs (over all runs only when none is stable; the ``*_stable`` fields then
        say False). Means and standard deviations are over all runs either way.

    Returns
    -------
    dict
        ``{"plants": {plant: entry}, "order": [plant, ...], "stable_best": bool}``; an entry has
        ``algorithms`` (per algorithm: ``runs``, ``mean``, ``std`` (sample, ``ddof = 1``; None
        for a single run), ``min``, ``max``, best run and gains, polished best, verdicts, the
        paper's Table III values for a paper plant), ``optimum``, ``ea_best``, ``near_optimum``,
        ``polished_near_optimum``, counts of stable runs, ``lowest_mean``, ``highest_mean``,
        ``lowest_std``, ``step``, ``horizon``, ``time_unit`` and ``name``.
    """
    out = {"plants": {}, "order": plant_order(records), "stable_best": bool(stable_best)}
    for p in out["order"]:
        recs_p = [r for r in records if r["plant"] == p]
        entry = {"algorithms": {}, "units": len(recs_p)}
        for a in [a for a in ALGORITHMS if any(r["algorithm"] == a for r in recs_p)]:
            rs = sorted((r for r in recs_p if r["algorithm"] == a), key=lambda r: r["run"])
            J = np.array([cost_float(r["J"]) for r in rs])
            Jp = np.array([cost_float(r["J_polished"]) for r in rs])
            ib = _best(rs, J, "stable_ea", stable_best)
            ip = _best(rs, Jp, "stable", stable_best)
            fin = J[np.isfinite(J)]
            with np.errstate(over="ignore", invalid="ignore"):  # huge finite J: inf, without a warning
                std = float(np.std(J, ddof=1)) if fin.size == J.size and J.size > 1 else None
                mean = float(np.mean(J)) if fin.size == J.size else math.inf
            st = {
                "runs": len(rs),
                "mean": mean,
                "std": std,
                "min": float(J[ib]), "max": float(np.max(J)),
                "best_run": int(rs[ib]["run"]), "best_gains": list(rs[ib]["gains"]),
                "best_stable": rs[ib].get("stable_ea"),
                "polished_min": float(Jp[ip]), "polished_best_run": int(rs[ip]["run"]),
                "polished_best_gains": list(rs[ip]["polished_gains"]),
                "polished_best_stable": rs[ip].get("stable"),
                "polish_converged": int(sum(bool(r.get("polish", {}).get("success")) for r in rs)),
                "stable_runs": int(sum(r.get("stable") is True for r in rs)),
                "stable_ea_runs": int(sum(r.get("stable_ea") is True for r in rs)),
            }
            if p in paper.TABLE3:
                pm, ps = paper.TABLE3[p][a]
                st.update(paper_mean=pm, paper_std=ps, rel_mean_pct=rel_pct(st["mean"], pm))
            entry["algorithms"][a] = st
        algs = entry["algorithms"]
        ipol = _best(recs_p, [cost_float(r["J_polished"]) for r in recs_p], "stable", stable_best)
        best_pol = recs_p[ipol]
        entry["optimum"] = {"J": cost_float(best_pol["J_polished"]), "gains": list(best_pol["polished_gains"]),
                            "algorithm": best_pol["algorithm"], "run": int(best_pol["run"]),
                            "stable": best_pol.get("stable"),
                            "spectral_radius": best_pol.get("spectral_radius"),
                            "slowest_time_constant": best_pol.get("slowest_time_constant")}
        may_ea = [r for r in recs_p if not stable_best or _ok(r, "stable_ea")]
        entry["ea_best"] = min((cost_float(r["J"]) for r in may_ea), default=math.inf)
        Jopt = entry["optimum"]["J"]
        entry["near_optimum"] = {a: int(sum(cost_float(r["J"]) <= Jopt * (1 + NEAR) + 1e-300
                                            for r in may_ea if r["algorithm"] == a)) for a in algs}
        entry["polished_near_optimum"] = int(sum(cost_float(r["J_polished"]) <= Jopt * (1 + 1e-6)
                                                 for r in recs_p if not stable_best or _ok(r)))
        entry["stable_runs"] = int(sum(r.get("stable") is True for r in recs_p))
        entry["stable_ea_runs"] = int(sum(r.get("stable_ea") is True for r in recs_p))
        if algs:
            key_mean = lambda a: (algs[a]["mean"], algs[a]["min"])  # noqa: E731
            entry["lowest_mean"] = min(algs, key=key_mean)
            entry["highest_mean"] = max(algs, key=key_mean)
            with_std = [a for a in algs if algs[a]["std"] is not None]
            entry["lowest_std"] = min(with_std, key=lambda a: algs[a]["std"]) if with_std else None
        r0 = recs_p[0]
        entry.update(step=r0["step"], horizon=r0["horizon"], time_unit=r0.get("time_unit", ""),
                     name=r0.get("plant_name", p))
        out["plants"][p] = entry
    return out
