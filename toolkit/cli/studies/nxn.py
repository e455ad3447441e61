"""The n x n study: the paper's procedure on the larger catalogue plants (or plant files).

Every unit (plant, algorithm, run) runs the evolutionary algorithm with its own
seed, polishes its best gains with Ipopt and is written to
``<out>/<plant>/<algorithm>-<run>.json`` as soon as it finishes
(:func:`toolkit.run_study`: atomic files, resumable; ``--fresh`` recomputes).
Then the study's check phase (:mod:`toolkit.study.nxn_checks`: step accuracy and
closed-loop stability of the polished controllers, BLT reference; stored in
``<out>/checks.json``; and the step responses the figures draw, in ``<out>/responses.json``;
resumable) runs, and :mod:`toolkit.report.nxn` writes ``<report-dir>/nxn/`` (``macros.tex``, the
tables, the figures and ``summary.json``) from what the study stored; the report includes its
section (``report/nxn-section.tex``) when ``macros.tex`` exists.

Plants
------
``--plants`` takes catalogue keys (default ``OLMR,TY,A1``: Ogunnaike et al.'s
3x3, Tyreus's 3x3 and Alatiqi's 4x4 column) and/or TOML plant files
(:mod:`toolkit.plants.files`). A file's results are keyed by a safe name made
from its ``key`` (else its file name): letters, digits, ``-`` and ``_`` only.
A file that holds exactly a catalogue plant (same elements, horizon and time
unit, e.g. ``toolkit/plants/olmr.toml``) is run as that catalogue plant; a name
that collides with a catalogue name or with another plant of the study gets a
``-2``, ``-3``, ... suffix. A file must give a ``horizon`` (the error message
suggests the catalogue rule's value). Editing a file recomputes its units (the
records carry a digest of the plant).

Study steps (``STUDY_STEPS``)
-----------------------------
The default step of :func:`toolkit.default_step` is the largest 1-2-5 step
dividing every delay, capped at ``MAX_DEFAULT_STEPS`` = 20 000 steps over the
horizon: 0.05 min for OLMR (3200 steps). Uncapped, TY (the delays 0.59, 0.71,
0.42, ... min) and A1 (delays 1.01 min) would get 0.01 min (66 000 and 48 000
steps, whose generated C takes minutes to compile: the delay lines grow as
1/h); with the cap both default to 0.05 min (13 200 and 9600 steps; for TY no
1-2-5 step from 0.05 to 0.2 divides its 0.71 min delay). Even there one cost
evaluation takes over a millisecond and the VM polish is slow, so the study
samples TY and A1 at **0.1 min** (6600 and 4800 steps) and OLMR at its
default 0.05 min (the measured cost per evaluation and per unit at each step is in the
"Study run times" in docs/design.md). Off-grid delays make the sampled loop
first order in ``h`` (:mod:`toolkit.loop.sampling`), so the step is verified,
not assumed: for each plant's polished optimum the report lists
:func:`toolkit.analysis.step_accuracy.convergence_rows` (J at h, h/2, h/4 and the
Richardson limit) and the relative error at the study step, against the 0.1 % this
study aims at. ``--step`` overrides (``--step 0.05`` for every plant, or
``--step TY=0.05,A1=0.05``); other plants use their default step.

Examples::

    .venv/bin/python studies/nxn.py                       # full study: OLMR, TY, A1; 2 runs each
    .venv/bin/python studies/nxn.py --quick               # CI smoke run: 1 run, budget 300, results-nxn/_quick/
    .venv/bin/python studies/nxn.py --plants my3x3.toml --algorithms ca --runs 3
"""

from __future__ import annotations

import argparse
import datetime
import re
import sys
import time
from pathlib import Path

from . import ROOT

from toolkit.cli.args import (CLI_SPELLING, Parser, add_worker_flags, budget_int, check_loop, names, positive_float,
                              runs_int, study_executor)
from toolkit.study.console import clock, run_with_progress, worker_note
from toolkit.study.nxn_checks import STUDY_STEPS

DEFAULT_PLANTS = ("OLMR", "TY", "A1")
DEFAULT_RUNS = 2
QUICK_BUDGET = 300
QUICK_RUNS = 1
#: --quick caps Ipopt's iterations: the polish dominates a small study's time
QUICK_POLISH = {"max_iter": 12}
#: Above this many steps a plant without a study step gets a warning (suggesting --step).
SLOW_STEPS = 20000


class PlantSpec:
    """One plant of the study: result key, the file it comes from (None: catalogue), the Plant."""

    def __init__(self, key: str, source: str | None, plant):
        self.key, self.source, self.plant = key, source, plant

    def __repr__(self):
        return f"PlantSpec({self.key!r}, {self.source!r})"


def _plant_items(text: str) -> list[str]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise argparse.ArgumentTypeError("no plant given")
    return items


def _step(text: str, what: str) -> float:
    try:
        return positive_float(text)
    except argparse.ArgumentTypeError as e:
        raise argparse.ArgumentTypeError(f"{what}: {e}") from None


def _steps(text: str):
    """``H`` (every plant) or ``KEY=H,KEY=H`` (those plants)."""
    text = text.strip()
    if "=" not in text:
        return _step(text, "--step")
    out = {}
    for item in text.split(","):
        if not item.strip():
            continue
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise argparse.ArgumentTypeError(f"--step: expected KEY=STEP, got {item.strip()!r}")
        out[key.strip()] = _step(val.strip(), f"--step {key.strip()}")
    if not out:
        raise argparse.ArgumentTypeError("--step: no step given")
    return out


def parser() -> argparse.ArgumentParser:
    from toolkit import DEFAULT_BUDGET
    from toolkit import PAPER_ALGORITHMS as ALGORITHMS

    algs = {a: a for a in ALGORITHMS}
    ap = Parser(prog="nxn.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=runs_int, default=None,
                    help=f"independent runs per plant and algorithm (default {DEFAULT_RUNS}; "
                         f"{QUICK_RUNS} with --quick)")
    ap.add_argument("--budget", type=budget_int, default=None,
                    help=f"cost evaluations per EA run (default {DEFAULT_BUDGET}; {QUICK_BUDGET} with --quick)")
    ap.add_argument("--plants", type=_plant_items, default=list(DEFAULT_PLANTS),
                    help="comma-separated catalogue keys and/or TOML plant files (default OLMR,TY,A1)")
    ap.add_argument("--algorithms", type=lambda s: names(s, "algorithm", algs), default=list(ALGORITHMS),
                    help="comma-separated algorithms (default ga,es,ca)")
    add_worker_flags(ap)
    ap.add_argument("--step", type=_steps, default=None,
                    help="sample step: H for every plant, or KEY=H,... for some (default: "
                         + ", ".join(f"{k} {v:g}" for k, v in STUDY_STEPS.items()) + ", others their default step)")
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run for CI: budget {QUICK_BUDGET}, {QUICK_RUNS} run, Ipopt at most "
                         f"{QUICK_POLISH['max_iter']} iterations, out results-nxn/_quick/")
    ap.add_argument("--fresh", action="store_true", help="recompute units that are already finished")
    ap.add_argument("--out", type=Path, default=None,
                    help="results folder (default results-nxn/ at the repo root, results-nxn/_quick/ with --quick; "
                         "no plant key starts with '_')")
    ap.add_argument("--report-dir", type=Path, default=ROOT / "report" / "generated",
                    help="the report's generated folder; the section goes to <report-dir>/nxn/ "
                         "(default report/generated)")
    ap.add_argument("--stability", choices=("require", "settle", "ignore"), default="require",
                    help="require: only closed-loop stable gains (default); settle: only gains whose every "
                         "mode decays with a time constant of at most the horizon; ignore: the paper's plain cost")
    ap.add_argument("--no-report", action="store_true", help="run the study only")
    return ap


# ------------------------------------------------------------------ plants
def safe_name(text: str) -> str:
    """``text`` reduced to letters, digits, ``-`` and ``_`` (a folder, file and LaTeX-safe key)."""
    s = re.sub(r"[^A-Za-z0-9_-]+", "-", str(text)).strip("-_")
    return s or "plant"


def _same_model(a, b) -> bool:
    return a.elements == b.elements and a.horizon == b.horizon and a.time_unit == b.time_unit


def resolve_plants(items) -> list[PlantSpec]:
    """Catalogue keys and plant files -> :class:`PlantSpec` (raises PlantError / ValueError)."""
    from toolkit import PlantError, load_plant, plant_names
    from toolkit.plants.nxn import study_horizon
    from toolkit.plants.registry import catalogue_key

    taken = {k.lower() for k in plant_names()}
    for key in plant_names():
        taken.update(a.lower() for a in load_plant(key).aliases)
    out: list[PlantSpec] = []
    used: set[str] = set()
    for item in items:
        key = catalogue_key(item)
        if key is not None:
            spec = PlantSpec(key, None, load_plant(key))
        else:
            path = Path(item)
            plant = load_plant(item)  # PlantError: an unknown name, or the file, key and problem
            cat = catalogue_key(plant.key) if plant.key else None
            if cat is not None and _same_model(plant, load_plant(cat)):
                spec = PlantSpec(cat, None, load_plant(cat))
            else:
                if plant.horizon is None:
                    try:
                        hint = f"; e.g. horizon = {study_horizon(plant):g} (the catalogue's rule, " \
                               f"toolkit.plants.nxn.study_horizon)"
                    except Exception:
                        hint = ""
                    raise PlantError(f"plant file {item!r}: no 'horizon' (the study horizon T){hint}")
                base = safe_name(plant.key or path.stem)
                name, k = base, 1
                while name.lower() in taken or name.lower() in used:
                    k += 1
                    name = f"{base}-{k}"
                spec = PlantSpec(name, str(path.resolve()), plant)
        n, m = spec.plant.shape
        if n != m:
            raise PlantError(f"plant {item!r} is {n}x{m}; decentralized PID tuning needs a square plant")
        if spec.key.lower() in used:
            continue  # the same plant twice
        used.add(spec.key.lower())
        out.append(spec)
    return out


def study_steps(specs, override=None) -> dict[str, float]:
    """Step per plant: ``--step`` (a float, or a dict by key/item), else STUDY_STEPS, else the default step."""
    from toolkit import default_step
    steps = {}
    for s in specs:
        if isinstance(override, float):
            h = override
        else:
            h = None
            for k, v in (override or {}).items():
                if k.lower() == s.key.lower() or (s.source and Path(k).resolve() == Path(s.source)):
                    h = v
            if h is None:
                h = STUDY_STEPS.get(s.key) if s.source is None else None
            if h is None:
                h = default_step(s.plant)
        steps[s.key] = float(h)
    return steps


# ------------------------------------------------------------------ CLI
def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    from toolkit import DEFAULT_BUDGET, PlantError, run_study
    from toolkit.study import Runner, versions, write_study_meta
    from toolkit.study.runner import ONE_BLAS_THREAD
    from toolkit.study.nxn_checks import describe, run_checks

    try:
        specs = resolve_plants(args.plants)
    except (PlantError, ValueError) as e:
        ap.error(str(e))
    if isinstance(args.step, dict):
        known = {s.key.lower() for s in specs}
        files = {Path(s.source) for s in specs if s.source}
        bad = [k for k in args.step if k.lower() not in known and Path(k).resolve() not in files]
        if bad:
            ap.error(f"--step names {', '.join(repr(b) for b in bad)}, not a plant of this study "
                     f"({', '.join(s.key for s in specs)})")
    steps = study_steps(specs, args.step)
    for s in specs:
        # the workers would build the loop: a step or plant beyond the limits is refused here, in one line
        error, notices = check_loop(s.plant, steps[s.key], s.plant.horizon,
                                    spelling=dict(CLI_SPELLING, horizon="the plant file's horizon"))
        if error:
            ap.error(f"{s.key}: {error}")
        for text in notices:
            print(f"  note: {s.key}: {text}", file=sys.stderr, flush=True)
    plants = [s.key for s in specs]
    sources = {s.key: s.source for s in specs if s.source}
    runs = args.runs or (QUICK_RUNS if args.quick else DEFAULT_RUNS)
    budget = args.budget or (QUICK_BUDGET if args.quick else DEFAULT_BUDGET)
    out = args.out or (ROOT / "results-nxn" / "_quick" if args.quick else ROOT / "results-nxn")
    polish_options = QUICK_POLISH if args.quick else {}
    # one runner for both phases (the checks' dense linear algebra: one BLAS thread per worker)
    with study_executor(args, ap) as (executor, jobs), Runner(executor, jobs, env=ONE_BLAS_THREAD) as runner:
        total = len(plants) * len(args.algorithms) * runs
        print(f"n x n study: plants {','.join(plants)}, algorithms {','.join(args.algorithms)}, {runs} runs, "
              f"budget {budget}, seed {args.seed}, {min(jobs, total)} jobs; results in {out}", flush=True)
        from toolkit import verification
        for s in specs:
            N = round(s.plant.horizon / steps[s.key])
            src = f" from {s.source}" if s.source else ""
            data = "" if s.source or verification(s.key).verified else ", UNVERIFIED plant data"
            print(f"  {s.key}{src}: {s.plant.shape[0]}x{s.plant.shape[1]}, horizon {s.plant.horizon:g} "
                  f"{s.plant.time_unit}, step {steps[s.key]:g} ({N} steps){data}", flush=True)
            if N > SLOW_STEPS:
                print(f"  note: {s.key} has {N} steps at step {steps[s.key]:g}; each evaluation will be slow "
                      f"(--step {s.key}=H with a larger H, then check the report's accuracy table)", flush=True)
        rc, wall, state = run_with_progress(total, lambda progress: run_study(
            out, plants, args.algorithms, runs=runs, budget=budget, seed0=args.seed, runner=runner,
            fresh=args.fresh, progress=progress, step=steps, polish_options=polish_options,
            sources=sources, stability=args.stability))
        if rc:
            return rc

        meta_path = out / "study.json"
        meta = {"study": "nxn", "plants": plants, "sources": sources, "steps": steps,
                "algorithms": args.algorithms, "runs": runs, "budget": budget, "seed0": args.seed,
                "polish_options": polish_options, "stability": args.stability, "jobs": min(jobs, total), "quick": bool(args.quick),
                "wall_time": wall, "computed_units": state["computed"], "units": total,
                "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "argv": sys.argv[1:] if argv is None else list(argv), "versions": versions()}
        meta = write_study_meta(meta_path, meta, ("plants", "steps", "algorithms", "runs", "budget", "seed0",
                                                  "polish_options", "stability"), state["computed"])

        def check_line(p):
            if p.skipped:
                return None
            return (f"check {p.unit.key[1]}: {describe(p.unit.spec, p.record)} ({p.record['seconds']:.1f} s); "
                    f"elapsed {clock(p.elapsed)}" + worker_note(p))

        checks = {}
        rc, _, _ = run_with_progress(None, lambda progress: checks.update(run_checks(
            out, meta, fresh=args.fresh, progress=progress, runner=runner)), line=check_line, what="checks")
        if rc:
            return rc
        print(f"checks: {checks['computed']} computed, the others from {out / 'checks.json'} and "
              f"{out / 'responses.json'} "
              f"({checks['seconds']:.1f} s)", flush=True)

        if not args.no_report:
            from toolkit.report.nxn import generate
            t1 = time.perf_counter()
            summary = generate(out, args.report_dir, meta=meta)
            print(f"report: {len(summary['files'])} files in {Path(args.report_dir) / 'nxn'} "
                  f"({time.perf_counter() - t1:.1f} s)", flush=True)
        return 0
