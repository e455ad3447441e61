"""The report's paper section: tables, figures and macros of the reproduction, from a study's
result files.

:func:`generate` is the composition: read the stores, :func:`summarize` (a pure function of
the records and stores: plain data out) and :func:`render` (that data to LaTeX tables,
``numbers.tex`` macros and figures, written to files). The prose is in ``report/report.tex``;
it quotes the macros of ``numbers.tex`` and branches on its conditionals.

:func:`generate` reads ``<results_dir>/<plant>/<algorithm>-<run>.json``
(written by :func:`toolkit.run_study`) and ``<results_dir>/study.json``
(the run's wall time and settings, written by ``studies/reproduce.py``, if
present) and writes into ``report_dir`` (``report/generated/``; every file
there is generated, none is edited by hand):

``table1.tex``, ``table2.tex``
    Best gains of loop 1 / loop 2 per plant and algorithm (the best run's EA
    gains) and the polished optimum, beside the paper's Tables I and II.
``table3.tex``
    Mean and standard deviation of the EA's J over the runs, the best run,
    the best polished J of that algorithm's runs, the paper's Table III and
    the relative difference of the means.

"Best" values (best run, best polished run, the polished optimum) are taken
over the runs whose controller is closed-loop stable (the records' ``stable_ea``
and ``stable``); an unstable controller is marked with a dagger in every table
and is shown only where no run of that algorithm or plant ended stable.
``robustness.tex``
    Stability and robustness of the tabulated controllers (each algorithm's best
    run, the polished optimum, the paper's gain sets): verdict, spectral radius and
    slowest time constant, ``L_cm``, per-loop margins and the +-20 % worst-case J
    over :data:`ROB_CORNERS` sampled corners (:data:`ROB_CORNERS_QUICK` for a quick
    study), seed :data:`ROB_SEED` (:func:`toolkit.analyze`), as the study's
    robustness phase stored them in ``<results_dir>/report-robustness.json``
    (:mod:`toolkit.study.tabulated`).
``rga.tex``
    Our RGA (``plant.rga()``) against the paper's equations (7)-(10).
``fidelity.tex``
    The paper's 12 gain sets evaluated by our cost, against its Table III mean.
``runs.tex``
    Every unit: EA J, polished J, Ipopt status and iterations, wall time.
``plants.tex``, ``settings.tex``
    The plants' transfer functions and horizons; the optimizers' settings as
    recorded in the result files.
``figures.tex``
    The figure environments of every plant present.
``<plant>-response.pdf``, ``<plant>-convergence.pdf``
    Responses ``y_i(t)`` with set-points and ``u_i(t)`` of the best run of
    each algorithm and of the polished optimum; best J versus evaluations
    (median and min-max band over runs, log scale).
``numbers.tex``
    ``\\newcommand`` macros for every number the report's text quotes, and the
    ``\\newif`` conditionals its prose branches on.
``summary.json``, ``summary.csv``
    The statistics per plant and algorithm (JSON) and one row per unit (CSV).

Tables use booktabs rules and right-aligned fixed-decimal columns (every
number of a column has the same number of decimals, so decimal points line
up), so that no package beyond Debian's ``texlive-latex-recommended`` is
needed. Run as ``python -m toolkit.report.paper RESULTS_DIR REPORT_DIR``.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..plants import paper as paper
from ..study import ALGORITHMS, atomic_write_json, load_results, read_unit
from ..study.tuning_study import COMPARISON_BUDGETS, convergence_comparison, polish_settings
from .command import section_main
from .engineering import ENGINEERING_FILES, engineering_macros, render_engineering
from .figures import (COLORS, draw_all, figure_env, finish, step_curve, style, submit_figure, write_figure,
                      write_text)
from .latex import (ALG_LABEL, DASH, Macros, dagger, element_tex, fmt, fmt_exact, fmt_g, fmt_sig, fmt_text,
                    j_decimals, macro_name, sig_decimals, table, tex_escape)
from .records import NEAR, corner_parameters, rel_pct, run_statistics, slowest_tau
from .records import cost_float as as_float  # a missing cost is inf

__all__ = ["generate", "summarize", "render", "ROB_CORNERS", "ROB_CORNERS_QUICK", "ROB_FILE", "ROB_SEED"]

#: The paper's figure numbers (process variables, manipulated variables).
PAPER_FIGS = {"WB": (2, 3), "VL": (4, 5), "WW": (6, 7), "OR": (8, 9)}
_DAGGER_NOTE = (" $^\\dagger$: closed loop unstable (no run of that algorithm or plant ended stable; the "
                "lowest $J$ of all its runs is shown).")


# ================================================================== the report's inputs
# (every figure is computed and stored by a phase of the reproduce study: the robustness figures of
# the tabulated controllers by toolkit.study.tabulated; the paper's gains by our cost, the RGAs and
# the step responses by toolkit.study.paper_inputs; they enter summarize() and render() as inputs)
from ..study.paper_inputs import read_paper_inputs  # noqa: E402
from ..study.engineering import read_engineering  # noqa: E402
from ..study.tabulated import ROB_CORNERS, ROB_CORNERS_QUICK, ROB_FILE, ROB_REL, ROB_SEED  # noqa: E402


def _controllers(summary) -> dict:
    """The controllers of Tables I-II per plant: each algorithm's best run (EA gains), the
    polished optimum and the paper's gain sets, with the record's stability verdict (None for
    the paper's gains)."""
    out = {}
    for p in summary["order"]:
        e = summary["plants"][p]
        rows = [{"label": ALG_LABEL[a], "kind": a, "gains": list(s["best_gains"]), "stable": s.get("best_stable"),
                 "source": f"best run ({s['best_run']}), EA gains"} for a, s in e["algorithms"].items()]
        o = e["optimum"]
        rows.append({"label": ALG_LABEL["polished"], "kind": "polished", "gains": list(o["gains"]),
                     "stable": o.get("stable"), "source": f"{ALG_LABEL[o['algorithm']]} run {o['run']}, polished"})
        for a in paper.ALGORITHMS if p in paper.GAINS else ():
            rows.append({"label": f"Paper {ALG_LABEL[a]}", "kind": f"paper_{a}", "gains": paper.gains(p, a).tolist(),
                         "stable": None, "source": f"the paper's Tables I-II, {ALG_LABEL[a]}"})
        out[p] = rows
    return out


def _robustness(summary, results_dir: Path, *, corners: int, seed: int = ROB_SEED,
                meta: dict | None = None) -> tuple[dict, dict]:
    """Stability and robustness figures of every controller of :func:`_controllers`, read from
    the study's store ``results_dir/ROB_FILE`` (:func:`toolkit.study.tabulated.run_robustness`).

    Returns ``(rows by plant, timing)``; each row is a controller of :func:`_controllers` with
    ``analysis`` (analyze's dict) and ``verdict`` (the record's verdict, analyze's Nyquist verdict for
    the paper's gains); ``timing`` has ``seconds``, ``computed``, ``cached``, ``corners``, ``seed``
    (``seconds`` and ``computed``: of the study run that last computed the phase, ``meta["robustness"]``).
    Raises FileNotFoundError when a controller's figures are not stored.
    """
    from ..study.tabulated import has_stable_worst, robustness_key, robustness_store
    store = robustness_store(results_dir)
    ctrls = _controllers(summary)
    out = {}
    for p, rows in ctrls.items():
        e = summary["plants"][p]
        out[p] = []
        for c in rows:
            a = store.read(robustness_key(p, e["step"], e["horizon"], c["gains"], corners, seed))
            if a is None or not has_stable_worst(a):
                raise FileNotFoundError(f"{p} {c['label']}: no robustness figures (with the stable-only worst J) "
                                        f"in {store.file.path} "
                                        f"({corners} corners, seed {seed}); run the study again to compute them")
            verdict = c["stable"] if c["stable"] is not None else bool(a["stable"])
            out[p].append(dict(c, analysis=a, verdict=verdict))
    n_ctrl = sum(len(r) for r in ctrls.values())
    phase = (meta or {}).get("robustness") or {}
    computed = int(phase.get("computed", 0))
    timing = {"seconds": float(phase.get("seconds", 0.0)), "computed": computed, "cached": n_ctrl - computed,
              "controllers": n_ctrl, "corners": int(corners), "seed": int(seed), "rel": ROB_REL}
    return out, timing


#: Ipopt's return statuses of a converged solve (the acceptable level is a converged solve to
#: Ipopt's looser acceptable tolerances, not a failure).
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _status_counts(records) -> list[tuple[str, int]]:
    """``(Ipopt status, number of runs)``, converged statuses first, then by count."""
    n: dict[str, int] = {}
    for r in records:
        st = str(r.get("polish", {}).get("status") or "none")
        n[st] = n.get(st, 0) + 1
    return sorted(n.items(), key=lambda kv: (kv[0] not in CONVERGED, -kv[1], kv[0]))


def _polish_gain(records, stats) -> dict:
    """How much the polish lowered J: per run ``100 (J_EA - J_polished) / J_EA`` (only runs it
    improved), its median and largest value and the run of the largest, and how many runs show
    the same EA and polished J to the decimals of the runs table (:func:`_runs_table`)."""
    rel, same = [], 0
    for p in stats["order"]:
        rs = [r for r in records if r["plant"] == p]
        d = j_decimals([as_float(r["J_polished"]) for r in rs])
        for r in rs:
            J, Jp = as_float(r["J"]), as_float(r["J_polished"])
            same += fmt(J, d) == fmt(Jp, d)
            if r.get("polish", {}).get("improved") and np.isfinite(J) and np.isfinite(Jp) and J > 0:
                rel.append((100.0 * (J - Jp) / J, p, r["algorithm"], int(r["run"])))
    if not rel:
        return {"median": None, "max": None, "max_run": None, "same_printed": same}
    top = max(rel)
    return {"median": float(np.median([x[0] for x in rel])), "max": top[0], "max_run": top[1:],
            "same_printed": same}


#: The best of n samples lies at most (n - 1)/sqrt(n) sample standard deviations below their mean
#: (all the others at one value, the best alone below): the floor of the paper's best run.
FLOOR_FACTOR = (paper.RUNS - 1) / paper.RUNS ** 0.5


def fidelity_floor(p: str, a: str) -> float:
    """The lowest J the paper's best run of ``a`` on ``p`` can have given its Table III mean and
    sample standard deviation over :data:`toolkit.plants.paper.RUNS` runs: ``mean - FLOOR_FACTOR std``."""
    return paper.j_mean(p, a) - FLOOR_FACTOR * paper.j_std(p, a)


def _speed_verdicts(comp, stats) -> dict:
    """Which algorithm is fastest per plant (fewest median evaluations to 0.1 % of J*, all runs
    there; ties to none) and lowest in mean at the smallest budget, and the spread of the final
    EA costs (the ties of Table III)."""
    out = {"fastest": {}, "lowest_early": {}, "spread_pct": {}}
    for p, c in comp.items():
        tol = min(c["tols"])
        runs = {a: len(x["reach"][tol]["evaluations"]) for a, x in c["algorithms"].items()}
        med = {a: x["reach"][tol]["median"] for a, x in c["algorithms"].items()
               if x["reach"][tol]["reached"] == runs[a] and x["reach"][tol]["median"] is not None}
        lo = min(med.values(), default=None)
        best = [a for a, v in med.items() if v == lo]
        out["fastest"][p] = best[0] if len(best) == 1 else None
        b0 = min(c["budgets"], default=None)
        early = {a: x["at"][b0] for a, x in c["algorithms"].items()} if b0 is not None else {}
        feas = {a: (v["feasible"], -(v["mean"] if v["mean"] is not None else math.inf)) for a, v in early.items()}
        out["lowest_early"][p] = max(feas, key=feas.get) if feas else None
        e = stats["plants"][p]
        J = [x for a in e["algorithms"] for x in [e["algorithms"][a]["min"], e["algorithms"][a]["max"]]]
        out["spread_pct"][p] = rel_pct(max(J), min(J)) if J else None
    return out


# ================================================================== summarize
def summarize(records: list[dict], *, meta: dict | None = None, fidelity: dict | None = None,
              rga: dict | None = None, robustness: dict | None = None, timing: dict | None = None,
              corner_params: dict | None = None, engineering: dict | None = None) -> dict:
    """Everything the paper section shows, as plain data (no I/O, no LaTeX).

    Parameters
    ----------
    records : list of dict
        The study's unit records (:func:`toolkit.load_results`), at least one.
    meta : dict, optional
        The study's facts not in the unit records (``wall_time``, ``jobs``, ``quick``).
    fidelity : dict, optional
        ``{plant: {algorithm: J}}``: the paper's gain sets by our cost (paper plants only).
    rga : dict, optional
        ``{plant: 2 x 2 nested list}``: our relative gain arrays.
    robustness : dict, optional
        ``{plant: [controller row]}``: each row a tabulated controller (``label``, ``kind``,
        ``source``, ``gains``, ``stable``), its ``verdict`` and ``analysis``
        (:func:`toolkit.analyze`'s figures, with ``seconds``).
    timing : dict, optional
        The robustness settings and counts (``corners``, ``seed``, ``rel``, ``controllers``).
    corner_params : dict, optional
        ``{plant: number of parameters the worst case perturbs}``.
    engineering : dict, optional
        The study's engineering figures (:func:`toolkit.study.engineering.read_engineering`).

    Returns
    -------
    dict
        ``stats`` (:func:`toolkit.report.records.run_statistics` with ``stable_best``), the inputs
        (``fidelity``, ``rga``, ``robustness``, ``timing``, ``corner_params``, ``meta``),
        ``totals`` (counts and times over all units), ``plants`` (per plant of the paper and of
        the study: ``None`` for a paper plant not in the study), ``counts`` and ``paper_counts``
        (on how many plants each algorithm has the lowest mean, highest mean and lowest standard
        deviation), and the fidelity, RGA and paper-comparison aggregates.
    """
    meta, fid, rgas = meta or {}, fidelity or {}, rga or {}
    rob = robustness or {}
    stats = run_statistics(records, stable_best=True)

    def wall(key, recs=records):
        return sum(float(r.get("wall_time", {}).get(key, 0.0)) for r in recs)

    r0 = records[0] if records else {}
    totals = {
        "units": len(records), "runs": sorted({r["run"] for r in records}),
        "budgets": sorted({r["budget"] for r in records}),
        "seeds0": sorted({r.get("seed0") for r in records if r.get("seed0") is not None}),
        "plants": len(stats["order"]), "algorithms": len({r["algorithm"] for r in records}),
        "jobs": meta.get("jobs"), "wall_time": meta.get("wall_time"), "quick": bool(meta.get("quick")),
        "unit_time": wall("total"), "ea_time": wall("ea"), "polish_time": wall("polish"),
        "polish_converged": sum(r.get("polish", {}).get("status") in CONVERGED for r in records),
        "polish_statuses": _status_counts(records),
        "polish_improved": sum(bool(r.get("polish", {}).get("improved")) for r in records),
        "polish_gain": _polish_gain(records, stats),
        "versions": r0.get("versions", {}), "bounds": r0.get("bounds"), "weights": r0.get("weights"),
        "ea_options": {a: next((r["ea_options"] for r in records if r["algorithm"] == a and r.get("ea_options")), {})
                       for a in ALGORITHMS},
        "stability_modes": sorted({str(r.get("stability")) for r in records if r.get("stability")}),
        "stable": sum(r.get("stable") is True for r in records),
        "stable_ea": sum(r.get("stable_ea") is True for r in records),
        "unstable": sum(r.get("stable") is False for r in records),
        "unstable_ea": sum(r.get("stable_ea") is False for r in records),
        "no_verdict": sum(r.get("stable") is None for r in records),
    }

    paper_rows = [r for rows in rob.values() for r in rows if r["kind"].startswith("paper_")]
    slow = [p for p, rows in rob.items() for r in rows
            if r["verdict"] and (slowest_tau(r["analysis"]["spectral_radius"], stats["plants"][p]["step"]) or 0)
            > stats["plants"][p]["horizon"]]
    robust = {"seconds": sum(float(r["analysis"].get("seconds", 0.0)) for rows in rob.values() for r in rows)
              if rob else None,
              "paper_sets_checked": len(paper_rows), "paper_sets_stable": sum(bool(r["verdict"]) for r in paper_rows),
              "slow_controllers": len(slow), "slow_plants": list(dict.fromkeys(slow))}

    kinds = ("lowest_mean", "highest_mean", "lowest_std")
    counts = {k: {a: 0 for a in ALGORITHMS} for k in kinds}
    paper_counts = {k: {a: 0 for a in ALGORITHMS} for k in kinds}
    for p in paper.PLANTS:
        t3 = paper.TABLE3[p]
        paper_counts["lowest_mean"][min(t3, key=lambda a: t3[a][0])] += 1
        paper_counts["highest_mean"][max(t3, key=lambda a: t3[a][0])] += 1
        paper_counts["lowest_std"][min(t3, key=lambda a: t3[a][1])] += 1

    plants, pol_vs_paper = {}, []
    for p in list(paper.PLANTS) + [p for p in stats["order"] if p not in paper.PLANTS]:
        e = stats["plants"].get(p)
        if e is None:
            plants[p] = None
            continue
        pol = next((r["analysis"] for r in rob.get(p, []) if r["kind"] == "polished"), None)
        for k in kinds:
            if e.get(k):
                counts[k][e[k]] += 1
        f = {"polished": pol, "unit_time": wall("total", [r for r in records if r["plant"] == p]),
             "tau_opt": slowest_tau(pol["spectral_radius"], e["step"]) if pol else None,
             "polish_gain": rel_pct(e["ea_best"], e["optimum"]["J"]), "paper_best_mean": None,
             "paper_gains_best": None, "pol_vs_paper": None, "fidelity_rel": {}}
        if p in paper.TABLE3:
            t3 = paper.TABLE3[p]
            ab = min(t3, key=lambda a: t3[a][0])
            f["paper_best_mean"] = {"algorithm": ab, "J": t3[ab][0]}
        if p in fid:
            f["paper_gains_best"] = min(fid[p].values())
            f["pol_vs_paper"] = rel_pct(e["optimum"]["J"], f["paper_gains_best"])
            if f["pol_vs_paper"] is not None:
                pol_vs_paper.append(f["pol_vs_paper"])
            f["fidelity_rel"] = {a: rel_pct(fid[p][a], paper.j_mean(p, a)) for a in ALGORITHMS}
        plants[p] = f

    fid_rel = [(abs(rel_pct(fid[p][a], paper.j_mean(p, a))), p, a) for p in fid for a in paper.ALGORITHMS]
    fidelity_max = None
    if fid_rel:
        m, p, a = max(fid_rel)
        fidelity_max = {"rel_pct": m, "plant": p, "algorithm": a, "sets": len(fid_rel),
                        "below_mean": sum(fid[p][a] < paper.j_mean(p, a) for p in fid for a in paper.ALGORITHMS)}
    below_floor = [(p, a, 100.0 * (fidelity_floor(p, a) - fid[p][a]) / fidelity_floor(p, a))
                   for p in fid for a in paper.ALGORITHMS if fid[p][a] < fidelity_floor(p, a)]
    if fidelity_max is not None:
        fidelity_max["below_floor"] = below_floor
    rga_diff = [float(np.max(np.abs(np.array(rgas[p]) - paper.rga(p)))) for p in rgas if p in paper.RGA]
    comparison = convergence_comparison(records)
    speed = _speed_verdicts(comparison, stats)
    return {"stats": stats, "meta": meta, "fidelity": fid, "engineering": engineering or {},
            "comparison": comparison, "speed": speed, "rga": rgas, "robustness": rob, "timing": timing,
            "corner_params": dict(corner_params or {}), "totals": totals, "robust": robust, "plants": plants,
            "counts": counts, "paper_counts": paper_counts, "fidelity_max": fidelity_max,
            "rga_max_diff": max(rga_diff) if rga_diff else None,
            "pol_below_paper": sum(r < 0 for r in pol_vs_paper), "pol_vs_paper": len(pol_vs_paper)}


# ================================================================== render: numbers.tex
def _numbers(s: dict) -> Macros:
    """The macros and conditionals of ``numbers.tex`` from :func:`summarize`'s data."""
    m = Macros()
    t, rs, stats, fid = s["totals"], s["robust"], s["stats"], s["fidelity"]
    timing, have = s["timing"] or {}, t["units"] > 0
    m["Runs"] = str(len(t["runs"])) if have else DASH
    m["Budget"] = ", ".join(str(b) for b in t["budgets"]) if t["budgets"] else DASH
    m["SeedZero"] = ", ".join(str(x) for x in t["seeds0"]) if t["seeds0"] else DASH
    m["NumUnits"] = str(t["units"])
    m["NumPlants"] = str(t["plants"])
    m["NumAlgorithms"] = str(t["algorithms"])
    m["Jobs"] = str(t["jobs"] if t["jobs"] is not None else DASH)
    wall = t["wall_time"]
    m["WallTime"] = fmt_text(wall, 1) if wall is not None else DASH
    m["WallTimeMin"] = fmt_text(wall / 60, 1) if wall is not None else DASH
    m["UnitTime"] = fmt_text(t["unit_time"], 1)
    m["EATime"] = fmt_text(t["ea_time"], 1)
    m["PolishTime"] = fmt_text(t["polish_time"], 1)
    m["PolishConverged"] = str(t["polish_converged"])
    m["PolishImproved"] = str(t["polish_improved"])
    m["PolishNotConverged"] = str(t["units"] - t["polish_converged"])
    m["PolishStatuses"] = ", ".join(rf"{k} \texttt{{{tex_escape(st)}}}".replace(r"\_", r"\_\allowbreak ")
                                    for st, k in t["polish_statuses"])
    pg = t["polish_gain"]
    m["PolishGainMedian"] = fmt_g(pg["median"], 2, math_mode=False)
    m["PolishGainMax"] = fmt_g(pg["max"], 2, math_mode=False)
    m["PolishGainMaxRun"] = (f"{ALG_LABEL[pg['max_run'][1]]}/{tex_escape(pg['max_run'][0])} run {pg['max_run'][2]}"
                             if pg["max_run"] else DASH)
    m["PolishSamePrinted"] = str(pg["same_printed"])
    for key, name in (("python", "PythonVersion"), ("numpy", "NumpyVersion"), ("scipy", "ScipyVersion"),
                      ("casadi", "CasadiVersion"), ("ipopt", "IpoptVersion"),
                      ("ipopt_linear_solver", "IpoptLinearSolver"),
                      ("toolkit", "ToolkitVersion"), ("platform", "PlatformName")):
        m[name] = tex_escape(t["versions"].get(key, "unknown"))
    m["StudyKind"] = "quick" if t["quick"] else "full"
    for a in ALGORITHMS:
        for k, v in t["ea_options"].get(a, {}).items():
            if isinstance(v, str):
                m[ALG_LABEL[a] + macro_name(k.title())] = tex_escape(v)
    m["GainLo"] = fmt_text(t["bounds"][0], 0) if have else DASH
    m["GainHi"] = fmt_text(t["bounds"][1], 0) if have else DASH
    m["WeightOne"] = fmt_text(t["weights"][0], 0) if have else DASH
    m["WeightTwo"] = fmt_text(t["weights"][1], 0) if have else DASH
    m["PaperRuns"] = str(paper.RUNS)
    m["Near"] = fmt_text(100 * NEAR, 0)
    m["StabilityMode"] = ", ".join(tex_escape(x) for x in t["stability_modes"]) if t["stability_modes"] else DASH
    m["NumStable"] = str(t["stable"])
    m["NumStableEA"] = str(t["stable_ea"])
    m["NumUnstable"] = str(t["unstable"])
    m["NumNoVerdict"] = str(t["no_verdict"])
    m["RobCorners"] = str(timing.get("corners", DASH))
    n_loops = max((len(stats["plants"][q]["optimum"]["gains"]) // 3 for q in stats["order"]), default=2)
    m["LuybenLoops"] = str(n_loops)
    m["LuybenTarget"] = str(2 * n_loops)
    m["RobSeed"] = str(timing.get("seed", DASH))
    m["RobRel"] = fmt_text(100 * timing["rel"], 0) if timing else DASH
    # seconds to compute the figures (as cached: the same on every re-run)
    m["RobTime"] = fmt_text(rs["seconds"], 1) if rs["seconds"] is not None else DASH
    m["NumRobControllers"] = str(timing.get("controllers", DASH))
    m["NumPaperSetsChecked"] = str(rs["paper_sets_checked"])
    m["NumPaperSetsStable"] = str(rs["paper_sets_stable"])
    m["NumSlowControllers"] = str(rs["slow_controllers"])
    m["SlowPlants"] = ", ".join(tex_escape(p) for p in rs["slow_plants"]) or "none"
    m["StudyPlants"] = ",".join(macro_name(p) for p in stats["order"] if macro_name(p))

    for p, f in s["plants"].items():
        P = macro_name(p)
        if not P:
            continue
        if f is None:
            for nm in ("Name", "Horizon", "Step", "TimeUnit", "Jpol", "JpolAlg", "JeaBest", "PolishGain",
                       "LowestMeanAlg", "HighestMeanAlg", "LowestStdAlg", "Units", "NearOpt",
                       "PolNearOpt", "PolVsPaper", "PaperGainsBest", "PaperBestMean", "PaperBestMeanAlg",
                       "UnitTime", "StableRuns", "StableEARuns", "TauOpt", "LcmOpt", "JworstOpt", "JworstFactorOpt", "GmMinOpt",
                       "GmMinFactorOpt", "UnstCornersOpt"):
                m[nm + P] = DASH
            for a in ALGORITHMS:
                for nm in ("Mean", "Std", "Min", "Polished", "PaperMean", "PaperStd", "RelMean", "Fid",
                           "FidRel", "NearOpt"):
                    m[nm + ALG_LABEL[a] + P] = DASH
            continue
        e = stats["plants"][p]
        algs = e["algorithms"]
        dec = j_decimals([x["mean"] for x in algs.values()] + [e["optimum"]["J"]])
        m["Key" + P] = tex_escape(p)
        m["Name" + P] = tex_escape(e["name"])
        m["Horizon" + P] = f"{e['horizon']:g}"
        m["Step" + P] = f"{e['step']:g}"
        m["TimeUnit" + P] = tex_escape(e["time_unit"])
        m["Jpol" + P] = (fmt_text(e["optimum"]["J"], dec)
                         + (r"\ensuremath{^\dagger}" if e["optimum"].get("stable") is False else ""))
        m["StableRuns" + P] = str(e["stable_runs"])
        m["StableEARuns" + P] = str(e["stable_ea_runs"])
        pol = f["polished"]
        m["TauOpt" + P] = fmt_text(f["tau_opt"], 1) if pol else DASH
        m["LcmOpt" + P] = fmt_text(pol["Lcm_db"], 2) if pol else DASH
        m["JworstOpt" + P] = _worst_cell(pol, math_mode=False) if pol else DASH
        m["JworstFactorOpt" + P] = (fmt_sig(_worst_stable(pol) / pol["J"], 3, math_mode=False)
                                    if pol and math.isfinite(_worst_stable(pol)) else DASH)
        gms = [x.get("gain_margin_db") for x in (pol or {}).get("margins", []) if x.get("gain_margin_db") is not None]
        m["GmMinOpt" + P] = fmt_text(min(gms), 2) if gms else DASH
        m["GmMinFactorOpt" + P] = fmt_text(10 ** (min(gms) / 20), 2) if gms else DASH
        m["UnstCornersOpt" + P] = str(pol["worst_case_unstable"]) if pol else DASH
        m["JpolAlg" + P] = ALG_LABEL[e["optimum"]["algorithm"]]
        m["JeaBest" + P] = fmt_text(e["ea_best"], dec)
        m["PolishGain" + P] = fmt_text(f["polish_gain"], 4)
        for k, nm in (("lowest_mean", "LowestMeanAlg"), ("highest_mean", "HighestMeanAlg"),
                      ("lowest_std", "LowestStdAlg")):
            m[nm + P] = ALG_LABEL[e[k]] if e.get(k) else DASH
        m["Units" + P] = str(e["units"])
        m["UnitTime" + P] = fmt_text(f["unit_time"], 1)
        m["NearOpt" + P] = str(sum(e["near_optimum"].values()))
        m["PolNearOpt" + P] = str(e["polished_near_optimum"])
        pb = f["paper_best_mean"]
        m["PaperBestMean" + P] = fmt_text(pb["J"], dec) if pb else DASH
        m["PaperBestMeanAlg" + P] = ALG_LABEL[pb["algorithm"]] if pb else DASH
        m["PaperGainsBest" + P] = fmt_text(f["paper_gains_best"], dec) if p in fid else DASH
        m["PolVsPaper" + P] = fmt_text(f["pol_vs_paper"], 4) if p in fid else DASH
        for a in ALGORITHMS:
            A = ALG_LABEL[a]
            x = algs.get(a)
            if x is None:
                for nm in ("Mean", "Std", "Min", "Polished", "PaperMean", "PaperStd", "RelMean", "NearOpt"):
                    m[nm + A + P] = DASH
            else:
                m["Mean" + A + P] = fmt_text(x["mean"], dec)
                m["Std" + A + P] = fmt_text(x["std"], dec)
                m["Min" + A + P] = fmt_text(x["min"], dec)
                m["Polished" + A + P] = fmt_text(x["polished_min"], dec)
                m["PaperMean" + A + P] = fmt_text(x.get("paper_mean"), dec)
                m["PaperStd" + A + P] = fmt_text(x.get("paper_std"), dec)
                m["RelMean" + A + P] = fmt_text(x.get("rel_mean_pct"), 3)
                m["NearOpt" + A + P] = str(e["near_optimum"][a])
            m["Fid" + A + P] = fmt_text(fid[p][a], dec) if p in fid else DASH
            m["FidRel" + A + P] = fmt_text(f["fidelity_rel"][a], 4) if p in fid else DASH
    for k, nm in (("lowest_mean", "CountLowestMean"), ("highest_mean", "CountHighestMean"),
                  ("lowest_std", "CountLowestStd")):
        for a in ALGORITHMS:
            m[nm + ALG_LABEL[a]] = str(s["counts"][k][a])
            m["Paper" + nm + ALG_LABEL[a]] = str(s["paper_counts"][k][a])
    fm = s["fidelity_max"]
    m["MaxFidRel"] = fmt_text(fm["rel_pct"], 3) if fm else DASH
    m["MaxFidRelSet"] = f"{ALG_LABEL[fm['algorithm']]}/{fm['plant']}" if fm else DASH
    m["NumFidBelowMean"] = str(fm["below_mean"]) if fm else DASH
    m["NumFid"] = str(fm["sets"]) if fm else DASH
    bf = fm["below_floor"] if fm else []
    m["FloorFactor"] = fmt_text(FLOOR_FACTOR, 3)
    m["NumFidBelowFloor"] = str(len(bf)) if fm else DASH
    m["FidBelowFloorSets"] = ", ".join(f"{ALG_LABEL[a]}/{p}" for p, a, _ in bf) or "none"
    m["FidResidualMin"] = fmt_text(min(x for *_, x in bf), 2) if bf else DASH
    m["FidResidualMax"] = fmt_text(max(x for *_, x in bf), 2) if bf else DASH
    m.flag("AnyFidBelowFloor", bool(bf))
    m["MaxRgaDiff"] = fmt_text(s["rga_max_diff"], 6) if s["rga_max_diff"] is not None else DASH
    m["NumPolBelowPaper"] = str(s["pol_below_paper"])
    m["NumPolVsPaper"] = str(s["pol_vs_paper"])
    sp = s["speed"]
    for a in ALGORITHMS:
        m["CountFastest" + ALG_LABEL[a]] = str(sum(v == a for v in sp["fastest"].values()))
        m["CountLowestEarly" + ALG_LABEL[a]] = str(sum(v == a for v in sp["lowest_early"].values()))
    m["CountFastestTie"] = str(sum(v is None for v in sp["fastest"].values()))
    for p in list(stats["order"]) + [q for q in paper.PLANTS if q not in stats["order"]]:
        P = macro_name(p)
        if P:
            m["FastestAlg" + P] = (DASH if p not in sp["fastest"] else
                                   ALG_LABEL[sp["fastest"][p]] if sp["fastest"][p] else "tie")
            m["SpreadFinal" + P] = fmt_g(sp["spread_pct"].get(p), 2, math_mode=False)
    m["EarlyBudget"] = str(min(COMPARISON_BUDGETS))
    m["SpeedTol"] = fmt_g(100 * min((min(c["tols"]) for c in s["comparison"].values()), default=None), 2,
                          math_mode=False)
    nf = {a: sum(v == a for v in sp["fastest"].values()) for a in ALGORITHMS}
    m.flag("CAFastestAll", nf["ca"] == len(sp["fastest"]) > 0)
    m.flag("CAFastestMost", nf["ca"] > max(nf["ga"], nf["es"]))
    m["MaxSpreadFinal"] = fmt_g(max((v for v in sp["spread_pct"].values() if v is not None), default=None), 2,
                                math_mode=False)
    m.flag("AllRunsStable", t["stable"] == t["units"])
    ents = [stats["plants"][q] for q in stats["order"]]
    m.flag("AnyOptimumUnstable", any(e["optimum"].get("stable") is False for e in ents))
    m.flag("AnyDagger", any(e["optimum"].get("stable") is False
                            or any(x.get("best_stable") is False or x.get("polished_best_stable") is False
                                   for x in e["algorithms"].values()) for e in ents)
           or t["unstable"] + t["unstable_ea"] > 0)

    m.flag("quickstudy", t["quick"])
    return m


def _numbers_tex(s: dict) -> str:
    eng = engineering_macros(s["engineering"], s["stats"]["order"]).lines() if s.get("engineering") else []
    return "\n".join([r"% generated by toolkit.report.paper -- do not edit",
                      r"% every number the report's text quotes; \providecommand so that a re-\input is harmless",
                      *_numbers(s).lines(), *eng]) + "\n"


# ================================================================== render: tables and figures
def _gain_table(summary, loop: int) -> str:
    i0 = 3 * (loop - 1)
    idx = loop
    body = []
    unstable = False
    order = summary["order"]
    for k, p in enumerate(order):
        e = summary["plants"][p]
        rows = [(a, s["best_gains"], paper.GAINS.get(p, {}).get(a), s.get("best_stable"))
                for a, s in e["algorithms"].items()]
        rows.append(("polished", e["optimum"]["gains"], None, e["optimum"].get("stable")))
        for j, (a, g, pg, stable) in enumerate(rows):
            name = tex_escape(paper.PLANT_NAMES.get(p, e["name"])) if j == 0 else ""
            unstable = unstable or stable is False
            cells = [name, dagger(ALG_LABEL[a], stable)] + [fmt(v, 6) for v in g[i0:i0 + 3]]
            cells += [fmt_exact(v, 6) for v in pg[i0:i0 + 3]] if pg is not None else [DASH] * 3
            body.append(" & ".join(cells) + r" \\")
        if k < len(order) - 1:
            body.append(r"\addlinespace")
    header = [r" & & \multicolumn{3}{c}{This study} & \multicolumn{3}{c}{Paper (Table %s)} \\"
              % ("I" if loop == 1 else "II"),
              r"\cmidrule(lr){3-5}\cmidrule(lr){6-8}",
              rf"Process & Algorithm & $K_{{p{idx}}}$ & $K_{{i{idx}}}$ & $K_{{d{idx}}}$ & "
              rf"$K_{{p{idx}}}$ & $K_{{i{idx}}}$ & $K_{{d{idx}}}$ \\"]
    cap = (f"Tuned controller parameters of loop {loop}: the EA gains of the best of the runs "
           f"of each algorithm and the polished optimum (Ipopt from the EA results, best over all runs)"
           + (", both best over the runs whose closed loop is stable" if summary.get("stable_best") else "")
           + f"; beside them the paper's Table {'I' if loop == 1 else 'II'} (its best run, with no "
           "stability filter)." + (_DAGGER_NOTE if unstable else ""))
    return table(cap, f"tab:gains{loop}", "llrrrrrr", header, body)


def _table3(summary) -> str:
    body = []
    unstable = False
    order = summary["order"]
    for k, p in enumerate(order):
        e = summary["plants"][p]
        algs = e["algorithms"]
        vals = [v for a in algs for v in (algs[a]["mean"], algs[a]["min"], algs[a].get("paper_mean"))]
        d = j_decimals(vals + [e["optimum"]["J"]])
        for j, a in enumerate(algs):
            s = algs[a]
            name = tex_escape(paper.PLANT_NAMES.get(p, e["name"])) if j == 0 else ""
            unstable = unstable or s.get("best_stable") is False or s.get("polished_best_stable") is False
            cells = [name, ALG_LABEL[a], fmt(s["mean"], d), fmt(s["std"], d),
                     dagger(fmt(s["min"], d), s.get("best_stable")),
                     dagger(fmt(s["polished_min"], d), s.get("polished_best_stable")),
                     fmt(s.get("paper_mean"), d), fmt(s.get("paper_std"), d),
                     fmt(s.get("rel_mean_pct"), 3)]
            body.append(" & ".join(cells) + r" \\")
        if k < len(order) - 1:
            body.append(r"\addlinespace")
    header = [r" & & \multicolumn{4}{c}{This study} & \multicolumn{2}{c}{Paper (Table III)} & \\",
              r"\cmidrule(lr){3-6}\cmidrule(lr){7-8}",
              r"Process & Alg. & mean $J$ & std $J$ & best $J$ & polished $J$ & mean $J$ & std $J$ "
              r"& $\Delta$mean (\%) \\"]
    cap = ("Consistency of the EAs: mean and sample standard deviation of the best $J$ over the "
           "runs, the best run, and the best polished $J$ over that algorithm's runs (this study), beside the "
           "paper's Table III; $\\Delta$mean is the relative difference of our mean from the paper's"
           + ("; our best and polished $J$ are over the runs whose closed loop is stable" if summary.get("stable_best")
              else "") + "." + (_DAGGER_NOTE if unstable else ""))
    return table(cap, "tab:consistency", "llrrrrrrr", header, body, size=r"\footnotesize")


def _speed_table(comp, stats) -> str:
    body = []
    order = [p for p in stats["order"] if p in comp]
    for k, p in enumerate(order):
        c = comp[p]
        d = j_decimals([c["J_opt"]])
        for j, (a, x) in enumerate(c["algorithms"].items()):
            runs = len(next(iter(x["at"].values()))["values"]) if x["at"] else 0
            cells = [tex_escape(p) if j == 0 else "", ALG_LABEL[a]]
            for tol in c["tols"]:
                r = x["reach"][tol]
                cells.append((fmt(r["median"], 0) if r["median"] is not None else DASH)
                             + (rf"\rlap{{$^{{{r['reached']}/{runs}}}$}}" if r["reached"] < runs else ""))
            for b in COMPARISON_BUDGETS:
                v = x["at"].get(b)
                if v is None:
                    cells += [DASH, DASH]
                elif v["mean"] is None:
                    cells += [rf"\multicolumn{{2}}{{c}}{{{v['feasible']} of {runs} stable}}"]
                else:
                    cells += [fmt(v["mean"], d), fmt_sig(v["std"], 2, sci_below=1e-3)]
            body.append(" & ".join(cells) + r" \\")
        if k < len(order) - 1:
            body.append(r"\addlinespace")
    header = [r" & & \multicolumn{2}{c}{evaluations to} & " + " & ".join(
                  rf"\multicolumn{{2}}{{c}}{{after {b}}}" for b in COMPARISON_BUDGETS) + r" \\",
              r"\cmidrule(lr){3-4}" + "".join(rf"\cmidrule(lr){{{5 + 2 * q}-{6 + 2 * q}}}"
                                               for q in range(len(COMPARISON_BUDGETS))),
              r"Plant & Alg. & 1\,\% & 0.1\,\% & " + " & ".join(["mean $J$ & std"] * len(COMPARISON_BUDGETS))
              + r" \\"]
    cap = ("Evaluations to reach the optimum: from the runs' stored convergence histories, the median "
           "number of cost evaluations the runs of each algorithm needed for their best $J$ to come within "
           "1\\,\\% and 0.1\\,\\% of the plant's polished optimum $J^*$ (superscript: how many runs got "
           "there, when not all), and the mean and sample standard deviation of the best $J$ after 1000, "
           "2000 and 8000 evaluations (``$k$ of $n$ stable'': only $k$ runs had found a stabilizing "
           "controller by then). At the full budget the algorithms tie; this is where they differ.")
    return table(cap, "tab:speed", "ll" + "r" * (2 + 2 * len(COMPARISON_BUDGETS)), header, body, size=r"\footnotesize")


def _rga_table(rgas) -> str:
    body = []
    plants = [p for p in rgas]
    for k, p in enumerate(plants):
        ours = np.array(rgas[p])
        cells = [tex_escape(paper.PLANT_NAMES.get(p, p)), "this study"] + [fmt(v, 4) for v in ours.ravel()]
        if p in paper.RGA:
            ref = paper.rga(p)
            cells.append(fmt(float(np.max(np.abs(ours - ref))), 6))
            body.append(" & ".join(cells) + r" \\")
            body.append(" & ".join(["", f"paper, eq.~({paper.RGA_EQUATION[p]})"]
                                   + [fmt(v, 4) for v in ref.ravel()] + [""]) + r" \\")
        else:
            body.append(" & ".join(cells + [DASH]) + r" \\")
        if k < len(plants) - 1:
            body.append(r"\addlinespace")
    header = [r"Process & Source & $\lambda_{11}$ & $\lambda_{12}$ & $\lambda_{21}$ & $\lambda_{22}$ "
              r"& $\max|\Delta\lambda|$ \\"]
    cap = ("Relative gain arrays $G_p(0) \\otimes (G_p(0)^{-1})^T$ from our plant models, beside the "
           "paper's equations (7)--(10); $\\max|\\Delta\\lambda|$ is the largest absolute difference "
           "from the paper's four-decimal values.")
    return table(cap, "tab:rga", "llrrrrr", header, body)


def _fidelity_table(fid) -> str:
    body = []
    plants = list(fid)
    for k, p in enumerate(plants):
        d = j_decimals(list(fid[p].values()))
        for j, a in enumerate(paper.ALGORITHMS):
            J = fid[p][a]
            pm = paper.j_mean(p, a)
            fl = fidelity_floor(p, a)
            cells = [tex_escape(paper.PLANT_NAMES[p]) if j == 0 else "", ALG_LABEL[a], fmt(J, d), fmt(pm, d),
                     fmt(rel_pct(J, pm), 4), fmt(fl, d), fmt(100.0 * (fl - J) / fl, 2) if J < fl else ""]
            body.append(" & ".join(cells) + r" \\")
        if k < len(plants) - 1:
            body.append(r"\addlinespace")
    header = [r"Process & Alg. & $J$(paper gains), our cost & paper mean $J$ & $\Delta$ (\%) & floor $J$ "
              r"& below floor (\%) \\"]
    cap = ("Fidelity of our cost: the paper's twelve gain sets (Tables I and II) evaluated by our "
           "discretized closed loop, against the paper's Table III mean for the same plant and "
           "algorithm; $\\Delta$ is the relative difference. The paper's gains are its best run of "
           f"{paper.RUNS}, whose $J$ can lie at most $(n-1)/\\sqrt{{n}}\\,s = {FLOOR_FACTOR:.3f}\\,s$ "
           "below the mean ($n$ runs, sample standard deviation $s$ of Table III): floor $J$. A value "
           "below the floor is a mismatch between our cost and the paper's that the choice of run "
           "cannot explain; the last column gives it relative to the floor.")
    return table(cap, "tab:fidelity", "llrrrrr", header, body)


def _runs_table(records, summary) -> str:
    lines = [r"% generated by toolkit.report.paper -- do not edit", r"{\footnotesize",
             r"\begin{longtable}{llrrrrlrr}",
             r"\caption{Every unit of the study: the EA's best $J$, the polished $J$, the spectral radius "
             r"$\rho$ of the sampled closed loop at the polished gains, Ipopt's return status and iterations, "
             r"and the unit's wall time; $^\dagger$: closed loop unstable (Nyquist criterion, as recorded).}"
             r"\label{tab:runs}\\",
             r"\toprule",
             r"Plant & Alg. & Run & EA $J$ & polished $J$ & $\rho$ & Ipopt status & it. & time (s) \\",
             r"\midrule", r"\endfirsthead",
             r"\toprule",
             r"Plant & Alg. & Run & EA $J$ & polished $J$ & $\rho$ & Ipopt status & it. & time (s) \\",
             r"\midrule", r"\endhead",
             r"\bottomrule", r"\endfoot"]
    for p in summary["order"]:
        rs = [r for r in records if r["plant"] == p]
        d = j_decimals([as_float(r["J_polished"]) for r in rs])
        for r in sorted(rs, key=lambda r: (ALGORITHMS.index(r["algorithm"]), r["run"])):
            pol = r.get("polish", {})
            it = pol.get("iterations")
            cells = [p, ALG_LABEL[r["algorithm"]], str(r["run"]), dagger(fmt(as_float(r["J"]), d), r.get("stable_ea")),
                     dagger(fmt(as_float(r["J_polished"]), d), r.get("stable")), fmt(r.get("spectral_radius"), 6),
                     tex_escape(pol.get("status", "")).replace(r"\_", r"\_\allowbreak "),
                     str(it) if it is not None else DASH, fmt(r.get("wall_time", {}).get("total"), 1)]
            lines.append(" & ".join(cells) + r" \\")
    lines += [r"\end{longtable}", "}", ""]
    return "\n".join(lines)


def _plants_table(plants) -> str:
    body = []
    for p, pl in plants.items():
        if pl.shape != (2, 2):
            continue
        cells = [tex_escape(paper.PLANT_NAMES.get(p, pl.name)) + f" ({p})"]
        cells += [element_tex(pl[i, j]) for i in range(2) for j in range(2)]
        cells += [f"{pl.horizon:g}" if pl.horizon else DASH, tex_escape(pl.time_unit)]
        body.append(" & ".join(cells) + r" \\[6pt]")
    header = [r"Process & $g_{11}(s)$ & $g_{12}(s)$ & $g_{21}(s)$ & $g_{22}(s)$ & $T$ & unit \\"]
    cap = ("The four plants as simulated (the paper's equations (2)--(5)), from the package's catalogue, "
           "with the horizon $T$ of the cost integral.")
    return table(cap, "tab:plants", "lllllrl", header, body)


def _settings_table(records) -> str:
    body = []
    for a in ALGORITHMS:
        opts = next((r.get("ea_options") for r in records if r["algorithm"] == a and r.get("ea_options")), None)
        if not opts:
            continue
        items = [f"{tex_escape(k)} = {tex_escape(_opt(v))}" for k, v in opts.items() if k not in ("budget", "target")]
        body.append(rf"{ALG_LABEL[a]} & \parbox[t]{{0.78\linewidth}}{{\raggedright {', '.join(items)}}} \\")
        body.append(r"\addlinespace")
    # the settings the runs used (one row per distinct set: the decay of "settle" depends on T)
    pols = list(dict.fromkeys(tuple(polish_settings(r).items()) for r in records))
    for pol in pols:
        body.append(r"Ipopt polish & \parbox[t]{0.78\linewidth}{\raggedright "
                    + ", ".join(f"{tex_escape(k)} = {tex_escape(_opt(v))}" for k, v in pol) + r"} \\")
    body.append(r"Ipopt & " + _recorded(records, "ipopt") + r" \\")
    body.append(r"Ipopt linear solver & " + _recorded(records, "ipopt_linear_solver") + r" \\")
    header = [r"Algorithm & settings (as recorded in the result files) \\"]
    return table("Settings of the optimizers, read back from the result files.", "tab:settings", "ll",
                  header, body)


def _recorded(records, key) -> str:
    """The distinct ``versions[key]`` of ``records``, as recorded, or "not recorded"."""
    seen = dict.fromkeys(str(r["versions"][key]) for r in records if r.get("versions", {}).get(key))
    return ", ".join(tex_escape(v) for v in seen) if seen else "not recorded"


def _opt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)



#: Significant digits of a worst-case J (an estimate over sampled corners, not a cost to compare
#: to the optimum digit by digit).
WORST_SIG = 4


def _worst_stable(a: dict) -> float:
    """The stable-only worst J of analyze's record (nan: no stable corner)."""
    v = a["J_worst_stable_20pct"]
    return math.nan if v is None else float(v)


def _worst_cell(a: dict, math_mode: bool = True) -> str:
    """The stable-only worst J, :data:`WORST_SIG` significant digits (a dash if no corner is stable)."""
    return fmt_sig(_worst_stable(a), WORST_SIG, math_mode=math_mode)


def _robustness_table(summary, rob, timing, corner_params) -> str:
    body = []
    order = [p for p in summary["order"] if rob.get(p)]
    slow = False
    for k, p in enumerate(order):
        e = summary["plants"][p]
        d = sig_decimals([r["analysis"]["J"] for r in rob[p]])
        for j, r in enumerate(rob[p]):
            a = r["analysis"]
            tau = slowest_tau(a["spectral_radius"], e["step"])
            tcell = fmt(tau, 1)
            if tau is not None and tau > e["horizon"]:
                tcell, slow = rf"$\mathbf{{{tcell.strip('$')}}}$", True
            m = a["margins"] + [{}] * (2 - len(a["margins"]))
            cells = [tex_escape(p) if j == 0 else "", r["label"], fmt(a["J"], d),
                     "yes" if r["verdict"] else r"\textbf{no}", fmt(a["spectral_radius"], 6), tcell,
                     fmt(a["Lcm_db"], 2)]
            for mi in m[:2]:
                cells += [fmt(mi.get("gain_margin_db"), 2), fmt(mi.get("phase_margin_deg"), 1)]
            cells += [_worst_cell(a), str(a["worst_case_unstable"])]
            body.append(" & ".join(cells) + r" \\")
        if k < len(order) - 1:
            body.append(r"\addlinespace")
    pct = f"{100 * timing['rel']:g}"
    npar = sorted({corner_params[p] for p in order})
    corners_text = (f"$2^{{{npar[0]}}} = {2 ** npar[0]}$ corners" if len(npar) == 1
                    else "$2^p$ corners ($p$ perturbed parameters)")
    header = [r" & & & & & & & \multicolumn{2}{c}{loop 1} & \multicolumn{2}{c}{loop 2} & "
              rf"\multicolumn{{2}}{{c}}{{$\pm{pct}\,\%$}} \\",
              r"\cmidrule(lr){8-9}\cmidrule(lr){10-11}\cmidrule(lr){12-13}",
              r"Plant & Controller & $J$ & stable & $\rho$ & $\tau$ & $L_{cm}$ & GM & PM & GM & PM & "
              r"worst $J$ & unst. \\"]
    cap = ("Stability and robustness of the tabulated controllers (Tables~\\ref{tab:gains1}--\\ref{tab:gains2}): "
           "the best run of each algorithm (EA gains), the polished optimum and the paper's gain sets. "
           "$J$: nominal cost; stable: closed-loop verdict (Nyquist criterion with exact delays; for our "
           "controllers as recorded by the study); $\\rho$: spectral radius of the sampled closed loop at the "
           "study step $h$ and $\\tau = -h/\\ln\\rho$ its slowest time constant (plant time unit"
           + ("; bold: longer than the horizon $T$, the cost does not see that mode settle" if slow else "")
           + "); $L_{cm}$: Luyben's biggest log modulus (dB); GM (dB) and PM (degrees): gain and phase margins "
           "of each loop with the other loop closed; worst $J$: the largest $J$ of the closed-loop stable "
           f"models among {timing['corners']} corners drawn at random (seed {timing['seed']}) from the "
           f"{corners_text} of every plant gain and delay off by $\\pm{pct}\\,\\%$ ({WORST_SIG} significant "
           f"digits, to the unit from $10^{WORST_SIG}$; a dash if none is stable), and unst.: how many of those corners are unstable, left out "
           "of the worst $J$ (an unstable loop's finite-horizon $J$ measures its divergence by $T$, not its "
           "performance).")
    return table(cap, "tab:robustness", "llrlrrrrrrrrr", header, body, size=r"\footnotesize")



def _convergence_figure(summary, records, out: Path) -> Path:
    """One figure, one panel per plant, one legend: the relative excess ``J/J* - 1`` of the best J
    found over the cost evaluations (median line and min-max band over the runs of each
    algorithm; a run before its first stabilizing point is not drawn), and the paper's best
    Table III mean on the same scale, so that it and the optimum (0, the bottom) are told apart."""
    import warnings

    import matplotlib.pyplot as plt

    from ..optimize.stable_cost import PRESUMED_UNSTABLE
    order = summary["order"]
    ncol = 2 if len(order) > 1 else 1
    nrow = -(-len(order) // ncol)
    with style():
        fig, axes = plt.subplots(nrow, ncol, figsize=(6.3, 2.3 * nrow + 0.5), squeeze=False)
        for k, p in enumerate(order):
            ax = axes[k // ncol, k % ncol]
            e = summary["plants"][p]
            Jopt = e["optimum"]["J"]
            floor = 1e-9
            for a in e["algorithms"]:
                hists = [r["history"] for r in records if r["plant"] == p and r["algorithm"] == a and r.get("history")]
                if not hists:
                    continue
                grid = np.unique(np.concatenate([np.asarray(h, dtype=float).reshape(-1, 2)[:, 0] for h in hists]))
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    curves = np.array([step_curve(h, grid) for h in hists])
                    curves = np.where(curves < PRESUMED_UNSTABLE, curves, np.nan)
                    rel = np.maximum(curves / Jopt - 1, floor)
                    med, lo, hi = np.nanmedian(rel, axis=0), np.nanmin(rel, axis=0), np.nanmax(rel, axis=0)
                ax.fill_between(grid, lo, hi, color=COLORS[a], alpha=0.18, lw=0, step="post")
                ax.step(grid, med, where="post", color=COLORS[a], label=f"{ALG_LABEL[a]} (median and range)")
            if p in paper.TABLE3:
                pb = min(m for m, _ in paper.TABLE3[p].values())
                ax.axhline(max(pb / Jopt - 1, floor), color="#d62728", ls="-.", lw=1.0,
                           label="paper's best Table III mean")
            ax.set_yscale("log")
            ax.set_ylim(floor, None)
            ax.set_title(f"{e['name']} ({p}); $J^* = {Jopt:.7g}$")
            ax.set_xlabel("cost evaluations")
            ax.set_ylabel(r"$J/J^* - 1$")
        for k in range(len(order), nrow * ncol):
            axes[k // ncol, k % ncol].set_visible(False)
        h, lab = [], []
        for ax in axes.ravel():
            for hh, ll in zip(*ax.get_legend_handles_labels()):
                if ll not in lab:
                    h.append(hh)
                    lab.append(ll)
        fig.legend(h, lab, loc="lower center", ncol=4, bbox_to_anchor=(0.5, -0.005))
        return finish(fig, out / "convergence.pdf", rect=(0, 0.06, 1, 1))


def _figures_tex(summary, have_conv) -> str:
    lines = [r"% generated by toolkit.report.paper -- do not edit"]
    if have_conv:
        lines += figure_env(["generated/convergence.pdf"],
                            r"Convergence: the relative excess $J/J^* - 1$ of the best $J$ found over the cost "
                            r"evaluations, median (line) and min--max band (shaded) over the runs of each "
                            r"algorithm, against the plant's polished optimum $J^*$ (the bottom of each panel, "
                            r"$10^{-9}$); a run is drawn from its first stabilizing point on. Dash-dotted: the "
                            r"paper's best Table~III mean on the same scale.", "fig:convergence")
    return "\n".join(lines)


# ================================================================== render: summary files
def _summary_csv(records) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    ng = max(len(r["gains"]) for r in records)
    w.writerow(["plant", "algorithm", "run", "seed", "budget", "nfev", "J", "J_polished", "polish_status",
                "polish_iterations", "wall_time_s"] + [f"gain{i + 1}" for i in range(ng)]
               + [f"polished_gain{i + 1}" for i in range(ng)])
    for r in records:
        w.writerow([r["plant"], r["algorithm"], r["run"], r["seed"], r["budget"], r["nfev"],
                    repr(as_float(r["J"])), repr(as_float(r["J_polished"])), r.get("polish", {}).get("status"),
                    r.get("polish", {}).get("iterations"), f"{r.get('wall_time', {}).get('total', 0.0):.3f}"]
                   + [repr(float(g)) for g in r["gains"]] + [""] * (ng - len(r["gains"]))
                   + [repr(float(g)) for g in r["polished_gains"]] + [""] * (ng - len(r["gains"])))
    return buf.getvalue()


def _summary_json(s: dict, files: list[str]) -> dict:
    """What ``summary.json`` holds: the run statistics, the inputs and the files written."""
    out = dict(s["stats"])
    out.update(fidelity=s["fidelity"], rga=s["rga"], meta=s["meta"], files=sorted(files + ["summary.json"]),
               robustness={p: [{k: r[k] for k in ("label", "kind", "source", "gains", "stable", "verdict")}
                               | {"analysis": {k: v for k, v in r["analysis"].items() if k != "seconds"}}
                               for r in rows] for p, rows in s["robustness"].items()},
               robustness_timing=s["timing"])
    return out


# ================================================================== render
def render(s: dict, records: list[dict], plants: dict, out, *, figures: bool = True, executor=None) -> dict:
    """Write the paper section's files into ``out`` from :func:`summarize`'s data.

    Parameters
    ----------
    s : dict
        :func:`summarize`'s result.
    records : list of dict
        The unit records it was made from (the runs table, the CSV, the convergence figures).
    plants : dict
        ``{plant key: toolkit.Plant}`` of the study's plants (the plants table).
    out : path
        The generated folder (created if needed; its files are overwritten).
    figures : bool
        Also draw the PDF figures.
    executor : concurrent.futures.Executor, optional
        Draw the figures there, in parallel (:func:`toolkit.report.figures.draw_all`; the
        same files).

    Returns
    -------
    dict
        What ``summary.json`` holds (the run statistics, the inputs and ``files``, the names written).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stats, rob, timing = s["stats"], s["robustness"], s["timing"]
    fid = s["fidelity"]
    files = {
        "table1.tex": _gain_table(stats, 1),
        "table2.tex": _gain_table(stats, 2),
        "table3.tex": _table3(stats),
        "rga.tex": _rga_table(s["rga"]),
        "speed.tex": _speed_table(s["comparison"], stats),
        "fidelity.tex": _fidelity_table(fid) if fid else "% generated: no paper plant in the study\n",
        "runs.tex": _runs_table(records, stats),
        "plants.tex": _plants_table(plants),
        "settings.tex": _settings_table(records),
        "numbers.tex": _numbers_tex(s),
        "robustness.tex": (_robustness_table(stats, rob, timing, s["corner_params"]) if rob
                           else "% generated: no robustness figures\n"),
        "summary.csv": _summary_csv(records),
    }
    have_conv = set()
    written = []
    pending = None
    if figures:
        if executor is None:
            written += draw_all([(_convergence_figure, (stats, records))], out)
        else:  # drawn while the engineering figures are
            pending = submit_figure(executor, _convergence_figure, (stats, records))
        have_conv.update(stats["order"])
    files["figures.tex"] = _figures_tex(stats, have_conv) if figures else "% generated: no figures\n"
    if s.get("engineering"):
        eng_files, eng_figs = render_engineering(s["engineering"], stats["order"], plants, out,
                                                 rob=rob, figures=figures, executor=executor)
        files.update(eng_files)
        written += eng_figs
    else:
        files.update({f: "% generated: no engineering figures\n" for f in ENGINEERING_FILES})
    if pending is not None:
        written.insert(0, write_figure(pending, out))
    for name, text in files.items():
        write_text(out / name, text)
    summary = _summary_json(s, written + list(files))
    atomic_write_json(out / "summary.json", summary)
    return summary


# ================================================================== entry point
def generate(results_dir, report_dir, *, meta: dict | None = None, figures: bool = True,
             robustness: bool = True, engineering: bool = True, executor=None) -> dict:
    """Write every generated file of the paper section for the study in ``results_dir`` into
    ``report_dir``: read the stores, :func:`summarize`, :func:`render`.

    Parameters
    ----------
    results_dir : path
        The study's ``out_dir`` (``<plant>/<algorithm>-<run>.json`` and, optionally, ``study.json``).
    report_dir : path
        Created if needed; its files are overwritten.
    meta : dict, optional
        Study facts not in the unit files (``wall_time``, ``jobs``, ``quick``);
        default ``results_dir/study.json``.
    figures : bool
        Also draw the PDF figures.
    robustness : bool
        Also write ``robustness.tex``: stability and robustness figures of the tabulated
        controllers (:data:`ROB_CORNERS` sampled corners, :data:`ROB_CORNERS_QUICK` when
        ``meta["quick"]``), as the study stored them in ``results_dir/ROB_FILE``
        (:func:`toolkit.study.tabulated.run_robustness`).
    engineering : bool
        Also write the engineering tables and figures (the controllable part of J, metrics,
        interaction, disturbances, frequency domain) from the study's engineering phase
        (:func:`toolkit.study.engineering.run_engineering`); without, placeholders.
    executor : concurrent.futures.Executor, optional
        Draw the figures there, in parallel (e.g. the study's workers,
        :meth:`toolkit.study.runner.Runner.workers`); the files are the same.

    Returns
    -------
    dict
        The summary written to ``summary.json``, with ``files`` listing what was written.
    """
    from ..plants.registry import load_plant
    results_dir = Path(results_dir)
    records = load_results(results_dir)
    if not records:
        raise FileNotFoundError(f"no result files under {results_dir / 'results'}")
    if meta is None:
        meta = read_unit(results_dir / "study.json") or {}
    stats = run_statistics(records, stable_best=True)
    steps = {p: stats["plants"][p]["step"] for p in stats["order"]}
    horizons = {p: stats["plants"][p]["horizon"] for p in stats["order"]}
    fid, rgas = read_paper_inputs(results_dir, stats["order"], steps, horizons)
    rob, timing = {}, None
    if robustness:
        corners = ROB_CORNERS_QUICK if meta.get("quick") else ROB_CORNERS
        rob, timing = _robustness(stats, results_dir, corners=corners, meta=meta)
    plants = {p: load_plant(p) for p in stats["order"]}
    s = summarize(records, meta=meta, fidelity=fid, rga=rgas, robustness=rob, timing=timing,
                  corner_params={p: corner_parameters(pl) for p, pl in plants.items()},
                  engineering=read_engineering(results_dir, records) if engineering else None)
    return render(s, records, plants, report_dir, figures=figures, executor=executor)


def main(argv=None) -> int:
    return section_main(argv, "python -m toolkit.report.paper", __doc__, generate)


if __name__ == "__main__":
    raise SystemExit(main())
