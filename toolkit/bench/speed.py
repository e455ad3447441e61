"""``python -m toolkit bench``: speed of the compiled cost against in-process baselines.

For each plant, at its default step (and Wood-Berry also at h = 0.01, 10,000
steps, the acceptance point), it measures in one process:

* ``cost_batch`` evaluations per second (a batch of 64, all cores),
* ``cost`` evaluations per second (one call per evaluation),
* gradient time over cost time,
* the plain C ring-buffer loop of :mod:`toolkit.testing.cloop` built
  ``-O3 -march=native -ffp-contract=off`` (the same IEEE arithmetic), on one core
  and on all cores (one thread per core, each evaluating on its own), with the
  ``-O2`` and ``-O3 -march=native -ffast-math`` builds beside it on one core,
* the NumPy step loop of :mod:`toolkit.testing.reference`,
* the first ``cost`` and the first ``gradient`` from an empty compile cache
  (building the graph, generating and compiling the C),

and prints the ratios, so machine noise cancels. Timings are the best of
several repeats.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time

import numpy as np

__all__ = ["run_bench", "format_bench"]

#: The C loop's builds printed beside the reference one (same source, other flags).
C_LOOP_VARIANTS = {"O2": ("-O2",), "fast_math": ("-O3", "-march=native", "-ffast-math")}


def _best(fn, reps: int, inner: int) -> float:
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t0) / inner)
    return best


def _all_cores_rate(fn, threads: int, reps: int, inner: int) -> float:
    """Evaluations per second of ``threads`` threads each calling ``fn`` ``inner`` times (best of ``reps``)."""
    best = 0.0
    for _ in range(reps):
        go = threading.Barrier(threads + 1)

        def work():
            go.wait()
            for _ in range(inner):
                fn()

        ts = [threading.Thread(target=work) for _ in range(threads)]
        for t in ts:
            t.start()
        go.wait()
        t0 = time.perf_counter()
        for t in ts:
            t.join()
        best = max(best, threads * inner / (time.perf_counter() - t0))
    return best


def _cpu_seconds() -> float:
    """CPU seconds of this process (all its threads) and of its finished children (gcc); NaN without POSIX."""
    try:
        import resource
    except ImportError:
        return float("nan")
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _first_calls(plant: str, step: float | None, g) -> tuple[float, float, float, float]:
    """Wall and CPU seconds of the first ``cost`` and ``gradient`` of a new Problem with an empty compile cache.

    Returns ``(cost wall, gradient wall, cost CPU, gradient CPU)``; the CPU
    seconds (the process's and gcc's) change little with the machine's load.
    """
    from ..loop.problem import Problem

    old = os.environ.get("TOOLKIT_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["TOOLKIT_CACHE"] = tmp
        try:
            p = Problem(plant, step=step)
            c0, t0 = _cpu_seconds(), time.perf_counter()
            p.cost(g)
            c1, t1 = _cpu_seconds(), time.perf_counter()
            p.gradient(g)
            c2, t2 = _cpu_seconds(), time.perf_counter()
        finally:
            if old is None:
                os.environ.pop("TOOLKIT_CACHE", None)
            else:
                os.environ["TOOLKIT_CACHE"] = old
    return t1 - t0, t2 - t1, c1 - c0, c2 - c1


def bench_one(plant: str, step: float | None, quick: bool = False, compile_times: bool = True) -> dict:
    from ..testing.cloop import CLoop
    from ..plants.paper import GAINS
    from ..loop.problem import Problem
    from ..testing.reference import simulate_reference

    p = Problem(plant, step=step)
    key = p.plant.key or p.plant.name
    g = np.asarray(GAINS[key]["ca"]) if key in GAINS else np.tile([0.1, 0.01, 0.0], p.n)
    reps = 3 if quick else 5
    first_cost, first_grad, cpu_cost, cpu_grad = (_first_calls(plant, step, g) if compile_times
                                                   else (float("nan"),) * 4)
    p.cost(g)
    p.gradient(g)  # compile (or load) both before timing
    m = 64
    G = np.tile(g, (m, 1)) * (1 + 1e-3 * np.random.default_rng(0).standard_normal((m, p.n_gains)))
    p.cost_batch(G)
    t_batch = _best(lambda: p.cost_batch(G), reps, 2 if quick else 5) / m
    t_cost = _best(lambda: p.cost(g), reps, 20 if quick else 50)
    t_grad = _best(lambda: p.gradient(g), reps, 5 if quick else 20)
    c = CLoop(p.loop)
    inner = 20 if quick else 50
    t_c = _best(lambda: c(g), reps, inner)
    cpus = os.cpu_count() or 1
    c_all = _all_cores_rate(lambda: c(g), cpus, reps, inner)
    variants = {}
    for name, flags in C_LOOP_VARIANTS.items():
        cv = CLoop(p.loop, flags)
        variants[name] = 1 / _best(lambda: cv(g), reps, inner)
    t_np = _best(lambda: simulate_reference(p.loop, g), 1, 1)
    return {"plant": key, "step": p.step, "steps": p.loop.N, "block": p.loop.L,
            "backend": p.how,
            "batch_evals_per_s": 1 / t_batch, "cost_evals_per_s": 1 / t_cost,
            "c_loop_evals_per_s": 1 / t_c, "c_loop_all_cores_evals_per_s": c_all,
            "c_loop_O2_evals_per_s": variants["O2"], "c_loop_fast_math_evals_per_s": variants["fast_math"],
            "numpy_evals_per_s": 1 / t_np,
            "gradient_over_cost": t_grad / t_cost,
            "batch_over_c": t_c / t_batch, "batch_over_c_all_cores": 1 / t_batch / c_all,
            "cost_over_c": t_c / t_cost,
            "batch_over_numpy": t_np / t_batch,
            "first_cost_s": first_cost, "first_gradient_s": first_grad,
            "first_cost_cpu_s": cpu_cost, "first_gradient_cpu_s": cpu_grad,
            "J": p.cost(g), "J_c_loop": c(g)[0]}


def _batch_time(p, g, quick: bool) -> float:
    m = 32
    G = np.tile(g, (m, 1)) * (1 + 1e-3 * np.random.default_rng(0).standard_normal((m, p.n_gains)))
    p.cost_batch(G)
    return _best(lambda: p.cost_batch(G), 3 if quick else 5, 2 if quick else 4) / m


def run_scaling(quick: bool = False, steps: int = 4000) -> dict:
    """Cost per element-step against plant size (2x2, 3x3, 4x4) and against the number of steps.

    Every plant runs ``steps`` steps at its default step (the horizon is set
    to ``steps * h``); the gains are small stabilizing PI gains, since the
    arithmetic per step does not depend on their values. Wood-Berry is also
    run at 1/4, 1/2, 1 and 2 times ``steps``.
    """
    from ..loop.problem import Problem, default_step
    from ..plants.registry import load_plant
    size_rows = []
    for key in ("WB", "OLMR", "A1"):
        plant = load_plant(key)
        h = default_step(plant)
        p = Problem(plant, step=h, horizon=steps * h)
        n_el = len(p.loop.elements)
        g = np.tile([0.05, 0.001, 0.0], p.n)
        t = _batch_time(p, g, quick)
        size_rows.append({"plant": key, "n": p.n, "elements": n_el, "steps": p.loop.N,
                          "eval_s": t, "ns_per_element_step": 1e9 * t / (n_el * p.loop.N)})
    step_rows = []
    plant = load_plant("WB")
    h = default_step(plant)
    for mult in (0.25, 0.5, 1, 2):
        p = Problem(plant, step=h, horizon=mult * steps * h)
        t = _batch_time(p, np.array([0.2, 0.002, 0.2, -0.2, -0.01, -0.5]), quick)
        step_rows.append({"steps": p.loop.N, "eval_s": t, "ns_per_step": 1e9 * t / p.loop.N})
    base = size_rows[0]["ns_per_element_step"]
    return {"by_size": size_rows, "by_steps": step_rows,
            "size_ratio_4x4_over_2x2": size_rows[-1]["ns_per_element_step"] / base,
            "steps_ratio_max_over_min": max(r["ns_per_step"] for r in step_rows)
            / min(r["ns_per_step"] for r in step_rows)}


def run_bench(plants=None, quick: bool = False, scaling: bool = True) -> dict:
    from ..plants.registry import PAPER_PLANTS
    import os
    cases = [(k, None) for k in (plants or PAPER_PLANTS)]
    if plants is None:
        cases.append(("WB", 0.01))
    rows = [bench_one(k, h, quick) for k, h in cases]
    out = {"cpus": os.cpu_count(), "rows": rows}
    if plants is None:  # the other catalogue plants' compiles, at their default step
        from ..plants.paper import GAINS
        from ..plants.registry import plant_names
        from ..loop.problem import Problem
        out["compile"] = []
        for key in plant_names():
            if key in PAPER_PLANTS:
                continue
            p = Problem(key)
            g = np.asarray(GAINS[key]["ca"]) if key in GAINS else np.tile([0.1, 0.01, 0.0], p.n)
            c, gr, cc, cg = _first_calls(key, None, g)
            out["compile"].append({"plant": key, "step": p.step, "steps": p.loop.N,
                                   "first_cost_s": c, "first_gradient_s": gr,
                                   "first_cost_cpu_s": cc, "first_gradient_cpu_s": cg})
    if scaling:
        out["scaling"] = run_scaling(quick)
    return out


def format_bench(res: dict) -> str:
    cpus = res["cpus"]
    lines = [f"cost evaluations per second ({cpus} CPUs): cost_batch (batch of 64, all cores) against the plain C "
             "loop -O3 -march=native -ffp-contract=off",
             f"(same IEEE arithmetic) on 1 core and on all {cpus}; -O2 and -O3 -march=native -ffast-math on 1 core "
             "beside it; first cost / gradient: build + compile, empty cache",
             f"{'plant':5} {'h':>6} {'steps':>6} {'batch/s':>9} {'C/s':>8} {'C all/s':>9} {'batch/C':>8} "
             f"{'batch/Call':>10} {'C-O2/s':>8} {'Cfast/s':>8} {'cost/s':>8} {'NumPy/s':>8} {'grad/cost':>9} "
             f"{'1st cost':>8} {'1st grad':>8}"]
    for r in res["rows"]:
        lines.append(f"{r['plant']:5} {r['step']:6g} {r['steps']:6d} {r['batch_evals_per_s']:9.0f} "
                     f"{r['c_loop_evals_per_s']:8.0f} {r['c_loop_all_cores_evals_per_s']:9.0f} "
                     f"{r['batch_over_c']:8.2f} {r['batch_over_c_all_cores']:10.2f} "
                     f"{r['c_loop_O2_evals_per_s']:8.0f} {r['c_loop_fast_math_evals_per_s']:8.0f} "
                     f"{r['cost_evals_per_s']:8.0f} {r['numpy_evals_per_s']:8.2f} {r['gradient_over_cost']:9.2f} "
                     f"{r['first_cost_s']:7.2f}s {r['first_gradient_s']:7.2f}s")
    rows = res["rows"]
    if rows:
        worst = min(rows, key=lambda r: r["batch_over_c_all_cores"])
        lines.append(f"cost_batch over all cores of the C loop: worst {worst['batch_over_c_all_cores']:.2f} "
                     f"({worst['plant']} h = {worst['step']:g}; bar: >= 0.8); over {cpus} x one core: worst "
                     f"{min(r['batch_over_c'] / cpus for r in rows):.2f}")
        for r in rows + res.get("compile", []):
            lines.append(f"{r['plant']:5} {r['step']:6g} {r['steps']:6d} first cost {r['first_cost_s']:.2f} s "
                         f"({r['first_cost_cpu_s']:.2f} s CPU), first gradient {r['first_gradient_s']:.2f} s "
                         f"({r['first_gradient_cpu_s']:.2f} s CPU) (build + compile, empty cache)")
        slow = max(rows + res.get("compile", []), key=lambda r: max(r["first_cost_s"], r["first_gradient_s"]))
        lines.append(f"slowest first call from an empty cache: "
                     f"{max(slow['first_cost_s'], slow['first_gradient_s']):.2f} s ({slow['plant']} "
                     f"h = {slow['step']:g}; bar: <= 5 s)")
    wb = [r for r in rows if r["plant"] == "WB" and abs(r["step"] - 0.01) < 1e-12]
    if wb:
        r = wb[0]
        lines.append(f"Wood-Berry at h = 0.01 ({r['steps']} steps): cost_batch reaches "
                     f"{r['batch_over_c_all_cores']:.2f}x all cores of the plain C loop (bar: >= 0.8); "
                     f"a gradient costs {r['gradient_over_cost']:.2f} cost evaluations (bar: <= 5)")
    sc = res.get("scaling")
    if sc:
        lines.append("cost_batch time per element-step against plant size (same number of steps)")
        for r in sc["by_size"]:
            lines.append(f"  {r['plant']:5} {r['n']}x{r['n']} {r['elements']:3d} elements {r['steps']:6d} steps "
                         f"{1e3 * r['eval_s']:8.3f} ms/eval {r['ns_per_element_step']:7.2f} ns/element-step")
        lines.append(f"  4x4 / 2x2 per element-step: {sc['size_ratio_4x4_over_2x2']:.2f} (bar: <= 2)")
        lines.append("cost_batch time against the number of steps (Wood-Berry)")
        for r in sc["by_steps"]:
            lines.append(f"  {r['steps']:6d} steps {1e3 * r['eval_s']:8.3f} ms/eval {r['ns_per_step']:7.2f} ns/step")
        lines.append(f"  largest / smallest ns per step: {sc['steps_ratio_max_over_min']:.2f} (1 = linear)")
    return "\n".join(lines)
