"""Figure helpers shared by the report sections: the style and colours, the file backend, saving
(atomically, reproducibly), the figure environments, the atomic write of every generated file,
and the two figures that more than one section draws (step responses of the best runs, best J
versus evaluations).

Imports :mod:`toolkit.report.latex`, :mod:`toolkit.report.records` and, when drawing,
matplotlib (a response figure draws trajectories the study stored).
"""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path

import numpy as np

from .latex import ALG_LABEL, sci
from .records import cost_float

__all__ = ["COLORS", "POOR", "style", "drawing", "save", "finish", "draw_all", "submit_figure", "write_figure", "figure_env", "write_text",
           "response_curves", "plot_loop", "step_curve", "convergence_figure"]

#: One colour per curve, the same in every figure.
COLORS = {"ga": "#1f77b4", "es": "#ff7f0e", "ca": "#2ca02c", "polished": "#000000"}
#: In the response figures a best run with J above POOR times the optimum is not drawn.
POOR = 10.0


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file renamed over it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def style():
    """The report's matplotlib style (a ``rc_context``)."""
    import matplotlib
    return matplotlib.rc_context({
        "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
        "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.1, "axes.grid": True,
        "grid.alpha": 0.3, "grid.linewidth": 0.5, "figure.dpi": 100, "pdf.fonttype": 3,
        "savefig.bbox": "tight", "savefig.pad_inches": 0.02, "axes.spines.top": False,
        "axes.spines.right": False, "legend.frameon": False,
    })


@contextlib.contextmanager
def drawing():
    """Matplotlib on its file backend, with the overflow warnings of log axes over J up to 1e100
    (harmless) silenced."""
    import warnings

    import matplotlib
    matplotlib.use("Agg", force=True)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        yield


def save(fig, path: Path) -> None:
    """``fig`` as a PDF at ``path``, atomically and without a creation date (reproducible files)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with np.errstate(all="ignore"):  # log axes over J up to 1e100 overflow harmlessly
        fig.savefig(tmp, format="pdf", metadata={"CreationDate": None, "Creator": "toolkit.report.paper"})
    os.replace(tmp, path)


def finish(fig, path: Path, rect=None) -> Path:
    """Lay out ``fig`` (``tight_layout``, within ``rect``), save it to ``path`` and close it."""
    import matplotlib.pyplot as plt
    fig.tight_layout(**({} if rect is None else {"rect": rect}))
    save(fig, path)
    plt.close(fig)
    return path


def _drawn_bytes(function, args) -> tuple[str, bytes]:
    """Draw one figure where an executor runs it: ``(file name, PDF bytes)`` (top level: executors pickle it)."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp, drawing():
        path = function(*args, Path(tmp))
        return path.name, path.read_bytes()


def submit_figure(executor, function, args):
    """Start drawing ``function(*args, folder)`` on ``executor``; :func:`write_figure` saves it."""
    return executor.submit(_drawn_bytes, function, tuple(args))


def write_figure(future, out: Path) -> str:
    """Write the PDF of a :func:`submit_figure` into ``out`` (atomically); its file name."""
    name, data = future.result()
    tmp = Path(out) / f".{name}.{os.getpid()}.tmp"
    tmp.write_bytes(data)
    os.replace(tmp, Path(out) / name)
    return name


def draw_all(jobs, out: Path, executor=None) -> list[str]:
    """Draw figures, each ``function(*args, out) -> path`` (it saves its PDF into ``out``), in order.

    Parameters
    ----------
    jobs : sequence of (callable, tuple)
        Module-level figure functions and their arguments but the last, the folder.
    out : path
        Where the PDFs go.
    executor : concurrent.futures.Executor, optional
        Draw the figures there, in parallel (:func:`submit_figure`): each is drawn into a
        temporary folder of the worker and its bytes are written into ``out`` here, so a
        worker needs no access to ``out``; the files are the same as drawn here. Default:
        one after the other, here.

    Returns
    -------
    list of str
        The file names, in ``jobs`` order.
    """
    if executor is None:
        with drawing():
            return [function(*args, Path(out)).name for function, args in jobs]
    futures = [submit_figure(executor, function, args) for function, args in jobs]
    return [write_figure(fut, out) for fut in futures]


def figure_env(graphics, caption: str, label: str, *, half: bool = False, hfill_last: bool = False,
               width: float = 1.0) -> list[str]:
    """The lines of a figure environment: each of ``graphics`` at ``width`` times the line width
    (default the full width), or with ``half`` at half width, two to a row (``hfill_last``: an odd
    last one is followed by ``\\hfill``, not by the row break)."""
    lines = [r"\begin{figure}[htbp]", r"\centering"]
    size = r"\linewidth" if width == 1.0 else rf"{width:g}\linewidth"
    for k, g in enumerate(graphics):
        if not half:
            lines.append(rf"\includegraphics[width={size}]{{{g}}}")
            continue
        lines.append(rf"\includegraphics[width=0.49\linewidth]{{{g}}}%")
        lines.append(r"\hfill" if k % 2 == 0 and (hfill_last or k < len(graphics) - 1) else r"\par\medskip")
    return lines + [rf"\caption{{{caption}}}", rf"\label{{{label}}}", r"\end{figure}", ""]


# ================================================================== figures of more than one section
def response_curves(entry, response) -> list[tuple]:
    """``(algorithm, trajectory, J)`` of each algorithm's best run and of the polished optimum
    (last), for a plant's entry of :func:`toolkit.report.records.run_statistics`.

    ``response(gains)`` gives the stored trajectory of a controller (``t``, ``y``, ``u``,
    ``setpoints``; :func:`toolkit.study.responses.read_response`). A best run whose J is far
    above the optimum (more than :data:`POOR` times) is a poor, often unstable, controller: its
    response would only flatten the axes, so it is not drawn (``None``) and :func:`plot_loop`
    only names it in the legend."""
    curves = [(a, s["best_gains"], s["min"]) for a, s in entry["algorithms"].items()]
    curves.append(("polished", entry["optimum"]["gains"], entry["optimum"]["J"]))
    Jopt = entry["optimum"]["J"]

    def poor(a, J):
        return a != "polished" and not (math.isfinite(J) and J <= POOR * Jopt)

    return [(a, None if poor(a, J) else response(g), J) for a, g, J in curves]


def plot_loop(ay, au, sims, i: int, pol_label: str = "polished optimum") -> None:
    """Loop ``i`` of the :func:`response_curves` ``sims``: ``y_i`` with its set-point on ``ay``, ``u_i`` on ``au``."""
    opt = sims[-1][1]
    t = opt["t"]
    ay.plot(t, np.full_like(t, opt["setpoints"][i]), color="0.5", ls=":", lw=1.0, label="set-point")
    for a, s, J in sims:
        lab = ALG_LABEL[a] if a != "polished" else pol_label
        kw = dict(color=COLORS[a], ls="--" if a == "polished" else "-", lw=0.9 if a == "polished" else 1.1)
        if s is None:
            jt = sci(J, 2) if math.isfinite(J) else r"\infty"
            ay.plot([], [], label=f"{lab} (best $J = {jt}$, not drawn)", **kw)
            continue
        ay.plot(s["t"], s["y"][i], label=lab, **kw)
        au.plot(s["t"], s["u"][i], **kw)


def step_curve(hist, grid):
    """Best J so far at each evaluation count of ``grid`` (NaN before the first record and where
    nothing finite was found)."""
    h = np.asarray([[row[0], cost_float(row[1])] for row in hist], dtype=float).reshape(-1, 2)
    if h.size == 0:
        return np.full(grid.size, np.nan)
    idx = np.searchsorted(h[:, 0], grid, side="right") - 1
    out = np.where(idx >= 0, h[np.clip(idx, 0, None), 1], np.nan)
    return np.where(np.isfinite(out), out, np.nan)


def convergence_figure(p: str, entry: dict, records: list[dict], out: Path, paper_best: float | None = None) -> Path:
    """Best J versus cost evaluations of plant ``p``: median and min-max band over the runs of each
    algorithm, the polished optimum (dashed) and ``paper_best`` (dotted, when given); log scale."""
    import warnings

    import matplotlib.pyplot as plt

    with style():
        fig, ax = plt.subplots(figsize=(3.1, 3.0))
        finals, lows, highs = [], [], []
        for a in entry["algorithms"]:
            hists = [r["history"] for r in records if r["plant"] == p and r["algorithm"] == a]
            grid = np.unique(np.concatenate([np.asarray(h, dtype=float).reshape(-1, 2)[:, 0] for h in hists]))
            curves = np.array([step_curve(h, grid) for h in hists])
            with np.errstate(all="ignore"):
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
        if paper_best is not None:
            ax.axhline(paper_best, color="0.5", ls=":", lw=0.9, label="paper, best mean")
            refs.append(paper_best)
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
        return finish(fig, out / f"{p}-convergence.pdf")
