"""``python -m toolkit``: plants, cost, convergence, fidelity, bench, tune, analyze and baseline commands,
and ``study NAME [args]`` (the studies of :mod:`toolkit.cli.studies`, each parsing its own arguments).

A user of the public API like any other: it imports the names of :mod:`toolkit` (and the paper's
numbers, :mod:`toolkit.plants.paper`, and the benchmark, :mod:`toolkit.bench`).

Every user error (unknown plant, bad gains, bad horizon or step, malformed plant
file) ends with one line on stderr naming the problem and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

import numpy as np

from .. import OPTIMIZERS, PlantError, convergence_rows
from ..analysis.robust_validation import VALIDATION_PERTURB, VALIDATION_SAMPLES  # defaults of --robust
from .args import (budget_int, count_int, first_line, float_list, fraction, one_line_warnings, perturb_kinds,
                   plant_arg, positive_float, seed_int, spelled)

__all__ = ["main"]


class UsageError(Exception):
    """A one-line user error."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def _problem(args, **kw):
    from .. import Problem
    if args.weights is not None:
        kw["weights"] = args.weights
    return Problem(args.plant, step=args.step, horizon=args.horizon, backend=args.backend,
                   setpoints=args.setpoints, **kw)


def _emit(args, payload: dict, text: str):
    print(json.dumps(payload, indent=2) if args.json else text)


# ---------------------------------------------------------------------- commands
def cmd_plants(args):
    from .. import catalogue, verification
    from ..plants.registry import CHECKS
    rows = []
    for key, pl in catalogue().items():
        rows.append({"key": key, "name": pl.name, "shape": list(pl.shape), "horizon": pl.horizon,
                     "time_unit": pl.time_unit, "reference": pl.reference,
                     **verification(key).as_dict()})
    text = [f"{'plant':6} {'size':5} {'horizon':>12}  {'name':42} data"]
    for r in rows:
        data = (f"verified ({', '.join(r['checks'])})" if r["verified"] else f"UNVERIFIED: {r['note']}")
        text.append(f"{r['key']:6} {'x'.join(map(str, r['shape'])):5} {r['horizon']:>8g} {r['time_unit']:3}  "
                    f"{r['name']:42} {data}")
    text += ["checks:"] + [f"  {name}: {what}" for name, what in CHECKS.items()]
    _emit(args, {"plants": rows, "checks": CHECKS}, "\n".join(text))


def cmd_cost(args):
    p = _problem(args)
    g = p.check_gains(args.gains)
    J = p.cost(g)
    itse, isco = p.terms(g)
    payload = {"plant": p.plant.key or p.plant.name, "J": J, "itse": itse.tolist(),
               "isco": isco.tolist(), "horizon": p.horizon, "step": p.step, "gains": g.tolist(),
               "time_unit": p.plant.time_unit, "backend": p.how}
    lines = [f"{p.plant.name}: J = {J:.10g}  (horizon {p.horizon:g} {p.plant.time_unit}, "
             f"step {p.step:g}, {p.how})"]
    for i in range(p.n):
        lines.append(f"  loop {i + 1}: ITSE = {itse[i]:.10g}  ISCO = {isco[i]:.10g}")
    _emit(args, payload, "\n".join(lines))


def cmd_convergence(args):
    from .. import PAPER_PLANTS, load_plant
    from ..plants.paper import GAINS
    plants = [args.plant] if args.plant else [load_plant(k) for k in PAPER_PLANTS]
    rows = []
    for plant in plants:
        if args.gains:
            g = np.asarray(args.gains)
        else:
            if plant.key not in GAINS:
                raise UsageError(f"convergence: no paper gains for {plant.key or plant.name!r}; pass --gains")
            g = np.asarray(GAINS[plant.key]["ca"])
        rows.append(convergence_rows(plant, g, args.step, args.horizon))
    text = [f"{'plant':6} {'h':>8} {'J(h)':>16} {'J(h/2)':>16} {'J(h/4)':>16} {'order':>6} "
            f"{'J limit':>16} {'err(h)':>10}"]
    for r in rows:
        text.append(f"{r['plant']:6} {r['step']:8g} {r['J'][0]:16.10g} {r['J'][1]:16.10g} {r['J'][2]:16.10g} "
                    f"{r['order']:6.2f} {r['J_limit']:16.10g} {100 * r['rel_error_at_step']:+9.5f}%")
    _emit(args, {"rows": rows}, "\n".join(text))


def fidelity_rows(step=None):
    """The paper's Table I/II gains evaluated by our cost against its Table III means."""
    from .. import Problem
    from ..plants.paper import GAINS, TABLE3
    rows = []
    for key, algos in GAINS.items():
        p = Problem(key, step=step)
        for algo, g in algos.items():
            J = p.cost(g)
            mean = TABLE3[key][algo][0]
            rows.append({"plant": key, "algorithm": algo, "J": J, "paper_mean": mean,
                         "rel_diff": J / mean - 1})
    return rows


def cmd_fidelity(args):
    rows = fidelity_rows(args.step)
    text = [f"{'plant':5} {'alg':4} {'J (ours)':>14} {'Table III mean':>15} {'diff':>8}"]
    text += [f"{r['plant']:5} {r['algorithm']:4} {r['J']:14.8g} {r['paper_mean']:15.8g} "
             f"{100 * r['rel_diff']:+7.3f}%" for r in rows]
    worst = max(abs(r["rel_diff"]) for r in rows)
    text.append(f"largest |difference|: {100 * worst:.3f}% (bar: 1.5%)")
    _emit(args, {"rows": rows, "max_abs_rel_diff": worst}, "\n".join(text))


def cmd_bench(args):
    chosen = [f"--{k}" for k in ("ipopt", "robust", "breakdown") if getattr(args, k)]
    if len(chosen) > 1:
        raise UsageError(f"{' and '.join(chosen)} are separate benchmarks: give one")
    if args.breakdown:
        from ..bench.breakdown import format_breakdown, run_breakdown
        rows = run_breakdown(args.parser, args)
        _emit(args, {"rows": rows}, format_breakdown(rows))
        return
    if args.ipopt:
        from ..bench.ipopt_solvers import format_ipopt_bench, run_ipopt_bench
        libraries = {"hsllib": args.hsllib} if args.hsllib else {}
        res = run_ipopt_bench(plants=args.plants.split(",") if args.plants else None,
                              budget=2000 if args.quick else None, repeats=1 if args.quick else 3, **libraries)
        _emit(args, res, format_ipopt_bench(res))
        return
    if args.hsllib:
        raise UsageError("--hsllib goes with --ipopt")
    if args.robust:
        from ..bench.robust import format_robust_bench, run_robust_bench
        res = run_robust_bench(plants=args.plants.split(",") if args.plants else None, quick=args.quick)
        _emit(args, res, format_robust_bench(res))
        return
    from ..bench.speed import run_bench, format_bench
    res = run_bench(plants=args.plants.split(",") if args.plants else None, quick=args.quick,
                    scaling=not args.no_scaling)
    _emit(args, res, format_bench(res))


def cmd_tune(args):
    import argparse

    from .. import tune
    from .args import polish_options, refine_options, robust_requested, stability_mode
    try:
        options = polish_options(args)
        robust = robust_requested(args)
        refine = refine_options(args)
    except argparse.ArgumentTypeError as e:
        raise UsageError(f"tune: {e}") from None
    if options and not args.polish:
        raise UsageError("--linear-solver and --ipopt set the polish: add --polish")
    if not robust:
        for flag, given in (("--aggregate", args.aggregate is not None), ("--from-nominal", args.from_nominal)):
            if given:
                raise UsageError(f"tune: {flag} needs --robust R (or --models FILE,...)")
    if robust:
        p = _robust_problem(args)
        print(f"note: tuning over {p.K} models ({len(p.models.excluded)} left out as not stabilizable)",
              file=sys.stderr, flush=True)
    else:
        p = _problem(args)
    x0 = "nominal" if args.from_nominal else args.x0
    res = tune(p, args.algorithm, seed=args.seed, budget=args.budget, polish=args.polish,
               stability=stability_mode(args), polish_options=options, x0=x0, refine=refine)
    payload = tune_payload(p, res)
    _emit(args, payload, format_tune(payload))


def _robust_problem(args):
    """The :class:`toolkit.RobustProblem` of ``tune --robust`` / ``--models FILE,...``."""
    from .. import RobustProblem
    from .args import guard_model_set, model_set
    kw = {} if args.weights is None else {"weights": args.weights}
    return RobustProblem(model_set(args, args.plant), step=args.step, horizon=args.horizon, backend=args.backend,
                         setpoints=args.setpoints, aggregate=args.aggregate or "max",
                         guard_models=guard_model_set(args, args.plant), **kw)


def tune_payload(problem, res) -> dict:
    """The JSON of ``tune``: a :class:`TuneResult` in the command's flat keys (for a RobustProblem
    also ``models``, ``excluded``, ``worst_model``, ``worst_J``, ...; its ``J`` keys are the aggregate)."""
    from ..plants.paper import TABLE3
    pol = res.polish
    out = {"plant": problem.plant.key or problem.plant.name, "algorithm": res.method, "seed": res.seed,
           "budget": res.budget, "gains": res.x_ea.tolist(), "J": res.fun_ea, "nfev": res.nfev,
           "message": res.message, "step": problem.step, "horizon": problem.horizon,
           "ea_time": res.wall_time["ea"], "stability": res.stability,
           "polished_gains": res.x.tolist(), "J_polished": res.fun,
           "status": "not polished" if pol is None else pol.status,
           "iterations": 0 if pol is None else int(pol.nit),
           "stable": res.stable, "settled": res.settled, "wall_time": res.wall_time["total"]}
    if pol is not None:
        out["polish_message"] = pol.message
        out["ipopt_version"], out["linear_solver"] = pol.get("ipopt_version"), pol.get("linear_solver")
    if res.get("x0") is not None:
        out["x0"], out["J_x0"] = res.x0.tolist(), res.fun_x0
    if res.get("models") is not None:
        rr = res.get("refine")
        final = problem if rr is None else rr.problem
        out.update(models=res.models, excluded=res.excluded, worst_model=res.worst_model,
                   worst_model_label=res.worst_model_label, worst_J=res.worst_J, aggregate=res.aggregate,
                   J_nominal=res.fun_nominal, model_J=res.model_J.tolist(), model_set=final.models.describe())
        if problem.guard_models is not None:
            out["guard_model_set"] = problem.guard_models.describe()
        if rr is not None:
            out["refine"] = refine_payload(rr)
        if pol is not None and pol.get("active") is not None:
            out["active_models"] = pol.active
        if res.nominal is not None:
            out["nominal_gains"], out["nominal_J"] = res.nominal.x.tolist(), res.nominal.fun
        return out  # the paper's means are of the nominal plant: no comparison
    if out["plant"] in TABLE3 and res.method in TABLE3[out["plant"]]:  # the paper ran GA, ES and CA only
        out["paper_mean"] = TABLE3[out["plant"]][res.method][0]
        out["paper_ca_mean"] = TABLE3[out["plant"]]["ca"][0]
    return out


def refine_payload(rr) -> dict:
    """The JSON of a :class:`toolkit.RefineResult`: its rounds, added models, seeds and verdicts."""
    return {"rounds": rr.rounds, "retunes": sum(1 for e in rr.rounds if "J_set" in e),
            "added": rr.added, "seeds": rr.seeds, "converged": bool(rr.converged),
            "stable_on_all": bool(rr.stable_on_all), "J_set": float(rr.fun), "message": rr.message,
            "wall_time": float(rr.wall_time)}


def format_tune(r: dict) -> str:
    def fmt(g):
        return ", ".join(f"{v:.6g}" for v in g)

    robust = "models" in r
    J = f"{r['aggregate']} J over the models" if robust else "J"
    lines = [f"{r['plant']} {r['algorithm'].upper()} (seed {r['seed']}, budget {r['budget']}): "
             f"{J} = {r['J']:.8g} after {r['nfev']} evaluations"]
    if robust:
        ms = r["model_set"]
        sizes = "/".join(dict.fromkeys(f"{100 * v:g}%" for v in ms["sizes"].values()))
        how = "given" if ms["kind"] == "list" else (
            f"{ms['kind']} of +-{sizes} on {','.join(ms['sizes'])}"
            + ("" if ms["seed"] is None else f", seed {ms['seed']}"))
        lines.append(f"  models: {r['models']} ({how}; the nominal included, {r['excluded']} left out as not "
                     "stabilizable)")
        if "guard_model_set" in r:
            gs = r["guard_model_set"]
            lines.append(f"  stable also on: {gs['size'] - 1} {gs['kind']} models of the box (not in the cost; "
                         f"{gs['excluded']} left out as not stabilizable)")
    if "nominal_J" in r:
        lines.append(f"  started from the nominal tuning: J = {r['nominal_J']:.8g} at {fmt(r['nominal_gains'])}"
                     f"; there {J} = {r['J_x0']:.8g}")
    elif "x0" in r:
        lines.append(f"  started from:   {fmt(r['x0'])} ({J} = {r['J_x0']:.8g})")
    lines.append(f"  gains:          {fmt(r['gains'])}")
    if r["status"] != "not polished":
        lines += [f"  polished gains: {fmt(r['polished_gains'])}",
                  f"  polished {J} = {r['J_polished']:.8g}  (Ipopt {r.get('ipopt_version')} with "
                  f"{r.get('linear_solver')}: {r['status']}, {r['iterations']} iterations"
                  + (f"; active models {', '.join(map(str, r['active_models']))}" if "active_models" in r else "")
                  + ")"]
    if "refine" in r:
        for e in r["refine"]["rounds"]:
            found = (f"search worst J {e['search_worst_J']:.8g} over {e['search_evaluated']} models (seed "
                     f"{e['search_seed']}), {e['unstable']} unstable, against the set's {e['set_worst_J']:.8g}")
            added = "; ".join(f"model {a['index']} ({a['label']}): J = {a['J']:.8g}"
                              + ("" if a["stable"] else ", unstable") for a in e["added"])
            lines.append(f"  refine round {e['round'] + 1}: {found}" + (f"; added {added}" if added else "")
                         + (f"; retuned: {J} = {e['J_set']:.8g} over {e['set_size'] + len(e['added'])} models, "
                            f"nominal J = {e['J_nominal']:.8g}" if "J_set" in e else ""))
        lines.append(f"  refine: {r['refine']['message']}")
    if robust:
        lines += [f"  nominal J = {r['J_nominal']:.8g}; worst model {r['worst_model']} ({r['worst_model_label']}): "
                  f"J = {r['worst_J']:.8g}"]
    if "paper_mean" in r:
        other = f", CA {r['paper_ca_mean']:.8g}" if r["algorithm"] != "ca" else ""
        lines.append(f"  paper Table III mean: {r['algorithm'].upper()} {r['paper_mean']:.8g}{other}; ours {100 * (r['J'] / r['paper_mean'] - 1):+.3f}% (EA), "
                     f"{100 * (r['J_polished'] / r['paper_ca_mean'] - 1):+.3f}% (final vs CA mean)")
    if "stable" in r:
        settle = "" if not r["stable"] else (", settles within the horizon" if r.get("settled")
                                              else ", slowest mode slower than the horizon")
        lines.append(f"  closed loop{' on every model' if robust else ''}: {'stable' if r['stable'] else 'UNSTABLE'}{settle}"
                     + (" (stability not required: plain cost)" if r.get("stability") == "ignore" else ""))
    lines.append(f"  wall time {r['wall_time']:.2f} s")
    return "\n".join(lines)


def cmd_analyze(args):
    import inspect

    from .. import analyze, worst_case_cost
    n = args.plant.shape[0]
    most = inspect.signature(worst_case_cost).parameters["max_corners"].default
    robust = args.robust is not None
    if robust and args.all_corners:
        raise UsageError("analyze: --all-corners and --robust exclude each other (--robust validates on "
                         "--samples held-out models instead of the corners)")
    if not robust and (args.perturb is not None or args.seed is not None):
        raise UsageError(f"analyze: {'--perturb' if args.perturb is not None else '--seed'} needs --robust")
    samples = args.samples if args.samples is not None else (VALIDATION_SAMPLES if robust else 32)
    if args.all_corners and 2 ** (2 * n * n) > most:
        raise UsageError(f"analyze: --all-corners of a {n}x{n} plant is {2 ** (2 * n * n)} corners (limit {most}); "
                         f"use --samples N instead")
    if samples > most:
        raise UsageError(f"analyze: --samples {samples} is above the limit {most}")
    p = _problem(args)
    mode = None if robust else ("corners" if args.all_corners else "sample")
    r = analyze(p, args.gains, mode, samples)
    lines = [f"{p.plant.name}: J = {r['J']:.8g}; closed loop {'STABLE' if r['stable'] else 'UNSTABLE'} "
             f"(sampled spectral radius {r['spectral_radius']:.6f}, Nyquist "
             f"{'stable' if r['nyquist_stable'] else 'unstable'}{'' if r['agree'] else ', DISAGREE'})",
             f"  Luyben L_cm = {r['Lcm_db']:.3f} dB at {r['Lcm_w']:.4g} rad/{p.plant.time_unit}"]
    for i, m in enumerate(r["margins"]):
        lines.append(f"  loop {i + 1} (others closed): GM = {m.get('gain_margin_db', float('nan')):.3f} dB, "
                     f"PM = {m.get('phase_margin_deg', float('nan')):.2f} deg")
    if robust:
        from ..analysis.robust_validation import validate_robust
        v = validate_robust(p, r["gains"], args.robust, args.perturb or VALIDATION_PERTURB, n=samples,
                            seed=1 if args.seed is None else args.seed)
        r = dict(r, validation=v)
        sizes = "/".join(f"+-{100 * s:g} %" for s in v["sizes"].values())
        worst = v["worst_model"]
        lines.append(f"  held-out models: {v['drawn']} drawn (Latin hypercube, seed {v['seed']}) with every "
                     f"{' and '.join(v['perturb'])} off by up to {sizes}; {v['excluded']} not stabilizable "
                     f"(left out), {v['unstable']} of {v['evaluated']} unstable")
        lines.append(f"  over the stable ones: worst J = {v['worst_J']:.6g}, median J = {v['median_J']:.6g}"
                     + (f"; worst model {worst['index']} ({worst['label']})" if worst else ""))
        lines.append(f"  {v['wall_time']:.1f} s ({1000 * v['seconds_per_model']:.0f} ms per model: a fold of the "
                     f"one-step map and a Nyquist verdict, no compilation)")
    else:
        lines.append(f"  worst J with every plant gain and delay off by +-20 % ({r['worst_case_corners']} "
                     f"{'corners' if r['worst_case_mode'] == 'corners' else 'sampled corners'}, "
                     f"{r['worst_case_unstable']} unstable): {r['J_worst_stable_20pct']:.6g} over the stable "
                     f"ones, {r['J_worst_20pct']:.6g} over all")
    _emit(args, r, "\n".join(lines))


def _catalogue_data(plant) -> dict:
    """``verified`` (and ``published``, a fingerprint's figures of the method) of a catalogue plant;
    empty for any other plant, a file's included unless it equals its catalogue entry (its data
    are the file's, checked by nobody)."""
    from .. import verification
    from ..plants.published import FINGERPRINTS
    from ..plants.registry import load_plant, plant_digest, plant_names
    key = plant.key
    if key not in plant_names() or plant_digest(plant) != plant_digest(load_plant(key)):
        return {}
    v = verification(key)
    out = {"verified": v.verified, "checks": list(v.checks)}
    if not v.verified:
        out["note"] = v.note
    if key in FINGERPRINTS:
        out["published"] = {m: FINGERPRINTS[key][m] for m in ("zn", "blt")}
        out["published_source"] = FINGERPRINTS[key]["source"]
        out["published_cite"] = FINGERPRINTS[key]["cite"]
    return out


def cmd_baseline(args):
    from .. import blt, load_plant, ziegler_nichols
    plant = load_plant(args.plant)
    data = _catalogue_data(plant)
    r = ziegler_nichols(plant) if args.method == "zn" else blt(plant)
    out = {"plant": plant.key or plant.name, "method": args.method,
           "Kc": np.asarray(r["Kc"]).tolist(), "tauI": np.asarray(r["tauI"]).tolist(),
           "gains": np.asarray(r["gains"]).tolist()}
    if args.method == "blt":
        out.update(F=float(r["F"]), Lcm_db=float(r["Lcm_db"]), stable=bool(r["stable"]))
    else:
        out.update(Ku=np.asarray(r["Ku"]).tolist(), Pu=np.asarray(r["Pu"]).tolist())
    lines = [f"{plant.name} {args.method.upper()} PI" + (f" (F = {out['F']:.4f}, L_cm = {out['Lcm_db']:.3f} dB)"
                                                           if args.method == "blt" else "")]
    for i, (kc, ti) in enumerate(zip(out["Kc"], out["tauI"])):
        lines.append(f"  loop {i + 1}: Kc = {kc:.5g}, tauI = {ti:.5g} {plant.time_unit}")
    lines.append("  gains: " + ",".join(f"{v:.6g}" for v in out["gains"]))
    if "published" in data:
        pub = data["published"][args.method]
        lines.append(f"  published, {data['published_cite']}: "
                     + (f"F = {pub['F']}, " if "F" in pub else "")
                     + f"Kc = {', '.join(pub['Kc'])}; tauI = {', '.join(pub['tauI'])} {plant.time_unit}")
    if data and not data["verified"]:
        lines.append(f"  UNVERIFIED plant data: {data['note']}")
    out.update(data)
    _emit(args, out, "\n".join(lines))


# ---------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from .args import add_polish_flags, add_refine_flags, add_robust_flags, add_stability_flags
    ap = _Parser(prog="python -m toolkit",
                 description="Multiloop PID tuning for delayed multivariable plants.")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(p, gains=True, gains_required=True):
        p.add_argument("--plant", required=True, type=plant_arg,
                       help="catalogue name/alias (WB, VL, WW, OR, ...) or TOML file")
        if gains:
            p.add_argument("--gains", required=gains_required, type=float_list,
                           help="Kp1,Ki1,Kd1,Kp2,... (3 per loop, comma-separated)")
        p.add_argument("--horizon", type=positive_float, help="cost horizon T (plant time unit)")
        p.add_argument("--step", type=positive_float, help="sample step h (plant time unit)")
        p.add_argument("--weights", type=float_list, help="w1,w2 of J (default 1,1)")
        p.add_argument("--setpoints", type=float_list, help="set-point step per loop (default all 1)")
        p.add_argument("--backend", choices=["auto", "compiled", "vm"], default="auto",
                       help="auto: compile to C (cached), else CasADi's VM; vm: never compile")
        p.add_argument("--json", action="store_true", help="print a JSON object")

    from .studies import STUDIES
    sub.add_parser("study", help=f"run a study: NAME [args], NAME one of {', '.join(STUDIES)} "
                                 "(python -m toolkit study NAME --help)", add_help=False)

    p = sub.add_parser("plants", help="the catalogue: every plant and whether its data are verified")
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=cmd_plants)

    p = sub.add_parser("cost", help="J and per-loop ITSE/ISCO of given gains")
    common(p)
    p.set_defaults(func=cmd_cost)

    p = sub.add_parser("convergence", help="J at h, h/2, h/4 and the extrapolated limit")
    p.add_argument("--plant", type=plant_arg, help="one plant (default: the paper's four)")
    p.add_argument("--gains", type=float_list, help="gains (default: the paper's CA gains)")
    p.add_argument("--horizon", type=positive_float)
    p.add_argument("--step", type=positive_float)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_convergence)

    p = sub.add_parser("fidelity", help="the paper's gains against its Table III")
    p.add_argument("--step", type=positive_float)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fidelity)

    p = sub.add_parser("bench", help="evaluations per second against NumPy and plain C loops")
    p.add_argument("--plants", help="comma-separated plants (default: the paper's four)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--no-scaling", action="store_true", help="skip the plant-size and step-count sweep")
    p.add_argument("--ipopt", action="store_true",
                   help="instead: the Ipopt polish with each linear solver that loads, from one CA start per plant")
    p.add_argument("--hsllib", metavar="PATH", help="with --ipopt: HSL's library (for ma27, ma57, ...)")
    p.add_argument("--breakdown", action="store_true",
                   help="instead: where one tuning unit's time goes (EA cost, stability guard by step, polish, "
                        "checks), per plant (--plants, default all) and algorithm (--algorithms, default ga,es)")
    p.add_argument("--algorithms", default=None, help="with --breakdown: comma-separated (default ga,es)")
    p.add_argument("--budget", type=budget_int, default=None, help="with --breakdown: evaluations per EA run")
    p.add_argument("--robust", action="store_true",
                   help="instead: one compiled cost over 16 models of each plant against 16 nominal evaluations")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench, parser=p)

    p = sub.add_parser("analyze", help="stability verdict and robustness figures of given gains")
    common(p)
    p.add_argument("--all-corners", action="store_true",
                   help="worst case over all 2^(2 n^2) corners (default: 32 sampled corners, seed 0)")
    p.add_argument("--samples", type=count_int, default=None,
                   help=f"sampled corners for the worst case (default 32); with --robust, held-out models "
                        f"(default {VALIDATION_SAMPLES})")
    p.add_argument("--robust", type=fraction, metavar="R",
                   help="validate on held-out models instead: a Latin-hypercube sample of the box where every "
                        "perturbed plant parameter is off by up to +-R (e.g. 0.2)")
    p.add_argument("--perturb", type=perturb_kinds, metavar="KINDS",
                   help="with --robust: what is perturbed, comma-separated gain,delay,lag (default gain,delay)")
    p.add_argument("--seed", type=seed_int, default=None,
                   help="with --robust: seed of the held-out sample (default 1; use one the tuning did not)")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("baseline", help="classical PI settings: Ziegler-Nichols or Luyben's BLT")
    p.add_argument("--plant", required=True, type=plant_arg)
    p.add_argument("--method", required=True, choices=["zn", "blt"])
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_baseline)

    p = sub.add_parser("tune", help="tune with an EA, optionally polish with Ipopt")
    common(p, gains=False)
    p.add_argument("--algorithm", required=True, choices=list(OPTIMIZERS))
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument("--budget", type=budget_int, help="cost evaluations (default: the shared EA budget)")
    p.add_argument("--polish", action="store_true", help="polish the EA's best with Ipopt")
    add_polish_flags(p)
    add_stability_flags(p)
    add_robust_flags(p)
    p.add_argument("--aggregate", choices=["max", "mean"],
                   help="with --robust: minimize the worst (max, default) or the mean J over the models")
    add_refine_flags(p)
    start = p.add_mutually_exclusive_group()
    start.add_argument("--x0", type=float_list, metavar="GAINS",
                       help="start the optimizer from these gains (Kp1,Ki1,Kd1,...)")
    start.add_argument("--from-nominal", action="store_true",
                       help="with --robust: tune the nominal plant first (same algorithm, seed, budget, polish) "
                            "and start from its result")
    p.set_defaults(func=cmd_tune)
    return ap


def _join_negative_values(argv):
    # "--gains -0.2,0.1" would read as an option: glue values that look like (negative) numbers.
    # Only those: "bench --robust --plants X" keeps its flag ("--robust" is also tune's R).
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if a in ("--gains", "--horizon", "--step", "--seed", "--budget", "--weights", "--setpoints", "--samples",
                 "--x0", "--robust", "--model-seed") and nxt is not None and _NEGATIVE.match(nxt):
            out.append(f"{a}={nxt}")
            i += 2
        else:
            out.append(a)
            i += 1
    return out


#: A value that argparse would take for an option: a minus sign, then a digit, a point or "inf"/"nan".
_NEGATIVE = re.compile(r"-(\d|\.|inf|nan)", re.IGNORECASE)


def main(argv=None) -> int:
    """Run one command; a user error is one line on stderr and exit status 2.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0, 2 (a user error) or 130 (interrupted).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["study"]:  # each study parses its own arguments
        from .studies import main as study_main
        with one_line_warnings():
            return study_main(argv[1:])
    try:
        with one_line_warnings():
            args = build_parser().parse_args(_join_negative_values(argv))
            args.func(args)
    except UsageError as exc:
        print(f"error: {first_line(exc)}", file=sys.stderr)
        return 2
    except (ValueError, PlantError, OSError) as exc:
        print(f"error: {spelled(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0
