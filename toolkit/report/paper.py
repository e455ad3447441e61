"""The report's paper section: tables, figures and macros of the reproduction, from a study's
result files.

:func:`generate` is the composition: read the stores, :func:`summarize` (a pure function of
the records and stores: plain data out, :mod:`toolkit.report.paper_summary`) and :func:`render`
(that data to LaTeX tables, ``numbers.tex`` macros from :mod:`toolkit.report.paper_numbers`, and
figures, written to files). The prose is in ``report/report.tex``; it quotes the macros of
``numbers.tex`` and branches on its conditionals.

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
from pathlib import Path

import numpy as np

from ..plants import paper as paper
from ..study import ALGORITHMS, atomic_write_json, load_results, read_unit
from ..study.engineering import read_engineering
from ..study.paper_inputs import read_paper_inputs
from ..study.tabulated import ROB_CORNERS, ROB_CORNERS_QUICK, ROB_FILE, ROB_SEED
from ..study.tuning_study import COMPARISON_BUDGETS, polish_settings
from .command import section_main
from .engineering import ENGINEERING_FILES, render_engineering
from .figures import (COLORS, draw_all, figure_env, finish, step_curve, style, submit_figure, write_figure,
                      write_text)
from .latex import (ALG_LABEL, DASH, dagger, element_tex, fmt, fmt_exact, fmt_sig, j_decimals, sig_decimals,
                    table, tex_escape)
from .paper_numbers import WORST_SIG, numbers_tex, worst_cell
from .paper_summary import FLOOR_FACTOR, fidelity_floor, read_robustness, summarize
from .records import corner_parameters, cost_float, rel_pct, run_statistics, slowest_tau

__all__ = ["generate", "summarize", "render", "ROB_CORNERS", "ROB_CORNERS_QUICK", "ROB_FILE", "ROB_SEED"]

#: The paper's figure numbers (process variables, manipulated variables).
PAPER_FIGS = {"WB": (2, 3), "VL": (4, 5), "WW": (6, 7), "OR": (8, 9)}
_DAGGER_NOTE = (" $^\\dagger$: closed loop unstable (no run of that algorithm or plant ended stable; the "
                "lowest $J$ of all its runs is shown).")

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
        d = j_decimals([cost_float(r["J_polished"]) for r in rs])
        for r in sorted(rs, key=lambda r: (ALGORITHMS.index(r["algorithm"]), r["run"])):
            pol = r.get("polish", {})
            it = pol.get("iterations")
            cells = [p, ALG_LABEL[r["algorithm"]], str(r["run"]),
                     dagger(fmt(cost_float(r["J"]), d), r.get("stable_ea")),
                     dagger(fmt(cost_float(r["J_polished"]), d), r.get("stable")), fmt(r.get("spectral_radius"), 6),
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
            cells += [worst_cell(a), str(a["worst_case_unstable"])]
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
                    repr(cost_float(r["J"])), repr(cost_float(r["J_polished"])), r.get("polish", {}).get("status"),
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
        "numbers.tex": numbers_tex(s),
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
        rob, timing = read_robustness(stats, results_dir, corners=corners, meta=meta)
    plants = {p: load_plant(p) for p in stats["order"]}
    s = summarize(records, meta=meta, fidelity=fid, rga=rgas, robustness=rob, timing=timing,
                  corner_params={p: corner_parameters(pl) for p, pl in plants.items()},
                  engineering=read_engineering(results_dir, records) if engineering else None)
    return render(s, records, plants, report_dir, figures=figures, executor=executor)


def main(argv=None) -> int:
    return section_main(argv, "python -m toolkit.report.paper", __doc__, generate)


if __name__ == "__main__":
    raise SystemExit(main())
