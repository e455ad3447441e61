"""The report's n x n section ("Larger plants"), generated from the n x n study's result files.

:func:`generate` reads ``<results_dir>/<plant>/<algorithm>-<run>.json``
(written by :func:`toolkit.run_study` through ``studies/nxn.py``) and
``<results_dir>/study.json`` (the run's settings and wall time, if present:
only the units of that study are shown) and writes into
``<report_dir>/nxn/`` (every file there is generated, none is edited by hand):

``macros.tex``
    The ``\\Nxn...`` macros of every number, label and list the section's text quotes, and the
    0/1 per-plant states of its variants (optimum unstable, BLT grid capped, output not
    tracked, ...).
``<table>.tex``, ``figures.tex``
    The tables: ``plants.tex`` (transfer matrices), ``rga.tex``, ``pairing.tex`` (Niederlinski
    index and pairing advice), ``steps.tex``, ``accuracy.tex`` (step accuracy), ``steady.tex``
    (tracking cost), ``costs.tex`` (J per algorithm with the BLT reference), ``gains.tex`` (gains
    per loop), ``stability.tex``; and the figure environments.
``<plant>-response.pdf``, ``<plant>-convergence.pdf``
    ``y_i(t)`` with set-points and ``u_i(t)`` of each algorithm's best run and
    of the polished optimum (one row per loop); best J versus evaluations
    (:func:`toolkit.report.figures.convergence_figure`).
``summary.json``
    The statistics (:func:`toolkit.report.records.run_statistics`) and every check.

:func:`generate` reads the stores, :func:`summarize` turns them into plain data and
:func:`render` writes the files. The prose is LaTeX: ``report/nxn-section.tex``, which
``report/report.tex`` inputs after ``macros.tex`` when the study has run.

Checks
------
Step accuracy, stability of every unit's polished controller, the BLT reference, the
optimum's response and the cost's timing are computed by the n x n study's check phase
(:mod:`toolkit.study.nxn_checks`, stored in ``<results_dir>/checks.json``); this module
only reads them (:func:`toolkit.study.nxn_checks.read_checks`).

Run as ``python -m toolkit.report.nxn RESULTS_DIR REPORT_DIR``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .command import section_main
from .figures import convergence_figure, drawing, figure_env, finish, plot_loop, response_curves, style, write_text
from .latex import (ALG_LABEL, DASH, Macros, element_tex, fmt, fmt_sig, fmt_text, j_decimals, macro_suffix,
                    table, tex_escape)
from .records import cost_float, rel_pct, run_statistics
from ..study import atomic_write_json, load_results, read_unit
# the checks are computed and stored by the n x n study's check phase
from ..study.nxn_checks import MAX_NYQUIST_POINTS, read_checks, select_records as _select, study_plant as _load_plant
from ..study.responses import read_response, responses_store

__all__ = ["generate", "summarize", "render", "macro_suffix", "MAX_NYQUIST_POINTS", "ERR_TARGET"]

#: An output farther than this from its unit set-point at t = T counts as not tracked.
TRACK_TOL = 0.5
#: The relative J error at the study step (percent) this study aims at.
ERR_TARGET = 0.1
#: :func:`toolkit.report.latex.fmt_sig` settings of this section's macros.
_SIG = {"math_mode": False, "sci_above": 1e7, "sci_below": 1e-4}


# ================================================================== helpers
def _loopsym(i: int) -> str:
    return f"$y_{{{i + 1}}}$--$u_{{{i + 1}}}$"


def _pairing_tex(pairing) -> str:
    return ", ".join(f"$y_{{{i + 1}}}$--$u_{{{j + 1}}}$" for i, j in enumerate(pairing))


























def _unverified(key: str) -> bool:
    """True for a catalogue plant whose matrix no published result checks (:func:`toolkit.verification`).

    A plant read from a file has a key that is no catalogue name (the study renames collisions)."""
    from ..plants.registry import catalogue_key, verification
    return catalogue_key(key) == key and not verification(key).verified


def _key_tex(key: str) -> str:
    """The plant's key in a table or caption, marked with a dagger when its data are unverified."""
    return tex_escape(key) + (r"$^{\dagger}$" if _unverified(key) else "")


def _unverified_note(keys) -> str | None:
    """The note a table with unverified plants carries (None when it has none)."""
    bad = [k for k in keys if _unverified(k)]
    if not bad:
        return None
    return (r"$^{\dagger}$\,Unverified plant data (" + ", ".join(tex_escape(k) for k in bad)
            + r"): no published result checks the matrix (Section~\ref{sec:nxn-data}).")


def _notes(*notes) -> str | None:
    kept = [n for n in notes if n]
    return " ".join(kept) if kept else None


def _tau(rho, h):
    """Time constant ``h / ln(rho)`` of the sampled loop's slowest mode (None for rho = 1 or unknown)."""
    if rho is None or not math.isfinite(rho) or rho <= 0 or rho == 1.0:
        return None
    return h / math.log(rho)








# ================================================================== tables
def _plants_tex(keys, plants, entries) -> str:
    """The transfer matrices, one display per plant (n x n does not fit _report's 2x2 table)."""
    lines = [r"% generated by toolkit.report.nxn -- do not edit", r"\begin{table}[htbp]", r"\centering",
             r"\caption{The larger plants as simulated: transfer matrices $G(s)$, element $(i,j)$ from "
             r"input $u_j$ to output $y_i$, times in each plant's time unit.}", r"\label{tab:nxn-plants}"]
    for k, key in enumerate(keys):
        pl = plants[key]
        n, m = pl.shape
        rows = [" & ".join(element_tex(pl[i, j]).strip("$") for j in range(m)) for i in range(n)]
        flag = r", \textbf{unverified data}" if _unverified(key) else ""
        lines += [rf"\par\medskip{{\small {tex_escape(pl.name)} ({_key_tex(key)}), {n}$\times${m}{flag}}}\par\smallskip",
                  r"\resizebox{\ifdim\width>\linewidth\linewidth\else\width\fi}{!}{$\displaystyle G(s) = "
                  r"\begin{bmatrix}" + r" \\[8pt] ".join(rows) + r"\end{bmatrix}$}"]
    note = _unverified_note(keys)
    if note:
        lines += [r"\par\smallskip", rf"\parbox{{0.95\linewidth}}{{\footnotesize {note}}}"]
    lines += [r"\end{table}", ""]
    return "\n".join(lines)


def _facts_tex(keys, plants, entries, checks, sources) -> str:
    from ..loop.problem import default_step
    body = []
    for key in keys:
        pl, e = plants[key], entries[key]
        h0 = default_step(pl)
        cells = [_key_tex(key), f"{pl.shape[0]}$\\times${pl.shape[1]}", f"{e['horizon']:g}",
                 tex_escape(e["time_unit"]), f"{h0:g}", str(round(e["horizon"] / h0)), f"{e['step']:g}",
                 str(round(e["horizon"] / e["step"])), fmt(checks[key]["timing"]["ms_per_eval"], 2),
                 "file" if sources.get(key) else "catalogue"]
        body.append(" & ".join(cells) + r" \\")
    header = [r" & & & & \multicolumn{2}{c}{default step} & \multicolumn{2}{c}{study step} & & \\",
              r"\cmidrule(lr){5-6}\cmidrule(lr){7-8}",
              r"Plant & size & $T$ & unit & $h_0$ & $N_0$ & $h$ & $N$ & ms/eval. & source \\"]
    cap = ("Horizon $T$, the default step $h_0$ (\\texttt{toolkit.default\\_step}) and the study step $h$ "
           "with their numbers of steps $N = T/h$, and the CPU time of one compiled cost evaluation at the "
           "study step (one thread, best of three batches of 16, measured when the report was first generated).")
    return table(cap, "tab:nxn-steps", "lrrlrrrrrl", header, body, note=_unverified_note(keys))


def _rga_tex(keys, plants) -> str:
    nmax = max(plants[k].shape[1] for k in keys)
    body = []
    for k, key in enumerate(keys):
        lam = np.asarray(plants[key].rga(), float)
        for i in range(lam.shape[0]):
            cells = [_key_tex(key) if i == 0 else "", f"$y_{{{i + 1}}}$"]
            cells += [(r"$\mathbf{" + fmt(v, 4).strip("$") + "}$") if i == j else fmt(v, 4)
                      for j, v in enumerate(lam[i])]
            cells += [""] * (nmax - lam.shape[1])
            body.append(" & ".join(cells) + r" \\")
        if k < len(keys) - 1:
            body.append(r"\addlinespace")
    header = [r"Plant & row & " + " & ".join(f"$u_{{{j + 1}}}$" for j in range(nmax)) + r" \\"]
    cap = ("Relative gain arrays $\\Lambda = G(0) \\otimes (G(0)^{-1})^T$ (\\texttt{Plant.rga}); the "
           "diagonal, which the study pairs, in bold.")
    return table(cap, "tab:nxn-rga", "ll" + "r" * nmax, header, body, note=_unverified_note(keys))


def _pairing_tex_table(keys, adv) -> str:
    body = []
    for key in keys:
        a = adv[key]
        d, r = a["diagonal"], a["recommended"]
        cells = [_key_tex(key), fmt(d["niederlinski"], 4), ", ".join(fmt(x, 3) for x in d["rga"]),
                 fmt(d["score"], 3), "yes" if d["feasible"] else "no"]
        if r is None:
            cells += ["none acceptable", DASH, DASH]
        else:
            cells += ["diagonal" if r["pairing"] == d["pairing"] else _pairing_tex(r["pairing"]),
                      fmt(r["niederlinski"], 4), fmt(r["score"], 3)]
        cells.append(f"{a['feasible']}/{a['options']}")
        body.append(" & ".join(cells) + r" \\")
    header = [r" & \multicolumn{4}{c}{diagonal pairing (studied)} & \multicolumn{3}{c}{recommended} & \\",
              r"\cmidrule(lr){2-5}\cmidrule(lr){6-8}",
              r"Plant & NI & $\lambda_{ii}$ & $\sum|\ln\lambda_{ii}|$ & ok & pairing & NI & "
              r"$\sum|\ln\lambda_{ii}|$ & ok/all \\"]
    cap = ("Niederlinski index $\\mathrm{NI} = \\det G(0) / \\prod_i g_{ii}(0)$ and paired relative gains of "
           "the diagonal pairing, and the pairing recommended by \\texttt{toolkit.pairing\\_advice} (all "
           "$n!$ pairings; acceptable (ok) when every $\\lambda_{ii} > 0$ and $\\mathrm{NI} > 0$; among "
           "those, least $\\sum_i|\\ln\\lambda_{ii}|$); ok/all counts the acceptable pairings.")
    return table(cap, "tab:nxn-pairing", "lrlrlllrr", header, body, note=_unverified_note(keys),
                 size=r"\footnotesize")


def _j_table(keys, entries, checks) -> str:
    body = []
    for k, key in enumerate(keys):
        e, c = entries[key], checks[key]
        algs = e["algorithms"]
        d = j_decimals([s["mean"] for s in algs.values()] + [e["optimum"]["J"], c["blt_J"]])
        for j, (a, s) in enumerate(algs.items()):
            cells = [_key_tex(key) if j == 0 else "", ALG_LABEL[a], str(s["runs"]), fmt(s["mean"], d),
                     fmt(s["std"], d), fmt(s["min"], d), fmt(s["polished_min"], d)]
            body.append(" & ".join(cells) + r" \\")
        o = e["optimum"]
        body.append(" & ".join(["", r"\multicolumn{5}{l}{polished optimum (best of all runs, "
                                f"{ALG_LABEL[o['algorithm']]} run {o['run']})}}", fmt(o["J"], d)]) + r" \\")
        body.append(" & ".join(["", r"\multicolumn{5}{l}{BLT PI reference (\texttt{toolkit.blt})}",
                                fmt(c["blt_J"], d)]) + r" \\")
        if k < len(keys) - 1:
            body.append(r"\addlinespace")
    header = [r"Plant & Alg. & runs & mean $J$ & std $J$ & best $J$ & polished $J$ \\"]
    cap = ("Cost $J$ on the larger plants at the study step: mean and sample standard deviation of the EA's "
           "best $J$ over the runs, the best run, and the best polished $J$ of that algorithm's runs; then the "
           "polished optimum and, for reference, the BLT PI tuning.")
    return table(cap, "tab:nxn-j", "llrrrrr", header, body, note=_unverified_note(keys))


def _gains_table(key, plant, entry, check, label) -> str:
    n = plant.shape[0]
    rows = [(ALG_LABEL[a] + " (EA)", s["best_gains"]) for a, s in entry["algorithms"].items()]
    rows.append(("Polished", entry["optimum"]["gains"]))
    rows.append(("BLT PI", check["blt"]["gains"]))
    lo, hi = entry.get("bounds", (None, None))
    body = []
    for i in range(n):
        for j, (name, g) in enumerate(rows):
            cells = [_loopsym(i) if j == 0 else "", name] + [fmt(v, 6) for v in g[3 * i:3 * i + 3]]
            body.append(" & ".join(cells) + r" \\")
        if i < n - 1:
            body.append(r"\addlinespace")
    header = [r"Loop & Controller & $K_p$ & $K_i$ & $K_d$ \\"]
    out_box = lo is not None and any(not (lo <= v <= hi) for v in check["blt"]["gains"])
    note = (f"The BLT gains are outside the EAs' search box [{lo:g}, {hi:g}]." if out_box else None)
    cap = (f"Tuned gains of {tex_escape(plant.name)} ({_key_tex(key)}), per loop: the EA gains of each "
           f"algorithm's best run, the polished optimum and the BLT PI reference "
           f"($u_i = K_p e_i + K_i\\int e_i\\,dt + K_d\\,de_i/dt$).")
    return table(cap, label, "llrrr", header, body, note=_notes(note, _unverified_note([key])),
                 size=r"\footnotesize")


def _accuracy_table(keys, entries, checks) -> str:
    body = []
    for key in keys:
        c = checks[key]["convergence"]
        J = [cost_float(v) for v in c["J"]]
        lim = cost_float(c["J_limit"])
        d = j_decimals(J + [lim])
        err = [rel_pct(v, lim) for v in J[:2]]
        cells = [_key_tex(key), f"{c['step']:g}"] + [fmt(v, d) for v in J] + \
                [fmt(c["order"], 2) if c["order"] is not None else DASH, fmt(lim, d)] + [fmt(v, 4) for v in err]
        body.append(" & ".join(cells) + r" \\")
    header = [r"Plant & $h$ & $J(h)$ & $J(h/2)$ & $J(h/4)$ & order & $J$ limit & err.\ $h$ (\%) & "
              r"err.\ $h/2$ (\%) \\"]
    cap = ("Accuracy of the study step at each plant's polished optimum (\\texttt{toolkit.convergence\\_rows}, "
           "CasADi VM): $J$ at the study step $h$, $h/2$ and $h/4$, the observed order "
           "$\\log_2\\frac{J(h)-J(h/2)}{J(h/2)-J(h/4)}$ (a dash where the differences change sign), the "
           "Richardson limit (with that order, else 2) and the relative error of $J(h)$ and $J(h/2)$ from it.")
    return table(cap, "tab:nxn-accuracy", "lrrrrrrrr", header, body, note=_unverified_note(keys),
                 size=r"\footnotesize")


def _steady_state(plant, horizon):
    """``u_ss = G(0)^{-1} r`` for the unit set-points and the ISCO ``T |u_ss|^2`` it alone would cost."""
    u = np.linalg.solve(plant.dcgain(), np.ones(plant.shape[0]))
    return u, float(horizon * u @ u)


def _steady_table(keys, plants, entries, checks) -> str:
    body = []
    for key in keys:
        e, c = entries[key], checks[key]
        u, isco = _steady_state(plants[key], e["horizon"])
        r = c["response"]
        d = j_decimals([e["optimum"]["J"], isco])
        cells = [_key_tex(key), ", ".join(fmt(x, 3) for x in u), fmt(isco, d), fmt(e["optimum"]["J"], d),
                 fmt(sum(r["itse"]), d), fmt(sum(r["isco"]), d), ", ".join(fmt(x, 3) for x in r["y_end"]),
                 fmt(r["max_err_end"], 3)]
        body.append(" & ".join(cells) + r" \\")
    header = [r" & \multicolumn{2}{c}{steady state} & \multicolumn{5}{c}{polished optimum} \\",
              r"\cmidrule(lr){2-3}\cmidrule(lr){4-8}",
              r"Plant & $u_{ss} = G(0)^{-1} r$ & $T\,|u_{ss}|^2$ & $J$ & ITSE & ISCO & $y(T)$ & "
              r"$\max_i|e_i(T)|$ \\"]
    cap = ("What tracking costs: the steady-state inputs $u_{ss}$ that hold every output at its unit set-point, "
           "the ISCO $T\\,|u_{ss}|^2$ they alone would add over the horizon, and the polished optimum's $J$, its "
           "ITSE and ISCO parts (summed over the loops), its outputs at $t = T$ and its largest error there.")
    return table(cap, "tab:nxn-steady", "llrrrrlr", header, body, note=_unverified_note(keys),
                 size=r"\footnotesize")


def _stability_table(keys, entries, checks) -> str:
    body = []
    for k, key in enumerate(keys):
        c = checks[key]
        d = j_decimals([x["J"] for x in c["controllers"]])
        first = True
        for x in c["controllers"]:
            s = x["stability"]
            lab = x["label"] + (f" (= {x['same_as'].split(',')[0]})" if x.get("same_as") else "")
            cells = [_key_tex(key) if first else "", lab, fmt(x["J"], d), fmt(s["spectral_radius"], 6),
                     fmt(_tau(s["spectral_radius"], entries[key]["step"]), 1),
                     "stable" if s["sampled_stable"] else "unstable", str(s["encirclements"]),
                     r"\textbf{stable}" if s["stable"] else r"\textbf{unstable}",
                     "yes" if s["agree"] else r"\textbf{no}"]
            body.append(" & ".join(cells) + r" \\")
            first = False
        if k < len(keys) - 1:
            body.append(r"\addlinespace")
    header = [r"Plant & Controller & $J$ & $\rho$ & $h/\ln\rho$ & sampled & $Z$ & continuous & agree \\"]
    capped = [key for key in keys if checks[key]["grid_cap"] is not None]
    note = None
    if capped:
        note = ("Nyquist contour radius capped (see the text) for " + ", ".join(tex_escape(k) for k in capped) + ".")
    cap = ("Closed-loop stability (\\texttt{toolkit.stability.closed\\_loop\\_stable}) of every unit's polished "
           "controller, the BLT reference and, where the polished optimum is unstable, the EA point it was polished "
           "from: spectral radius $\\rho$ of "
           "the sampled loop at the study step, the time constant $h/\\ln\\rho$ of its slowest mode (in the plant's "
           "time unit; negative: decaying, positive: growing as $e^{t/\\tau}$) and the sampled verdict "
           "($\\rho < 1$), the number $Z$ of closed-loop poles "
           "in the right half plane from the Nyquist count with exact delays and the continuous-time verdict "
           "(which also requires a stable neutral part), and whether the two verdicts agree. A controller marked "
           "(= \\ldots) has the gains of the one named to a relative $10^{-6}$ and shares its check.")
    return table(cap, "tab:nxn-stability", "llrrrlrll", header, body, note=_notes(note, _unverified_note(keys)),
                 size=r"\footnotesize")


# ================================================================== figures
def _response_figure(key, plant, entry, out: Path, response) -> Path:
    """One row per loop: ``y_i`` with its set-point (left), ``u_i`` (right); best run of each
    algorithm and the polished optimum (a best run above POOR x the optimum is named, not drawn),
    from the trajectories the study stored (``response(gains)``)."""
    import matplotlib.pyplot as plt

    sims = response_curves(entry, response)
    n = plant.shape[0]
    unit = plant.time_unit
    clean = lambda s: str(s).replace("$", "")  # noqa: E731
    with style():
        fig, axes = plt.subplots(n, 2, figsize=(6.3, 1.35 * n + 0.9), sharex=True, squeeze=False)
        for i in range(n):
            ay, au = axes[i, 0], axes[i, 1]
            plot_loop(ay, au, sims, i)
            ay.set_xlim(0, sims[-1][1]["horizon"])
            yn, un = clean(plant.outputs[i]), clean(plant.inputs[i])
            ay.set_ylabel(f"$y_{{{i + 1}}}$" + ("" if yn == f"y{i + 1}" else f" ({yn})"))
            au.set_ylabel(f"$u_{{{i + 1}}}$" + ("" if un == f"u{i + 1}" else f" ({un})"))
            if i == 0:
                ay.set_title("process variables $y_i(t)$ and set-points")
                au.set_title("manipulated variables $u_i(t)$")
        for ax in axes[-1]:
            ax.set_xlabel(f"time $t$ ({clean(unit)})")
        h, lab = axes[0, 0].get_legend_handles_labels()
        fig.legend(h, lab, loc="lower center", ncol=min(len(lab), 5 if max(len(x) for x in lab) < 20 else 3),
                   bbox_to_anchor=(0.5, -0.01))
        flag = ", unverified plant data" if _unverified(key) else ""
        fig.suptitle(f"{clean(plant.name)} ({key}{flag}): unit set-point steps in every loop at $t = 0$", y=0.995)
        return finish(fig, out / f"{key}-response.pdf", rect=(0, 0.6 / (1.35 * n + 0.9), 1, 0.98))


def _figures_tex(keys, macros) -> str:
    lines = []
    for key in keys:
        P = macros[key]
        lines += figure_env([f"generated/nxn/{key}-response.pdf"],
                             rf"\NxnName{P}{{}} ({_key_tex(key)}"
                             + (r", \textbf{unverified plant data}, Section~\ref{sec:nxn-data}" if _unverified(key) else "")
                             + rf"): process variables $y_i(t)$ with their "
                             rf"set-points (left) and manipulated variables $u_i(t)$ (right), one row per loop, for the best run of "
                             rf"each algorithm and the polished optimum; time in \NxnTimeUnit{P}.",
                             f"fig:nxn-response-{key}")
    lines += figure_env([f"generated/nxn/{key}-convergence.pdf" for key in keys],
                         r"Convergence on the larger plants: best $J$ found versus cost evaluations, median "
                         r"(line) and min--max band (shaded) over the runs of each algorithm; dashed, the polished "
                         r"optimum. Log scale." + (" " + _unverified_note(keys) if _unverified_note(keys) else ""),
                         "fig:nxn-convergence", half=True, hfill_last=True)
    return "\n".join(lines)


# ================================================================== summarize
def _advice(plant) -> dict:
    from ..plants.pairing import niederlinski, pairing_advice
    adv = pairing_advice(plant)
    n = plant.shape[0]
    diag = next(o for o in adv.options if o.pairing == tuple(range(n)))

    def opt(o):
        return None if o is None else {"pairing": list(o.pairing), "rga": list(o.rga),
                                       "niederlinski": float(o.niederlinski), "score": float(o.score),
                                       "feasible": bool(o.feasible)}
    d = opt(diag)
    d["niederlinski"] = float(niederlinski(plant))
    return {"diagonal": d, "recommended": opt(adv.recommended), "options": len(adv.options),
            "feasible": int(sum(o.feasible for o in adv.options)), "explain": adv.explain()}


def _entries(records) -> tuple[list[str], dict]:
    """The plants in study order and :func:`toolkit.report.records.run_statistics`'s entries, with
    each plant's search box (``bounds``)."""
    entries = run_statistics(records)["plants"]
    keys = list(dict.fromkeys(r["plant"] for r in records))
    for k in keys:
        entries[k]["bounds"] = next(r for r in records if r["plant"] == k)["bounds"]
    return keys, entries


def _suffixes(keys) -> dict:
    """Plant key -> letters-only suffix of its macros (distinct: a clash gets ``X`` appended)."""
    out, used = {}, set()
    for key in keys:
        P = macro_suffix(key) or "Plant"
        while P in used:
            P += "X"
        used.add(P)
        out[key] = P
    return out


def _plant_facts(pl, e, c, a) -> dict:
    """What the section says about one plant, as plain numbers, flags and lists."""
    from ..loop.problem import default_step
    from ..stability import dynamic_time_scale
    h0 = default_step(pl)
    lo, hi = e["bounds"]
    gopt = np.asarray(e["optimum"]["gains"], float)
    conv = c["convergence"]
    lim = cost_float(conv["J_limit"])
    pol = [x for x in c["controllers"] if x["kind"] == "polished"]
    opt_ctrl = next((x for x in pol if x["algorithm"] == e["optimum"]["algorithm"]
                     and x["run"] == e["optimum"]["run"]), pol[0])
    rho = opt_ctrl["stability"]["spectral_radius"]
    tau = _tau(rho, e["step"])
    K0 = np.diag(pl.dcgain())
    g3 = gopt.reshape(-1, 3)
    uss, isco_ss = _steady_state(pl, e["horizon"])
    y_end = np.asarray(c["response"]["y_end"], float)
    dg, rec = a["diagonal"], a["recommended"]
    return {
        "name": pl.name, "shape": list(pl.shape), "default_step": h0, "default_steps": round(e["horizon"] / h0),
        "steps": round(e["horizon"] / e["step"]), "step_ratio": e["step"] / h0,
        "coarse": bool(e["step"] > h0 * (1 + 1e-9)),
        "num_at_bound": int(np.sum((np.abs(gopt - lo) <= 1e-9 * (hi - lo)) | (np.abs(gopt - hi) <= 1e-9 * (hi - lo)))),
        "num_gains": int(gopt.size),
        "polish_gain": rel_pct(e["ea_best"], e["optimum"]["J"]),
        "blt_ratio": c["blt_J"] / e["optimum"]["J"] if math.isfinite(c["blt_J"]) else None,
        "blt_capped": bool(c["blt"].get("w_max")),
        "err": rel_pct(cost_float(conv["J"][0]), lim), "err_half": rel_pct(cost_float(conv["J"][1]), lim), "J_limit": lim,
        "diag_ok": bool(dg["feasible"]),
        # 0: no acceptable pairing, 1: the diagonal, 2: another pairing
        "recommended": 0 if rec is None else 1 if rec["pairing"] == dg["pairing"] else 2,
        "num_polished": len(pol),
        "num_polished_stable": int(sum(x["stability"]["stable"] for x in pol)),
        "num_polished_unstable": int(sum(not x["stability"]["stable"] for x in pol)),
        "max_rho_polished": max(x["stability"]["spectral_radius"] for x in pol),
        "num_checked": len(c["controllers"]),
        "num_agree": int(sum(x["stability"]["agree"] for x in c["controllers"])),
        "opt_stable": bool(opt_ctrl["stability"]["stable"]),
        "opt_growing": bool(not opt_ctrl["stability"]["stable"] and rho > 1),
        "rho_opt": rho, "tau_opt": tau, "tau_ratio": tau / e["horizon"] if tau is not None else None,
        "wrong_sign_loops": [i + 1 for i in range(pl.shape[0]) if g3[i, 1] * K0[i] < 0],
        "blt_stable": bool(c["controllers"][-1]["stability"]["stable"]),
        "grid_capped": c["grid_cap"] is not None,
        "tmin": dynamic_time_scale(pl),
        "uss": [float(x) for x in uss], "isco_ss": isco_ss, "isco_ratio": isco_ss / e["optimum"]["J"],
        "uss_max": float(np.max(np.abs(uss))),
        "untracked": [i + 1 for i in range(y_end.size) if abs(1.0 - y_end[i]) > TRACK_TOL],
        "tracks": not c["response"]["max_err_end"] > TRACK_TOL,
    }


def _data_facts(key: str, sources: dict) -> dict:
    """Whether a plant's matrix is checked against published results (:func:`toolkit.verification`):
    ``state`` 0 unverified catalogue plant, 1 verified catalogue plant, 2 plant file (checked by none)."""
    from ..plants.published import FINGERPRINTS
    from ..plants.registry import catalogue_key, verification
    if sources.get(key) or catalogue_key(key) != key:
        return {"state": 2, "verified": False, "checks": [], "note": "", "published_F": None}
    v = verification(key)
    return {"state": int(v.verified), "verified": v.verified, "checks": list(v.checks), "note": v.note,
            "published_F": FINGERPRINTS[key]["blt"]["F"] if key in FINGERPRINTS else None}


def _catalogue_data() -> dict:
    """The catalogue's plants by check, ``{"table3": [...], "fingerprint": [...], "unverified": [...]}``,
    and ``fingerprint_cite``, the short citations of the fingerprints' sources."""
    from ..plants.published import FINGERPRINTS
    from ..plants.registry import CHECKS, plant_names, verification
    out = {c: [] for c in CHECKS}
    out["unverified"] = []
    for key in plant_names():
        v = verification(key)
        for c in v.checks or ("unverified",):
            out[c].append(key)
    out["fingerprint_cite"] = sorted({FINGERPRINTS[k]["cite"] for k in out["fingerprint"]})
    return out


def summarize(records: list[dict], meta: dict | None = None, *, plants: dict, checks: dict, advice: dict,
              sources: dict | None = None) -> dict:
    """Everything the n x n section shows, as plain data (no I/O, no LaTeX).

    Parameters
    ----------
    records : list of dict
        The study's unit records (at least one).
    meta : dict, optional
        The study's settings (``study.json``: ``jobs``, ``wall_time``, ``quick``, ...).
    plants : dict
        ``{key: toolkit.Plant}`` of every plant of ``records``.
    checks : dict
        ``{key: the plant's stored checks}`` (:func:`toolkit.study.nxn_checks.read_checks`).
    advice : dict
        ``{key: pairing advice}`` (the diagonal pairing and the recommended one).
    sources : dict, optional
        ``{key: plant file}`` of the plants read from a file.

    Returns
    -------
    dict
        ``keys`` (study order), ``macros`` (key -> macro suffix), ``entries`` (run statistics per
        plant with ``bounds``), ``checks``, ``advice``, ``sources``, ``meta``, ``facts`` (per plant:
        steps, flags and counts the text quotes), ``data`` (per plant: whether published results
        check its matrix), ``catalogue_data`` (the catalogue's plants by check), the study's
        settings and totals, and the worst relative J error at the study step (``max_err``,
        ``max_err_plant``).
    """
    meta = meta or {}
    sources = dict(sources or {})
    keys, entries = _entries(records)
    facts = {k: _plant_facts(plants[k], entries[k], checks[k], advice[k]) for k in keys}
    worst = max((abs(facts[k]["err"]) if facts[k]["err"] is not None else math.inf, k) for k in keys)
    total = {n: sum(facts[k][n] for k in keys) for n in ("num_polished", "num_polished_stable", "num_checked",
                                                          "num_agree")}
    wall = meta.get("wall_time")
    return {
        "keys": keys, "macros": _suffixes(keys), "entries": entries, "checks": checks, "advice": advice,
        "sources": sources, "meta": meta, "facts": facts, "quick": bool(meta.get("quick")),
        "data": {k: _data_facts(k, sources) for k in keys}, "catalogue_data": _catalogue_data(),
        "runs": sorted({int(r["run"]) for r in records}), "budgets": sorted({int(r["budget"]) for r in records}),
        "seeds0": sorted({r.get("seed0") for r in records if r.get("seed0") is not None}),
        "num_units": len(records), "jobs": meta.get("jobs"), "wall_time": wall,
        "unit_time": sum(float(r.get("wall_time", {}).get("total", 0.0)) for r in records),
        "bounds": list(records[0]["bounds"]),
        "polish_converged": sum(bool(r.get("polish", {}).get("success")) for r in records),
        "max_err": worst[0], "max_err_plant": worst[1], "err_below": bool(worst[0] <= ERR_TARGET),
        "coarse": [k for k in keys if facts[k]["coarse"]], **total,
    }


# ================================================================== render
def _macros(s: dict) -> Macros:
    """The macros that ``report/nxn-section.tex`` quotes: numbers, short labels, lists, and the
    0/1 (or 0/1/2) per-plant states its loops test with ``\\ifnum`` / ``\\ifcase``."""
    from ..loop.problem import MAX_DEFAULT_STEPS
    keys, M = s["keys"], s["macros"]
    m = Macros("Nxn")
    d = m.define
    d("PlantList", ",".join(M[k] for k in keys))
    d("FirstLabel", keys[0])
    d("LastLabel", keys[-1])
    d("NumPlants", str(len(keys)))
    d("Runs", str(len(s["runs"])))
    d("Budget", ", ".join(str(b) for b in s["budgets"]))
    d("NumUnits", str(s["num_units"]))
    d("SeedZero", ", ".join(str(v) for v in s["seeds0"]))
    d("Jobs", str(s["jobs"] if s["jobs"] is not None else DASH))
    wall = s["wall_time"]
    d("WallTime", fmt_text(wall, 1) if wall is not None else DASH)
    d("WallTimeMin", fmt_text(wall / 60, 1) if wall is not None else DASH)
    d("UnitTime", fmt_text(s["unit_time"], 1))
    d("GainLo", fmt_text(s["bounds"][0], 0))
    d("GainHi", fmt_text(s["bounds"][1], 0))
    d("ErrTarget", fmt_text(ERR_TARGET, 1))
    d("MaxPoints", str(MAX_NYQUIST_POINTS))
    d("MaxDefaultSteps", f"{MAX_DEFAULT_STEPS:,}".replace(",", r"\,"))
    d("TrackTol", fmt_text(TRACK_TOL, 1))
    d("PolishConverged", str(s["polish_converged"]))
    d("NumCoarse", str(len(s["coarse"])))
    d("CoarseList", ", ".join(tex_escape(k) for k in s["coarse"]) or DASH)
    cat = s["catalogue_data"]
    d("CatTableThree", ", ".join(tex_escape(k) for k in cat["table3"]) or DASH)
    d("CatFingerprint", ", ".join(tex_escape(k) for k in cat["fingerprint"]) or DASH)
    d("CatUnverified", ", ".join(tex_escape(k) for k in cat["unverified"]) or DASH)
    d("NumCatUnverified", str(len(cat["unverified"])))
    d("FingerprintCite", ", ".join(tex_escape(c) for c in cat["fingerprint_cite"]) or DASH)
    d("NumUnverified", str(sum(s["data"][k]["state"] == 0 for k in keys)))
    for key in keys:
        P, f, e, c, a = M[key], s["facts"][key], s["entries"][key], s["checks"][key], s["advice"][key]
        dec = j_decimals([x["mean"] for x in e["algorithms"].values()] + [e["optimum"]["J"]])
        d("Key" + P, tex_escape(key))
        dat = s["data"][key]
        # 0: unverified catalogue plant, 1: verified catalogue plant, 2: plant file
        d("DataState" + P, dat["state"])
        d("DataTableThree" + P, int("table3" in dat["checks"]))
        d("DataFingerprint" + P, int("fingerprint" in dat["checks"]))
        d("BltFPub" + P, dat["published_F"] or DASH)
        d("Name" + P, tex_escape(f["name"]))
        d("Size" + P, rf"\ensuremath{{{f['shape'][0]}\times {f['shape'][1]}}}")
        d("Horizon" + P, f"{e['horizon']:g}")
        d("TimeUnit" + P, tex_escape(e["time_unit"]))
        d("Step" + P, f"{e['step']:g}")
        d("Steps" + P, str(f["steps"]))
        d("DefaultStep" + P, f"{f['default_step']:g}")
        d("DefaultSteps" + P, str(f["default_steps"]))
        d("StepRatio" + P, f"{f['step_ratio']:g}")
        d("MsPerEval" + P, fmt_text(c["timing"]["ms_per_eval"], 2))
        d("Jpol" + P, fmt_text(e["optimum"]["J"], dec))
        d("JpolAlg" + P, ALG_LABEL[e["optimum"]["algorithm"]])
        d("JpolRun" + P, str(e["optimum"]["run"]))
        d("NumAtBound" + P, str(f["num_at_bound"]))
        d("NumGains" + P, str(f["num_gains"]))
        d("JeaBest" + P, fmt_text(e["ea_best"], dec))
        d("PolishGain" + P, fmt_text(f["polish_gain"], 4))
        d("Jblt" + P, fmt_text(c["blt_J"], dec))
        d("BltRatio" + P, fmt_sig(f["blt_ratio"], 3, **_SIG) if f["blt_ratio"] is not None else DASH)
        d("BltF" + P, fmt_sig(c["blt"]["F"], 4, **_SIG))
        d("BltWpeak" + P, fmt_sig(c["blt"].get("w_peak"), 3, **_SIG))
        d("BltCap" + P, fmt_sig(c["blt"]["w_max"], 3, **_SIG) if f["blt_capped"] else DASH)
        d("BltCapped" + P, int(f["blt_capped"]))
        d("LowestMeanAlg" + P, ALG_LABEL[e["lowest_mean"]] if e.get("lowest_mean") else DASH)
        conv = c["convergence"]
        d("Err" + P, fmt_text(f["err"], 4))
        d("ErrHalf" + P, fmt_text(f["err_half"], 4))
        d("Jlimit" + P, fmt_text(f["J_limit"], dec))
        d("Order" + P, fmt_text(conv["order"], 2) if conv.get("order") is not None else DASH)
        dg, rec = a["diagonal"], a["recommended"]
        d("NI" + P, fmt_sig(dg["niederlinski"], 4, **_SIG))
        d("DiagScore" + P, fmt_sig(dg["score"], 3, **_SIG))
        d("DiagLambda" + P, ", ".join(fmt_sig(x, 3, **_SIG) for x in dg["rga"]))
        d("DiagOK" + P, int(f["diag_ok"]))
        d("NumPairings" + P, str(a["options"]))
        d("NumFeasible" + P, str(a["feasible"]))
        d("RecState" + P, f["recommended"])
        d("RecPairing" + P, _pairing_tex(rec["pairing"]) if rec is not None else DASH)
        d("RecScore" + P, fmt_sig(rec["score"], 3, **_SIG) if rec is not None else DASH)
        d("RecNI" + P, fmt_sig(rec["niederlinski"], 4, **_SIG) if rec is not None else DASH)
        d("NumPolished" + P, str(f["num_polished"]))
        d("NumPolishedStable" + P, str(f["num_polished_stable"]))
        d("MaxRhoPolished" + P, fmt_text(f["max_rho_polished"], 6))
        d("OptStable" + P, int(f["opt_stable"]))
        d("OptGrowing" + P, int(f["opt_growing"]))
        d("NumPolishedUnstable" + P, str(f["num_polished_unstable"]))
        d("RhoOpt" + P, fmt_text(f["rho_opt"], 8))
        d("TauOpt" + P, fmt_sig(f["tau_opt"], 3, **_SIG) if f["tau_opt"] is not None else DASH)
        d("TauRatio" + P, fmt_sig(f["tau_ratio"], 2, **_SIG) if f["tau_ratio"] is not None else DASH)
        d("WrongSignLoops" + P, ", ".join(str(i) for i in f["wrong_sign_loops"]) or DASH)
        d("NumWrongSign" + P, str(len(f["wrong_sign_loops"])))
        d("BltStable" + P, int(f["blt_stable"]))
        d("GridPoints" + P, fmt_sig(c["grid_points"], 3, **_SIG))
        d("GridWmax" + P, fmt_sig(c["grid_w_max"], 3, **_SIG))
        d("GridCap" + P, fmt_sig(c["grid_cap"], 3, **_SIG) if f["grid_capped"] else DASH)
        d("GridCapped" + P, int(f["grid_capped"]))
        d("Tmin" + P, f"{f['tmin']:g}")
        d("IscoSS" + P, fmt_text(f["isco_ss"], dec))
        d("IscoRatio" + P, fmt_sig(f["isco_ratio"], 3, **_SIG))
        d("UssMax" + P, fmt_sig(f["uss_max"], 3, **_SIG))
        d("EndErr" + P, fmt_sig(c["response"]["max_err_end"], 3, **_SIG))
        d("Untracked" + P, ", ".join(f"$y_{{{i}}}$" for i in f["untracked"]) or DASH)
        d("Tracks" + P, int(f["tracks"]))
    d("MaxErr", fmt_text(s["max_err"], 4))
    d("MaxErrPlant", tex_escape(s["max_err_plant"]))
    d("NumPolished", str(s["num_polished"]))
    d("NumPolishedStable", str(s["num_polished_stable"]))
    d("NumChecked", str(s["num_checked"]))
    d("NumAgree", str(s["num_agree"]))
    m.flag("Quick", s["quick"])
    m.flag("ErrBelow", s["err_below"])
    return m


def render(s: dict, records: list[dict], plants: dict, out, *, figures: bool = True,
           responses: dict | None = None) -> dict:
    """Write the n x n section's generated files into ``out`` from :func:`summarize`'s data.

    ``macros.tex`` (every number, label and state ``report/nxn-section.tex`` quotes), the tables
    ``plants.tex``, ``rga.tex``, ``pairing.tex``, ``steps.tex``, ``accuracy.tex``, ``steady.tex``,
    ``costs.tex``, ``gains.tex``, ``stability.tex``, ``figures.tex`` with the ``<plant>-response.pdf``
    and ``<plant>-convergence.pdf`` figures, and ``summary.json``.

    Parameters
    ----------
    s : dict
        :func:`summarize`'s result.
    records : list of dict
        The records it was made from (the convergence figures).
    plants : dict
        ``{key: toolkit.Plant}`` (the transfer matrices, the relative gain arrays, the response figures).
    out : path
        Created if needed; its files are overwritten.
    figures : bool
        Also draw the PDF figures.
    responses : dict, optional
        ``{key: response(gains)}``, the stored step response of a controller (the response
        figures; needed with ``figures``).

    Returns
    -------
    dict
        What ``summary.json`` holds (``files`` lists what was written).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keys, entries, checks, adv = s["keys"], s["entries"], s["checks"], s["advice"]
    written = []
    if figures:
        with drawing():
            for k in keys:
                written.append(_response_figure(k, plants[k], entries[k], out, responses[k]).name)
                written.append(convergence_figure(k, entries[k], records, out).name)
    files = {
        "macros.tex": "\n".join([r"% generated by toolkit.report.nxn from studies/nxn.py's results -- do not edit",
                                 r"% the numbers, labels and states of report/nxn-section.tex; \providecommand "
                                 r"so that a re-\input is harmless", *_macros(s).lines()]) + "\n",
        "plants.tex": _plants_tex(keys, plants, entries),
        "rga.tex": _rga_tex(keys, plants),
        "pairing.tex": _pairing_tex_table(keys, adv),
        "steps.tex": _facts_tex(keys, plants, entries, checks, s["sources"]),
        "accuracy.tex": _accuracy_table(keys, entries, checks),
        "steady.tex": _steady_table(keys, plants, entries, checks),
        "costs.tex": _j_table(keys, entries, checks),
        "gains.tex": "\n".join(_gains_table(k, plants[k], entries[k], checks[k], f"tab:nxn-gains-{k}")
                               for k in keys),
        "stability.tex": _stability_table(keys, entries, checks),
        "figures.tex": _figures_tex(keys, s["macros"]) + "\n" if figures else "% generated: no figures\n",
    }
    for name, text in files.items():
        write_text(out / name, text)
    result = {"order": keys, "plants": entries, "checks": checks, "pairing": adv, "macros": s["macros"],
              "data": s["data"], "catalogue_data": s["catalogue_data"],
              "meta": s["meta"], "files": sorted(written + list(files) + ["summary.json"])}
    atomic_write_json(out / "summary.json", result)
    return result


# ================================================================== entry point
def generate(results_dir, report_dir, *, meta: dict | None = None, figures: bool = True) -> dict:
    """Write the report section of the n x n study in ``results_dir`` into ``report_dir/nxn``: read
    the stores, :func:`summarize`, :func:`render`.

    Parameters
    ----------
    results_dir : path
        The study's ``out`` folder (``<plant>/<algorithm>-<run>.json``, ``study.json``, ``checks.json``).
    report_dir : path
        The report's generated folder; files go to ``report_dir/nxn/`` (overwritten).
    meta : dict, optional
        The study's settings (``plants``, ``algorithms``, ``runs``, ``budget``,
        ``steps``, ``sources``, ``wall_time``, ``jobs``, ``quick``); default
        ``results_dir/study.json``. Only the units of that study are reported.
    figures : bool
        Also draw the PDF figures.

    Returns
    -------
    dict
        :func:`render`'s result.
    """
    results_dir = Path(results_dir)
    if meta is None:
        meta = read_unit(results_dir / "study.json") or {}
    records = _select(load_results(results_dir), meta)
    if not records:
        raise FileNotFoundError(f"no n x n result files for this study under {results_dir}")
    keys, entries = _entries(records)
    recs_by = {k: [r for r in records if r["plant"] == k] for k in keys}
    plants, sources = {}, {}
    for k in keys:
        plants[k], src = _load_plant(k, recs_by[k], meta)
        if src:
            sources[k] = src
    checks = read_checks(results_dir, keys, plants, entries, recs_by)
    s = summarize(records, meta, plants=plants, checks=checks, advice={k: _advice(plants[k]) for k in keys},
                  sources=sources)
    store = responses_store(results_dir) if figures else None

    def response_of(k):
        def response(g):
            return read_response(results_dir, plants[k], entries[k]["step"], entries[k]["horizon"], g, store=store)
        return response

    return render(s, records, plants, Path(report_dir) / "nxn", figures=figures,
                  responses={k: response_of(k) for k in keys})


def main(argv=None) -> int:
    return section_main(argv, "python -m toolkit.report.nxn", __doc__, generate, subdir="nxn")


if __name__ == "__main__":
    raise SystemExit(main())
