"""The n x n study's check phase: step accuracy, stability and the BLT reference, stored.

:func:`run_checks` computes, for the n x n study in a results folder (the units
:func:`select_records` picks by ``study.json``), and stores in
``<results_dir>/`` :data:`CHECKS_FILE` (keyed by the plant's digest, the step, the
horizon and the gains, :func:`check_key`), so that a resumed study recomputes nothing
and the report only reads them (:func:`read_checks`):

* Accuracy of the study step: :func:`toolkit.analysis.step_accuracy.convergence_rows` at
  each plant's polished optimum (J at ``h``, ``h/2``, ``h/4`` and the Richardson
  limit, CasADi VM).
* Stability: :func:`toolkit.stability.closed_loop_stable` (sampled-loop
  spectral radius and continuous-time Nyquist count) of every unit's polished
  controller (controllers equal to a relative :data:`SAME_GAINS` share one
  check), the BLT reference and, when the polished optimum is unstable, the EA
  point it was polished from. The Nyquist grid of
  :func:`toolkit.stability.frequency_grid` runs to ``1e3 / t_min`` in steps
  set by the delays; on Alatiqi's A1 (a 0.01 min delay) that is 13 million
  frequencies of a 4x4 determinant. When the default grid would exceed
  :data:`MAX_NYQUIST_POINTS` the same two tests are run with the Nyquist contour's
  radius ``w_max`` capped so that the grid has that many points (the report says so
  and quotes the cap); the sampled test needs no frequency grid and is the
  independent check.
* BLT reference: :func:`toolkit.analysis.classical.blt` (Luyben's biggest log modulus
  PI tuning), with a grid cap :data:`BLT_MAX_POINTS` (:func:`blt_reference`),
  and its J.
* The polished optimum's response (outputs at ``t = T``, ITSE and ISCO) and the CPU
  time of one cost evaluation (one thread, in the study's own process).
* The trajectories of the response figures (each algorithm's best run and the polished
  optimum, :func:`response_controllers`), in the response store
  (:mod:`toolkit.study.responses`).

The checks run on the one study runner (:mod:`toolkit.study.runner`; pool workers use
one BLAS thread each).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..plants import paper
from .runner import KeyedStore, Phase, UnitProgress, cached_problem, run_phase
from .responses import run_responses
from .store import as_float, read_unit
from .tabulated import tabulated_controllers
from .tuning_study import ALGORITHMS, best_index, load_results, plant_digest

__all__ = ["STUDY_STEPS", "run_checks", "read_checks", "check_unit", "check_key", "describe", "select_records", "study_plant",
           "study_entries", "response_controllers", "stability", "blt_reference", "nyquist_cap", "grid_size",
           "MAX_NYQUIST_POINTS", "BLT_MAX_POINTS", "SAME_GAINS", "CHECKS_FILE", "CHECKS_SCHEMA"]

#: Sample step of the catalogue plants in the n x n study (the notes of :mod:`toolkit.cli.studies.nxn`);
#: other plants: their default step.
STUDY_STEPS = {"OLMR": 0.05, "TY": 0.1, "A1": 0.1}

#: Largest Nyquist frequency grid used as is; a plant whose default grid is larger gets ``w_max`` capped.
MAX_NYQUIST_POINTS = 100_000
#: The same for the BLT tuning, which evaluates ``L_cm`` on the grid some 25 times: a PI loop's
#: ``L_cm`` peaks near the loops' crossover, orders of magnitude below the capped ``w_max``
#: (the report shows both).
BLT_MAX_POINTS = 50_000
#: Controllers whose gains agree to this relative tolerance share one stability check (runs that
#: end at the same optimum agree to ~1e-8; the check of each is then the same to that accuracy).
SAME_GAINS = 1e-6
CHECKS_FILE = "checks.json"
CHECKS_SCHEMA = "nxn-checks-1"
_N_LOG = 3000  # log-spaced points of toolkit.stability.frequency_grid



def grid_size(plant) -> tuple[int, float, float]:
    """``(points, w_max, theta)`` of :func:`toolkit.stability.frequency_grid`'s default grid, counted
    without building it."""
    from ..stability import delay_rate, default_w_max
    w_max = default_w_max(plant)
    theta = delay_rate(plant)
    lin = 0
    if theta > 0 and w_max > 1.0 / theta:
        lin = int(math.ceil((w_max - 1.0 / theta) / (math.pi / (8.0 * theta))))
    return _N_LOG + lin, w_max, theta


def nyquist_cap(plant, max_points: int = MAX_NYQUIST_POINTS) -> float | None:
    """None when ``plant``'s default Nyquist grid has at most ``max_points`` points, else the
    contour radius ``w_max`` at which the grid has about ``max_points`` points."""
    points, _, theta = grid_size(plant)
    if points <= max_points:
        return None
    return 1.0 / theta + (max_points - _N_LOG) * math.pi / (8.0 * theta)


def stability(problem, gains, max_points: int = MAX_NYQUIST_POINTS, spectral_radius: float | None = None) -> dict:
    """:func:`toolkit.stability.closed_loop_stable` as plain numbers, with the Nyquist grid capped
    (see the module notes) when the plant's default grid exceeds ``max_points``.

    ``spectral_radius``, when given, is :func:`~toolkit.stability.sampled_spectral_radius` of
    these gains already computed (a unit record's, by the same function on one BLAS thread: the
    same bits), and is not computed again: a dense eigenvalue problem of order 800-1400 on the
    n x n plants, the largest part of a check."""
    from ..stability import STABILITY_TOL, nyquist_stable, sampled_spectral_radius
    g = problem.check_gains(gains)
    plant = problem.loop.plant
    W = nyquist_cap(plant, max_points)
    t0 = time.perf_counter()
    rho = sampled_spectral_radius(problem, g) if spectral_radius is None else float(spectral_radius)
    # closed_loop_stable's two tests, the Nyquist one on the capped contour when W is set
    nyq = nyquist_stable(plant, g, problem.loop.derivative_filter, **({} if W is None else {"w_max": W}))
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


def check_key(kind, digest, step, horizon, gains=()) -> str:
    """The store key of one check (a hash of its kind, plant digest, step, horizon and gains).

    Parameters
    ----------
    kind : str
    digest : str
        :func:`toolkit.study.plant_digest` of the plant.
    step, horizon : float
    gains : sequence of float

    Returns
    -------
    str
    """
    text = json.dumps([kind, digest, repr(float(step)), repr(float(horizon)),
                       [repr(float(x)) for x in gains]])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def checks_store(results_dir) -> KeyedStore:
    """The phase's store, ``<results_dir>/CHECKS_FILE``."""
    return KeyedStore(Path(results_dir) / CHECKS_FILE, CHECKS_SCHEMA, "checks_schema")


def check_unit(spec: dict, threads: int = 1) -> dict:
    """One check, with its ``seconds`` (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``kind`` (``convergence``, ``blt``, ``stability``, ``cost``, ``timing``, ``response``),
        ``plant`` (a Plant), ``step``, ``horizon``, ``gains``.
    threads : int
        Unused: the checks choose their own threads.

    Returns
    -------
    dict
    """
    from ..analysis.step_accuracy import convergence_rows
    kind, plant, step, horizon = spec["kind"], spec["plant"], spec["step"], spec["horizon"]
    g = np.asarray(spec.get("gains", ()), float)
    t0 = time.perf_counter()
    if kind == "convergence":
        out = convergence_rows(plant, g, step, horizon)
    elif kind == "blt":
        out = blt_reference(plant)
    elif kind == "stability":
        out = stability(cached_problem(plant, step=step), g, spectral_radius=spec.get("spectral_radius"))
    elif kind == "cost":
        out = {"J": cached_problem(plant, step=step).cost(g)}
    elif kind == "timing":
        out = _timing(cached_problem(plant, step=step), g)
    elif kind == "response":
        sim = cached_problem(plant, step=step).simulate(g)
        out = {"y_end": sim.y[:, -1].tolist(), "u_end": sim.u[:, -1].tolist(),
               "max_err_end": float(np.max(np.abs(sim.e[:, -1]))), "itse": sim.itse.tolist(),
               "isco": sim.isco.tolist(), "J": sim.J}
    else:
        raise ValueError(f"unknown check {kind!r}")
    out = dict(out)
    out["seconds"] = time.perf_counter() - t0
    return out


def describe(spec: dict, rec: dict) -> str:
    """A few words on one check's result, for a progress line.

    Parameters
    ----------
    spec : dict
        The check (:func:`check_unit`).
    rec : dict
        Its stored result.

    Returns
    -------
    str
    """
    if spec["kind"] == "stability":
        return (f"{'stable' if rec['stable'] else 'UNSTABLE'} (rho {rec['spectral_radius']:.8f}, "
                f"Z {rec['encirclements']})")
    if spec["kind"] == "convergence":
        return f"J(h) {rec['J'][0]:.10g}, limit {as_float(rec['J_limit'], math.inf):.10g}"
    if spec["kind"] == "blt":
        return f"F {rec['F']:.6g}"
    if spec["kind"] == "trajectory":
        return f"step response stored (J {as_float(rec['J'], math.inf):.10g})"
    return ""


def _same(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= SAME_GAINS * np.abs(b) + 1e-12))


def _plan(key, plant, entry, recs, blt=None, opt_unstable=False):
    """The checks of one plant: ``[(cache key, task, label)]`` and its controllers. Without ``blt``
    (phase 1): accuracy, BLT tuning, stability of every unit's polished controller; with the BLT
    result (phase 2): its stability, its cost, the timing and, when the polished optimum is
    unstable (``opt_unstable``), the stability of the EA point it was polished from."""
    digest = plant_digest(plant)
    step, horizon = float(entry["step"]), float(entry["horizon"])
    base = {"plant": plant, "step": step, "horizon": horizon}

    caps = {"blt": f"blt-{BLT_MAX_POINTS}", "stability": f"stability-{MAX_NYQUIST_POINTS}"}

    def item(kind, gains=(), label="", **extra):
        g = [float(x) for x in gains]
        return (check_key(caps.get(kind, kind), digest, step, horizon, g), {**base, "kind": kind, "gains": g, **extra},
                f"{key} {label or kind}")

    opt = entry["optimum"]
    rhos = {(r["algorithm"], int(r["run"])): r.get("spectral_radius") for r in recs}
    ctrls = []
    for r in sorted(recs, key=lambda r: (ALGORITHMS.index(r["algorithm"]), r["run"])):
        ctrls.append({"kind": "polished", "algorithm": r["algorithm"], "run": int(r["run"]),
                      "gains": list(r["polished_gains"]), "J": as_float(r["J_polished"], math.inf)})
    r_opt = next(r for r in recs if r["algorithm"] == opt["algorithm"] and int(r["run"]) == opt["run"])
    if opt_unstable:  # did the polish make it unstable? check the EA point it started from
        ctrls.append({"kind": "ea", "algorithm": opt["algorithm"], "run": opt["run"],
                      "gains": list(r_opt["gains"]), "J": as_float(r_opt["J"], math.inf)})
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
                # a unit record carries the spectral radius of its polished gains: not computed twice
                rho = rhos.get((c["algorithm"], c["run"])) if c["kind"] == "polished" else None
                rho = {} if rho is None else {"spectral_radius": rho}
                plan.append(item("stability", c["gains"], f"stability of {c['label']}", **rho))
    return plan, ctrls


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



def _ctrl_label(c) -> str:
    if c["kind"] == "blt":
        return "BLT PI"
    a = paper.ALGORITHM_NAMES[c["algorithm"]]
    return f"{a} run {c['run']}, polished" if c["kind"] == "polished" else f"{a} run {c['run']}, EA (before polish)"




def study_entries(results_dir, meta: dict | None = None):
    """The study's plants as the checks see them.

    Parameters
    ----------
    results_dir : path
    meta : dict, optional
        The study's settings; default ``results_dir/study.json``.

    Returns
    -------
    (keys, plants, entries, recs_by, records)
        Result keys in study order, ``key -> Plant``, ``key -> {"step", "horizon", "optimum"}``
        (the best polished run, ``algorithm``, ``run``, ``gains``), ``key -> records`` and the
        selected records.

    Raises
    ------
    FileNotFoundError
        When the folder holds no unit of the study.
    """
    results_dir = Path(results_dir)
    if meta is None:
        meta = read_unit(results_dir / "study.json") or {}
    records = select_records(load_results(results_dir), meta)
    if not records:
        raise FileNotFoundError(f"no n x n result files for this study under {results_dir}")
    keys = list(dict.fromkeys(r["plant"] for r in records))
    recs_by = {k: [r for r in records if r["plant"] == k] for k in keys}
    plants, entries = {}, {}
    for k in keys:
        rs = recs_by[k]
        plants[k] = study_plant(k, rs, meta)[0]
        best = rs[best_index(rs, [as_float(r["J_polished"], math.inf) for r in rs], "stable", False)]
        entries[k] = {"step": rs[0]["step"], "horizon": rs[0]["horizon"],
                      "optimum": {"algorithm": best["algorithm"], "run": int(best["run"]),
                                  "gains": list(best["polished_gains"])}}
    return keys, plants, entries, recs_by, records


def response_controllers(keys, plants, records) -> list[tuple]:
    """The controllers of the n x n response figures: per plant, each algorithm's best run (EA
    gains) and the polished optimum, over all runs (as the section's tables pick them).

    Parameters
    ----------
    keys, plants, records
        As :func:`study_entries` returns them.

    Returns
    -------
    list of tuple
        ``(label, plant, step, horizon, gains)`` for :func:`toolkit.study.responses.run_responses`.
    """
    ctrls = tabulated_controllers(records, stable_best=False, paper_sets=False)
    return [(k, plants[k], ctrls[k]["step"], ctrls[k]["horizon"], g) for k in keys for g in ctrls[k]["gains"]]


def _todo(plan) -> list:
    """``[(key, spec, label)]`` without repeated keys."""
    seen, out = set(), []
    for k, t, lab in plan:
        if k not in seen:
            seen.add(k)
            out.append((k, t, lab))
    return out


def _plans2(keys, plants, entries, recs_by, plans, get) -> dict:
    """Phase 2 of the checks, which depends on phase 1's results (``get(key)``)."""
    def opt_unstable(k):
        o = entries[k]["optimum"]
        c = next(c for c in plans[k][1] if c["algorithm"] == o["algorithm"] and c["run"] == o["run"])
        return not get(c["check"])["stable"]

    return {k: _plan(k, plants[k], entries[k], recs_by[k], blt=get(plans[k][0][1][0]), opt_unstable=opt_unstable(k))
            for k in keys}


def run_checks(results_dir, meta: dict | None = None, *, fresh: bool = False,
               progress: Callable[[UnitProgress], None] | None = None, runner=None) -> dict:
    """Run (or resume) the check phase of the n x n study in ``results_dir``.

    Parameters
    ----------
    results_dir : path
        The study's results; the checks go to ``CHECKS_FILE`` there.
    meta : dict, optional
        The study's settings; default ``results_dir/study.json``.
    fresh : bool
        Recompute what is stored.
    progress : callable, optional
        ``progress(p)`` per check with a :class:`toolkit.study.runner.UnitProgress`
        (``p.unit.key`` is ``(store key, label)``, ``p.unit.spec`` the check).
    runner : toolkit.study.runner.Runner, optional
        Where the heavy checks run (default: serial, in this process; a local pool with
        ``env=ONE_BLAS_THREAD``); the timing, cost and response checks run in this process.

    Returns
    -------
    dict
        ``computed`` (checks and responses computed now), ``checks`` (distinct checks and
        responses), ``seconds``, ``responses`` (distinct responses).
    """
    t0 = time.perf_counter()
    keys, plants, entries, recs_by, records = study_entries(results_dir, meta)
    store = checks_store(results_dir)
    count = {"computed": 0, "checks": 0}

    def report(p):
        count["computed"] += not p.skipped
        count["checks"] += 1
        if progress is not None:
            progress(p)

    heavy = Phase("checks", store, check_unit)
    light = Phase("checks", store, check_unit, local=True)  # timing, cost: a pool would only slow them

    def run(phase, plan):
        run_phase(phase, {(k, lab): t for k, t, lab in _todo(plan)}, fresh=fresh, progress=report, runner=runner)

    plans = {k: _plan(k, plants[k], entries[k], recs_by[k]) for k in keys}
    # round robin over the plants, so that the workers start on different plants
    lists = [plans[k][0] for k in keys]
    run(heavy, [lst[i] for i in range(max(map(len, lists))) for lst in lists if i < len(lst)])
    plans2 = _plans2(keys, plants, entries, recs_by, plans, store.read)
    run(heavy, [x for k in keys for x in plans2[k][0] if x[1]["kind"] == "stability"])
    run(light, [x for k in keys for x in plans2[k][0] if x[1]["kind"] != "stability"])
    resp = run_responses(results_dir, response_controllers(keys, plants, records), progress=report)
    return dict(count, seconds=time.perf_counter() - t0, responses=resp["controllers"])


def read_checks(results_dir, keys, plants, entries, recs_by) -> dict:
    """Every plant's checks as the phase stored them (:func:`run_checks`); nothing is computed.

    Parameters
    ----------
    results_dir : path
    keys, plants, entries, recs_by
        As :func:`study_entries` returns them (``entries`` may carry more fields).

    Returns
    -------
    dict
        ``key -> {"convergence", "blt", "blt_J", "controllers", "timing", "response",
        "grid_points", "grid_w_max", "grid_cap"}``.

    Raises
    ------
    FileNotFoundError
        When a check is not stored.
    """
    store = checks_store(results_dir)

    def get(k):
        rec = store.read(k)
        if rec is None:
            raise FileNotFoundError(f"a check of the n x n study is missing from {store.file.path}; "
                                    f"run studies/nxn.py again to compute it")
        return rec

    plans = {k: _plan(k, plants[k], entries[k], recs_by[k]) for k in keys}
    plans2 = _plans2(keys, plants, entries, recs_by, plans, get)
    out = {}
    for k in keys:
        plan, ctrls = plans2[k]
        conv = get(plans[k][0][0][0])
        blt_J = get(plan[0][0])["J"]
        timing = get(plan[1][0])
        response = get(plan[2][0])
        for c in ctrls:
            c["stability"] = get(c.pop("check"))
            if c["kind"] == "blt":
                c["J"] = as_float(blt_J, math.inf)
        points, w_max0, _ = grid_size(plants[k])
        out[k] = {"convergence": conv, "blt": get(plans[k][0][1][0]), "blt_J": as_float(blt_J, math.inf),
                  "controllers": ctrls, "timing": timing, "response": response, "grid_points": points,
                  "grid_w_max": w_max0, "grid_cap": nyquist_cap(plants[k])}
    return out


# ------------------------------------------------------------------ selection
def select_records(records, meta) -> list[dict]:
    """The records of the study described by ``meta`` (all records when ``meta`` says nothing).

    Parameters
    ----------
    records : list of dict
        :func:`toolkit.load_results` of the results folder.
    meta : dict
        The study's settings (``study.json``: ``plants``, ``algorithms``, ``runs``, ``budget``,
        ``steps``, ``polish_options``).

    Returns
    -------
    list of dict
        In the order of ``meta["plants"]``, the paper's algorithm order and run.
    """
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


def study_plant(key, recs, meta):
    """The plant of result key ``key`` and the file it comes from (None: the catalogue).

    Parameters
    ----------
    key : str
    recs : list of dict
        The plant's records (their ``plant_source`` and ``plant_digest``).
    meta : dict
        The study's settings (``sources``).

    Returns
    -------
    (Plant, str or None)

    Raises
    ------
    ValueError
        When the plant file changed since its units were computed.
    """
    from ..plants.registry import load_plant
    src = next((r["plant_source"] for r in recs if r.get("plant_source")), None)
    src = src or (meta.get("sources") or {}).get(key)
    plant = load_plant(src if src else key)
    want = next((r.get("plant_digest") for r in recs if r.get("plant_digest")), None)
    if want is not None and plant_digest(plant) != want:
        raise ValueError(f"plant {key!r}: {src} has changed since its units were computed; "
                         f"run studies/nxn.py again")
    return plant, src
