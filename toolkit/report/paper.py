"""Tables, figures and numbers of the report, generated from a study's result files.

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
    ``\\newcommand`` macros for every number the report's text quotes.
``summary.json``, ``summary.csv``
    The statistics per plant and algorithm (JSON) and one row per unit (CSV).

Tables use booktabs rules and right-aligned fixed-decimal columns (every
number of a column has the same number of decimals, so decimal points line
up), so that no package beyond Debian's ``texlive-latex-recommended`` is
needed. Run as ``python -m toolkit.report.paper RESULTS_DIR REPORT_DIR``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import re
from pathlib import Path

import numpy as np

from ..plants import paper as paper
from ..study import ALGORITHMS, atomic_write_json, load_results, read_unit

__all__ = ["generate", "summarize", "fmt", "tex_escape"]

ALG_LABEL = {"ga": "GA", "es": "ES", "ca": "CA", "polished": "Polished"}
#: One colour per curve, the same in every figure.
COLORS = {"ga": "#1f77b4", "es": "#ff7f0e", "ca": "#2ca02c", "polished": "#000000"}
#: The paper's figure numbers (process variables, manipulated variables).
PAPER_FIGS = {"WB": (2, 3), "VL": (4, 5), "WW": (6, 7), "OR": (8, 9)}
#: A run "reaches" the optimum when its J is within this relative distance.
NEAR = 0.01
#: Numbers this large are printed in scientific notation.
SCI_ABOVE = 1e7
#: In the response figures a best run with J above POOR times the optimum is not drawn.
POOR = 10.0
DASH = r"\textemdash"


# ================================================================== formatting
def tex_escape(s) -> str:
    """Text with LaTeX's special characters escaped."""
    rep = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
           "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
    return "".join(rep.get(c, c) for c in str(s))


def _sci(x: float, digits: int = 3) -> str:
    m, e = f"{x:.{digits - 1}e}".split("e")
    return rf"{m}\times 10^{{{int(e)}}}"


def fmt(x, decimals: int = 4, *, math_mode: bool = True, sci_above: float = SCI_ABOVE) -> str:
    """A number for a table cell: fixed decimals, a real minus sign, ``inf`` as infinity,
    missing as a dash, scientific notation past ``sci_above``."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return DASH
    x = float(x)
    if math.isinf(x):
        body = r"\infty" if x > 0 else r"-\infty"
    elif abs(x) >= sci_above:
        body = _sci(x)
    else:
        body = f"{x:.{decimals}f}"
        if float(body) == 0:
            body = body.lstrip("-")
    return f"${body}$" if math_mode else rf"\ensuremath{{{body}}}"


def _fmt_exact(x: float, decimals: int) -> str:
    """The paper's number exactly as printed (shortest repr), padded with phantom zeros to
    ``decimals`` so that it lines up with fixed-decimal numbers in a right-aligned column."""
    s = repr(float(x))
    if "e" in s or "E" in s:
        return fmt(x, decimals)
    frac = len(s.split(".")[1]) if "." in s else 0
    pad = max(0, decimals - frac)
    return f"${s}$" + (rf"\phantom{{{'0' * pad}}}" if pad else "")


#: Marks an unstable controller in a table cell.
DAGGER = r"\rlap{$^\dagger$}"
_DAGGER_NOTE = (" $^\\dagger$: closed loop unstable (no run of that algorithm or plant ended stable; the "
                "lowest $J$ of all its runs is shown).")


def _dag(cell: str, stable) -> str:
    """``cell`` marked with a dagger (not shifting its alignment) when ``stable`` is False."""
    return cell + DAGGER if stable is False else cell


def _rel_pct(a, b):
    """``100 (a - b) / |b|`` or None."""
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return 100.0 * (a - b) / abs(b)


def _j_decimals(values) -> int:
    """Decimals so that J of this magnitude shows about seven significant digits."""
    finite = [abs(v) for v in values if v is not None and math.isfinite(v) and 0 < abs(v) < SCI_ABOVE]
    if not finite:
        return 4
    mag = math.floor(math.log10(min(finite)))
    return int(min(6, max(2, 6 - mag)))


def _macro_name(*parts) -> str:
    name = "".join(re.sub(r"[^A-Za-z]", "", str(p)) for p in parts)
    return name


def _float(v):
    return math.inf if v is None else float(v)


# ================================================================== statistics
def _plant_order(recs) -> list[str]:
    present = list(dict.fromkeys(r["plant"] for r in recs))
    return [p for p in paper.PLANTS if p in present] + [p for p in present if p not in paper.PLANTS]


# which runs may be "best": one rule for the tables and the study's robustness phase
from ..study.tuning_study import best_index as _best, may_be_best as _ok  # noqa: E402


def summarize(records: list[dict], *, stable_best: bool = False) -> dict:
    """Statistics per plant and algorithm (what the tables, figures and macros show).

    ``std`` is the sample standard deviation (``ddof = 1``, MATLAB's ``std``;
    None for a single run). With ``stable_best`` a run whose controller is
    unstable (``stable_ea`` / ``stable`` False in its record) is no "best"
    value: the best run, the best polished run, the optimum and the near-optimum
    counts are taken over the other runs (over all runs only when none is
    stable; the ``*_stable`` fields then say False). Means and standard
    deviations are over all runs either way.
    """
    out = {"plants": {}, "order": _plant_order(records), "stable_best": bool(stable_best)}
    for p in out["order"]:
        recs_p = [r for r in records if r["plant"] == p]
        entry = {"algorithms": {}, "units": len(recs_p)}
        for a in [a for a in ALGORITHMS if any(r["algorithm"] == a for r in recs_p)]:
            rs = sorted((r for r in recs_p if r["algorithm"] == a), key=lambda r: r["run"])
            J = np.array([_float(r["J"]) for r in rs])
            Jp = np.array([_float(r["J_polished"]) for r in rs])
            ib = _best(rs, J, "stable_ea", stable_best)
            ip = _best(rs, Jp, "stable", stable_best)
            fin = J[np.isfinite(J)]
            with np.errstate(over="ignore", invalid="ignore"):
                std = float(np.std(J, ddof=1)) if fin.size == J.size and J.size > 1 else None
            st = {
                "runs": len(rs),
                "mean": float(np.mean(J)) if fin.size == J.size else math.inf,
                "std": std,
                "min": float(J[ib]), "max": float(np.max(J)),
                "best_run": int(rs[ib]["run"]), "best_gains": list(rs[ib]["gains"]),
                "best_stable": rs[ib].get("stable_ea"),
                "polished_min": float(Jp[ip]), "polished_best_run": int(rs[ip]["run"]),
                "polished_best_gains": list(rs[ip]["polished_gains"]),
                "polished_best_stable": rs[ip].get("stable"),
                "polish_converged": int(sum(bool(r.get("polish", {}).get("success")) for r in rs)),
                "stable_runs": int(sum(r.get("stable") is True for r in rs)),
                "stable_ea_runs": int(sum(r.get("stable_ea") is True for r in rs)),
            }
            if p in paper.TABLE3:
                pm, ps = paper.TABLE3[p][a]
                st.update(paper_mean=pm, paper_std=ps, rel_mean_pct=_rel_pct(st["mean"], pm))
            entry["algorithms"][a] = st
        algs = entry["algorithms"]
        ipol = _best(recs_p, [_float(r["J_polished"]) for r in recs_p], "stable", stable_best)
        best_pol = recs_p[ipol]
        entry["optimum"] = {"J": _float(best_pol["J_polished"]), "gains": list(best_pol["polished_gains"]),
                            "algorithm": best_pol["algorithm"], "run": int(best_pol["run"]),
                            "stable": best_pol.get("stable"),
                            "spectral_radius": best_pol.get("spectral_radius"),
                            "slowest_time_constant": best_pol.get("slowest_time_constant")}
        may_ea = [r for r in recs_p if not stable_best or _ok(r, "stable_ea")]
        entry["ea_best"] = min((_float(r["J"]) for r in may_ea), default=math.inf)
        Jopt = entry["optimum"]["J"]
        entry["near_optimum"] = {a: int(sum(_float(r["J"]) <= Jopt * (1 + NEAR) + 1e-300
                                            for r in may_ea if r["algorithm"] == a)) for a in algs}
        entry["polished_near_optimum"] = int(sum(_float(r["J_polished"]) <= Jopt * (1 + 1e-6)
                                                 for r in recs_p if not stable_best or _ok(r)))
        entry["stable_runs"] = int(sum(r.get("stable") is True for r in recs_p))
        entry["stable_ea_runs"] = int(sum(r.get("stable_ea") is True for r in recs_p))
        if algs:
            key_mean = lambda a: (algs[a]["mean"], algs[a]["min"])
            entry["lowest_mean"] = min(algs, key=key_mean)
            entry["highest_mean"] = max(algs, key=key_mean)
            with_std = [a for a in algs if algs[a]["std"] is not None]
            entry["lowest_std"] = min(with_std, key=lambda a: algs[a]["std"]) if with_std else None
        r0 = recs_p[0]
        entry.update(step=r0["step"], horizon=r0["horizon"], time_unit=r0.get("time_unit", ""),
                     name=r0.get("plant_name", p))
        out["plants"][p] = entry
    return out


def _fidelity(plants, steps) -> dict:
    """J of the paper's 12 gain sets by our cost (for the paper plants among ``plants``)."""
    from ..loop.problem import Problem
    out = {}
    for p in plants:
        if p not in paper.GAINS:
            continue
        prob = Problem(p, step=steps.get(p))
        out[p] = {a: float(prob.cost(paper.gains(p, a))) for a in paper.ALGORITHMS}
    return out


def _rga(plants) -> dict:
    from ..plants.registry import load_plant
    return {p: np.asarray(load_plant(p).rga(), dtype=float).tolist() for p in plants}


# ================================================================== tables
def _table(caption: str, label: str, colspec: str, header: list[str], body: list[str],
           note: str | None = None, size: str = r"\small") -> str:
    lines = [r"% generated by toolkit.report.paper -- do not edit", r"\begin{table}[htbp]", r"\centering",
             size, rf"\caption{{{caption}}}", rf"\label{{{label}}}", rf"\begin{{tabular}}{{{colspec}}}",
             r"\toprule", *header, r"\midrule", *body, r"\bottomrule", r"\end{tabular}"]
    if note:
        lines += [r"\par\smallskip", rf"\parbox{{0.95\linewidth}}{{\footnotesize {note}}}"]
    lines += [r"\end{table}", ""]
    return "\n".join(lines)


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
            cells = [name, _dag(ALG_LABEL[a], stable)] + [fmt(v, 6) for v in g[i0:i0 + 3]]
            cells += [_fmt_exact(v, 6) for v in pg[i0:i0 + 3]] if pg is not None else [DASH] * 3
            body.append(" & ".join(cells) + r" \\")
        if k < len(order) - 1:
            body.append(r"\addlinespace")
    header = [r" & & \multicolumn{3}{c}{This study} & \multicolumn{3}{c}{Paper (Table %s)} \\"
              % ("I" if loop == 1 else "II"),
              r"\cmidrule(lr){3-5}\cmidrule(lr){6-8}",
              rf"Process & Algorithm & $K_{{p{idx}}}$ & $K_{{i{idx}}}$ & $K_{{d{idx}}}$ & "
              rf"$K_{{p{idx}}}$ & $K_{{i{idx}}}$ & $K_{{d{idx}}}$ \\"]
    cap = (f"Tuned controller parameters of loop {loop}: the EA gains of the best of the runs "
           f"of each algorithm, and the polished optimum (Ipopt from the EA results, best over all "
           f"runs), beside the paper's Table {'I' if loop == 1 else 'II'}"
           + (" (best over the runs whose closed loop is stable)" if summary.get("stable_best") else "")
           + "." + (_DAGGER_NOTE if unstable else ""))
    return _table(cap, f"tab:gains{loop}", "llrrrrrr", header, body)


def _table3(summary) -> str:
    body = []
    unstable = False
    order = summary["order"]
    for k, p in enumerate(order):
        e = summary["plants"][p]
        algs = e["algorithms"]
        vals = [v for a in algs for v in (algs[a]["mean"], algs[a]["min"], algs[a].get("paper_mean"))]
        d = _j_decimals(vals + [e["optimum"]["J"]])
        for j, a in enumerate(algs):
            s = algs[a]
            name = tex_escape(paper.PLANT_NAMES.get(p, e["name"])) if j == 0 else ""
            unstable = unstable or s.get("best_stable") is False or s.get("polished_best_stable") is False
            cells = [name, ALG_LABEL[a], fmt(s["mean"], d), fmt(s["std"], d),
                     _dag(fmt(s["min"], d), s.get("best_stable")),
                     _dag(fmt(s["polished_min"], d), s.get("polished_best_stable")),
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
           "runs, the best run, and the best polished $J$ over that algorithm's runs, beside the "
           "paper's Table III; $\\Delta$mean is the relative difference of our mean from the paper's"
           + ("; best and polished $J$ are over the runs whose closed loop is stable" if summary.get("stable_best")
              else "") + "." + (_DAGGER_NOTE if unstable else ""))
    return _table(cap, "tab:consistency", "llrrrrrrr", header, body, size=r"\footnotesize")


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
    return _table(cap, "tab:rga", "llrrrrr", header, body)


def _fidelity_table(fid) -> str:
    body = []
    plants = list(fid)
    for k, p in enumerate(plants):
        d = _j_decimals(list(fid[p].values()))
        for j, a in enumerate(paper.ALGORITHMS):
            J = fid[p][a]
            pm = paper.j_mean(p, a)
            cells = [tex_escape(paper.PLANT_NAMES[p]) if j == 0 else "", ALG_LABEL[a], fmt(J, d), fmt(pm, d),
                     fmt(_rel_pct(J, pm), 4)]
            body.append(" & ".join(cells) + r" \\")
        if k < len(plants) - 1:
            body.append(r"\addlinespace")
    header = [r"Process & Alg. & $J$(paper gains), our cost & paper mean $J$ & $\Delta$ (\%) \\"]
    cap = ("Fidelity of our cost: the paper's twelve gain sets (Tables I and II) evaluated by our "
           "discretized closed loop, against the paper's Table III mean for the same plant and "
           "algorithm. The paper's gains are its best run, its mean is over five runs, so a small "
           "negative $\\Delta$ is expected.")
    return _table(cap, "tab:fidelity", "llrrr", header, body)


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
        d = _j_decimals([_float(r["J_polished"]) for r in rs])
        for r in sorted(rs, key=lambda r: (ALGORITHMS.index(r["algorithm"]), r["run"])):
            pol = r.get("polish", {})
            it = pol.get("iterations")
            cells = [p, ALG_LABEL[r["algorithm"]], str(r["run"]), _dag(fmt(_float(r["J"]), d), r.get("stable_ea")),
                     _dag(fmt(_float(r["J_polished"]), d), r.get("stable")), fmt(r.get("spectral_radius"), 6),
                     tex_escape(pol.get("status", "")).replace(r"\_", r"\_\allowbreak "),
                     str(it) if it is not None else DASH, fmt(r.get("wall_time", {}).get("total"), 1)]
            lines.append(" & ".join(cells) + r" \\")
    lines += [r"\end{longtable}", "}", ""]
    return "\n".join(lines)


def _lags_tex(poly) -> str:
    """``prod (tau s + 1)`` for a polynomial with real negative roots, else the polynomial."""
    c = np.asarray(poly, dtype=float)
    if c.size == 1:
        return ""
    c = c / c[-1]
    roots = np.roots(c)
    if np.all(np.abs(roots.imag) < 1e-12) and np.all(roots.real < 0):
        taus = sorted((-1.0 / r.real for r in roots), reverse=True)
        f = [f"({t:.6g}s+1)" for t in taus]
        return f[0][1:-1] if len(f) == 1 else "".join(f)
    terms = []
    for k, a in enumerate(c):
        pw = c.size - 1 - k
        if a == 0:
            continue
        s_ = {0: "", 1: "s"}.get(pw, f"s^{{{pw}}}")
        terms.append(f"{a:.6g}{s_}" if (a != 1 or pw == 0) else s_)
    return " + ".join(terms).replace("+ -", "- ")


def _element_tex(el) -> str:
    if el.gain == 0:
        return "$0$"
    num = _lags_tex(el.num)
    den = _lags_tex(el.den)
    top = f"{el.gain:.6g}" + (f"({num})" if num else "")
    if el.delay:
        top += r"e^{-s}" if el.delay == 1 else rf"e^{{-{el.delay:.6g}s}}"
    return rf"$\dfrac{{{top}}}{{{den}}}$" if den else f"${top}$"


def _plants_table(plants) -> str:
    from ..plants.registry import load_plant
    body = []
    for p in plants:
        pl = load_plant(p)
        if pl.shape != (2, 2):
            continue
        cells = [tex_escape(paper.PLANT_NAMES.get(p, pl.name)) + f" ({p})"]
        cells += [_element_tex(pl[i, j]) for i in range(2) for j in range(2)]
        cells += [f"{pl.horizon:g}" if pl.horizon else DASH, tex_escape(pl.time_unit)]
        body.append(" & ".join(cells) + r" \\[6pt]")
    header = [r"Process & $g_{11}(s)$ & $g_{12}(s)$ & $g_{21}(s)$ & $g_{22}(s)$ & $T$ & unit \\"]
    cap = ("The four plants as simulated (the paper's equations (2)--(5)), from the package's catalogue, "
           "with the horizon $T$ of the cost integral.")
    return _table(cap, "tab:plants", "lllllrl", header, body)


def _settings_table(records) -> str:
    body = []
    for a in ALGORITHMS:
        opts = next((r.get("ea_options") for r in records if r["algorithm"] == a and r.get("ea_options")), None)
        if not opts:
            continue
        items = [f"{tex_escape(k)} = {tex_escape(_opt(v))}" for k, v in opts.items() if k not in ("budget", "target")]
        body.append(rf"{ALG_LABEL[a]} & \parbox[t]{{0.78\linewidth}}{{\raggedright {', '.join(items)}}} \\")
        body.append(r"\addlinespace")
    import inspect
    from ..optimize.ipopt_polish import polish
    pol = {k: v.default for k, v in inspect.signature(polish).parameters.items()
           if v.kind is inspect.Parameter.KEYWORD_ONLY and k != "print_level" and v.default is not None}
    pol.update(next((r.get("polish_options") for r in records if r.get("polish_options")), None) or {})
    body.append(r"Ipopt polish & \parbox[t]{0.78\linewidth}{\raggedright "
                + ", ".join(f"{tex_escape(k)} = {tex_escape(_opt(v))}" for k, v in pol.items()) + r"} \\")
    header = [r"Algorithm & settings (as recorded in the result files) \\"]
    return _table("Settings of the optimizers, read back from the result files.", "tab:settings", "ll",
                  header, body)


def _opt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


# ================================================================== stability and robustness
# computed and stored by the reproduce study's robustness phase (toolkit.study.tabulated)
from ..study.tabulated import ROB_CORNERS, ROB_CORNERS_QUICK, ROB_REL, ROB_SEED  # noqa: E402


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
    from ..study.tabulated import robustness_key, robustness_store
    store = robustness_store(results_dir)
    ctrls = _controllers(summary)
    out = {}
    for p, rows in ctrls.items():
        e = summary["plants"][p]
        out[p] = []
        for c in rows:
            a = store.read(robustness_key(p, e["step"], e["horizon"], c["gains"], corners, seed))
            if a is None:
                raise FileNotFoundError(f"{p} {c['label']}: no robustness figures in {store.file.path} "
                                        f"({corners} corners, seed {seed}); run the study again to compute them")
            verdict = c["stable"] if c["stable"] is not None else bool(a["stable"])
            out[p].append(dict(c, analysis=a, verdict=verdict))
    n_ctrl = sum(len(r) for r in ctrls.values())
    phase = (meta or {}).get("robustness") or {}
    computed = int(phase.get("computed", 0))
    timing = {"seconds": float(phase.get("seconds", 0.0)), "computed": computed, "cached": n_ctrl - computed,
              "controllers": n_ctrl, "corners": int(corners), "seed": int(seed), "rel": ROB_REL}
    return out, timing


def _slowest_tau(rho, h):
    """The slowest closed-loop time constant ``-h / ln rho`` of a stable sampled loop (None if ``rho >= 1``)."""
    if rho is None or not (0.0 < float(rho) < 1.0):
        return None
    return -float(h) / math.log(float(rho))


def _sig_decimals(values, digits: int = 6) -> int:
    """Decimals that show about ``digits`` significant digits of the smallest finite value."""
    finite = [abs(v) for v in values if v is not None and math.isfinite(v) and 0 < abs(v) < SCI_ABOVE]
    if not finite:
        return 2
    return int(min(6, max(0, digits - 1 - math.floor(math.log10(min(finite))))))


def _robustness_table(summary, rob, timing) -> str:
    body = []
    order = [p for p in summary["order"] if rob.get(p)]
    slow = False
    for k, p in enumerate(order):
        e = summary["plants"][p]
        d = _sig_decimals([r["analysis"]["J"] for r in rob[p]])
        for j, r in enumerate(rob[p]):
            a = r["analysis"]
            tau = _slowest_tau(a["spectral_radius"], e["step"])
            tcell = fmt(tau, 1)
            if tau is not None and tau > e["horizon"]:
                tcell, slow = rf"$\mathbf{{{tcell.strip('$')}}}$", True
            m = a["margins"] + [{}] * (2 - len(a["margins"]))
            cells = [tex_escape(p) if j == 0 else "", r["label"], fmt(a["J"], d),
                     "yes" if r["verdict"] else r"\textbf{no}", fmt(a["spectral_radius"], 6), tcell,
                     fmt(a["Lcm_db"], 2)]
            for mi in m[:2]:
                cells += [fmt(mi.get("gain_margin_db"), 2), fmt(mi.get("phase_margin_deg"), 1)]
            cells += [fmt(a["J_worst_20pct"], d), str(a["worst_case_unstable"])]
            body.append(" & ".join(cells) + r" \\")
        if k < len(order) - 1:
            body.append(r"\addlinespace")
    pct = f"{100 * timing['rel']:g}"
    from .analysis import _corner_parameters
    npar = sorted({_corner_parameters(p) for p in order})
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
           "of each loop with the other loop closed; worst $J$: the largest $J$ when every plant gain and "
           f"delay is off by $\\pm{pct}\\,\\%$, over {timing['corners']} corners drawn at random (seed "
           f"{timing['seed']}) from the {corners_text}, and unst.: how many of those corners are unstable.")
    return _table(cap, "tab:robustness", "llrlrrrrrrrrr", header, body, size=r"\footnotesize")


# ================================================================== figures
def _style():
    import matplotlib
    return matplotlib.rc_context({
        "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
        "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.1, "axes.grid": True,
        "grid.alpha": 0.3, "grid.linewidth": 0.5, "figure.dpi": 100, "pdf.fonttype": 3,
        "savefig.bbox": "tight", "savefig.pad_inches": 0.02, "axes.spines.top": False,
        "axes.spines.right": False, "legend.frameon": False,
    })


@contextlib.contextmanager
def _drawing():
    """Matplotlib on its file backend, with the overflow warnings of log axes over J up to 1e100
    (harmless) silenced."""
    import warnings

    import matplotlib
    matplotlib.use("Agg", force=True)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        yield


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with np.errstate(all="ignore"):  # log axes over J up to 1e100 overflow harmlessly
        fig.savefig(tmp, format="pdf", metadata={"CreationDate": None, "Creator": "toolkit.report.paper"})
    os.replace(tmp, path)


def _finish(fig, path: Path, rect=None) -> Path:
    """Lay out ``fig`` (``tight_layout``, within ``rect``), save it to ``path`` and close it."""
    import matplotlib.pyplot as plt
    fig.tight_layout(**({} if rect is None else {"rect": rect}))
    _save(fig, path)
    plt.close(fig)
    return path


def _response_curves(prob, entry) -> list[tuple]:
    """``(algorithm, simulation, J)`` of each algorithm's best run and of the polished optimum
    (last). A best run whose J is far above the optimum (more than :data:`POOR` times) is a poor,
    often unstable, controller: its response would only flatten the axes, so it is not simulated
    (``None``) and :func:`_plot_loop` only names it in the legend."""
    curves = [(a, s["best_gains"], s["min"]) for a, s in entry["algorithms"].items()]
    curves.append(("polished", entry["optimum"]["gains"], entry["optimum"]["J"]))
    Jopt = entry["optimum"]["J"]

    def poor(a, J):
        return a != "polished" and not (math.isfinite(J) and J <= POOR * Jopt)

    return [(a, None if poor(a, J) else prob.simulate(np.asarray(g, dtype=float)), J) for a, g, J in curves]


def _plot_loop(ay, au, prob, sims, i: int, pol_label: str = "polished optimum") -> None:
    """Loop ``i`` of the :func:`_response_curves` ``sims``: ``y_i`` with its set-point on ``ay``, ``u_i`` on ``au``."""
    t = sims[-1][1].t
    ay.plot(t, np.full_like(t, prob.setpoints[i]), color="0.5", ls=":", lw=1.0, label="set-point")
    for a, s, J in sims:
        lab = ALG_LABEL[a] if a != "polished" else pol_label
        kw = dict(color=COLORS[a], ls="--" if a == "polished" else "-", lw=0.9 if a == "polished" else 1.1)
        if s is None:
            jt = _sci(J, 2) if math.isfinite(J) else r"\infty"
            ay.plot([], [], label=f"{lab} (best $J = {jt}$, not drawn)", **kw)
            continue
        ay.plot(s.t, s.y[i], label=lab, **kw)
        au.plot(s.t, s.u[i], **kw)


def _response_figure(p: str, entry: dict, out: Path) -> Path:
    """y_i(t) with set-points (top row) and u_i(t) (bottom row), best run of each algorithm
    and the polished optimum."""
    import matplotlib.pyplot as plt
    from ..loop.problem import Problem

    prob = Problem(p, step=entry["step"])
    plant = prob.plant
    pol_label = "polished optimum" if entry["optimum"].get("stable") is not False else "polished (unstable)"
    sims = _response_curves(prob, entry)
    n = prob.n
    unit = plant.time_unit
    with _style():
        fig, axes = plt.subplots(2, n, figsize=(6.3, 4.2), sharex=True, squeeze=False)
        for i in range(n):
            ay, au = axes[0, i], axes[1, i]
            _plot_loop(ay, au, prob, sims, i, pol_label)
            ay.set_xlim(0, prob.horizon)
            ay.set_ylabel(f"$y_{i + 1}$ ({plant.outputs[i]})")
            au.set_ylabel(f"$u_{i + 1}$ ({plant.inputs[i]})")
            au.set_xlabel(f"time $t$ ({unit})")
            ay.set_title(f"loop {i + 1}: process variable")
            au.set_title(f"loop {i + 1}: manipulated variable")
        h, lab = axes[0, 0].get_legend_handles_labels()
        ncol = 5 if max(len(x) for x in lab) < 20 else 3
        fig.legend(h, lab, loc="lower center", ncol=min(len(lab), ncol), bbox_to_anchor=(0.5, -0.01))
        fig.suptitle(f"{plant.name} ({p}): step responses, unit set-point steps at $t = 0$", y=0.995)
        return _finish(fig, out / f"{p}-response.pdf", rect=(0, 0.05 if ncol == 5 else 0.08, 1, 0.98))


def tex_free(s: str) -> str:
    """A signal name safe for matplotlib's mathtext-free labels."""
    return str(s).replace("_", r"\_").replace("$", "")


def _step_curve(hist, grid):
    """Best J so far at each evaluation count of ``grid`` (NaN before the first record)."""
    h = np.asarray([[row[0], _float(row[1])] for row in hist], dtype=float).reshape(-1, 2)
    if h.size == 0:
        return np.full(grid.size, np.nan)
    idx = np.searchsorted(h[:, 0], grid, side="right") - 1
    out = np.where(idx >= 0, h[np.clip(idx, 0, None), 1], np.nan)
    return np.where(np.isfinite(out), out, np.nan)


def _convergence_figure(p: str, entry: dict, records: list[dict], out: Path) -> Path:
    import matplotlib.pyplot as plt

    with _style():
        fig, ax = plt.subplots(figsize=(3.1, 3.0))
        finals, lows, highs = [], [], []
        for a in entry["algorithms"]:
            hists = [r["history"] for r in records if r["plant"] == p and r["algorithm"] == a]
            grid = np.unique(np.concatenate([np.asarray(h, dtype=float).reshape(-1, 2)[:, 0] for h in hists]))
            curves = np.array([_step_curve(h, grid) for h in hists])
            with np.errstate(all="ignore"):
                import warnings
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    med = np.nanmedian(curves, axis=0)
                    lo, hi = np.nanmin(curves, axis=0), np.nanmax(curves, axis=0)
            ax.fill_between(grid, lo, hi, color=COLORS[a], alpha=0.18, lw=0, step="post")
            ax.step(grid, med, where="post", color=COLORS[a], label=f"{ALG_LABEL[a]} (median, {len(hists)} runs)")
            finals += [v for v in hi[-1:] if np.isfinite(v)]
            lows += [v for v in lo if np.isfinite(v) and v > 0]
            highs += [v for v in hi if np.isfinite(v) and v > 0]
        Jopt = entry["optimum"]["J"]
        refs = [Jopt] if math.isfinite(Jopt) and Jopt > 0 else []
        ax.axhline(Jopt, color="k", ls="--", lw=0.8, label="polished optimum")
        if p in paper.TABLE3:
            best_paper = min(m for m, _ in paper.TABLE3[p].values())
            ax.axhline(best_paper, color="0.5", ls=":", lw=0.9, label="paper, best mean")
            refs.append(best_paper)
        ax.set_yscale("log")
        # the interesting part is near the optimum: the first generations (often unstable,
        # J up to 1e100) are cut off above max(10 J*, 2 x the worst final value)
        if lows or refs:
            bottom = 0.9 * min(lows + refs)
            top = max([10 * r for r in refs] + [2 * f for f in finals])
            top = min(top, 1.5 * max(highs + refs))
            if top > bottom:
                ax.set_ylim(bottom, top)
        ax.set_xlabel("cost evaluations")
        ax.set_ylabel("best $J$ so far")
        ax.set_title(f"{entry['name']} ({p})")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, fontsize=6.5)
        return _finish(fig, out / f"{p}-convergence.pdf")


def _figure_env(graphics, caption: str, label: str, *, half: bool = False, hfill_last: bool = False) -> list[str]:
    """The lines of a figure environment: each of ``graphics`` at full width, or with ``half`` at
    half width, two to a row (``hfill_last``: an odd last one is followed by ``\\hfill``, not by
    the row break)."""
    lines = [r"\begin{figure}[htbp]", r"\centering"]
    for k, g in enumerate(graphics):
        if not half:
            lines.append(rf"\includegraphics[width=\linewidth]{{{g}}}")
            continue
        lines.append(rf"\includegraphics[width=0.49\linewidth]{{{g}}}%")
        lines.append(r"\hfill" if k % 2 == 0 and (hfill_last or k < len(graphics) - 1) else r"\par\medskip")
    return lines + [rf"\caption{{{caption}}}", rf"\label{{{label}}}", r"\end{figure}", ""]


def _figures_tex(summary, have_conv) -> str:
    lines = [r"% generated by toolkit.report.paper -- do not edit"]
    for p in summary["order"]:
        e = summary["plants"][p]
        figs = PAPER_FIGS.get(p)
        cf = f" (the paper's Figs.~{figs[0]} and~{figs[1]})" if figs else ""
        lines += _figure_env([f"generated/{p}-response.pdf"],
                             rf"{tex_escape(e['name'])} ({p}): process variables $y_i(t)$ with their "
                             rf"set-points (top) and manipulated variables $u_i(t)$ (bottom) for the best run of each "
                             rf"algorithm and the polished optimum{cf}.", f"fig:response-{p}")
    conv = [p for p in summary["order"] if p in have_conv]
    if conv:
        lines += _figure_env([f"generated/{p}-convergence.pdf" for p in conv],
                             r"Convergence: best $J$ found versus cost evaluations, median (line) and "
                             r"min--max band (shaded) over the runs of each algorithm; dashed, the polished "
                             r"optimum; dotted, the paper's best Table~III mean. Log scale.", "fig:convergence",
                             half=True, hfill_last=True)
    return "\n".join(lines)


# ================================================================== numbers.tex
def _fmt_macro(x, decimals) -> str:
    return fmt(x, decimals, math_mode=False)


def _macro_defs(defs) -> list[str]:
    """A ``\\providecommand``/``\\renewcommand`` line for each ``(name, value)`` of ``defs``
    (the first value of a name defined twice), so that a re-``\\input`` is harmless."""
    lines, seen = [], set()
    for name, value in defs:
        if name not in seen:
            seen.add(name)
            lines.append(rf"\providecommand{{\{name}}}{{}}\renewcommand{{\{name}}}{{{value}}}")
    return lines


def _stability_sentence(summary, records) -> str:
    """How many runs ended stable, from the records (a sentence for the report's text)."""
    n = len(records)
    st = sum(r.get("stable") is True for r in records)
    st_ea = sum(r.get("stable_ea") is True for r in records)
    unknown = sum(r.get("stable") is None for r in records)
    text = (f"{st} of the {n} runs ended with a closed-loop stable polished controller, and the EA's own "
            f"gains were stable in {st_ea}")
    if st == n:
        return text + "; no run ended unstable."
    per = ", ".join(f"{tex_escape(p)} {summary['plants'][p]['stable_runs']} of {summary['plants'][p]['units']}"
                    for p in summary["order"])
    text += f" (stable polished controllers per plant: {per})"
    if unknown:
        text += f"; {unknown} records carry no verdict"
    return text + r". Unstable controllers are marked $^\dagger$ in the tables and are not taken as best values."


def _numbers_tex(summary, records, fid, rgas, meta, rob=None, timing=None) -> str:
    defs: list[tuple[str, str]] = []

    def d(name, value):
        defs.append((name, value))

    n_units = len(records)
    runs = sorted({r["run"] for r in records})
    budgets = sorted({r["budget"] for r in records})
    seeds0 = sorted({r.get("seed0") for r in records if r.get("seed0") is not None})
    d("Runs", str(len(runs)) if records else DASH)
    d("Budget", ", ".join(str(b) for b in budgets) if budgets else DASH)
    d("SeedZero", ", ".join(str(s) for s in seeds0) if seeds0 else DASH)
    d("NumUnits", str(n_units))
    d("NumPlants", str(len(summary["order"])))
    d("NumAlgorithms", str(len({r["algorithm"] for r in records})))
    d("Jobs", str(meta.get("jobs", DASH)))
    wall = meta.get("wall_time")
    d("WallTime", _fmt_macro(wall, 1) if wall is not None else DASH)
    d("WallTimeMin", _fmt_macro(wall / 60, 1) if wall is not None else DASH)
    cpu = sum(float(r.get("wall_time", {}).get("total", 0.0)) for r in records)
    d("UnitTime", _fmt_macro(cpu, 1))
    ea_t = sum(float(r.get("wall_time", {}).get("ea", 0.0)) for r in records)
    pol_t = sum(float(r.get("wall_time", {}).get("polish", 0.0)) for r in records)
    d("EATime", _fmt_macro(ea_t, 1))
    d("PolishTime", _fmt_macro(pol_t, 1))
    conv = sum(bool(r.get("polish", {}).get("success")) for r in records)
    d("PolishConverged", str(conv))
    improved = sum(bool(r.get("polish", {}).get("improved")) for r in records)
    d("PolishImproved", str(improved))
    vers = records[0].get("versions", {}) if records else {}
    for key, name in (("python", "PythonVersion"), ("numpy", "NumpyVersion"), ("scipy", "ScipyVersion"),
                      ("casadi", "CasadiVersion"), ("toolkit", "ToolkitVersion"), ("platform", "PlatformName")):
        d(name, tex_escape(vers.get(key, "unknown")))
    d("StudyKind", "quick" if meta.get("quick") else "full")
    d("GainLo", _fmt_macro(records[0]["bounds"][0], 0) if records else DASH)
    d("GainHi", _fmt_macro(records[0]["bounds"][1], 0) if records else DASH)
    d("WeightOne", _fmt_macro(records[0]["weights"][0], 0) if records else DASH)
    d("WeightTwo", _fmt_macro(records[0]["weights"][1], 0) if records else DASH)
    d("PaperRuns", str(paper.RUNS))
    d("Near", _fmt_macro(100 * NEAR, 0))
    modes = sorted({str(r.get("stability")) for r in records if r.get("stability")})
    d("StabilityMode", ", ".join(tex_escape(m) for m in modes) if modes else DASH)
    d("NumStable", str(sum(r.get("stable") is True for r in records)))
    d("NumStableEA", str(sum(r.get("stable_ea") is True for r in records)))
    d("NumUnstable", str(sum(r.get("stable") is False for r in records)))
    d("StabilitySentence", _stability_sentence(summary, records) if records else DASH)
    timing = timing or {}
    rob = rob or {}
    d("RobCorners", str(timing.get("corners", DASH)))
    d("RobSeed", str(timing.get("seed", DASH)))
    d("RobRel", _fmt_macro(100 * timing["rel"], 0) if timing else DASH)
    # seconds to compute the figures (as cached: the same on every re-run)
    d("RobTime", _fmt_macro(sum(float(r["analysis"].get("seconds", 0.0)) for rows in rob.values() for r in rows), 1)
      if rob else DASH)
    d("NumRobControllers", str(timing.get("controllers", DASH)))
    paper_rows = [r for rows in rob.values() for r in rows if r["kind"].startswith("paper_")]
    d("NumPaperSetsChecked", str(len(paper_rows)))
    d("NumPaperSetsStable", str(sum(bool(r["verdict"]) for r in paper_rows)))
    slow = [(p, r) for p, rows in rob.items() for r in rows
            if r["verdict"] and (_slowest_tau(r["analysis"]["spectral_radius"], summary["plants"][p]["step"]) or 0)
            > summary["plants"][p]["horizon"]]
    d("NumSlowControllers", str(len(slow)))
    d("SlowPlants", ", ".join(tex_escape(p) for p in dict.fromkeys(p for p, _ in slow)) or "none")

    counts = {k: {a: 0 for a in ALGORITHMS} for k in ("lowest_mean", "highest_mean", "lowest_std")}
    paper_counts = {k: {a: 0 for a in ALGORITHMS} for k in ("lowest_mean", "highest_mean", "lowest_std")}
    for p in paper.PLANTS:
        t3 = paper.TABLE3[p]
        paper_counts["lowest_mean"][min(t3, key=lambda a: t3[a][0])] += 1
        paper_counts["highest_mean"][max(t3, key=lambda a: t3[a][0])] += 1
        paper_counts["lowest_std"][min(t3, key=lambda a: t3[a][1])] += 1

    plants_all = list(paper.PLANTS) + [p for p in summary["order"] if p not in paper.PLANTS]
    pol_vs_paper = []
    for p in plants_all:
        e = summary["plants"].get(p)
        P = _macro_name(p)
        if not P:
            continue
        if e is None:
            for nm in ("Name", "Horizon", "Step", "TimeUnit", "Jpol", "JpolAlg", "JeaBest", "PolishGain",
                       "LowestMeanAlg", "HighestMeanAlg", "LowestStdAlg", "Units", "NearOpt",
                       "PolNearOpt", "PolVsPaper", "PaperGainsBest", "PaperBestMean", "PaperBestMeanAlg",
                       "UnitTime", "StableRuns", "StableEARuns", "TauOpt", "LcmOpt", "JworstOpt"):
                d(nm + P, DASH)
            for a in ALGORITHMS:
                for nm in ("Mean", "Std", "Min", "Polished", "PaperMean", "PaperStd", "RelMean", "Fid",
                           "FidRel", "NearOpt"):
                    d(nm + ALG_LABEL[a] + P, DASH)
            continue
        algs = e["algorithms"]
        dec = _j_decimals([s["mean"] for s in algs.values()] + [e["optimum"]["J"]])
        d("Name" + P, tex_escape(e["name"]))
        d("Horizon" + P, f"{e['horizon']:g}")
        d("Step" + P, f"{e['step']:g}")
        d("TimeUnit" + P, tex_escape(e["time_unit"]))
        d("Jpol" + P, _fmt_macro(e["optimum"]["J"], dec)
          + (r"\ensuremath{^\dagger}" if e["optimum"].get("stable") is False else ""))
        d("StableRuns" + P, str(e["stable_runs"]))
        d("StableEARuns" + P, str(e["stable_ea_runs"]))
        pol = next((r["analysis"] for r in rob.get(p, []) if r["kind"] == "polished"), None)
        d("TauOpt" + P, _fmt_macro(_slowest_tau(pol["spectral_radius"], e["step"]), 1) if pol else DASH)
        d("LcmOpt" + P, _fmt_macro(pol["Lcm_db"], 2) if pol else DASH)
        d("JworstOpt" + P, _fmt_macro(pol["J_worst_20pct"], dec) if pol else DASH)
        d("JpolAlg" + P, ALG_LABEL[e["optimum"]["algorithm"]])
        d("JeaBest" + P, _fmt_macro(e["ea_best"], dec))
        d("PolishGain" + P, _fmt_macro(_rel_pct(e["ea_best"], e["optimum"]["J"]), 4))
        for k in ("lowest_mean", "highest_mean", "lowest_std"):
            a = e.get(k)
            d({"lowest_mean": "LowestMeanAlg", "highest_mean": "HighestMeanAlg",
               "lowest_std": "LowestStdAlg"}[k] + P, ALG_LABEL[a] if a else DASH)
            if a:
                counts[k][a] += 1
        d("Units" + P, str(e["units"]))
        d("UnitTime" + P, _fmt_macro(sum(float(r.get("wall_time", {}).get("total", 0.0))
                                         for r in records if r["plant"] == p), 1))
        d("NearOpt" + P, str(sum(e["near_optimum"].values())))
        d("PolNearOpt" + P, str(e["polished_near_optimum"]))
        if p in paper.TABLE3:
            t3 = paper.TABLE3[p]
            ab = min(t3, key=lambda a: t3[a][0])
            d("PaperBestMean" + P, _fmt_macro(t3[ab][0], dec))
            d("PaperBestMeanAlg" + P, ALG_LABEL[ab])
        else:
            d("PaperBestMean" + P, DASH)
            d("PaperBestMeanAlg" + P, DASH)
        if p in fid:
            best_fid = min(fid[p].values())
            d("PaperGainsBest" + P, _fmt_macro(best_fid, dec))
            rel = _rel_pct(e["optimum"]["J"], best_fid)
            d("PolVsPaper" + P, _fmt_macro(rel, 4))
            if rel is not None:
                pol_vs_paper.append(rel)
        else:
            d("PaperGainsBest" + P, DASH)
            d("PolVsPaper" + P, DASH)
        for a in ALGORITHMS:
            A = ALG_LABEL[a]
            s = algs.get(a)
            if s is None:
                for nm in ("Mean", "Std", "Min", "Polished", "PaperMean", "PaperStd", "RelMean", "NearOpt"):
                    d(nm + A + P, DASH)
            else:
                d("Mean" + A + P, _fmt_macro(s["mean"], dec))
                d("Std" + A + P, _fmt_macro(s["std"], dec))
                d("Min" + A + P, _fmt_macro(s["min"], dec))
                d("Polished" + A + P, _fmt_macro(s["polished_min"], dec))
                d("PaperMean" + A + P, _fmt_macro(s.get("paper_mean"), dec))
                d("PaperStd" + A + P, _fmt_macro(s.get("paper_std"), dec))
                d("RelMean" + A + P, _fmt_macro(s.get("rel_mean_pct"), 3))
                d("NearOpt" + A + P, str(e["near_optimum"][a]))
            if p in fid:
                d("Fid" + A + P, _fmt_macro(fid[p][a], dec))
                d("FidRel" + A + P, _fmt_macro(_rel_pct(fid[p][a], paper.j_mean(p, a)), 4))
            else:
                d("Fid" + A + P, DASH)
                d("FidRel" + A + P, DASH)
    for k, nm in (("lowest_mean", "CountLowestMean"), ("highest_mean", "CountHighestMean"),
                  ("lowest_std", "CountLowestStd")):
        for a in ALGORITHMS:
            d(nm + ALG_LABEL[a], str(counts[k][a]))
            d("Paper" + nm + ALG_LABEL[a], str(paper_counts[k][a]))
    fid_rel = [(abs(_rel_pct(fid[p][a], paper.j_mean(p, a))), p, a) for p in fid for a in paper.ALGORITHMS]
    if fid_rel:
        m, p, a = max(fid_rel)
        d("MaxFidRel", _fmt_macro(m, 3))
        d("MaxFidRelSet", f"{ALG_LABEL[a]}/{p}")
        d("NumFidBelowMean", str(sum(fid[p][a] < paper.j_mean(p, a) for p in fid for a in paper.ALGORITHMS)))
        d("NumFid", str(len(fid_rel)))
    else:
        for nm in ("MaxFidRel", "MaxFidRelSet", "NumFidBelowMean", "NumFid"):
            d(nm, DASH)
    rga_diff = [float(np.max(np.abs(np.array(rgas[p]) - paper.rga(p)))) for p in rgas if p in paper.RGA]
    d("MaxRgaDiff", _fmt_macro(max(rga_diff), 6) if rga_diff else DASH)
    d("NumPolBelowPaper", str(sum(r < 0 for r in pol_vs_paper)))
    d("NumPolVsPaper", str(len(pol_vs_paper)))

    lines = [r"% generated by toolkit.report.paper -- do not edit",
             r"% every number the report's text quotes; \providecommand so that a re-\input is harmless",
             *_macro_defs(defs)]
    quick = bool(meta.get("quick"))
    lines.append(r"\newif\ifquickstudy" + (r"\quickstudytrue" if quick else r"\quickstudyfalse"))
    return "\n".join(lines) + "\n"


# ================================================================== summary files
def _summary_csv(records) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    ng = max(len(r["gains"]) for r in records)
    w.writerow(["plant", "algorithm", "run", "seed", "budget", "nfev", "J", "J_polished", "polish_status",
                "polish_iterations", "wall_time_s"] + [f"gain{i + 1}" for i in range(ng)]
               + [f"polished_gain{i + 1}" for i in range(ng)])
    for r in records:
        w.writerow([r["plant"], r["algorithm"], r["run"], r["seed"], r["budget"], r["nfev"],
                    repr(_float(r["J"])), repr(_float(r["J_polished"])), r.get("polish", {}).get("status"),
                    r.get("polish", {}).get("iterations"), f"{r.get('wall_time', {}).get('total', 0.0):.3f}"]
                   + [repr(float(g)) for g in r["gains"]] + [""] * (ng - len(r["gains"]))
                   + [repr(float(g)) for g in r["polished_gains"]] + [""] * (ng - len(r["gains"])))
    return buf.getvalue()


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


# ================================================================== entry point
def generate(results_dir, report_dir, *, meta: dict | None = None, figures: bool = True,
             robustness: bool = True) -> dict:
    """Write every generated report file for the study in ``results_dir`` into ``report_dir``.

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

    Returns
    -------
    dict
        The summary written to ``summary.json``, with ``files`` listing what was written.
    """
    results_dir, out = Path(results_dir), Path(report_dir)
    records = load_results(results_dir)
    if not records:
        raise FileNotFoundError(f"no result files under {results_dir / 'results'}")
    if meta is None:
        meta = read_unit(results_dir / "study.json") or {}
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(records, stable_best=True)
    steps = {p: summary["plants"][p]["step"] for p in summary["order"]}
    fid = _fidelity(summary["order"], steps)
    rgas = _rga(summary["order"])
    rob, timing = {}, None
    if robustness:
        corners = ROB_CORNERS_QUICK if meta.get("quick") else ROB_CORNERS
        rob, timing = _robustness(summary, results_dir, corners=corners, meta=meta)
    files = {
        "table1.tex": _gain_table(summary, 1),
        "table2.tex": _gain_table(summary, 2),
        "table3.tex": _table3(summary),
        "rga.tex": _rga_table(rgas),
        "fidelity.tex": _fidelity_table(fid) if fid else "% generated: no paper plant in the study\n",
        "runs.tex": _runs_table(records, summary),
        "plants.tex": _plants_table(summary["order"]),
        "settings.tex": _settings_table(records),
        "numbers.tex": _numbers_tex(summary, records, fid, rgas, meta, rob, timing),
        "robustness.tex": (_robustness_table(summary, rob, timing) if rob
                           else "% generated: no robustness figures\n"),
        "summary.csv": _summary_csv(records),
    }
    have_conv = set()
    written = []
    if figures:
        with _drawing():
            for p in summary["order"]:
                written.append(_response_figure(p, summary["plants"][p], out).name)
                written.append(_convergence_figure(p, summary["plants"][p], records, out).name)
                have_conv.add(p)
    files["figures.tex"] = _figures_tex(summary, have_conv) if figures else "% generated: no figures\n"
    for name, text in files.items():
        _write_text(out / name, text)
    written += list(files)
    summary.update(fidelity=fid, rga=rgas, meta=meta, files=sorted(written + ["summary.json"]),
                   robustness={p: [{k: r[k] for k in ("label", "kind", "source", "gains", "stable", "verdict")}
                                   | {"analysis": {k: v for k, v in r["analysis"].items() if k != "seconds"}}
                                   for r in rows] for p, rows in rob.items()},
                   robustness_timing=timing)
    atomic_write_json(out / "summary.json", summary)
    return summary


def _main(argv, prog: str, doc: str, generate_fn, subdir: str = "", **kw) -> int:
    """``prog RESULTS_DIR REPORT_DIR [--no-figures]``: ``generate_fn`` and a line saying what it wrote
    (into ``REPORT_DIR/subdir``); a missing study ends with exit status 2."""
    import argparse
    ap = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    ap.add_argument("results_dir")
    ap.add_argument("report_dir")
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)
    try:
        s = generate_fn(args.results_dir, args.report_dir, figures=not args.no_figures, **kw)
    except FileNotFoundError as e:
        ap.exit(2, f"error: {e}\n")
    print(f"wrote {len(s['files'])} files to {Path(args.report_dir) / subdir if subdir else args.report_dir}")
    return 0


def main(argv=None) -> int:
    return _main(argv, "python -m toolkit.report.paper", __doc__, generate)


if __name__ == "__main__":
    raise SystemExit(main())
