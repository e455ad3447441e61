"""Reproduce the paper's study: every plant x algorithm x run, then the report's tables and figures.

Each unit (plant, algorithm, run) runs the evolutionary algorithm with its own
seed, polishes its best gains with Ipopt and is written to
``<out>/<plant>/<algorithm>-<run>.json`` as soon as it finishes
(:func:`toolkit.run_study`). Then the robustness phase analyzes every controller the
report tabulates (:mod:`toolkit.study.tabulated`, stored in
``<out>/report-robustness.json``), and the report-inputs phase computes the paper's gain
sets by our cost, the RGAs (``<out>/report-inputs.json``) and the step responses the
figures draw (``<out>/responses.json``; :mod:`toolkit.study.paper_inputs`), and the engineering
phase the cost's steady-state part, time-domain metrics, interaction, load-disturbance and
frequency responses of the paper's gains, our optimum, BLT and ZN (``<out>/report-engineering.json``;
:mod:`toolkit.study.engineering`). Running the
command again resumes every phase: what is finished is not recomputed (``--fresh`` does).
Then ``toolkit.report.paper`` writes the tables, figures and ``numbers.tex`` into
``--report-dir``; it only reads the study.

Examples::

    .venv/bin/python studies/reproduce.py                 # the full study (5 runs, all plants)
    .venv/bin/python studies/reproduce.py --quick         # CI smoke run: 2 runs, budget 2000
    .venv/bin/python studies/reproduce.py --plants WB,OR --algorithms ca --runs 3
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

from . import ROOT

from toolkit.cli.args import (Parser, add_polish_flags, add_stability_flags, add_worker_flags, budget_int, names,
                              polish_options, runs_int, stability_mode, study_executor)
from toolkit.study.console import clock, phase_line, run_with_progress, worker_note

QUICK_BUDGET = 2000
QUICK_RUNS = 2
#: --quick caps Ipopt's iterations: the polish dominates a small study's time
QUICK_POLISH = {"max_iter": 12}


def parser() -> argparse.ArgumentParser:
    from toolkit import DEFAULT_BUDGET, PAPER_PLANTS, plant_names
    from toolkit import PAPER_ALGORITHMS as ALGORITHMS

    plant_keys = {k.lower(): k for k in plant_names()}
    algs = {a: a for a in ALGORITHMS}
    ap = Parser(prog="reproduce.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=runs_int, default=None,
                    help=f"independent runs per plant and algorithm (default 5; {QUICK_RUNS} with --quick)")
    ap.add_argument("--budget", type=budget_int, default=None,
                    help=f"cost evaluations per EA run (default {DEFAULT_BUDGET}; {QUICK_BUDGET} with --quick)")
    ap.add_argument("--plants", type=lambda s: names(s, "plant", plant_keys), default=list(PAPER_PLANTS),
                    help="comma-separated plant keys (default WB,VL,WW,OR)")
    ap.add_argument("--algorithms", type=lambda s: names(s, "algorithm", algs), default=list(ALGORITHMS),
                    help="comma-separated algorithms (default ga,es,ca)")
    add_worker_flags(ap)
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run for CI: budget {QUICK_BUDGET}, {QUICK_RUNS} runs, Ipopt at most "
                         f"{QUICK_POLISH['max_iter']} iterations, out results-quick/")
    ap.add_argument("--fresh", action="store_true", help="recompute units that are already finished")
    ap.add_argument("--out", type=Path, default=None,
                    help="results folder (default results/ at the repo root, results-quick/ with --quick)")
    ap.add_argument("--report-dir", type=Path, default=ROOT / "report" / "generated",
                    help="where the generated tables, figures and numbers.tex go (default report/generated)")
    add_stability_flags(ap)
    add_polish_flags(ap)
    ap.add_argument("--no-report", action="store_true", help="run the study only")
    return ap


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    from toolkit import DEFAULT_BUDGET, load_plant
    for p in args.plants:
        if load_plant(p).shape != (2, 2):
            ap.error(f"plant {p!r} is not 2x2; the study and its report (Tables I-II) are for 2x2 plants")
    runs = args.runs or (QUICK_RUNS if args.quick else 5)
    budget = args.budget or (QUICK_BUDGET if args.quick else DEFAULT_BUDGET)
    out = args.out or ROOT / ("results-quick" if args.quick else "results")
    from toolkit.optimize.ipopt_polish import check_polish_options
    try:  # a bad Ipopt option or linear solver fails here, before any unit
        polish = check_polish_options({**(QUICK_POLISH if args.quick else {}), **polish_options(args)})
    except (ValueError, argparse.ArgumentTypeError) as e:
        ap.error(str(e))
    from toolkit.study.runner import ONE_BLAS_THREAD, Runner
    with study_executor(args, ap) as (executor, jobs):
        # one runner for every phase: its pool starts once, and its workers keep their
        # compiled problems and kernels from one phase to the next
        with Runner(executor, jobs, env=ONE_BLAS_THREAD) as runner:
            return _run(args, argv, runs, budget, out, polish, runner, jobs)


def _run(args, argv, runs, budget, out, polish, runner, jobs) -> int:
    from toolkit import run_study
    from toolkit.study import versions, write_study_meta
    from toolkit.study.paper_inputs import run_paper_inputs
    from toolkit.study.tabulated import ROB_CORNERS, ROB_CORNERS_QUICK, run_robustness
    stability = stability_mode(args)
    total = len(args.plants) * len(args.algorithms) * runs
    print(f"study: plants {','.join(args.plants)}, algorithms {','.join(args.algorithms)}, {runs} runs, "
          f"budget {budget}, seed {args.seed}, stability {stability}, {min(jobs, total)} jobs; results in {out}",
          flush=True)
    rc, wall, state = run_with_progress(total, lambda progress: run_study(
        out, args.plants, args.algorithms, runs=runs, budget=budget, seed0=args.seed, fresh=args.fresh,
        progress=progress, polish_options=polish, stability=stability, runner=runner))
    if rc:
        return rc
    corners = ROB_CORNERS_QUICK if args.quick else ROB_CORNERS
    rob = {}

    def robustness_line(p):
        if p.skipped:
            return None
        return (f"[robustness {p.done}/{p.total}] {p.unit.key[1]}: {'stable' if p.record['stable'] else 'UNSTABLE'}, "
                f"worst J {p.record['J_worst_stable_20pct']:.6g} over the stable corners "
                f"({p.record['worst_case_unstable']} unstable; {p.record['seconds']:.1f} s); elapsed {clock(p.elapsed)}"
                + worker_note(p))

    rc, _, _ = run_with_progress(None, lambda progress: rob.update(run_robustness(
        out, corners=corners, fresh=args.fresh, progress=progress, runner=runner)),
        line=robustness_line, what="robustness analyses")
    if rc:
        return rc

    rc, _, _ = run_with_progress(None, lambda progress: run_paper_inputs(
        out, fresh=args.fresh, progress=progress, runner=runner), line=phase_line("report inputs"),
        what="report inputs")
    if rc:
        return rc

    from toolkit.study.engineering import run_engineering
    rc, _, _ = run_with_progress(None, lambda progress: run_engineering(
        out, fresh=args.fresh, progress=progress, runner=runner), line=phase_line("engineering"),
        what="engineering figures")
    if rc:
        return rc

    meta_path = out / "study.json"
    meta = {"plants": args.plants, "algorithms": args.algorithms, "runs": runs, "budget": budget,
            "seed0": args.seed, "polish_options": polish, "stability": stability,
            "jobs": min(jobs, total), "quick": bool(args.quick),
            "wall_time": wall, "computed_units": state["computed"], "units": total,
            "robustness": dict(rob, corners=corners),
            "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "argv": sys.argv[1:] if argv is None else list(argv), "versions": versions()}
    meta = write_study_meta(meta_path, meta, ("plants", "algorithms", "runs", "budget", "seed0",
                                              "polish_options", "stability"), state["computed"] + rob["computed"],
                            timing=("wall_time", "jobs", "computed_units", "finished_at", "robustness"))

    if not args.no_report:
        from toolkit.report.paper import generate
        t1 = time.perf_counter()
        summary = generate(out, args.report_dir, meta=meta, executor=runner.workers())
        print(f"report: {len(summary['files'])} files in {args.report_dir} "
              f"({time.perf_counter() - t1:.1f} s)", flush=True)
    return 0
