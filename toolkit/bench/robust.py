"""``python -m toolkit bench --robust``: one compiled cost over a set of models against nominal costs.

For each plant, a set of ``K`` models (the nominal plant and ``K - 1``
stabilizable models of a :class:`~toolkit.plants.model_set.ModelSet` box of
``+-rel`` on every gain and delay: random ``"corners"``, whose delays stay on the
step grid, or a Latin hypercube, ``"lhs"``, whose delays fall off it) is
evaluated by a :class:`~toolkit.loop.robust_problem.RobustProblem` (one
library for the set: its SIMD cost kernel, CasADi's gradient), in one process
and side by side with the nominal :class:`~toolkit.loop.problem.Problem`:

* a population of ``m`` gain vectors on every model, one
  :meth:`~toolkit.loop.robust_problem.RobustProblem.costs` call, against ``K``
  :meth:`~toolkit.loop.problem.Problem.cost_batch` calls of the nominal plant
  (the same population), both on every CPU (wall time) and on one thread
  (CPU time, which other jobs on the machine do not inflate);
* the ``K`` models' gradients at one point (the worst-case epigraph's
  constraint Jacobian), one
  :meth:`~toolkit.loop.robust_problem.RobustProblem.model_gradients` call
  (and the same library on one thread), against ``K``
  :meth:`~toolkit.loop.problem.Problem.gradient` calls;
* the time to the first result of each (building the graph, generating C,
  compiling it), each row in a fresh compile cache.

Timings are the best of several repeats, the two sides' repeats interleaved.
Every model's ``J`` is also checked against its own
:class:`~toolkit.loop.problem.Problem` (VM) at one point.
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

__all__ = ["run_robust_bench", "format_robust_bench"]


def _best_pair(a, b, reps: int, inner: int, clock=time.perf_counter) -> tuple[float, float]:
    """Best time per call of ``a`` and of ``b``, their repeats interleaved so that load shared by both cancels.

    ``clock`` is wall time by default; :func:`time.thread_time` (this thread's
    CPU time) measures one-thread calls without the time other jobs take.
    """
    best = [float("inf"), float("inf")]
    for _ in range(reps):
        for i, fn in enumerate((a, b)):
            t0 = clock()
            for _ in range(inner):
                fn()
            best[i] = min(best[i], (clock() - t0) / inner)
    return best[0], best[1]


def bench_plant(key: str, K: int = 16, m: int = 32, rel: float = 0.2, kind: str = "corners",
                quick: bool = False) -> dict:
    """One plant's row of :func:`run_robust_bench` (see there), in the current compile cache."""
    from ..loop.parametric import ParametricCost, ParametricLoop
    from ..loop.problem import Problem
    from ..loop.robust_problem import RobustProblem
    from ..plants.model_set import ModelSet
    from ..plants.paper import GAINS

    p = Problem(key)
    name = p.plant.key or p.plant.name
    g = np.asarray(GAINS[name]["ca"]) if name in GAINS else np.tile([0.1, 0.01, 0.0], p.n)
    # draw more than K - 1: the models no controller stabilizes are left out of a ModelSet
    drawn = ModelSet.box(p.plant, rel, ("gain", "delay"), sample=kind, n=3 * (K - 1), seed=0)
    models = ModelSet.from_plants(p.plant, drawn.plants[1:K])
    rp = RobustProblem(models, step=p.step, horizon=p.horizon)
    if rp.evaluator != "parametric":
        raise ValueError(f"{name}: the set is evaluated model by model ({rp.evaluator})")
    t0 = time.perf_counter()
    p.cost(g)
    t_nominal_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    rp.costs(g[None, :])
    t_param_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    p.gradient(g)
    t_nominal_grad_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    rp.model_gradients(g)
    t_param_grad_compile = time.perf_counter() - t0
    K = rp.K
    pc = ParametricCost(ParametricLoop(rp.loops))

    G = np.tile(g, (m, 1)) * (1 + 1e-3 * np.random.default_rng(0).standard_normal((m, p.n_gains)))
    reps = 3 if quick else 9
    p.cost_batch(G)
    rp.costs(G)
    t_nom, t_par = _best_pair(lambda: [p.cost_batch(G) for _ in range(K)], lambda: rp.costs(G), reps, 1)
    # the same on one thread, in CPU time: the kernels' work, whatever else the machine runs
    t_nom1, t_par1 = _best_pair(lambda: [p.cost_batch(G, workers=1) for _ in range(K)],
                                lambda: rp.costs(G, workers=1), reps, 1, clock=time.thread_time)
    inner = 1 if quick else 3
    t_nom_g, t_par_g = _best_pair(lambda: [p.gradient(g) for _ in range(K)],
                                  lambda: rp.model_gradients(g), reps, inner)
    # the same library on one thread: like for like with the serial gradient calls
    t_par_g1 = _best_pair(lambda: None, lambda: pc.costs_and_gradients(g, workers=1), reps, inner)[1]
    # every model's J at the CA gains against its own Problem (a fresh VM build per model)
    J = rp.model_costs(g)
    ref = np.array([Problem(q.plant, step=p.step, horizon=p.horizon, backend="vm").cost(g) for q in rp.loops])
    return {"plant": name, "step": p.step, "steps": p.loop.N, "K": K, "m": m, "kind": kind, "rel": rel,
            "block_nominal": p.loop.L, "block_parametric": pc.loop.L, "params": pc.loop.n_params,
            "eval_nominal_s": t_nom, "eval_parametric_s": t_par, "eval_ratio": t_par / t_nom,
            "eval_nominal_cpu_s": t_nom1, "eval_parametric_cpu_s": t_par1, "eval_ratio_cpu": t_par1 / t_nom1,
            "kernel": pc.kernel() is not None,
            "grad_nominal_s": t_nom_g, "grad_parametric_s": t_par_g, "grad_ratio": t_par_g / t_nom_g,
            "grad_parametric_1thread_s": t_par_g1, "grad_ratio_1thread": t_par_g1 / t_nom_g,
            "compile_nominal_s": t_nominal_compile, "compile_parametric_s": t_param_compile,
            "compile_ratio": t_param_compile / t_nominal_compile,
            "grad_compile_nominal_s": t_nominal_grad_compile, "grad_compile_parametric_s": t_param_grad_compile,
            "max_rel_diff_J": float(np.max(np.abs(J / ref - 1))), "how": rp.how}


def run_robust_bench(plants=None, K: int = 16, m: int = 32, rel: float = 0.2, kinds=("corners", "lhs"),
                     quick: bool = False) -> dict:
    """Time ``K`` models' costs and gradients by one parametric library against ``K`` nominal ones.

    Parameters
    ----------
    plants : sequence of str, optional
        Plants (default the paper's four).
    K : int
        Models per set, the nominal one included.
    m : int
        Population size of the cost comparison.
    rel : float
        Relative size of the perturbations of gains and delays.
    kinds : sequence of {"corners", "lhs"}
        Which sets to time: random corners of the box, or a Latin-hypercube sample of it.
    quick : bool
        Fewer repeats.

    Returns
    -------
    dict
        ``cpus`` and ``rows`` (one per plant and kind: times, ratios, compile
        times, and ``max_rel_diff_J`` against each model's own Problem).

    Notes
    -----
    Each row runs in a fresh temporary compile cache (``$TOOLKIT_CACHE``,
    restored afterwards), so that the compile times are real compiles.
    """
    from ..plants.registry import PAPER_PLANTS
    old = os.environ.get("TOOLKIT_CACHE")
    rows = []
    try:
        for key in plants or PAPER_PLANTS:
            for kind in kinds:
                with tempfile.TemporaryDirectory(prefix="toolkit-robust-bench-") as tmp:
                    os.environ["TOOLKIT_CACHE"] = tmp
                    rows.append(bench_plant(key, K, m, rel, kind, quick))
    finally:
        if old is None:
            os.environ.pop("TOOLKIT_CACHE", None)
        else:
            os.environ["TOOLKIT_CACHE"] = old
    return {"cpus": os.cpu_count(), "rows": rows}


def format_robust_bench(res: dict) -> str:
    """The table of :func:`run_robust_bench`.

    Parameters
    ----------
    res : dict
        Its result.

    Returns
    -------
    str
        One line per plant and set, the ratios against the nominal runs side by side.
    """
    rows = res["rows"]
    if not rows:
        return "no plants"
    r0 = rows[0]
    lines = [f"K = {r0['K']} models (nominal + {r0['K'] - 1} stabilizable ones of the box +-{r0['rel']:g} on gains "
             f"and delays), population m = {r0['m']}, {res['cpus']} CPUs; the set's cost (RobustProblem: "
             f"{'the SIMD kernel' if r0['kernel'] else 'CasADi'}) against K nominal calls",
             f"{'plant':5} {'set':8} {'steps':>6} {'L nom/par':>9} {'eval nom s':>10} {'eval par s':>10} "
             f"{'ratio':>6} {'1 cpu':>6} {'grad nom s':>10} {'grad par s':>10} {'ratio':>6} {'1 thr':>6} "
             f"{'compile nom s':>13} {'par s':>6} {'ratio':>6} {'|dJ/J| vs Problem':>17}"]
    for r in rows:
        lines.append(f"{r['plant']:5} {r['kind']:8} {r['steps']:6d} {r['block_nominal']:4d}/{r['block_parametric']:<4d} "
                     f"{r['eval_nominal_s']:10.4f} {r['eval_parametric_s']:10.4f} {r['eval_ratio']:6.2f} "
                     f"{r['eval_ratio_cpu']:6.2f} "
                     f"{r['grad_nominal_s']:10.4f} {r['grad_parametric_s']:10.4f} {r['grad_ratio']:6.2f} "
                     f"{r['grad_ratio_1thread']:6.2f} "
                     f"{r['compile_nominal_s']:13.1f} {r['compile_parametric_s']:6.1f} {r['compile_ratio']:6.2f} "
                     f"{r['max_rel_diff_J']:17.1e}")
    worst = max(r["eval_ratio"] for r in rows)
    worst_cpu = max(r["eval_ratio_cpu"] for r in rows)
    lines.append(f"largest cost-evaluation ratio: {worst:.2f} (target <= 1.2); on one thread in CPU time: "
                 f"{worst_cpu:.2f}")
    lines.append(f"eval: K nominal cost_batch calls against one costs call, both on {res['cpus']} threads (wall "
                 "time; '1 cpu': both on one thread, CPU time); grad: K "
                 "serial Problem.gradient calls against one costs_and_gradients call (threads; '1 thr': on one); "
                 "compile: time to the cost's first result (graph, C, gcc) in a fresh cache")
    return "\n".join(lines)
