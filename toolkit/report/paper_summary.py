"""The paper section's data: the report's inputs read from the study's stores and
:func:`summarize`, a pure function of the records and stores (plain data out, no I/O, no LaTeX),
which :mod:`toolkit.report.paper` renders and :mod:`toolkit.report.paper_numbers` turns into
``numbers.tex`` macros.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..plants import paper as paper
from ..study import ALGORITHMS
from ..study.tabulated import ROB_REL, ROB_SEED
from ..study.tuning_study import convergence_comparison
from .latex import ALG_LABEL, fmt, j_decimals
from .records import cost_float, rel_pct, run_statistics, slowest_tau

__all__ = ["summarize", "read_robustness", "fidelity_floor", "FLOOR_FACTOR", "CONVERGED"]

# ================================================================== the report's inputs
# (every figure is computed and stored by a phase of the reproduce study: the robustness figures of
# the tabulated controllers by toolkit.study.tabulated; the paper's gains by our cost, the RGAs and
# the step responses by toolkit.study.paper_inputs; they enter summarize() and render() as inputs)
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


def read_robustness(summary, results_dir: Path, *, corners: int, seed: int = ROB_SEED,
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
    the same EA and polished J to the decimals of the runs table (``runs.tex``)."""
    rel, same = [], 0
    for p in stats["order"]:
        rs = [r for r in records if r["plant"] == p]
        d = j_decimals([cost_float(r["J_polished"]) for r in rs])
        for r in rs:
            J, Jp = cost_float(r["J"]), cost_float(r["J_polished"])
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
