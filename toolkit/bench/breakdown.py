"""``python -m toolkit bench --breakdown``: where one tuning unit's time goes.

One unit per (plant, algorithm), exactly as the tuning study runs it (:func:`toolkit.tune` on the
guarded cost with the study's seed of run 0, then the Ipopt polish, then the final verdicts and
the record's sampled spectral radius; one BLAS thread, as in a study's unit): seconds of the guard's setup (its
gain-independent tables, before the EA), of the EA's cost evaluations, of the stability
guard's verdicts (by the step that decided them: the neutral operator, the real-axis screen, the
Nyquist count, the sampled spectral-radius fallback), of the optimizer itself, of the polish and
of the final checks. The paper's plants run at their default steps, the n x n plants at the
steps of the n x n study (:data:`toolkit.study.nxn_checks.STUDY_STEPS`).

Run it alone on the machine (``flock /work/timing.lock`` where machines are shared).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

from ..plants import paper

__all__ = ["breakdown_rows", "format_breakdown", "record_shares", "format_record_shares", "study_steps", "main", "DEFAULT_ALGORITHMS", "guard_replay_rows",
           "format_guard_replay", "load_reference_stability", "REPLAY_PLANTS"]

ROOT = Path(__file__).resolve().parents[2]
#: The algorithms of the default printout: the paper's first two (GA, ES).
DEFAULT_ALGORITHMS = paper.ALGORITHMS[:2]
#: The plants of the default guard replay: those whose guard took longest against their cost.
REPLAY_PLANTS = ("WB", "OLMR", "TY")


def study_steps() -> dict:
    """The n x n study's sample steps (:data:`toolkit.study.nxn_checks.STUDY_STEPS`).

    Returns
    -------
    dict
        ``{plant: step}``.
    """
    from ..study.nxn_checks import STUDY_STEPS
    return dict(STUDY_STEPS)


def breakdown_rows(plants=None, algorithms=DEFAULT_ALGORITHMS, budget: int | None = None, seed0: int = 0,
                   threads: int = 1, polish_options: dict | None = None, progress=None) -> list[dict]:
    """One tuning unit per plant and algorithm, timed by phase.

    Parameters
    ----------
    plants : sequence of str, optional
        Catalogue keys (default: every catalogue plant).
    algorithms : sequence of str
        Optimizer keys (:data:`toolkit.OPTIMIZERS`).
    budget : int, optional
        Cost evaluations of each EA run (default :data:`toolkit.DEFAULT_BUDGET`).
    seed0 : int
        The study's root seed: each unit gets :func:`toolkit.study.unit_seed` of run 0.
    threads : int
        CasADi threads of the population evaluations (a study of 2 jobs on 2 cores uses 1).
    polish_options : dict, optional
        Keyword arguments of :func:`toolkit.polish`.
    progress : callable, optional
        Called with each row as it is finished.

    Returns
    -------
    list of dict
        ``plant, algorithm, step, steps, budget, seed``, the unit's ``J`` (polished) and
        ``stable``, and seconds: ``total`` (the unit, problem build excluded), ``ea``,
        ``cost`` (with ``evaluations``), ``guard`` (with ``verdicts``, ``unstable`` and
        ``by_step``: ``{step: {"count", "seconds"}}``), ``guard_setup`` (the tables the verdicts
        share, built before the EA: :func:`toolkit.stability.prepare`), ``other`` (the optimizer),
        ``polish`` (with ``polish_verdicts``), ``checks``; and ``cost_share``,
        ``guard_share`` of the EA's wall time.
    """
    from threadpoolctl import threadpool_limits

    from ..optimize.common import DEFAULT_BUDGET
    from ..optimize.tuning import tune
    from ..plants.registry import plant_names
    from ..study.runner import cached_problem
    from ..study.tuning_study import tuning_record, unit_seed

    plants = list(plants or plant_names())
    steps = study_steps()
    budget = DEFAULT_BUDGET if budget is None else int(budget)
    rows = []
    for p in plants:
        problem = cached_problem(p, step=steps.get(p))
        for a in algorithms:
            seed = unit_seed(seed0, p, a, 0)
            t0 = time.perf_counter()
            with threadpool_limits(limits=1, user_api="blas"):  # as a study unit runs (toolkit.study.runner)
                res = tune(problem, a, budget=budget, seed=seed, polish_options=polish_options, workers=threads)
                rec = tuning_record({"plant": p, "algorithm": a, "run": 0, "seed": seed, "seed0": seed0,
                                     "budget": budget, "polish_options": polish_options or {}}, problem, res,
                                    threads)
            total = time.perf_counter() - t0
            b = rec["breakdown"]
            g = b["ea"]["guard"] or {"seconds": 0.0, "verdicts": 0, "unstable": 0, "by_step": {}}
            row = {"plant": p, "algorithm": a, "step": float(problem.step), "steps": int(round(problem.horizon / problem.step)),
                   "budget": budget, "seed": seed, "J": rec["J_polished"], "stable": rec["stable"],
                   "total": total, "ea": b["ea"]["seconds"], "cost": b["ea"]["cost"]["seconds"],
                   "evaluations": b["ea"]["cost"]["evaluations"], "guard": g["seconds"],
                   "guard_setup": g.get("setup_seconds", 0.0),
                   "verdicts": g["verdicts"], "unstable": g["unstable"], "by_step": g["by_step"],
                   "other": b["ea"]["other_seconds"], "polish": b["polish"]["seconds"],
                   "polish_verdicts": b["polish"]["verdicts"]["verdicts"], "checks": b["checks"]["seconds"],
                   "cost_share": b["shares"]["cost"], "guard_share": b["shares"]["guard"]}
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows


def format_breakdown(rows) -> str:
    """The rows of :func:`breakdown_rows` as a table (seconds), with the guard's verdicts by step.

    Parameters
    ----------
    rows : list of dict

    Returns
    -------
    str
    """
    head = (f"{'plant':5} {'alg':4} {'steps':>6} {'unit s':>7} {'setup s':>7} {'EA s':>7} {'cost s':>7} "
            f"{'guard s':>8} {'other s':>8} {'polish s':>8} {'checks s':>8} {'guard/cost':>10}  verdicts "
            f"(neutral/screen/nyquist/fallback)")
    out = [head]
    for r in rows:
        bs = r["by_step"]
        cnt = "/".join(str(bs.get(k, {}).get("count", 0)) for k in ("neutral", "screen", "nyquist", "fallback"))
        sec = "/".join(f"{bs.get(k, {}).get('seconds', 0.0):.2f}" for k in ("neutral", "screen", "nyquist",
                                                                           "fallback"))
        ratio = r["guard"] / r["cost"] if r["cost"] > 0 else float("inf")
        out.append(f"{r['plant']:5} {r['algorithm']:4} {r['steps']:6d} {r['total']:7.1f} "
                   f"{r.get('guard_setup', 0.0):7.2f} {r['ea']:7.1f} "
                   f"{r['cost']:7.2f} {r['guard']:8.2f} {r['other']:8.2f} {r['polish']:8.1f} {r['checks']:8.2f} "
                   f"{ratio:10.2f}  {r['verdicts']} = {cnt} ({sec} s)")
    worst = max((r["guard"] / r["cost"] if r["cost"] > 0 else float("inf")) for r in rows) if rows else 0.0
    out.append(f"largest guard / cost seconds of an EA run: {worst:.2f} (target: at most 1)")
    return "\n".join(out)


def load_reference_stability(path):
    """Another version of the guard, imported beside the current one in this process.

    Parameters
    ----------
    path : str or Path
        A copy of the :mod:`toolkit.stability` package (a folder, e.g. from ``git worktree add``), or
        a single-module version from before the stage was a package (a file, e.g. ``git show
        <commit>:toolkit/loop/stability.py``).

    Returns
    -------
    module
        One with the guard's ``_verdict(loop, gains, decay)``: the package's
        :mod:`~toolkit.stability.verdict` (the package imported as ``toolkit._stability_reference``,
        so its relative imports resolve in :mod:`toolkit`), or the file as
        ``toolkit.loop._stability_reference`` (its relative imports resolve in :mod:`toolkit.loop`,
        its disk tables and compiled pass in their modules of :mod:`toolkit.stability`). Either sees
        the same plants and loops as the current version, with caches of its own.
    """
    path = Path(path)
    if path.is_dir():
        name = "toolkit._stability_reference"
        spec = importlib.util.spec_from_file_location(name, path / "__init__.py",
                                                      submodule_search_locations=[str(path)])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return importlib.import_module(name + ".verdict")
    from ..stability import contour_kernel, table_store
    # the single module imported these as its siblings in toolkit.loop
    sys.modules.setdefault("toolkit.loop.contour_kernel", contour_kernel)
    sys.modules.setdefault("toolkit.loop.table_store", table_store)
    name = "toolkit.loop._stability_reference"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def guard_replay_rows(reference, plants=REPLAY_PLANTS, algorithms=DEFAULT_ALGORITHMS, budget: int | None = None,
                      seed0: int = 0, repeats: int = 5, progress=None) -> list[dict]:
    """CPU time of the guard's verdicts, reference version against current, on the guard's own workload.

    Each plant's EA runs (:func:`toolkit.tune`, ``stability="require"``, no polish, the study's seed of
    run 0, one BLAS thread) record every verdict (:func:`~toolkit.stability.verdict_log` with
    ``record=True``); each recorded call is then replayed through the reference's and the current
    ``_verdict``, alternately, ``repeats`` times each, and the least CPU time (``time.process_time``)
    of each call is summed: a busy machine inflates some repeats, seldom all of them.

    Parameters
    ----------
    reference : module
        :func:`load_reference_stability`.
    plants : sequence of str
        Catalogue keys (at the steps of ``studies/nxn.py``, :func:`study_steps`).
    algorithms : sequence of str
        The EA runs whose verdicts are recorded.
    budget : int, optional
        Evaluations of each run (default :data:`toolkit.DEFAULT_BUDGET`).
    seed0 : int
        The study's root seed.
    repeats : int
        Timed repeats of each call and version.
    progress : callable, optional
        Called with each row as it is finished.

    Returns
    -------
    list of dict
        ``plant, calls, by_step`` (``{step: count}``), ``reference`` and ``current`` seconds, ``ratio``
        (reference / current) and ``mismatches`` (calls whose verdict differs between the versions or
        from the recorded one).
    """
    from threadpoolctl import threadpool_limits

    from ..optimize.common import DEFAULT_BUDGET
    from ..optimize.tuning import tune
    from ..study.runner import cached_problem
    from ..study.tuning_study import unit_seed
    from ..stability import verdict as stability

    steps = study_steps()
    budget = DEFAULT_BUDGET if budget is None else int(budget)
    rows = []
    for p in plants:
        problem = cached_problem(p, step=steps.get(p))
        calls = []
        with threadpool_limits(limits=1, user_api="blas"):
            for a in algorithms:
                with stability.verdict_log(record=True) as log:
                    tune(problem, a, budget=budget, seed=unit_seed(seed0, p, a, 0), polish=False, workers=1)
                calls += log.calls
            seconds = {"reference": 0.0, "current": 0.0}
            by_step: dict = {}
            mismatches = 0
            for loop, g, decay, stable, step in calls:
                by_step[step] = by_step.get(step, 0) + 1
                out = {}
                best = {"reference": float("inf"), "current": float("inf")}
                for _ in range(repeats):
                    for key, mod in (("reference", reference), ("current", stability)):
                        t0 = time.process_time()
                        out[key] = mod._verdict(loop, g, decay)[0]
                        best[key] = min(best[key], time.process_time() - t0)
                mismatches += not (out["reference"] == out["current"] == stable)
                for key in seconds:
                    seconds[key] += best[key]
        row = {"plant": p, "calls": len(calls), "by_step": by_step, **seconds,
               "ratio": seconds["reference"] / seconds["current"] if seconds["current"] > 0 else float("inf"),
               "mismatches": mismatches}
        if progress is not None:
            progress(row)
        rows.append(row)
    return rows


def format_guard_replay(rows) -> str:
    """The rows of :func:`guard_replay_rows` as a table.

    Parameters
    ----------
    rows : list of dict
        One per plant.

    Returns
    -------
    str
        A header, then a line per plant: its calls, both versions' CPU seconds and their ratio.
    """
    out = [f"{'plant':5} {'calls':>6} {'ref CPU s':>10} {'new CPU s':>10} {'ref/new':>8} {'mismatch':>8}  by step"]
    for r in rows:
        steps = ", ".join(f"{k} {v}" for k, v in sorted(r["by_step"].items()))
        out.append(f"{r['plant']:5} {r['calls']:6d} {r['reference']:10.3f} {r['current']:10.3f} {r['ratio']:8.2f} "
                   f"{r['mismatches']:8d}  {steps}")
    return "\n".join(out)


def record_shares(records) -> list[dict]:
    """The guard's seconds against the cost's, per plant, summed over stored tuning records.

    Parameters
    ----------
    records : iterable of dict
        Unit records (:func:`toolkit.load_results`); those without a ``breakdown`` are skipped.

    Returns
    -------
    list of dict
        Per plant in sorted order: ``plant``, ``units``, ``cost`` and ``guard`` (seconds of every
        unit's ``breakdown.ea``), ``guard_per_cost``.
    """
    sums: dict = {}
    for r in records:
        ea = (r.get("breakdown") or {}).get("ea")
        if not ea:
            continue
        row = sums.setdefault(r["plant"], {"plant": r["plant"], "units": 0, "cost": 0.0, "guard": 0.0})
        row["units"] += 1
        row["cost"] += ea["cost"]["seconds"]
        row["guard"] += (ea["guard"] or {}).get("seconds", 0.0)
    rows = [sums[p] for p in sorted(sums)]
    for row in rows:
        row["guard_per_cost"] = row["guard"] / row["cost"] if row["cost"] > 0 else float("nan")
    return rows


def format_record_shares(rows) -> str:
    """The rows of :func:`record_shares` as the Markdown table of docs/design.md."""
    lines = ["| plant | cost s | guard s | guard / cost |", "|---|---|---|---|"]
    lines += [f"| {r['plant']} | {r['cost']:.2f} | {r['guard']:.2f} | {r['guard_per_cost']:.2f} |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m toolkit.bench.breakdown [--plants ...] [--algorithms ...] [--budget N] [--json]``,
    ``--replay STABILITY_PY`` or ``--records DIR ...``.

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
        Exit status.
    """
    from .cluster import _Parser, _positive
    ap = _Parser(prog="python -m toolkit.bench.breakdown", description=__doc__.split("\n\n")[0])
    ap.add_argument("--plants", help="comma-separated catalogue plants (default: all)")
    ap.add_argument("--algorithms", default=",".join(DEFAULT_ALGORITHMS), help="comma-separated (default ga,es)")
    ap.add_argument("--budget", type=_positive, default=None, help="evaluations per EA run (default 8000)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--replay", metavar="STABILITY",
                    help="instead: replay the guard's verdicts through this version of the toolkit/stability/ "
                         "package (a folder; or a file: the single module toolkit/loop/stability.py of before) "
                         "and the current one (default plants WB,OLMR,TY)")
    ap.add_argument("--records", nargs="+", metavar="DIR",
                    help="instead: the guard's seconds against the cost's per plant, summed over the unit records "
                         "of these study folders (studies/reproduce.py's, studies/nxn.py's), computing nothing")
    args = ap.parse_args(argv)
    if args.records:
        from ..study import load_results
        missing = [d for d in args.records if not Path(d).is_dir()]
        if missing:
            ap.error(f"--records: no folder {missing[0]!r}")
        rows = record_shares(r for d in args.records for r in load_results(d))
        if not rows:
            ap.error("--records: no unit record with a breakdown in " + ", ".join(args.records))
        print(json.dumps({"rows": rows}, indent=2) if args.json else format_record_shares(rows))
        return 0
    if args.replay:
        plants, algorithms = _checked(ap, args)
        if not (Path(args.replay).is_file() or (Path(args.replay) / "__init__.py").is_file()):
            ap.error(f"--replay: no file {args.replay!r}")
        rows = guard_replay_rows(load_reference_stability(args.replay), plants or REPLAY_PLANTS, algorithms,
                                 budget=args.budget)
        print(json.dumps({"rows": rows}, indent=2) if args.json else format_guard_replay(rows))
        return 0
    rows = run_breakdown(ap, args)
    print(json.dumps({"rows": rows}, indent=2) if args.json else format_breakdown(rows))
    return 0


def run_breakdown(ap: argparse.ArgumentParser, args) -> list[dict]:
    """Check ``args.plants`` / ``args.algorithms`` (``ap.error`` on a bad one) and run :func:`breakdown_rows`.

    Parameters
    ----------
    ap : argparse.ArgumentParser
    args : argparse.Namespace
        ``plants``, ``algorithms``, ``budget`` (and ``json``: rows are printed as they finish
        unless it is set).

    Returns
    -------
    list of dict
    """
    plants, algorithms = _checked(ap, args)

    def note(row):
        if not getattr(args, "json", False):
            print(f"  {row['plant']} {row['algorithm']}: {row['total']:.1f} s", file=sys.stderr, flush=True)

    return breakdown_rows(plants, algorithms, budget=args.budget, progress=note)


def _checked(ap: argparse.ArgumentParser, args) -> tuple:
    """``(plants or None, algorithms)`` of ``args.plants`` / ``args.algorithms``, ``ap.error`` on a bad one."""
    from ..optimize import OPTIMIZERS
    from ..plants.registry import catalogue_key, plant_names
    plants = None
    if args.plants:
        plants = []
        for item in args.plants.split(","):
            key = catalogue_key(item.strip())
            if key is None:
                ap.error(f"--plants: unknown plant {item.strip()!r}; choose from {', '.join(plant_names())}")
            plants.append(key)
    algorithms = [a.strip() for a in str(args.algorithms or ",".join(DEFAULT_ALGORITHMS)).split(",") if a.strip()]
    bad = [a for a in algorithms if a not in OPTIMIZERS]
    if bad or not algorithms:
        ap.error(f"--algorithms: unknown {', '.join(map(repr, bad)) or 'none given'}; choose from "
                 f"{', '.join(OPTIMIZERS)}")
    return plants, algorithms


if __name__ == "__main__":
    sys.exit(main())
