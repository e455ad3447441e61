"""Statistics of the final cost over independent runs: summaries, rank tests, success, verdicts.

Everything works on plain samples ``{algorithm: [final J of each run]}`` (one
plant at a time) and returns plain data (dicts, lists, floats), so that the
report (:mod:`toolkit.report.analysis`) and the tests use the same numbers.

* :func:`distribution` -- median, quartiles and IQR, min, max, mean and sample
  standard deviation (``ddof = 1``) of one sample. Non-finite costs (``inf``:
  a diverging closed loop) are kept: they rank above every finite cost, so the
  median and quartiles stay meaningful while the mean and standard deviation
  of such a sample are ``inf`` / None.
* :func:`holm` -- Holm--Bonferroni step-down adjusted p-values.
* :func:`pairwise_tests` -- two-sided Mann--Whitney U tests
  (:func:`scipy.stats.mannwhitneyu`, ``method="auto"``: exact for small samples
  without ties, otherwise the normal approximation with tie correction) between
  every pair of algorithms, with the Holm--Bonferroni correction over the
  family of all pairs of one plant.
* :func:`success_rate` -- the fraction of runs within ``SUCCESS_TOL`` (0.1 %)
  of the best cost known for the plant.
* :func:`most_effective` -- does "``candidate`` is the most effective" hold:
  lowest median among ``candidate`` and its rivals *and* significantly better
  (corrected ``p < alpha``, and the rank sum on the candidate's side) than
  each rival?
* :func:`plant_statistics` / :func:`study_statistics` -- all of it for one
  plant / every plant.
* :func:`best_at`, :func:`evaluations_to`, :func:`convergence_speed` -- from the runs'
  convergence histories: the best cost after a budget, the evaluations needed to come within
  a tolerance of the best known cost.
"""

from __future__ import annotations

import itertools
import math
from typing import Mapping, Sequence

import numpy as np

from ..plants.paper import ALGORITHMS as PAPER_ALGORITHMS

__all__ = ["ALPHA", "SUCCESS_TOL", "PAPER_EAS", "distribution", "holm", "mann_whitney", "pairwise_tests",
           "success_rate", "best_known", "most_effective", "best_by_median", "plant_statistics",
           "study_statistics", "CORRECTION", "best_at", "evaluations_to", "convergence_speed"]

#: Significance level of every test.
ALPHA = 0.05
#: A run is a success when ``J <= J_best + SUCCESS_TOL |J_best|`` (0.1 %).
SUCCESS_TOL = 1e-3
#: The paper's evolutionary algorithms, the rivals in its claim "CA was the most effective".
PAPER_EAS = PAPER_ALGORITHMS
#: How the p-values of one plant's family of pairwise tests are corrected.
CORRECTION = "Holm-Bonferroni"


def _array(values) -> np.ndarray:
    """Costs as floats; None and NaN (a missing or failed run) become ``+inf``."""
    a = np.array([math.inf if v is None else float(v) for v in values], dtype=float)
    a[np.isnan(a)] = math.inf
    return a


# ====================================================================== one sample
def _quantiles(a: np.ndarray, qs) -> list[float]:
    """NumPy's linear-interpolation quantiles of ``a``, ``+inf`` allowed: a quantile that puts
    any weight on an infinite order statistic is ``inf`` (NumPy would give NaN, even for zero
    weight)."""
    fin = a[np.isfinite(a)]
    if fin.size == a.size:
        return [float(v) for v in np.quantile(a, qs)]
    top = float(fin.max()) if fin.size else 0.0
    stand_in = abs(top) * 2.0 + 1.0   # above every finite value
    vals = np.quantile(np.where(np.isfinite(a), a, stand_in), qs)
    return [float(v) if v <= top else math.inf for v in vals]


def distribution(values) -> dict:
    """Summary of one sample of final costs.

    Parameters
    ----------
    values : iterable of float
        The final costs ``J`` of the runs (the cost's units); None and NaN (a missing or failed
        run) count as ``+inf``, ranked above every finite cost.

    Returns
    -------
    dict
        ``n``, ``n_finite``, ``median``, ``q25``, ``q75``, ``iqr`` (``q75 - q25``,
        NumPy's linear interpolation between order statistics; ``inf`` when
        the upper quartile is), ``min``, ``max``, ``mean`` (``inf`` if any
        cost is), ``std`` (sample, ``ddof = 1``; None for fewer than two runs
        or any non-finite cost). All None for an empty sample. Costs in the units of ``values``.

    Raises
    ------
    ValueError
        When a value is not a number.

    Examples
    --------
    >>> import toolkit
    >>> d = toolkit.distribution([3.0, 1.0, 2.0, float("inf")])
    >>> d["median"], d["q25"], d["iqr"], d["mean"], d["std"]
    (2.5, 1.75, inf, inf, None)
    """
    a = _array(values)
    keys = ("median", "q25", "q75", "iqr", "min", "max", "mean", "std")
    if a.size == 0:
        return {"n": 0, "n_finite": 0, **{k: None for k in keys}}
    fin = np.isfinite(a)
    q25, med, q75 = _quantiles(a, (0.25, 0.5, 0.75))
    iqr = q75 - q25 if math.isfinite(q75) else math.inf
    with np.errstate(invalid="ignore", over="ignore"):
        mean = float(np.mean(a)) if fin.all() else math.inf
        std = float(np.std(a, ddof=1)) if fin.all() and a.size > 1 else None
    if std is not None and not math.isfinite(std):
        std = None
    if not math.isfinite(mean):
        mean = math.inf
    return {"n": int(a.size), "n_finite": int(fin.sum()), "median": med, "q25": q25, "q75": q75, "iqr": iqr,
            "min": float(a.min()), "max": float(a.max()), "mean": mean, "std": std}


def best_known(*samples) -> float:
    """The lowest finite cost in any of the given iterables of costs.

    Parameters
    ----------
    *samples : iterable of float
        Costs ``J`` (None, NaN and ``inf`` are ignored).

    Returns
    -------
    float
        The lowest finite cost, in the units of the samples; ``inf`` if none is finite.

    Raises
    ------
    ValueError
        When a value is not a number.

    Examples
    --------
    >>> import toolkit
    >>> toolkit.best_known([3.0, None], [2.5, float("nan")])
    2.5
    """
    best = math.inf
    for s in samples:
        a = _array(s)
        a = a[np.isfinite(a)]
        if a.size:
            best = min(best, float(a.min()))
    return best


def success_rate(values, best: float, tol: float = SUCCESS_TOL, valid=None) -> float | None:
    """Fraction of ``values`` with ``J <= best + tol |best|``.

    Parameters
    ----------
    values : iterable of float
        The final costs of the runs (None and NaN count as ``+inf``: never a success).
    best : float
        The best cost known for the plant (see :func:`best_known`); it should come from every
        result available, the polished ones included, so that a success means "found the
        optimum", not "matched the others".
    tol : float
        Relative tolerance (a fraction of ``|best|``; default :data:`SUCCESS_TOL`, 0.1 %).
    valid : iterable of bool, optional
        One per value: a run with False is no success whatever its cost (e.g. a run whose
        controller is not closed-loop stable).

    Returns
    -------
    float or None
        The fraction of successful runs, in ``[0, 1]``; None for an empty sample or when
        ``best`` is None or not finite.

    Raises
    ------
    ValueError
        When ``valid`` has not one entry per value.

    Examples
    --------
    >>> import toolkit
    >>> toolkit.success_rate([1.0, 1.0005, 1.1, 1.0], best=1.0, valid=[True, True, True, False])
    0.5
    """
    a = _array(values)
    if a.size == 0 or best is None or not math.isfinite(best):
        return None
    ok = a <= best + tol * abs(best)
    if valid is not None:
        v = np.asarray([bool(x) for x in valid], dtype=bool)
        if v.size != a.size:
            raise ValueError(f"valid has {v.size} entries for {a.size} values")
        ok &= v
    return float(np.mean(ok))


# ====================================================================== tests
def holm(pvalues) -> np.ndarray:
    """Holm--Bonferroni adjusted p-values, in the order given.

    With the ``m`` p-values sorted ascending, ``p_(1) <= ... <= p_(m)``, the
    adjusted ``p~_(k) = max_{j <= k} min(1, (m - j + 1) p_(j))`` (Holm 1979);
    rejecting every hypothesis with ``p~ < alpha`` controls the family-wise
    error rate at ``alpha``.

    Parameters
    ----------
    pvalues : array_like of float
        The raw p-values of one family of tests (probabilities in ``[0, 1]``); NaN is treated
        as 1.

    Returns
    -------
    numpy.ndarray
        The adjusted p-values, shape ``(m,)``, in the order of ``pvalues``.

    Raises
    ------
    ValueError
        When a p-value is not a number.

    Examples
    --------
    >>> import toolkit
    >>> toolkit.holm([0.01, 0.04, 0.03]).round(4).tolist()
    [0.03, 0.06, 0.06]
    """
    p = np.asarray(pvalues, dtype=float).ravel()
    m = p.size
    if m == 0:
        return p.copy()
    p = np.where(np.isnan(p), 1.0, p)
    order = np.argsort(p, kind="stable")
    adj_sorted = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adj_sorted = np.maximum.accumulate(adj_sorted)
    out = np.empty(m)
    out[order] = adj_sorted
    return out


def mann_whitney(x, y) -> dict:
    """Two-sided Mann--Whitney U test of ``x`` against ``y`` (costs; lower is better).

    Exact for samples of at most 8 without ties, otherwise the normal approximation with tie
    correction (:func:`scipy.stats.mannwhitneyu`). ``+inf`` costs rank above every finite one.

    Parameters
    ----------
    x, y : iterable of float
        The final costs of two algorithms' runs (None and NaN count as ``+inf``).

    Returns
    -------
    dict
        ``U`` (the statistic of ``x``), ``p`` (two-sided, a probability), ``method`` ("exact"
        or "asymptotic"), ``prob_lower`` (the probability that a run of ``x`` ends below one of
        ``y``, ties counted half: ``1 - U / (n_x n_y)``) and ``lower`` (``"x"``, ``"y"`` or
        None: the side the ranks favour). Identical samples (all ties) give ``p = 1``; an empty
        sample gives every entry None.

    Raises
    ------
    ValueError
        When a value is not a number.

    Examples
    --------
    >>> import toolkit
    >>> r = toolkit.mann_whitney([1.0, 1.1, 1.2, 1.3], [2.0, 2.1, 2.2, 2.3])
    >>> r["U"], round(r["p"], 4), r["method"], r["lower"]
    (0.0, 0.0286, 'exact', 'x')
    """
    from scipy.stats import mannwhitneyu
    a, b = _array(x), _array(y)
    if a.size == 0 or b.size == 0:
        return {"U": None, "p": None, "method": None, "prob_lower": None, "lower": None}
    # scipy ranks +inf above every finite value; replace it by a finite stand-in above all
    # finite values so that the rank arithmetic never sees inf - inf
    both = np.concatenate([a, b])
    fin = both[np.isfinite(both)]
    big = (float(np.max(np.abs(fin))) * 2 + 1.0) if fin.size else 1.0
    a2, b2 = np.where(np.isfinite(a), a, big), np.where(np.isfinite(b), b, big)
    ties = np.unique(np.concatenate([a2, b2])).size < a2.size + b2.size
    method = "exact" if (not ties and max(a2.size, b2.size) <= 8) else "asymptotic"
    if np.all(np.concatenate([a2, b2]) == a2[0]):
        U, p = a2.size * b2.size / 2.0, 1.0
    else:
        res = mannwhitneyu(a2, b2, alternative="two-sided", method=method)
        U, p = float(res.statistic), float(res.pvalue)
    if not math.isfinite(p):
        p = 1.0
    prob_lower = 1.0 - U / (a2.size * b2.size)
    half = a2.size * b2.size / 2.0
    lower = "x" if U < half else ("y" if U > half else None)
    return {"U": U, "p": min(1.0, p), "method": method, "prob_lower": prob_lower, "lower": lower}


def pairwise_tests(samples: Mapping[str, Sequence[float]], alpha: float = ALPHA) -> list[dict]:
    """Mann--Whitney U tests between every pair of algorithms, Holm--Bonferroni corrected.

    The family is all ``k (k - 1) / 2`` pairs of the ``k`` algorithms in
    ``samples`` (one plant). Pairs are in the order of ``itertools.combinations``
    over the keys.

    Parameters
    ----------
    samples : mapping of str to sequence of float
        ``{algorithm: final costs of its runs}`` of one plant (:func:`mann_whitney`).
    alpha : float
        Significance level (a probability; default :data:`ALPHA`, 0.05).

    Returns
    -------
    list of dict
        ``a``, ``b``, ``n_a``, ``n_b``, ``median_a``, ``median_b``, ``U`` (of
        ``a``), ``p`` (raw, two-sided), ``p_holm``, ``method``,
        ``prob_a_lower``, ``better`` (``a``, ``b`` or None: the side the
        ranks favour, reported only when significant), ``significant``
        (``p_holm < alpha``), ``alpha`` and ``correction`` (:data:`CORRECTION`).

    Raises
    ------
    ValueError
        When a cost is not a number.

    Examples
    --------
    >>> import toolkit
    >>> rows = toolkit.pairwise_tests({"ga": [2.0, 2.1, 2.2, 2.3], "ca": [1.0, 1.1, 1.2, 1.3]})
    >>> [(r["a"], r["b"], round(r["p_holm"], 4), r["better"]) for r in rows]
    [('ga', 'ca', 0.0286, 'ca')]
    """
    names = list(samples)
    rows = []
    for a, b in itertools.combinations(names, 2):
        r = mann_whitney(samples[a], samples[b])
        rows.append({"a": a, "b": b, "n_a": len(samples[a]), "n_b": len(samples[b]),
                     "median_a": distribution(samples[a])["median"], "median_b": distribution(samples[b])["median"],
                     "U": r["U"], "p": r["p"], "method": r["method"], "prob_a_lower": r["prob_lower"],
                     "_lower": r["lower"]})
    adj = holm([r["p"] if r["p"] is not None else 1.0 for r in rows])
    for r, q in zip(rows, adj):
        lower = r.pop("_lower")
        r["p_holm"] = float(q)
        r["significant"] = bool(r["p"] is not None and q < alpha)
        r["better"] = (r["a"] if lower == "x" else r["b"] if lower == "y" else None) if r["significant"] else None
        r["alpha"] = alpha
        r["correction"] = CORRECTION
    return rows


def _test(tests, a, b) -> dict | None:
    for t in tests:
        if {t["a"], t["b"]} == {a, b}:
            return t
    return None


def best_by_median(summaries: Mapping[str, dict], tests: Sequence[dict], among: Sequence[str] | None = None) -> dict:
    """The algorithm with the lowest median (ties: the lower mean, then the order given) and
    whether it is significantly better than every other one of ``among``.

    Parameters
    ----------
    summaries : mapping of str to dict
        ``{algorithm: distribution}`` (:func:`distribution`: at least ``median`` and ``mean``).
    tests : sequence of dict
        The pairwise tests of those algorithms (:func:`pairwise_tests`).
    among : sequence of str, optional
        The algorithms compared (default every one of ``summaries``); names not in
        ``summaries`` are skipped.

    Returns
    -------
    dict
        ``algorithm`` (None if none is compared), ``median`` (its median cost),
        ``significant_vs`` (``{other: bool}``), ``significant_all`` (better than each other
        one after correction), ``strictly_lowest`` (no other median equal to it).

    Raises
    ------
    KeyError
        When a summary compared has no ``median`` or ``mean``, or a test no ``significant``
        or ``better``.

    Examples
    --------
    >>> import toolkit
    >>> s = {"ga": [2.0, 2.1, 2.2, 2.3], "ca": [1.0, 1.1, 1.2, 1.3]}
    >>> b = toolkit.best_by_median({a: toolkit.distribution(v) for a, v in s.items()}, toolkit.pairwise_tests(s))
    >>> b["algorithm"], b["median"], b["significant_all"]
    ('ca', 1.15, True)
    """
    names = [a for a in (among if among is not None else summaries) if a in summaries]
    if not names:
        return {"algorithm": None, "median": None, "significant_vs": {}, "significant_all": False,
                "strictly_lowest": False}

    def key(a):
        s = summaries[a]
        med = s["median"] if s["median"] is not None else math.inf
        mean = s["mean"] if s["mean"] is not None else math.inf
        return (med, mean, names.index(a))

    best = min(names, key=key)
    sig = {}
    for o in names:
        if o == best:
            continue
        t = _test(tests, best, o)
        sig[o] = bool(t is not None and t["significant"] and t["better"] == best)
    med = summaries[best]["median"]
    strictly = all((summaries[o]["median"] if summaries[o]["median"] is not None else math.inf) > med
                   for o in names if o != best)
    return {"algorithm": best, "median": med, "significant_vs": sig,
            "significant_all": bool(sig) and all(sig.values()), "strictly_lowest": bool(strictly)}


def most_effective(summaries: Mapping[str, dict], tests: Sequence[dict], candidate: str = "ca",
                   rivals: Sequence[str] = ("ga", "es"), alpha: float = ALPHA) -> dict:
    """Does "``candidate`` is the most effective" hold on one plant?

    It holds when the candidate's median final cost is strictly below each
    rival's *and* each two-sided Mann--Whitney test against a rival is
    significant after the Holm--Bonferroni correction (``p_holm < alpha``,
    ``tests`` from :func:`pairwise_tests`, whose family may include further
    algorithms) with the ranks favouring the candidate.

    Parameters
    ----------
    summaries : mapping of str to dict
        ``{algorithm: distribution}`` (:func:`distribution`).
    tests : sequence of dict
        The pairwise tests (:func:`pairwise_tests`).
    candidate : str
        The algorithm the claim is about (default the paper's ``"ca"``).
    rivals : sequence of str
        The algorithms it must beat (default the paper's ``("ga", "es")``).
    alpha : float
        Significance level (a probability; default :data:`ALPHA`).

    Returns
    -------
    dict
        ``holds``, ``candidate``, ``rivals``, ``lowest_median`` (strictly),
        ``median`` (the candidate's), ``rival_medians``, ``significant_vs``
        (``{rival: bool}``), ``p_holm`` (``{rival: float}``), ``alpha``, and
        ``reason`` (one line). ``holds`` is False, with the reason, when the candidate or a
        rival has no runs.

    Raises
    ------
    KeyError
        When a summary has no ``median``, or a test no ``p_holm`` or ``better``.

    Examples
    --------
    >>> import toolkit
    >>> s = {"ga": [2.0, 2.1, 2.2, 2.3], "es": [2.5, 2.6, 2.7, 2.8], "ca": [1.0, 1.1, 1.2, 1.3]}
    >>> v = toolkit.most_effective({a: toolkit.distribution(x) for a, x in s.items()}, toolkit.pairwise_tests(s))
    >>> v["holds"], v["reason"]
    (False, 'ca has the lowest median but is not significantly better than ga, es')
    """
    rivals = [r for r in rivals if r != candidate]
    if candidate not in summaries or any(r not in summaries for r in rivals):
        missing = [a for a in [candidate, *rivals] if a not in summaries]
        return {"holds": False, "candidate": candidate, "rivals": rivals, "lowest_median": False,
                "median": None, "rival_medians": {}, "significant_vs": {}, "p_holm": {}, "alpha": alpha,
                "reason": f"no runs of {', '.join(missing)}"}
    med = summaries[candidate]["median"]
    rmed = {r: summaries[r]["median"] for r in rivals}
    lowest = all(med is not None and m is not None and med < m for m in rmed.values())
    sig, pq = {}, {}
    for r in rivals:
        t = _test(tests, candidate, r)
        pq[r] = None if t is None else t["p_holm"]
        sig[r] = bool(t is not None and t["p_holm"] < alpha and t["better"] == candidate)
    holds = bool(lowest and all(sig.values()))
    if holds:
        reason = f"{candidate} has the lowest median and is significantly better than " + ", ".join(rivals)
    elif not lowest:
        beat = [r for r in rivals if rmed[r] is not None and med is not None and rmed[r] <= med]
        reason = f"{', '.join(beat)} has a median at or below {candidate}'s"
    else:
        ns = [r for r in rivals if not sig[r]]
        reason = f"{candidate} has the lowest median but is not significantly better than {', '.join(ns)}"
    return {"holds": holds, "candidate": candidate, "rivals": rivals, "lowest_median": bool(lowest),
            "median": med, "rival_medians": rmed, "significant_vs": sig, "p_holm": pq, "alpha": alpha,
            "reason": reason}


# ====================================================================== all of it
def _penalize(values, stable) -> list[float]:
    """``values`` with the runs whose controller is not stable set to ``inf`` (ranked last)."""
    return [float(v) if (v is not None and ok) else math.inf for v, ok in zip(_array(values), stable)]


def plant_statistics(samples: Mapping[str, Sequence[float]], best: float | None = None, alpha: float = ALPHA,
                     tol: float = SUCCESS_TOL, candidate: str = "ca", rivals: Sequence[str] = ("ga", "es"),
                     stable: Mapping[str, Sequence[bool]] | None = None) -> dict:
    """Summaries, success rates, pairwise tests and the verdicts of one plant.

    Parameters
    ----------
    samples : mapping
        ``{algorithm: final costs of its runs}`` (the cost's units).
    best : float, optional
        Best cost known for the plant (default: the best of ``samples``;
        pass the best over every result, polished ones included).
    alpha : float
        Significance level of the tests (a probability; default :data:`ALPHA`).
    tol : float
        Relative tolerance of a success (:func:`success_rate`; default :data:`SUCCESS_TOL`).
    candidate, rivals
        The claim checked (:func:`most_effective`).
    stable : mapping, optional
        ``{algorithm: closed-loop stability of each run's controller}``. A
        run counts as a success only when it is stable, and the same
        statistics are also computed with every unstable run's cost set to
        ``inf`` (``penalized``: an unstable controller ranked below every
        stable one, whatever its finite-horizon cost).

    Returns
    -------
    dict
        ``algorithms`` (``{a: distribution + success_rate + successes
        (+ unstable)}``), ``best_known``, ``tests`` (:func:`pairwise_tests`),
        ``verdict`` (:func:`most_effective` of ``candidate`` against
        ``rivals``), ``best_median`` (over all algorithms,
        :func:`best_by_median`), ``best_median_paper`` (over the paper's EAs
        present), ``alpha``, ``tol``, ``correction``; with ``stable`` also
        ``penalized`` (``algorithms``, ``tests``, ``verdict``, ``best_median``
        of the penalized costs).

    Raises
    ------
    KeyError
        When ``stable`` lacks an algorithm of ``samples``.
    ValueError
        When a cost is not a number, or a ``stable`` list has not one entry per run.

    Examples
    --------
    >>> import toolkit
    >>> s = {"ga": [2.0, 2.1, 2.2, 2.3], "es": [2.5, 2.6, 2.7, 2.8], "ca": [1.0, 1.1, 1.2, 1.3]}
    >>> st = toolkit.plant_statistics(s, best=1.0)
    >>> st["algorithms"]["ca"]["success_rate"], st["best_median"]["algorithm"], st["verdict"]["holds"]
    (0.25, 'ca', False)
    """
    if best is None:
        best = best_known(*samples.values())
    algs = {}
    for a, v in samples.items():
        d = distribution(v)
        ok = None if stable is None else stable[a]
        d["success_rate"] = success_rate(v, best, tol, ok)
        d["successes"] = None if d["success_rate"] is None else int(round(d["success_rate"] * d["n"]))
        if ok is not None:
            d["unstable"] = int(sum(not bool(x) for x in ok))
        algs[a] = d
    tests = pairwise_tests(samples, alpha)
    out = {"algorithms": algs, "best_known": best, "tests": tests,
           "verdict": most_effective(algs, tests, candidate, rivals, alpha),
           "best_median": best_by_median(algs, tests),
           "best_median_paper": best_by_median(algs, tests, [a for a in PAPER_EAS if a in algs]),
           "alpha": alpha, "tol": tol, "correction": CORRECTION}
    if stable is not None:
        pen = {a: _penalize(v, stable[a]) for a, v in samples.items()}
        palgs = {a: distribution(v) for a, v in pen.items()}
        ptests = pairwise_tests(pen, alpha)
        out["penalized"] = {"algorithms": palgs, "tests": ptests,
                            "verdict": most_effective(palgs, ptests, candidate, rivals, alpha),
                            "best_median": best_by_median(palgs, ptests)}
    return out


def study_statistics(samples_by_plant: Mapping[str, Mapping[str, Sequence[float]]],
                     best_by_plant: Mapping[str, float] | None = None, alpha: float = ALPHA,
                     tol: float = SUCCESS_TOL,
                     stable_by_plant: Mapping[str, Mapping[str, Sequence[bool]]] | None = None) -> dict:
    """:func:`plant_statistics` for every plant, plus the overall verdict.

    Parameters
    ----------
    samples_by_plant : mapping
        ``{plant: {algorithm: final costs of its runs}}``.
    best_by_plant : mapping, optional
        ``{plant: best cost known}`` (default, and for a plant missing: the best of its samples).
    alpha : float
        Significance level (a probability; default :data:`ALPHA`).
    tol : float
        Relative tolerance of a success (default :data:`SUCCESS_TOL`).
    stable_by_plant : mapping, optional
        ``{plant: {algorithm: closed-loop stability of each run}}`` (:func:`plant_statistics`'s
        ``stable``).

    Returns
    -------
    dict
        ``plants`` (``{plant: plant_statistics}``), ``holds_on`` (the plants where the verdict
        holds), ``claim_holds`` (True when it holds on every plant), ``alpha``, ``tol``,
        ``correction``; with ``stable_by_plant`` also ``penalized_holds_on`` and
        ``penalized_claim_holds`` for the penalized costs.

    Raises
    ------
    KeyError, ValueError
        As :func:`plant_statistics`.

    Examples
    --------
    >>> import toolkit
    >>> s = {"ga": [2.0] * 8, "es": [2.5] * 8, "ca": [1.0 + 0.01 * k for k in range(8)]}
    >>> out = toolkit.study_statistics({"WB": s})
    >>> out["holds_on"], out["claim_holds"]
    (['WB'], True)
    """
    plants = {}
    for p, s in samples_by_plant.items():
        best = None if best_by_plant is None else best_by_plant.get(p)
        st = None if stable_by_plant is None else stable_by_plant.get(p)
        plants[p] = plant_statistics(s, best, alpha, tol, stable=st)
    holds_on = [p for p, e in plants.items() if e["verdict"]["holds"]]
    out = {"plants": plants, "holds_on": holds_on,
           "claim_holds": bool(plants) and len(holds_on) == len(plants), "alpha": alpha, "tol": tol,
           "correction": CORRECTION}
    if stable_by_plant is not None:
        pen = [p for p, e in plants.items() if "penalized" in e and e["penalized"]["verdict"]["holds"]]
        out["penalized_holds_on"] = pen
        out["penalized_claim_holds"] = bool(plants) and len(pen) == len(plants)
    return out


# ------------------------------------------------------------------ convergence histories
def best_at(history, budget: float) -> float:
    """The best cost a run had found after ``budget`` evaluations.

    Parameters
    ----------
    history : sequence of (evaluations, best J so far)
        A run's convergence history (nondecreasing evaluations).
    budget : float
        Cost evaluations.

    Returns
    -------
    float
        The best cost recorded at or before ``budget`` evaluations (the cost's units); ``inf``
        before the first recorded point.

    Raises
    ------
    ValueError
        When ``history`` is not pairs of numbers.

    Examples
    --------
    >>> import toolkit
    >>> h = [(10, 5.0), (50, 3.0), (400, 2.0)]
    >>> toolkit.best_at(h, 5), toolkit.best_at(h, 100), toolkit.best_at(h, 400)
    (inf, 3.0, 2.0)
    """
    h = np.asarray(history, dtype=float).reshape(-1, 2)
    k = np.searchsorted(h[:, 0], float(budget), side="right") - 1
    return float(h[k, 1]) if k >= 0 else math.inf


def evaluations_to(history, target: float) -> float | None:
    """Evaluations a run needed for its best cost to reach ``target`` (None if it never did).

    Parameters
    ----------
    history : sequence of (evaluations, best J so far)
        As :func:`best_at`.
    target : float
        The cost to reach (the cost's units).

    Returns
    -------
    float or None
        The evaluations of the first recorded point at or below ``target``; None if none is.

    Raises
    ------
    ValueError
        As :func:`best_at`.

    Examples
    --------
    >>> import toolkit
    >>> [toolkit.evaluations_to([(20, 4.0), (700, 1.5)], J) for J in (4.0, 2.0, 1.0)]
    [20.0, 700.0, None]
    """
    h = np.asarray(history, dtype=float).reshape(-1, 2)
    hit = np.nonzero(h[:, 1] <= target)[0]
    return float(h[hit[0], 0]) if hit.size else None


def convergence_speed(histories: Sequence, best: float, tols=(1e-2, 1e-3), budgets=(1000, 2000, 8000),
                      penalty: float = 1e100) -> dict:
    """How fast the runs of one algorithm on one plant approach the best cost known.

    Parameters
    ----------
    histories : sequence of histories
        One per run: ``(evaluations, best J so far)`` pairs (:func:`evaluations_to`).
    best : float
        The best cost known for the plant (``J*``).
    tols : sequence of float
        Relative distances from ``J*``: a run has reached ``tol`` at ``J <= J* (1 + tol)``.
    budgets : sequence of int
        Evaluation counts at which the runs' best costs are summarized.
    penalty : float
        Costs at or above this are a guard's penalty (no stable point found yet), not a cost.

    Returns
    -------
    dict
        ``reach``: per tol, ``evaluations`` (per run, None if not reached), ``reached`` (runs)
        and ``median`` (of the runs that reached it; None if none); ``at``: per budget, the
        ``values`` per run, how many are ``feasible`` (finite, below ``penalty``), their ``mean``
        and sample ``std`` (None unless every run is feasible; std None for one run).

    Raises
    ------
    ValueError
        When a history is not pairs of numbers.

    Examples
    --------
    >>> import toolkit
    >>> hs = [[(10, 5.0), (50, 1.005)], [(10, 4.0), (80, 1.02), (300, 1.0)]]
    >>> c = toolkit.convergence_speed(hs, best=1.0, budgets=(100,))
    >>> c["reach"][0.01]["evaluations"], c["at"][100]["mean"]
    ([50.0, 300.0], 1.0125)
    """
    reach = {}
    for tol in tols:
        ev = [evaluations_to(h, best * (1 + tol) if best > 0 else best + tol * abs(best)) for h in histories]
        got = [e for e in ev if e is not None]
        reach[float(tol)] = {"evaluations": ev, "reached": len(got), "median": float(np.median(got)) if got else None}
    at = {}
    for b in budgets:
        v = np.array([best_at(h, b) for h in histories])
        ok = np.isfinite(v) & (v < penalty)
        fin = bool(np.all(ok))
        at[int(b)] = {"values": v.tolist(), "feasible": int(ok.sum()), "mean": float(np.mean(v)) if fin else None,
                      "std": float(np.std(v, ddof=1)) if fin and v.size > 1 else None}
    return {"reach": reach, "at": at}
