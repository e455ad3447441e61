"""The robust study (``studies/robust.py``): a nominal and a robust controller per plant, both validated
on held-out models.

Three phases on the one study runner (:mod:`toolkit.study.runner`), each unit stored as
``<out>/<plant>/<unit>.json`` (non-finite floats as strings) and recomputed only when
its identity (:func:`unit_key`) changes:

(a) ``nominal``: the nominal optimum, the best polished stable run of a tuning study's
    records at the same step where there are some (``nominal_results``), else a fresh
    :func:`toolkit.tune` (CA, the default budget, Ipopt polish, stability required).
(b) ``robust``: for each relative size of :data:`SIZES` in turn (+-20 %, then +-10 %, then
    +-5 %) on :data:`PERTURB` (every gain and delay): a tuning set of the nominal plant and
    ``tuning_models`` models of the box (:meth:`toolkit.ModelSet.box`, seed ``seeds["tuning"]``;
    :data:`TUNING_SAMPLE`: a Latin-hypercube sample, as the validation draws, or random corners),
    :class:`toolkit.RobustProblem` (worst case ``max_k J_k``), CMA-ES on its stability-guarded cost
    (:class:`toolkit.StableCost` on the set) started from the nominal optimum, then the Ipopt polish of
    the set (on n x n plants with :data:`NXN_POLISH`), then the refinement of the set from the
    controller's own worst models (:func:`toolkit.refine_robust` with :data:`REFINE`: search samples of
    the box seeded from the tuning seed, their worst and unstable models added, a retune from the
    current controller). The first size whose controller is stable on every stabilizable model of its
    (refined) tuning set is kept; at each size the guard first asks every closed-loop mode of every
    model to decay within the horizon (``settle``, the default :data:`SETTLE`) and, where no controller
    meets that, stability on every model. The record lists every size and guard tried (``attempts``,
    each with its refinement) and which was kept (``size``, None if none, and ``guard``), and
    ``seeds``: every seed a tuning set or search sample was drawn with.
(c) ``validation-nominal`` and ``validation-robust``: both controllers on the same fresh
    Latin-hypercube sample of ``validation_models`` models of the kept size's box (seed
    ``seeds["validation"]``, which never equals the tuning seed or a search seed:
    :func:`toolkit.validate_robust` refuses them), with :func:`toolkit.analyze` (J, stability,
    L_cm, margins; no corner worst case), the nominal plant's settle verdict
    (``toolkit.is_stable(problem, x, 1/T)``) and, for the robust controller, the step
    responses of ``band_models`` validation models as a band (per output: the nominal
    response and the pointwise min and max over those models).

Seeds are :func:`toolkit.study.unit_seed` of the study's ``seed0`` and the plant
(:func:`study_seeds`); every record carries them, the study's settings and
:func:`toolkit.study.versions`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from .runner import FileStore, Phase, cached_problem, run_phase
from .store import decode, encode
from .tuning_study import load_results, unit_seed, versions

__all__ = ["SCHEMA", "SIZES", "PERTURB", "SETTLE", "TUNING_MODELS", "VALIDATION_MODELS", "BAND_MODELS",
           "ROBUST_BUDGET", "SIGMA0", "TUNING_SAMPLE", "GUARD_MODELS", "REFINE", "NXN_POLISH", "study_seeds", "nominal_unit", "robust_unit", "validation_unit",
           "unit_key", "unit_file", "run_robust_study", "load_robust_records"]

#: Layout version of this study's files.
SCHEMA = 1
#: Relative sizes tried in turn: the first at which a controller is stable on every tuning model is kept.
SIZES = (0.2, 0.1, 0.05)
#: What the boxes perturb.
PERTURB = ("gain", "delay")
#: Whether the robust tuning first asks every closed-loop mode of every tuning model to decay within the
#: horizon (``decay = 1/T``), then stability alone: a mode that barely decays on a tuning model marks a
#: controller near the stability boundary of the models around it, which the held-out sample then finds.
SETTLE = True
#: Models of the initial tuning set drawn from the box (besides the nominal plant).
TUNING_MODELS = 16
#: Held-out models of the validation sample.
VALIDATION_MODELS = 200
#: Validation models whose step responses make the robust controller's band.
BAND_MODELS = 20
#: CMA-ES evaluations of the robust tuning (each costs one evaluation per model of the set).
ROBUST_BUDGET = 3000
#: CMA-ES initial step size around the nominal optimum (box units).
SIGMA0 = 0.3
#: How the initial tuning set draws from the box: a Latin-hypercube sample, as the validation does
#: (docs/robust.md, "Validation and the robust study": the worst case over random corners is not the worst case
#: over the box's interior, which the validation samples).
TUNING_SAMPLE = "lhs"
#: Models of the box whose stability the robust tuning also requires, outside its cost
#: (:class:`toolkit.RobustProblem`'s ``guard_models``): ``sample`` and ``n`` of :meth:`toolkit.ModelSet.box`,
#: drawn with the tuning seed. Stability is lost first at the box's corners, while the worst case over
#: corners is not the worst case over the interior the validation samples (docs/robust.md, "Validation and the
#: robust study"): the cost takes the Latin-hypercube set, the guard its corners as well.
GUARD_MODELS = {"sample": "corners", "n": 16}
#: The refinement of the tuning set (:func:`toolkit.refine_robust`): at most ``rounds`` retunes, each
#: after a Latin-hypercube search sample of ``n_search`` models (seeded from the tuning seed) added its
#: ``add`` worst models; a retune is CMA-ES of ``budget`` evaluations with step ``sigma0`` from the
#: current controller, then the polish. A search as large as the validation sample: with 64 search models
#: OR's refinement converged while the held-out sample still held a model (near ``det G(0) = 0``) where the
#: robust controller's J exceeded the nominal optimum's worst.
REFINE = {"rounds": 3, "n_search": 200, "add": 4, "budget": 600, "sigma0": 0.1}
#: The robust polish of an n x n plant (n >= 3): the limited-memory Hessian, at most 60 iterations and
#: 300 s of Ipopt (its ``max_wall_time``): the exact Hessian of OLMR's epigraph took over 15 minutes.
NXN_POLISH = {"hessian": "limited-memory", "max_iter": 60, "max_wall_time": 300.0}
#: Most points of a stored step response (the band is drawn from them).
BAND_POINTS = 400

_STORE = FileStore(nonfinite="string")
_KEYS = ("nominal", "robust", "validation-nominal", "validation-robust")


# ====================================================================== seeds and files
def study_seeds(seed0: int, plant: str) -> dict:
    """The seeds of one plant's units.

    Parameters
    ----------
    seed0 : int
        The study's root seed.
    plant : str
        The plant's key.

    Returns
    -------
    dict
        ``nominal`` (the fresh tune's optimizer), ``robust`` (CMA-ES), ``tuning`` (the
        tuning set's draw) and ``validation`` (the held-out sample), from
        :func:`toolkit.study.unit_seed`; ``validation`` differs from ``tuning`` (it is
        moved on by one in the unlikely case they coincide).
    """
    s = {k: unit_seed(seed0, plant, f"robust-{k}", 0) for k in ("nominal", "robust", "tuning", "validation")}
    if s["validation"] == s["tuning"]:
        s["validation"] = (s["validation"] + 1) % 2 ** 63
    return s


def unit_file(out_dir, plant: str, unit: str) -> Path:
    """``<out_dir>/<plant>/<unit>.json``.

    Parameters
    ----------
    out_dir : path
    plant : str
    unit : {"nominal", "robust", "validation-nominal", "validation-robust"}

    Returns
    -------
    Path
    """
    return Path(out_dir) / plant / f"{unit}.json"


def unit_key(spec: dict) -> dict:
    """What a stored record must match to be reused: the spec without its folder and ``source``
    (a description: the same gains from another folder are the same unit).

    Parameters
    ----------
    spec : dict
        A unit's spec.

    Returns
    -------
    dict
        JSON-normal (as a stored record holds it).
    """
    key = {k: v for k, v in spec.items() if k not in ("out_dir", "source")}
    return decode(json.loads(json.dumps(encode(key, "string"))))


def _finished(rec, spec) -> bool:
    if rec is None or rec.get("schema") != SCHEMA or rec.get("unit") != spec["unit"]:
        return False
    return json.dumps(rec.get("key"), sort_keys=True) == json.dumps(unit_key(spec), sort_keys=True)


def _problem(spec, threads):
    return cached_problem(spec["plant"], step=spec["step"], workers=threads)


def _record(spec, t0, **fields) -> dict:
    return {"schema": SCHEMA, "unit": spec["unit"], "key": unit_key(spec), "plant": spec["plant"],
            "step": float(spec["step"]), **fields, "wall_time": time.perf_counter() - t0, "versions": versions()}


# ====================================================================== (a) nominal
def nominal_unit(spec: dict, threads: int = 1) -> dict:
    """The nominal optimum of one plant (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``unit="nominal", plant, step, gains`` (from a study's records, with ``source``) or
        None (a fresh tune with ``seed``, ``budget``, ``polish_options``).
    threads : int
        CasADi threads.

    Returns
    -------
    dict
        ``gains, J, stable, settled, source``, the seeds and settings.
    """
    from ..stability import is_stable
    from ..optimize.tuning import tune
    t0 = time.perf_counter()
    problem = _problem(spec, threads)
    if spec["gains"] is not None:
        x = np.asarray(spec["gains"], dtype=float)
        source = spec["source"]
    else:
        res = tune(problem, "ca", budget=spec["budget"], seed=spec["seed"], polish=True,
                   polish_options=spec.get("polish_options") or None, workers=threads)
        x = np.asarray(res.x, dtype=float)
        source = (f"a fresh tune: CA, budget {spec['budget']}, seed {spec['seed']}, Ipopt polish, "
                  f"stability required")
    return _record(spec, t0, gains=x.tolist(), J=float(problem.cost(x)), stable=bool(is_stable(problem, x)),
                   settled=bool(is_stable(problem, x, 1.0 / problem.horizon)), source=source,
                   horizon=float(problem.horizon))


def _nominal_from_records(dirs, plant: str, step: float):
    """``(gains, source)`` of the best polished stable run at ``step`` in the tuning-study folders, or None."""
    best = None
    for d in dirs or ():
        if d is None or not Path(d).is_dir():
            continue
        for r in load_results(d):
            if r.get("plant") != plant or r.get("step") is None or abs(float(r["step"]) - step) > 1e-12 * step:
                continue
            if r.get("stable") is not True or r.get("stability", "require") == "ignore":
                continue
            J = r.get("J_polished")
            if J is None or not math.isfinite(float(J)):
                continue
            if best is None or float(J) < best[0]:
                best = (float(J), r, str(d))
    if best is None:
        return None
    J, r, d = best
    return ([float(v) for v in r["polished_gains"]],
            f"best polished stable run of {d} ({r['algorithm']} run {r['run']}, budget {r.get('budget')}, "
            f"J = {J:.10g})")


# ====================================================================== (b) robust
def _robust_optimize(rp, x0, budget, seed, decay, polish_options, sigma0=SIGMA0):
    """CMA-ES on the set's guarded cost from ``x0``, then the set's polish where one is built."""
    from ..optimize.cma_es import cmaes
    from ..optimize.ipopt_polish import polish
    from ..optimize.stable_cost import StableCost
    guard = StableCost(rp, decay=decay)
    res = cmaes(guard, rp.bounds, budget=budget, seed=seed, x0=x0, sigma0=sigma0)
    x, J = np.asarray(res.x, dtype=float), float(res.fun)
    info = {"optimizer": "cmaes", "J_ea": J, "nfev": int(res.nfev), "x_ea": x.tolist()}
    try:
        pol = polish(rp, x, require_stable=True, decay=decay, **(polish_options or {}))
    except NotImplementedError as e:  # no polish of a set yet: the EA's best stands
        info["polish"] = f"not available ({e})"
        return x, J, info
    if math.isfinite(float(pol.fun)) and float(pol.fun) <= J:
        x, J = np.asarray(pol.x, dtype=float), float(pol.fun)
    info["polish"] = {"J_end": float(pol.fun), "status": str(pol.get("status")), "improved": J < info["J_ea"],
                      "iterations": int(pol.get("nit", 0)), "seconds": float(pol.get("wall_time", 0.0))}
    return x, J, info


def _refine(rp, x, refine, seed, guard, decay, polish_options):
    """:func:`toolkit.refine_robust` of ``x`` on ``rp`` with the study's retune (CMA-ES, then the polish), under
    ``guard`` (``"settle"`` or ``"stable"``) and its ``decay``."""
    from ..optimize.tuning import refine_robust

    def retune(problem, g):
        x1, _, info = _robust_optimize(problem, g, refine["budget"], seed, decay, polish_options,
                                       sigma0=refine["sigma0"])
        info.pop("x_ea", None)
        return x1, info

    return refine_robust(rp, x, rounds=refine["rounds"], n_search=refine["n_search"], add=refine["add"],
                         search=refine.get("search", "lhs"), stability="settle" if guard == "settle" else "require",
                         retune=retune)


def robust_unit(spec: dict, threads: int = 1) -> dict:
    """The robust controller of one plant: the largest size of ``spec["sizes"]`` with one stable on every model.

    Parameters
    ----------
    spec : dict
        ``unit="robust", plant, step, x0`` (the nominal optimum), ``sizes, perturb, tuning_models,
        tuning_seed, seed, budget, guards, polish_options``, optionally ``backend`` (of the set's
        :class:`toolkit.RobustProblem`, default ``"auto"``), ``tuning_sample`` (``"corners"``, the
        default, or ``"lhs"``: how the initial tuning set draws from the box), ``guard_models`` (None, or
        ``sample, n``: models of the box, drawn with the tuning seed, whose stability the tuning also
        requires outside its cost) and ``refine`` (None, or
        ``rounds, n_search, add, budget, sigma0``: :func:`toolkit.refine_robust` after the tuning, each
        retune CMA-ES of ``budget`` evaluations with step ``sigma0`` from the current controller, then
        the polish); ``guards``: tried in order at each size, ``"settle"`` (every mode of every model
        decays within the horizon) and/or ``"stable"``.
    threads : int
        CasADi threads.

    Returns
    -------
    dict
        ``size`` (the kept size, None if none), ``guard`` (the kept guard), ``gains, J_set,
        J_nominal, stable_on_all``, ``set`` (:meth:`toolkit.ModelSet.describe` of the final, refined,
        set), ``attempts`` (one per size and guard tried; with ``refine`` each holds ``refine``: the
        rounds, the added models, the search seeds, ``converged``, and ``J_set_initial``, the worst J
        over the initial set before the refinement), ``seeds`` (every seed that shaped the kept set: the
        validation must use none).
    """
    from ..loop.robust_problem import RobustProblem
    from ..plants.model_set import ModelSet
    from ..stability import stable_on_all
    t0 = time.perf_counter()
    nominal = _problem(spec, threads)
    decays = {"settle": 1.0 / nominal.horizon, "stable": 0.0}
    refine = spec.get("refine")
    attempts, kept = [], None
    for size in spec["sizes"]:
        ms = ModelSet.box(nominal.plant, size, spec["perturb"], sample=spec.get("tuning_sample", "corners"),
                          n=spec["tuning_models"], seed=spec["tuning_seed"], pairing=nominal.pairing)
        gm = spec.get("guard_models")
        gs = None if not gm else ModelSet.box(nominal.plant, size, spec["perturb"], sample=gm["sample"], n=gm["n"],
                                              seed=spec["tuning_seed"], pairing=nominal.pairing)
        rp0 = RobustProblem(ms, step=nominal.step, workers=threads, backend=spec.get("backend", "auto"),
                            guard_models=gs)
        for guard in spec["guards"]:
            t1 = time.perf_counter()
            decay = decays[guard]
            x, J, info = _robust_optimize(rp0, spec["x0"], spec["budget"], spec["seed"], decay,
                                          spec.get("polish_options"))
            rp = rp0
            if refine and math.isfinite(J) and stable_on_all(rp0, x, decay):
                rr = _refine(rp0, x, refine, spec["seed"], guard, decay, spec.get("polish_options"))
                info["refine"] = {"rounds": rr.rounds, "added": rr.added, "seeds": rr.seeds,
                                  "converged": bool(rr.converged), "message": rr.message,
                                  "J_set_initial": J, "wall_time": float(rr.wall_time)}
                x, J, rp = rr.x, float(rr.fun), rr.problem
            ok = bool(math.isfinite(J) and stable_on_all(rp, x, decay))
            Jk = rp.model_costs(x)
            k = int(np.argmax(Jk))
            att = {"size": float(size), "guard": guard, "decay": decay, "gains": x.tolist(), "J_set": J,
                   "J_models": Jk.tolist(), "J_nominal": float(Jk[0]), "stable_on_all": ok,
                   "worst_model": rp.models.model_label(k), "set": rp.models.describe(),
                   **({} if gs is None else {"guard_set": gs.describe()}), **info,
                   "seeds": list(rp.models.seeds), "wall_time": time.perf_counter() - t1}
            attempts.append(att)
            if ok:
                kept = att
                break
        if kept is not None:
            break
    best = kept or attempts[-1]
    return _record(spec, t0, size=None if kept is None else kept["size"], gains=best["gains"],
                   J_set=best["J_set"], J_nominal=best["J_nominal"], stable_on_all=kept is not None,
                   guard=best["guard"], settle=best["guard"] == "settle", decay=best["decay"], set=best["set"],
                   guard_set=best.get("guard_set"),
                   attempts=attempts, tuning_seed=int(spec["tuning_seed"]), seed=int(spec["seed"]),
                   seeds=sorted({int(v) for a in attempts for v in a["seeds"]} | {int(spec["tuning_seed"])}))


# ====================================================================== (c) validation
def _band(problem, gains, size, perturb, n, seed, stable, count):
    """Step responses of the first ``count`` validation models the gains stabilize (``stable``: per kept model)."""
    import casadi as ca

    from ..loop.graph import SampledLoop
    from ..plants.model_set import ModelSet
    ms = ModelSet.box(problem.plant, size, perturb, sample="lhs", n=n, seed=seed, pairing=problem.pairing)
    nom = problem.simulate(gains)
    stride = max(1, -(-nom.t.size // BAND_POINTS))
    idx = np.unique(np.r_[np.arange(0, nom.t.size, stride), nom.t.size - 1])
    chosen = [ms.plants[k + 1] for k in np.flatnonzero(stable)[:count]]
    ys = []
    for plant in chosen:
        loop = SampledLoop(plant.paired(ms.pairing), problem.step, problem.horizon, problem.loop.derivative_filter)
        ys.append(np.array(loop.trajectory_function()(gains, ca.DM(problem.setpoints))[0])[:, idx])
    Y = np.stack(ys) if ys else nom.y[None][:, :, idx]
    return {"t": nom.t[idx].tolist(), "nominal": nom.y[:, idx].tolist(), "low": Y.min(axis=0).tolist(),
            "high": Y.max(axis=0).tolist(), "models": len(ys), "setpoints": [float(r) for r in problem.setpoints]}


def validation_unit(spec: dict, threads: int = 1) -> dict:
    """One controller on the held-out sample (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``unit, plant, step, controller ("nominal" | "robust"), gains, size, perturb, n, seed,
        tuning_seed, band`` (models of the step-response band; 0: none), optionally ``tuning_seeds``
        (every seed the robust tuning drew a set or a search sample with; the validation seed must be
        none of them).
    threads : int
        CasADi threads.

    Returns
    -------
    dict
        ``analysis`` (:func:`toolkit.analyze` without the corner worst case), ``validation``
        (:func:`toolkit.validate_robust`), ``settled_nominal``, ``band`` (or None).
    """
    from ..analysis.controller import analyze
    from ..analysis.robust_validation import validate_robust
    from ..stability import is_stable
    t0 = time.perf_counter()
    problem = _problem(spec, threads)
    g = np.asarray(spec["gains"], dtype=float)
    a = analyze(problem, g, worst_case=None)
    v = validate_robust(problem, g, spec["size"], spec["perturb"], n=spec["n"], seed=spec["seed"],
                        tuning_seeds=(spec["tuning_seed"], *spec.get("tuning_seeds", ())))
    band = _band(problem, g, spec["size"], spec["perturb"], spec["n"], spec["seed"], v["stable"], spec["band"]) \
        if spec["band"] else None
    analysis = {k: a[k] for k in ("J", "stable", "spectral_radius", "nyquist_stable", "agree", "Lcm_db", "Lcm_w",
                                  "margins")}
    return _record(spec, t0, controller=spec["controller"], gains=g.tolist(), analysis=analysis, validation=v,
                   settled_nominal=bool(is_stable(problem, g, 1.0 / problem.horizon)),
                   horizon=float(problem.horizon), band=band)


# ====================================================================== the study
def _robust_polish(plant: str, options: dict) -> dict:
    """The robust polish's options of ``plant``: :data:`NXN_POLISH` under ``options`` for n >= 3."""
    from ..plants.registry import load_plant
    return {**NXN_POLISH, **options} if load_plant(plant).shape[0] >= 3 else dict(options)


def run_robust_study(out_dir, plants, steps: dict, *, seed0: int = 0, nominal_results=(),
                     budget: int | None = None, robust_budget: int = ROBUST_BUDGET, sizes=SIZES,
                     perturb=PERTURB, tuning_models: int = TUNING_MODELS,
                     validation_models: int = VALIDATION_MODELS, band_models: int = BAND_MODELS,
                     polish_options: dict | None = None, backend: str = "auto", settle: bool = SETTLE,
                     tuning_sample: str = TUNING_SAMPLE, guard_models: dict | None = GUARD_MODELS,
                     refine: dict | None = REFINE,
                     fresh: bool = False, progress=None, runner=None) -> dict:
    """Run or resume the three phases for ``plants``; return every record by plant and unit.

    Parameters
    ----------
    out_dir : path
    plants : sequence of str
        Catalogue keys.
    steps : dict
        Sample step per plant.
    seed0 : int
        Root seed (:func:`study_seeds`).
    nominal_results : sequence of path
        Tuning-study folders whose best polished stable run is the nominal optimum.
    budget : int, optional
        Budget of a fresh nominal tune (default :data:`toolkit.DEFAULT_BUDGET`).
    robust_budget : int
        CMA-ES evaluations of the robust tuning.
    sizes : sequence of float
        Relative sizes tried in turn.
    perturb : sequence of str
        Perturbed kinds.
    tuning_models, validation_models, band_models : int
        Models of the initial tuning set drawn from the box; held-out models; models of the band.
    polish_options : dict, optional
        Of the fresh nominal tune's and the robust polish.
    backend : {"auto", "compiled", "vm"}
        Of the robust tuning's :class:`toolkit.RobustProblem`.
    settle : bool
        At each size, first ask every mode of every tuning model to decay within the horizon,
        then stability on every model (else stability alone).
    tuning_sample : {"lhs", "corners"}
        How the initial tuning set draws its ``tuning_models`` models from the box.
    guard_models : dict or None
        Models of the box whose stability the tuning also requires, outside its cost
        (:data:`GUARD_MODELS`'s keys; None: none).
    refine : dict or None
        The refinement of the tuning set (:data:`REFINE`'s keys; None: none).
    fresh : bool
        Recompute stored units.
    progress : callable, optional
        ``progress(p)`` with a :class:`toolkit.study.runner.UnitProgress` per unit.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases.

    Returns
    -------
    dict
        ``{plant: {unit: record}}``.
    """
    from ..optimize.common import DEFAULT_BUDGET
    budget = DEFAULT_BUDGET if budget is None else int(budget)
    plants = list(plants)
    seeds = {p: study_seeds(seed0, p) for p in plants}
    po = dict(polish_options or {})

    def run(name, compute, specs, order=None):
        phase = Phase(name, _STORE, compute, location=lambda key, spec: unit_file(out_dir, *key), matches=_finished,
                      order=order)
        return run_phase(phase, {(s["plant"], s["unit"]): s for s in specs}, fresh=fresh, progress=progress,
                         runner=runner)

    specs = []
    for p in plants:
        found = _nominal_from_records(nominal_results, p, steps[p])
        specs.append(dict(unit="nominal", plant=p, step=float(steps[p]), gains=found and found[0],
                          source=found and found[1], seed=None if found else seeds[p]["nominal"],
                          budget=None if found else budget, polish_options=None if found else po))
    nominal = {r["plant"]: r for r in run("nominal", nominal_unit, specs)}

    specs = [dict(unit="robust", plant=p, step=float(steps[p]), x0=nominal[p]["gains"],
                  sizes=[float(s) for s in sizes], perturb=list(perturb), tuning_models=int(tuning_models),
                  tuning_seed=seeds[p]["tuning"], seed=seeds[p]["robust"], budget=int(robust_budget),
                  guards=["settle", "stable"] if settle else ["stable"], polish_options=_robust_polish(p, po),
                  tuning_sample=tuning_sample, refine=None if not refine else dict(refine),
                  **({"guard_models": dict(guard_models)} if guard_models else {}),
                  **({} if backend == "auto" else {"backend": backend}))
             for p in plants]
    robust = {r["plant"]: r for r in run("robust", robust_unit, specs, order=lambda u: -len(u.spec["x0"]))}

    specs = []
    for p in plants:
        size = robust[p]["size"] if robust[p]["size"] is not None else float(sizes[-1])
        for c, rec in (("nominal", nominal[p]), ("robust", robust[p])):
            specs.append(dict(unit=f"validation-{c}", plant=p, step=float(steps[p]), controller=c,
                              gains=rec["gains"], size=float(size), perturb=list(perturb), n=int(validation_models),
                              seed=seeds[p]["validation"], tuning_seed=seeds[p]["tuning"],
                              tuning_seeds=[int(v) for v in robust[p].get("seeds", ())],
                              band=int(band_models) if c == "robust" else 0))
    val = run("validation", validation_unit, specs)
    out = {p: {"nominal": nominal[p], "robust": robust[p]} for p in plants}
    for r in val:
        out[r["plant"]][r["unit"]] = r
    return out


def load_robust_records(out_dir) -> dict:
    """Every stored record of a robust study: ``{plant: {unit: record}}`` (plants in folder order).

    Parameters
    ----------
    out_dir : path

    Returns
    -------
    dict
        Only records of the current layout (:data:`SCHEMA`).
    """
    out = {}
    root = Path(out_dir)
    if not root.is_dir():
        return out
    for d in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("_")):
        recs = {}
        for key in _KEYS:
            r = _STORE.read(unit_file(root, d.name, key))
            if r is not None and r.get("schema") == SCHEMA:
                recs[key] = r
        if recs:
            out[d.name] = recs
    return out
