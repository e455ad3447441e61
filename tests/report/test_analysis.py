"""studies/analysis.py and toolkit.report.analysis: a --quick run end to end, resume, the section."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import toolkit.study.analysis_study as mod
from toolkit.study.store import decode, encode
from toolkit.study import SCHEMA as STUDY_SCHEMA
from toolkit.study import atomic_write_json

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "studies" / "analysis.py"
SECTION = ROOT / "report" / "analysis-section.tex"
PY = sys.executable
PLANT = "WW"   # the cheapest paper plant
N_STAT = 3 * 5  # --quick: 3 runs x 5 optimizers
N_ROB = 9       # GA, ES, CA, polished, ZN, BLT, DE, CMA-ES, paper CA


def _run(args, cwd):
    return subprocess.run([PY, str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def _mtimes(root: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in sorted(root.rglob("*.json"))}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One --quick run on one plant, without a paper study (the polish then runs here)."""
    tmp = tmp_path_factory.mktemp("analysis")
    args = ["--quick", "--plants", PLANT, "--jobs", "2", "--out", str(tmp / "res"),
            "--paper-results", str(tmp / "no-paper-study"), "--report-dir", str(tmp / "gen")]
    proc = _run(args, tmp)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {"tmp": tmp, "args": args, "proc": proc, "res": tmp / "res", "gen": tmp / "gen" / "analysis"}


# ------------------------------------------------------------------ JSON with inf
def test_encode_decode_roundtrip():
    v = {"a": math.inf, "b": [-math.inf, 1.5, np.float64(2.0)], "c": np.array([1.0, np.inf]), "d": "x",
         "e": None, "f": np.bool_(True)}
    text = json.dumps(encode(v, "string"), allow_nan=False)
    back = decode(json.loads(text))
    assert back == {"a": math.inf, "b": [-math.inf, 1.5, 2.0], "c": [1.0, math.inf], "d": "x", "e": None, "f": True}
    assert math.isnan(decode(json.loads(json.dumps(encode(float("nan"), "string")))))


# ------------------------------------------------------------------ end to end
@pytest.mark.slow
def test_quick_run_writes_results_and_section(quick):
    res, gen = quick["res"], quick["gen"]
    stats = sorted((res / PLANT).glob("*.json"))
    assert len(stats) == N_STAT
    rec = decode(json.loads(stats[0].read_text()))
    assert rec["kind"] == "statistics" and rec["budget"] == 300 and rec["nyquist_stable"] in (True, False)
    assert np.asarray(rec["history"]).shape[1] == 2
    rob = sorted((res / "robustness").glob(f"{PLANT}-*.json"))
    assert {p.stem.split("-", 1)[1] for p in rob} == {"ga", "es", "ca", "polished", "zn", "blt", "de", "cmaes",
                                                     "paper_ca"}
    r = decode(json.loads((res / "robustness" / f"{PLANT}-paper_ca.json").read_text()))
    assert r["worst_case_mode"] == "sample" and r["worst_case_corners"] == 4 and r["worst_case_seed"] == 0
    assert r["stable"] is True and len(r["margins"]) == 2 and math.isfinite(r["Lcm_db"])
    assert (res / "analysis.json").is_file()

    tex = "\n".join((gen / f).read_text() for f in ("macros.tex", "controllers.tex", "stats.tex", "pairs.tex",
                                                    "figures.tex"))
    section = SECTION.read_text()
    assert r"\section{Analysis beyond the paper}" in section
    for label in (f"tab:analysis-{PLANT}", "tab:analysis-gains", "tab:analysis-stats", "tab:analysis-pairs",
                  "fig:analysis-box", "fig:analysis-convergence"):
        assert rf"\label{{{label}}}" in tex
    # every tuned-controller table has the stability and robustness columns
    for head in (r"stable & $\rho$ & $L_{cm}$ (dB)", r"worst $J$"):
        assert head in tex
    assert tex.count("Paper CA &") == 2 and "ZN &" in tex and "BLT &" in tex and "CMA-ES &" in tex
    assert r"\paragraph{``All algorithms lead to stable controllers.''}" in section
    assert r"\paragraph{``CA was the most effective.''}" in section
    assert "Holm--Bonferroni" in tex and "Holm--Bonferroni" in section
    for f in (f"{PLANT}-box.pdf", f"{PLANT}-convergence.pdf"):
        assert (gen / f).read_bytes()[:5] == b"%PDF-"
        assert rf"\includegraphics[width=0.49\linewidth]{{generated/analysis/{f}}}" in tex
    summary = decode(json.loads((gen / "analysis-summary.json").read_text()))
    assert len(summary["statistics"]["plants"][PLANT]["tests"]) == 10
    assert summary["controllers"] and summary["claims"]["all_stable"]["paper_ea_runs"] == 9


def _section() -> str:
    """``report/analysis-section.tex`` without its comments."""
    return re.sub(r"(?<!\\)%.*", "", SECTION.read_text())


def _defined(macros_tex: str, section_tex: str) -> set[str]:
    """The \\An... names the generated macros and the template define (\\newif: \\ifAn...)."""
    return (set(re.findall(r"\\providecommand\{\\(An[A-Za-z]+)\}", macros_tex))
            | set(re.findall(r"\\newif\\if(An[A-Za-z]+)", macros_tex))
            | set(re.findall(r"\\newcommand\{\\(An[A-Za-z]+)\}", section_tex)) | {"AnP"})


def _used(tex: str) -> set[str]:
    """The \\An... names ``tex`` quotes, ``\\AnOf{Name}{\\AnP}`` as ``Name`` + every plant or algorithm."""
    return {n[2:] if n.startswith("ifAn") else n for n in re.findall(r"\\((?:if)?An[A-Za-z]+)", tex)}


@pytest.mark.slow
def test_section_text_uses_only_its_own_macros(quick):
    section = _section()
    macros_tex = (quick["gen"] / "macros.tex").read_text()
    defined = _defined(macros_tex, section)
    tables = "".join((quick["gen"] / f).read_text() for f in ("controllers.tex", "stats.tex", "pairs.tex",
                                                              "figures.tex"))
    used = _used(section) | _used(tables)
    assert used and used <= defined, sorted(used - defined)
    items = {"AnPlantList": PLANT, "AnPaperEAList": "GA,ES,CA"}
    for name, value in items.items():
        assert rf"\{name}}}{{{value}}}" in macros_tex
    for name in re.findall(r"\\AnOf\{([A-Za-z]+)\}", section):
        suffixes = ["GA", "ES", "CA"] if name in ("Label", "UnstableRuns", "RunsOf") else [PLANT]
        assert {"An" + name + s for s in suffixes} <= defined, name
    # the claim paragraphs quote no number that is not a macro
    claims = section.split(r"\subsection{The paper's claims}", 1)[1]
    text = re.sub(r"\\[A-Za-z]+|\\ref\{[^}]*\}|tab:analysis-[A-Za-z]+|G\(0\)|>0 ", "", claims)
    assert not re.search(r"\d", text), re.findall(r".{20}\d.{20}", text)


@pytest.mark.slow
def test_resume_recomputes_nothing(quick):
    before = _mtimes(quick["res"] / PLANT) | _mtimes(quick["res"] / "robustness")
    proc = _run(quick["args"], quick["tmp"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"statistics: 0 computed, {N_STAT} already finished" in proc.stdout
    assert f"robustness: 0 computed, {N_ROB} cached" in proc.stdout
    after = _mtimes(quick["res"] / PLANT) | _mtimes(quick["res"] / "robustness")
    assert after == before
    assert (quick["gen"] / "macros.tex").is_file()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="no pdflatex")
def test_section_compiles(quick, tmp_path):
    (tmp_path / "generated").mkdir()
    shutil.copytree(quick["gen"], tmp_path / "generated" / "analysis")
    shutil.copy(SECTION, tmp_path / SECTION.name)
    (tmp_path / "t.tex").write_text("\n".join([
        r"\documentclass[10pt,a4paper]{article}", r"\usepackage[margin=2.2cm]{geometry}",
        r"\usepackage{amsmath,amssymb,booktabs,array,longtable,graphicx,caption}",
        r"\setlength{\tabcolsep}{4pt}", r"\begin{document}",
        r"\IfFileExists{generated/analysis/macros.tex}{\input{generated/analysis/macros.tex}"
        r"\input{analysis-section.tex}}{}",
        r"\end{document}", ""]))
    proc = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:]
    if shutil.which("pdftotext"):
        text = subprocess.run(["pdftotext", "t.pdf", "-"], cwd=tmp_path, capture_output=True, text=True).stdout
        assert "Analysis beyond the paper" in text and "CA was the most effective" in text


# ------------------------------------------------------------------ the methods' sources
def _fake_stat(plant, alg, run, J, gains):
    return {"plant": plant, "algorithm": alg, "run": run, "J": J, "gains": list(gains)}


def test_method_specs_take_paper_study_best_runs_when_present(tmp_path):
    from toolkit import Problem
    from toolkit.plants import paper
    step = Problem(PLANT).step
    g = paper.gains(PLANT, "ca")
    ours = [_fake_stat(PLANT, a, r, 100.0 + r, g + 0.01 * r) for a in ("ga", "es", "ca", "de", "cmaes")
            for r in range(2)]
    specs = {s["method"]: s for s in mod.method_specs(tmp_path / "out", [PLANT], ours, tmp_path / "none", 4)}
    assert list(specs) == ["ga", "es", "ca", "polished", "zn", "blt", "de", "cmaes", "paper_ca"]
    assert "this study" in specs["ga"]["source"] and specs["ga"]["gains"] == list(g)
    assert specs["polished"]["gains"] is None and specs["polished"]["polish_start"] == list(g)
    assert specs["paper_ca"]["gains"] == list(g)

    for a, J in (("ga", 5.0), ("es", 4.0), ("ca", 6.0)):
        for r in range(2):
            atomic_write_json(tmp_path / "paper" / PLANT / f"{a}-{r}.json", {
                "schema": STUDY_SCHEMA, "plant": PLANT, "algorithm": a, "run": r, "step": step,
                "gains": list(g * (1 + 0.001 * r)), "J": J - r, "polished_gains": list(g * 1.01),
                "J_polished": J - 2 + (a != "es") * 0.5})
    specs = {s["method"]: s for s in mod.method_specs(tmp_path / "out", [PLANT], ours, tmp_path / "paper", 4)}
    assert "paper study" in specs["ga"]["source"] and "run 1," in specs["ga"]["source"]
    assert specs["ga"]["gains"] == list(g * 1.001)
    assert specs["polished"]["gains"] == list(g * 1.01) and "ES run 0" in specs["polished"]["source"]
    assert "this study" in specs["de"]["source"]


def test_robustness_cache_key(tmp_path):
    spec = dict(out_dir=str(tmp_path), plant=PLANT, method="zn", source="x", gains=[0.1, 0.2, 0.0, -0.1, -0.2, 0.0],
                polish_start=None, polish_options={}, corners=4, corner_seed=0, threads=1)
    rec = decode(json.loads(json.dumps(encode({"schema": mod.SCHEMA, "kind": "robustness",
                                               "key": mod.robustness_key(spec)}, "string"))))
    assert mod._robustness_finished(rec, spec)
    for change in ({"corners": 8}, {"corners": "all"}, {"corner_seed": 1}, {"gains": [0.1] * 6}):
        assert not mod._robustness_finished(rec, {**spec, **change})
    assert mod._robustness_finished(rec, {**spec, "source": "another description", "threads": 2})


@pytest.mark.slow
def test_bad_plant_is_one_line_exit_2(tmp_path):
    proc = _run(["--plants", "NOPE", "--out", str(tmp_path)], tmp_path)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "NOPE" in proc.stderr


# ------------------------------------------------------------------ summarize and render on hand-written records
def _stat(plant, alg, run, J, stable=True, **kw):
    return {"kind": "statistics", "plant": plant, "algorithm": alg, "run": run, "J": J, "nyquist_stable": stable,
            "budget": 300, "seed0": 0, "step": 0.1, "nfev": 300, "message": "budget", "history": [[10, J]],
            "gains": [0.1] * 6, "wall_time": {"total": 1.0}, **kw}


def _rob(plant, method, stable=True, worst_unstable=0):
    return {"kind": "robustness", "plant": plant, "method": method, "source": "hand-written", "J": 2.0,
            "stable": stable, "agree": True, "spectral_radius": 0.9, "Lcm_db": 1.5, "gains": [0.1] * 6,
            "margins": [{"gain_margin_db": 6.0, "phase_margin_deg": 40.0}] * 2, "worst_J": 3.0,
            "worst_case_mode": "sample", "worst_case_corners": 4, "worst_case_unstable": worst_unstable,
            "worst_case_seed": 0}


def _hand_written():
    from toolkit.report.analysis import summarize
    stats = [_stat("WW", a, r, {"ga": 3.0, "es": 2.5, "ca": 2.0}[a] + 0.1 * r, stable=not (a == "ga" and r == 0))
             for a in ("ga", "es", "ca") for r in range(3)]
    stats += [_stat("WW", "cmaes", r, math.inf, stable=None, nfev=6, message="cma stopped: flat fitness",
                    options={"popsize": 6, "sigma0": 0.3}) for r in range(3)]
    rob = [_rob("WW", "ga", stable=False), _rob("WW", "ca", worst_unstable=1), _rob("WW", "zn")]
    s = summarize(stats, rob, meta={"rel": 0.2, "jobs": 1, "quick": True, "wall_time": 10.0},
                  paper_best={"WW": 2.05}, paper_sets={"WW": {"ga": True, "es": True, "ca": False}},
                  det_flips={"WW": (4, 256)}, corner_params={"WW": 8})
    return stats, rob, s


def test_summarize_is_plain_data_from_records():
    _, _, s = _hand_written()
    assert s["plants"] == ["WW"] and s["best"] == {"WW": 2.0} and s["best_src"] == {"WW": "this study's runs"}
    assert s["unstable"]["WW"]["ga"] == {"runs": 3, "unstable": 1, "unknown": 0, "below_best": 0}
    assert s["unstable"]["WW"]["cmaes"]["unknown"] == 3
    c1, c2 = s["claim1"], s["claim2"]
    assert not c1["confirmed"] and c1["unstable_paper_ea_runs"] == 1 and c1["paper_ea_runs"] == 9
    assert c1["unstable_controllers"] == [("ga", "WW")] and c1["fragile_controllers"] == [("ca", "WW")]
    assert c1["paper_sets"] == 3 and c1["paper_sets_stable"] == 2 and not c1["paper_ea_rows_stable"]
    assert c2["tested"] and not c2["confirmed"] and c2["lowest_median_on"] == ["WW"]
    assert s["cma"]["stopped"] == 3 and s["cma"]["first_generation"] == 3 and s["cma"]["median_nfev"] == {"WW": 6.0}
    assert s["corner_params"] == 8 and s["corner_modes"] == ["sample"] and s["det_flips"] == {"WW": (4, 256)}
    assert s["timing"]["statistics_units"] == 12.0 and s["timing"]["robustness_units"] == 0.0
    json.dumps(encode({k: v for k, v in s.items() if k != "meta"}))   # plain data only


def test_render_defines_every_macro_the_template_quotes(tmp_path):
    from toolkit.report.analysis import render
    stats, rob, s = _hand_written()
    summary = render(s, stats, rob, tmp_path, figures=False)
    assert set(summary["files"]) == {"macros.tex", "controllers.tex", "stats.tex", "pairs.tex", "figures.tex",
                                     "analysis-summary.json"}
    macros_tex = (tmp_path / "macros.tex").read_text()
    section = _section()
    used = _used(section) | _used("".join((tmp_path / f).read_text() for f in summary["files"] if f != "macros.tex"
                                          and f.endswith(".tex")))
    assert used <= _defined(macros_tex, section), sorted(used - _defined(macros_tex, section))
    for line in (r"\newif\ifAnStableClaim\AnStableClaimfalse", r"\newif\ifAnQuick\AnQuicktrue",
                 r"\newif\ifAnSampledCorners\AnSampledCornerstrue", r"\renewcommand{\AnCMAFirstGen}{3}",
                 r"\renewcommand{\AnFragileControllers}{1}", r"\renewcommand{\AnPlantList}{WW}"):
        assert line in macros_tex, line
    assert not re.search(r"\\renewcommand\{\\An[A-Za-z]+\}\{[^}]*\b(the|of|and|is)\b", macros_tex)  # no prose
    assert summary["claims"]["all_stable"] == {"confirmed": False, "unstable_paper_ea_runs": 1, "paper_ea_runs": 9,
                                               "fragile_controllers": 1, "unstable_controllers": 1}


@pytest.mark.slow
def test_report_computes_nothing(quick, tmp_path, forbid_computing):
    """generate() only reads the stores (the report-inputs phase included); without them it says what to run."""
    from toolkit.report.analysis import generate
    from toolkit.study.analysis_inputs import INPUTS_FILE
    generate(quick["res"], tmp_path / "g", paper_results=quick["tmp"] / "no-paper-study")
    for name in ("macros.tex", "controllers.tex", f"{PLANT}-box.pdf"):
        assert (tmp_path / "g" / name).read_bytes() == (quick["gen"] / name).read_bytes(), name
    res = tmp_path / "res"
    shutil.copytree(quick["res"], res)
    (res / INPUTS_FILE).unlink()
    with pytest.raises(FileNotFoundError, match="run the study again"):
        generate(res, tmp_path / "g2", paper_results=quick["tmp"] / "no-paper-study", figures=False)
