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

and, for the best cost known of each plant, the paper study's results
(``results/``, polished costs included). It writes into ``out_dir``
(``report/generated/analysis/``, every file generated):

``analysis.tex``
    ``\\section{Analysis beyond the paper}``: the macros of every number its
    text quotes (``\\An...``, defined at the top of the file), the protocol,
    one comparison table per plant (J, stability, spectral radius, L_cm,
    GM/PM per loop, worst-case J), the gains of every method with the same
    stability and robustness columns, the statistics table (median, IQR,
    min, max, mean, std, success rate, unstable runs), the Holm-corrected
    pairwise Mann--Whitney table, the figures, and one verdict each on the
    paper's two claims.
``<plant>-box.pdf``, ``<plant>-convergence.pdf``
    Final J per algorithm (box plot with the runs as points) and best J
    versus evaluations (median and interquartile band), both as the relative
    excess over the best known J on a log scale (vector PDF).
``analysis-summary.json``
    The statistics, the controllers and the claims as data.

Non-finite floats are stored in the JSON files as the strings ``"inf"``,
``"-inf"`` and ``"nan"`` (:func:`toolkit.study.store.encode`), so that an
infinite gain margin or a diverging run's cost survives the round trip.
Table helpers, number formatting and the figure style come from
:mod:`toolkit.report.paper`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..plants import paper as paper
from .paper import (ALG_LABEL, COLORS, DASH, _drawing, _figure_env, _finish, _j_decimals, _macro_defs,
                      _macro_name, _sci, _style, _table, _write_text, fmt, tex_escape)
from ..study.store import decode  # the one JSON codec of the study stores
from ..analysis.statistics import ALPHA, PAPER_EAS, SUCCESS_TOL, best_known, study_statistics

__all__ = ["generate", "load_analysis", "LABEL", "METHOD_ORDER", "ALGORITHM_ORDER"]

#: Statistics-study optimizers and comparison methods, in report order.
ALGORITHM_ORDER = ("ga", "es", "ca", "de", "cmaes")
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


# ====================================================================== JSON with inf
def _f(v) -> float:
    """A float, None and non-numbers as NaN."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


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


def _paper_study(paper_results, plants, steps) -> dict:
    """The paper study's records per plant (matching step only)."""
    out = {p: [] for p in plants}
    if paper_results is None or not Path(paper_results).is_dir():
        return out
    from ..study import load_results
    for r in load_results(paper_results):
        p = r.get("plant")
        if p in out and r.get("step") is not None and abs(float(r["step"]) - steps[p]) <= 1e-12 * steps[p]:
            out[p].append(decode(r))
    return out


def _best_stable_paper_study(p, recs) -> float:
    """Lowest J (EA or polished) of the paper study's runs of ``p`` whose controller is stable
    (Nyquist; checked in increasing order of J until one is)."""
    if not recs:
        return math.inf
    from ..loop.problem import Problem
    from ..loop.stability import nyquist_stable
    cands = sorted(((_f(r.get(kj)), r.get(kg)) for r in recs for kj, kg in (("J", "gains"),
                                                                             ("J_polished", "polished_gains"))
                    if r.get(kg) is not None and math.isfinite(_f(r.get(kj)))), key=lambda c: c[0])
    if not cands:
        return math.inf
    prob = Problem(p)
    for J, g in cands:
        if nyquist_stable(prob.loop.plant, np.asarray(g, dtype=float), prob.loop.derivative_filter)["stable"]:
            return J
    return math.inf


def _corner_parameters(plant_key) -> int:
    """Number of perturbed parameters (nonzero gains, nonzero delays), as in ``worst_case_cost``."""
    from ..plants.registry import load_plant
    pl = load_plant(plant_key)
    return sum(1 + (el.delay > 0) for row in pl.elements for el in row if not el.is_zero)


def _det_flip_corners(plant_key, rel: float) -> tuple[int, int]:
    """``(corners where det G(0) changes sign, all corners)`` of the +-rel perturbations.

    At such a corner a decentralized controller with integral action in every
    loop (and the nominal signs) cannot be stable (Niederlinski's condition,
    see :func:`toolkit.analysis.robustness.worst_case_cost`), whatever its gains.
    Delays do not change ``G(0)``, so only the gains' signs are enumerated.
    """
    import itertools

    from ..plants.registry import load_plant
    pl = load_plant(plant_key)
    n_par = _corner_parameters(plant_key)
    idx = [(i, j) for i, row in enumerate(pl.elements) for j, el in enumerate(row) if not el.is_zero]
    n_delay = n_par - len(idx)
    G0 = np.array([[el.dcgain for el in row] for row in pl.elements], dtype=float)
    s0 = np.sign(np.linalg.det(G0))
    flips = 0
    for signs in itertools.product((-1, 1), repeat=len(idx)):
        G = G0.copy()
        for (i, j), sg in zip(idx, signs):
            G[i, j] *= 1 + rel * sg
        flips += int(np.sign(np.linalg.det(G)) != s0)
    return flips * 2 ** n_delay, 2 ** n_par


def _paper_sets_stability(plants) -> dict:
    """Nyquist verdict of each of the paper's gain sets (``{plant: {alg: bool}}``)."""
    from ..loop.problem import Problem
    from ..loop.stability import nyquist_stable
    out = {}
    for p in plants:
        if p not in paper.GAINS:
            continue
        prob = Problem(p)
        out[p] = {a: bool(nyquist_stable(prob.loop.plant, paper.gains(p, a), prob.loop.derivative_filter)["stable"])
                  for a in paper.ALGORITHMS}
    return out


# ====================================================================== formatting
def _m(x, decimals) -> str:
    """A number for a macro (text mode)."""
    return fmt(x, decimals, math_mode=False)


def _p(p, math_mode=True) -> str:
    """A p-value: three decimals, scientific below 0.001."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return DASH
    body = f"{p:.3f}" if p >= 1e-3 else _sci(p, 2)
    return f"${body}$" if math_mode else rf"\ensuremath{{{body}}}"


def _g(x, digits: int = 2, math_mode: bool = True) -> str:
    """A small or spread-out quantity (IQR, std, relative excess): ``digits`` significant digits,
    scientific notation outside [0.01, 1e5); exact zero as 0, infinity as such."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return DASH
    x = float(x)
    if math.isinf(x):
        body = r"\infty" if x > 0 else r"-\infty"
    elif x == 0:
        body = "0"
    elif 1e-2 <= abs(x) < 1e5:
        body = f"{x:.{digits}g}"
    else:
        body = _sci(x, digits)
    return f"${body}$" if math_mode else rf"\ensuremath{{{body}}}"


def _sig(x, digits: int = 6) -> str:
    """A cost of any size: ``digits`` significant digits in fixed notation, scientific from 1e6."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return DASH
    x = float(x)
    if math.isinf(x) or abs(x) >= 1e6:
        return fmt(x, 0, sci_above=1e6)
    if x == 0:
        return "$0$"
    dec = max(0, digits - 1 - int(math.floor(math.log10(abs(x)))))
    return fmt(x, dec)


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
            cells += [fmt(_f(mk.get("gain_margin_db")), 2), fmt(_f(mk.get("phase_margin_deg")), 1)]
        cells += [_sig(r["worst_J"]), f"{r['worst_case_unstable']}/{r['worst_case_corners']}"]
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
    return _table(cap, f"tab:analysis-{p}", "lrcrrrrrrrr", header, body, note=note, size=r"\footnotesize")


def _gains_table(plants, rob_by_plant) -> str:
    body = []
    for k, p in enumerate(plants):
        rs = rob_by_plant.get(p, [])
        for j, r in enumerate(rs):
            cells = [tex_escape(p) if j == 0 else "", LABEL.get(r["method"], tex_escape(r["method"]))]
            cells += [fmt(v, 4) for v in r["gains"]]
            cells += [_yesno(r["stable"]), fmt(r["Lcm_db"], 2), _sig(r["worst_J"])]
            body.append(" & ".join(cells) + r" \\")
        if k < len(plants) - 1 and rs:
            body.append(r"\addlinespace")
    header = [r"Plant & Method & $K_{p1}$ & $K_{i1}$ & $K_{d1}$ & $K_{p2}$ & $K_{i2}$ & $K_{d2}$ & stable "
              r"& $L_{cm}$ (dB) & worst $J$ \\"]
    cap = (r"Gains of every controller of Tables~\ref{tab:analysis-" + plants[0] + r"}ff., with their "
           r"stability, $L_{cm}$ and worst $J$ under $\pm20\,\%$ plant errors (same corners as there).")
    return _table(cap, "tab:analysis-gains", "llrrrrrrcrr", header, body, size=r"\scriptsize")


def _stats_table(plants, stats, unstable) -> str:
    body = []
    for k, p in enumerate(plants):
        e = stats["plants"][p]
        algs = e["algorithms"]
        dec = _j_decimals([algs[a]["median"] for a in algs] + [e["best_known"]])
        best_alg = e["best_median"]["algorithm"]
        for j, a in enumerate(algs):
            s = algs[a]
            lab = LABEL[a]
            if a == best_alg:
                lab = rf"\textbf{{{lab}}}"
            cells = [tex_escape(p) if j == 0 else "", lab, str(s["n"]), fmt(s["median"], dec),
                     _g(_rel_excess(s["median"], e["best_known"])), _g(s["iqr"]), fmt(s["min"], dec),
                     fmt(s["max"], dec), fmt(s["mean"], dec), _g(s["std"]),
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
    return _table(cap, "tab:analysis-stats", "llrrrrrrrrrr", header, body,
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
            pv = _p(t["p_holm"])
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
    return _table(cap, "tab:analysis-pairs", "l" + "rl" * len(plants), header, body, size=r"\footnotesize")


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
    with _style():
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
        return _finish(fig, out / f"{p}-box.pdf")


def _curve(hist, grid) -> np.ndarray:
    """Best J so far at each evaluation count of ``grid``: NaN before the first generation,
    ``inf`` while nothing finite was found (unlike :func:`toolkit.report.paper._step_curve`, which
    maps both to NaN)."""
    h = np.asarray([[_f(r[0]), _f(r[1])] for r in hist], dtype=float).reshape(-1, 2)
    if h.size == 0:
        return np.full(grid.size, np.nan)
    h[~np.isfinite(h[:, 1]), 1] = np.inf
    idx = np.searchsorted(h[:, 0], grid, side="right") - 1
    return np.where(idx >= 0, h[np.clip(idx, 0, None), 1], np.nan)


def _convergence_figure(p, stat_recs, best, budget, out: Path) -> Path:
    import warnings

    import matplotlib.pyplot as plt
    with _style():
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
            none = not any(math.isfinite(_f(r["J"])) for r in stat_recs if r["algorithm"] == a)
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
        return _finish(fig, out / f"{p}-convergence.pdf")


# ====================================================================== entry point
def generate(analysis_dir, out_dir, *, paper_results=None, meta: dict | None = None, figures: bool = True) -> dict:
    """Write ``analysis.tex``, the figures and ``analysis-summary.json`` into ``out_dir``.

    Parameters
    ----------
    analysis_dir : path
        ``studies/analysis.py``'s results folder.
    out_dir : path
        Created if needed (``report/generated/analysis``).
    paper_results : path, optional
        The paper study's results folder; its costs (polished included) enter
        the best known J of each plant.
    meta : dict, optional
        The run's settings and wall times; default ``analysis_dir/analysis.json``.

    Returns
    -------
    dict
        The summary written to ``analysis-summary.json`` (``files`` lists what was written).
    """
    from ..study import atomic_write_json, read_unit
    analysis_dir, out = Path(analysis_dir), Path(out_dir)
    stat_recs, rob_recs = load_analysis(analysis_dir)
    if not stat_recs:
        raise FileNotFoundError(f"no statistics results under {analysis_dir}")
    if meta is None:
        meta = read_unit(analysis_dir / "analysis.json") or {}
    out.mkdir(parents=True, exist_ok=True)
    plants = sorted({r["plant"] for r in stat_recs}, key=_porder)
    steps = {p: float(next(r["step"] for r in stat_recs if r["plant"] == p)) for p in plants}
    theirs = _paper_study(paper_results, plants, steps)
    rob_by_plant = {p: [r for r in rob_recs if r["plant"] == p] for p in plants}

    samples = {p: {a: [r["J"] for r in stat_recs if r["plant"] == p and r["algorithm"] == a]
                   for a in ALGORITHM_ORDER if any(r["plant"] == p and r["algorithm"] == a for r in stat_recs)}
               for p in plants}
    stable_runs = {p: {a: [r.get("nyquist_stable") is True for r in stat_recs
                           if r["plant"] == p and r["algorithm"] == a] for a in samples[p]} for p in plants}
    best, best_src, best_any = {}, {}, {}
    for p in plants:
        cands = {"this study's runs": best_known([r["J"] for r in stat_recs
                                                  if r["plant"] == p and r.get("nyquist_stable") is True]),
                 "the paper study": _best_stable_paper_study(p, theirs[p]),
                 "the controllers of the comparison": best_known([r["J"] for r in rob_by_plant[p] if r["stable"]])}
        best[p] = min(cands.values())
        best_src[p] = min(cands, key=lambda k: cands[k])
        best_any[p] = min(best[p], best_known(*samples[p].values()))
    stats = study_statistics(samples, best, stable_by_plant=stable_runs)
    unstable = {p: {a: {"runs": sum(1 for r in stat_recs if r["plant"] == p and r["algorithm"] == a),
                        "unstable": sum(1 for r in stat_recs if r["plant"] == p and r["algorithm"] == a
                                        and r.get("nyquist_stable") is False),
                        "unknown": sum(1 for r in stat_recs if r["plant"] == p and r["algorithm"] == a
                                       and r.get("nyquist_stable") is None),
                        "below_best": sum(1 for r in stat_recs if r["plant"] == p and r["algorithm"] == a
                                          and r.get("nyquist_stable") is not True and _f(r["J"]) < best[p])}
                    for a in samples[p]} for p in plants}
    paper_sets = _paper_sets_stability(plants)

    # ------------------------------------------------------------------ macros
    defs: list[tuple[str, str]] = []

    def d(name, value):
        defs.append(("An" + name, str(value)))

    # plant keys inside macro names: letters only (distinct keys that differ only in other
    # characters would collide; the paper's plants are letters)
    PK = {p: _macro_name(p) for p in plants}

    runs = sorted({len(v) for s in samples.values() for v in s.values()})
    budgets = sorted({int(r["budget"]) for r in stat_recs})
    seeds0 = sorted({int(r["seed0"]) for r in stat_recs})
    n_alg = len({r["algorithm"] for r in stat_recs})
    d("Runs", ", ".join(str(v) for v in runs))
    d("Budget", ", ".join(str(v) for v in budgets))
    d("SeedZero", ", ".join(str(v) for v in seeds0))
    d("NumAlgorithms", n_alg)
    d("NumPlants", len(plants))
    d("NumRuns", len(stat_recs))
    d("NumPairs", n_alg * (n_alg - 1) // 2)
    d("Alpha", f"{ALPHA:g}")
    d("SuccessTol", f"{100 * SUCCESS_TOL:g}")
    d("Rel", f"{100 * _f(meta.get('rel', 0.2)):g}")
    modes = {r["worst_case_mode"] for r in rob_recs}
    n_par = _corner_parameters(plants[0])
    d("CornerParams", n_par)
    d("CornersTotal", 2 ** n_par)
    rel = _f(meta.get("rel", 0.2))
    det_flips = {p: _det_flip_corners(p, rel) for p in plants}
    n_corners = sorted({int(r["worst_case_corners"]) for r in rob_recs})
    d("Corners", ", ".join(str(v) for v in n_corners) if n_corners else DASH)
    cseeds = sorted({r["worst_case_seed"] for r in rob_recs if r.get("worst_case_seed") is not None})
    d("CornerSeed", ", ".join(str(v) for v in cseeds) if cseeds else DASH)
    if modes == {"corners"}:
        corners_text = r"all \AnCornersTotal{} corners"
    elif modes == {"sample"}:
        corners_text = (r"\AnCorners{} of the \AnCornersTotal{} corners drawn at random with seed "
                        r"\AnCornerSeed{}, the same for every method")
    else:
        corners_text = r"\AnCorners{} corners (all or a seeded random sample, see the results)"
    wall = meta.get("wall_time")
    d("WallTime", _m(wall, 0) if wall is not None else DASH)
    d("WallTimeMin", _m(wall / 60, 1) if wall is not None else DASH)
    d("WallStat", _m(meta.get("wall_time_statistics"), 0) if meta.get("wall_time_statistics") is not None else DASH)
    d("WallRob", _m(meta.get("wall_time_robustness"), 0) if meta.get("wall_time_robustness") is not None else DASH)
    d("Jobs", meta.get("jobs", DASH))
    d("StatComputed", meta.get("statistics_computed", DASH))
    d("RobComputed", meta.get("robustness_computed", DASH))
    d("JobsText", f"{meta.get('jobs')} worker process" + ("" if meta.get("jobs") == 1 else "es")
      if meta.get("jobs") is not None else "worker processes")
    d("UnitTime", _m(sum(_f(r.get("wall_time", {}).get("total", 0)) for r in stat_recs)
                    + sum(_f(r.get("wall_time", {}).get("total", 0)) for r in rob_recs), 0))
    d("NumControllers", len(rob_recs))
    d("StatUnitTime", _m(sum(_f(r.get("wall_time", {}).get("total", 0)) for r in stat_recs), 0))
    d("RobUnitTime", _m(sum(_f(r.get("wall_time", {}).get("total", 0)) for r in rob_recs), 0))
    d("BestKnownWord", "the lowest $J$ of a closed-loop stable controller over this study's runs, the paper "
                       "study's runs, polished ones included, and the controllers of the comparison tables")
    cma_opts = next((r.get("options") for r in stat_recs if r["algorithm"] == "cmaes"), {}) or {}
    de_opts = next((r.get("options") for r in stat_recs if r["algorithm"] == "de"), {}) or {}
    d("CMASigma", f"{_f(cma_opts.get('sigma0')):g}" if cma_opts else DASH)
    d("CMAPop", cma_opts.get("popsize", DASH))
    d("DEPop", de_opts.get("population", DASH))
    # CMA-ES stops when one of cma's own termination criteria fires, possibly long before the budget
    cma_runs = [r for r in stat_recs if r["algorithm"] == "cmaes"]
    cma_stop = [r for r in cma_runs if str(r.get("message", "")).startswith("cma stopped")]
    pop = int(cma_opts.get("popsize", 0) or 0)
    first_gen = [r for r in cma_stop if pop and int(r["nfev"]) <= pop and not math.isfinite(_f(r["J"]))]
    d("CMAStopped", len(cma_stop))
    d("CMAFirstGen", len(first_gen))
    for p in plants:
        rs = [r for r in cma_runs if r["plant"] == p]
        d("CMAStopped" + PK[p], sum(1 for r in cma_stop if r["plant"] == p))
        d("CMAMedianNfev" + PK[p], f"{float(np.median([int(r['nfev']) for r in rs])):g}" if rs else DASH)
    cma_text = ""
    if cma_stop:
        cma_text = (r"CMA-ES ends a run when one of cma's own termination criteria fires, which happened in "
                    r"\AnCMAStopped{} of its \AnRunsOfCMAES{} runs (median evaluations used: "
                    + ", ".join(rf"{p} \AnCMAMedianNfev{PK[p]}" for p in plants) + ")")
        if first_gen:
            cma_text += (r"; \AnCMAFirstGen{} of them stopped after the first generation because every $J$ in it "
                         r"was infinite (unstable loops), which the baseline tells cma as one constant, so that "
                         r"its flat-fitness test ends the run with no finite $J$ found")
        cma_text += ". "

    for p in plants:
        e = stats["plants"][p]
        algs = e["algorithms"]
        dec = _j_decimals([algs[a]["median"] for a in algs] + [best[p]])
        d("BestKnown" + PK[p], _m(best[p], dec))
        d("BestKnownSource" + PK[p], best_src[p])
        for a, s in algs.items():
            A = MACRO[a]
            d("Median" + A + PK[p], _m(s["median"], dec))
            d("MedExcess" + A + PK[p], _g(_rel_excess(s["median"], best[p]), math_mode=False))
            d("IQR" + A + PK[p], _m(s["iqr"], dec))
            d("Success" + A + PK[p], _pct(s["success_rate"]))
            d("UnstableRuns" + A + PK[p], unstable[p][a]["unstable"])
        bm = e["best_median"]
        d("BestMedianAlg" + PK[p], LABEL[bm["algorithm"]] if bm["algorithm"] else DASH)
        if not bm["significant_vs"]:
            sig_text = DASH
        elif bm["significant_all"]:
            sig_text = "significantly better than each other optimizer"
        else:
            sig_text = "not significantly better than " + ", ".join(
                LABEL[o] for o, v in bm["significant_vs"].items() if not v)
        d("BestMedianSig" + PK[p], sig_text)
        bp = e["best_median_paper"]
        d("BestPaperEA" + PK[p], LABEL[bp["algorithm"]] if bp["algorithm"] else DASH)
        v = e["verdict"]
        d("CAHolds" + PK[p], "holds" if v["holds"] else "does not hold")
        for r in ("ga", "es"):
            d("PCA" + MACRO[r] + PK[p], _p(v["p_holm"].get(r), math_mode=False))
        for r in rob_by_plant[p]:
            M = MACRO.get(r["method"], "")
            d("J" + M + PK[p], _m(r["J"], dec))
            d("Stable" + M + PK[p], "stable" if r["stable"] else "unstable")
            d("Worst" + M + PK[p], _m(r["worst_J"], dec))
            d("WorstUnstable" + M + PK[p], r["worst_case_unstable"])
            d("Lcm" + M + PK[p], _m(r["Lcm_db"], 2))

    # ------------------------------------------------------------------ claim 1: stability
    ea_runs = [r for r in stat_recs if r["algorithm"] in PAPER_EAS]
    ea_unst = [r for r in ea_runs if r.get("nyquist_stable") is False]
    all_unst = [r for r in stat_recs if r.get("nyquist_stable") is False]
    d("RunsPaperEAs", len(ea_runs))
    d("UnstableRunsPaperEAs", len(ea_unst))
    d("UnstableRunsAll", len(all_unst))
    for a in ALGORITHM_ORDER:
        d("UnstableRuns" + MACRO[a], sum(1 for r in stat_recs if r["algorithm"] == a and r.get("nyquist_stable") is False))
        d("RunsOf" + MACRO[a], sum(1 for r in stat_recs if r["algorithm"] == a))
    for p in plants:
        d("UnstableRunsPaperEAs" + PK[p], sum(1 for r in ea_unst if r["plant"] == p))
        d("DetFlip" + PK[p], det_flips[p][0])
    below = [r for r in stat_recs if r.get("nyquist_stable") is False and _f(r["J"]) < best[r["plant"]]]
    d("BelowBestUnstable", len(below))
    d("BelowBestUnstablePaperEAs", sum(1 for r in below if r["algorithm"] in PAPER_EAS))
    tuned = rob_recs
    unst_ctrl = [r for r in tuned if not r["stable"]]
    disagree = [r for r in tuned if not r.get("agree", True)]
    fragile = [r for r in tuned if r["worst_case_unstable"] > 0]
    ea_rows = [r for r in tuned if r["method"] in ("ga", "es", "ca", "paper_ca")]
    d("UnstableControllers", len(unst_ctrl))
    d("Disagreements", len(disagree))
    d("FragileControllers", len(fragile))
    d("PaperEARows", len(ea_rows))
    d("UnstablePaperEARows", sum(1 for r in ea_rows if not r["stable"]))
    d("FragilePaperEARows", sum(1 for r in ea_rows if r["worst_case_unstable"] > 0))
    n_sets = sum(len(v) for v in paper_sets.values())
    n_sets_stable = sum(sum(v.values()) for v in paper_sets.values())
    d("PaperSets", n_sets)
    d("PaperSetsStable", n_sets_stable)
    unst_list = ", ".join(f"{LABEL[r['method']]} on {r['plant']}" for r in unst_ctrl)
    frag_list = ", ".join(f"{LABEL[r['method']]}/{r['plant']}" for r in fragile)
    d("UnstableControllerList", unst_list or "none")
    d("FragileList", frag_list or "none")
    by_alg = ", ".join(rf"{LABEL[a]} \AnUnstableRuns{MACRO[a]}{{}} of \AnRunsOf{MACRO[a]}"
                       for a in PAPER_EAS if any(r["algorithm"] == a for r in stat_recs))
    by_plant = ", ".join(rf"{p} \AnUnstableRunsPaperEAs{PK[p]}" for p in plants)
    stable_claim_ok = (not ea_unst) and not any(not r["stable"] for r in ea_rows) and n_sets_stable == n_sets
    if stable_claim_ok:
        s1 = (r"\textbf{Confirmed for the nominal plants:} all \AnRunsPaperEAs{} GA, ES and CA runs of the "
              r"statistics study end at gains that give a stable closed loop, as do the best GA, ES and CA "
              r"controllers and the paper's CA gains in Tables~\ref{tab:analysis-" + plants[0] + r"}ff.\ and "
              r"\AnPaperSetsStable{} of the paper's \AnPaperSets{} gain sets (Nyquist)")
    else:
        s1 = (r"\textbf{Corrected:} not every run of the paper's algorithms ends at a stable controller: "
              r"\AnUnstableRunsPaperEAs{} of the \AnRunsPaperEAs{} GA, ES and CA runs of the statistics study "
              rf"end at gains whose closed loop is unstable (Nyquist; {by_alg}; by plant {by_plant}), "
              r"although their finite-horizon $J$ is finite (\AnBelowBestUnstablePaperEAs{} of them even end below "
              r"$J^*$, the lowest $J$ of any stable controller: the truncated cost rewards these slowly diverging "
              r"loops), while \AnPaperSetsStable{} of the paper's "
              r"\AnPaperSets{} own gain sets and " +
              (r"all" if not any(not r["stable"] for r in ea_rows) else r"not all") +
              r" of the best GA, ES and CA controllers in Tables~\ref{tab:analysis-" + plants[0] +
              r"}ff.\ are stable")
    if fragile:
        s1 += (r"; the stability is fragile, though: with every plant gain and delay off by $\pm\AnRel\,\%$, "
               r"\AnFragileControllers{} of the \AnNumControllers{} tuned controllers of the comparison "
               r"(\AnFragilePaperEARows{} of the \AnPaperEARows{} GA, ES, CA and paper-CA ones) have at least "
               r"one corner with an unstable loop (\AnFragileList). Some of this is structural: "
               + ", ".join(rf"\AnDetFlip{PK[p]}{{}} ({p})" for p in plants) +
               r" of the \AnCornersTotal{} corners reverse the sign of $\det G(0)$, where no decentralized "
               r"controller with integral action in every loop can be stable (Niederlinski).")
    else:
        s1 += (r"; it also survives plant errors: with every plant gain and delay off by $\pm\AnRel\,\%$, "
               r"none of the \AnNumControllers{} tuned controllers of the comparison has a corner with an "
               r"unstable loop among those evaluated.")
    if unst_ctrl:
        s1 += r" Nominally unstable controllers in the comparison: \AnUnstableControllerList."

    # ------------------------------------------------------------------ claim 2: CA most effective
    holds_on = stats["holds_on"]
    lowest_ca = [p for p in plants if stats["plants"][p]["verdict"]["lowest_median"]]
    d("CAHoldsCount", len(holds_on))
    d("CALowestMedianCount", len(lowest_ca))
    d("CAHoldsList", ", ".join(holds_on) if holds_on else "none")
    pen_on = stats.get("penalized_holds_on", [])
    d("CAHoldsPenCount", len(pen_on))
    d("CAHoldsPenList", ", ".join(pen_on) if pen_on else "none")
    have_ca = all(a in samples[p] for p in plants for a in PAPER_EAS)
    per_plant = "; ".join(
        rf"{p}: median excess over $J^*$ CA \AnMedExcessCA{PK[p]}{{}} against GA \AnMedExcessGA{PK[p]}{{}} and ES "
        rf"\AnMedExcessES{PK[p]}{{}} "
        rf"($p_{{\mathrm{{Holm}}}}$ \AnPCAGA{PK[p]}{{}} and \AnPCAES{PK[p]}), lowest of all five: "
        rf"\AnBestMedianAlg{PK[p]}{{}} (\AnBestMedianSig{PK[p]})" for p in plants) if have_ca else ""
    if have_ca and stats["claim_holds"]:
        s2 = (r"\textbf{Confirmed:} on every plant CA has the lowest median final $J$ of GA, ES and CA and is "
              r"significantly better than both (two-sided Mann--Whitney, Holm-corrected, $\alpha = \AnAlpha$) "
              rf"over \AnRuns{{}} runs of \AnBudget{{}} evaluations ({per_plant}).")
    elif have_ca:
        s2 = (r"\textbf{Corrected:} over \AnRuns{} runs of \AnBudget{} evaluations, CA has the lowest median "
              r"final $J$ of GA, ES and CA on \AnCALowestMedianCount{} of the \AnNumPlants{} plants and is "
              r"significantly better than both GA and ES (two-sided Mann--Whitney, Holm-corrected, "
              r"$\alpha = \AnAlpha$) on \AnCAHoldsCount{} (\AnCAHoldsList), so the claim "
              + ("holds on some plants only" if holds_on else "does not hold on any plant")
              + rf" ({per_plant}).")
    else:
        s2 = r"Not tested: the statistics study does not have runs of all of GA, ES and CA."
    exc = [_rel_excess(stats["plants"][p]["algorithms"][a]["median"], best[p]) for p in plants for a in PAPER_EAS
           if a in stats["plants"][p]["algorithms"]]
    exc = [x for x in exc if x is not None]
    max_exc = max(exc) if exc else None
    d("MaxMedExcessPaperEAs", _g(max_exc, math_mode=False))
    if have_ca and max_exc is not None and max_exc < SUCCESS_TOL:
        s2 += (r" These are differences in the last digits: on every plant the median run of each of GA, ES "
               r"and CA is within a relative \AnMaxMedExcessPaperEAs{} of $J^*$, so the ranking separates "
               r"controllers that are practically the same.")
    if have_ca:
        same = set(pen_on) == set(holds_on)
        s2 += (r" Ranking every run whose loop is unstable last (its $J$ taken as $\infty$) "
               + (r"does not change this" if same else r"changes this") +
               r": the claim then holds on \AnCAHoldsPenCount{} of the \AnNumPlants{} plants (\AnCAHoldsPenList).")

    # ------------------------------------------------------------------ the section
    quick = bool(meta.get("quick"))
    lines = [r"% generated by toolkit.report.analysis from studies/analysis.py's results -- do not edit",
             r"% every number the text quotes; \providecommand so that a re-\input is harmless",
             *_macro_defs(defs)]
    lines += ["", r"\section{Analysis beyond the paper}\label{sec:analysis}"]
    if quick:
        lines += [r"\begin{center}\fbox{\parbox{0.9\linewidth}{\textbf{Quick analysis.} This section comes from "
                  r"\texttt{studies/analysis.py --quick} (\AnRuns{} runs of \AnBudget{} evaluations, \AnCorners{} "
                  r"corners): it checks the pipeline, not the claims.}}\end{center}", ""]
    lines += [
        r"The paper concludes that ``all algorithms lead to stable controllers'' and that ``CA was the most "
        r"effective'', from five runs per algorithm and a cost truncated at a finite horizon, which does not "
        r"show whether a loop is stable (a diverging loop can still have a finite cost on $[0, T]$). This "
        r"section checks both claims with more runs, a stability test and a robustness test, and adds the "
        r"baselines a control engineer would use: Ziegler--Nichols PI (ZN), Luyben's biggest-log-modulus "
        r"tuning (BLT), and two general-purpose optimizers, differential evolution (DE) and CMA-ES, at the "
        r"paper's evaluation budget.", "",
        r"\subsection{Protocol}",
        r"\emph{Statistics.} GA, ES and CA (Section~2), DE (SciPy's \texttt{differential\_evolution}, "
        r"\texttt{best1bin}, Latin-hypercube start, population \AnDEPop, no polish) and CMA-ES (the \texttt{cma} "
        r"package, $\sigma_0 = \AnCMASigma$, population \AnCMAPop, random start in the box) were each run "
        r"\AnRuns{} times per plant with \AnBudget{} cost evaluations, with seeds derived from the root seed "
        r"\AnSeedZero{} and each run's identity (\AnNumRuns{} runs in all). The final $J$ of a run is the "
        r"optimizer's best, without the Ipopt polish. " + cma_text + r"A run is a \emph{success} when its "
        r"controller is closed-loop stable and its $J$ is within "
        r"\AnSuccessTol\,\% of $J^*$, the best $J$ known for the plant (\AnBestKnownWord). The \AnNumPairs{} "
        r"pairs of optimizers of each plant are compared by two-sided Mann--Whitney $U$ tests with the "
        r"Holm--Bonferroni correction over those \AnNumPairs{} tests, at $\alpha = \AnAlpha$.", "",
        r"\emph{Stability and robustness.} For each plant the comparison takes one controller per method: "
        r"the best GA, ES and CA runs, the polished optimum, ZN, BLT, the best DE and CMA-ES runs and the "
        r"paper's CA gains (the sources are listed under each table). Each is checked by the Nyquist criterion "
        r"on $\det(I + G(s)C(s))$ with exact delays and by the spectral radius $\rho$ of the sampled closed loop "
        r"that the cost simulates, and is given Luyben's $L_{cm}$, the gain and phase margins of each loop "
        r"with the other loop closed, and the worst $J$ when each of the \AnCornerParams{} plant gains and "
        rf"delays is off by $\pm\AnRel\,\%$ ({corners_text}). "
        r"The final gains of every run of the statistics study are checked by the Nyquist criterion. "
        r"Computing the \AnNumRuns{} runs took \AnStatUnitTime~s and analyzing the \AnNumControllers{} "
        r"controllers \AnRobUnitTime~s, summed over the units (each on one core; the machine was shared with "
        r"other jobs); the last run of \texttt{studies/analysis.py} took \AnWallTime~s of wall time on "
        r"\AnJobsText, computing \AnStatComputed{} runs and \AnRobComputed{} controllers and reading the "
        r"others from disk.", "",
        r"\subsection{The tuned controllers}",
        r"Tables~\ref{tab:analysis-" + plants[0] + r"}ff.\ compare the controllers of each plant and "
        r"Table~\ref{tab:analysis-gains} lists their gains.", ""]
    for p in plants:
        rs = rob_by_plant[p]
        if not rs:
            continue
        dec = _j_decimals([r["J"] for r in rs])
        lines.append(_comparison_table(p, rs, dec, corners_text))
    if any(rob_by_plant[p] for p in plants):
        lines.append(_gains_table([p for p in plants if rob_by_plant[p]], rob_by_plant))
    lines += [r"\subsection{Statistics over \AnRuns{} runs}",
              r"Table~\ref{tab:analysis-stats} summarizes the final $J$ of every optimizer, "
              r"Table~\ref{tab:analysis-pairs} tests the differences, Figure~\ref{fig:analysis-box} shows the "
              r"distributions and Figure~\ref{fig:analysis-convergence} the convergence.", "",
              _stats_table(plants, stats, unstable), _pairs_table(plants, stats)]
    written = []
    if figures:
        budget = max(budgets)
        with _drawing():
            for p in plants:
                written.append(_box_figure(p, samples[p], best[p], out, stable_runs[p]).name)
                written.append(_convergence_figure(p, [r for r in stat_recs if r["plant"] == p], best[p], budget,
                                                   out).name)
        lines += _figure_env([f"{GRAPHICS_PREFIX}{p}-box.pdf" for p in plants],
                             r"Final $J$ of the \AnRuns{} runs of each optimizer per plant, as the relative excess "
                             r"$(J - J^*)/J^*$ over the best known $J^*$ (log scale; boxes: quartiles and median, "
                             r"whiskers: 1.5 IQR; points: the runs, excesses below "
                             rf"${_sci(FLOOR, 1)}$ drawn at ${_sci(FLOOR, 1)}$; black crosses: runs whose loop is "
                             r"unstable (at the bottom when their $J$ is below $J^*$); triangles: off scale, $J$ "
                             rf"infinite or more than ${_sci(CEIL, 1)}$ times $J^*$; dashed: the success threshold).",
                             "fig:analysis-box", half=True)
        lines += _figure_env([f"{GRAPHICS_PREFIX}{p}-convergence.pdf" for p in plants],
                             r"Convergence: best $J$ so far against cost evaluations as $(J - J^*)/J^*$, median "
                             r"(line) and interquartile band (shaded) over the runs of each optimizer, log scale; "
                             r"dashed: the success threshold.", "fig:analysis-convergence", half=True)
    lines += [r"\subsection{The paper's claims}",
              r"\paragraph{``All algorithms lead to stable controllers.''} " + s1, "",
              r"\paragraph{``CA was the most effective.''} " + s2, "", r"\clearpage", ""]
    tex = "\n".join(lines) + "\n"
    _write_text(out / "analysis.tex", tex)
    written.append("analysis.tex")

    summary = {"plants": plants, "best_known": best, "best_known_source": best_src, "statistics": stats,
               "unstable_runs": unstable, "paper_sets_nyquist_stable": paper_sets,
               "controllers": [{k: r.get(k) for k in ("plant", "method", "source", "gains", "J", "stable",
                                                      "spectral_radius", "agree", "Lcm_db", "margins", "worst_J",
                                                      "worst_case_mode", "worst_case_corners",
                                                      "worst_case_unstable", "worst_case_seed")}
                               for r in rob_recs],
               "claims": {"all_stable": {"confirmed": bool(stable_claim_ok), "unstable_paper_ea_runs": len(ea_unst),
                                         "paper_ea_runs": len(ea_runs), "fragile_controllers": len(fragile),
                                         "unstable_controllers": len(unst_ctrl)},
                          "ca_most_effective": {"confirmed": bool(have_ca and stats["claim_holds"]),
                                                "holds_on": holds_on}},
               "meta": meta, "files": sorted(written + ["analysis-summary.json"])}
    atomic_write_json(out / "analysis-summary.json", summary, nonfinite="string")
    return summary
