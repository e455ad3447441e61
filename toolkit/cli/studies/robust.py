"""The robust study: a nominal and a robust controller per plant, validated on held-out models.

For every plant, (a) the nominal optimum (the best polished stable run of the paper or
n x n study's records at the same step, else a fresh CA tune with the Ipopt polish),
(b) a robust controller (worst case over the nominal plant and 16 models of a Latin-hypercube
sample of the +-20 % box of every gain and delay, ``--tuning-sample corners``: random corners;
CMA-ES from the nominal optimum on the cost guarded by stability on every model and on 16 random
corners of the box outside the cost (``--guard-models``), the polish,
then the set refined from the controller's own worst models in up to ``--refine-rounds`` rounds:
a search sample of the box seeded from the tuning seed, its worst and unstable models added, a
retune from the current controller; where no controller is stable on every stabilizable tuning
model, the largest of +-10 % and +-5 % where one is: the record says which; at each size the guard
first asks every closed-loop mode of every tuning model to decay within the horizon, then
stability alone; ``--stable-only`` asks stability alone) and (c) both validated on the same 200
held-out Latin-hypercube models of that box (a seed the tuning and its searches did not use):
unstable count, worst and median J, L_cm and margins, and the robust controller's step responses
over the sample as a band. See :mod:`toolkit.study.robust_study`; records in
``<out>/<plant>/*.json`` (resumable, ``--fresh`` recomputes); the report section
(``toolkit.report.robust``) goes to ``<report-dir>/robust/``.

Examples::

    .venv/bin/python studies/robust.py                    # WB, VL, WW, OR, OLMR (results-robust/)
    .venv/bin/python studies/robust.py --plants WB,OLMR,TY,A1
    .venv/bin/python studies/robust.py --quick            # CI smoke run: WB, small budgets (results-robust-quick/)
    .venv/bin/python studies/robust.py --report-only      # the report section from the store there is
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

from . import ROOT

from toolkit.cli.args import (Parser, add_worker_flags, budget_int, count_int, names, rounds_int,
                              study_executor)
from toolkit.study.console import clock, run_with_progress, worker_note
# the n x n plants at the n x n study's steps; the paper's plants: their default step
from toolkit.study.nxn_checks import STUDY_STEPS

DEFAULT_PLANTS = ("WB", "VL", "WW", "OR", "OLMR")
QUICK = {"plants": ["WB"], "budget": 2000, "robust_budget": 300, "tuning_models": 4, "validation_models": 20,
         "band_models": 4, "polish_options": {"max_iter": 12},
         "refine": {"rounds": 1, "n_search": 8, "add": 2, "budget": 100, "sigma0": 0.1}}


def _guard_spec(text: str):
    """``--guard-models``: ``none``, or as ``tune --guard-models`` (``corners``, ``corners:N``, ``lhs:N``)."""
    from toolkit.cli.args import guard_models_spec
    if text.strip() == "none":
        return "none"
    return guard_models_spec(text)


def parser() -> argparse.ArgumentParser:
    from toolkit import DEFAULT_BUDGET, plant_names
    from toolkit.study.robust_study import BAND_MODELS, ROBUST_BUDGET, TUNING_MODELS, VALIDATION_MODELS
    keys = {k.lower(): k for k in plant_names()}
    ap = Parser(prog="robust.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--plants", type=lambda s: names(s, "plant", keys), default=None,
                    help=f"comma-separated catalogue keys (default {','.join(DEFAULT_PLANTS)}; WB with --quick)")
    ap.add_argument("--budget", type=budget_int, default=None,
                    help=f"evaluations of a fresh nominal tune (default {DEFAULT_BUDGET}; {QUICK['budget']} with --quick)")
    ap.add_argument("--robust-budget", type=budget_int, default=None,
                    help=f"CMA-ES evaluations of the robust tuning (default {ROBUST_BUDGET}; "
                         f"{QUICK['robust_budget']} with --quick)")
    ap.add_argument("--tuning-models", type=count_int, default=None,
                    help=f"models of the initial tuning set besides the nominal plant (default {TUNING_MODELS}; "
                         f"{QUICK['tuning_models']} with --quick)")
    ap.add_argument("--validation-models", type=count_int, default=None,
                    help=f"held-out models (default {VALIDATION_MODELS}; {QUICK['validation_models']} with --quick)")
    ap.add_argument("--band-models", type=count_int, default=None,
                    help=f"validation models of the step-response band (default {BAND_MODELS}; "
                         f"{QUICK['band_models']} with --quick)")
    add_worker_flags(ap, seed_help="root seed (seed0) of every unit's seeds (default 0)")
    ap.add_argument("--nominal-results", type=Path, action="append", default=None,
                    help="tuning-study folder whose best polished stable run is the nominal optimum (repeatable; "
                         "default results/ and results-nxn/ where present; with --quick none: a fresh tune)")
    ap.add_argument("--tuning-sample", choices=["lhs", "corners"], default=None,
                    help="how the initial tuning set draws its models from the box (default lhs, as the "
                         "validation; corners: random corners)")
    ap.add_argument("--guard-models", type=_guard_spec, default=None, metavar="SPEC",
                    help="models of the box whose stability the robust tuning also requires, outside its cost: "
                         "corners:N, lhs:N or none (default corners:16; corners:N of the tuning models with "
                         "--quick)")
    ap.add_argument("--refine-rounds", type=rounds_int, default=None, metavar="N",
                    help="most retunes of the tuning set's refinement from the controller's worst models "
                         "(default 3, 1 with --quick; 0: no refinement)")
    ap.add_argument("--stable-only", action="store_true",
                    help="the robust guard asks only stability on every tuning model (default: first every "
                         "closed-loop mode of every tuning model decaying within the horizon, then stability)")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run for CI: WB, small budgets and samples, out results-robust-quick/")
    ap.add_argument("--fresh", action="store_true", help="recompute units that are already finished")
    ap.add_argument("--out", type=Path, default=None,
                    help="results folder (default results-robust/, results-robust-quick/ with --quick)")
    ap.add_argument("--report-dir", type=Path, default=ROOT / "report" / "generated",
                    help="the report's generated folder; the section goes to <report-dir>/robust/ "
                         "(default report/generated)")
    ap.add_argument("--no-report", action="store_true", help="run the study only")
    ap.add_argument("--markdown", action="store_true",
                    help="print the Markdown table (docs/robust.md) of the store there is (as --report-only finds it, "
                         "or --out), computing nothing")
    ap.add_argument("--report-only", action="store_true",
                    help="write the report section from the store there is (results-robust/ if it holds a "
                         "finished study, else results-robust-quick/), computing nothing")
    return ap


def _report(out: Path, report_dir: Path) -> int:
    from toolkit.report.robust import generate
    t0 = time.perf_counter()
    summary = generate(out, Path(report_dir) / "robust")
    if summary is None:
        print(f"robust report: no finished robust study in {out}; section left out", flush=True)
        return 0
    print(f"robust report: {len(summary['files'])} files in {Path(report_dir) / 'robust'} from {out} "
          f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return 0


def _store() -> Path:
    """The store the report reads: results-robust/ if it holds a finished study, else results-robust-quick/."""
    full, quick = ROOT / "results-robust", ROOT / "results-robust-quick"
    return full if (full / "robust.json").is_file() else quick


def _markdown(out: Path) -> int:
    import json

    from toolkit.report.robust import markdown_table, summarize
    from toolkit.study.robust_study import load_robust_records
    meta = Path(out) / "robust.json"
    if not meta.is_file():
        print(f"error: no finished robust study in {out}", file=sys.stderr)
        return 2
    print(markdown_table(summarize(load_robust_records(out), json.loads(meta.read_text()))))
    return 0


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if args.markdown:
        return _markdown(args.out or _store())
    if args.report_only:
        if args.out is not None:
            return _report(args.out, args.report_dir)
        return _report(_store(), args.report_dir)
    from toolkit import DEFAULT_BUDGET, default_step, load_plant
    from toolkit.study import Runner, versions, write_study_meta
    from toolkit.study.robust_study import (BAND_MODELS, GUARD_MODELS, PERTURB, REFINE, ROBUST_BUDGET, SIZES,
                                            TUNING_MODELS, TUNING_SAMPLE, VALIDATION_MODELS, run_robust_study,
                                            study_seeds)
    q = args.quick
    plants = args.plants or (QUICK["plants"] if q else list(DEFAULT_PLANTS))
    for p in plants:
        n, m = load_plant(p).shape
        if n != m:
            ap.error(f"plant {p!r} is {n}x{m}; decentralized PID tuning needs a square plant")
    pick = lambda v, key, full: v if v is not None else (QUICK[key] if q else full)  # noqa: E731
    budget = pick(args.budget, "budget", DEFAULT_BUDGET)
    robust_budget = pick(args.robust_budget, "robust_budget", ROBUST_BUDGET)
    tuning_models = pick(args.tuning_models, "tuning_models", TUNING_MODELS)
    validation_models = pick(args.validation_models, "validation_models", VALIDATION_MODELS)
    band_models = pick(args.band_models, "band_models", BAND_MODELS)
    polish_options = QUICK["polish_options"] if q else {}
    tuning_sample = args.tuning_sample or TUNING_SAMPLE
    refine = dict(QUICK["refine"] if q else REFINE)
    if args.refine_rounds is not None:
        refine["rounds"] = args.refine_rounds
    refine = refine if refine["rounds"] else None
    if args.guard_models is None:
        guard_models = dict(GUARD_MODELS, n=tuning_models) if q else dict(GUARD_MODELS)
    elif args.guard_models == "none":
        guard_models = None
    else:
        guard_models = {"sample": args.guard_models[0], "n": args.guard_models[1]}
    steps = {p: float(STUDY_STEPS.get(p, default_step(load_plant(p)))) for p in plants}
    if args.nominal_results is not None:
        nominal_results = [str(d) for d in args.nominal_results]
    else:
        nominal_results = [] if q else [str(ROOT / "results"), str(ROOT / "results-nxn")]
    out = args.out or ROOT / ("results-robust-quick" if q else "results-robust")
    with study_executor(args, ap) as (executor, jobs), Runner(executor, jobs=jobs) as runner:
        how = "random corners" if tuning_sample == "corners" else "Latin-hypercube models"
        ref = "no refinement" if refine is None else (
            f"refined in up to {refine['rounds']} rounds of {refine['n_search']} search models "
            f"(+{refine['add']} each, retune budget {refine['budget']})")
        guard = "" if guard_models is None else (
            f", stable also on {guard_models['n'] or 'all'} "
            f"{'corners' if guard_models['sample'] == 'corners' else 'Latin-hypercube models'} outside the cost")
        print(f"robust study: plants {','.join(plants)}, sizes {'/'.join(f'+-{100 * s:g} %' for s in SIZES)} "
              f"on {','.join(PERTURB)}, {tuning_models} tuning {how} + the nominal plant{guard}, {ref}, "
              f"{validation_models} held-out models, CMA-ES budget {robust_budget}, seed {args.seed}, "
              f"{jobs} jobs; results in {out}", flush=True)
        for p in plants:
            s = study_seeds(args.seed, p)
            print(f"  {p}: step {steps[p]:g}; seeds tuning set {s['tuning']}, validation {s['validation']}",
                  flush=True)

        def line(p):
            if p.skipped:
                return None
            rec, (plant, unit) = p.record, p.unit.key
            if unit == "nominal":
                what = f"J = {rec['J']:.8g} ({'stable' if rec['stable'] else 'UNSTABLE'}); {rec['source']}"
            elif unit == "robust":
                tried = ", ".join(f"+-{100 * a['size']:g} % {a['guard']}: worst J {a['J_set']:.6g}"
                                  + (f" (refined: {len(a['refine']['added'])} models added in "
                                     f"{len(a['refine']['rounds'])} searches)" if a.get("refine") else "")
                                  + f"{'' if a['stable_on_all'] else ' (not stable on every model)'}"
                                  for a in rec["attempts"])
                kept = "no size" if rec["size"] is None else f"+-{100 * rec['size']:g} % {rec['guard']} kept"
                what = f"{tried}; {kept}; nominal J {rec['J_nominal']:.6g}"
            else:
                v = rec["validation"]
                what = (f"{v['unstable']} of {v['evaluated']} unstable ({v['excluded']} not stabilizable), "
                        f"worst J {v['worst_J']:.6g}, median J {v['median_J']:.6g}")
            return f"[{p.done}/{p.total}] {plant} {unit}: {what} ({rec['wall_time']:.1f} s); " \
                   f"elapsed {clock(p.elapsed)}" + worker_note(p)

        def study(progress):
            run_robust_study(out, plants, steps, seed0=args.seed, nominal_results=nominal_results,
                             budget=budget, robust_budget=robust_budget, tuning_models=tuning_models,
                             validation_models=validation_models, band_models=band_models,
                             polish_options=polish_options, settle=not args.stable_only,
                             tuning_sample=tuning_sample, guard_models=guard_models, refine=refine,
                             fresh=args.fresh, progress=progress, runner=runner)

        rc, wall, state = run_with_progress(None, study, line=line)
        if rc:
            return rc
        meta = {"study": "robust", "plants": plants, "steps": steps, "seed0": args.seed, "sizes": list(SIZES),
                "perturb": list(PERTURB), "budget": budget, "robust_budget": robust_budget,
                "tuning_models": tuning_models, "validation_models": validation_models, "band_models": band_models,
                "polish_options": polish_options, "settle": not args.stable_only,
                "tuning_sample": tuning_sample, "guard_models": guard_models, "refine": refine,
                "nominal_results": nominal_results, "quick": bool(q),
                "seeds": {p: study_seeds(args.seed, p) for p in plants}, "jobs": jobs, "wall_time": wall,
                "computed_units": state["computed"],
                "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "argv": sys.argv[1:] if argv is None else list(argv), "versions": versions()}
        write_study_meta(out / "robust.json", meta, ("plants", "steps", "seed0", "sizes", "perturb", "budget",
                                                     "robust_budget", "tuning_models", "validation_models",
                                                     "band_models", "polish_options", "settle", "tuning_sample",
                                                     "guard_models", "refine"), state["computed"])
        if not args.no_report:
            return _report(out, args.report_dir)
        return 0
