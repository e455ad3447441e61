"""One call from a problem to a tuned controller: an optimizer on the (guarded) cost, then the
Ipopt polish, then the stability verdicts of both points."""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.optimize import OptimizeResult

from .refine import REFINE_ADD, REFINE_ROUNDS, REFINE_TOL, SEARCH_MODELS, RefineResult, refine_rounds

__all__ = ["TuneResult", "tune", "refine_robust"]


class TuneResult(OptimizeResult):
    """Result of :func:`tune`: the final controller, the optimizer's and the polish's.

    Attributes
    ----------
    x : ndarray, shape (3n,)
        Final gains: the polished point when the polish improved on the
        optimizer's, else the optimizer's.
    fun : float
        J at ``x`` (the plain cost).
    x_ea, fun_ea : ndarray, float
        The optimizer's best gains and their plain J.
    nfev, nit : int
        The optimizer's cost evaluations and generations.
    history : ndarray, shape (nit + 1, 2)
        The optimizer's ``(evaluations so far, best cost so far)``.
    stable, stable_ea : bool
        Closed-loop verdicts (Nyquist with exact delays) of ``x`` and ``x_ea``.
    settled : bool
        ``x`` is stable and every closed-loop mode decays with a time constant
        of at most the horizon.
    message : str
        The optimizer's message.
    success : bool
        The optimizer's ``success``.
    method, seed, budget, stability : str, int, int, str
        What was asked.
    ea : OptimizeResult
        The optimizer's full result (``options`` and its own fields).
    polish : OptimizeResult or None
        :func:`toolkit.polish`'s result (None without a polish).
    improved : bool
        The polish's point was kept (finite and no worse than ``fun_ea``).
    guard : dict or None
        The stability guard's counters (:meth:`StableCost.stats`).
    wall_time : dict
        Seconds: ``ea``, ``polish``, ``total`` (with ``x0="nominal"`` also ``nominal``, the
        nominal tuning's, which ``total`` includes).
    breakdown : dict
        Where the time went (seconds; verdicts as
        :meth:`VerdictLog.stats <toolkit.stability.VerdictLog.stats>`): ``ea``
        (``seconds``, ``cost`` ``{"seconds", "evaluations"}``, ``guard`` the verdicts of the
        stability guard, None without it, ``other_seconds`` the optimizer itself),
        ``polish`` (``seconds``, ``verdicts``: the polish's own stability verdicts) and
        ``checks`` (``seconds``, ``verdicts``: the plain J of the optimizer's point and the
        final verdicts ``stable_ea``, ``stable``, ``settled``).
    x0 : ndarray or None
        The start the optimizer was given (``tune``'s ``x0``; the nominal result's gains for
        ``x0="nominal"``).
    fun_x0 : float or None
        The (plain) cost at ``x0``: for a RobustProblem its aggregate, e.g. the nominal optimum's
        worst J over the set.
    nominal : TuneResult or None
        With ``x0="nominal"``: the tuning of ``problem.nominal`` the run started from.

    For a :class:`~toolkit.loop.robust_problem.RobustProblem` (``fun`` and ``fun_ea`` are then
    its aggregate, ``stable`` and ``settled`` verdicts on every model), also:

    models : int
        The set's size (models tuned on, the nominal included).
    excluded : int
        Models of the set left out as not stabilizable (:class:`~toolkit.plants.model_set.ModelSet`).
    aggregate : str
        ``"max"`` or ``"mean"``.
    model_J : ndarray, shape (models,)
        Every model's J at ``x`` (model 0 the nominal).
    worst_model : int
        Index of the model with the largest J at ``x``.
    worst_model_label : str
        Its description (:meth:`ModelSet.model_label`).
    worst_J : float
        Its J.
    fun_nominal : float
        The nominal model's J at ``x`` (the price of robustness against a nominal tuning).
    refine : RefineResult or None
        With ``refine`` (:func:`toolkit.refine_robust`): the refinement of the tuning set from
        the controller's worst models (its ``rounds``, ``added`` models, ``seeds``, ``problem``
        of the final set); None without. ``x``, ``fun``, ``stable``, ``settled`` and the
        per-model fields above are then the refined controller's on the final set
        (``refine.problem``; ``models`` its size), while ``x_ea``, ``fun_ea``, ``polish`` and
        ``improved`` stay the first tuning's on the set given.
    """


def tune(problem, method: str = "ca", *, budget: int | None = None, seed=0, polish: bool = True,
         stability: str = "require", polish_options: dict | None = None,
         workers: int | None = None, x0=None, refine=None) -> TuneResult:
    """Tune a decentralized PID controller for ``problem``: optimizer, polish, verdicts.

    Parameters
    ----------
    problem : Problem or RobustProblem
        The plant, horizon, step and weights; its ``bounds`` are the box. A
        :class:`~toolkit.loop.robust_problem.RobustProblem` is tuned for its
        aggregate (worst case or mean) over its models, stable on every model
        (the guard and the polish require it), and polished by the epigraph NLP
        for the worst case (:func:`toolkit.polish`).
    method : str
        A key of :data:`toolkit.OPTIMIZERS`: ``"ga"``, ``"es"``, ``"ca"``
        (the paper's), ``"de"`` or ``"cmaes"``.
    budget : int, optional
        Cost evaluations of the optimizer (default :data:`DEFAULT_BUDGET`).
    seed : int, None or numpy.random.Generator
        The optimizer's seed; the same int gives the same result bit for bit.
    polish : bool
        Refine the optimizer's best with Ipopt (:func:`toolkit.polish`).
    stability : {"require", "settle", "ignore"}
        ``"require"``: the optimizer runs on :class:`StableCost` (unstable
        gains are infeasible) and the polish never crosses the stability
        boundary; ``"settle"``: the same with every closed-loop mode's time
        constant at most the horizon; ``"ignore"``: the paper's plain cost.
    polish_options : dict, optional
        Keyword arguments of :func:`toolkit.polish`: its own (``max_iter``,
        ``tol``, ``linear_solver``, ...) and Ipopt options by Ipopt's names
        (``acceptable_tol``, ``hsllib``, ...). Checked before the optimizer runs.
    workers : int, optional
        CasADi threads of each population evaluation (default all CPUs).
    x0 : array_like, shape (3n,), "nominal" or None
        A start inside the box, e.g. the nominal optimum for a robust tuning.
        Each optimizer takes it its own way (its ``x0`` keyword): the GA, ES
        and CA place it first in their initial population, DE puts it in place
        of its first initial member (scipy's ``x0``), CMA-ES centres its first
        search distribution on it (its restarts start uniformly, as without);
        the rest of the run, and its seed, are unchanged. An optimizer without
        an ``x0`` keyword is refused. ``"nominal"`` (a RobustProblem only):
        first tune ``problem.nominal`` with the same method, budget, seed,
        polish and stability, and start from its result (``nominal`` in the
        result; its evaluations are not counted in ``nfev``). None: the
        optimizer's own start, as before.
    refine : int, dict or None
        A RobustProblem only: after the tuning, refine its set from the controller's own worst
        models (:func:`toolkit.refine_robust`): an int is the most retunes (``rounds``), a dict
        :func:`toolkit.refine_robust`'s keywords (``rounds``, ``n_search``, ``add``, ``tol``,
        ``search``). Each retune is this call's method, budget, seed, polish, stability and
        polish options, started from the current controller. None or 0: no refinement.

    Returns
    -------
    TuneResult
        See :class:`TuneResult`.

    Raises
    ------
    ValueError
        For an unknown method or stability mode, a bad budget, polish
        options Ipopt refuses (one line naming the option or linear solver),
        or a bad ``x0`` (wrong length, not finite, outside the box, ``"nominal"``
        for a plain Problem, an optimizer that takes no start), ``refine`` for a plain
        Problem or a set without a box, or a bad ``refine`` option.
    """
    from ..stability import is_stable, verdict_log
    from . import OPTIMIZERS
    from .common import DEFAULT_BUDGET, check_budget
    from .ipopt_polish import check_polish_options
    from .ipopt_polish import polish as _polish
    from .stable_cost import guarded_cost

    if method not in OPTIMIZERS:
        raise ValueError(f"unknown algorithm {method!r}; choose one of {', '.join(OPTIMIZERS)}")
    budget = check_budget(DEFAULT_BUDGET if budget is None else budget)
    guard = guarded_cost(problem, stability, workers=workers)  # raises on an unknown mode
    if polish:  # a bad Ipopt option fails now, not after the optimizer's budget
        polish_options = check_polish_options(polish_options)
    decay = 0.0 if guard is None else guard.decay
    start = _check_start(problem, OPTIMIZERS[method], method, x0)
    refine = _check_refine(problem, refine)

    plain = {"seconds": 0.0, "evaluations": 0}

    def fun(X):
        if guard is not None:
            return guard(X)
        t0 = time.perf_counter()
        J = problem.cost_batch(X, workers=workers)
        plain["seconds"] += time.perf_counter() - t0
        plain["evaluations"] += np.atleast_2d(X).shape[0]
        return J

    t_start = time.perf_counter()
    nominal, t_nominal = None, 0.0
    if isinstance(start, str):  # "nominal": tune the nominal model first, start from its result
        nominal = tune(problem.nominal, method, budget=budget, seed=seed, polish=polish, stability=stability,
                       polish_options=polish_options, workers=workers)
        start, t_nominal = np.asarray(nominal.x, dtype=float), time.perf_counter() - t_start
    kw = {} if start is None else {"x0": start}  # the GA, ES and CA read a (d,) start as one row
    t_opt = time.perf_counter()
    res = OPTIMIZERS[method](fun, problem.bounds, budget=budget, seed=seed, **kw)
    t_ea = time.perf_counter() - t_opt
    x_ea = np.asarray(res.x, dtype=float)
    t_checks = time.perf_counter()
    with verdict_log() as checks_log:
        J_ea = float(problem.cost(x_ea))  # the plain cost (res.fun is the guard's penalty if nothing was stable)
    t_checks = time.perf_counter() - t_checks
    pol, improved, x_fin, t_pol = None, False, x_ea, 0.0
    with verdict_log() as polish_log:
        if polish:
            t0 = time.perf_counter()
            pol = _polish(problem, x_ea, require_stable=guard is not None, decay=decay, **(polish_options or {}))
            t_pol = time.perf_counter() - t0
            improved = bool(math.isfinite(pol.fun) and pol.fun <= J_ea)
            if improved:
                x_fin = np.asarray(pol.x, dtype=float)
    t0 = time.perf_counter()
    with verdict_log() as checks_log2:
        stable_ea = bool(is_stable(problem, x_ea))
        stable = bool(is_stable(problem, x_fin)) if improved else stable_ea
        settled = bool(is_stable(problem, x_fin, 1.0 / problem.horizon)) if stable else False
    t_checks += time.perf_counter() - t0
    checks_log.merge(checks_log2)
    if guard is None:
        ea_cost, ea_guard = {"seconds": float(plain["seconds"]), "evaluations": int(plain["evaluations"])}, None
    else:
        ea_cost, ea_guard = guard.timings()["cost"], guard.timings()["guard"]
    breakdown = {
        "ea": {"seconds": float(t_ea), "cost": ea_cost, "guard": ea_guard,
               "other_seconds": float(t_ea - ea_cost["seconds"] - (ea_guard["seconds"] if ea_guard else 0.0))},
        "polish": {"seconds": float(t_pol), "verdicts": polish_log.stats()},
        "checks": {"seconds": float(t_checks), "verdicts": checks_log.stats()}}
    wall = {"ea": t_ea, "polish": t_pol, "total": time.perf_counter() - t_start}
    if nominal is not None:
        wall["nominal"] = t_nominal
    out = TuneResult(
        x=x_fin, fun=float(pol.fun) if improved else J_ea, x_ea=x_ea, fun_ea=J_ea,
        nfev=int(res.nfev), nit=int(res.nit), history=np.asarray(res.history, dtype=float),
        stable=stable, stable_ea=stable_ea, settled=settled, message=str(res.message),
        success=bool(res.success), method=method, seed=res.seed, budget=budget, stability=stability,
        ea=res, polish=pol, improved=improved, guard=None if guard is None else guard.stats(),
        wall_time=wall, breakdown=breakdown, x0=None if start is None else np.array(start, dtype=float),
        fun_x0=None if start is None else float(problem.cost(start)), nominal=nominal)
    if getattr(problem, "models", None) is not None:
        Jk = problem.model_costs(x_fin)
        k = int(np.argmax(Jk))
        out.update(models=int(problem.K), excluded=len(problem.models.excluded), aggregate=problem.aggregate,
                   model_J=Jk, worst_model=k, worst_model_label=problem.models.model_label(k),
                   worst_J=float(Jk[k]), fun_nominal=float(Jk[0]), refine=None)
    if refine:
        _refine(problem, out, refine, method=method, budget=budget, seed=seed, polish=polish, stability=stability,
                polish_options=polish_options, workers=workers)
        out.wall_time["total"] = time.perf_counter() - t_start
    return out


def _check_refine(problem, refine) -> dict | None:
    """``refine`` of :func:`tune` as :func:`toolkit.refine_robust`'s keywords, or None (ValueError)."""
    import inspect

    if refine is None or (isinstance(refine, (int, np.integer)) and not isinstance(refine, bool) and refine == 0):
        return None
    if getattr(problem, "models", None) is None:
        raise ValueError("refine needs a RobustProblem (a set of models to refine)")
    if problem.models.kind == "list":
        raise ValueError("refine draws search models from the set's box; a list of models has none")
    if isinstance(refine, dict):
        own = {"rounds", "n_search", "add", "tol", "search"}
        bad = sorted(set(refine) - own)
        if bad:
            raise ValueError(f"unknown refine option {bad[0]!r}; choose from {', '.join(sorted(own))}")
        opts = dict(refine)
    elif isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 0:
        raise ValueError(f"refine must be a number of rounds (an integer >= 0) or a dict, got {refine!r}")
    else:
        opts = {"rounds": int(refine)}
    defaults = inspect.signature(refine_robust).parameters
    from .refine import _check
    _check(problem, np.zeros(problem.n_gains), opts.get("rounds", defaults["rounds"].default),
           opts.get("n_search", defaults["n_search"].default), opts.get("add", defaults["add"].default),
           opts.get("tol", defaults["tol"].default), opts.get("search", defaults["search"].default), "require")
    return opts


def _refine(problem, out, opts, **tune_kw) -> None:
    """Refine ``out``'s controller (:func:`toolkit.refine_robust`) and put the refined one in ``out``."""
    from ..stability import is_stable, stable_on_all
    rr = refine_robust(problem, out.x, **opts, **tune_kw)
    rp = rr.problem
    Jk = rp.model_costs(rr.x)
    k = int(np.argmax(Jk))
    stable = bool(stable_on_all(rp, rr.x))
    out.update(x=rr.x, fun=rr.fun, stable=stable,
               settled=bool(is_stable(rp, rr.x, 1.0 / rp.horizon)) if stable else False,
               models=int(rp.K), model_J=Jk, worst_model=k, worst_model_label=rp.models.model_label(k),
               worst_J=float(Jk[k]), fun_nominal=float(Jk[0]), refine=rr)


def _check_start(problem, optimizer, method: str, x0):
    """``x0`` of :func:`tune` checked: None, ``"nominal"`` or a gain vector inside the box (ValueError)."""
    import inspect
    if x0 is None:
        return None
    if "x0" not in inspect.signature(optimizer).parameters:
        raise ValueError(f"optimizer {method!r} takes no start point (x0)")
    if isinstance(x0, str):
        if x0 != "nominal":
            raise ValueError(f"x0 must be gains or 'nominal', got {x0!r}")
        if getattr(problem, "models", None) is None:
            raise ValueError("x0='nominal' needs a RobustProblem (a Problem is its own nominal model)")
        return x0
    g = problem.check_gains(x0)
    lo, hi = (np.asarray(b, dtype=float) for b in problem.bounds)
    out = np.flatnonzero((g < lo) | (g > hi))
    if out.size:
        i = int(out[0])
        raise ValueError(f"x0 is outside the box: gain {i + 1} is {g[i]:g}, bounds [{lo[i]:g}, {hi[i]:g}]")
    return g


def refine_robust(problem, x, *, rounds: int = REFINE_ROUNDS, n_search: int = SEARCH_MODELS,
                  add: int = REFINE_ADD, tol: float = REFINE_TOL, search: str = "lhs",
                  stability: str = "require", retune=None, method: str = "cmaes", budget: int | None = None,
                  seed=0, polish: bool = True, polish_options: dict | None = None,
                  workers: int | None = None) -> RefineResult:
    """Refine a robust controller's tuning set from its own worst models (module notes).

    Parameters
    ----------
    problem : RobustProblem
        The tuning set's problem (a box: corners or a Latin-hypercube sample); ``x`` was tuned on it.
    x : array_like, shape (3n,)
        The controller to refine, e.g. ``tune(problem, ...).x``.
    rounds : int
        Most retunes (0: search once and report, change nothing).
    n_search : int
        Models drawn per search sample (before the non-stabilizable ones are left out).
    add : int
        Most models added per round (module notes, "One round").
    tol : float
        Relative tolerance of "worse than the set's worst J".
    search : {"lhs", "corners"}
        How a search sample draws from the box.
    stability : {"require", "settle", "ignore"}
        The verdict on every model (``"settle"``: every mode decays within the horizon; ``"ignore"``:
        plain stability is still reported, and unstable search models still added) and the default
        retune's stability mode (:func:`toolkit.tune`).
    retune : callable, optional
        ``retune(refined_problem, x) -> (gains, info)`` with ``info`` a JSON-ready dict; default
        :func:`toolkit.tune` ``(refined_problem, method, budget=budget, seed=seed, polish=polish,
        stability=stability, polish_options=polish_options, workers=workers, x0=x)``.
    method, budget, seed, polish, polish_options, workers
        Of the default retune (the same in every round: same seed, same result).

    Returns
    -------
    RefineResult

    Raises
    ------
    ValueError
        Not a RobustProblem, a set given as a list (no box to search), bad gains or a bad argument.
    """
    if retune is None:
        retune = _default_retune(method, budget, seed, polish, stability, polish_options, workers)
    return refine_rounds(problem, x, retune, rounds=rounds, n_search=n_search, add=add, tol=tol, search=search,
                         stability=stability)


def _default_retune(method, budget, seed, polish, stability, polish_options, workers):
    def retune(rp, x):
        res = tune(rp, method, budget=budget, seed=seed, polish=polish, stability=stability,
                   polish_options=polish_options, workers=workers, x0=x)
        return res.x, {"method": method, "J_ea": float(res.fun_ea), "J": float(res.fun), "nfev": int(res.nfev),
                       "polish": None if res.polish is None else str(res.polish.status)}
    return retune
