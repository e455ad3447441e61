"""Analysis beyond the paper: 30-run statistics of five optimizers, then stability and robustness.

The paper claims that "all algorithms lead to stable controllers" and that "CA
was the most effective", from five runs and a finite-horizon cost. This study
checks both, in two resumable parts, and writes the report section
``<report-dir>/analysis/`` (``toolkit.report.analysis``; the text is ``report/analysis-section.tex``).
Both parts run on the one study runner (:mod:`toolkit.study.analysis_study`).

(a) Statistics. For every plant, GA, ES, CA (the package's EAs), DE
    (``toolkit.de``) and CMA-ES (``toolkit.cmaes``) are
    run ``--runs`` times (default 30) at the same budget of cost evaluations
    (``DEFAULT_BUDGET``). One unit = (plant, algorithm, run): the optimizer's
    final J (no polish), its gains, its convergence history and the Nyquist
    verdict of its gains, written atomically to
    ``<out>/<plant>/<algorithm>-<run>.json``. The seed of a unit is
    ``toolkit.study.unit_seed(seed0, plant, algorithm, run)``.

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
    same sample for every method of a plant) or, with ``--corners all``, every
    corner. Stored in ``<out>/robustness/<plant>-<method>.json``, recomputed only
    when the gains or the settings change.

(c) Report inputs (:mod:`toolkit.study.analysis_inputs`): the Nyquist verdicts of the
    paper's gain sets, the best Nyquist-stable J of the paper study's runs and the corners
    that flip the sign of det G(0), in ``<out>/report-inputs.json``.

Running the command again resumes every part (``--fresh`` recomputes).

Measured wall and CPU times of the default and quick runs are in docs/design.md, "Study run times".

Examples::

    .venv/bin/python studies/analysis.py                  # full: 30 runs, 4 plants, 64 corners
    .venv/bin/python studies/analysis.py --quick          # CI smoke run: 3 runs, budget 300, 4 corners
    .venv/bin/python studies/analysis.py --plants WB --corners all
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

from . import ROOT

from toolkit.cli.args import (Parser, add_worker_flags, budget_int, count_int, names, runs_int, seed_int,
                              study_executor)
from toolkit.study.console import clock, phase_line, run_with_progress, worker_note
from toolkit.study.analysis_study import ALGORITHMS, REL

QUICK_RUNS = 3
QUICK_BUDGET = 300
QUICK_CORNERS = 4
#: --quick caps Ipopt's iterations (used only when there is no paper study to take the polish from)
QUICK_POLISH = {"max_iter": 12}
DEFAULT_RUNS = 30
DEFAULT_CORNERS = 64


def _corners(text: str):
    if text.strip().lower() == "all":
        return "all"
    return count_int(text)


# ====================================================================== main
def parser() -> argparse.ArgumentParser:
    from toolkit import DEFAULT_BUDGET, PAPER_PLANTS, plant_names
    plant_keys = {k.lower(): k for k in plant_names()}
    algs = {a: a for a in ALGORITHMS}
    ap = Parser(prog="analysis.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=runs_int, default=None,
                    help=f"runs per plant and algorithm (default {DEFAULT_RUNS}; {QUICK_RUNS} with --quick)")
    ap.add_argument("--budget", type=budget_int, default=None,
                    help=f"cost evaluations per run (default {DEFAULT_BUDGET}; {QUICK_BUDGET} with --quick)")
    ap.add_argument("--plants", type=lambda s: names(s, "plant", plant_keys), default=list(PAPER_PLANTS),
                    help="comma-separated plant keys (default WB,VL,WW,OR)")
    ap.add_argument("--algorithms", type=lambda s: names(s, "algorithm", algs), default=list(ALGORITHMS),
                    help="comma-separated optimizers of the statistics study (default ga,es,ca,de,cmaes)")
    add_worker_flags(ap)
    ap.add_argument("--corners", type=_corners, default=None,
                    help=f"worst case: number of sampled +-20%% corners, or 'all' for all of them "
                         f"(default {DEFAULT_CORNERS}; {QUICK_CORNERS} with --quick)")
    ap.add_argument("--corner-seed", type=seed_int, default=0, help="seed of the corner sample (default 0)")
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
    from toolkit import DEFAULT_BUDGET, load_plant
    from toolkit.study import Runner, versions, write_study_meta
    from toolkit.study.analysis_inputs import run_analysis_inputs
    from toolkit.study.analysis_study import method_specs, run_robustness, run_statistics
    for p in args.plants:
        if load_plant(p).shape != (2, 2):
            ap.error(f"plant {p!r} is not 2x2; the analysis is of the paper's 2x2 plants")
    runs = args.runs or (QUICK_RUNS if args.quick else DEFAULT_RUNS)
    budget = args.budget or (QUICK_BUDGET if args.quick else DEFAULT_BUDGET)
    corners = args.corners or (QUICK_CORNERS if args.quick else DEFAULT_CORNERS)
    out = args.out or ROOT / ("results-analysis-quick" if args.quick else "results-analysis")
    # one runner for the three phases: its pool starts once
    with study_executor(args, ap) as (executor, jobs), Runner(executor, jobs=jobs) as runner:
        polish_options = QUICK_POLISH if args.quick else {}
        n_stat = len(args.plants) * len(args.algorithms) * runs
        print(f"analysis: plants {','.join(args.plants)}, algorithms {','.join(args.algorithms)}, {runs} runs, "
              f"budget {budget}, seed {args.seed}, worst case {corners if corners == 'all' else f'{corners} sampled'} "
              f"corners (seed {args.corner_seed}), {jobs} jobs; results in {out}", flush=True)
        counts = {"statistics": [0, 0], "robustness": [0, 0]}
        times, n_rob = {}, [0]

        def line(p):
            part = p.phase  # "statistics" or "robustness"
            counts[part][1 if p.skipped else 0] += 1
            width = len(str(p.total))
            spec, rec = p.unit.spec, p.record
            name = spec.get("algorithm") or spec.get("method")
            run = f" run {spec['run']}" if "run" in spec else ""
            if p.skipped:
                what = "already done"
            elif part == "statistics":
                what = f"J = {rec['J']:.10g}" + ("" if rec.get("nyquist_stable") is not False else " (UNSTABLE)")
            else:
                what = (f"J = {rec['J']:.8g}, {'stable' if rec['stable'] else 'UNSTABLE'}, L_cm {rec['Lcm_db']:.2f} dB, "
                        f"worst J {rec['worst_J']:.6g} ({rec['worst_case_unstable']}/{rec['worst_case_corners']} "
                        f"unstable corners)")
            return (f"[{part} {p.done:{width}d}/{p.total}] {spec['plant']} {name}{run}: {what}; "
                    f"elapsed {clock(p.elapsed)}" + worker_note(p))

        def study(progress):
            t0 = time.perf_counter()
            stat_records = run_statistics(out, args.plants, args.algorithms, runs=runs, budget=budget,
                                          seed0=args.seed, fresh=args.fresh, progress=progress, runner=runner)
            times["statistics"] = time.perf_counter() - t0
            specs = method_specs(out, args.plants, stat_records, args.paper_results, corners, args.corner_seed,
                                 polish_options=polish_options)
            n_rob[0] = len(specs)
            t1 = time.perf_counter()
            run_robustness(specs, fresh=args.fresh, progress=progress, runner=runner)
            times["robustness"] = time.perf_counter() - t1

        rc, wall, _ = run_with_progress(None, study, line=line)
        if rc:
            return rc

        rc, _, _ = run_with_progress(None, lambda progress: run_analysis_inputs(
            out, args.paper_results, REL, fresh=args.fresh, progress=progress, runner=runner),
            line=phase_line("report inputs"), what="report inputs")
        if rc:
            return rc
        t_stat, t_rob = times["statistics"], times["robustness"]
        computed = counts["statistics"][0] + counts["robustness"][0]
        print(f"statistics: {counts['statistics'][0]} computed, {counts['statistics'][1]} already finished "
              f"({t_stat:.1f} s); robustness: {counts['robustness'][0]} computed, {counts['robustness'][1]} cached "
              f"({t_rob:.1f} s)", flush=True)

        meta_path = out / "analysis.json"
        meta = {"plants": args.plants, "algorithms": args.algorithms, "runs": runs, "budget": budget,
                "seed0": args.seed, "corners": corners, "corner_seed": args.corner_seed, "rel": REL,
                "polish_options": polish_options, "jobs": jobs, "quick": bool(args.quick),
                "paper_results": str(args.paper_results), "wall_time": wall, "wall_time_statistics": t_stat,
                "wall_time_robustness": t_rob, "computed_units": computed,
                "statistics_computed": counts["statistics"][0], "robustness_computed": counts["robustness"][0],
                "statistics_units": n_stat, "robustness_units": n_rob[0],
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
