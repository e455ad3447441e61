"""Ipopt polish: a local, derivative-based refinement of EA-found gains.

The evolutionary optimizers (:func:`toolkit.ga`, :func:`toolkit.es`,
:func:`toolkit.ca`) stop somewhere *near* a minimum. :func:`polish` takes
such a point to the nearby KKT point with Ipopt (interior point, bounds only)
on the *same* closed-loop CasADi graph as the cost the EAs use
(:meth:`toolkit.loop.graph.SampledLoop.cost_function`), with exact AD
derivatives: the gradient by reverse mode and, by default, the exact Hessian
(CasADi's forward-over-reverse on the MX graph). The MX graph runs on CasADi's
virtual machine; its block calls, and their derivatives (nearly all of the
work), run on the compiled External of :mod:`toolkit.codegen.external`, which
gives the SX VM's values bit for bit, and on the VM itself without a C compiler
or with ``backend="vm"`` (the same results). The final ``J`` is then
re-evaluated with the compiled :meth:`Problem.cost`, so the polished cost is
directly comparable with the EA costs.

Layers
------
:func:`minimize_bounded`
    The generic builder/solver: any CasADi ``Function`` ``f(x) -> J`` (one
    dense column input, scalar output) plus box bounds. This is where the
    scaling and the Ipopt options live; it is tested on a quadratic.
:func:`polish`
    A thin wrapper binding ``problem``'s set-points and weights into the
    closed-loop graph, guarding against unstable starts, and never returning
    a point worse than the start.
:func:`polish_many`
    :func:`polish` over several starts, optionally on a process pool.

A set of models
---------------
For a :class:`~toolkit.loop.robust_problem.RobustProblem` of the worst case,
``max_k J_k`` has kinks where the worst model changes, so :func:`polish`
solves its epigraph NLP instead (:func:`minimize_epigraph`): ``min t``
subject to ``J_k(x) <= t`` for every model, over the gains and ``t``, with
every model's exact derivatives (:meth:`RobustProblem.model_cost_function`; the
set's parametric block, one for every model, on the same compiled External).
``t`` is in units of the start's worst J, as J is for one model. At a KKT
point the constraints' multipliers are nonnegative and sum to 1: the
weights of the binding models' gradients. For the mean, the mean of the
models' J is minimized directly. The safeguards below hold with the
aggregate in place of J and stability on every model.

Scaling
-------
Integral gains are typically ~100x smaller than proportional ones, which
makes the Hessian badly conditioned in the raw gains. Ipopt works in ``z =
x / s`` with, per variable, the rule ::

    s_k = max(|x0_k|, 1e-3 * (ub_k - lb_k))

(i.e. the start magnitude, floored at a thousandth of the bound width so that
a gain starting at 0 still gets a sensible unit; on the paper's ``[-6, 6]``
box the floor is 0.012; for an infinite box the floor is 1e-3). The objective
is divided by ``|J(x0)|`` (when positive and finite) so that Ipopt sees 1 at
the start whatever the plant's cost level (Wood-Berry ~15, Wardle-Wood
~2e4). Ipopt's own gradient-based scaling is switched off
(``nlp_scaling_method = none``) since both scalings are done here.

Hessian choice
--------------
The default is ``hessian="exact"``: on the paper's plants it converges in
several times fewer Ipopt iterations than the limited-memory (L-BFGS)
approximation and is not slower in wall time (on the 10 000-step plants it
is faster), both reaching the same J. One exact Hessian of the Lagrangian
costs ``d`` forward-over-reverse sweeps (``d = 3n`` gains), several
gradients' worth, and its graph is built once per problem and options
(the built solver is cached per problem). ``"limited-memory"`` skips that build,
which may pay off for a single polish of a short-horizon problem. The
timings behind this choice are in the design notes (docs/design.md, "Ipopt
polish: exact Hessian or L-BFGS"); ``python -m toolkit.optimize.ipopt_polish [PLANT]`` prints
both options side by side.

Parallelism
-----------
Ipopt (through CasADi's ``nlpsol``) is **not** safe to run on several
threads of one process: calling an Ipopt solver inside a CasADi ``"thread"``
map (or from several Python threads at once) is known to crash. Parallelize
polishes across **processes**: :func:`polish_many` accepts a
:class:`concurrent.futures.ProcessPoolExecutor` (a :class:`Problem` pickles
and reloads its compiled code from the disk cache in the worker). Within a
process, Ipopt solves are serialized by a lock.

Safeguards
----------
* Never worse than the start (judged by the compiled :meth:`Problem.cost`).
* Unstable start with ``J(x0) = inf`` or non-finite ``x0``: no Ipopt call.
* Unstable start with a finite but astronomical J (1e40..1e300): Ipopt's
  ``tol`` applies to ``J / J0``, so a pass ending orders of magnitude lower
  is restarted there, rescaled (:data:`RESTART_DROP`, :data:`MAX_RESTARTS`).
* After the solve, variables within :data:`SNAP` of a bound their multiplier
  pushes against are put exactly on it if that does not raise J (an
  interior-point iterate stays ~mu/lambda inside an active bound).
* CasADi/Ipopt exceptions end up in ``message``, never raised.
* ``require_stable=True`` (what the study and ``tune`` use): the finite-horizon
  cost can be lower at slowly unstable gains than at any stabilizing ones
  (see :mod:`toolkit.optimize.stable_cost`), and Ipopt, which sees only J, may walk
  across the stability boundary. If the start is stable and Ipopt's end is
  not, the segment between them is bisected for the boundary
  (:data:`BISECTIONS` halvings) and the best stable point of
  :data:`SEGMENT_POINTS` on the stable part is kept if it beats the start;
  ``stable`` in the result is the verdict of the returned point.
"""

from __future__ import annotations

import inspect
import math
import os
import threading
import time
import weakref

import casadi as ca
import numpy as np

from scipy.optimize import OptimizeResult

from .ipopt_options import IPOPT_LOCK as _IPOPT_LOCK
from .ipopt_options import LIBRARY_OPTIONS, check_ipopt_options, ipopt_info

__all__ = ["polish", "polish_many", "minimize_bounded", "minimize_epigraph", "build_solver",
           "build_epigraph_solver", "variable_scale", "ACTIVE_TOL",
           "check_polish_options"]

#: :func:`polish` restarts Ipopt, rescaled, after a pass that ends below
#: ``RESTART_DROP`` times the objective scale it started with (at most
#: ``MAX_RESTARTS`` times).
RESTART_DROP = 1e-3
MAX_RESTARTS = 20

#: Built solvers per Problem (weakly keyed), so that repeated polishes of one
#: problem build the NLP, and its Hessian graph, once.
_SOLVERS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_CACHE_LOCK = threading.Lock()

#: Ipopt return statuses counted as converged.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: With ``require_stable``: halvings of the start-end segment that locate the
#: stability boundary (2**-30 of the segment), and points tried on its stable part.
BISECTIONS = 30
SEGMENT_POINTS = 16


def variable_scale(x0, lb, ub) -> np.ndarray:
    """Per-variable scale ``s_k = max(|x0_k|, 1e-3 (ub_k - lb_k))`` (floor 1e-3 for an infinite box)."""
    x0 = np.asarray(x0, dtype=float).ravel()
    width = np.asarray(ub, dtype=float) - np.asarray(lb, dtype=float)
    floor = np.where(np.isfinite(width) & (width > 0), 1e-3 * width, 1e-3)
    return np.maximum(np.abs(x0), floor)


def _check_scale(scale, x0, lb, ub) -> np.ndarray:
    if scale is None:
        return variable_scale(x0, lb, ub)
    s = np.broadcast_to(np.asarray(scale, dtype=float), x0.shape).astype(float)
    if not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"scale must be positive and finite, got {np.asarray(scale).tolist()}")
    return s


#: Ipopt options polish sets through its own arguments: ``hessian_approximation`` is ``hessian=``.
_OWN_IPOPT = {"hessian_approximation": "hessian"}


def _not_own(extra: dict) -> dict:
    for k, arg in _OWN_IPOPT.items():
        if k in extra:
            raise ValueError(f"set Ipopt's {k} with {arg}=, not as an Ipopt option")
    return dict(extra)


def _ipopt_options(*, max_iter, tol, hessian, print_level, extra=None) -> dict:
    if hessian not in ("exact", "limited-memory"):
        raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {hessian!r}")
    extra = _not_own(extra or {})
    ipopt = {
        "print_level": int(print_level),
        "sb": "yes",
        "tol": float(tol),
        # acceptable_* left near Ipopt's defaults, but tighter than 1e-6 so an
        # "acceptable" stop is still a well-polished point
        "acceptable_tol": max(float(tol), 1e-8),
        "acceptable_iter": 10,
        "max_iter": int(max_iter),
        "nlp_scaling_method": "none",       # we scale x and f ourselves
        "bound_relax_factor": 0.0,          # bounds are respected exactly
        "honor_original_bounds": "yes",
        "mu_strategy": "adaptive",
        "hessian_approximation": hessian,
        **extra,    # the user's Ipopt options (checked by check_ipopt_options) win
    }
    return {"ipopt": ipopt, "print_time": False, "error_on_fail": False,
            "verbose_init": False}


def _check_function(f: ca.Function, d: int | None = None, vector: bool = False) -> None:
    if f.n_in() != 1 or not f.sparsity_in(0).is_dense() or f.size2_in(0) != 1:
        raise ValueError("f must take one dense column vector")
    if d is not None and f.size1_in(0) != d:
        raise ValueError(f"f takes {f.size1_in(0)} variables, x0 has {d}")
    if vector:
        if f.n_out() < 1 or not f.sparsity_out(0).is_dense() or f.size2_out(0) != 1 or f.numel_out(0) < 1:
            raise ValueError("F's first output must be a dense column of the models' costs")
    elif f.n_out() < 1 or f.numel_out(0) != 1:
        raise ValueError("f's first output must be a scalar")


#: A variable this close to a bound (fraction of the bound width) whose
#: multiplier pushes it outward is tried exactly on the bound after the solve.
SNAP = 1e-4


def _snap_to_bounds(f, x, lam, lb, ub, J):
    """Put nearly-active variables exactly on their bounds if that does not raise ``f``.

    An interior-point method approaches an active bound only as fast as its
    barrier parameter falls (``x - ub ~ mu / lam``), leaving the variable a
    hair inside; here that is worth a few 1e-12 of J.
    """
    width = np.where(np.isfinite(ub - lb), ub - lb, np.inf)
    up = (lam > 0) & np.isfinite(ub) & (ub - x <= SNAP * width) & (x != ub)
    lo = (lam < 0) & np.isfinite(lb) & (x - lb <= SNAP * width) & (x != lb)
    if not (up.any() or lo.any()):
        return x, J
    xs = np.where(up, ub, np.where(lo, lb, x))
    try:
        Js = float(f.call([ca.DM(xs)])[0])
    except Exception:
        return x, J
    return (xs, Js) if math.isfinite(Js) and Js <= J else (x, J)


def build_solver(f: ca.Function, *, max_iter: int = 200, tol: float = 1e-10,
                 hessian: str = "exact", print_level: int = 0, name: str = "polish",
                 ipopt_options: dict | None = None) -> ca.Function:
    """The Ipopt NLP ``min_z f(s * z) / fscale`` for a CasADi function ``f(x) -> J``.

    ``f`` has one input, a dense column of length ``d``, and the scalar
    objective as its first output. The returned ``nlpsol`` takes the
    parameter ``p = [s (d values), fscale]``, so one solver serves every start
    and scaling (building it, with the exact Hessian's forward-over-reverse
    graph, is the expensive part on the closed loop). ``ipopt_options`` are
    further Ipopt options by Ipopt's names (e.g. ``linear_solver``,
    ``acceptable_tol``); they override this module's settings.
    """
    _check_function(f)
    d = f.size1_in(0)
    z = ca.MX.sym("z", d)
    par = ca.MX.sym("p", d + 1)
    J = f.call([par[:d] * z])[0]
    opts = _ipopt_options(max_iter=max_iter, tol=tol, hessian=hessian, print_level=print_level,
                          extra=ipopt_options)
    return ca.nlpsol(name, "ipopt", {"x": z, "p": par, "f": J / par[d]}, opts)


def build_epigraph_solver(F: ca.Function, *, max_iter: int = 200, tol: float = 1e-10,
                          hessian: str = "exact", print_level: int = 0, name: str = "polish_epigraph",
                          ipopt_options: dict | None = None) -> ca.Function:
    """The Ipopt NLP ``min_{z, t} t  s.t.  F_k(s * z) / fscale <= t`` for ``F(x) -> (J_1, ..., J_K)``.

    The epigraph form of ``min_x max_k F_k(x)``: smooth, with one inequality
    per model, so that Ipopt's exact derivatives apply where the max itself
    has kinks. ``F`` has one input, a dense column of length ``d``, and the
    models' costs as a dense column (its first output). The variables are
    ``[z (d values), t]``, ``t`` in units of ``fscale`` (like ``J / fscale`` of
    :func:`build_solver`); the parameter is ``p = [s (d values), fscale]``, as
    there. ``ipopt_options`` as for :func:`build_solver`.
    """
    _check_function(F, vector=True)
    d = F.size1_in(0)
    z = ca.MX.sym("z", d)
    t = ca.MX.sym("t")
    par = ca.MX.sym("p", d + 1)
    Jk = F.call([par[:d] * z])[0]
    opts = _ipopt_options(max_iter=max_iter, tol=tol, hessian=hessian, print_level=print_level,
                          extra=ipopt_options)
    # t repeated explicitly: "column - scalar" of MX can leave t out of the Jacobian's rows after the first
    return ca.nlpsol(name, "ipopt", {"x": ca.vertcat(z, t), "p": par, "f": t,
                                     "g": Jk / par[d] - ca.repmat(t, F.numel_out(0), 1)}, opts)


def minimize_bounded(f: ca.Function, x0, lb, ub, *, max_iter: int = 200, tol: float = 1e-10,
                     scale=None, fscale: float | None = None, hessian: str = "exact",
                     print_level: int = 0, solver: ca.Function | None = None,
                     ipopt_options: dict | None = None) -> OptimizeResult:
    """Minimize a CasADi function ``f(x) -> J`` over the box ``lb <= x <= ub`` with Ipopt.

    Parameters
    ----------
    f : casadi.Function
        One input (a dense column of length ``d``), first output the scalar
        objective. MX or SX; derivatives come from CasADi's AD.
    x0, lb, ub : array_like, shape (d,)
        Start and bounds (``+-inf`` allowed). A start outside the box is
        clipped into it.
    scale : array_like or float, optional
        Variable scale ``s``; Ipopt optimizes ``z = x / s``. Default
        :func:`variable_scale`.
    fscale : float, optional
        Ipopt minimizes ``J / fscale``; default ``|J(x0)|`` when positive and
        finite, else 1.
    hessian : {"exact", "limited-memory"}
        Exact Hessian of the Lagrangian by AD, or Ipopt's L-BFGS.
    max_iter, tol, print_level
        Ipopt's options of the same names.
    solver : casadi.Function, optional
        A :func:`build_solver` result for ``f`` to reuse (then ``max_iter``,
        ``tol``, ``hessian``, ``print_level``, ``ipopt_options`` are the ones
        it was built with).
    ipopt_options : dict, optional
        Further Ipopt options by Ipopt's names (see :func:`build_solver`).

    Returns
    -------
    OptimizeResult
        ``x`` (Ipopt's final point, clipped into the bounds; variables
        within :data:`SNAP` of a bound their multiplier pushes against are
        put exactly on it when that does not raise ``f``), ``fun`` (``f``
        there), ``nit``, ``nfev`` (objective
        evaluations), ``njev`` (gradient evaluations), ``nhev`` (Hessian
        evaluations, 0 for L-BFGS), ``status`` (Ipopt's return status),
        ``success`` (status in :data:`CONVERGED`), ``message``, ``wall_time``
        (seconds, including building the solver), ``scale``, ``fscale``,
        ``lam_x`` (bound multipliers in the original variables and units of
        J: ``grad J + lam_x = 0`` at a KKT point; positive on an active upper
        bound, negative on an active lower bound, 0 on a free variable).
        Exceptions from CasADi/Ipopt are caught: then ``x = x0``,
        ``status = "exception"`` and the error is in ``message``.
    """
    return _minimize(f, x0, lb, ub, False, max_iter=max_iter, tol=tol, scale=scale, fscale=fscale,
                     hessian=hessian, print_level=print_level, solver=solver, ipopt_options=ipopt_options)


def minimize_epigraph(F: ca.Function, x0, lb, ub, *, max_iter: int = 200, tol: float = 1e-10,
                      scale=None, fscale: float | None = None, hessian: str = "exact",
                      print_level: int = 0, solver: ca.Function | None = None,
                      ipopt_options: dict | None = None) -> OptimizeResult:
    """Minimize ``max_k F_k(x)`` over the box ``lb <= x <= ub`` with Ipopt, as its epigraph NLP.

    ``min_{x, t} t`` subject to ``F_k(x) <= t`` for every ``k``
    (:func:`build_epigraph_solver`), started at ``t = max_k F_k(x0)``.

    Parameters
    ----------
    F : casadi.Function
        One input (a dense column of length ``d``), first output the dense
        column of the ``K`` costs. MX or SX; derivatives come from CasADi's AD.
    x0, lb, ub : array_like, shape (d,)
        Start and bounds of ``x`` (``t`` is free). A start outside the box is
        clipped into it.
    scale : array_like or float, optional
        Variable scale ``s`` of ``x``, as for :func:`minimize_bounded`.
    fscale : float, optional
        ``t`` and the constraints are in units of ``fscale``; default
        ``|max_k F_k(x0)|`` when positive and finite, else 1.
    hessian : {"exact", "limited-memory"}
        Exact Hessian of the Lagrangian (every model's) by AD, or Ipopt's L-BFGS.
    max_iter, tol, print_level
        Ipopt's options of the same names.
    solver : casadi.Function, optional
        A :func:`build_epigraph_solver` result for ``F`` to reuse.
    ipopt_options : dict, optional
        Further Ipopt options by Ipopt's names (see :func:`build_solver`).

    Returns
    -------
    OptimizeResult
        The fields of :func:`minimize_bounded` (``fun`` is ``max_k F_k(x)``,
        ``nfev`` counts evaluations of ``F``, ``njev`` of its Jacobian), and
        ``t`` (Ipopt's epigraph variable at its end, units of ``F``),
        ``model_fun`` (``F(x)``, shape ``(K,)``) and ``multipliers`` (the
        constraints' multipliers, shape ``(K,)``: nonnegative, summing to 1 at
        a KKT point, so ``sum_k multipliers_k grad F_k + lam_x = 0``; a model
        whose multiplier is positive is an active one, the worst case there).
    """
    return _minimize(F, x0, lb, ub, True, max_iter=max_iter, tol=tol, scale=scale, fscale=fscale,
                     hessian=hessian, print_level=print_level, solver=solver, ipopt_options=ipopt_options)


def _values(f, x) -> np.ndarray:
    return np.array(f.call([ca.DM(x)])[0], dtype=float).ravel()


def _minimize(f, x0, lb, ub, epigraph: bool, *, max_iter, tol, scale, fscale, hessian, print_level, solver,
              ipopt_options) -> OptimizeResult:
    """:func:`minimize_bounded` (``epigraph=False``) or :func:`minimize_epigraph` (True)."""
    t0 = time.perf_counter()
    x0 = np.asarray(x0, dtype=float).ravel()
    d = x0.size
    lb = np.broadcast_to(np.asarray(lb, dtype=float), (d,)).copy()
    ub = np.broadcast_to(np.asarray(ub, dtype=float), (d,)).copy()
    if np.any(lb > ub):
        raise ValueError("lower bound above upper bound")
    s = _check_scale(scale, x0, lb, ub)
    xstart = np.clip(x0, lb, ub)
    extra = {}
    try:
        _check_function(f, d, vector=epigraph)
        if fscale is None:
            J0 = float(np.max(_values(f, xstart)))
            fscale = abs(J0) if math.isfinite(J0) and J0 != 0 else 1.0
        fscale = float(fscale)
        if not (math.isfinite(fscale) and fscale > 0):
            raise ValueError(f"fscale must be positive and finite, got {fscale}")
        build = build_epigraph_solver if epigraph else build_solver
        if solver is None:
            solver = build(f, max_iter=max_iter, tol=tol, hessian=hessian, print_level=print_level,
                           ipopt_options=ipopt_options)
        if epigraph:
            t_start = float(np.max(_values(f, xstart))) / fscale
            if not math.isfinite(t_start):
                raise ValueError("F(x0) is not finite")
            with _IPOPT_LOCK:
                sol = solver(x0=np.append(xstart / s, t_start), p=np.append(s, fscale),
                             lbx=np.append(lb / s, -np.inf), ubx=np.append(ub / s, np.inf),
                             lbg=-np.inf, ubg=0.0)
                stats = solver.stats()
        else:
            with _IPOPT_LOCK:
                sol = solver(x0=xstart / s, p=np.append(s, fscale), lbx=lb / s, ubx=ub / s)
                stats = solver.stats()
    except Exception as e:  # CasADi raises RuntimeError; be broad: never crash a study
        if epigraph:
            extra = {"t": math.nan, "model_fun": None, "multipliers": None}
        return OptimizeResult(x=x0.copy(), fun=math.nan, nit=0, nfev=0, njev=0, nhev=0,
                              status="exception", success=False,
                              message=f"Ipopt/CasADi failed: {type(e).__name__}: {e}",
                              wall_time=time.perf_counter() - t0, scale=s, fscale=fscale,
                              lam_x=np.zeros(d), **extra)
    w = np.array(sol["x"]).ravel()
    x = np.clip(w[:d] * s, lb, ub)
    # lam_x multiplies the z-bounds of J/fscale (or of t, in the same units); back to x and J
    lam = np.array(sol["lam_x"]).ravel()[:d] * fscale / s
    if epigraph:
        xs = ca.MX.sym("x", d)
        worst = ca.Function("worst", [xs], [ca.mmax(f.call([xs])[0])])
        x, J = _snap_to_bounds(worst, x, lam, lb, ub, float(np.max(_values(f, x))))
        extra = {"t": float(w[d]) * fscale, "model_fun": _values(f, x),
                 "multipliers": np.array(sol["lam_g"], dtype=float).ravel()}
        evaluations = ("n_call_nlp_g", "n_call_nlp_jac_g")
    else:
        x, J = _snap_to_bounds(f, x, lam, lb, ub, float(sol["f"]) * fscale)
        evaluations = ("n_call_nlp_f", "n_call_nlp_grad_f")
    status = str(stats.get("return_status", "unknown"))
    return OptimizeResult(
        x=x, fun=J,
        nit=int(stats.get("iter_count", 0)),
        nfev=int(stats.get(evaluations[0], 0)),
        njev=int(stats.get(evaluations[1], 0)),
        nhev=int(stats.get("n_call_nlp_hess_l", 0)),
        status=status, success=status in CONVERGED,
        message=f"Ipopt: {status}.",
        wall_time=time.perf_counter() - t0, scale=s, fscale=fscale, lam_x=lam, **extra,
    )


def _robust(problem) -> bool:
    """Is ``problem`` a RobustProblem (a set of models)?"""
    return getattr(problem, "models", None) is not None


def _epigraph(problem) -> bool:
    """Is ``problem``'s polish the epigraph NLP (the worst case over a set of models)?"""
    return _robust(problem) and problem.aggregate == "max"


#: False: every polish on the SX block and CasADi's VM (what :func:`_measure_external` compares with).
_EXTERNAL = True


def _external_block(problem) -> ca.Function | None:
    """The compiled External of ``problem``'s block (:mod:`toolkit.codegen.external`: the SX block's values
    and derivatives, bit for bit), or None: ``backend="vm"``, no C compiler, or no single block (a
    RobustProblem whose models are evaluated one by one). A RobustProblem's is its set's parametric block."""
    if not _EXTERNAL or getattr(problem, "backend", "auto") == "vm":
        return None
    if _robust(problem):
        if getattr(problem.nominal, "backend", "auto") == "vm":
            return None
        block = problem.set_block()
    else:
        from ..loop.graph import SampledLoop
        block = problem.loop._block if isinstance(problem.loop, SampledLoop) else None
    if block is None:
        return None
    from ..codegen import BlockLibrary, UnsupportedGraph
    try:
        return BlockLibrary(block).function
    except (UnsupportedGraph, RuntimeError):  # no compiler (warned by build_library): the VM
        return None


def _objective(problem) -> ca.Function:
    """``problem``'s closed-loop cost as ``f(gains) -> J`` (the MX graph): for a RobustProblem of the
    worst case every model's J (the epigraph's constraints), of the mean their mean.

    The chain's block (a RobustProblem's: its set's parametric block) is :func:`_external_block`'s
    where there is one, else the SX block on the VM: the same values and derivatives either way.
    """
    g = ca.MX.sym("gains", problem.n_gains)
    if _robust(problem):
        F = problem.model_cost_function(_external_block(problem))
        if _epigraph(problem):
            return F
        return ca.Function("polish_mean_J", [g], [ca.sum1(F(g)) / problem.K], ["gains"], ["J"])
    block = _external_block(problem)
    F = (problem.loop.cost_function("polish_cost") if block is None
         else problem.loop.cost_function("polish_cost", block))
    J = F(g, ca.DM(problem.setpoints), ca.DM(problem.weights))[0]
    return ca.Function("polish_J", [g], [J], ["gains"], ["J"])


def _problem_solver(problem, **opts) -> tuple[ca.Function, ca.Function]:
    """``(f, solver)`` for ``problem``, built on first use and cached per problem and options."""
    if _robust(problem):  # its models, set-points and weights are fixed at construction
        key = ("models", problem.aggregate, tuple(sorted((k, repr(v)) for k, v in opts.items())))
    else:
        key = (id(problem.loop), np.asarray(problem.setpoints, float).tobytes(),
               np.asarray(problem.weights, float).tobytes(),
               tuple(sorted((k, repr(v)) for k, v in opts.items())))
    with _CACHE_LOCK:
        try:
            cache = _SOLVERS.setdefault(problem, {})
        except TypeError:  # not weak-referenceable / hashable: no caching
            cache = {}
        hit = cache.get(key)
    if hit is None:
        f = _objective(problem)
        hit = (f, (build_epigraph_solver if _epigraph(problem) else build_solver)(f, **opts))
        with _CACHE_LOCK:
            cache[key] = hit
    return hit


def _ipopt_extra(max_iter, tol, hessian, linear_solver, ipopt) -> dict:
    """The Ipopt options beyond polish's defaults, checked (one-line ValueError)."""
    if hessian not in ("exact", "limited-memory"):
        raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {hessian!r}")
    extra = _not_own(ipopt)
    if linear_solver is not None:
        extra["linear_solver"] = linear_solver
    check_ipopt_options({"max_iter": max_iter, "tol": tol, **extra})
    return extra


def check_polish_options(options: dict | None) -> dict:
    """Check keyword arguments meant for :func:`polish` before a long run; return them.

    Parameters
    ----------
    options : dict or None
        :func:`polish`'s keyword arguments (``max_iter``, ``tol``, ``hessian``,
        ``linear_solver``, ...) and Ipopt options by Ipopt's names
        (``acceptable_tol``, ``mu_strategy``, ``hsllib``, ...).

    Returns
    -------
    dict
        ``options`` (a copy; ``{}`` for None).

    Raises
    ------
    ValueError
        One line naming an unknown Ipopt option, a value Ipopt rejects or a
        linear solver that does not load in the bundled Ipopt.
    """
    options = dict(options or {})
    params = _POLISH_PARAMS
    for k in ("problem", "x0"):
        if k in options:
            raise ValueError(f"{k} is not a polish option")
    own = {k: v for k, v in options.items() if k in params}
    ipopt = {k: v for k, v in options.items() if k not in params}
    _ipopt_extra(own.get("max_iter", params["max_iter"].default), own.get("tol", params["tol"].default),
                 own.get("hessian", params["hessian"].default), own.get("linear_solver"), ipopt)
    return options


def polish(problem, x0, *, max_iter: int = 200, tol: float = 1e-10, scale=None,
           hessian: str = "exact", print_level: int = 0, require_stable: bool = False,
           decay: float = 0.0, linear_solver: str | None = None, **ipopt) -> OptimizeResult:
    """Refine gains ``x0`` to the nearby KKT point of ``problem``'s cost with Ipopt.

    Parameters
    ----------
    problem : Problem or RobustProblem
        Its closed-loop graph (``problem.loop.cost_function()``, with
        ``problem.setpoints`` and ``problem.weights``) is the objective and
        ``problem.bounds`` the box. A RobustProblem's worst case is polished
        as its epigraph NLP, its mean directly (module notes, "A set of
        models"); its stability verdicts are on every model.
    x0 : array_like, shape (3n,)
        Start, e.g. an EA's best gains. A start outside the box is clipped
        for Ipopt (J0 is still reported at the given ``x0``).
    max_iter, tol : int, float
        Ipopt's iteration limit and tolerance.
    scale : array_like or float, optional
        Variable scale; default ``max(|x0_k|, 1e-3 (ub_k - lb_k))`` (see the
        module docstring).
    hessian : {"exact", "limited-memory"}
        Default exact: fewer iterations, not slower (module docstring,
        "Hessian choice").
    print_level : int
        Ipopt's print level (0 silent).
    require_stable : bool
        Never return an unstable point from a stable start (module notes,
        "Safeguards"); ``stable`` in the result is then the verdict of ``x``
        (:func:`toolkit.stability.is_stable`), else None.
    decay : float
        With ``require_stable``: the decay rate every mode must reach (see
        :func:`toolkit.stability.is_stable`); 0 is plain stability.
    linear_solver : str, optional
        Ipopt's linear solver (``"mumps"``, ``"spral"``, or HSL's ``"ma27"``,
        ``"ma57"``, ... where ``libhsl`` is installed, see ``hsllib``). None:
        Ipopt's default (MUMPS in the casadi wheel).
    **ipopt
        Further Ipopt options by Ipopt's names, e.g. ``acceptable_tol``,
        ``acceptable_iter``, ``mu_strategy``, ``hsllib`` (the HSL library's
        path); they override this module's settings
        (:func:`build_solver`). Checked by Ipopt's option registry.

    Returns
    -------
    OptimizeResult
        ``x``, ``fun`` (J at ``x`` by the compiled :meth:`Problem.cost`),
        ``fun0`` (J at ``x0``, same), ``nit``, ``nfev``, ``njev``, ``nhev``,
        ``status`` (Ipopt's return status, or ``"unstable start"``,
        ``"invalid start"``, ``"exception"``), ``success``, ``message``,
        ``wall_time``, ``lam_x``, ``hessian``, ``restarts``, ``stable``, ``algorithm =
        "ipopt"``, ``ipopt_version`` and ``linear_solver`` (as the running Ipopt
        names them, e.g. ``"3.14.19"`` and ``"MUMPS 5.8.2"``; None when Ipopt
        was not called). ``nit``/``nfev``/... add up over the passes.

        For a RobustProblem (``fun`` and ``fun0`` are then its aggregate), also
        ``aggregate``, ``model_fun`` (every model's J at ``x``, shape ``(K,)``),
        ``worst_model`` and ``worst_fun`` (the largest of them), ``active`` (the
        worst case only: the models whose J at ``x`` is within
        :data:`ACTIVE_TOL` of the max, else None) and ``multipliers`` (the
        epigraph's, at Ipopt's last point, shape ``(K,)``; None for the mean or
        without an Ipopt solve); after an ``"invalid start"`` these are None.

        Never worse than the start: if Ipopt ends at a higher or non-finite J
        the result is ``x0`` itself (``fun = fun0``, ``success = False``) and
        ``message`` says so. ``success`` is True when Ipopt converged and its
        point was kept.

    Notes
    -----
    Ipopt minimizes ``J / J0`` in ``z = x / s``. If a pass ends with J below
    ``RESTART_DROP * J0`` (from an unstable start, where J0 may be 1e140),
    Ipopt's tolerance was loose relative to the new J: it is restarted there
    with ``J0`` and ``s`` reset to the new point, at most ``MAX_RESTARTS``
    times (``restarts`` in the result; each pass has its own ``max_iter``).
    A start with ``J0 = inf`` (the response overflows) is not attempted.

    Ipopt solves in one process are serialized by a lock; polish in
    parallel with processes (:func:`polish_many`), not threads.

    Raises
    ------
    ValueError
        One line for a bad ``hessian``, an unknown Ipopt option, a value Ipopt
        rejects, or a linear solver that does not load
        (:func:`check_polish_options` checks the same before a long run).
    """
    t0 = time.perf_counter()
    extra = _ipopt_extra(int(max_iter), float(tol), hessian, linear_solver, ipopt)
    x0 = np.asarray(x0, dtype=float).ravel()

    def early(status, message, fun0=math.nan):
        res = OptimizeResult(x=x0.copy(), fun=fun0, fun0=fun0, nit=0, nfev=0, njev=0, nhev=0,
                             status=status, success=False, message=message,
                             wall_time=time.perf_counter() - t0, lam_x=np.zeros(x0.size),
                             hessian=hessian, restarts=0, algorithm="ipopt", stable=None,
                             ipopt_version=None, linear_solver=None)
        if _robust(problem):
            if status == "invalid start":
                res.update(aggregate=problem.aggregate, model_fun=None, worst_model=None, worst_fun=None,
                           active=None, multipliers=None)
            else:
                _add_models(problem, res)
        return res

    if x0.size != problem.n_gains:
        return early("invalid start", f"expected {problem.n_gains} gains, got {x0.size}; "
                                      "Ipopt not called.")
    if not np.all(np.isfinite(x0)):
        return early("invalid start", "Start has non-finite gains; Ipopt not called.")
    J0 = problem.cost(x0)
    if not math.isfinite(J0):
        return early("unstable start", "J(x0) is not finite (unstable closed loop at the start); "
                                       "Ipopt not called.", math.inf)
    lb, ub = (np.asarray(b, dtype=float) for b in problem.bounds)
    clipped = bool(np.any((x0 < lb) | (x0 > ub)))
    try:
        f, solver = _problem_solver(problem, max_iter=int(max_iter), tol=float(tol),
                                    hessian=hessian, print_level=int(print_level), ipopt_options=extra)
    except Exception as e:
        return early("exception", f"could not build the NLP: {type(e).__name__}: {e}; "
                                  "returning x0.", J0)
    minimize = minimize_epigraph if _epigraph(problem) else minimize_bounded
    res = minimize(f, x0, lb, ub, scale=scale, fscale=abs(J0) if J0 > 0 else 1.0, solver=solver)
    # Ipopt's tol applies to J / fscale. A pass that lowers J by orders of
    # magnitude (only seen from unstable starts, J ~ 1e40..1e300) "converges"
    # long before the point is stationary relative to the new J: restart
    # there with the objective and variables rescaled.
    restarts = 0
    while (res.status in CONVERGED and 0 < res.fun < RESTART_DROP * res.fscale
           and restarts < MAX_RESTARTS):
        nxt = minimize(f, res.x, lb, ub, scale=scale, fscale=res.fun, solver=solver)
        if nxt.status == "exception" or not nxt.fun <= res.fun:
            break
        for k in ("nit", "nfev", "njev", "nhev"):
            nxt[k] += res[k]
        res, restarts = nxt, restarts + 1
    res["restarts"] = restarts
    res["fun0"] = J0
    res["hessian"] = hessian
    res["algorithm"] = "ipopt"
    info = ipopt_info(**{k: extra[k] for k in LIBRARY_OPTIONS if k in extra})
    res["ipopt_version"], res["linear_solver"] = info["version"], info["linear_solver"]
    note = " Start was outside the bounds; Ipopt started from it clipped." if clipped else ""
    J = math.inf
    if res.status != "exception":
        try:
            J = problem.cost(res.x) if np.all(np.isfinite(res.x)) else math.inf
        except Exception:
            J = math.inf
    if res.status == "exception":
        res.update(x=x0.copy(), fun=J0, success=False, message=res.message + " Returning x0." + note)
    elif not math.isfinite(J) or J > J0:
        why = "a non-finite J" if not math.isfinite(J) else f"J = {J:.12g} > J0 = {J0:.12g}"
        res.update(x=x0.copy(), fun=J0, success=False,
                   message=f"Ipopt: {res.status}, ended at {why}; returning x0 (never worse than "
                           f"the start).{note}")
    else:
        res["fun"] = J
        again = f", {restarts} rescaled restart(s)" if restarts else ""
        res["message"] = (f"Ipopt: {res.status}; J {J0:.12g} -> {J:.12g} "
                          f"({res.nit} iterations{again}).{note}")
    res["stable"] = _keep_stable(problem, x0, J0, res, float(decay)) if require_stable else None
    if _robust(problem):
        _add_models(problem, res)
    res["wall_time"] = time.perf_counter() - t0
    return res


#: A model is active at the polished point of the worst case when its J is within this fraction of the max.
ACTIVE_TOL = 1e-6


def _add_models(problem, res) -> None:
    """The per-model fields of a RobustProblem's polish (see :func:`polish`, "Returns")."""
    Jk = problem.model_costs(res.x)
    res["aggregate"] = problem.aggregate
    res["model_fun"] = Jk
    res["worst_model"] = int(np.argmax(Jk))
    res["worst_fun"] = float(Jk[res["worst_model"]])
    res["active"] = ([int(k) for k in np.flatnonzero(Jk >= (1.0 - ACTIVE_TOL) * Jk.max())]
                     if problem.aggregate == "max" and np.all(np.isfinite(Jk)) else None)
    res.setdefault("multipliers", None)


#: :func:`polish`'s parameters: the options :func:`check_polish_options` does not pass to Ipopt.
_POLISH_PARAMS = inspect.signature(polish).parameters


def _keep_stable(problem, x0, J0, res, decay: float = 0.0) -> bool:
    """Make ``res`` stable when ``x0`` is (see "Safeguards"); return the verdict of ``res.x``."""
    from ..stability import is_stable
    x1 = np.asarray(res.x, dtype=float)
    if is_stable(problem, x1, decay):
        return True
    if np.array_equal(x1, x0) or not is_stable(problem, x0, decay):
        res["message"] += " The start is closed-loop unstable."
        return False
    lo, hi = 0.0, 1.0
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        if is_stable(problem, x0 + mid * (x1 - x0), decay):
            lo = mid
        else:
            hi = mid
    ts = lo * np.linspace(0.0, 1.0, SEGMENT_POINTS + 1)[1:]
    X = x0 + ts[:, None] * (x1 - x0)
    J = problem.cost_batch(X)
    for k in np.argsort(J, kind="stable"):
        if not J[k] < J0:
            break
        if is_stable(problem, X[k], decay):
            res.update(x=X[k].copy(), fun=float(J[k]), success=False,
                       message=f"{res.message} Ipopt's end is closed-loop unstable; kept the best "
                               f"stable point on the way to it (t = {ts[k]:.6g} of the step, "
                               f"boundary at {lo:.6g}), J = {float(J[k]):.12g}.")
            return True
    res.update(x=x0.copy(), fun=J0, success=False,
               message=f"{res.message} Ipopt's end is closed-loop unstable and no stable point on "
                       "the way beats the start; returning x0.")
    return True


def _polish_chunk(problem, starts, kwargs) -> list[OptimizeResult]:
    return [polish(problem, x, **kwargs) for x in starts]


def polish_many(problem, starts, executor=None, chunks: int | None = None, **kwargs) -> list[OptimizeResult]:
    """:func:`polish` each row of ``starts``; results in order.

    Parameters
    ----------
    problem : Problem
    starts : array_like, shape (m, 3n)
    executor : concurrent.futures.Executor, optional
        Should be a :class:`~concurrent.futures.ProcessPoolExecutor`: Ipopt
        is not safe on several threads of one process (inside a CasADi
        ``"thread"`` map it crashes; this module's lock would serialize
        Python threads anyway). The starts are split into ``chunks`` chunks,
        so each worker unpickles ``problem`` and builds its Ipopt solver once
        per chunk. None: serially in this process.
    chunks : int, optional
        Chunks submitted to ``executor`` (give its number of workers; default
        the CPU count).
    **kwargs
        Passed to :func:`polish`.

    Returns
    -------
    list of OptimizeResult
        One per row of ``starts``, in order.
    """
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    if executor is None:
        return _polish_chunk(problem, starts, kwargs)
    n = int(chunks or os.cpu_count() or 1)
    parts = [c for c in np.array_split(starts, min(len(starts), n)) if len(c)]
    futures = [executor.submit(_polish_chunk, problem, c, kwargs) for c in parts]
    return [r for fut in futures for r in fut.result()]


def _measure(key: str = "WB", gains=(0.273853, 0.001801, 0.25349, -0.25855, -0.01177, -0.5521)):
    """Polish ``gains`` (default: the paper's Wood-Berry CA gains) on ``Problem(key)`` with both
    Hessian options and print status, iterations, evaluations, wall time (s) and J of each."""
    from ..loop.problem import Problem
    p = Problem(key)
    p.cost(gains)  # compile/load outside the timing
    for h in ("exact", "limited-memory"):
        r = polish(p, gains, hessian=h)
        print(f"{h:15s} {r.status:28s} nit={r.nit:4d} nfev={r.nfev:4d} "
              f"t={r.wall_time:7.3f}s  J0={r.fun0:.12g} J={r.fun:.12g}")


def _measure_external(keys=("WB", "VL", "WW", "OR")):
    """Per plant: CPU seconds per polish (``time.process_time``, best of 2, solver built beforehand) with
    the block on CasADi's VM and on the External (:mod:`toolkit.codegen.external`), their ratio, and whether
    the results (x, J, iterations, status) are identical; the starts are the paper's gains of every algorithm
    (:data:`toolkit.plants.paper.GAINS`), polished as the study does (``require_stable=True``)."""
    global _EXTERNAL
    from ..loop.problem import Problem
    from ..plants.paper import GAINS
    for key in keys:
        starts = [np.asarray(g, dtype=float) for g in GAINS[key].values()]
        cpu, results = {}, {}
        for external in (False, True):
            _EXTERNAL = external
            try:
                p = Problem(key)
                p.cost(starts[0])  # compile/load the cost outside the timing
                t = time.process_time()
                polish(p, starts[0], require_stable=True)  # builds the solver
                build = time.process_time() - t
                total, out = 0.0, []
                for x in starts:
                    best = math.inf
                    for _ in range(2):
                        t = time.process_time()
                        r = polish(p, x, require_stable=True)
                        best = min(best, time.process_time() - t)
                    total += best
                    out.append((r.x.tobytes(), r.fun, r.nit, r.status))
            finally:
                _EXTERNAL = True
            cpu[external], results[external] = (build, total / len(starts)), out
        (bv, v), (be, e) = cpu[False], cpu[True]
        print(f"{key}: {len(starts)} starts; CPU per polish VM {v:.3f} s, External {e:.3f} s, ratio {v / e:.2f}; "
              f"first polish (builds the solver) {bv:.2f} s / {be:.2f} s; identical: {results[False] == results[True]}",
              flush=True)


if __name__ == "__main__":
    import sys
    if sys.argv[1:2] == ["--external"]:
        _measure_external(*([sys.argv[2:]] if sys.argv[2:] else []))
    else:
        _measure(*(sys.argv[1:2] or ["WB"]))
