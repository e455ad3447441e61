"""The report section "Analysis beyond the paper", generated from ``studies/analysis.py``'s results.

:func:`generate` reads the analysis results folder (``results-analysis/``):

``<plant>/<algorithm>-<run>.json``
    One run of the statistics study (GA, ES, CA, DE, CMA-ES): final J,
    gains, convergence history, Nyquist verdict.
``robustness/<plant>-<method>.json``
    One tuned controller per plant and method: J, stability (sampled
    spectral radius and Nyquist), Luyben's L_cm, per-loop margins, worst J
    under +-20 % plant errors.
``analysis.json``
    The run's settings and wall times.
``report-inputs.json``
    The study's report-inputs phase (:mod:`toolkit.study.analysis_inputs`): the Nyquist
    verdicts of the paper's gain sets, the best Nyquist-stable J of the paper study's runs
    (``results/``, polished costs included: part of the best cost known of each plant) and
    the corners that flip the sign of ``det G(0)``.

:func:`summarize` turns them into plain data and
:func:`render` writes into ``out_dir`` (``report/generated/analysis/``, every file generated):

``macros.tex``
    The macros of every number and label the section's text quotes (``\\An...``) and the
    ``\\newif`` conditionals of its variants (claim confirmed or corrected, fragile or robust
    controllers, CMA-ES stops, quick run, ...).
``controllers.tex``, ``stats.tex``, ``pairs.tex``, ``figures.tex``
    One comparison table per plant (J, stability, spectral radius, L_cm, GM/PM per loop,
    worst-case J) and the gains of every method with the same stability and robustness
    columns; the statistics table (median, IQR, min, max, mean, std, success rate, unstable
    runs); the Holm-corrected pairwise Mann--Whitney table; the figure environments.
``<plant>-box.pdf``, ``<plant>-convergence.pdf``
    Final J per algorithm (box plot with the runs as points) and best J
    versus evaluations (median and interquartile band), both as the relative
    excess over the best known J on a log scale (vector PDF).
``analysis-summary.json``
    The statistics, the controllers and the claims as data.

The prose, the two claim verdicts included, is LaTeX: ``report/analysis-section.tex``, which
``report/report.tex`` inputs after ``macros.tex`` when the study has run.

Non-finite floats are stored in the JSON files as the strings ``"inf"``,
``"-inf"`` and ``"nan"`` (:func:`toolkit.study.store.encode`), so that an
infinite gain margin or a diverging run's cost survives the round trip.
Table helpers and number formatting come from :mod:`toolkit.report.latex`, the figure style
from :mod:`toolkit.report.figures`, the JSON codec from :mod:`toolkit.report.records`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..plants import paper as paper
from .figures import COLORS, drawing, figure_env, finish, style, write_text
from .latex import (ALG_LABEL, DASH, Macros, fmt, fmt_g, fmt_p, fmt_sig, fmt_text, j_decimals, macro_name, sci,
                    table, tex_escape)
from .records import corner_parameters
from ..study.store import as_float, decode  # the study stores' JSON codec and float coercion
from ..study.analysis_study import ALGORITHMS
from ..study.analysis_inputs import read_inputs  # the checks the analysis study's report-inputs phase stored
from ..analysis.statistics import ALPHA, PAPER_EAS, SUCCESS_TOL, best_known, study_statistics

__all__ = ["generate", "summarize", "render", "load_analysis", "LABEL", "METHOD_ORDER", "ALGORITHM_ORDER"]

#: Statistics-study optimizers (the study's own list) and comparison methods, in report order.
ALGORITHM_ORDER = ALGORITHMS
METHOD_ORDER = ("ga", "es", "ca", "polished", "zn", "blt", "de", "cmaes", "paper_ca")
LABEL = {**ALG_LABEL, "de": "DE", "cmaes": "CMA-ES", "zn": "ZN", "blt": "BLT", "paper_ca": "Paper CA"}
#: Letters-only names of the methods inside macro names.
MACRO = {"ga": "GA", "es": "ES", "ca": "CA", "polished": "Polished", "zn": "ZN", "blt": "BLT", "de": "DE",
         "cmaes": "CMAES", "paper_ca": "PaperCA"}
PALETTE = {**COLORS, "de": "#d62728", "cmaes": "#9467bd", "zn": "#8c564b", "blt": "#e377c2",
           "paper_ca": "#7f7f7f"}
#: Relative excess over the best known J: plotted floor and ceiling (log axis).
FLOOR = 1e-15
CEIL = 1e6
GRAPHICS_PREFIX = "generated/analysis/"


# ====================================================================== loading
def load_analysis(analysis_dir) -> tuple[list[dict], list[dict]]:
    """``(statistics records, robustness records)`` of an analysis results folder."""
    from ..study import read_unit
    root = Path(analysis_dir)
    stats, rob = [], []
    for path in sorted(root.glob("*/*.json")):
        rec = read_unit(path)
        if rec is None:
            continue
        rec = decode(rec)
        if rec.get("kind") == "statistics" and path.parent.name != "robustness":
            stats.append(rec)
        elif rec.get("kind") == "robustness":
            rob.append(rec)
    stats.sort(key=lambda r: (_porder(r["plant"]), _aorder(r["algorithm"]), int(r["run"])))
    rob.sort(key=lambda r: (_porder(r["plant"]), METHOD_ORDER.index(r["method"]) if r["method"] in METHOD_ORDER else 99))
    return stats, rob


def _porder(p):
    return (paper.PLANTS.index(p), p) if p in paper.PLANTS else (len(paper.PLANTS), p)


def _aorder(a):
    return ALGORITHM_ORDER.index(a) if a in ALGORITHM_ORDER else len(ALGORITHM_ORDER)


def _corner_parameters(plant_key) -> int:
    """:func:`toolkit.report.records.corner_parameters` of a catalogue plant."""
    from ..plants.registry import load_plant
    return corner_parameters(load_plant(plant_key))


# ====================================================================== formatting
def _rel_excess(J, best):
    """``(J - best) / |best|`` (None when either is missing; ``inf`` for an infinite J)."""
    if J is None or best is None or not math.isfinite(best) or best == 0:
        return None
    J = float(J)
    return math.inf if math.isinf(J) else (J - best) / abs(best)


def _pct(x) -> str:
    return DASH if x is None else f"{100 * x:.0f}"


def _yesno(v) -> str:
    return DASH if v is None else ("yes" if v else r"\textbf{no}")


def _plant_name(p, e=None) -> str:
    return tex_escape(paper.PLANT_NAMES.get(p, p))


# ====================================================================== tables
def _comparison_table(p, rob, dec, corners_text) -> str:
    body, notes = [], []
    for r in rob:
        m = r["method"]
        ms = r.get("margins") or [{}, {}]
        cells = [LABEL.get(m, tex_escape(m)), fmt(r["J"], dec),
                 _yesno(r["stable"]) + ("" if r.get("agree", True) else r"$^\dagger$"),
                 fmt(r["spectral_radius"], 6), fmt(r["Lcm_db"], 2)]
        for k in range(2):
            mk = ms[k] if k < len(ms) else {}
            cells += [fmt(as_float(mk.get("gain_margin_db")), 2), fmt(as_float(mk.get("phase_margin_deg")), 1)]
        cells += [fmt_sig(r["worst_J"], 6, sci_digits=3), f"{r['worst_case_unstable']}/{r['worst_case_corners']}"]
        body.append(" & ".join(cells) + r" \\")
        notes.append(rf"{LABEL.get(m, tex_escape(m))}: {tex_escape(r.get('source', ''))}")
    header = [r" & & & & & \multicolumn{2}{c}{loop 1} & \multicolumn{2}{c}{loop 2} & \multicolumn{2}{c}{$\pm20\,\%$ plant errors} \\",
              r"\cmidrule(lr){6-7}\cmidrule(lr){8-9}\cmidrule(lr){10-11}",
              r"Method & $J$ & stable & $\rho$ & $L_{cm}$ (dB) & GM (dB) & PM ($^\circ$) & GM (dB) & PM ($^\circ$) "
              r"& worst $J$ & unst. \\"]
    cap = (rf"{_plant_name(p)} ({p}): every tuned controller, with its cost $J$, closed-loop stability "
           r"(Nyquist criterion with exact delays; $\rho$ is the spectral radius of the sampled closed loop, "
           r"stable below 1), Luyben's biggest log modulus $L_{cm}$, the gain and phase margin of each loop "
           rf"with the other loop closed, and the worst $J$ when every plant gain and delay is off by $\pm20\,\%$ "
           rf"({corners_text}; ``unst.'' counts the corners with an unstable loop).")
    note = ("Sources. " + "; ".join(notes) + r". $^\dagger$: the sampled and the Nyquist verdicts disagree."
            if notes else None)
    return table(cap, f"tab:analysis-{p}", "lrcrrrrrrrr", header, body, note=note, size=r"\footnotesize")


def _gains_table(plants, rob_by_plant) -> str:
    body = []
    for k, p in enumerate(plants):
        rs = rob_by_plant.get(p, [])
        for j, r in enumerate(rs):
            cells = [tex_escape(p) if j == 0 else "", LABEL.get(r["method"], tex_escape(r["method"]))]
            cells += [fmt(v, 4) for v in r["gains"]]
            cells += [_yesno(r["stable"]), fmt(r["Lcm_db"], 2), fmt_sig(r["worst_J"], 6, sci_digits=3)]
            body.append(" & ".join(cells) + r" \\")
        if k < len(plants) - 1 and rs:
            body.append(r"\addlinespace")
    header = [r"Plant & Method & $K_{p1}$ & $K_{i1}$ & $K_{d1}$ & $K_{p2}$ & $K_{i2}$ & $K_{d2}$ & stable "
              r"& $L_{cm}$ (dB) & worst $J$ \\"]
    cap = (r"Gains of every controller of Tables~\ref{tab:analysis-" + plants[0] + r"}ff., with their "
           r"stability, $L_{cm}$ and worst $J$ under $\pm20\,\%$ plant errors (same corners as there).")
    return table(cap, "tab:analysis-gains", "llrrrrrrcrr", header, body, size=r"\scriptsize")


def _stats_table(plants, stats, unstable) -> str:
    body = []
    for k, p in enumerate(plants):
        e = stats["plants"][p]
        algs = e["algorithms"]
        dec = j_decimals([algs[a]["median"] for a in algs] + [e["best_known"]])
        best_alg = e["best_median"]["algorithm"]
        for j, a in enumerate(algs):
            s = algs[a]
            lab = LABEL[a]
            if a == best_alg:
                lab = rf"\textbf{{{lab}}}"
            cells = [tex_escape(p) if j == 0 else "", lab, str(s["n"]), fmt(s["median"], dec),
                     fmt_g(_rel_excess(s["median"], e["best_known"])), fmt_g(s["iqr"]), fmt(s["min"], dec),
                     fmt(s["max"], dec), fmt(s["mean"], dec), fmt_g(s["std"]),
                     _pct(s["success_rate"]), f"{unstable[p][a]['unstable']}/{unstable[p][a]['runs']}"]
            body.append(" & ".join(cells) + r" \\")
        if k < len(plants) - 1:
            body.append(r"\addlinespace")
    header = [r"Plant & Alg. & runs & median $J$ & $\frac{\mathrm{median} - J^*}{J^*}$ & IQR & min $J$ & max $J$ "
              r"& mean $J$ & std $J$ & success (\%) & unstable \\"]
    cap = (r"Final $J$ of the statistics study: median, its relative excess over $J^*$, interquartile range, "
           r"extremes, mean and sample standard deviation over the runs of each optimizer (bold: lowest "
           r"median), the success rate (runs with a stable loop and a $J$ within \AnSuccessTol\,\% of $J^*$, "
           r"\AnBestKnownWord) and the runs whose final gains give an unstable closed loop (Nyquist). The "
           r"medians of one plant often agree to all the digits shown: the relative excess tells them apart.")
    return table(cap, "tab:analysis-stats", "llrrrrrrrrrr", header, body,
                  size=r"\scriptsize\setlength{\tabcolsep}{2.5pt}")


def _pairs_table(plants, stats) -> str:
    first = stats["plants"][plants[0]]["tests"]
    pairs = [(t["a"], t["b"]) for t in first]
    body = []
    for a, b in pairs:
        cells = [f"{LABEL[a]} -- {LABEL[b]}"]
        for p in plants:
            t = next((t for t in stats["plants"][p]["tests"] if (t["a"], t["b"]) == (a, b)), None)
            if t is None:
                cells += [DASH, DASH]
                continue
            pv = fmt_p(t["p_holm"])
            cells += [rf"\textbf{{{pv}}}" if t["significant"] else pv,
                      LABEL[t["better"]] if t["better"] else DASH]
        body.append(" & ".join(cells) + r" \\")
    header = [" & " + " & ".join(rf"\multicolumn{{2}}{{c}}{{{p}}}" for p in plants) + r" \\",
              "".join(rf"\cmidrule(lr){{{2 + 2 * k}-{3 + 2 * k}}}" for k in range(len(plants))),
              "Pair & " + " & ".join(r"$p_{\mathrm{Holm}}$ & better" for _ in plants) + r" \\"]
    cap = (r"Pairwise two-sided Mann--Whitney $U$ tests of the final $J$ (SciPy \texttt{mannwhitneyu}, normal "
           r"approximation with tie correction), $p$-values corrected by the Holm--Bonferroni method over "
           r"the \AnNumPairs{} pairs of each plant; bold: significant at $\alpha = \AnAlpha$, and ``better'' "
           r"names the optimizer whose runs rank lower (a dash: no significant difference). Uncorrected "
           r"$p$-values are in \texttt{analysis-summary.json}.")
    return table(cap, "tab:analysis-pairs", "l" + "rl" * len(plants), header, body, size=r"\footnotesize")


# ====================================================================== figures
def _excess(J, best):
    J = np.asarray(J, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        e = (J - best) / abs(best)
    e = np.where(np.isfinite(e), e, np.inf)
    return np.clip(e, FLOOR, np.inf)


def _ylim(values) -> tuple[float, float]:
    """Log-axis limits around the plotted relative excesses, the success threshold included."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    lo = min(float(v.min()) if v.size else SUCCESS_TOL, SUCCESS_TOL)
    hi = max(float(v.max()) if v.size else 1.0, 10 * SUCCESS_TOL)
    return max(FLOOR / 3, lo / 5), min(CEIL * 5, hi * 5)


def _box_figure(p, samples, best, out: Path, stable=None) -> Path:
    import matplotlib.pyplot as plt
    algs = list(samples)
    with style():
        fig, ax = plt.subplots(figsize=(3.1, 2.7))
        data, labels = [], []
        rng = np.random.default_rng(0)   # jitter of the points only
        for k, a in enumerate(algs):
            e = _excess(samples[a], best)
            off = int(np.sum(e > CEIL))
            shown = np.minimum(e, CEIL)
            data.append(shown)
            labels.append(LABEL[a] + (f"\n({off} off scale)" if off else ""))
            x = k + 1 + rng.uniform(-0.18, 0.18, e.size)
            ok = np.ones(e.size, bool) if stable is None else np.asarray(stable[a], dtype=bool)
            sel = (e <= CEIL) & ok
            ax.scatter(x[sel], shown[sel], s=5, color=PALETTE[a], alpha=0.55, lw=0, zorder=3)
            sel = (e <= CEIL) & ~ok
            if sel.any():
                ax.scatter(x[sel], shown[sel], s=10, marker="x", color="k", lw=0.6, zorder=4)
            if off:
                ax.scatter(x[e > CEIL], shown[e > CEIL], s=12, marker="^", color=PALETTE[a], zorder=3)
        ax.boxplot(data, widths=0.55, showfliers=False, medianprops={"color": "k", "lw": 1.2},
                   boxprops={"lw": 0.8}, whiskerprops={"lw": 0.8}, capprops={"lw": 0.8})
        ax.set_xticks(range(1, len(algs) + 1), labels, fontsize=6.5)
        ax.set_yscale("log")
        ax.axhline(SUCCESS_TOL, color="0.4", ls="--", lw=0.7)
        ax.text(len(algs) + 0.45, SUCCESS_TOL, "success", fontsize=5.5, color="0.3", va="bottom", ha="right")
        ax.set_ylim(*_ylim(np.concatenate(data) if data else np.array([])))
        ax.set_ylabel(r"$(J - J^*)/J^*$")
        ax.set_title(f"{paper.PLANT_NAMES.get(p, p)} ({p}), final $J$")
        return finish(fig, out / f"{p}-box.pdf")


def _curve(hist, grid) -> np.ndarray:
    """Best J so far at each evaluation count of ``grid``: NaN before the first generation,
    ``inf`` while nothing finite was found (unlike :func:`toolkit.report.paper._step_curve`, which
    maps both to NaN)."""
    h = np.asarray([[as_float(r[0]), as_float(r[1])] for r in hist], dtype=float).reshape(-1, 2)
    if h.size == 0:
        return np.full(grid.size, np.nan)
    h[~np.isfinite(h[:, 1]), 1] = np.inf
    idx = np.searchsorted(h[:, 0], grid, side="right") - 1
    return np.where(idx >= 0, h[np.clip(idx, 0, None), 1], np.nan)


def _convergence_figure(p, stat_recs, best, budget, out: Path) -> Path:
    import warnings

    import matplotlib.pyplot as plt
    with style():
        fig, ax = plt.subplots(figsize=(3.1, 2.9))
        shown = []
        for a in ALGORITHM_ORDER:
            hists = [r["history"] for r in stat_recs if r["algorithm"] == a]
            if not hists:
                continue
            grid = np.unique(np.concatenate([np.asarray(h, dtype=float).reshape(-1, 2)[:, 0] for h in hists]
                                            + [np.array([float(budget)])]))
            E = np.array([np.minimum(_excess(_curve(h, grid), best), CEIL * 10) for h in hists])
            E[np.isnan(np.array([_curve(h, grid) for h in hists]))] = np.nan
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                med = np.nanmedian(E, axis=0)
                lo, hi = np.nanpercentile(E, 25, axis=0), np.nanpercentile(E, 75, axis=0)
            shown.append(med[np.isfinite(med)])
            ax.fill_between(grid, lo, hi, color=PALETTE[a], alpha=0.16, lw=0, step="post")
            none = not any(math.isfinite(as_float(r["J"])) for r in stat_recs if r["algorithm"] == a)
            ax.step(grid, med, where="post", color=PALETTE[a],
                    label=f"{LABEL[a]} ({len(hists)} runs{', no finite J' if none else ''})")
        ax.axhline(SUCCESS_TOL, color="0.4", ls="--", lw=0.7)
        ax.set_yscale("log")
        ax.set_ylim(*_ylim(np.concatenate(shown) if shown else np.array([])))
        ax.set_xlim(0, budget)
        ax.set_xlabel("cost evaluations")
        ax.set_ylabel(r"best $(J - J^*)/J^*$ so far")
        ax.set_title(f"{paper.PLANT_NAMES.get(p, p)} ({p})")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=3, fontsize=6)
        return finish(fig, out / f"{p}-convergence.pdf")


# ====================================================================== summarize
def _count(recs, **match) -> int:
    return sum(1 for r in recs if all(r.get(k) == v for k, v in match.items()))


def summarize(stat_recs: list[dict], rob_recs: list[dict], *, meta: dict | None = None,
              paper_best: dict | None = None, paper_sets: dict | None = None, det_flips: dict | None = None,
              corner_params: dict | None = None) -> dict:
    """Everything the analysis section shows, as plain data (no I/O, no LaTeX).

    Parameters
    ----------
    stat_recs, rob_recs : list of dict
        The statistics and robustness records (:func:`load_analysis`), at least one statistics record.
    meta : dict, optional
        The run's settings and wall times (``analysis.json``: ``rel``, ``wall_time``, ``jobs``,
        ``quick``, ...).
    paper_best : dict, optional
        ``{plant: lowest J of a stable controller of the paper study}`` (``inf`` when none).
    paper_sets : dict, optional
        ``{plant: {algorithm: Nyquist verdict of the paper's gain set}}``.
    det_flips : dict, optional
        ``{plant: (corners where det G(0) changes sign, all corners)}`` of the ``+-rel`` perturbations.
    corner_params : dict, optional
        ``{plant: number of parameters the worst case perturbs}``.

    Returns
    -------
    dict
        Plain data: ``plants``, ``best`` / ``best_src`` (J* and where it comes from), ``samples``,
        ``stable_runs``, ``stats`` (:func:`toolkit.analysis.statistics.study_statistics`),
        ``unstable`` (run counts per plant and optimizer), ``rob_by_plant``, the settings, the
        timing, the CMA-ES stops and the facts behind the two claims (``claim1``, ``claim2``).
    """
    meta = meta or {}
    paper_best, paper_sets = paper_best or {}, paper_sets or {}
    det_flips, corner_params = det_flips or {}, corner_params or {}
    plants = sorted({r["plant"] for r in stat_recs}, key=_porder)
    rob_by_plant = {p: [r for r in rob_recs if r["plant"] == p] for p in plants}
    samples = {p: {a: [r["J"] for r in stat_recs if r["plant"] == p and r["algorithm"] == a]
                   for a in ALGORITHM_ORDER if any(r["plant"] == p and r["algorithm"] == a for r in stat_recs)}
               for p in plants}
    stable_runs = {p: {a: [r.get("nyquist_stable") is True for r in stat_recs
                           if r["plant"] == p and r["algorithm"] == a] for a in samples[p]} for p in plants}
    best, best_src = {}, {}
    for p in plants:
        cands = {"this study's runs": best_known([r["J"] for r in stat_recs
                                                  if r["plant"] == p and r.get("nyquist_stable") is True]),
                 "the paper study": paper_best.get(p, math.inf),
                 "the controllers of the comparison": best_known([r["J"] for r in rob_by_plant[p] if r["stable"]])}
        best[p] = min(cands.values())
        best_src[p] = min(cands, key=lambda k: cands[k])
    stats = study_statistics(samples, best, stable_by_plant=stable_runs)
    unstable = {p: {a: {"runs": _count(stat_recs, plant=p, algorithm=a),
                        "unstable": _count(stat_recs, plant=p, algorithm=a, nyquist_stable=False),
                        "unknown": _count(stat_recs, plant=p, algorithm=a, nyquist_stable=None),
                        "below_best": sum(1 for r in stat_recs if r["plant"] == p and r["algorithm"] == a
                                          and r.get("nyquist_stable") is not True and as_float(r["J"]) < best[p])}
                    for a in samples[p]} for p in plants}

    def unit_time(recs):
        return sum(as_float(r.get("wall_time", {}).get("total", 0)) for r in recs)

    cma_opts = next((r.get("options") for r in stat_recs if r["algorithm"] == "cmaes"), {}) or {}
    de_opts = next((r.get("options") for r in stat_recs if r["algorithm"] == "de"), {}) or {}
    # CMA-ES stops when one of cma's own termination criteria fires, possibly long before the budget
    cma_runs = [r for r in stat_recs if r["algorithm"] == "cmaes"]
    cma_stop = [r for r in cma_runs if str(r.get("message", "")).startswith("cma stopped")]
    pop = int(cma_opts.get("popsize", 0) or 0)
    first_gen = [r for r in cma_stop if pop and int(r["nfev"]) <= pop and not math.isfinite(as_float(r["J"]))]

    # claim 1: "all algorithms lead to stable controllers"
    ea_runs = [r for r in stat_recs if r["algorithm"] in PAPER_EAS]
    ea_unst = [r for r in ea_runs if r.get("nyquist_stable") is False]
    below = [r for r in stat_recs if r.get("nyquist_stable") is False and as_float(r["J"]) < best[r["plant"]]]
    unst_ctrl = [r for r in rob_recs if not r["stable"]]
    fragile = [r for r in rob_recs if r["worst_case_unstable"] > 0]
    ea_rows = [r for r in rob_recs if r["method"] in ("ga", "es", "ca", "paper_ca")]
    n_sets = sum(len(v) for v in paper_sets.values())
    n_sets_stable = sum(sum(v.values()) for v in paper_sets.values())
    ea_rows_stable = not any(not r["stable"] for r in ea_rows)
    claim1 = {"confirmed": (not ea_unst) and ea_rows_stable and n_sets_stable == n_sets,
              "paper_ea_runs": len(ea_runs), "unstable_paper_ea_runs": len(ea_unst),
              "unstable_paper_ea_runs_by_plant": {p: sum(1 for r in ea_unst if r["plant"] == p) for p in plants},
              "unstable_runs_all": sum(1 for r in stat_recs if r.get("nyquist_stable") is False),
              "below_best_unstable": len(below),
              "below_best_unstable_paper_eas": sum(1 for r in below if r["algorithm"] in PAPER_EAS),
              "unstable_controllers": [(r["method"], r["plant"]) for r in unst_ctrl],
              "disagreements": sum(1 for r in rob_recs if not r.get("agree", True)),
              "fragile_controllers": [(r["method"], r["plant"]) for r in fragile],
              "paper_ea_rows": len(ea_rows), "paper_ea_rows_stable": ea_rows_stable,
              "unstable_paper_ea_rows": sum(1 for r in ea_rows if not r["stable"]),
              "fragile_paper_ea_rows": sum(1 for r in ea_rows if r["worst_case_unstable"] > 0),
              "paper_sets": n_sets, "paper_sets_stable": n_sets_stable}

    # claim 2: "CA was the most effective"
    holds_on = stats["holds_on"]
    pen_on = stats.get("penalized_holds_on", [])
    have_ca = all(a in samples[p] for p in plants for a in PAPER_EAS)
    exc = [_rel_excess(stats["plants"][p]["algorithms"][a]["median"], best[p]) for p in plants for a in PAPER_EAS
           if a in stats["plants"][p]["algorithms"]]
    exc = [x for x in exc if x is not None]
    max_exc = max(exc) if exc else None
    claim2 = {"tested": have_ca, "confirmed": bool(have_ca and stats["claim_holds"]), "holds_on": holds_on,
              "lowest_median_on": [p for p in plants if stats["plants"][p]["verdict"]["lowest_median"]],
              "penalized_holds_on": pen_on, "penalized_same": set(pen_on) == set(holds_on),
              "max_median_excess": max_exc,
              "tiny_excess": bool(have_ca and max_exc is not None and max_exc < SUCCESS_TOL)}

    n_alg = len({r["algorithm"] for r in stat_recs})
    return {
        "plants": plants, "rob_by_plant": rob_by_plant, "samples": samples, "stable_runs": stable_runs,
        "best": best, "best_src": best_src, "stats": stats, "unstable": unstable, "paper_sets": paper_sets,
        "meta": meta, "quick": bool(meta.get("quick")),
        "runs": sorted({len(v) for s in samples.values() for v in s.values()}),
        "budgets": sorted({int(r["budget"]) for r in stat_recs}),
        "seeds0": sorted({int(r["seed0"]) for r in stat_recs}),
        "n_alg": n_alg, "num_runs": len(stat_recs), "num_controllers": len(rob_recs),
        "runs_of": {a: _count(stat_recs, algorithm=a) for a in ALGORITHM_ORDER},
        "unstable_of": {a: _count(stat_recs, algorithm=a, nyquist_stable=False) for a in ALGORITHM_ORDER},
        "paper_eas": [a for a in PAPER_EAS if any(r["algorithm"] == a for r in stat_recs)],
        "rel": as_float(meta.get("rel", 0.2)),
        "corner_modes": sorted({r["worst_case_mode"] for r in rob_recs}),
        "corner_params": corner_params.get(plants[0]),
        "corners": sorted({int(r["worst_case_corners"]) for r in rob_recs}),
        "corner_seeds": sorted({r["worst_case_seed"] for r in rob_recs if r.get("worst_case_seed") is not None}),
        "det_flips": {p: det_flips.get(p) for p in plants},
        "timing": {"wall": meta.get("wall_time"), "wall_statistics": meta.get("wall_time_statistics"),
                   "wall_robustness": meta.get("wall_time_robustness"), "jobs": meta.get("jobs"),
                   "statistics_computed": meta.get("statistics_computed"),
                   "robustness_computed": meta.get("robustness_computed"),
                   "statistics_units": unit_time(stat_recs), "robustness_units": unit_time(rob_recs)},
        "cma": {"options": cma_opts, "stopped": len(cma_stop), "first_generation": len(first_gen),
                "stopped_by_plant": {p: sum(1 for r in cma_stop if r["plant"] == p) for p in plants},
                "median_nfev": {p: (float(np.median([int(r["nfev"]) for r in cma_runs if r["plant"] == p]))
                                    if any(r["plant"] == p for r in cma_runs) else None) for p in plants}},
        "de": {"options": de_opts},
        "claim1": claim1, "claim2": claim2,
    }


# ====================================================================== render
def _corners_caption(modes) -> str:
    """How the worst case picked its corners, for the comparison tables' captions."""
    if modes == ["corners"]:
        return r"all \AnCornersTotal{} corners"
    if modes == ["sample"]:
        return (r"\AnCorners{} of the \AnCornersTotal{} corners drawn at random with seed "
                r"\AnCornerSeed{}, the same for every method")
    return r"\AnCorners{} corners (all or a seeded random sample, see the results)"


def _joined(values) -> str:
    return ", ".join(str(v) for v in values) if values else DASH


def _macros(s: dict) -> Macros:
    """The macros and conditionals that ``report/analysis-section.tex`` quotes."""
    m = Macros("An")
    d = m.define
    plants, stats, best, unstable = s["plants"], s["stats"], s["best"], s["unstable"]
    # plant keys inside macro names: letters only (distinct keys that differ only in other
    # characters would collide; the paper's plants are letters)
    PK = {p: macro_name(p) for p in plants}
    t, cma, c1, c2 = s["timing"], s["cma"], s["claim1"], s["claim2"]
    d("PlantList", ",".join(PK[p] for p in plants))
    d("FirstPlant", plants[0])
    for p in plants:
        d("Key" + PK[p], p)
    d("PaperEAList", ",".join(MACRO[a] for a in s["paper_eas"]))
    for a in ALGORITHM_ORDER:
        d("Label" + MACRO[a], LABEL[a])
    d("Runs", ", ".join(str(v) for v in s["runs"]))
    d("Budget", ", ".join(str(v) for v in s["budgets"]))
    d("SeedZero", ", ".join(str(v) for v in s["seeds0"]))
    d("NumAlgorithms", s["n_alg"])
    d("NumPlants", len(plants))
    d("NumRuns", s["num_runs"])
    d("NumPairs", s["n_alg"] * (s["n_alg"] - 1) // 2)
    d("Alpha", f"{ALPHA:g}")
    d("SuccessTol", f"{100 * SUCCESS_TOL:g}")
    d("Rel", f"{100 * s['rel']:g}")
    n_par = s["corner_params"]
    d("CornerParams", n_par)
    d("CornersTotal", 2 ** n_par)
    d("Corners", _joined(s["corners"]))
    d("CornerSeed", _joined(s["corner_seeds"]))
    m.flag("AllCorners", s["corner_modes"] == ["corners"])
    m.flag("SampledCorners", s["corner_modes"] == ["sample"])

    def seconds(v, decimals):
        return fmt_text(v, decimals) if v is not None else DASH

    d("WallTime", seconds(t["wall"], 0))
    d("WallTimeMin", seconds(t["wall"] / 60 if t["wall"] is not None else None, 1))
    d("WallStat", seconds(t["wall_statistics"], 0))
    d("WallRob", seconds(t["wall_robustness"], 0))
    d("Jobs", t["jobs"] if t["jobs"] is not None else DASH)
    m.flag("JobsKnown", t["jobs"] is not None)
    d("StatComputed", t["statistics_computed"] if t["statistics_computed"] is not None else DASH)
    d("RobComputed", t["robustness_computed"] if t["robustness_computed"] is not None else DASH)
    d("UnitTime", fmt_text(t["statistics_units"] + t["robustness_units"], 0))
    d("NumControllers", s["num_controllers"])
    d("StatUnitTime", fmt_text(t["statistics_units"], 0))
    d("RobUnitTime", fmt_text(t["robustness_units"], 0))
    cma_opts, de_opts = cma["options"], s["de"]["options"]
    d("CMASigma", f"{as_float(cma_opts.get('sigma0')):g}" if cma_opts else DASH)
    d("CMAPop", cma_opts.get("popsize", DASH))
    d("DEPop", de_opts.get("population", DASH))
    d("CMAStopped", cma["stopped"])
    d("CMAFirstGen", cma["first_generation"])
    for p in plants:
        d("CMAStopped" + PK[p], cma["stopped_by_plant"][p])
        nfev = cma["median_nfev"][p]
        d("CMAMedianNfev" + PK[p], f"{nfev:g}" if nfev is not None else DASH)

    for p in plants:
        e = stats["plants"][p]
        algs = e["algorithms"]
        dec = j_decimals([algs[a]["median"] for a in algs] + [best[p]])
        d("BestKnown" + PK[p], fmt_text(best[p], dec))
        d("BestKnownSource" + PK[p], s["best_src"][p])
        for a, st in algs.items():
            A = MACRO[a]
            d("Median" + A + PK[p], fmt_text(st["median"], dec))
            d("MedExcess" + A + PK[p], fmt_g(_rel_excess(st["median"], best[p]), math_mode=False))
            d("IQR" + A + PK[p], fmt_text(st["iqr"], dec))
            d("Success" + A + PK[p], _pct(st["success_rate"]))
            d("UnstableRuns" + A + PK[p], unstable[p][a]["unstable"])
        bm = e["best_median"]
        d("BestMedianAlg" + PK[p], LABEL[bm["algorithm"]] if bm["algorithm"] else DASH)
        # 0: no test, 1: significantly better than every other optimizer, 2: not than BestMedianNotSig
        d("BestMedianSigState" + PK[p], 0 if not bm["significant_vs"] else 1 if bm["significant_all"] else 2)
        d("BestMedianNotSig" + PK[p], ", ".join(LABEL[o] for o, v in bm["significant_vs"].items() if not v))
        bp = e["best_median_paper"]
        d("BestPaperEA" + PK[p], LABEL[bp["algorithm"]] if bp["algorithm"] else DASH)
        m.flag("CAHolds" + PK[p], e["verdict"]["holds"])
        for r in ("ga", "es"):
            d("PCA" + MACRO[r] + PK[p], fmt_p(e["verdict"]["p_holm"].get(r), math_mode=False))
        for r in s["rob_by_plant"][p]:
            M = MACRO.get(r["method"], "")
            d("J" + M + PK[p], fmt_text(r["J"], dec))
            m.flag("Stable" + M + PK[p], r["stable"])
            d("Worst" + M + PK[p], fmt_text(r["worst_J"], dec))
            d("WorstUnstable" + M + PK[p], r["worst_case_unstable"])
            d("Lcm" + M + PK[p], fmt_text(r["Lcm_db"], 2))

    # claim 1
    d("RunsPaperEAs", c1["paper_ea_runs"])
    d("UnstableRunsPaperEAs", c1["unstable_paper_ea_runs"])
    d("UnstableRunsAll", c1["unstable_runs_all"])
    for a in ALGORITHM_ORDER:
        d("UnstableRuns" + MACRO[a], s["unstable_of"][a])
        d("RunsOf" + MACRO[a], s["runs_of"][a])
    for p in plants:
        d("UnstableRunsPaperEAs" + PK[p], c1["unstable_paper_ea_runs_by_plant"][p])
        d("DetFlip" + PK[p], s["det_flips"][p][0])
    d("BelowBestUnstable", c1["below_best_unstable"])
    d("BelowBestUnstablePaperEAs", c1["below_best_unstable_paper_eas"])
    d("UnstableControllers", len(c1["unstable_controllers"]))
    d("Disagreements", c1["disagreements"])
    d("FragileControllers", len(c1["fragile_controllers"]))
    d("PaperEARows", c1["paper_ea_rows"])
    d("UnstablePaperEARows", c1["unstable_paper_ea_rows"])
    d("FragilePaperEARows", c1["fragile_paper_ea_rows"])
    d("PaperSets", c1["paper_sets"])
    d("PaperSetsStable", c1["paper_sets_stable"])
    d("UnstableControllerList", ", ".join(f"{LABEL[a]} on {p}" for a, p in c1["unstable_controllers"]) or "none")
    d("FragileList", ", ".join(f"{LABEL[a]}/{p}" for a, p in c1["fragile_controllers"]) or "none")
    m.flag("StableClaim", c1["confirmed"])
    m.flag("PaperEARowsStable", c1["paper_ea_rows_stable"])

    # claim 2
    d("CAHoldsCount", len(c2["holds_on"]))
    d("CALowestMedianCount", len(c2["lowest_median_on"]))
    d("CAHoldsList", ", ".join(c2["holds_on"]) or "none")
    d("CAHoldsPenCount", len(c2["penalized_holds_on"]))
    d("CAHoldsPenList", ", ".join(c2["penalized_holds_on"]) or "none")
    d("MaxMedExcessPaperEAs", fmt_g(c2["max_median_excess"], math_mode=False))
    m.flag("CATested", c2["tested"])
    m.flag("CAClaim", c2["confirmed"])
    m.flag("TinyExcess", c2["tiny_excess"])
    m.flag("PenalizedSame", c2["penalized_same"])
    m.flag("Quick", s["quick"])
    return m


def _figures_tex(plants) -> str:
    lines = figure_env([f"{GRAPHICS_PREFIX}{p}-box.pdf" for p in plants],
                       r"Final $J$ of the \AnRuns{} runs of each optimizer per plant, as the relative excess "
                       r"$(J - J^*)/J^*$ over the best known $J^*$ (log scale; boxes: quartiles and median, "
                       r"whiskers: 1.5 IQR; points: the runs, excesses below "
                       rf"${sci(FLOOR, 1)}$ drawn at ${sci(FLOOR, 1)}$; black crosses: runs whose loop is "
                       r"unstable (at the bottom when their $J$ is below $J^*$); triangles: off scale, $J$ "
                       rf"infinite or more than ${sci(CEIL, 1)}$ times $J^*$; dashed: the success threshold).",
                       "fig:analysis-box", half=True)
    lines += figure_env([f"{GRAPHICS_PREFIX}{p}-convergence.pdf" for p in plants],
                        r"Convergence: best $J$ so far against cost evaluations as $(J - J^*)/J^*$, median "
                        r"(line) and interquartile band (shaded) over the runs of each optimizer, log scale; "
                        r"dashed: the success threshold.", "fig:analysis-convergence", half=True)
    return "\n".join(lines) + "\n"


def _summary_json(s: dict, rob_recs: list[dict], files: list[str]) -> dict:
    c1, c2 = s["claim1"], s["claim2"]
    return {"plants": s["plants"], "best_known": s["best"], "best_known_source": s["best_src"],
            "statistics": s["stats"], "unstable_runs": s["unstable"], "paper_sets_nyquist_stable": s["paper_sets"],
            "controllers": [{k: r.get(k) for k in ("plant", "method", "source", "gains", "J", "stable",
                                                   "spectral_radius", "agree", "Lcm_db", "margins", "worst_J",
                                                   "worst_case_mode", "worst_case_corners",
                                                   "worst_case_unstable", "worst_case_seed")}
                            for r in rob_recs],
            "claims": {"all_stable": {"confirmed": bool(c1["confirmed"]),
                                      "unstable_paper_ea_runs": c1["unstable_paper_ea_runs"],
                                      "paper_ea_runs": c1["paper_ea_runs"],
                                      "fragile_controllers": len(c1["fragile_controllers"]),
                                      "unstable_controllers": len(c1["unstable_controllers"])},
                       "ca_most_effective": {"confirmed": c2["confirmed"], "holds_on": c2["holds_on"]}},
            "meta": s["meta"], "files": sorted(files)}


def render(s: dict, stat_recs: list[dict], rob_recs: list[dict], out, *, figures: bool = True) -> dict:
    """Write the analysis section's generated files into ``out`` from :func:`summarize`'s data.

    ``macros.tex`` (every number and label ``report/analysis-section.tex`` quotes, and its
    conditionals), ``controllers.tex`` (a comparison table per plant and the gains table),
    ``stats.tex``, ``pairs.tex``, ``figures.tex`` with the ``<plant>-box.pdf`` and
    ``<plant>-convergence.pdf`` figures, and ``analysis-summary.json``.

    Parameters
    ----------
    s : dict
        :func:`summarize`'s result.
    stat_recs, rob_recs : list of dict
        The records it was made from (the convergence figures, the summary's controllers).
    out : path
        Created if needed; its files are overwritten.
    figures : bool
        Also draw the PDF figures.

    Returns
    -------
    dict
        The summary written to ``analysis-summary.json`` (``files`` lists what was written).
    """
    from ..study import atomic_write_json
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plants, rob_by_plant = s["plants"], s["rob_by_plant"]
    macros = _macros(s)
    tables = [_comparison_table(p, rob_by_plant[p], j_decimals([r["J"] for r in rob_by_plant[p]]),
                                _corners_caption(s["corner_modes"])) for p in plants if rob_by_plant[p]]
    if tables:
        tables.append(_gains_table([p for p in plants if rob_by_plant[p]], rob_by_plant))
    written = []
    if figures:
        budget = max(s["budgets"])
        with drawing():
            for p in plants:
                written.append(_box_figure(p, s["samples"][p], s["best"][p], out, s["stable_runs"][p]).name)
                written.append(_convergence_figure(p, [r for r in stat_recs if r["plant"] == p], s["best"][p],
                                                   budget, out).name)
    files = {"controllers.tex": "\n".join(tables) + "\n" if tables else "% generated: no controllers\n",
             "stats.tex": _stats_table(plants, s["stats"], s["unstable"]),
             "pairs.tex": _pairs_table(plants, s["stats"]),
             "figures.tex": _figures_tex(plants) if figures else "% generated: no figures\n",
             "macros.tex": "\n".join([r"% generated by toolkit.report.analysis from studies/analysis.py's results "
                                      r"-- do not edit", r"% the numbers, labels and conditionals of "
                                      r"report/analysis-section.tex; \providecommand so that a re-\input is "
                                      r"harmless", *macros.lines()]) + "\n"}
    for name, text in files.items():
        write_text(out / name, text)
    summary = _summary_json(s, rob_recs, written + list(files) + ["analysis-summary.json"])
    atomic_write_json(out / "analysis-summary.json", summary, nonfinite="string")
    return summary


# ====================================================================== entry point
def generate(analysis_dir, out_dir, *, paper_results=None, meta: dict | None = None, figures: bool = True) -> dict:
    """Write the analysis section's generated files into ``out_dir``: read the stores,
    :func:`summarize`, :func:`render`.

    Parameters
    ----------
    analysis_dir : path
        ``studies/analysis.py``'s results folder.
    out_dir : path
        Created if needed (``report/generated/analysis``).
    paper_results : path, optional
        The paper study's results folder the analysis study was run with; its best stable
        cost, as the study stored it, enters the best known J of each plant.
    meta : dict, optional
        The run's settings and wall times; default ``analysis_dir/analysis.json``.
    figures : bool
        Also draw the PDF figures.

    Returns
    -------
    dict
        :func:`render`'s result.
    """
    from ..study import read_unit
    analysis_dir = Path(analysis_dir)
    stat_recs, rob_recs = load_analysis(analysis_dir)
    if not stat_recs:
        raise FileNotFoundError(f"no statistics results under {analysis_dir}")
    if meta is None:
        meta = read_unit(analysis_dir / "analysis.json") or {}
    plants = sorted({r["plant"] for r in stat_recs}, key=_porder)
    steps = {p: float(next(r["step"] for r in stat_recs if r["plant"] == p)) for p in plants}
    rel = as_float(meta.get("rel", 0.2))
    checks = read_inputs(analysis_dir, plants, steps, paper_results, rel)
    s = summarize(stat_recs, rob_recs, meta=meta, paper_best=checks["paper_best"], paper_sets=checks["paper_sets"],
                  det_flips=checks["det_flips"], corner_params={p: _corner_parameters(p) for p in plants})
    return render(s, stat_recs, rob_recs, out_dir, figures=figures)
