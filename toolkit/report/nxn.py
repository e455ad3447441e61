"""The report's n x n section ("Larger plants"), generated from the n x n study's result files.

:func:`generate` reads ``<results_dir>/<plant>/<algorithm>-<run>.json``
(written by :func:`toolkit.study.runner.run_study` through ``studies/nxn.py``) and
``<results_dir>/study.json`` (the run's settings and wall time, if present:
only the units of that study are shown), checks the results and writes into
``<report_dir>/nxn/`` (every file there is generated, none is edited by hand):

``nxn.tex``
    ``\\section{Larger plants}``: the ``\\Nxn...`` macros of every number its
    text quotes, the text, the tables (plants, steps, RGA, Niederlinski index
    and pairing advice, J per algorithm with the BLT reference, gains per loop,
    step accuracy, stability) and the figure environments.
``<plant>-response.pdf``, ``<plant>-convergence.pdf``
    ``y_i(t)`` with set-points and ``u_i(t)`` of each algorithm's best run and
    of the polished optimum (one row per loop); best J versus evaluations
    (:func:`toolkit.report.paper._convergence_figure`).
``summary.json``
    The statistics (:func:`toolkit.report.paper.summarize`) and every check.

Checks
------
They are computed here, from the gains in the result files, and cached in
``<results_dir>/checks.json`` (keyed by the plant's digest, the step, the
horizon and the gains), so regenerating the report recomputes nothing.

* Accuracy of the study step: :func:`toolkit.analysis.step_accuracy.convergence_rows` at each
  plant's polished optimum (J at ``h``, ``h/2``, ``h/4`` and the Richardson
  limit, CasADi VM).
* Stability: :func:`toolkit.loop.stability.closed_loop_stable` (sampled-loop
  spectral radius and continuous-time Nyquist count) of every unit's polished
  controller (controllers equal to a relative :data:`SAME_GAINS` share one
  check), the BLT reference and, when the polished optimum is unstable, the EA
  point it was polished from. The Nyquist grid of
  :func:`toolkit.loop.stability.frequency_grid` runs to ``1e3 / t_min`` in steps
  set by the delays; on Alatiqi's A1 (a 0.01 min delay) that is 13 million
  frequencies of a 4x4 determinant (>10 GB, many minutes). When the default
  grid would exceed :data:`MAX_NYQUIST_POINTS` the same two tests are run with
  the Nyquist contour's radius ``w_max`` capped so that the grid has that many
  points (the report says so and quotes the cap); the sampled test needs no
  frequency grid and is the independent check. Checks run on a process pool
  (one BLAS thread per worker).
* BLT reference: :func:`toolkit.analysis.classical.blt` (Luyben's biggest log modulus
  PI tuning), with a grid cap :data:`BLT_MAX_POINTS` (:func:`blt_reference`),
  and its J.
* The polished optimum's response (outputs at ``t = T``, ITSE and ISCO) and
  the steady-state inputs ``G(0)^{-1} r``: whether the optimum tracks.

Run as ``python -m toolkit.report.nxn RESULTS_DIR REPORT_DIR``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import time
from pathlib import Path

import numpy as np

from .paper import (ALG_LABEL, DASH, _convergence_figure, _drawing, _element_tex, _figure_env, _finish,
                      _float, _j_decimals, _JsonCache, _macro_defs, _main, _plot_loop, _problem, _rel_pct,
                      _response_curves, _run_pool, _sci, _style, _table, _write_text, fmt, summarize,
                      tex_escape)
from ..study.runner import ALGORITHMS, _jsonable, atomic_write_json, load_results, plant_digest, read_unit

__all__ = ["generate", "stability", "blt_reference", "nyquist_cap", "macro_suffix",
           "MAX_NYQUIST_POINTS", "ERR_TARGET"]

#: Largest Nyquist frequency grid used as is; a plant whose default grid is larger gets ``w_max`` capped.
MAX_NYQUIST_POINTS = 100_000
#: The same for the BLT tuning, which evaluates ``L_cm`` on the grid some 25 times: a PI loop's
#: ``L_cm`` peaks near the loops' crossover, orders of magnitude below the capped ``w_max``
#: (the report shows both).
BLT_MAX_POINTS = 50_000
#: An output farther than this from its unit set-point at t = T counts as not tracked.
TRACK_TOL = 0.5
#: The relative J error at the study step (percent) this study aims at.
ERR_TARGET = 0.1
#: Controllers whose gains agree to this relative tolerance share one stability check (runs that
#: end at the same optimum agree to ~1e-8; the check of each is then the same to that accuracy).
SAME_GAINS = 1e-6
CHECKS_FILE = "checks.json"
CHECKS_SCHEMA = "nxn-checks-1"
_N_LOG = 3000  # log-spaced points of toolkit.loop.stability.frequency_grid
_DIGITS = ("Zero", "One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine")


# ================================================================== helpers
def macro_suffix(key: str) -> str:
    """A plant key as letters only, for macro names: ``A1 -> AOne``, ``my_3x3 -> myThreexThree``."""
    return "".join(_DIGITS[int(c)] if c.isdigit() else c for c in str(key) if c.isascii() and c.isalnum())


def _loopsym(i: int) -> str:
    return f"$y_{{{i + 1}}}$--$u_{{{i + 1}}}$"


def _pairing_tex(pairing) -> str:
    return ", ".join(f"$y_{{{i + 1}}}$--$u_{{{j + 1}}}$" for i, j in enumerate(pairing))


def _num(x, decimals=4) -> str:
    """A number for a macro (text mode)."""
    return fmt(x, decimals, math_mode=False)


def _sig(x, digits=4) -> str:
    """``x`` with ``digits`` significant digits, for a macro."""
    if x is None or not math.isfinite(float(x)):
        return fmt(None if x is None else float(x), 0, math_mode=False)
    x = float(x)
    if x == 0:
        return r"\ensuremath{0}"
    if abs(x) >= 1e7 or abs(x) < 1e-4:
        return rf"\ensuremath{{{_sci(x, digits)}}}"
    dec = max(0, digits - 1 - int(math.floor(math.log10(abs(x)))))
    return rf"\ensuremath{{{x:.{dec}f}}}"


def _inf(v):
    """None (JSON null) back to inf."""
    return math.inf if v is None else float(v)


# ================================================================== checks
def _time_scale_grid_size(plant) -> tuple[int, float, float]:
    """``(points, w_max, theta)`` of :func:`toolkit.loop.stability.frequency_grid`'s default grid, counted
    without building it."""
    from ..loop.stability import _delay_rate, default_w_max
    w_max = default_w_max(plant)
    theta = _delay_rate(plant)
    lin = 0
    if theta > 0 and w_max > 1.0 / theta:
        lin = int(math.ceil((w_max - 1.0 / theta) / (math.pi / (8.0 * theta))))
    return _N_LOG + lin, w_max, theta


def nyquist_cap(plant, max_points: int = MAX_NYQUIST_POINTS) -> float | None:
    """None when ``plant``'s default Nyquist grid has at most ``max_points`` points, else the
    contour radius ``w_max`` at which the grid has about ``max_points`` points."""
    points, _, theta = _time_scale_grid_size(plant)
    if points <= max_points:
        return None
    return 1.0 / theta + (max_points - _N_LOG) * math.pi / (8.0 * theta)


def stability(problem, gains, max_points: int = MAX_NYQUIST_POINTS) -> dict:
    """:func:`toolkit.loop.stability.closed_loop_stable` as plain numbers, with the Nyquist grid capped
    (see the module notes) when the plant's default grid exceeds ``max_points``."""
    from ..loop.stability import STABILITY_TOL, closed_loop_stable, nyquist_stable, sampled_spectral_radius
    g = problem.check_gains(gains)
    plant = problem.loop.plant
    W = nyquist_cap(plant, max_points)
    t0 = time.perf_counter()
    if W is None:
        st = closed_loop_stable(problem, g)
        rho, nyq, sampled = st["spectral_radius"], st["nyquist"], st["sampled_stable"]
    else:
        rho = sampled_spectral_radius(problem, g)
        nyq = nyquist_stable(plant, g, problem.loop.derivative_filter, w_max=W)
        sampled = bool(rho < 1.0 - STABILITY_TOL)
    stable = bool(nyq["stable"])
    return {"stable": stable, "spectral_radius": float(rho), "sampled_stable": bool(sampled),
            "agree": bool(sampled) == stable, "encirclements": int(nyq["encirclements"]),
            "winding": float(nyq["winding"]), "unresolved": int(nyq["unresolved"]),
            "neutral_stable": bool(nyq["neutral"]["stable"]), "min_abs_F": float(nyq["min_abs_F"]),
            "w_max": float(nyq["w"][-1]), "grid_points": int(np.size(nyq["w"])),
            "grid_capped": W is not None, "seconds": time.perf_counter() - t0}


def blt_reference(plant, max_points: int = BLT_MAX_POINTS) -> dict:
    """Luyben's BLT PI gains of ``plant`` (diagonal pairing).

    :func:`toolkit.analysis.classical.blt`, on the grid capped at :func:`nyquist_cap` when the plant's
    default frequency grid has more than ``max_points`` points. A PI loop's ``L_cm`` peaks near
    the loops' crossover, far below the cap, so the cap does not move ``F``.
    """
    from ..analysis.classical import blt
    W = nyquist_cap(plant, max_points)
    r = blt(plant, w_max=W)
    return {"gains": np.asarray(r["gains"], float).tolist(), "F": float(r["F"]),
            "Lcm_db": float(r["Lcm_db"]), "w_peak": float(r["w_peak"]), "target_db": float(r["target_db"]),
            "w_max": None if W is None else float(W)}


class _Cache(_JsonCache):
    """``<results_dir>/checks.json``: check results by (kind, plant digest, step, horizon, gains)."""

    def __init__(self, path: Path):
        super().__init__(path, CHECKS_SCHEMA, "checks_schema")

    @staticmethod
    def key(kind, digest, step, horizon, gains=()) -> str:
        text = json.dumps([kind, digest, repr(float(step)), repr(float(horizon)),
                           [repr(float(x)) for x in gains]])
        return hashlib.sha256(text.encode()).hexdigest()[:24]


def _same(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= SAME_GAINS * np.abs(b) + 1e-12))


def _task(task: dict) -> dict:
    """One check (top level, so that process pools can pickle it)."""
    from ..analysis.step_accuracy import convergence_rows
    kind, plant, step, horizon = task["kind"], task["plant"], task["step"], task["horizon"]
    g = np.asarray(task.get("gains", ()), float)
    t0 = time.perf_counter()
    if kind == "convergence":
        out = convergence_rows(plant, g, step, horizon)
    elif kind == "blt":
        out = blt_reference(plant)
    elif kind == "stability":
        out = stability(_problem(plant, step), g)
    elif kind == "cost":
        out = {"J": _problem(plant, step).cost(g)}
    elif kind == "timing":
        out = _timing(_problem(plant, step), g)
    elif kind == "response":
        sim = _problem(plant, step).simulate(g)
        out = {"y_end": sim.y[:, -1].tolist(), "u_end": sim.u[:, -1].tolist(),
               "max_err_end": float(np.max(np.abs(sim.e[:, -1]))), "itse": sim.itse.tolist(),
               "isco": sim.isco.tolist(), "J": sim.J}
    else:
        raise ValueError(f"unknown check {kind!r}")
    out = dict(out)
    out["seconds"] = time.perf_counter() - t0
    return _jsonable(out)


def _describe(task, res) -> str:
    if task["kind"] == "stability":
        return (f"{'stable' if res['stable'] else 'UNSTABLE'} (rho {res['spectral_radius']:.8f}, "
                f"Z {res['encirclements']})")
    if task["kind"] == "convergence":
        return f"J(h) {res['J'][0]:.10g}, limit {_inf(res['J_limit']):.10g}"
    if task["kind"] == "blt":
        return f"F {res['F']:.6g}"
    return ""


def _run_tasks(plan, cache: _Cache, jobs: int, log) -> None:
    """Compute the checks of ``plan`` (``[(cache key, task, label)]``) missing from ``cache``:
    in a process pool of ``jobs`` workers when there are several, else here. Each result is
    cached as soon as it arrives, so an interrupted report loses only the checks in flight."""
    todo, seen = [], set()
    for k, t, lab in plan:
        if k not in cache.entries and k not in seen:
            seen.add(k)
            todo.append(((k, lab), t))

    def done(tag, t, res):
        cache.put(tag[0], res)
        if log is not None:
            log(f"check {tag[1]}: {_describe(t, res)} ({res['seconds']:.1f} s)")

    _run_pool(todo, _task, jobs, done)


def _plan(key, plant, entry, recs, cache: _Cache, blt=None, opt_unstable=False):
    """The checks of one plant: ``[(cache key, task, label)]`` and its controllers. Without ``blt``
    (phase 1): accuracy, BLT tuning, stability of every unit's polished controller; with the BLT
    result (phase 2): its stability, its cost, the timing and, when the polished optimum is
    unstable (``opt_unstable``), the stability of the EA point it was polished from."""
    digest = plant_digest(plant)
    step, horizon = float(entry["step"]), float(entry["horizon"])
    base = {"plant": plant, "step": step, "horizon": horizon}

    caps = {"blt": f"blt-{BLT_MAX_POINTS}", "stability": f"stability-{MAX_NYQUIST_POINTS}"}

    def item(kind, gains=(), label=""):
        g = [float(x) for x in gains]
        return (cache.key(caps.get(kind, kind), digest, step, horizon, g), {**base, "kind": kind, "gains": g},
                f"{key} {label or kind}")

    opt = entry["optimum"]
    ctrls = []
    for r in sorted(recs, key=lambda r: (ALGORITHMS.index(r["algorithm"]), r["run"])):
        ctrls.append({"kind": "polished", "algorithm": r["algorithm"], "run": int(r["run"]),
                      "gains": list(r["polished_gains"]), "J": _float(r["J_polished"])})
    r_opt = next(r for r in recs if r["algorithm"] == opt["algorithm"] and int(r["run"]) == opt["run"])
    if opt_unstable:  # did the polish make it unstable? check the EA point it started from
        ctrls.append({"kind": "ea", "algorithm": opt["algorithm"], "run": opt["run"],
                      "gains": list(r_opt["gains"]), "J": _float(r_opt["J"])})
    if blt is None:
        plan = [item("convergence", opt["gains"], "accuracy at the polished optimum"), item("blt", (), "BLT tuning")]
    else:
        ctrls.append({"kind": "blt", "algorithm": None, "run": None, "gains": list(blt["gains"]), "J": None})
        plan = [item("cost", blt["gains"], "BLT cost"), item("timing", opt["gains"], "timing"),
                item("response", opt["gains"], "response of the polished optimum")]
    firsts = []
    for c in ctrls:
        c["label"] = _ctrl_label(c)
        prev = next((f for f in firsts if _same(f["gains"], c["gains"])), None)
        c["check"] = prev["check"] if prev is not None else item("stability", c["gains"], c["label"])[0]
        c["same_as"] = None if prev is None else prev["label"]
        if prev is None:
            firsts.append(c)
            if blt is None or c["kind"] != "polished":
                plan.append(item("stability", c["gains"], f"stability of {c['label']}"))
    return plan, ctrls


def _checks(keys, plants, entries, recs_by, cache: _Cache, jobs: int, log) -> dict:
    """Every plant's checks, computed (in parallel) where the cache lacks them."""
    t0 = time.perf_counter()
    before = cache.computed
    plans = {k: _plan(k, plants[k], entries[k], recs_by[k], cache) for k in keys}
    # round robin over the plants, so that the workers start on different plants
    lists = [plans[k][0] for k in keys]
    order = [lst[i] for i in range(max(map(len, lists))) for lst in lists if i < len(lst)]
    _run_tasks(order, cache, jobs, log)
    blts = {k: cache.entries[plans[k][0][1][0]] for k in keys}

    def opt_unstable(k):
        o = entries[k]["optimum"]
        c = next(c for c in plans[k][1] if c["algorithm"] == o["algorithm"] and c["run"] == o["run"])
        return not cache.entries[c["check"]]["stable"]

    plans2 = {k: _plan(k, plants[k], entries[k], recs_by[k], cache, blt=blts[k], opt_unstable=opt_unstable(k))
              for k in keys}
    heavy = [x for k in keys for x in plans2[k][0] if x[1]["kind"] == "stability"]
    _run_tasks(heavy, cache, jobs, log)
    _run_tasks([x for k in keys for x in plans2[k][0] if x[1]["kind"] != "stability"], cache, 1, log)
    out = {}
    for k in keys:
        plan, ctrls = plans2[k]
        conv = cache.entries[plans[k][0][0][0]]
        blt_J = cache.entries[plan[0][0]]["J"]
        timing = cache.entries[plan[1][0]]
        response = cache.entries[plan[2][0]]
        for c in ctrls:
            c["stability"] = cache.entries[c.pop("check")]
            if c["kind"] == "blt":
                c["J"] = _inf(blt_J)
        prob_plant = plants[k]
        points, w_max0, _ = _time_scale_grid_size(prob_plant)
        out[k] = {"convergence": conv, "blt": blts[k], "blt_J": _inf(blt_J), "controllers": ctrls,
                  "timing": timing, "response": response, "grid_points": points, "grid_w_max": w_max0,
                  "grid_cap": nyquist_cap(prob_plant)}
    if log is not None:
        log(f"checks: {cache.computed - before} computed, the others from {cache.path} "
            f"({time.perf_counter() - t0:.1f} s)")
    return out


def _timing(prob, gains, n: int = 16, repeats: int = 3) -> dict:
    """CPU ms per compiled cost evaluation on one thread (best of ``repeats`` batches of ``n``)."""
    G = np.tile(np.asarray(gains, float), (n, 1))
    prob.cost_batch(G[:2], workers=1)  # compiled code loaded (disk cache), map built
    best = math.inf
    for _ in range(repeats):
        c0 = time.process_time()
        prob.cost_batch(G, workers=1)
        best = min(best, (time.process_time() - c0) / n)
    return {"ms_per_eval": 1e3 * best, "batch": n, "threads": 1}


def _tau(rho, h):
    """Time constant ``h / ln(rho)`` of the sampled loop's slowest mode (None for rho = 1 or unknown)."""
    if rho is None or not math.isfinite(rho) or rho <= 0 or rho == 1.0:
        return None
    return h / math.log(rho)


def _ctrl_label(c) -> str:
    if c["kind"] == "blt":
        return "BLT PI"
    a = ALG_LABEL[c["algorithm"]]
    return f"{a} run {c['run']}, polished" if c["kind"] == "polished" else f"{a} run {c['run']}, EA (before polish)"


# ================================================================== selection
def _select(records, meta) -> list[dict]:
    """The records of the study described by ``meta`` (all records when ``meta`` says nothing)."""
    plants = meta.get("plants")
    algs = meta.get("algorithms")
    runs = meta.get("runs")
    budget = meta.get("budget")
    steps = meta.get("steps") or {}
    pol = meta.get("polish_options")
    out = []
    for r in records:
        if plants is not None and r["plant"] not in plants:
            continue
        if algs is not None and r["algorithm"] not in algs:
            continue
        if runs is not None and int(r["run"]) >= int(runs):
            continue
        if budget is not None and r.get("budget") != budget:
            continue
        if steps.get(r["plant"]) is not None and r.get("step") != steps[r["plant"]]:
            continue
        if pol is not None and (r.get("polish_options") or {}) != pol:
            continue
        out.append(r)
    if plants is not None:
        order = {p: k for k, p in enumerate(plants)}
        out.sort(key=lambda r: (order[r["plant"]], ALGORITHMS.index(r["algorithm"]), int(r["run"])))
    return out


def _load_plant(key, recs, meta):
    from ..plants.registry import load_plant
    src = next((r["plant_source"] for r in recs if r.get("plant_source")), None)
    src = src or (meta.get("sources") or {}).get(key)
    plant = load_plant(src if src else key)
    want = next((r.get("plant_digest") for r in recs if r.get("plant_digest")), None)
    if want is not None and plant_digest(plant) != want:
        raise ValueError(f"plant {key!r}: {src} has changed since its units were computed; "
                         f"run studies/nxn.py again")
    return plant, src


# ================================================================== tables
def _plants_tex(keys, plants, entries) -> str:
    """The transfer matrices, one display per plant (n x n does not fit _report's 2x2 table)."""
    lines = [r"% generated by toolkit.report.nxn -- do not edit", r"\begin{table}[htbp]", r"\centering",
             r"\caption{The larger plants as simulated: transfer matrices $G(s)$, element $(i,j)$ from "
             r"input $u_j$ to output $y_i$, times in each plant's time unit.}", r"\label{tab:nxn-plants}"]
    for k, key in enumerate(keys):
        pl = plants[key]
        n, m = pl.shape
        rows = [" & ".join(_element_tex(pl[i, j]).strip("$") for j in range(m)) for i in range(n)]
        lines += [rf"\par\medskip{{\small {tex_escape(pl.name)} ({tex_escape(key)}), {n}$\times${m}}}\par\smallskip",
                  r"\resizebox{\ifdim\width>\linewidth\linewidth\else\width\fi}{!}{$\displaystyle G(s) = "
                  r"\begin{bmatrix}" + r" \\[8pt] ".join(rows) + r"\end{bmatrix}$}"]
    lines += [r"\end{table}", ""]
    return "\n".join(lines)


def _facts_tex(keys, plants, entries, checks, sources) -> str:
    from ..loop.problem import default_step
    body = []
    for key in keys:
        pl, e = plants[key], entries[key]
        h0 = default_step(pl)
        cells = [tex_escape(key), f"{pl.shape[0]}$\\times${pl.shape[1]}", f"{e['horizon']:g}",
                 tex_escape(e["time_unit"]), f"{h0:g}", str(round(e["horizon"] / h0)), f"{e['step']:g}",
                 str(round(e["horizon"] / e["step"])), fmt(checks[key]["timing"]["ms_per_eval"], 2),
                 "file" if sources.get(key) else "catalogue"]
        body.append(" & ".join(cells) + r" \\")
    header = [r" & & & & \multicolumn{2}{c}{default step} & \multicolumn{2}{c}{study step} & & \\",
              r"\cmidrule(lr){5-6}\cmidrule(lr){7-8}",
              r"Plant & size & $T$ & unit & $h_0$ & $N_0$ & $h$ & $N$ & ms/eval. & source \\"]
    cap = ("Horizon $T$, the default step $h_0$ (\\texttt{toolkit.default\\_step}) and the study step $h$ "
           "with their numbers of steps $N = T/h$, and the CPU time of one compiled cost evaluation at the "
           "study step (one thread, best of three batches of 16, measured when the report was first generated).")
    return _table(cap, "tab:nxn-steps", "lrrlrrrrrl", header, body)


def _rga_tex(keys, plants) -> str:
    nmax = max(plants[k].shape[1] for k in keys)
    body = []
    for k, key in enumerate(keys):
        lam = np.asarray(plants[key].rga(), float)
        for i in range(lam.shape[0]):
            cells = [tex_escape(key) if i == 0 else "", f"$y_{{{i + 1}}}$"]
            cells += [(r"$\mathbf{" + fmt(v, 4).strip("$") + "}$") if i == j else fmt(v, 4)
                      for j, v in enumerate(lam[i])]
            cells += [""] * (nmax - lam.shape[1])
            body.append(" & ".join(cells) + r" \\")
        if k < len(keys) - 1:
            body.append(r"\addlinespace")
    header = [r"Plant & row & " + " & ".join(f"$u_{{{j + 1}}}$" for j in range(nmax)) + r" \\"]
    cap = ("Relative gain arrays $\\Lambda = G(0) \\otimes (G(0)^{-1})^T$ (\\texttt{Plant.rga}); the "
           "diagonal, which the study pairs, in bold.")
    return _table(cap, "tab:nxn-rga", "ll" + "r" * nmax, header, body)


def _pairing_tex_table(keys, adv) -> str:
    body = []
    for key in keys:
        a = adv[key]
        d, r = a["diagonal"], a["recommended"]
        cells = [tex_escape(key), fmt(d["niederlinski"], 4), ", ".join(fmt(x, 3) for x in d["rga"]),
                 fmt(d["score"], 3), "yes" if d["feasible"] else "no"]
        if r is None:
            cells += ["none acceptable", DASH, DASH]
        else:
            cells += ["diagonal" if r["pairing"] == d["pairing"] else _pairing_tex(r["pairing"]),
                      fmt(r["niederlinski"], 4), fmt(r["score"], 3)]
        cells.append(f"{a['feasible']}/{a['options']}")
        body.append(" & ".join(cells) + r" \\")
    header = [r" & \multicolumn{4}{c}{diagonal pairing (studied)} & \multicolumn{3}{c}{recommended} & \\",
              r"\cmidrule(lr){2-5}\cmidrule(lr){6-8}",
              r"Plant & NI & $\lambda_{ii}$ & $\sum|\ln\lambda_{ii}|$ & ok & pairing & NI & "
              r"$\sum|\ln\lambda_{ii}|$ & ok/all \\"]
    cap = ("Niederlinski index $\\mathrm{NI} = \\det G(0) / \\prod_i g_{ii}(0)$ and paired relative gains of "
           "the diagonal pairing, and the pairing recommended by \\texttt{toolkit.pairing\\_advice} (all "
           "$n!$ pairings; acceptable (ok) when every $\\lambda_{ii} > 0$ and $\\mathrm{NI} > 0$; among "
           "those, least $\\sum_i|\\ln\\lambda_{ii}|$); ok/all counts the acceptable pairings.")
    return _table(cap, "tab:nxn-pairing", "lrlrlllrr", header, body, size=r"\footnotesize")


def _j_table(keys, entries, checks) -> str:
    body = []
    for k, key in enumerate(keys):
        e, c = entries[key], checks[key]
        algs = e["algorithms"]
        d = _j_decimals([s["mean"] for s in algs.values()] + [e["optimum"]["J"], c["blt_J"]])
        for j, (a, s) in enumerate(algs.items()):
            cells = [tex_escape(key) if j == 0 else "", ALG_LABEL[a], str(s["runs"]), fmt(s["mean"], d),
                     fmt(s["std"], d), fmt(s["min"], d), fmt(s["polished_min"], d)]
            body.append(" & ".join(cells) + r" \\")
        o = e["optimum"]
        body.append(" & ".join(["", r"\multicolumn{5}{l}{polished optimum (best of all runs, "
                                f"{ALG_LABEL[o['algorithm']]} run {o['run']})}}", fmt(o["J"], d)]) + r" \\")
        body.append(" & ".join(["", r"\multicolumn{5}{l}{BLT PI reference (\texttt{toolkit.\_baselines.blt})}",
                                fmt(c["blt_J"], d)]) + r" \\")
        if k < len(keys) - 1:
            body.append(r"\addlinespace")
    header = [r"Plant & Alg. & runs & mean $J$ & std $J$ & best $J$ & polished $J$ \\"]
    cap = ("Cost $J$ on the larger plants at the study step: mean and sample standard deviation of the EA's "
           "best $J$ over the runs, the best run, and the best polished $J$ of that algorithm's runs; then the "
           "polished optimum and, for reference, the BLT PI tuning.")
    return _table(cap, "tab:nxn-j", "llrrrrr", header, body)


def _gains_table(key, plant, entry, check, label) -> str:
    n = plant.shape[0]
    rows = [(ALG_LABEL[a] + " (EA)", s["best_gains"]) for a, s in entry["algorithms"].items()]
    rows.append(("Polished", entry["optimum"]["gains"]))
    rows.append(("BLT PI", check["blt"]["gains"]))
    lo, hi = entry.get("bounds", (None, None))
    body = []
    for i in range(n):
        for j, (name, g) in enumerate(rows):
            cells = [_loopsym(i) if j == 0 else "", name] + [fmt(v, 6) for v in g[3 * i:3 * i + 3]]
            body.append(" & ".join(cells) + r" \\")
        if i < n - 1:
            body.append(r"\addlinespace")
    header = [r"Loop & Controller & $K_p$ & $K_i$ & $K_d$ \\"]
    out_box = lo is not None and any(not (lo <= v <= hi) for v in check["blt"]["gains"])
    note = (f"The BLT gains are outside the EAs' search box [{lo:g}, {hi:g}]." if out_box else None)
    cap = (f"Tuned gains of {tex_escape(plant.name)} ({tex_escape(key)}), per loop: the EA gains of each "
           f"algorithm's best run, the polished optimum and the BLT PI reference "
           f"($u_i = K_p e_i + K_i\\int e_i\\,dt + K_d\\,de_i/dt$).")
    return _table(cap, label, "llrrr", header, body, note=note, size=r"\footnotesize")


def _accuracy_table(keys, entries, checks) -> str:
    body = []
    for key in keys:
        c = checks[key]["convergence"]
        J = [_inf(v) for v in c["J"]]
        lim = _inf(c["J_limit"])
        d = _j_decimals(J + [lim])
        err = [_rel_pct(v, lim) for v in J[:2]]
        cells = [tex_escape(key), f"{c['step']:g}"] + [fmt(v, d) for v in J] + \
                [fmt(c["order"], 2) if c["order"] is not None else DASH, fmt(lim, d)] + [fmt(v, 4) for v in err]
        body.append(" & ".join(cells) + r" \\")
    header = [r"Plant & $h$ & $J(h)$ & $J(h/2)$ & $J(h/4)$ & order & $J$ limit & err.\ $h$ (\%) & "
              r"err.\ $h/2$ (\%) \\"]
    cap = ("Accuracy of the study step at each plant's polished optimum (\\texttt{toolkit.\\_cli.convergence\\_rows}, "
           "CasADi VM): $J$ at the study step $h$, $h/2$ and $h/4$, the observed order "
           "$\\log_2\\frac{J(h)-J(h/2)}{J(h/2)-J(h/4)}$ (a dash where the differences change sign), the "
           "Richardson limit (with that order, else 2) and the relative error of $J(h)$ and $J(h/2)$ from it.")
    return _table(cap, "tab:nxn-accuracy", "lrrrrrrrr", header, body, size=r"\footnotesize")


def _steady_state(plant, horizon):
    """``u_ss = G(0)^{-1} r`` for the unit set-points and the ISCO ``T |u_ss|^2`` it alone would cost."""
    u = np.linalg.solve(plant.dcgain(), np.ones(plant.shape[0]))
    return u, float(horizon * u @ u)


def _steady_table(keys, plants, entries, checks) -> str:
    body = []
    for key in keys:
        e, c = entries[key], checks[key]
        u, isco = _steady_state(plants[key], e["horizon"])
        r = c["response"]
        d = _j_decimals([e["optimum"]["J"], isco])
        cells = [tex_escape(key), ", ".join(fmt(x, 3) for x in u), fmt(isco, d), fmt(e["optimum"]["J"], d),
                 fmt(sum(r["itse"]), d), fmt(sum(r["isco"]), d), ", ".join(fmt(x, 3) for x in r["y_end"]),
                 fmt(r["max_err_end"], 3)]
        body.append(" & ".join(cells) + r" \\")
    header = [r" & \multicolumn{2}{c}{steady state} & \multicolumn{5}{c}{polished optimum} \\",
              r"\cmidrule(lr){2-3}\cmidrule(lr){4-8}",
              r"Plant & $u_{ss} = G(0)^{-1} r$ & $T\,|u_{ss}|^2$ & $J$ & ITSE & ISCO & $y(T)$ & "
              r"$\max_i|e_i(T)|$ \\"]
    cap = ("What tracking costs: the steady-state inputs $u_{ss}$ that hold every output at its unit set-point, "
           "the ISCO $T\\,|u_{ss}|^2$ they alone would add over the horizon, and the polished optimum's $J$, its "
           "ITSE and ISCO parts (summed over the loops), its outputs at $t = T$ and its largest error there.")
    return _table(cap, "tab:nxn-steady", "llrrrrlr", header, body, size=r"\footnotesize")


def _stability_table(keys, entries, checks) -> str:
    body = []
    for k, key in enumerate(keys):
        c = checks[key]
        d = _j_decimals([x["J"] for x in c["controllers"]])
        first = True
        for x in c["controllers"]:
            s = x["stability"]
            lab = x["label"] + (f" (= {x['same_as'].split(',')[0]})" if x.get("same_as") else "")
            cells = [tex_escape(key) if first else "", lab, fmt(x["J"], d), fmt(s["spectral_radius"], 6),
                     fmt(_tau(s["spectral_radius"], entries[key]["step"]), 1),
                     "stable" if s["sampled_stable"] else "unstable", str(s["encirclements"]),
                     r"\textbf{stable}" if s["stable"] else r"\textbf{unstable}",
                     "yes" if s["agree"] else r"\textbf{no}"]
            body.append(" & ".join(cells) + r" \\")
            first = False
        if k < len(keys) - 1:
            body.append(r"\addlinespace")
    header = [r"Plant & Controller & $J$ & $\rho$ & $h/\ln\rho$ & sampled & $Z$ & continuous & agree \\"]
    capped = [key for key in keys if checks[key]["grid_cap"] is not None]
    note = None
    if capped:
        note = ("Nyquist contour radius capped (see the text) for " + ", ".join(tex_escape(k) for k in capped) + ".")
    cap = ("Closed-loop stability (\\texttt{toolkit.\\_stability.closed\\_loop\\_stable}) of every unit's polished "
           "controller, the BLT reference and, where the polished optimum is unstable, the EA point it was polished "
           "from: spectral radius $\\rho$ of "
           "the sampled loop at the study step, the time constant $h/\\ln\\rho$ of its slowest mode (in the plant's "
           "time unit; negative: decaying, positive: growing as $e^{t/\\tau}$) and the sampled verdict "
           "($\\rho < 1$), the number $Z$ of closed-loop poles "
           "in the right half plane from the Nyquist count with exact delays and the continuous-time verdict "
           "(which also requires a stable neutral part), and whether the two verdicts agree. A controller marked "
           "(= \\ldots) has the gains of the one named to a relative $10^{-6}$ and shares its check.")
    return _table(cap, "tab:nxn-stability", "llrrrlrll", header, body, note=note, size=r"\footnotesize")


# ================================================================== figures
def _response_figure(key, plant, entry, out: Path) -> Path:
    """One row per loop: ``y_i`` with its set-point (left), ``u_i`` (right); best run of each
    algorithm and the polished optimum (a best run above POOR x the optimum is named, not drawn)."""
    import matplotlib.pyplot as plt

    from ..loop.problem import Problem
    prob = Problem(plant, step=entry["step"])
    sims = _response_curves(prob, entry)
    n = prob.n
    unit = plant.time_unit
    clean = lambda s: str(s).replace("$", "")  # noqa: E731
    with _style():
        fig, axes = plt.subplots(n, 2, figsize=(6.3, 1.35 * n + 0.9), sharex=True, squeeze=False)
        for i in range(n):
            ay, au = axes[i, 0], axes[i, 1]
            _plot_loop(ay, au, prob, sims, i)
            ay.set_xlim(0, prob.horizon)
            yn, un = clean(plant.outputs[i]), clean(plant.inputs[i])
            ay.set_ylabel(f"$y_{{{i + 1}}}$" + ("" if yn == f"y{i + 1}" else f" ({yn})"))
            au.set_ylabel(f"$u_{{{i + 1}}}$" + ("" if un == f"u{i + 1}" else f" ({un})"))
            if i == 0:
                ay.set_title("process variables $y_i(t)$ and set-points")
                au.set_title("manipulated variables $u_i(t)$")
        for ax in axes[-1]:
            ax.set_xlabel(f"time $t$ ({clean(unit)})")
        h, lab = axes[0, 0].get_legend_handles_labels()
        fig.legend(h, lab, loc="lower center", ncol=min(len(lab), 5 if max(len(x) for x in lab) < 20 else 3),
                   bbox_to_anchor=(0.5, -0.01))
        fig.suptitle(f"{clean(plant.name)} ({key}): unit set-point steps in every loop at $t = 0$", y=0.995)
        return _finish(fig, out / f"{key}-response.pdf", rect=(0, 0.6 / (1.35 * n + 0.9), 1, 0.98))


def _figures_tex(keys, entries, macros) -> str:
    lines = []
    for key in keys:
        P = macros[key]
        lines += _figure_env([f"generated/nxn/{key}-response.pdf"],
                             rf"\NxnName{P} ({tex_escape(key)}): process variables $y_i(t)$ with their set-points "
                             rf"(left) and manipulated variables $u_i(t)$ (right), one row per loop, for the best run of "
                             rf"each algorithm and the polished optimum; time in \NxnTimeUnit{P}.",
                             f"fig:nxn-response-{key}")
    lines += _figure_env([f"generated/nxn/{key}-convergence.pdf" for key in keys],
                         r"Convergence on the larger plants: best $J$ found versus cost evaluations, median "
                         r"(line) and min--max band (shaded) over the runs of each algorithm; dashed, the polished "
                         r"optimum. Log scale.", "fig:nxn-convergence", half=True, hfill_last=True)
    return _space_macros("\n".join(lines))


# ================================================================== the section
def _refs(word, prefix, keys) -> str:
    if len(keys) == 1:
        return rf"{word}~\ref{{{prefix}{keys[0]}}}"
    return rf"{word}s~\ref{{{prefix}{keys[0]}}}--\ref{{{prefix}{keys[-1]}}}"


def _space_macros(text: str) -> str:
    """``\\NxnX word`` -> ``\\NxnX{} word``: a macro in running text keeps the space after it."""
    return re.sub(r"(\\Nxn[A-Za-z]+)(?=[ (])", r"\1{}", text)


def _advice(plant) -> dict:
    from ..plants.pairing import niederlinski, pairing_advice
    adv = pairing_advice(plant)
    n = plant.shape[0]
    diag = next(o for o in adv.options if o.pairing == tuple(range(n)))

    def opt(o):
        return None if o is None else {"pairing": list(o.pairing), "rga": list(o.rga),
                                       "niederlinski": float(o.niederlinski), "score": float(o.score),
                                       "feasible": bool(o.feasible)}
    d = opt(diag)
    d["niederlinski"] = float(niederlinski(plant))
    return {"diagonal": d, "recommended": opt(adv.recommended), "options": len(adv.options),
            "feasible": int(sum(o.feasible for o in adv.options)), "explain": adv.explain()}


def _section(keys, plants, entries, checks, adv, recs_by, records, meta, sources) -> tuple[str, dict]:
    from ..loop.problem import MAX_DEFAULT_STEPS, default_step
    from ..loop.stability import dynamic_time_scale
    macros = {}
    used = set()
    for key in keys:
        P = macro_suffix(key) or "Plant"
        while P in used:
            P += "X"
        used.add(P)
        macros[key] = P
    defs: list[tuple[str, str]] = []

    def d(name, value):
        defs.append(("Nxn" + name, value))

    runs = sorted({int(r["run"]) for r in records})
    budgets = sorted({int(r["budget"]) for r in records})
    d("NumPlants", str(len(keys)))
    d("Runs", str(len(runs)))
    d("Budget", ", ".join(str(b) for b in budgets))
    d("NumUnits", str(len(records)))
    d("SeedZero", ", ".join(str(s) for s in sorted({r.get("seed0") for r in records if r.get("seed0") is not None})))
    d("Jobs", str(meta.get("jobs", DASH)))
    wall = meta.get("wall_time")
    d("WallTime", _num(wall, 1) if wall is not None else DASH)
    d("WallTimeMin", _num(wall / 60, 1) if wall is not None else DASH)
    d("UnitTime", _num(sum(float(r.get("wall_time", {}).get("total", 0.0)) for r in records), 1))
    d("GainLo", _num(records[0]["bounds"][0], 0))
    d("GainHi", _num(records[0]["bounds"][1], 0))
    d("ErrTarget", _num(ERR_TARGET, 1))
    d("MaxPoints", str(MAX_NYQUIST_POINTS))
    d("MaxDefaultSteps", f"{MAX_DEFAULT_STEPS:,}".replace(",", r"\,"))
    d("TrackTol", _num(TRACK_TOL, 1))
    d("StudyKind", "quick" if meta.get("quick") else "full")
    d("PolishConverged", str(sum(bool(r.get("polish", {}).get("success")) for r in records)))
    errs, n_pol, n_pol_st, n_chk, n_agree = [], 0, 0, 0, 0
    for key in keys:
        P, pl, e, c, a = macros[key], plants[key], entries[key], checks[key], adv[key]
        h0 = default_step(pl)
        dec = _j_decimals([s["mean"] for s in e["algorithms"].values()] + [e["optimum"]["J"]])
        d("Name" + P, tex_escape(pl.name))
        d("Size" + P, rf"\ensuremath{{{pl.shape[0]}\times {pl.shape[1]}}}")
        d("Horizon" + P, f"{e['horizon']:g}")
        d("TimeUnit" + P, tex_escape(e["time_unit"]))
        d("Step" + P, f"{e['step']:g}")
        d("Steps" + P, str(round(e["horizon"] / e["step"])))
        d("DefaultStep" + P, f"{h0:g}")
        d("DefaultSteps" + P, str(round(e["horizon"] / h0)))
        d("StepRatio" + P, f"{e['step'] / h0:g}")
        d("MsPerEval" + P, _num(c["timing"]["ms_per_eval"], 2))
        d("Jpol" + P, _num(e["optimum"]["J"], dec))
        d("JpolAlg" + P, ALG_LABEL[e["optimum"]["algorithm"]])
        d("JpolRun" + P, str(e["optimum"]["run"]))
        lo, hi = e["bounds"]
        gopt_ = np.asarray(e["optimum"]["gains"], float)
        d("NumAtBound" + P, str(int(np.sum((np.abs(gopt_ - lo) <= 1e-9 * (hi - lo))
                                           | (np.abs(gopt_ - hi) <= 1e-9 * (hi - lo))))))
        d("NumGains" + P, str(gopt_.size))
        d("JeaBest" + P, _num(e["ea_best"], dec))
        d("PolishGain" + P, _num(_rel_pct(e["ea_best"], e["optimum"]["J"]), 4))
        d("Jblt" + P, _num(c["blt_J"], dec))
        d("BltRatio" + P, _sig(c["blt_J"] / e["optimum"]["J"], 3) if math.isfinite(c["blt_J"]) else DASH)
        d("BltF" + P, _sig(c["blt"]["F"], 4))
        d("BltWpeak" + P, _sig(c["blt"].get("w_peak"), 3))
        d("BltCap" + P, _sig(c["blt"]["w_max"], 3) if c["blt"].get("w_max") else DASH)
        d("LowestMeanAlg" + P, ALG_LABEL[e["lowest_mean"]] if e.get("lowest_mean") else DASH)
        conv = c["convergence"]
        lim = _inf(conv["J_limit"])
        err = _rel_pct(_inf(conv["J"][0]), lim)
        errs.append((abs(err) if err is not None else math.inf, key))
        d("Err" + P, _num(err, 4))
        d("ErrHalf" + P, _num(_rel_pct(_inf(conv["J"][1]), lim), 4))
        d("Jlimit" + P, _num(lim, dec))
        d("Order" + P, _num(conv["order"], 2) if conv.get("order") is not None else DASH)
        dg, rec = a["diagonal"], a["recommended"]
        d("NI" + P, _sig(dg["niederlinski"], 4))
        d("DiagScore" + P, _sig(dg["score"], 3))
        d("DiagLambda" + P, ", ".join(_sig(x, 3) for x in dg["rga"]))
        d("DiagOK" + P, "acceptable" if dg["feasible"] else "not acceptable")
        d("NumPairings" + P, str(a["options"]))
        d("NumFeasible" + P, str(a["feasible"]))
        if rec is None:
            d("RecPairing" + P, "no pairing")
            d("RecScore" + P, DASH)
            d("RecNI" + P, DASH)
        else:
            d("RecPairing" + P, "the diagonal" if rec["pairing"] == dg["pairing"] else _pairing_tex(rec["pairing"]))
            d("RecScore" + P, _sig(rec["score"], 3))
            d("RecNI" + P, _sig(rec["niederlinski"], 4))
        pol = [x for x in c["controllers"] if x["kind"] == "polished"]
        st = [x["stability"] for x in c["controllers"]]
        n_pol += len(pol)
        n_pol_st += sum(x["stability"]["stable"] for x in pol)
        n_chk += len(st)
        n_agree += sum(s["agree"] for s in st)
        d("NumPolished" + P, str(len(pol)))
        d("NumPolishedStable" + P, str(sum(x["stability"]["stable"] for x in pol)))
        d("MaxRhoPolished" + P, _num(max(x["stability"]["spectral_radius"] for x in pol), 6))
        opt_ctrl = next((x for x in pol if x["algorithm"] == e["optimum"]["algorithm"]
                         and x["run"] == e["optimum"]["run"]), pol[0])
        d("OptStable" + P, "stable" if opt_ctrl["stability"]["stable"] else "unstable")
        d("NumPolishedUnstable" + P, str(sum(not x["stability"]["stable"] for x in pol)))
        rho = opt_ctrl["stability"]["spectral_radius"]
        tau = _tau(rho, e["step"])
        d("RhoOpt" + P, _num(rho, 8))
        d("TauOpt" + P, _sig(tau, 3) if tau is not None else DASH)
        d("TauRatio" + P, _sig(tau / e["horizon"], 2) if tau is not None else DASH)
        K0 = np.diag(pl.dcgain())
        gopt = np.asarray(e["optimum"]["gains"], float).reshape(-1, 3)
        wrong = [i for i in range(pl.shape[0]) if gopt[i, 1] * K0[i] < 0]
        d("WrongSignLoops" + P, ", ".join(str(i + 1) for i in wrong) if wrong else "none")
        d("NumWrongSign" + P, str(len(wrong)))
        d("BltStable" + P, "stable" if c["controllers"][-1]["stability"]["stable"] else "unstable")
        d("GridPoints" + P, _sig(c["grid_points"], 3))
        d("GridWmax" + P, _sig(c["grid_w_max"], 3))
        d("GridCap" + P, _sig(c["grid_cap"], 3) if c["grid_cap"] is not None else DASH)
        d("Tmin" + P, f"{dynamic_time_scale(pl):g}")
        uss, isco_ss = _steady_state(pl, e["horizon"])
        d("IscoSS" + P, _num(isco_ss, dec))
        d("IscoRatio" + P, _sig(isco_ss / e["optimum"]["J"], 3))
        d("UssMax" + P, _sig(float(np.max(np.abs(uss))), 3))
        d("EndErr" + P, _sig(c["response"]["max_err_end"], 3))
        y_end = np.asarray(c["response"]["y_end"], float)
        d("Untracked" + P, ", ".join(f"$y_{{{i + 1}}}$" for i in range(y_end.size) if abs(1.0 - y_end[i]) > TRACK_TOL)
          or "none")
    worst = max(errs)
    d("MaxErr", _num(worst[0], 4))
    d("MaxErrPlant", tex_escape(worst[1]))
    d("ErrVerdict", "below" if worst[0] <= ERR_TARGET else "above")
    d("NumPolished", str(n_pol))
    d("NumPolishedStable", str(n_pol_st))
    d("NumChecked", str(n_chk))
    d("NumAgree", str(n_agree))

    M = macros
    L = [r"% generated by toolkit.report.nxn -- do not edit",
         r"% the n x n study (studies/nxn.py); every number of the text is a macro defined here",
         *_macro_defs(defs)]
    n_defs = len(L)
    plist = ", ".join(rf"\NxnName{M[k]} ({tex_escape(k)}, \NxnSize{M[k]})" for k in keys)
    L += ["", r"\section{Larger plants}\label{sec:nxn}"]
    if meta.get("quick"):
        L += [r"\begin{center}", r"\fbox{\parbox{0.9\linewidth}{\textbf{Quick study.} These results come from "
              r"the smoke-test configuration (\texttt{nxn.py --quick}: \NxnRuns{} run(s) of \NxnBudget{} "
              r"evaluations, Ipopt iterations capped). They check the pipeline, not the plants: run "
              r"\texttt{studies/nxn.py} without \texttt{--quick} for the full study.}}", r"\end{center}"]
    L += [rf"The procedure of the paper's study is applied to larger plants: {plist} "
          r"(Table~\ref{tab:nxn-plants}). Loop $i$ pairs output $y_i$ with input $u_i$ (the diagonal of the "
          r"plant as tabulated), the cost is the sum over all loops of ITSE and ISCO for unit set-point steps "
          r"in every loop at $t = 0$, every gain is searched in $[\NxnGainLo, \NxnGainHi]$, each algorithm had "
          r"\NxnRuns{} run(s) per plant of \NxnBudget{} cost evaluations, and the best point of every run was "
          r"polished by Ipopt (converged in \NxnPolishConverged{} of the \NxnNumUnits{} units). The study "
          r"(\texttt{studies/nxn.py}, \NxnStudyKind) took \NxnWallTime\,s (\NxnWallTimeMin\,min) of wall time "
          r"on \NxnJobs{} process(es).", ""]
    L += [r"\subsection{Interaction and pairing}",
          r"Table~\ref{tab:nxn-rga} gives the relative gain arrays and Table~\ref{tab:nxn-pairing} the "
          r"Niederlinski index and the steady-state pairing screen."]
    for k in keys:
        P = M[k]
        L.append(rf"For {tex_escape(k)} the diagonal pairing has $\mathrm{{NI}} = \NxnNI{P}$ and "
                 rf"$\lambda_{{ii}} = \NxnDiagLambda{P}$, so it is \NxnDiagOK{P}; of the \NxnNumPairings{P} "
                 rf"pairings \NxnNumFeasible{P} are acceptable and the screen recommends \NxnRecPairing{P} "
                 rf"($\sum_i|\ln\lambda_{{ii}}| = \NxnRecScore{P}$, against \NxnDiagScore{P} for the diagonal).")
    L += [r"The study tunes the diagonal pairing on every plant, as the plants are tabulated; where the "
          r"screen recommends another pairing the results below are those of the diagonal.", ""]
    L += [_plants_tex(keys, plants, entries), _rga_tex(keys, plants), _pairing_tex_table(keys, adv)]
    L += [r"\subsection{Sample step and its accuracy}",
          r"Table~\ref{tab:nxn-steps} lists the steps. The default step (the largest 1-2-5 step no larger than "
          r"a twentieth of the shortest delay or lag that divides every delay, coarsened where that would take "
          r"more than \NxnMaxDefaultSteps{} steps over the horizon) gives "
          + ", ".join(rf"{tex_escape(k)} \NxnDefaultSteps{M[k]} steps of \NxnDefaultStep{M[k]}\,\NxnTimeUnit{M[k]}"
                      for k in keys)
          + r". The study samples at "
          + ", ".join(rf"\NxnStep{M[k]}\,\NxnTimeUnit{M[k]} ({tex_escape(k)}, \NxnSteps{M[k]} steps, "
                      rf"\NxnMsPerEval{M[k]}\,ms of CPU time per cost evaluation)" for k in keys) + "."]
    coarse = [k for k in keys if entries[k]["step"] > default_step(plants[k]) * (1 + 1e-9)]
    if coarse:
        L[-1] += (" For " + ", ".join(tex_escape(k) for k in coarse)
                  + r" that is coarser than the default step: the time of a cost evaluation grows with the "
                    r"number of steps, the generated code with its delay lines (which grow as $1/h$) and the "
                    r"VM-evaluated Ipopt polish with both, and the coarser step keeps the full study to minutes on "
                    r"two cores.")
    L[-1] += (r" Where the step does not divide every delay the sampled loop is only first order in $h$, so the "
              r"step is verified at each plant's polished optimum (Table~\ref{tab:nxn-accuracy}). The largest "
              r"relative error of $J$ at the study step is \NxnMaxErr\,\% (\NxnMaxErrPlant), \NxnErrVerdict{} "
              r"the \NxnErrTarget\,\% this study aims at (per plant: "
              + ", ".join(rf"{tex_escape(k)} \NxnErr{M[k]}\,\%" for k in keys) + ").")
    L.append("")
    L += [_facts_tex(keys, plants, entries, checks, sources), _accuracy_table(keys, entries, checks)]
    L += [r"\subsection{Results}",
          r"Table~\ref{tab:nxn-j} gives the costs. The polished optimum is "
          + ", ".join(rf"\NxnJpol{M[k]} ({tex_escape(k)}, polished from \NxnJpolAlg{M[k]} run \NxnJpolRun{M[k]}; "
                      rf"the best EA run \NxnPolishGain{M[k]}\,\% above it; \NxnNumAtBound{M[k]} of its "
                      rf"\NxnNumGains{M[k]} gains on the bounds of the box)" for k in keys)
          + r"; the BLT PI reference (Luyben's biggest-log-modulus detuning of Ziegler--Nichols PI, "
            r"$L_{cm} = 2n$\,dB) costs "
          + ", ".join(rf"\NxnBltRatio{M[k]} times as much ({tex_escape(k)}, detuning factor "
                      rf"$F = \NxnBltF{M[k]}$)" for k in keys)
          + r". "
          + "".join(rf"For {tex_escape(k)} the BLT frequency grid is capped at "
                    rf"\NxnBltCap{M[k]}\,rad/\NxnTimeUnit{M[k]} "
                    rf"(its $L_{{cm}}$ peaks at \NxnBltWpeak{M[k]}\,rad/\NxnTimeUnit{M[k]}). "
                    for k in keys if checks[k]["blt"].get("w_max"))
          + r"The lowest mean over the runs is reached by "
          + ", ".join(rf"\NxnLowestMeanAlg{M[k]} ({tex_escape(k)})" for k in keys)
          + r". The gains are in " + _refs("Table", "tab:nxn-gains-", keys) + ", the responses in "
          + _refs("Figure", "fig:nxn-response-", keys) + r" and the convergence in Figure~\ref{fig:nxn-convergence}.",
          ""]
    L.append(r"\paragraph{Stability.} Every unit's polished controller and the BLT reference (and, where the "
             r"polished optimum is unstable, the EA point it was polished from) were checked "
             r"(Table~\ref{tab:nxn-stability}) by the sampled loop's spectral radius and "
             r"by the Nyquist count with exact delays: \NxnNumPolishedStable{} of the \NxnNumPolished{} "
             r"polished controllers are stable ("
             + ", ".join(rf"{tex_escape(k)} \NxnNumPolishedStable{M[k]} of \NxnNumPolished{M[k]}, largest "
                         rf"$\rho = \NxnMaxRhoPolished{M[k]}$" for k in keys)
             + r"), and the two tests agree on \NxnNumAgree{} of the \NxnNumChecked{} controllers checked.")
    for k in keys:
        P = M[k]
        pol = [x for x in checks[k]["controllers"] if x["kind"] == "polished"]
        if not any(not x["stability"]["stable"] for x in pol):
            continue
        opt = entries[k]["optimum"]
        o = next(x for x in pol if x["algorithm"] == opt["algorithm"] and x["run"] == opt["run"])
        which = ("the polished optimum among them" if not o["stability"]["stable"]
                 else "the polished optimum is stable")
        txt = (rf"\textbf{{On {tex_escape(k)}, \NxnNumPolishedUnstable{P} of the \NxnNumPolished{P} polished "
               rf"controllers are unstable}} ({which}). ")
        if not o["stability"]["stable"] and o["stability"]["spectral_radius"] > 1:
            txt += (rf"Its sampled loop has $\rho = \NxnRhoOpt{P}$: a mode growing as $e^{{t/\tau}}$ with "
                    rf"$\tau = h/\ln\rho = \NxnTauOpt{P}$\,\NxnTimeUnit{P}, \NxnTauRatio{P} times the horizon "
                    rf"$T = \NxnHorizon{P}$\,\NxnTimeUnit{P}, which the cost over $[0, T]$ barely sees. ")
        if any(gi * k0 < 0 for gi, k0 in zip(np.asarray(opt["gains"]).reshape(-1, 3)[:, 1],
                                            np.diag(plants[k].dcgain()))):
            txt += (rf"In the optimum the integral gain of loop(s) \NxnWrongSignLoops{P} has the sign opposite "
                    rf"to $g_{{ii}}(0)$ (and, with $\lambda_{{ii}} > 0$, to that loop's steady-state gain with the "
                    rf"other loops closed), so its integral action drives the loop away from the set-point, slowly. ")
        txt += ("A finite-horizon cost does not guarantee stability: these gains minimize $J$ over $[0, T]$ but are "
                "not usable controllers, and the plant needs a stability constraint or a longer horizon to be "
                "tuned this way.")
        L.append(txt)
    for k in keys:
        if checks[k]["grid_cap"] is not None:
            P = M[k]
            L.append(rf"For {tex_escape(k)} the default Nyquist grid (up to $10^3/t_{{\min}} = \NxnGridWmax{P}$\,rad/"
                     rf"\NxnTimeUnit{P}, set by its \NxnTmin{P}\,\NxnTimeUnit{P} shortest lag or lead, linearly spaced so that the "
                     rf"delays turn the phase by less than $\pi/8$ per step) would have \NxnGridPoints{P} "
                     rf"frequencies; the contour radius is capped at "
                     rf"\NxnGridCap{P}\,rad/\NxnTimeUnit{P} (\NxnMaxPoints{{}} frequencies), and the sampled-loop "
                     rf"test, which needs no frequency grid, is the independent check.")
    L.append("")
    L = L[:n_defs] + [_space_macros(x) for x in L[n_defs:]]
    L.append(r"\paragraph{Tracking against input energy.} The cost charges $u^2$, not $(u - u_{ss})^2$, so "
             r"holding the outputs at their set-points costs input energy for as long as they are held "
             r"(Table~\ref{tab:nxn-steady}: the steady-state inputs alone would add "
             + ", ".join(rf"\NxnIscoRatio{M[k]} ({tex_escape(k)})" for k in keys)
             + r" times the polished optimum's $J$ over the horizon).")
    for k in keys:
        if checks[k]["response"]["max_err_end"] > TRACK_TOL:
            P = M[k]
            L[-1] += (rf" \textbf{{On {tex_escape(k)} the polished optimum does not track}}: at $t = T$ output(s) "
                      rf"\NxnUntracked{P} are more than \NxnTrackTol{{}} of the unit step from the set-point "
                      rf"(largest error \NxnEndErr{P}); tracking would need $|u_{{ss,i}}|$ up to \NxnUssMax{P}, and "
                      rf"with unit set-points in unscaled variables the cost prefers giving up a loop to spending that "
                      rf"input. Scaled variables or weights would be needed for the cost to ask for tracking.")
    L[-1] = _space_macros(L[-1])
    L += [_steady_table(keys, plants, entries, checks), _j_table(keys, entries, checks)]
    for k in keys:
        L.append(_gains_table(k, plants[k], entries[k], checks[k], f"tab:nxn-gains-{k}"))
    L += [_stability_table(keys, entries, checks)]
    return "\n".join(L) + "\n", macros


# ================================================================== entry point
def generate(results_dir, report_dir, *, meta: dict | None = None, figures: bool = True, log=None,
             jobs: int | None = None) -> dict:
    """Check the n x n study in ``results_dir`` and write its report section into ``report_dir/nxn``.

    Parameters
    ----------
    results_dir : path
        The study's ``out`` folder (``<plant>/<algorithm>-<run>.json``, ``study.json``).
    report_dir : path
        The report's generated folder; files go to ``report_dir/nxn/`` (overwritten).
    meta : dict, optional
        The study's settings (``plants``, ``algorithms``, ``runs``, ``budget``,
        ``steps``, ``sources``, ``wall_time``, ``jobs``, ``quick``); default
        ``results_dir/study.json``. Only the units of that study are reported.
    figures : bool
        Also draw the PDF figures.
    log : callable, optional
        ``log(message)`` for progress lines.
    jobs : int, optional
        Processes for the checks not yet in ``results_dir/checks.json``; default the CPU count.

    Returns
    -------
    dict
        What ``summary.json`` holds, with ``files`` listing what was written.
    """
    results_dir, out = Path(results_dir), Path(report_dir) / "nxn"
    if meta is None:
        meta = read_unit(results_dir / "study.json") or {}
    records = _select(load_results(results_dir), meta)
    if not records:
        raise FileNotFoundError(f"no n x n result files for this study under {results_dir}")
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(records)
    keys = list(dict.fromkeys(r["plant"] for r in records))
    entries = summary["plants"]
    for k in keys:
        r0 = next(r for r in records if r["plant"] == k)
        entries[k]["bounds"] = r0["bounds"]
    recs_by = {k: [r for r in records if r["plant"] == k] for k in keys}
    plants, sources = {}, {}
    for k in keys:
        plants[k], src = _load_plant(k, recs_by[k], meta)
        if src:
            sources[k] = src
    cache = _Cache(results_dir / CHECKS_FILE)
    checks = _checks(keys, plants, entries, recs_by, cache, max(1, int(jobs or os.cpu_count() or 1)), log)
    adv = {k: _advice(plants[k]) for k in keys}
    tex, macros = _section(keys, plants, entries, checks, adv, recs_by, records, meta, sources)
    written = []
    if figures:
        with _drawing():
            for k in keys:
                written.append(_response_figure(k, plants[k], entries[k], out).name)
                written.append(_convergence_figure(k, entries[k], records, out).name)
        tex += "\n" + _figures_tex(keys, entries, macros)
    tex += "\n\\clearpage  % keep the section's floats in the section\n"
    _write_text(out / "nxn.tex", tex)
    written.append("nxn.tex")
    result = {"order": keys, "plants": entries, "checks": checks, "pairing": adv, "macros": macros,
              "meta": meta, "files": sorted(written + ["summary.json"])}
    atomic_write_json(out / "summary.json", result)
    return result


def main(argv=None) -> int:
    return _main(argv, "python -m toolkit.report.nxn", __doc__, generate, subdir="nxn", log=print)


if __name__ == "__main__":
    raise SystemExit(main())
