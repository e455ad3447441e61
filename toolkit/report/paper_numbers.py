"""The paper section's ``numbers.tex``: a ``\\newcommand`` macro for every number the report's
text quotes and the ``\\newif`` conditionals its prose branches on, from
:func:`toolkit.report.paper_summary.summarize`'s data.
"""

from __future__ import annotations

import math

from ..plants import paper as paper
from ..study import ALGORITHMS
from ..study.tuning_study import COMPARISON_BUDGETS
from .engineering import engineering_macros
from .latex import ALG_LABEL, DASH, Macros, fmt_g, fmt_sig, fmt_text, j_decimals, macro_name, tex_escape
from .paper_summary import FLOOR_FACTOR
from .records import NEAR

__all__ = ["numbers_tex", "worst_cell", "WORST_SIG"]

#: Significant digits of a worst-case J (an estimate over sampled corners, not a cost to compare
#: to the optimum digit by digit).
WORST_SIG = 4


def worst_stable(a: dict) -> float:
    """The stable-only worst J of analyze's record (nan: no stable corner)."""
    v = a["J_worst_stable_20pct"]
    return math.nan if v is None else float(v)


def worst_cell(a: dict, math_mode: bool = True) -> str:
    """The stable-only worst J, :data:`WORST_SIG` significant digits (a dash if no corner is stable)."""
    return fmt_sig(worst_stable(a), WORST_SIG, math_mode=math_mode)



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
        m["JworstOpt" + P] = worst_cell(pol, math_mode=False) if pol else DASH
        m["JworstFactorOpt" + P] = (fmt_sig(worst_stable(pol) / pol["J"], 3, math_mode=False)
                                    if pol and math.isfinite(worst_stable(pol)) else DASH)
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


def numbers_tex(s: dict) -> str:
    eng = engineering_macros(s["engineering"], s["stats"]["order"]).lines() if s.get("engineering") else []
    return "\n".join([r"% generated by toolkit.report.paper -- do not edit",
                      r"% every number the report's text quotes; \providecommand so that a re-\input is harmless",
                      *_numbers(s).lines(), *eng]) + "\n"
