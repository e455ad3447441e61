"""The analysis study (``studies/analysis.py``): 30-run statistics of five optimizers, then the
stability and robustness of every method's controller.

(a) Statistics (:func:`run_statistics`). One unit = (plant, algorithm, run): the
    optimizer alone (no polish) on the plant's plain cost, with the seed
    :func:`toolkit.study.unit_seed` gives it; its final J, gains, convergence history and
    the Nyquist verdict of its gains, in ``<out>/<plant>/<algorithm>-<run>.json``.

(b) Stability and robustness (:func:`method_specs`, :func:`run_robustness`). For every
    plant and method (:data:`METHODS`) one :func:`toolkit.analyze` with the worst case
    over ``corners`` sampled (or all) +-:data:`REL` corners, in
    ``<out>/robustness/<plant>-<method>.json``, recomputed only when the gains or the
    settings change (:func:`robustness_key`).

Both parts run on the one study runner (:mod:`toolkit.study.runner`); records are stored
with non-finite floats as strings (:func:`toolkit.study.store.encode`).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..optimize import OPTIMIZERS
from ..plants import paper
from .runner import FileStore, Phase, cached_problem, run_phase
from .store import atomic_write_json, decode, encode
from .tuning_study import load_results, unit_path, unit_seed, versions

__all__ = ["ALGORITHMS", "METHODS", "SCHEMA", "REL", "run_statistics", "method_specs", "run_robustness",
           "statistics_unit", "robustness_unit", "robustness_path", "robustness_key", "paper_study_records"]

#: Optimizers of the statistics study, in report order: the paper's, then the other optimizers.
ALGORITHMS = paper.ALGORITHMS + tuple(a for a in OPTIMIZERS if a not in paper.ALGORITHMS)
#: Methods of the stability/robustness comparison, in table order.
METHODS = ("ga", "es", "ca", "polished", "zn", "blt", "de", "cmaes", "paper_ca")
#: Layout version of this study's files.
SCHEMA = 1
#: Relative perturbation of every plant gain and delay in the worst case.
REL = 0.2
#: How the source descriptions name the optimizers.
LABELS = {**paper.ALGORITHM_NAMES, "de": "DE", "cmaes": "CMA-ES"}

_STORE = FileStore(nonfinite="string")


# ====================================================================== units
def statistics_unit(spec: dict, threads: int = 1) -> dict:
    """One statistics unit (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``plant, algorithm, run, seed, seed0, budget``.
    threads : int
        CasADi threads of the population evaluations.

    Returns
    -------
    dict
        The unit's record.
    """
    from ..stability import nyquist_stable
    from ..optimize import OPTIMIZERS
    t0 = time.perf_counter()
    problem = cached_problem(spec["plant"], workers=threads)
    res = OPTIMIZERS[spec["algorithm"]](problem.cost_batch, problem.bounds, budget=spec["budget"], seed=spec["seed"])
    t_opt = time.perf_counter() - t0
    x = np.asarray(res.x, dtype=float)
    try:
        nyq = bool(nyquist_stable(problem.loop.plant, x, problem.loop.derivative_filter)["stable"])
    except Exception:  # a verdict that cannot be computed is recorded as missing, not as stable
        nyq = None
    return {"schema": SCHEMA, "kind": "statistics", "plant": spec["plant"], "algorithm": spec["algorithm"],
            "run": int(spec["run"]), "seed": int(spec["seed"]), "seed0": int(spec["seed0"]),
            "budget": int(spec["budget"]), "step": float(problem.step), "horizon": float(problem.horizon),
            "J": float(res.fun), "gains": x.tolist(), "nfev": int(res.nfev), "nit": int(res.nit),
            "message": str(res.message), "options": _plain_options(res.get("options", {})),
            "history": np.asarray(res.history, dtype=float).reshape(-1, 2).tolist(),
            "nyquist_stable": nyq, "threads": int(threads),
            "wall_time": {"optimizer": t_opt, "total": time.perf_counter() - t0}, "versions": versions()}


def _plain_options(opts: dict) -> dict:
    out = {}
    for k, v in dict(opts).items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        out[str(k)] = v if isinstance(v, (int, float, str, bool, list, tuple, type(None))) else str(v)
    return out


def robustness_unit(spec: dict, threads: int = 1) -> dict:
    """One robustness unit: (plant, method) -> J, stability, L_cm, margins, worst case.

    Parameters
    ----------
    spec : dict
        ``plant, method, source, gains`` (None: polish from ``polish_start`` with
        ``polish_options``), ``corners`` (int or ``"all"``), ``corner_seed``.
    threads : int
        The problem's CasADi threads.

    Returns
    -------
    dict
        The unit's record.
    """
    from ..analysis.controller import analyze
    t0 = time.perf_counter()
    problem = cached_problem(spec["plant"], workers=threads)
    polish_info = None
    if spec["gains"] is None:
        from ..optimize.ipopt_polish import polish
        x0 = np.asarray(spec["polish_start"], dtype=float)
        pol = polish(problem, x0, **(spec.get("polish_options") or {}))
        J0 = float(problem.cost(x0))
        keep = math.isfinite(float(pol.fun)) and float(pol.fun) <= J0
        gains = np.asarray(pol.x if keep else x0, dtype=float)
        polish_info = {"J_start": J0, "J_end": float(pol.fun), "status": str(pol.get("status")),
                       "success": bool(pol.get("success", False)), "improved": bool(keep)}
    else:
        gains = np.asarray(spec["gains"], dtype=float)
    t1 = time.perf_counter()
    mode = "corners" if spec["corners"] == "all" else "sample"
    n = None if mode == "corners" else int(spec["corners"])
    a = analyze(problem, gains, worst_case=mode, n=n if n is not None else 64, seed=int(spec["corner_seed"]))
    rho = float(a["spectral_radius"])
    sampled_stable = bool(a["nyquist_stable"]) if a["agree"] else (not bool(a["nyquist_stable"]))
    return {"schema": SCHEMA, "kind": "robustness", "key": robustness_key(spec), "plant": spec["plant"],
            "method": spec["method"], "source": spec["source"], "gains": gains.tolist(), "J": float(a["J"]),
            "stable": bool(a["stable"]), "nyquist_stable": bool(a["nyquist_stable"]),
            "sampled_stable": sampled_stable, "spectral_radius": rho, "agree": bool(a["agree"]),
            "Lcm_db": float(a["Lcm_db"]), "Lcm_w": float(a["Lcm_w"]), "margins": a["margins"],
            "worst_J": float(a["J_worst_20pct"]), "worst_case_mode": mode,
            "worst_case_corners": int(a["worst_case_corners"]), "worst_case_unstable": int(a["worst_case_unstable"]),
            "worst_case_seed": int(spec["corner_seed"]) if mode == "sample" else None, "rel": REL,
            "polish": polish_info, "step": float(problem.step),
            "wall_time": {"polish": t1 - t0, "analysis": time.perf_counter() - t1,
                          "total": time.perf_counter() - t0}, "versions": versions()}


# ====================================================================== files
def robustness_path(out_dir, plant: str, method: str) -> Path:
    """``<out_dir>/robustness/<plant>-<method>.json``.

    Parameters
    ----------
    out_dir : path
    plant, method : str

    Returns
    -------
    Path
    """
    return Path(out_dir) / "robustness" / f"{plant}-{method}.json"


def robustness_key(spec: dict) -> dict:
    """What a stored robustness record must match to be reused.

    Parameters
    ----------
    spec : dict
        A unit of :func:`method_specs`.

    Returns
    -------
    dict
    """
    return {"plant": spec["plant"], "method": spec["method"], "gains": spec["gains"],
            "polish_start": spec.get("polish_start"), "polish_options": spec.get("polish_options") or {},
            "corners": spec["corners"], "corner_seed": int(spec["corner_seed"]), "rel": REL}


def _stat_finished(rec, spec) -> bool:
    if rec is None or rec.get("schema") != SCHEMA or rec.get("kind") != "statistics":
        return False
    return (all(rec.get(k) == spec[k] for k in ("plant", "algorithm", "run", "budget", "seed"))
            and rec.get("J") is not None)


def _robustness_finished(rec, spec) -> bool:
    if rec is None or rec.get("schema") != SCHEMA or rec.get("kind") != "robustness":
        return False
    # compare through JSON: what was written is what a fresh spec serializes to
    key = decode(json.loads(json.dumps(encode(robustness_key(spec), "string"))))
    return json.dumps(rec.get("key"), sort_keys=True) == json.dumps(key, sort_keys=True)


# ====================================================================== the two parts
def run_statistics(out_dir, plants, algorithms=ALGORITHMS, runs: int = 30, budget: int | None = None,
                   seed0: int = 0, fresh: bool = False, progress=None, runner=None) -> list[dict]:
    """Part (a): run or resume every (plant, algorithm, run) unit.

    Parameters
    ----------
    out_dir : path
    plants, algorithms : sequence of str
    runs : int
    budget : int, optional
        Default ``DEFAULT_BUDGET``.
    seed0 : int
    fresh : bool
    progress : callable, optional
        ``progress(p)`` with a :class:`toolkit.study.runner.UnitProgress` per unit.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases.

    Returns
    -------
    list of dict
        The records in plant/algorithm/run order.
    """
    from ..optimize.common import DEFAULT_BUDGET, check_budget
    budget = check_budget(DEFAULT_BUDGET if budget is None else budget)
    plants, algorithms = list(plants), list(algorithms)
    specs = {(p, a, r): dict(plant=p, algorithm=a, run=r, seed=unit_seed(seed0, p, a, r), seed0=int(seed0),
                             budget=budget)
             for p in plants for a in algorithms for r in range(int(runs))}
    # round robin over plants and algorithms so that the workers share the load evenly
    phase = Phase("statistics", _STORE, statistics_unit, location=lambda key, spec: unit_path(out_dir, *key),
                  matches=_stat_finished,
                  order=lambda u: (u.key[2], algorithms.index(u.key[1]), plants.index(u.key[0])))
    return run_phase(phase, specs, fresh=fresh, progress=progress, runner=runner)


def _best(recs, key="J", gains="gains"):
    recs = [r for r in recs if r.get(key) is not None and r.get(gains) is not None]
    if not recs:
        return None
    return min(recs, key=lambda r: (float(r[key]) if math.isfinite(float(r[key])) else math.inf, r.get("run", 0)))


def paper_study_records(paper_results, plant: str, step: float) -> list[dict]:
    """The paper study's unit records of ``plant`` at sample step ``step`` (none if absent).

    Parameters
    ----------
    paper_results : path or None
        The results folder of ``studies/reproduce.py``.
    plant : str
    step : float

    Returns
    -------
    list of dict
    """
    if paper_results is None or not Path(paper_results).is_dir():
        return []
    return [decode(r) for r in load_results(paper_results)
            if r.get("plant") == plant and r.get("step") is not None and abs(float(r["step"]) - step) <= 1e-12 * step]


def method_specs(out_dir, plants, stat_records, paper_results, corners, corner_seed: int = 0,
                 polish_options: dict | None = None) -> list[dict]:
    """Part (b)'s units: the gains of every method on every plant, and where they come from.

    Parameters
    ----------
    out_dir : path
    plants : sequence of str
    stat_records : list of dict
        Part (a)'s records.
    paper_results : path or None
        The paper study's results (its best runs are preferred where present).
    corners : int or "all"
    corner_seed : int
    polish_options : dict, optional
        Of the polish from part (a)'s best point, when there is no paper study.

    Returns
    -------
    list of dict
        One spec per (plant, method), in :data:`METHODS` order.
    """
    from ..analysis.classical import blt, ziegler_nichols
    specs = []
    for p in plants:
        problem = cached_problem(p)
        ours = [r for r in stat_records if r["plant"] == p]
        theirs = paper_study_records(paper_results, p, problem.step)
        n_ours = {a: sum(r["algorithm"] == a for r in ours) for a in ALGORITHMS}
        chosen = {}
        for a in ("ga", "es", "ca"):
            rs = [r for r in theirs if r.get("algorithm") == a]
            b = _best(rs)
            if b is not None:
                chosen[a] = (b["gains"], f"best EA run of {len(rs)} of the paper study (run {b['run']}, "
                                         f"budget {b.get('budget')})")
            else:
                b = _best([r for r in ours if r["algorithm"] == a])
                if b is not None:
                    chosen[a] = (b["gains"], f"best of {n_ours[a]} runs of this study (run {b['run']})")
        b = _best(theirs, "J_polished", "polished_gains")
        pol_start = None
        if b is not None:
            chosen["polished"] = (b["polished_gains"],
                                  f"best polished J of the paper study's {len(theirs)} runs "
                                  f"({LABELS.get(b['algorithm'], b['algorithm'])} run {b['run']}, budget {b.get('budget')})")
        else:
            b = _best(ours)
            if b is not None:
                pol_start = [float(v) for v in b["gains"]]
                chosen["polished"] = (None, f"Ipopt from the best run of this study "
                                            f"({LABELS.get(b['algorithm'], b['algorithm'])} run {b['run']})")
        pairing = getattr(problem, "pairing", None)
        try:
            zn = ziegler_nichols(problem.plant, pairing)
            chosen["zn"] = (np.asarray(zn["gains"], dtype=float).tolist(),
                            "Ziegler-Nichols PI (Kc = Ku/2.2, tauI = Pu/1.2)")
            bl = blt(problem.plant, pairing)
            chosen["blt"] = (np.asarray(bl["gains"], dtype=float).tolist(),
                             f"Luyben's BLT (ZN detuned by F = {bl['F']:.4g} to L_cm = {bl['target_db']:g} dB)")
        except ValueError as e:  # no ultimate gain, or BLT cannot reach its target: no such row
            print(f"{p}: no ZN/BLT baseline ({e})", file=sys.stderr)
        for a in ("de", "cmaes"):
            b = _best([r for r in ours if r["algorithm"] == a])
            if b is not None:
                chosen[a] = (b["gains"], f"best of {n_ours[a]} runs of this study (run {b['run']})")
        if p in paper.GAINS:
            chosen["paper_ca"] = (paper.gains(p, "ca").tolist(), "the paper's CA gains (Tables I and II)")
        for m in METHODS:
            if m not in chosen:
                continue
            g, src = chosen[m]
            specs.append(dict(out_dir=str(out_dir), plant=p, method=m, source=src,
                              gains=None if g is None else [float(v) for v in g],
                              polish_start=pol_start if (m == "polished" and g is None) else None,
                              polish_options=dict(polish_options or {}) if (m == "polished" and g is None) else {},
                              corners=corners, corner_seed=int(corner_seed)))
    return specs


def run_robustness(specs, fresh: bool = False, progress=None, runner=None) -> list[dict]:
    """Part (b): analyze (or take from the store) every method's controller.

    A stored record whose only change is its ``source`` description gets the new one
    without a recomputation.

    Parameters
    ----------
    specs : list of dict
        :func:`method_specs`.
    fresh : bool
    progress : callable, optional
        ``progress(p)`` with a :class:`toolkit.study.runner.UnitProgress` per unit.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases.

    Returns
    -------
    list of dict
        The records in ``specs`` order.
    """
    for spec in specs:
        path = robustness_path(spec["out_dir"], spec["plant"], spec["method"])
        rec = None if fresh else _STORE.read(path)
        if _robustness_finished(rec, spec) and rec.get("source") != spec["source"]:
            rec["source"] = spec["source"]  # only the description changed: no recomputation
            atomic_write_json(path, rec, nonfinite="string")
    # the slow plants (longest worst-case sweeps) first
    cost = {"VL": 0, "OR": 1, "WW": 2, "WB": 3}
    phase = Phase("robustness", _STORE, robustness_unit,
                  location=lambda key, spec: robustness_path(spec["out_dir"], *key), matches=_robustness_finished,
                  order=lambda u: (cost.get(u.spec["plant"], -1), u.spec["gains"] is not None))
    return run_phase(phase, {(s["plant"], s["method"]): s for s in specs}, fresh=fresh, progress=progress,
                     runner=runner)
