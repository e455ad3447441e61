#!/usr/bin/env python3
"""Analysis beyond the paper: 30-run statistics of five optimizers, then stability and robustness.

The paper claims that "all algorithms lead to stable controllers" and that "CA
was the most effective", from five runs and a finite-horizon cost. This study
checks both, in two resumable parts, and writes the report section
``<report-dir>/analysis/`` (``toolkit.report.analysis``; the text is ``report/analysis-section.tex``).

(a) Statistics. For every plant, GA, ES, CA (the package's EAs), DE
    (``toolkit.de``) and CMA-ES (``toolkit.cmaes``) are
    run ``--runs`` times (default 30) at the same budget of cost evaluations
    (``DEFAULT_BUDGET``). One unit = (plant, algorithm, run): the optimizer's
    final J (no polish), its gains, its convergence history and the Nyquist
    verdict of its gains, written atomically to
    ``<out>/<plant>/<algorithm>-<run>.json``. The seed of a unit is
    ``toolkit.study.runner.unit_seed(seed0, plant, algorithm, run)``.

(b) Stability and robustness. For every plant and every method -- GA, ES, CA
    (best run of the paper study in ``--paper-results``, default ``results/``,
    when present, else best of part (a)), the polished optimum (best polished
    J of the paper study; without it, Ipopt from the best point of part (a)),
    Ziegler-Nichols PI, BLT, DE and CMA-ES (best of part (a)) and the paper's
    own CA gains -- ``toolkit.analyze`` gives J, the stability verdict
    (sampled spectral radius and Nyquist, with their agreement), Luyben's L_cm,
    the per-loop gain and phase margins and the worst J when every plant gain
    and delay is off by +-20 %. The worst case uses a random sample of
    ``--corners`` of the 256 corners (default 64, seed ``--corner-seed`` 0, the
    same sample for every method of a plant; all 256 cost ~35-80 s per
    controller on a 2-core machine, which does not fit the default run's
    15 minutes) or, with ``--corners all``, every corner. Cached in
    ``<out>/robustness/<plant>-<method>.json``, recomputed only when the gains
    or the settings change.

Running the command again resumes both parts (``--fresh`` recomputes).

Time (measured on the 2-core machine, 2 worker processes, while other jobs kept
its load average at 5-7): part (a) at the default budget of 8000 evaluations,
600 runs, 1559 s of wall time; part (b), 36 controllers at 64 corners, 576 s;
CPU time about 1100 s and 410 s, i.e. roughly 12-13 minutes of wall time for
a fresh default run on an otherwise idle machine. A resumed run with nothing
to compute takes about 12 s (mostly the report).

Examples::

    .venv/bin/python studies/analysis.py                  # full: 30 runs, 4 plants, 64 corners
    .venv/bin/python studies/analysis.py --quick          # CI smoke run: 3 runs, budget 300, 4 corners
    .venv/bin/python studies/analysis.py --plants WB --corners all
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import datetime
import math
import multiprocessing
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

from toolkit.cli.args import Parser, clock, names, nonneg_int, positive_int, raise_interrupt  # noqa: E402

#: Optimizers of the statistics study, in report order.
ALGORITHMS = ("ga", "es", "ca", "de", "cmaes")
#: Methods of the stability/robustness comparison, in table order.
METHODS = ("ga", "es", "ca", "polished", "zn", "blt", "de", "cmaes", "paper_ca")
#: Layout version of this study's files.
SCHEMA = 1
QUICK_RUNS = 3
QUICK_BUDGET = 300
QUICK_CORNERS = 4
#: --quick caps Ipopt's iterations (used only when there is no paper study to take the polish from)
QUICK_POLISH = {"max_iter": 12}
DEFAULT_RUNS = 30
DEFAULT_CORNERS = 64
#: Relative perturbation of every plant gain and delay in the worst case.
REL = 0.2


# ====================================================================== CLI helpers
def _corners(text: str):
    if text.strip().lower() == "all":
        return "all"
    return positive_int(text)


# ====================================================================== worker side
_PROBLEMS: dict = {}


def _problem(plant: str, threads: int):
    """The plant's Problem (default step), once per process and thread count."""
    from toolkit import Problem
    key = (plant, int(threads))
    if key not in _PROBLEMS:
        _PROBLEMS[key] = Problem(plant, workers=int(threads))
    return _PROBLEMS[key]


def _run_guarded(compute, spec, path):
    """``compute(spec)``, then write the record to ``path`` atomically; a SIGINT/SIGTERM during
    the unit writes nothing (``toolkit.study.runner._Signals``)."""
    from toolkit.report.analysis import encode
    from toolkit.study.runner import _Signals, atomic_write_json
    with _Signals() as sig:
        try:
            rec = compute(spec)
        except Exception as e:
            if sig.signum is not None:
                raise KeyboardInterrupt(f"signal {sig.signum} during the unit; nothing written") from e
            raise
        sig.check()
        atomic_write_json(path, encode(rec))
    return rec


def stat_unit(spec: dict) -> dict:
    """One statistics unit (top level: process pools pickle it)."""
    from toolkit.study.runner import unit_path
    return _run_guarded(_compute_stat_unit, spec,
                        unit_path(spec["out_dir"], spec["plant"], spec["algorithm"], spec["run"]))


def _optimize(name: str, problem, budget: int, seed: int):
    from toolkit.optimize import OPTIMIZERS
    return OPTIMIZERS[name](problem.cost_batch, problem.bounds, budget=budget, seed=seed)


def _compute_stat_unit(spec: dict) -> dict:
    from toolkit.loop.stability import nyquist_stable
    from toolkit.study.runner import versions
    t0 = time.perf_counter()
    problem = _problem(spec["plant"], spec["threads"])
    res = _optimize(spec["algorithm"], problem, spec["budget"], spec["seed"])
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
            "nyquist_stable": nyq, "threads": int(spec["threads"]),
            "wall_time": {"optimizer": t_opt, "total": time.perf_counter() - t0}, "versions": versions()}


def _plain_options(opts: dict) -> dict:
    out = {}
    for k, v in dict(opts).items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        out[str(k)] = v if isinstance(v, (int, float, str, bool, list, tuple, type(None))) else str(v)
    return out


def robustness_unit(spec: dict) -> dict:
    """One robustness unit: (plant, method) -> J, stability, L_cm, margins, worst case."""
    return _run_guarded(_compute_robustness_unit, spec, robustness_path(spec["out_dir"], spec["plant"], spec["method"]))


def _compute_robustness_unit(spec: dict) -> dict:
    from toolkit.analysis.controller import analyze
    from toolkit.study.runner import versions
    t0 = time.perf_counter()
    problem = _problem(spec["plant"], spec["threads"])
    polish_info = None
    if spec["gains"] is None:
        from toolkit.optimize.ipopt_polish import polish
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
    """``<out_dir>/robustness/<plant>-<method>.json``."""
    return Path(out_dir) / "robustness" / f"{plant}-{method}.json"


def robustness_key(spec: dict) -> dict:
    """What a cached robustness record must match to be reused."""
    return {"plant": spec["plant"], "method": spec["method"], "gains": spec["gains"],
            "polish_start": spec.get("polish_start"), "polish_options": spec.get("polish_options") or {},
            "corners": spec["corners"], "corner_seed": int(spec["corner_seed"]), "rel": REL}


def _read(path) -> dict | None:
    from toolkit.report.analysis import decode
    from toolkit.study.runner import read_unit
    rec = read_unit(path)
    return None if rec is None else decode(rec)


def _stat_finished(rec, spec) -> bool:
    if rec is None or rec.get("schema") != SCHEMA or rec.get("kind") != "statistics":
        return False
    return (all(rec.get(k) == spec[k] for k in ("plant", "algorithm", "run", "budget", "seed"))
            and rec.get("J") is not None)


def _robustness_finished(rec, spec) -> bool:
    if rec is None or rec.get("schema") != SCHEMA or rec.get("kind") != "robustness":
        return False
    import json
    # compare through JSON: what was written is what a fresh spec serializes to
    return json.dumps(rec.get("key"), sort_keys=True) == json.dumps(_json_roundtrip(robustness_key(spec)), sort_keys=True)


def _json_roundtrip(v):
    import json
    from toolkit.report.analysis import decode, encode
    return decode(json.loads(json.dumps(encode(v))))


# ====================================================================== the two parts
def _threads(jobs: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(1, int(jobs)))


def _execute(units, fn, executor, report):
    """Run ``fn(spec)`` for every spec (serially without an executor); ``report(spec, rec)``."""
    if executor is None:
        for spec in units:
            report(spec, fn(spec))
        return
    futures = {executor.submit(fn, spec): spec for spec in units}
    try:
        for fut in cf.as_completed(futures):
            report(futures[fut], fut.result())
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise


def run_statistics(out_dir, plants, algorithms=ALGORITHMS, runs: int = DEFAULT_RUNS, budget: int | None = None,
                   seed0: int = 0, executor: cf.Executor | None = None, jobs: int = 1, fresh: bool = False,
                   progress=None) -> tuple[list[dict], int]:
    """Part (a): run or resume every (plant, algorithm, run) unit.

    Returns ``(records in plant/algorithm/run order, number of units computed now)``.
    ``executor`` (not shut down here) runs the units; without one they run
    serially. ``jobs`` is the executor's number of workers (it sets the CasADi
    threads per unit, ``cpu_count // jobs``).
    """
    from toolkit.optimize.common import DEFAULT_BUDGET, check_budget
    from toolkit.study.runner import unit_path, unit_seed
    budget = check_budget(DEFAULT_BUDGET if budget is None else budget)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    threads = _threads(jobs if executor is not None else 1)
    specs = [dict(out_dir=str(out_dir), plant=p, algorithm=a, run=r, seed=unit_seed(seed0, p, a, r),
                  seed0=int(seed0), budget=budget, threads=threads)
             for p in plants for a in algorithms for r in range(int(runs))]
    records, todo = {}, []
    state = {"done": 0, "computed": 0, "t0": time.perf_counter()}

    def report(spec, rec, skipped=False):
        records[(spec["plant"], spec["algorithm"], spec["run"])] = rec
        state["done"] += 1
        state["computed"] += not skipped
        if progress is not None:
            progress("statistics", state["done"], len(specs), spec, rec, skipped, time.perf_counter() - state["t0"])

    for spec in specs:
        rec = None if fresh else _read(unit_path(out_dir, spec["plant"], spec["algorithm"], spec["run"]))
        if _stat_finished(rec, spec):
            report(spec, rec, True)
        else:
            todo.append(spec)
    # round robin over plants and algorithms so that the workers share the load evenly
    todo.sort(key=lambda s: (s["run"], algorithms.index(s["algorithm"]), plants.index(s["plant"])))
    _execute(todo, stat_unit, executor, report)
    return [records[(s["plant"], s["algorithm"], s["run"])] for s in specs], state["computed"]


def _best(recs, key="J", gains="gains"):
    recs = [r for r in recs if r.get(key) is not None and r.get(gains) is not None]
    if not recs:
        return None
    return min(recs, key=lambda r: (float(r[key]) if math.isfinite(float(r[key])) else math.inf, r.get("run", 0)))


def paper_study_records(paper_results, plant: str, step: float) -> list[dict]:
    """The paper study's unit records of ``plant`` at sample step ``step`` (none if absent)."""
    if paper_results is None or not Path(paper_results).is_dir():
        return []
    from toolkit.report.analysis import decode
    from toolkit.study.runner import load_results
    return [decode(r) for r in load_results(paper_results)
            if r.get("plant") == plant and r.get("step") is not None and abs(float(r["step"]) - step) <= 1e-12 * step]


def method_specs(out_dir, plants, stat_records, paper_results, corners, corner_seed: int = 0, jobs: int = 1,
                 polish_options: dict | None = None) -> list[dict]:
    """Part (b)'s units: the gains of every method on every plant, and where they come from."""
    from toolkit import Problem
    from toolkit.plants import paper
    from toolkit.analysis.classical import blt, ziegler_nichols
    from toolkit.report.analysis import LABEL
    threads = _threads(jobs)
    specs = []
    for p in plants:
        problem = Problem(p)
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
                                  f"({LABEL.get(b['algorithm'], b['algorithm'])} run {b['run']}, budget {b.get('budget')})")
        else:
            b = _best(ours)
            if b is not None:
                pol_start = [float(v) for v in b["gains"]]
                chosen["polished"] = (None, f"Ipopt from the best run of this study "
                                            f"({LABEL.get(b['algorithm'], b['algorithm'])} run {b['run']})")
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
                              corners=corners, corner_seed=int(corner_seed), threads=threads))
    return specs


def run_robustness(specs, executor: cf.Executor | None = None, fresh: bool = False, progress=None):
    """Part (b): analyze (or take from the cache) every method's controller.

    Returns ``(records in spec order, number computed now)``.
    """
    records, todo = {}, []
    state = {"done": 0, "computed": 0, "t0": time.perf_counter()}

    def report(spec, rec, skipped=False):
        records[(spec["plant"], spec["method"])] = rec
        state["done"] += 1
        state["computed"] += not skipped
        if progress is not None:
            progress("robustness", state["done"], len(specs), spec, rec, skipped, time.perf_counter() - state["t0"])

    for spec in specs:
        Path(spec["out_dir"], "robustness").mkdir(parents=True, exist_ok=True)
        rec = None if fresh else _read(robustness_path(spec["out_dir"], spec["plant"], spec["method"]))
        if _robustness_finished(rec, spec):
            if rec.get("source") != spec["source"]:  # only the description changed: no recomputation
                from toolkit.report.analysis import encode
                from toolkit.study.runner import atomic_write_json
                rec["source"] = spec["source"]
                atomic_write_json(robustness_path(spec["out_dir"], spec["plant"], spec["method"]), encode(rec))
            report(spec, rec, True)
        else:
            todo.append(spec)
    # the slow plants (longest worst-case sweeps) first
    cost = {"VL": 0, "OR": 1, "WW": 2, "WB": 3}
    todo.sort(key=lambda s: (cost.get(s["plant"], -1), s["gains"] is not None))
    _execute(todo, robustness_unit, executor, report)
    return [records[(s["plant"], s["method"])] for s in specs], state["computed"]


# ====================================================================== main
def parser() -> argparse.ArgumentParser:
    from toolkit import PAPER_PLANTS, plant_names
    from toolkit.optimize.common import DEFAULT_BUDGET
    plant_keys = {k.lower(): k for k in plant_names()}
    algs = {a: a for a in ALGORITHMS}
    ap = Parser(prog="analysis.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=positive_int, default=None,
                    help=f"runs per plant and algorithm (default {DEFAULT_RUNS}; {QUICK_RUNS} with --quick)")
    ap.add_argument("--budget", type=positive_int, default=None,
                    help=f"cost evaluations per run (default {DEFAULT_BUDGET}; {QUICK_BUDGET} with --quick)")
    ap.add_argument("--plants", type=lambda s: names(s, "plant", plant_keys), default=list(PAPER_PLANTS),
                    help="comma-separated plant keys (default WB,VL,WW,OR)")
    ap.add_argument("--algorithms", type=lambda s: names(s, "algorithm", algs), default=list(ALGORITHMS),
                    help="comma-separated optimizers of the statistics study (default ga,es,ca,de,cmaes)")
    ap.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                    help="worker processes (default: the CPU count)")
    ap.add_argument("--seed", type=nonneg_int, default=0, help="root seed (seed0) of every unit's seed (default 0)")
    ap.add_argument("--corners", type=_corners, default=None,
                    help=f"worst case: number of sampled +-20%% corners, or 'all' for all of them "
                         f"(default {DEFAULT_CORNERS}; {QUICK_CORNERS} with --quick)")
    ap.add_argument("--corner-seed", type=nonneg_int, default=0, help="seed of the corner sample (default 0)")
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run for CI: {QUICK_RUNS} runs, budget {QUICK_BUDGET}, {QUICK_CORNERS} corners, "
                         f"out results-analysis-quick/")
    ap.add_argument("--fresh", action="store_true", help="recompute what is already finished")
    ap.add_argument("--out", type=Path, default=None,
                    help="results folder (default results-analysis/, results-analysis-quick/ with --quick)")
    ap.add_argument("--paper-results", type=Path, default=ROOT / "results",
                    help="the paper study's results (studies/reproduce.py; default results/)")
    ap.add_argument("--report-dir", type=Path, default=ROOT / "report" / "generated",
                    help="generated report folder; the section goes to <report-dir>/analysis/ (default report/generated)")
    ap.add_argument("--no-report", action="store_true", help="run the study only")
    return ap


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    from toolkit import load_plant
    from toolkit.optimize.common import DEFAULT_BUDGET
    from toolkit.study.runner import _stop_pool, _worker_init, versions, write_study_meta
    for p in args.plants:
        if load_plant(p).shape != (2, 2):
            ap.error(f"plant {p!r} is not 2x2; the analysis is of the paper's 2x2 plants")
    runs = args.runs or (QUICK_RUNS if args.quick else DEFAULT_RUNS)
    budget = args.budget or (QUICK_BUDGET if args.quick else DEFAULT_BUDGET)
    corners = args.corners or (QUICK_CORNERS if args.quick else DEFAULT_CORNERS)
    out = args.out or ROOT / ("results-analysis-quick" if args.quick else "results-analysis")
    jobs = args.jobs
    polish_options = QUICK_POLISH if args.quick else {}
    n_stat = len(args.plants) * len(args.algorithms) * runs
    print(f"analysis: plants {','.join(args.plants)}, algorithms {','.join(args.algorithms)}, {runs} runs, "
          f"budget {budget}, seed {args.seed}, worst case {corners if corners == 'all' else f'{corners} sampled'} "
          f"corners (seed {args.corner_seed}), {jobs} jobs; results in {out}", flush=True)
    counts = {"statistics": [0, 0], "robustness": [0, 0]}

    def progress(part, done, total, spec, rec, skipped, elapsed):
        counts[part][1 if skipped else 0] += 1
        width = len(str(total))
        name = spec.get("algorithm") or spec.get("method")
        run = f" run {spec['run']}" if "run" in spec else ""
        if skipped:
            what = "already done"
        elif part == "statistics":
            what = f"J = {rec['J']:.10g}" + ("" if rec.get("nyquist_stable") is not False else " (UNSTABLE)")
        else:
            what = (f"J = {rec['J']:.8g}, {'stable' if rec['stable'] else 'UNSTABLE'}, L_cm {rec['Lcm_db']:.2f} dB, "
                    f"worst J {rec['worst_J']:.6g} ({rec['worst_case_unstable']}/{rec['worst_case_corners']} "
                    f"unstable corners)")
        print(f"[{part} {done:{width}d}/{total}] {spec['plant']} {name}{run}: {what}; elapsed {clock(elapsed)}",
              flush=True)

    old = signal.signal(signal.SIGTERM, raise_interrupt)
    executor = None
    if jobs > 1:
        executor = cf.ProcessPoolExecutor(jobs, initializer=_worker_init,
                                          mp_context=multiprocessing.get_context("spawn"))
    t0 = time.perf_counter()
    try:
        stat_records, _ = run_statistics(out, args.plants, args.algorithms, runs=runs, budget=budget,
                                         seed0=args.seed, executor=executor, jobs=jobs, fresh=args.fresh,
                                         progress=progress)
        t_stat = time.perf_counter() - t0
        specs = method_specs(out, args.plants, stat_records, args.paper_results, corners, args.corner_seed,
                             jobs=jobs if executor is not None else 1, polish_options=polish_options)
        t1 = time.perf_counter()
        rob_records, _ = run_robustness(specs, executor=executor, fresh=args.fresh, progress=progress)
        t_rob = time.perf_counter() - t1
    except KeyboardInterrupt:
        if executor is not None:
            _stop_pool(executor)
            executor = None
        done = sum(sum(v) for v in counts.values())
        print(f"\ninterrupted after {clock(time.perf_counter() - t0)}: {done} units finished and kept; "
              f"run the same command again to resume", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old)
        if executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)
    wall = time.perf_counter() - t0
    computed = counts["statistics"][0] + counts["robustness"][0]
    print(f"statistics: {counts['statistics'][0]} computed, {counts['statistics'][1]} already finished "
          f"({t_stat:.1f} s); robustness: {counts['robustness'][0]} computed, {counts['robustness'][1]} cached "
          f"({t_rob:.1f} s); total wall time {wall:.1f} s ({clock(wall)})", flush=True)

    meta_path = out / "analysis.json"
    meta = {"plants": args.plants, "algorithms": args.algorithms, "runs": runs, "budget": budget,
            "seed0": args.seed, "corners": corners, "corner_seed": args.corner_seed, "rel": REL,
            "polish_options": polish_options, "jobs": jobs, "quick": bool(args.quick),
            "paper_results": str(args.paper_results), "wall_time": wall, "wall_time_statistics": t_stat,
            "wall_time_robustness": t_rob, "computed_units": computed,
            "statistics_computed": counts["statistics"][0], "robustness_computed": counts["robustness"][0],
            "statistics_units": n_stat, "robustness_units": len(specs),
            "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "argv": sys.argv[1:] if argv is None else list(argv), "versions": versions()}
    meta = write_study_meta(meta_path, meta, ("plants", "algorithms", "runs", "budget", "seed0", "corners",
                                              "corner_seed"), computed,
                            timing=("wall_time", "wall_time_statistics", "wall_time_robustness", "jobs",
                                    "computed_units", "statistics_computed", "robustness_computed",
                                    "finished_at"))

    if not args.no_report:
        from toolkit.report.analysis import generate
        t2 = time.perf_counter()
        summary = generate(out, Path(args.report_dir) / "analysis", paper_results=args.paper_results, meta=meta)
        print(f"report: {len(summary['files'])} files in {Path(args.report_dir) / 'analysis'} "
              f"({time.perf_counter() - t2:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
