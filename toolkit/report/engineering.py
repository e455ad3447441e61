"""The paper section's engineering part: the controllable part of J, time-domain metrics,
interaction, load disturbances and the frequency domain of the paper's gain sets, our
optimum, BLT and ZN, rendered from what the study's engineering phase stored
(:func:`toolkit.study.engineering.read_engineering`; nothing is computed here).

:func:`render_engineering` gives the files (tables, figures) and :func:`engineering_macros`
the numbers the prose quotes; both take the stored data as they are.

Imports :mod:`toolkit.report.latex`, :mod:`toolkit.report.figures` and, when drawing, matplotlib.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plants import paper
from .figures import draw_all, figure_env, finish, style
from .latex import DASH, DAGGER, Macros, fmt, fmt_g, fmt_text, j_decimals, macro_name, table, tex_escape

__all__ = ["ORDER", "VARIABLES", "ENGINEERING_FILES", "engineering_macros", "render_engineering"]

#: The controllers in table order (those a plant has).
ORDER = ("Paper GA", "Paper ES", "Paper CA", "Optimum", "BLT", "ZN")
#: Line styles: told apart without colour.
_STYLE = {"Paper GA": dict(color="#1f77b4", ls=(0, (5, 2)), lw=1.1),
          "Paper ES": dict(color="#ff7f0e", ls="-.", lw=1.1),
          "Paper CA": dict(color="#2ca02c", ls=(0, (1.2, 1.2)), lw=1.4),
          "Optimum": dict(color="#000000", ls="-", lw=1.0),
          "BLT": dict(color="#d62728", ls=(0, (6, 1.5, 1, 1.5, 1, 1.5)), lw=1.0),
          "ZN": dict(color="#9467bd", ls=(0, (3, 1)), lw=0.9)}
#: What the outputs and inputs are, with units, per plant (LaTeX); others: y_i, u_i in the
#: model's (deviation) units. Wood-Berry: distillate and bottoms compositions (mol %), reflux and
#: steam flows (lb/min), Wood and Berry (1973).
VARIABLES = {"WB": {"y": (r"$x_D$ (mol %)", r"$x_B$ (mol %)"), "u": ("reflux $R$ (lb/min)", "steam $S$ (lb/min)")}}
#: Width of a response figure (fraction of the line width): two of them and their captions fit one
#: page, so that none is left alone on a half-empty float page.
RESPONSE_WIDTH = 0.8
#: The files :func:`render_engineering` writes (besides the figures).
ENGINEERING_FILES = ("costparts.tex", "metrics.tex", "interaction.tex", "disturbance.tex", "frequency.tex",
                     "feed.tex", "stepconv.tex", "response-figures.tex", "engineering-figures.tex")
#: The controllers drawn in the interaction, disturbance and frequency figures.
_FEW = ("Optimum", "Paper CA", "BLT")


def _labels(p: str, n: int) -> tuple[list[str], list[str]]:
    v = VARIABLES.get(p)
    if v:
        return [f"$y_{i + 1}$: {v['y'][i]}" for i in range(n)], [f"$u_{i + 1}$: {v['u'][i]}" for i in range(n)]
    return [f"$y_{i + 1}$" for i in range(n)], [f"$u_{i + 1}$" for i in range(n)]


def _ctrls(e: dict) -> list[str]:
    return [k for k in ORDER if k in e["controllers"]]


def _mark(label: str, e: dict) -> str:
    return label + (DAGGER if e["stable"].get(label) is False else "")


def _settle(x, horizon) -> str:
    return rf"$>{horizon:g}$" if x is None else fmt(x, 1)


# ================================================================== macros
def engineering_macros(eng: dict, order) -> Macros:
    """The numbers the engineering prose quotes, as macros.

    Parameters
    ----------
    eng : dict
        :func:`toolkit.study.engineering.read_engineering`.
    order : sequence of str
        The plants, in report order.

    Returns
    -------
    Macros
        Per plant ``P``: ``SsShareP`` (percent of the optimum's J that no controller changes),
        ``JssP``, ``JctrlOptP``, ``JctrlPaperP`` (the best paper set's, by J), ``CtrlVsPaperP``
        and ``JVsPaperP`` (our optimum against that set, percent of the controllable part and of
        J), ``ElastOptP`` (``T/J dJ/dT``), ``NumLoadUnsettledOptP`` of ``NumLoadsP`` (the load steps
        after which the optimum has not recovered by the horizon), and which controllers are unstable.
    """
    m = Macros()
    for p in list(order) + [q for q in paper.PLANTS if q not in order]:
        P = macro_name(p)
        e = eng.get(p)
        if not P:
            continue
        if e is None:  # a paper plant the study left out: the prose's macros are still defined
            for nm in ("SsShare", "Jss", "JctrlOpt", "ElastOpt", "DJdTOpt", "PaperBestSet", "JctrlPaper",
                       "CtrlVsPaper", "JVsPaper", "NumLoadUnsettledOpt", "NumLoads"):
                m[nm + P] = DASH
            continue
        parts = e["parts"]
        opt = parts["Optimum"]
        dec = j_decimals([opt["J"]])
        m["SsShare" + P] = fmt_text(100 * opt["ss_share"], 1)
        m["Jss" + P] = fmt_text(opt["J_ss"], dec)
        m["JctrlOpt" + P] = fmt_text(opt["J_ctrl"], dec)
        m["ElastOpt" + P] = fmt_text(opt["elasticity"], 3)
        m["DJdTOpt" + P] = fmt_g(opt["dJ_dT"], 3, math_mode=False)
        pap = [k for k in parts if k.startswith("Paper")]
        if pap:
            best = min(pap, key=lambda k: parts[k]["J"])
            b = parts[best]
            m["PaperBestSet" + P] = best
            m["JctrlPaper" + P] = fmt_text(b["J_ctrl"], dec)
            m["CtrlVsPaper" + P] = fmt_text(100 * (opt["J_ctrl"] - b["J_ctrl"]) / b["J_ctrl"], 3)
            m["JVsPaper" + P] = fmt_text(100 * (opt["J"] - b["J"]) / b["J"], 3)
        else:
            for nm in ("PaperBestSet", "JctrlPaper", "CtrlVsPaper", "JVsPaper"):
                m[nm + P] = DASH
        loads = [c for c in e if c.startswith("load")]
        m["NumLoadUnsettledOpt" + P] = str(sum(any(mt["settling_time"] is None for mt in e[c]["Optimum"]["metrics"])
                                               for c in loads))
        m["NumLoads" + P] = str(len(loads))
    unstable = [(p, k) for p in order if p in eng for k, v in eng[p]["stable"].items() if v is False]
    m["NumBaselineUnstable"] = str(len(unstable))
    m["BaselineUnstable"] = ", ".join(f"{k}/{p}" for p, k in unstable) or "none"
    m.flag("AnyBaselineUnstable", bool(unstable))
    m.flag("HaveFeed", any("feed" in eng[p] for p in order if p in eng))
    return m


# ================================================================== tables
def _plant_rows(eng, order, cells) -> list[str]:
    """Table rows, one per plant and controller: ``cells(e, label)`` gives the numbers of a row."""
    body = []
    for k, p in enumerate(order):
        e = eng[p]
        for j, c in enumerate(_ctrls(e)):
            body.append(" & ".join([tex_escape(p) if j == 0 else "", _mark(c, e)] + cells(e, c)) + r" \\")
        if k < len(order) - 1:
            body.append(r"\addlinespace")
    return body


def _costparts_table(eng, order) -> str:
    def cells(e, c):
        d = j_decimals([e["parts"]["Optimum"]["J"]])
        x = e["parts"][c]
        return [fmt(x["J"], d), fmt(x["J_ss"], d), fmt(None if x["ss_share"] is None else 100 * x["ss_share"], 1),
                fmt(x["J_ctrl"], d), fmt(x["dJ_dT"], 4), fmt(x["elasticity"], 3)]

    body = _plant_rows(eng, order, cells)
    header = [r"Plant & Controller & $J$ & $J_{ss}$ & $J_{ss}/J$ (\%) & $J - J_{ss}$ & $dJ/dT$ & "
              r"$\frac{T}{J}\frac{dJ}{dT}$ \\"]
    cap = (r"The controllable part of $J$: the cost integrates $u^2$, not $(u - u_{ss})^2$, and every loop "
           r"with integral action ends at $u_{ss} = G(0)^{-1} r$, so $J$ contains $J_{ss} = w_2 T\,|G(0)^{-1} r|^2$, "
           r"which no controller changes; $J - J_{ss}$ is what tuning can lower. $dJ/dT$: the integrand at the "
           r"horizon, $w_1 T |e(T)|^2 + w_2 |u(T)|^2$ (how much $J$ grows per minute of horizon), and "
           r"$\frac{T}{J}\frac{dJ}{dT}$ the relative change of $J$ per relative change of $T$. Our optimum, the "
           r"paper's gain sets and the BLT and Ziegler--Nichols baselines; $^\dagger$: closed loop unstable.")
    return table(cap, "tab:costparts", "llrrrrrr", header, body, size=r"\footnotesize")


def _metrics_table(eng, order) -> str:
    def cells(e, c):
        out = []
        for mt in e["setpoint"][c]["metrics"]:
            out += [fmt(mt["overshoot_pct"], 1), _settle(mt["settling_time"], _horizon(e)), fmt(mt["iae"], 2),
                    fmt(mt["peak_u"], 3), fmt(mt["tv_u"], 2)]
        return out

    body = _plant_rows(eng, order, cells)
    header = [r" & & \multicolumn{5}{c}{loop 1} & \multicolumn{5}{c}{loop 2} \\",
              r"\cmidrule(lr){3-7}\cmidrule(lr){8-12}",
              r"Plant & Controller & OS (\%) & $t_s$ & IAE & $\max|u|$ & TV($u$) & OS (\%) & $t_s$ & IAE & "
              r"$\max|u|$ & TV($u$) \\"]
    cap = (r"Time-domain metrics per loop for unit steps on both set-points (the cost's experiment): overshoot "
           r"OS (percent of the step), 2\,\% settling time $t_s$ (min; $>T$: not settled within the horizon), "
           r"IAE $=\int_0^T |e|\,dt$, peak $|u|$ and total variation $\sum_k |u_{k+1} - u_k|$ of the "
           r"manipulated variable (its movement, which an ideal derivative inflates), in the model's units. "
           r"$^\dagger$: closed loop unstable (the figures of a diverging response are not metrics).")
    return table(cap, "tab:metrics", "llrrrrrrrrrr", header, body, size=r"\scriptsize")


def _horizon(e) -> float:
    return float(e["setpoint"]["Optimum"]["t"][-1])


def _interaction_table(eng, order) -> str:
    def cells(e, c):
        n, out = len(e["setpoint"]["Optimum"]["metrics"]), []
        for i in range(n):
            mt = e[f"r{i + 1}"][c]["metrics"]
            other = [mt[q] for q in range(n) if q != i]
            out += [_settle(mt[i]["settling_time"], _horizon(e)), fmt(max(o["peak_dev"] for o in other), 3),
                    fmt(sum(o["iae"] for o in other), 2)]
        return out

    body = _plant_rows(eng, order, cells)
    header = [r" & & \multicolumn{3}{c}{step on $r_1$ alone} & \multicolumn{3}{c}{step on $r_2$ alone} \\",
              r"\cmidrule(lr){3-5}\cmidrule(lr){6-8}",
              r"Plant & Controller & $t_{s,1}$ & $\max|y_2|$ & IAE$_2$ & $t_{s,2}$ & $\max|y_1|$ & IAE$_1$ \\"]
    cap = (r"Interaction: a unit step on one set-point alone, the other at zero. The stepped loop's 2\,\% "
           r"settling time (min), and the other loop's largest deviation and its IAE (how much one loop "
           r"disturbs the other). $^\dagger$: closed loop unstable.")
    return table(cap, "tab:interaction", "llrrrrrr", header, body, size=r"\footnotesize")


def _disturbance_table(eng, order) -> str:
    def cells(e, c):
        out = []
        for q in range(len(e["setpoint"]["Optimum"]["metrics"])):
            mt = e[f"load{q + 1}"][c]["metrics"]
            ts = [x["settling_time"] for x in mt]
            out += [fmt(mt[0]["peak_dev"], 3), fmt(mt[1]["peak_dev"], 3), fmt(sum(x["iae"] for x in mt), 2),
                    _settle(None if any(t is None for t in ts) else max(ts), _horizon(e))]
        return out

    body = _plant_rows(eng, order, cells)
    header = [r" & & \multicolumn{4}{c}{unit load at input 1} & \multicolumn{4}{c}{unit load at input 2} \\",
              r"\cmidrule(lr){3-6}\cmidrule(lr){7-10}",
              r"Plant & Controller & $\max|y_1|$ & $\max|y_2|$ & IAE & $t_r$ & $\max|y_1|$ & $\max|y_2|$ & IAE & "
              r"$t_r$ \\"]
    cap = (r"Load disturbances: a unit step added to one plant input at $t = 0$, set-points at zero. Largest "
           r"deviation of each output, IAE summed over the loops, and the recovery time $t_r$ (min) after which "
           r"both outputs stay within 2\,\% of their peak deviation ($>T$: not within the horizon). "
           r"$^\dagger$: closed loop unstable.")
    return table(cap, "tab:disturbance", "llrrrrrrrr", header, body, size=r"\footnotesize")


def _feed_table(eng, order) -> str | None:
    rows = [p for p in order if "feed" in eng[p]]
    if not rows:
        return None

    def cells(e, c):
        T = _horizon(e)
        return [v for x in e["feed"][c]["metrics"]
                for v in (fmt(x["peak_dev"], 3), fmt(x["iae"], 2), _settle(x["settling_time"], T))]

    body = _plant_rows(eng, rows, cells)
    header = [r" & & \multicolumn{3}{c}{$y_1$} & \multicolumn{3}{c}{$y_2$} \\",
              r"\cmidrule(lr){3-5}\cmidrule(lr){6-8}",
              r"Plant & Controller & $\max|y_1|$ & IAE$_1$ & $t_{r,1}$ & $\max|y_2|$ & IAE$_2$ & $t_{r,2}$ \\"]
    cap = (r"Wood--Berry's measured feed-flow disturbance (Wood and Berry, 1973): a unit step in the feed "
           r"flow acting through $3.8\,e^{-8.1s}/(14.9s+1)$ on $x_D$ and $4.9\,e^{-3.4s}/(13.2s+1)$ on $x_B$, "
           r"set-points at zero; largest deviation, IAE and recovery time (min, within 2\,\% of the peak).")
    return table(cap, "tab:feed", "llrrrrrr", header, body, size=r"\footnotesize")


def _frequency_table(eng, order, rob) -> str:
    def cells(e, c):
        robp = {r["label"].replace("Polished", "Optimum"): r["analysis"] for r in (rob or {}).get(e["plant"], [])}
        f, a = e["frequency"][c], robp.get(c)
        out = [fmt(f["Ms_db"], 2), fmt(f["w_Ms"], 3), fmt(f["Mt_db"], 2), fmt(f["w_Mt"], 3), fmt(f["min_det"], 3),
               fmt(a["Lcm_db"], 2) if a else DASH]
        for mi in ((a["margins"] if a else []) + [{}] * 2)[:2]:
            out += [fmt(mi.get("gain_margin_db"), 2), fmt(mi.get("phase_margin_deg"), 1)]
        return out

    body = _plant_rows({p: dict(eng[p], plant=p) for p in order}, order, cells)
    header = [r" & & \multicolumn{2}{c}{$\bar\sigma(S)$} & \multicolumn{2}{c}{$\bar\sigma(T)$} & & & "
              r"\multicolumn{2}{c}{loop 1} & \multicolumn{2}{c}{loop 2} \\",
              r"\cmidrule(lr){3-4}\cmidrule(lr){5-6}\cmidrule(lr){9-10}\cmidrule(lr){11-12}",
              r"Plant & Controller & peak (dB) & $\omega$ & peak (dB) & $\omega$ & $\min|\det|$ & $L_{cm}$ & GM & PM & "
              r"GM & PM \\"]
    cap = (r"Frequency domain: peaks of the largest singular values of the sensitivity $S = (I + GC)^{-1}$ and "
           r"the complementary sensitivity $T = GC(I + GC)^{-1}$ (dB, at $\omega$ in rad/min), the closest "
           r"approach of $\det(I + GC)$ to the origin (the MIMO Nyquist plot), and, from "
           r"Table~\ref{tab:robustness}, Luyben's $L_{cm}$ (dB) and each loop's gain (dB) and phase (degrees) "
           r"margins (not computed for BLT and ZN). $^\dagger$: closed loop unstable.")
    return table(cap, "tab:frequency", "llrrrrrrrrrr", header, body, size=r"\footnotesize")


def _convergence_table(eng, order) -> str | None:
    rows = [p for p in order if "convergence" in eng[p]]
    if not rows:
        return None
    body = []
    for p in rows:
        r = eng[p]["convergence"]["Paper CA"]
        d = j_decimals(r["J"])
        cells = [tex_escape(p), fmt(r["step"], 3)] + [fmt(x, d + 2) for x in r["J"]] + [
            fmt(r["order"], 2), fmt(r["J_limit"], d + 2), fmt_g(100 * r["rel_error_at_step"], 2)]
        body.append(" & ".join(cells) + r" \\")
    header = [r"Plant & $h$ & $J(h)$ & $J(h/2)$ & $J(h/4)$ & order & $J$ limit & $J(h)/J_\infty - 1$ (\%) \\"]
    cap = (r"Step convergence of the cost (the table of \texttt{python -m toolkit convergence}): $J$ of the "
           r"paper's CA gains at the study's step $h$, at $h/2$ and $h/4$, the observed order of convergence, the "
           r"Richardson-extrapolated limit $J_\infty$ and the relative error at $h$.")
    return table(cap, "tab:stepconv", "lrrrrrrr", header, body, size=r"\footnotesize")


# ================================================================== figures
def _legend(fig, axes, ncol=6, y=-0.01):
    h, lab = [], []
    for ax in np.ravel(axes):
        for hh, ll in zip(*ax.get_legend_handles_labels()):
            if ll not in lab:
                h.append(hh)
                lab.append(ll)
    fig.legend(h, lab, loc="lower center", ncol=min(ncol, len(lab)), bbox_to_anchor=(0.5, y))


def _response_figure(p, plant, e, out: Path) -> Path:
    import matplotlib.pyplot as plt
    n = plant.shape[0]
    ylab, ulab = _labels(p, n)
    drawn = [c for c in _ctrls(e) if c.startswith("Paper") or c == "Optimum"]
    with style():
        fig, axes = plt.subplots(2, n, figsize=(6.3, 4.3), sharex=True, squeeze=False)
        for i in range(n):
            ay, au = axes[0, i], axes[1, i]
            opt = e["setpoint"]["Optimum"]
            ay.plot(opt["t"], np.ones(len(opt["t"])), color="0.55", ls=":", lw=0.9, label="set-point")
            for c in drawn:
                s = e["setpoint"][c]
                ay.plot(s["t"], s["y"][i], label=c.replace("Optimum", "our optimum"), **_STYLE[c])
                au.plot(s["t"], s["u"][i], **_STYLE[c])
            ay.set_ylabel(ylab[i])
            au.set_ylabel(ulab[i])
            au.set_xlabel(f"time $t$ ({plant.time_unit})")
            ay.set_xlim(0, opt["t"][-1])
        _legend(fig, axes[0], ncol=5)
        fig.suptitle(f"{plant.name} ({p}): unit steps on both set-points at $t = 0$", y=0.995)
        return finish(fig, out / f"{p}-response.pdf", rect=(0, 0.05, 1, 0.98))


def _interaction_figure(p, plant, e, out: Path) -> Path:
    import matplotlib.pyplot as plt
    n = plant.shape[0]
    ylab, _ = _labels(p, n)
    cases = [f"r{i + 1}" for i in range(n)] + [f"load{j + 1}" for j in range(n)] + (["feed"] if "feed" in e else [])
    titles = {**{f"r{i + 1}": f"step on $r_{i + 1}$ alone" for i in range(n)},
              **{f"load{j + 1}": f"unit load at input {j + 1}" for j in range(n)}, "feed": "feed-flow step"}
    drawn = [c for c in _FEW if c in e["controllers"] and e["stable"].get(c) is not False]
    with style():
        fig, axes = plt.subplots(n, len(cases), figsize=(7.0, 1.55 * n + 0.9), sharex=True, squeeze=False)
        for q, case in enumerate(cases):
            for i in range(n):
                ax = axes[i, q]
                for c in drawn:
                    s = e[case][c]
                    ax.plot(s["t"], s["y"][i], label=c.replace("Optimum", "our optimum"), **_STYLE[c])
                ax.axhline(1.0 if case == f"r{i + 1}" else 0.0, color="0.55", ls=":", lw=0.8)
                if q == 0:
                    ax.set_ylabel(ylab[i])
                if i == 0:
                    ax.set_title(titles[case])
                if i == n - 1:
                    ax.set_xlabel(f"$t$ ({plant.time_unit})")
                ax.set_xlim(0, e[case]["Optimum"]["t"][-1])
        _legend(fig, axes, ncol=4)
        fig.suptitle(f"{plant.name} ({p}): interaction and load disturbances", y=0.995)
        return finish(fig, out / f"{p}-interaction.pdf", rect=(0, 0.06, 1, 0.97))


def _frequency_figure(eng, order, out: Path) -> Path:
    import matplotlib.pyplot as plt
    with style():
        fig, axes = plt.subplots(len(order), 3, figsize=(7.0, 2.0 * len(order) + 0.6), squeeze=False)
        for k, p in enumerate(order):
            e = eng[p]
            drawn = [c for c in _FEW if c in e["controllers"]]
            an, aS, aT = axes[k]
            for c in drawn:
                f = e["frequency"][c]
                kw = dict(_STYLE[c], label=c.replace("Optimum", "our optimum"))
                re_, im_ = np.asarray(f["det_re"]), np.asarray(f["det_im"])
                an.plot(re_, im_, **kw)
                aS.loglog(f["w"], f["sigma_S"], **kw)
                aT.loglog(f["w"], f["sigma_T"], **kw)
            an.plot([0], [0], "k+", ms=6)
            # the interesting part is around the origin: clip the wide low-frequency arcs
            lim = 4 * max(1.0, max(e["frequency"][c]["min_det"] for c in drawn))
            an.set_xlim(-lim, lim)
            an.set_ylim(-lim, lim)
            an.set_aspect("equal", adjustable="box")
            an.set_ylabel(f"{p}: Im")
            aS.axhline(1.0, color="0.55", ls=":", lw=0.8)
            aT.axhline(1.0, color="0.55", ls=":", lw=0.8)
            aS.set_ylabel(r"$\bar\sigma(S)$")
            aT.set_ylabel(r"$\bar\sigma(T)$")
            if k == 0:
                an.set_title(r"Nyquist plot of $\det(I + GC)$")
                aS.set_title("sensitivity")
                aT.set_title("complementary sensitivity")
            if k == len(order) - 1:
                an.set_xlabel("Re")
                aS.set_xlabel(r"$\omega$ (rad/min)")
                aT.set_xlabel(r"$\omega$ (rad/min)")
        _legend(fig, axes, ncol=4)
        return finish(fig, out / "frequency.pdf", rect=(0, 0.035, 1, 1))


# ================================================================== render
def render_engineering(eng: dict, order, plants: dict, out, *, rob: dict | None = None,
                       figures: bool = True, executor=None) -> tuple[dict, list[str]]:
    """The engineering tables (and figures) from the stored data.

    Parameters
    ----------
    eng : dict
        :func:`toolkit.study.engineering.read_engineering`.
    order : sequence of str
        The plants, in report order.
    plants : dict
        ``{plant key: toolkit.Plant}`` (names, units, shapes).
    out : path
        The generated folder (figures are written there).
    rob : dict, optional
        The robustness rows per plant (the paper section's ``summarize()["robustness"]``) for the
        frequency table's margins.
    figures : bool
        Also draw the figures.
    executor : concurrent.futures.Executor, optional
        Draw the figures there, in parallel (:func:`toolkit.report.figures.draw_all`).

    Returns
    -------
    (dict, list of str)
        ``{file name: text}`` of the tables and ``engineering-figures.tex``, and the names of the
        figures written.
    """
    out = Path(out)
    order = [p for p in order if p in eng]
    files = {"costparts.tex": _costparts_table(eng, order), "metrics.tex": _metrics_table(eng, order),
             "interaction.tex": _interaction_table(eng, order), "disturbance.tex": _disturbance_table(eng, order),
             "frequency.tex": _frequency_table(eng, order, rob)}
    conv = _convergence_table(eng, order)
    files["stepconv.tex"] = conv if conv else "% generated: no step-convergence figures\n"
    feed = _feed_table(eng, order)
    files["feed.tex"] = feed if feed else "% generated: no measured disturbance\n"
    written, lines = [], [r"% generated by toolkit.report.engineering -- do not edit"]
    if figures:
        jobs = [job for p in order for job in ((_response_figure, (p, plants[p], eng[p])),
                                               (_interaction_figure, (p, plants[p], eng[p])))]
        freq = {p: {k: eng[p][k] for k in ("controllers", "frequency")} for p in order}  # what it draws
        written += draw_all(jobs + [(_frequency_figure, (freq, order))], out, executor)
        for p in order:
            cf = f" (the paper's Figs.~{2 * paper.PLANTS.index(p) + 2} and~{2 * paper.PLANTS.index(p) + 3})" \
                if p in paper.PLANTS else ""
            lines += figure_env([f"generated/{p}-response.pdf"],
                                rf"{tex_escape(plants[p].name)} ({p}): process variables (top) and manipulated "
                                rf"variables (bottom) for unit steps on both set-points, the paper's three gain "
                                rf"sets against our optimum{cf}. Line styles tell the controllers apart.",
                                f"fig:response-{p}", width=RESPONSE_WIDTH)
        files["response-figures.tex"] = "\n".join(lines)
        lines = [r"% generated by toolkit.report.engineering -- do not edit"]
        for p in order:
            lines += figure_env([f"generated/{p}-interaction.pdf"],
                                rf"{tex_escape(plants[p].name)} ({p}): interaction (a step on one set-point "
                                rf"alone: both outputs) and load disturbances (a unit step at one plant input"
                                + (", and the feed-flow disturbance" if "feed" in eng[p] else "")
                                + r"; set-points at zero), our optimum against the paper's CA gains and BLT.",
                                f"fig:interaction-{p}")
        lines += figure_env(["generated/frequency.pdf"],
                            r"Frequency domain of each plant's loop: the MIMO Nyquist plot of $\det(I + G C)$ "
                            r"(near the origin, marked $+$; the closed loop is stable when it does not encircle "
                            r"the origin), and the largest singular values of $S$ and $T$ over frequency.",
                            "fig:frequency")
        files["engineering-figures.tex"] = "\n".join(lines)
    else:
        files["response-figures.tex"] = "% generated: no figures\n"
        files["engineering-figures.tex"] = "% generated: no figures\n"
    return files, written
