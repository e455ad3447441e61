"""The n x n study and its report section, end to end on a hand-written 3x3 plant file (quick settings)."""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from toolkit import PlantError, Problem, default_step, load_plant
from toolkit.report.latex import fmt
from toolkit.study import load_results, plant_digest
from toolkit.study.tuning_study import finished as _finished

ROOT = Path(__file__).resolve().parents[2]
SECTION = ROOT / "report" / "nxn-section.tex"
#: The generated tables and figure environments, in the order the section inputs them.
TABLES = ("plants", "rga", "pairing", "steps", "accuracy", "steady", "costs", "gains", "stability", "figures")

#: A plant that is in no catalogue: three loops, delays that are no catalogue plant's, one second-order
#: element per row, a positive-definite-ish interaction (all pairings but one acceptable).
PLANT = """\
# hand-written for tests/report/test_nxn.py
name = "Hand-written 3x3 test plant"
time_unit = "min"
horizon = 70.0
inputs = ["feed", "reflux", "steam"]
outputs = ["x_1", "x_2", "T_3"]
gain = [
    [1.4, -0.45, 0.2],
    [0.35, 1.1, -0.3],
    [-0.25, 0.4, 0.9],
]
delay = [
    [1.15, 2.35, 1.6],
    [3.05, 1.0, 2.7],
    [1.45, 1.85, 1.2],
]
lags = [
    [6.5, 8.0, [5.0, 3.0]],
    [7.0, [4.5, 2.0], 9.5],
    [10.0, 6.0, 5.5],
]
"""
KEY = "hand-3x3"  # from the file name "hand 3x3.toml" (no key in the file)


def _nxn():
    return importlib.import_module("toolkit.cli.studies.nxn")


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = _nxn().main(argv)
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    base = tmp_path_factory.mktemp("nxn")
    plant = base / "hand 3x3.toml"
    plant.write_text(PLANT)
    out, gen = base / "res", base / "generated"
    argv = ["--quick", "--plants", str(plant), "--jobs", "1", "--out", str(out), "--report-dir", str(gen)]
    rc, stdout, stderr = _run(argv)
    assert rc == 0, stderr
    return {"base": base, "plant": plant, "out": out, "gen": gen, "argv": argv, "stdout": stdout}


# ------------------------------------------------------------------ the study
@pytest.mark.slow
def test_results_written_and_keyed_by_safe_name(study):
    out = study["out"]
    files = sorted(p.name for p in (out / KEY).glob("*.json"))
    assert files == ["ca-0.json", "es-0.json", "ga-0.json"]
    assert not list(out.rglob(".*.tmp"))
    recs = load_results(out)
    assert len(recs) == 3 and {r["plant"] for r in recs} == {KEY}
    digest = plant_digest(load_plant(study["plant"]))
    for r in recs:
        assert r["plant_source"] == str(study["plant"].resolve()) and r["plant_digest"] == digest
        assert r["budget"] == 300 and r["step"] == default_step(load_plant(study["plant"]))
        assert r["J_polished"] <= r["J"]
    meta = json.loads((out / "study.json").read_text())
    assert meta["study"] == "nxn" and meta["plants"] == [KEY] and meta["quick"] is True
    assert f"[3/3] {KEY} ca run 0: J = " in study["stdout"]
    # an edited plant file is another plant: its units are no longer finished
    spec = {k: recs[0][k] for k in ("plant", "algorithm", "run", "budget", "seed", "step")}
    spec.update(polish_options=recs[0]["polish_options"], plant_digest=digest)
    assert _finished(recs[0], spec)
    assert not _finished(recs[0], {**spec, "plant_digest": "0" * 16})


def _table_rows(tex: str, label: str) -> list[list[str]]:
    block = tex.split(rf"\label{{{label}}}", 1)[1].split(r"\end{table}", 1)[0]
    body = block.split(r"\midrule", 1)[1].split(r"\bottomrule", 1)[0]
    return [[c.strip() for c in line.rsplit(r"\\", 1)[0].split("&")]
            for line in body.splitlines() if line.strip().endswith(r"\\")]


def _generated(gen: Path) -> str:
    """The tables and figure environments the section inputs (everything but the macros)."""
    return "\n".join((gen / f"{name}.tex").read_text() for name in TABLES)


def _section() -> str:
    """``report/nxn-section.tex`` without its comments."""
    return re.sub(r"(?<!\\)%.*", "", SECTION.read_text())


@pytest.mark.slow
def test_section_tables_and_figures(study):
    gen = study["gen"] / "nxn"
    tex = _generated(gen)
    assert r"\section{Larger plants}" in SECTION.read_text()
    for name in TABLES:
        assert rf"\input{{generated/nxn/{name}.tex}}" in SECTION.read_text(), name
    for label in ("tab:nxn-plants", "tab:nxn-rga", "tab:nxn-pairing", "tab:nxn-steps", "tab:nxn-accuracy",
                  "tab:nxn-j", f"tab:nxn-gains-{KEY}", "tab:nxn-stability", f"fig:nxn-response-{KEY}",
                  "fig:nxn-convergence"):
        assert rf"\label{{{label}}}" in tex, label
    for name in (f"{KEY}-response.pdf", f"{KEY}-convergence.pdf"):
        assert (gen / name).read_bytes().startswith(b"%PDF"), name
        assert f"generated/nxn/{name}" in tex
    recs = load_results(study["out"])
    summary = json.loads((gen / "summary.json").read_text())
    Jopt = min(r["J_polished"] for r in recs)
    assert summary["plants"][KEY]["optimum"]["J"] == Jopt
    rows = _table_rows(tex, "tab:nxn-j")
    assert [r[1] for r in rows[:3]] == ["GA", "ES", "CA"]
    assert rows[3][-1] == fmt(Jopt, 4)  # the polished optimum row
    # the gains table: 3 loops x (GA, ES, CA, polished, BLT)
    g = _table_rows(tex, f"tab:nxn-gains-{KEY}")
    assert len(g) == 15 and g[3][1] == "Polished"
    opt = summary["plants"][KEY]["optimum"]["gains"]
    assert g[3][2:] == [fmt(v, 6) for v in opt[:3]]
    # accuracy at the polished optimum: J(h), J(h/2), J(h/4) and the extrapolated limit
    acc = _table_rows(tex, "tab:nxn-accuracy")[0]
    conv = summary["checks"][KEY]["convergence"]
    assert acc[0] == KEY and float(acc[1]) == conv["step"] and acc[2] == fmt(conv["J"][0], 4)
    assert abs(conv["J"][0] / conv["J_limit"] - 1) < 2e-3
    # stability of every unit's polished controller and BLT (and the optimum's EA point only if it is unstable)
    st = _table_rows(tex, "tab:nxn-stability")
    assert len(st) == 3 + 1 and st[-1][1] == "BLT PI"
    assert [r[1].split(" (= ")[0] for r in st[:3]] == ["GA run 0, polished", "ES run 0, polished",
                                                       "CA run 0, polished"]
    ctrls = summary["checks"][KEY]["controllers"]
    best = next(c for c in ctrls if c["kind"] == "polished" and c["J"] == Jopt)
    assert best["stability"]["stable"] and best["stability"]["agree"]
    assert ctrls[-1]["stability"]["stable"]  # BLT is a stabilizing tuning
    # pairing: the diagonal is acceptable and recommended on this plant
    pr = _table_rows(tex, "tab:nxn-pairing")[0]
    assert pr[0] == KEY and pr[4] == "yes" and pr[5] == "diagonal"


def _defined(macros_tex: str, section_tex: str) -> set[str]:
    """The \\Nxn... names the generated macros and the template define (\\newif: \\ifNxn...)."""
    return (set(re.findall(r"\\providecommand\{\\(Nxn[A-Za-z]+)\}", macros_tex))
            | set(re.findall(r"\\newif\\if(Nxn[A-Za-z]+)", macros_tex))
            | set(re.findall(r"\\newcommand\{\\(Nxn[A-Za-z]+)\}", section_tex)) | {"NxnP"})


def _used(tex: str, suffixes) -> set[str]:
    """The \\Nxn... names ``tex`` quotes, ``\\NxnOf{Name}{\\NxnP}`` as ``Name`` + every plant's suffix."""
    names = {n[2:] if n.startswith("ifNxn") else n for n in re.findall(r"\\((?:if)?Nxn[A-Za-z]+)", tex)}
    return names | {f"Nxn{n}{p}" for n in re.findall(r"\\NxnOf\{([A-Za-z]+)\}", tex) for p in suffixes}


def _check_macros(gen: Path):
    """Every macro the template and the generated files quote is defined; no macro holds prose."""
    macros_tex = (gen / "macros.tex").read_text()
    suffixes = re.search(r"\\renewcommand\{\\NxnPlantList\}\{([A-Za-z,]*)\}", macros_tex).group(1).split(",")
    section = _section()
    used = _used(section, suffixes) | _used(_generated(gen), suffixes)
    defined = _defined(macros_tex, section)
    assert used <= defined, sorted(used - defined)
    assert not re.search(r"\\renewcommand\{\\Nxn[A-Za-z]+\}\{[^}]*\b(the|of|and|is|none)\b", macros_tex)
    return macros_tex


@pytest.mark.slow
def test_text_quotes_numbers_by_macro_only(study):
    _check_macros(study["gen"] / "nxn")
    # prose: outside the loops' machinery and the center box, no digit is typed by hand
    prose = re.sub(r"\\makeatletter.*?\\makeatother|\\begin\{center\}.*?\\end\{center\}", "", _section(),
                   flags=re.S)
    prose = re.sub(r"\\(ref|label|input)(\[[^]]*\])?\{[^}]*\}", "", prose)
    prose = re.sub(r"\\(ifnum|ifcase)\\Nxn(Of\{[A-Za-z]+\}\{\\NxnP\}|[A-Za-z]+)[=>]?\d?", "", prose)
    prose = re.sub(r"#\d", "", prose)
    allowed = ("$t = 0$", "$L_{cm} = 2n$", "1-2-5", "$10^3/t_{\\min}", "$1/h$", "[0, T]", "(0)", "> 0", "^2",
               "$\\pi/8$")
    for a in allowed:
        prose = prose.replace(a, "")
    assert not re.findall(r".{0,30}\d.{0,30}", prose)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex not installed")
def test_section_compiles(study, tmp_path):
    shutil.copytree(study["gen"], tmp_path / "generated")
    shutil.copy(SECTION, tmp_path / SECTION.name)
    doc = "\n".join([r"\documentclass{article}", r"\usepackage[margin=2cm]{geometry}",
                     r"\usepackage{amsmath,amssymb,booktabs,array,longtable,graphicx,caption}",
                     r"\begin{document}", r"\IfFileExists{generated/nxn/macros.tex}{\input{generated/nxn/macros.tex}"
                     r"\input{nxn-section.tex}}{}", r"\end{document}", ""])
    (tmp_path / "t.tex").write_text(doc)
    r = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:]
    assert (tmp_path / "t.pdf").read_bytes().startswith(b"%PDF")


# ------------------------------------------------------------------ summarize / render
def _inputs(study):
    """:func:`toolkit.report.nxn.summarize`'s inputs from the quick study's stores."""
    from toolkit.report.nxn import _advice, _entries
    from toolkit.study import read_unit
    from toolkit.study.nxn_checks import read_checks, select_records, study_plant
    out = study["out"]
    meta = read_unit(out / "study.json")
    records = select_records(load_results(out), meta)
    keys, entries = _entries(records)
    plant = study_plant(KEY, records, meta)[0]
    checks = read_checks(out, keys, {KEY: plant}, entries, {KEY: records})
    return records, meta, plant, checks, _advice(plant)


@pytest.mark.slow
def test_summarize_is_plain_data(study):
    from toolkit.report.nxn import summarize
    from toolkit.study.store import encode
    records, meta, plant, checks, adv = _inputs(study)
    s = summarize(records, meta, plants={KEY: plant}, checks=checks, advice={KEY: adv})
    assert s["keys"] == [KEY] and s["macros"] == {KEY: "handThreexThree"} and s["quick"]
    f = s["facts"][KEY]
    assert f["num_polished"] == 3 and f["num_checked"] == 4 and f["recommended"] == 1 and f["diag_ok"]
    assert f["opt_stable"] and not f["opt_growing"] and f["tracks"] and not f["coarse"] and not f["grid_capped"]
    assert s["num_polished"] == 3 and s["max_err_plant"] == KEY and s["coarse"] == []
    json.dumps(encode({k: v for k, v in s.items() if k not in ("meta", "checks")}))  # plain data


def _section_text(tmp_path):
    """The section compiled from ``tmp_path/nxn`` (moved to ``generated/nxn``) as one line of text; None
    without pdflatex or pdftotext."""
    if shutil.which("pdflatex") is None or shutil.which("pdftotext") is None:
        return None
    shutil.copy(SECTION, tmp_path / SECTION.name)
    (tmp_path / "generated").mkdir()
    (tmp_path / "nxn").rename(tmp_path / "generated" / "nxn")
    (tmp_path / "t.tex").write_text("\n".join([
        r"\documentclass{article}", r"\usepackage[margin=2cm]{geometry}",
        r"\usepackage{amsmath,amssymb,booktabs,array,longtable,graphicx,caption}",
        # no float at the top or bottom of a page and no page number: nothing lands inside a paragraph's text
        r"\pagestyle{empty}\setcounter{topnumber}{0}\setcounter{bottomnumber}{0}", r"\begin{document}",
        r"\input{generated/nxn/macros.tex}\input{nxn-section.tex}", r"\end{document}", ""]))
    r = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:]
    text = " ".join(subprocess.run(["pdftotext", "t.pdf", "-"], cwd=tmp_path, capture_output=True,
                                   text=True).stdout.split())
    return text.replace("- ", "-")  # a line broken at a hyphen of a plant key


def _assert_rendered(tmp_path, macro_lines, phrases):
    """``tmp_path/nxn``'s macros define every quoted macro and hold ``macro_lines``; the compiled section
    says ``phrases``. Returns its text (None without pdflatex)."""
    macros_tex = _check_macros(tmp_path / "nxn")
    for line in macro_lines:
        assert line in macros_tex, line
    text = _section_text(tmp_path)
    for phrase in () if text is None else phrases:
        assert phrase in text, phrase
    return text


@pytest.mark.slow
def test_render_variants_define_every_macro(study, tmp_path):
    """Two plants, the second with every branch the quick study does not reach: the optimum unstable
    and growing with a wrong-sign integral gain, the Nyquist and BLT grids capped, an output not
    tracked, no acceptable pairing; a full study."""
    import copy

    from toolkit.report.nxn import render, summarize
    records, meta, plant, checks, adv = _inputs(study)
    other = f"{KEY}-b"
    recs_b = [dict(copy.deepcopy(r), plant=other) for r in records]
    best = min(recs_b, key=lambda r: r["J_polished"])
    best["polished_gains"][1] = -abs(best["polished_gains"][1]) or -1.0  # g_11(0) = 1.4 > 0
    c = copy.deepcopy(checks[KEY])
    for x in c["controllers"]:
        if x["kind"] == "polished" and x["algorithm"] == best["algorithm"] and x["run"] == best["run"]:
            x["stability"].update(stable=False, spectral_radius=1.001, sampled_stable=False)
    c["grid_cap"], c["blt"]["w_max"] = 50.0, 20.0
    c["response"].update(max_err_end=0.8, y_end=[0.2, 1.0, 1.0])
    adv_b = dict(copy.deepcopy(adv), recommended=None)
    s = summarize(records + recs_b, {**meta, "quick": False}, plants={KEY: plant, other: plant},
                  checks={KEY: checks[KEY], other: c}, advice={KEY: adv, other: adv_b})
    f = s["facts"][other]
    assert (not f["opt_stable"] and f["opt_growing"] and f["wrong_sign_loops"] == [1] and f["grid_capped"]
            and f["blt_capped"] and f["untracked"] == [1] and not f["tracks"] and f["recommended"] == 0)
    summary = render(s, records + recs_b, {KEY: plant, other: plant}, tmp_path / "nxn", figures=False)
    assert set(summary["files"]) == {f"{n}.tex" for n in TABLES} | {"macros.tex", "summary.json"}
    text = _assert_rendered(
        tmp_path,
        (r"\renewcommand{\NxnPlantList}{handThreexThree,handThreexThreeb}",
         r"\renewcommand{\NxnOptGrowinghandThreexThreeb}{1}", r"\renewcommand{\NxnRecStatehandThreexThreeb}{0}",
         r"\renewcommand{\NxnTrackshandThreexThreeb}{0}", r"\renewcommand{\NxnGridCappedhandThreexThreeb}{1}",
         r"\renewcommand{\NxnWrongSignLoopshandThreexThreeb}{1}", r"\newif\ifNxnQuick\NxnQuickfalse"),
        (f"On {other}, ", "polished controllers are unstable (the polished optimum among them). "
         "Its sampled loop has", "the integral gain of loop(s) 1 has the sign opposite",
         f"For {other} the BLT frequency grid is capped", f"For {other} the default Nyquist grid",
         f"On {other} the polished optimum does not track", "the screen recommends no pairing",
         "the screen recommends the diagonal", "The gains are in Tables", "nxn.py, full)"))
    if text is None:
        return
    assert "Quick study" not in text and f"On {KEY} the polished optimum does not track" not in text


@pytest.mark.slow
def test_unverified_catalogue_plants_are_labelled(study, tmp_path):
    """A plant keyed as an unverified catalogue entry (TY) is marked in every table, figure and the
    section's text, from toolkit.verification; a verified one (OLMR) and a plant file are not."""
    import copy

    import toolkit
    from toolkit.report.nxn import render, summarize
    records, meta, plant, checks, adv = _inputs(study)
    keys = ("OLMR", "TY")
    recs = [dict(copy.deepcopy(r), plant=k) for k in keys for r in records]
    s = summarize(records + recs, {**meta, "quick": False}, plants={k: plant for k in (KEY, *keys)},
                  checks={k: checks[KEY] for k in (KEY, *keys)}, advice={k: adv for k in (KEY, *keys)},
                  sources={KEY: str(study["plant"])})
    assert [s["data"][k]["state"] for k in (KEY, *keys)] == [2, 1, 0]
    assert s["catalogue_data"]["unverified"] == [k for k in toolkit.plant_names()
                                                 if not toolkit.verification(k).verified] == ["TY", "A1"]
    assert s["catalogue_data"]["fingerprint"] == ["WB", "OLMR"]
    summary = render(s, records + recs, {k: plant for k in (KEY, *keys)}, tmp_path / "nxn", figures=False)
    assert summary["data"]["TY"]["verified"] is False and summary["data"]["OLMR"]["checks"] == ["fingerprint"]
    gen = tmp_path / "nxn"
    mark = r"TY$^{\dagger}$"
    for name in ("plants", "rga", "pairing", "steps", "accuracy", "steady", "costs", "gains", "stability"):
        tex = (gen / f"{name}.tex").read_text()
        assert mark in tex and r"Unverified plant data (TY)" in tex, name
        assert "OLMR$^" not in tex and f"{KEY}$^" not in tex, name
    _assert_rendered(
        tmp_path,
        (r"\renewcommand{\NxnDataStateTY}{0}", r"\renewcommand{\NxnDataStateOLMR}{1}",
         r"\renewcommand{\NxnDataFingerprintOLMR}{1}", r"\renewcommand{\NxnBltFPubOLMR}{2.15}",
         r"\renewcommand{\NxnCatUnverified}{TY, A1}", r"\renewcommand{\NxnNumUnverified}{1}"),
        ("The matrices of TY, A1 are unverified", f"{KEY} is read from a plant file",
         "OLMR is checked by its fingerprint", "TY is unverified", "published by Luyben (1986)"))


# ------------------------------------------------------------------ accuracy of the cost
@pytest.mark.slow
def test_default_step_matches_fine_c_reference(study):
    """J at the default step against the independent plain-C loop at h/16, for stabilizing gains."""
    from toolkit.analysis.classical import blt
    from toolkit.loop.graph import SampledLoop
    from toolkit.testing.cloop import CLoop
    plant = load_plant(study["plant"])
    h, T = default_step(plant), plant.horizon
    prob = Problem(plant)
    assert prob.step == h
    ref = CLoop(SampledLoop(plant, h / 16, T))
    summary = json.loads((study["gen"] / "nxn" / "summary.json").read_text())
    gain_sets = {"BLT": np.asarray(blt(plant)["gains"]),
                 "polished": np.asarray(summary["plants"][KEY]["optimum"]["gains"])}
    for name, g in gain_sets.items():
        J = prob.cost(g)
        Jref = ref(g)[0]
        assert np.isfinite(J) and abs(J / Jref - 1) < 2e-3, (name, J, Jref)


# ------------------------------------------------------------------ resume
@pytest.mark.slow
def test_resume_recomputes_nothing(study):
    out = study["out"]
    files = sorted(out.rglob("*.json"))
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in files}
    gen_before = {p.name: p.read_bytes() for p in (study["gen"] / "nxn").glob("*.tex")}
    rc, stdout, stderr = _run(study["argv"])
    assert rc == 0, stderr
    assert stdout.count("already done") == 3 and "0 computed and 3 already finished" in stdout
    assert "checks: 0 computed" in stdout and "check hand-3x3" not in stdout
    for p in files:
        if p.name == "study.json":
            continue
        assert (p.stat().st_mtime_ns, p.read_bytes()) == before[p], p  # units and checks.json untouched
    meta = json.loads((out / "study.json").read_text())
    assert meta["wall_time"] == json.loads(before[out / "study.json"][1])["wall_time"]
    assert {p.name: p.read_bytes() for p in (study["gen"] / "nxn").glob("*.tex")} == gen_before


# ------------------------------------------------------------------ plants and arguments
def test_plant_names(tmp_path):
    nxn = _nxn()
    assert nxn.safe_name("my plant (v2).toml") == "my-plant-v2-toml" and nxn.safe_name("__") == "plant"
    # a file holding exactly a catalogue plant is that plant
    specs = nxn.resolve_plants([str(ROOT / "toolkit" / "plants" / "olmr.toml"), "ty"])
    assert [(s.key, s.source) for s in specs] == [("OLMR", None), ("TY", None)]
    # a different plant under a catalogue key gets a suffix; the file name is used without a key
    text = (ROOT / "toolkit" / "plants" / "olmr.toml").read_text().replace("0.66, -0.61", "0.7, -0.61")
    (tmp_path / "olmr-edited.toml").write_text(text)
    (tmp_path / "tyreus.toml").write_text(PLANT)
    specs = nxn.resolve_plants([str(tmp_path / "olmr-edited.toml"), str(tmp_path / "tyreus.toml"), "OLMR"])
    assert [s.key for s in specs] == ["OLMR-2", "tyreus-2", "OLMR"]
    assert specs[0].source == str((tmp_path / "olmr-edited.toml").resolve())
    assert nxn.study_steps(specs, {"OLMR-2": 0.1}) == {"OLMR-2": 0.1, "tyreus-2": 0.05, "OLMR": 0.05}
    assert nxn.study_steps(specs[2:]) == {"OLMR": nxn.STUDY_STEPS["OLMR"]}
    (tmp_path / "nohorizon.toml").write_text(PLANT.replace("horizon = 70.0\n", ""))
    with pytest.raises(PlantError, match=r"no 'horizon'.*horizon = 67"):
        nxn.resolve_plants([str(tmp_path / "nohorizon.toml")])


@pytest.mark.parametrize("args", [["--plants", "nonexistent.toml"], ["--plants", "XX"], ["--step", "TY=abc"],
                                  ["--step", "ZZ=0.1"], ["--runs", "0"], ["--algorithms", "pso"]])
def test_bad_arguments_one_line_exit_2(args, tmp_path):
    rc, stdout, stderr = _run([*args, "--out", str(tmp_path / "res"), "--no-report"])
    assert rc == 2 and stdout == ""
    assert len(stderr.strip().splitlines()) == 1 and "error" in stderr
    assert not (tmp_path / "res").exists()


@pytest.mark.slow
def test_capped_frequency_grid_agrees(study):
    """The grid cap used for plants with huge Nyquist grids (A1) changes neither BLT nor a verdict."""
    from toolkit.study.nxn_checks import blt_reference, nyquist_cap, stability
    plant = load_plant(study["plant"])
    assert nyquist_cap(plant) is None and nyquist_cap(plant, 8000) is not None
    full, capped = blt_reference(plant), blt_reference(plant, max_points=8000)
    assert capped["w_max"] == nyquist_cap(plant, 8000)
    assert abs(capped["F"] / full["F"] - 1) < 1e-6
    prob = Problem(plant)
    a, b = stability(prob, full["gains"]), stability(prob, full["gains"], max_points=8000)
    assert a["stable"] and b["stable"] and b["grid_capped"] and not a["grid_capped"]
    assert a["spectral_radius"] == b["spectral_radius"] and a["encirclements"] == b["encirclements"] == 0


@pytest.mark.slow
def test_report_computes_nothing(study, tmp_path, forbid_computing):
    """generate() draws the response figure from the stored trajectories; without them it says what to run."""
    from toolkit.report.nxn import generate
    from toolkit.study.responses import RESPONSES_FILE
    generate(study["out"], tmp_path / "g")
    names = sorted(p.name for p in (study["gen"] / "nxn").iterdir() if p.name != "summary.json")
    assert {"macros.tex", f"{KEY}-response.pdf", f"{KEY}-convergence.pdf"} <= set(names)
    for name in names:
        assert (tmp_path / "g" / "nxn" / name).read_bytes() == (study["gen"] / "nxn" / name).read_bytes(), name
    res = tmp_path / "res"
    shutil.copytree(study["out"], res)
    (res / RESPONSES_FILE).unlink()
    with pytest.raises(FileNotFoundError, match="run the study again"):
        generate(res, tmp_path / "g2")
