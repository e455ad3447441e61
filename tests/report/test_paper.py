"""The generated report: paper data, tables, figures, numbers.tex, summaries (and LaTeX, if installed)."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from toolkit.plants import paper
from toolkit.report.latex import DAGGER, fmt
from toolkit.report.paper import generate
from toolkit.study import atomic_write_json, load_results, run_study
from toolkit.study.paper_inputs import INPUTS_FILE, run_paper_inputs
from toolkit.study.engineering import ENGINEERING_FILE, run_engineering
from toolkit.study.tabulated import ROB_CORNERS_QUICK, ROB_FILE, run_robustness

ROOT = Path(__file__).resolve().parents[2]
PLANTS = ["WB", "WW"]


# ------------------------------------------------------------------ paper data
def test_paper_data_complete_and_exact():
    assert paper.PLANTS == ("WB", "VL", "WW", "OR") and paper.ALGORITHMS == ("ga", "es", "ca")
    assert sum(len(v) for v in paper.GAINS.values()) == 12
    assert all(len(g) == 6 for v in paper.GAINS.values() for g in v.values())
    assert paper.GAINS["WB"]["ga"] == (0.252294, 0.001602, 0.252587, -0.25612, -0.01075, -0.52361)
    assert paper.GAINS["OR"]["ca"] == (0.65208, 0.241827, -0.01971, 0.25331, 0.144433, 0.053634)
    assert paper.GAINS["WW"]["es"][3:] == (-5.58605, -0.05802, 0.002066)
    assert paper.TABLE3["WW"]["ga"] == (22386.76045, 27.45458538)
    assert paper.TABLE3["OR"]["es"] == (2.180784464, 0.00223164)
    assert paper.rga("WW").tolist() == [[2.6875, -1.6875], [-1.6875, 2.6875]]
    for p in paper.PLANTS:  # every RGA row and column of a 2x2 sums to one
        assert np.allclose(paper.rga(p).sum(axis=0), 1, atol=1e-4)


def test_our_rga_matches_paper_equations():
    from toolkit import load_plant
    for p in paper.PLANTS:
        assert np.allclose(load_plant(p).rga(), paper.rga(p), atol=6e-5)


# ------------------------------------------------------------------ a generated report
@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    base = tmp_path_factory.mktemp("rep")
    out = base / "results"
    run_study(out, PLANTS, ["ga", "es", "ca"], runs=2, budget=60, seed0=0, polish_options={"max_iter": 3})
    run_robustness(out, corners=ROB_CORNERS_QUICK)
    run_paper_inputs(out)
    run_engineering(out)
    gen = base / "generated"
    summary = generate(out, gen, meta={"wall_time": 12.5, "jobs": 1, "quick": True})
    return base, gen, summary


def _rows(tex: str) -> list[list[str]]:
    body = tex.split(r"\midrule", 1)[1].split(r"\bottomrule", 1)[0]
    rows = []
    for line in body.splitlines():
        line = line.strip()
        if line.endswith(r"\\") or line.endswith(r"\\[6pt]"):
            rows.append([c.strip() for c in line.rsplit(r"\\", 1)[0].split("&")])
    return rows


@pytest.mark.slow
def test_files_written(generated):
    _, gen, summary = generated
    for name in ("table1.tex", "table2.tex", "table3.tex", "rga.tex", "fidelity.tex", "runs.tex", "plants.tex",
                 "settings.tex", "figures.tex", "numbers.tex", "summary.json", "summary.csv", "robustness.tex"):
        assert (gen / name).stat().st_size > 0, name
        assert name in summary["files"]
    assert not list(gen.glob(".*.tmp"))


@pytest.mark.slow
def test_gain_tables_rows(generated):
    _, gen, _ = generated
    for loop in (1, 2):
        rows = _rows((gen / f"table{loop}.tex").read_text())
        assert len(rows) == 2 * 4
        assert [r[1].replace(DAGGER, "") for r in rows] == ["GA", "ES", "CA", "Polished"] * 2
        assert rows[0][0] == "Wood and Berry" and rows[4][0] == "Wardle and Wood"
        assert all(len(r) == 8 for r in rows)
        # the paper's gains as printed, e.g. Table I WB GA Kp1 = 0.252294, Table II WB GA Kp2 = -0.25612
        want = "$0.252294$" if loop == 1 else "$-0.25612$"
        assert rows[0][5].startswith(want)
        assert rows[3][5:] == [r"\textemdash"] * 3  # no paper value for the polished optimum
        for r in rows:  # our gains: fixed 6 decimals (aligned)
            for c in r[2:5]:
                assert re.fullmatch(r"\$-?\d+\.\d{6}\$", c), c


@pytest.mark.slow
def test_table3_rows(generated):
    _, gen, summary = generated
    rows = _rows((gen / "table3.tex").read_text())
    assert len(rows) == 6 and [r[1] for r in rows] == ["GA", "ES", "CA"] * 2
    assert all(len(r) == 9 for r in rows)
    assert rows[0][6] == fmt(paper.j_mean("WB", "ga"), 5)  # paper mean beside ours
    st = summary["plants"]["WB"]["algorithms"]["ga"]
    assert st["runs"] == 2 and st["paper_mean"] == paper.j_mean("WB", "ga")
    assert st["rel_mean_pct"] == pytest.approx(100 * (st["mean"] - st["paper_mean"]) / st["paper_mean"])


@pytest.mark.slow
def test_fidelity_and_rga_tables(generated):
    _, gen, summary = generated
    rows = _rows((gen / "fidelity.tex").read_text())
    assert len(rows) == 6 and rows[0][0] == "Wood and Berry" and rows[3][0] == "Wardle and Wood"
    fid = summary["fidelity"]
    assert set(fid) == set(PLANTS)
    for p in PLANTS:
        for a in paper.ALGORITHMS:  # the paper's gains reproduce its Table III level
            assert abs(fid[p][a] / paper.j_mean(p, a) - 1) < 0.02
    rga_rows = _rows((gen / "rga.tex").read_text())
    assert [r[1] for r in rga_rows] == ["this study", "paper, eq.~(7)", "this study", "paper, eq.~(9)"]


@pytest.mark.slow
def test_runs_and_plants_tables(generated):
    _, gen, _ = generated
    runs = (gen / "runs.tex").read_text()
    assert runs.count(r" \\") == 12 + 2  # 12 units, 2 header rows
    assert _rows((gen / "plants.tex").read_text())[1][0] == "Wardle and Wood (WW)"


@pytest.mark.slow
def test_settings_table_and_numbers_name_the_recorded_ipopt(generated, tmp_path):
    base, gen, _ = generated
    recs = load_results(base / "results")
    ver, ls = recs[0]["versions"]["ipopt"], recs[0]["versions"]["ipopt_linear_solver"]
    rows = {r[0]: r[1] for r in _rows((gen / "settings.tex").read_text())}
    assert rows["Ipopt"] == ver and rows["Ipopt linear solver"] == ls
    assert _macros(gen)["IpoptVersion"] == ver and _macros(gen)["IpoptLinearSolver"] == ls
    # read from the records, not asked of this process's Ipopt
    out = tmp_path / "results"
    shutil.copytree(base / "results", out)
    for f in out.glob("*/*.json"):
        rec = json.loads(f.read_text())
        rec["versions"].update(ipopt="9.9.9", ipopt_linear_solver="ma57")
        f.write_text(json.dumps(rec))
    generate(out, tmp_path / "gen", meta={"wall_time": 1.0, "jobs": 1, "quick": True})
    rows = {r[0]: r[1] for r in _rows((tmp_path / "gen" / "settings.tex").read_text())}
    assert rows["Ipopt"] == "9.9.9" and rows["Ipopt linear solver"] == "ma57"


@pytest.mark.slow
def test_figures_are_pdf(generated):
    _, gen, _ = generated
    for p in PLANTS:
        for kind in ("response", "interaction"):
            f = gen / f"{p}-{kind}.pdf"
            data = f.read_bytes()
            assert data.startswith(b"%PDF") and len(data) > 5000
        assert f"generated/{p}-response.pdf" in (gen / "response-figures.tex").read_text()
    for name in ("convergence.pdf", "frequency.pdf"):  # one figure for all plants, one legend
        assert (gen / name).read_bytes().startswith(b"%PDF")


def _macros(gen) -> dict[str, str]:
    text = (gen / "numbers.tex").read_text()
    return dict(re.findall(r"\\renewcommand\{\\([A-Za-z]+)\}\{(.*)\}$", text, flags=re.M))


@pytest.mark.slow
def test_numbers_tex(generated):
    _, gen, summary = generated
    m = _macros(gen)
    assert m["Runs"] == "2" and m["Budget"] == "60" and m["NumUnits"] == "12" and m["NumPlants"] == "2"
    assert m["WallTime"] == r"\ensuremath{12.5}"
    assert m["StudyKind"] == "quick"
    assert m["LowestMeanAlgWB"] in ("GA", "ES", "CA")
    opt = summary["plants"]["WB"]["optimum"]  # marked when no WB run ended stable (budget 60)
    assert m["JpolWB"] == fmt(opt["J"], 5, math_mode=False) + (r"\ensuremath{^\dagger}" if opt["stable"] is False
                                                               else "")
    assert m["JpolVL"] == r"\textemdash"  # a plant not in the study is still defined
    assert m["PaperCountLowestMeanCA"] == "4"
    assert r"\quickstudytrue" in (gen / "numbers.tex").read_text()


@pytest.mark.slow
def test_report_tex_uses_only_defined_macros(generated):
    _, gen, _ = generated
    defined = set(_macros(gen))
    tex = (ROOT / "report" / "report.tex").read_text()
    own = set(re.findall(r"\\newcommand\{\\([A-Za-z]+)\}", tex))
    latex = {"Delta", "LaTeX", "TeX", "IfFileExists"}  # LaTeX built-ins
    used = {name for name in re.findall(r"\\([A-Z][A-Za-z]*)", tex)} - own - latex
    assert used, "report.tex quotes no generated numbers"
    assert used <= defined, sorted(used - defined)
    # the conclusions type no digits by hand
    concl = tex.split(r"\section{Conclusions}", 1)[1].split(r"\appendix", 1)[0]
    assert not re.search(r"(?<![\\{a-zA-Z])\d", concl.replace("10^{-6}", ""))


@pytest.mark.slow
def test_summary_files(generated):
    _, gen, summary = generated
    js = json.loads((gen / "summary.json").read_text())
    assert js["order"] == PLANTS and set(js["plants"]) == set(PLANTS)
    rows = list(csv.DictReader((gen / "summary.csv").open()))
    assert len(rows) == 12 and {r["plant"] for r in rows} == set(PLANTS)
    assert float(rows[0]["J_polished"]) <= float(rows[0]["J"])


@pytest.mark.slow
def test_generate_is_deterministic(generated, tmp_path):
    base, gen, _ = generated
    again = tmp_path / "g"
    generate(base / "results", again, meta={"wall_time": 12.5, "jobs": 1, "quick": True}, figures=False)
    for name in ("table1.tex", "table3.tex", "numbers.tex", "fidelity.tex", "summary.csv"):
        assert (again / name).read_text() == (gen / name).read_text(), name


@pytest.mark.slow
def test_figures_drawn_on_an_executor_are_the_same_files(generated, tmp_path):
    """The study's workers may draw the figures (each into a folder of its own, its bytes
    written here): every generated file, PDFs included, is the same as drawn in this process."""
    import concurrent.futures as cf
    import multiprocessing
    base, gen, summary = generated
    again = tmp_path / "g"
    with cf.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as ex:
        s2 = generate(base / "results", again, meta={"wall_time": 12.5, "jobs": 1, "quick": True}, executor=ex)
    assert s2["files"] == summary["files"] and any(f.endswith(".pdf") for f in s2["files"])
    for name in summary["files"]:
        assert (again / name).read_bytes() == (gen / name).read_bytes(), name
    assert not [p.name for p in again.iterdir() if p.name.startswith(".")]  # no temporary file left


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex not installed")
def test_generated_files_compile(generated, tmp_path):
    _, gen, _ = generated
    shutil.copytree(gen, tmp_path / "generated")
    doc = "\n".join([r"\documentclass{article}", r"\usepackage[margin=2cm]{geometry}",
                     r"\usepackage{amsmath,amssymb,booktabs,array,longtable,graphicx}",
                     r"\input{generated/numbers.tex}", r"\begin{document}",
                     r"J = \JpolWB, \LowestMeanAlgWB, \WallTime, \PlatformName.",
                     *[rf"\input{{generated/{n}}}" for n in ("plants.tex", "table1.tex", "table2.tex",
                                                            "table3.tex", "rga.tex", "fidelity.tex",
                                                            "robustness.tex",
                                                            "settings.tex", "figures.tex", "runs.tex")],
                     r"\end{document}", ""])
    (tmp_path / "t.tex").write_text(doc)
    r = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:]
    assert (tmp_path / "t.pdf").read_bytes().startswith(b"%PDF")


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("pdflatex") is None or shutil.which("pdftotext") is None,
                    reason="pdflatex or pdftotext not installed")
def test_report_tex_prose_from_macros_and_conditionals(generated, tmp_path):
    """report.tex itself compiles on the generated files, and its prose takes the variant the
    conditionals select (here: not every run ended stable, so the per-plant counts are listed)."""
    base, gen, _ = generated
    shutil.copy(ROOT / "report" / "report.tex", tmp_path / "report.tex")
    shutil.copytree(gen, tmp_path / "generated")
    m = _macros(gen)
    for _ in range(2):
        r = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "report.tex"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stdout[-3000:]
    text = subprocess.run(["pdftotext", "report.pdf", "-"], cwd=tmp_path, capture_output=True, text=True).stdout
    text = " ".join(text.split())
    assert f"{m['NumStable']} of the {m['NumUnits']} runs ended with a closed-loop stable polished controller" in text
    if m["NumStable"] != m["NumUnits"]:
        per = ", ".join(f"{p} {m['StableRuns' + p]} of {m['Units' + p]}" for p in PLANTS)
        assert f"(stable polished controllers per plant: {per})" in text
    else:
        assert "no run ended unstable" in text
    info = subprocess.run(["pdfinfo", "report.pdf"], cwd=tmp_path, capture_output=True, text=True).stdout
    assert "reproduction of Saha" in info and "Author:" in info


# ------------------------------------------------------------------ stability and robustness
@pytest.mark.slow
def test_robustness_table(generated):
    base, gen, summary = generated
    tex = (gen / "robustness.tex").read_text()
    assert r"\label{tab:robustness}" in tex
    for col in ("Controller", "$J$", "stable", r"$\rho$", r"$\tau$", "$L_{cm}$", "GM", "PM", "worst $J$", "unst."):
        assert col in tex, col
    assert f"among {ROB_CORNERS_QUICK} corners drawn at random (seed 0)" in tex  # quick study: fewer corners
    rows = _rows(tex)
    labels = ["GA", "ES", "CA", "Polished", "Paper GA", "Paper ES", "Paper CA"]
    assert [r[1] for r in rows] == labels * len(PLANTS) and [r[0] for r in rows][::7] == PLANTS
    assert all(len(r) == 13 for r in rows)
    assert all(r[3] in ("yes", r"\textbf{no}") for r in rows)
    rob = summary["robustness"]
    for p in PLANTS:
        recs = {(r["algorithm"], r["run"]): r for r in load_results(base / "results") if r["plant"] == p}
        opt = summary["plants"][p]["optimum"]
        pol = next(r for r in rob[p] if r["kind"] == "polished")
        assert pol["verdict"] == recs[opt["algorithm"], opt["run"]]["stable"]  # the record's verdict
        for r in rob[p]:
            a = r["analysis"]
            assert a["worst_case_corners"] == ROB_CORNERS_QUICK
            assert len(a["margins"]) == 2
            # the table's worst J is over the stable corners only: never above the all-corner worst
            assert not a["J_worst_stable_20pct"] > a["J_worst_20pct"]
    for row in rows:  # four significant digits (to the unit above 10^4), a dash where no corner is stable
        digits = re.sub(r"[^0-9]", "", row[11].split(r"\times")[0]).lstrip("0")
        assert row[11] == r"\textemdash" or len(digits) == 4 or ("." not in row[11] and len(digits) > 4), row[11]
    m = _macros(gen)
    recs = load_results(base / "results")
    assert m["NumStable"] == str(sum(r["stable"] is True for r in recs))
    assert m["NumUnstable"] == str(sum(r["stable"] is False for r in recs))
    assert m["RobCorners"] == str(ROB_CORNERS_QUICK) and m["NumRobControllers"] == "14"
    assert m["StabilityMode"] == "require"
    assert m["NumStableEA"] == str(sum(r["stable_ea"] is True for r in recs))
    flag = r"\AllRunsStable" + ("true" if m["NumStable"] == m["NumUnits"] else "false")
    assert flag in (gen / "numbers.tex").read_text()


def _copy_results(generated, dst: Path, keep_cache: bool = True) -> Path:
    base, _, _ = generated
    shutil.copytree(base / "results", dst)
    if not keep_cache:
        (dst / ROB_FILE).unlink()
    return dst


@pytest.mark.slow
def test_unstable_runs_marked_and_not_best(generated, tmp_path):
    res = _copy_results(generated, tmp_path / "res")
    recs = [r for r in load_results(res) if r["plant"] == "WW"]
    # synthetic verdicts: every WW run stable but its best polished run, and every GA run's EA gains
    for r in recs:
        r.update(stable=True, stable_ea=True)
    worst = min(recs, key=lambda r: r["J_polished"])
    worst.update(stable=False, stable_ea=False)
    for r in recs:
        if r["algorithm"] == "ga":
            r["stable_ea"] = False
    for r in recs:
        atomic_write_json(res / "WW" / f"{r['algorithm']}-{r['run']}.json", r)
    gen = tmp_path / "gen"
    s = generate(res, gen, meta={"quick": True}, figures=False, robustness=False, engineering=False)
    e = s["plants"]["WW"]
    assert (e["optimum"]["algorithm"], e["optimum"]["run"]) != (worst["algorithm"], worst["run"])
    assert e["optimum"]["stable"] is True
    ok = [r for r in recs if r is not worst]
    assert e["optimum"]["J"] == min(r["J_polished"] for r in ok)
    ga = e["algorithms"]["ga"]
    assert ga["best_stable"] is False  # no stable GA run: the lowest is shown, marked
    assert ga["min"] == min(r["J"] for r in recs if r["algorithm"] == "ga")
    others = [r for r in recs if r["algorithm"] != "ga" and r is not worst]
    assert e["ea_best"] == min(r["J"] for r in others)
    # the tables mark what is unstable
    t1 = _rows((gen / "table1.tex").read_text())
    ww = [r for r in t1 if r[1].startswith("GA")][1]
    assert ww[1] == "GA" + DAGGER
    t3 = _rows((gen / "table3.tex").read_text())
    assert t3[3][4].endswith(DAGGER) and not t3[4][4].endswith(DAGGER)  # WW GA best J; WW ES is stable
    assert r"$^\dagger$: closed loop unstable" in (gen / "table3.tex").read_text()
    runs = [line for line in (gen / "runs.tex").read_text().splitlines() if line.startswith("WW & ")]
    row = next(line for line in runs if line.startswith(f"WW & {worst['algorithm'].upper()} & {worst['run']} &"))
    assert row.count(DAGGER) == 2  # EA and polished J
    m = _macros(gen)
    assert m["NumUnstable"] == str(sum(r["stable"] is False for r in load_results(res)))
    assert m["StableRunsWW"] == "5" and r"\dagger" not in m["JpolWW"]


@pytest.mark.slow
def test_report_only_reads_the_robustness_figures(generated, tmp_path, monkeypatch):
    """The report computes nothing: without the study's robustness store it says what to run."""
    import toolkit.analysis.controller
    monkeypatch.setattr(toolkit.analysis.controller, "analyze", lambda *a, **k: pytest.fail("the report computed"))
    res = _copy_results(generated, tmp_path / "res")
    generate(res, tmp_path / "g0", meta={"quick": True}, figures=False)
    with pytest.raises(FileNotFoundError, match="robustness"):
        generate(res, tmp_path / "g1", meta={"quick": False}, figures=False)  # the full study's corners
    res = _copy_results(generated, tmp_path / "res2", keep_cache=False)
    with pytest.raises(FileNotFoundError, match="run the study again"):
        generate(res, tmp_path / "g2", meta={"quick": True}, figures=False)


@pytest.mark.slow
def test_generate_computes_nothing(generated, tmp_path, forbid_computing):
    """The report only reads the stores: no cost, simulation or stability check; without the
    report-inputs or the response store it says what to run."""
    base, gen, _ = generated
    again = tmp_path / "g"
    generate(base / "results", again, meta={"wall_time": 12.5, "jobs": 1, "quick": True})
    for name in ("fidelity.tex", "rga.tex", "numbers.tex"):
        assert (again / name).read_text() == (gen / name).read_text(), name
    for p in PLANTS:
        assert (again / f"{p}-response.pdf").read_bytes() == (gen / f"{p}-response.pdf").read_bytes()
    for store in (INPUTS_FILE, ENGINEERING_FILE):
        res = _copy_results(generated, tmp_path / f"res-{store}")
        (res / store).unlink()
        with pytest.raises(FileNotFoundError, match="run the study again"):
            generate(res, tmp_path / f"g-{store}", meta={"quick": True})


# ------------------------------------------------------------------ summarize, on hand-written records
def _hand_record(alg, run, J, Jp, stable=True):
    return {"plant": "WB", "algorithm": alg, "run": run, "J": J, "J_polished": Jp, "gains": [0.1] * 6,
            "polished_gains": [0.2] * 6, "stable": stable, "stable_ea": stable, "step": 0.1, "horizon": 100.0,
            "budget": 60, "seed0": 0, "bounds": [-1, 1], "weights": [1, 1], "stability": "require",
            "polish": {"success": True, "improved": Jp < J}, "wall_time": {"total": 2.0, "ea": 1.5, "polish": 0.5}}


def test_summarize_is_plain_data_from_records():
    from toolkit.report.paper import summarize
    recs = [_hand_record("ga", 0, 10.0, 9.0), _hand_record("es", 0, 12.0, 9.5, stable=False),
            _hand_record("ca", 0, 11.0, 9.2)]
    fid = {"WB": {a: paper.j_mean("WB", a) * 0.99 for a in paper.ALGORITHMS}}
    s = summarize(recs, meta={"quick": True, "jobs": 2}, fidelity=fid, rga={"WB": paper.rga("WB").tolist()})
    t = s["totals"]
    assert (t["units"], t["stable"], t["unstable"], t["no_verdict"], t["polish_improved"]) == (3, 2, 1, 0, 3)
    assert t["unit_time"] == 6.0 and t["ea_time"] == 4.5 and t["quick"] is True
    assert s["plants"]["VL"] is None  # a paper plant not in the study
    wb = s["plants"]["WB"]
    assert wb["paper_gains_best"] == min(fid["WB"].values())
    assert s["stats"]["plants"]["WB"]["optimum"]["J"] == 9.0
    assert s["fidelity_max"]["below_mean"] == 3 and abs(s["fidelity_max"]["rel_pct"] - 1.0) < 1e-9
    assert s["rga_max_diff"] == 0.0 and s["robust"]["seconds"] is None
    assert sum(s["counts"]["lowest_mean"].values()) == 1 and s["counts"]["lowest_mean"]["ga"] == 1
    json.dumps(s)  # plain data


# ------------------------------------------------------------------ every number the text quotes, against its table
def _num(cell: str) -> float:
    """The number a table cell or a macro prints (dagger, phantom, bold and math stripped)."""
    c = cell.replace(DAGGER, "").replace(r"\ensuremath{^\dagger}", "")
    c = re.sub(r"\\phantom\{[^}]*\}", "", c)
    c = re.sub(r"\\(ensuremath|mathbf)\{(.*)\}", r"\2", c).replace("$", "").replace("{", "").replace("}", "")
    if c.strip() == r"\infty":
        return math.inf
    m = re.fullmatch(r"\s*(-?\d+(?:\.\d+)?)(?:\\times 10\^(-?\d+))?\s*", c)
    assert m, cell
    return float(m.group(1)) * (10.0 ** int(m.group(2)) if m.group(2) else 1.0)


def _half_ulp(*cells: str) -> float:
    """Half a unit of the last printed digit of the coarsest of ``cells``."""
    dec = [len(c.split(".")[1].rstrip("$}").split("\\")[0]) if "." in c else 0 for c in cells]
    return 0.5 * 10.0 ** -min(dec) + 1e-12


def _close(macro: str, cell: str) -> bool:
    if math.isinf(_num(macro)) or math.isinf(_num(cell)):
        return _num(macro) == _num(cell)
    return abs(_num(macro) - _num(cell)) <= _half_ulp(macro, cell) * 2


def _by_plant(rows, n_per: int | None = None):
    """Rows of a table grouped by plant (a plant's name only on its first row)."""
    out, cur = {}, None
    for r in rows:
        if r[0]:
            cur = r[0]
        out.setdefault(cur, []).append(r)
    return out


@pytest.mark.slow
def test_every_quoted_number_matches_its_table(generated):
    """Each macro the prose quotes is the value of the table it refers to: Table III (optimum, best
    EA run, the paper's best mean, rankings), the fidelity table (largest difference, counts below
    the mean and below the floor, the residual mismatch), the RGA table, the runs table (stable
    counts, Ipopt statuses, EA = polished to the printed digits, units per plant), the plants table
    (horizons) and the robustness table (the paper's stable sets, the slow controllers)."""
    _, gen, _ = generated
    m = _macros(gen)
    names = {paper.PLANT_NAMES[p]: p for p in PLANTS}
    t3 = {names[k]: v for k, v in _by_plant(_rows((gen / "table3.tex").read_text())).items()}
    fid = {names[k]: v for k, v in _by_plant(_rows((gen / "fidelity.tex").read_text())).items()}
    for p in PLANTS:
        rows = t3[p]
        jpol = min(rows, key=lambda r: _num(r[5]))[5]
        assert _close(m["Jpol" + p], jpol), (p, m["Jpol" + p], jpol)
        stable_best = [r[4] for r in rows if DAGGER not in r[4]]  # the best stable EA run
        assert _close(m["JeaBest" + p], min(stable_best, key=_num) if stable_best else r"$\infty$")
        assert _close(m["PaperBestMean" + p], min(rows, key=lambda r: _num(r[6]))[6])
        for r in rows:  # every algorithm's mean, std and best as the macros say
            assert _close(m["Mean" + r[1] + p], r[2]) and _close(m["Min" + r[1] + p], r[4])
        means = [_num(r[2]) for r in rows]
        if len(set(means)) == len(means):  # no printed tie: the lowest mean is the one the text names
            assert m["LowestMeanAlg" + p] == rows[int(np.argmin(means))][1]
            assert m["HighestMeanAlg" + p] == rows[int(np.argmax(means))][1]
        best_fid = min(_num(r[2]) for r in fid[p])
        assert _close(m["PaperGainsBest" + p], min(fid[p], key=lambda r: _num(r[2]))[2])
        assert math.isclose(_num(m["PolVsPaper" + p]), 100 * (_num(jpol) - best_fid) / best_fid, rel_tol=5e-3,
                            abs_tol=1e-3)
        gain = 100 * (_num(m["JeaBest" + p]) - _num(jpol)) / _num(jpol)
        if math.isinf(gain):
            assert m["PolishGain" + p] == r"\textemdash"
            continue
        assert math.isclose(_num(m["PolishGain" + p]), gain, rel_tol=5e-3,
                            abs_tol=1e-4 + 100 * 2 * _half_ulp(jpol) / _num(jpol))
    allfid = [r for rows in fid.values() for r in rows]
    assert _close(m["MaxFidRel"], max((r[4] for r in allfid), key=lambda c: abs(_num(c))).replace("-", ""))
    assert m["NumFidBelowMean"] == str(sum(_num(r[4]) < 0 for r in allfid))
    assert m["NumFid"] == str(len(allfid))
    below = [r for r in allfid if r[6]]
    assert m["NumFidBelowFloor"] == str(len(below))
    for r in allfid:  # the floor column is the paper's mean minus (n-1)/sqrt(n) std
        assert (_num(r[2]) < _num(r[5])) == bool(r[6])
    if below:
        assert _close(m["FidResidualMin"], min(below, key=lambda r: _num(r[6]))[6])
        assert _close(m["FidResidualMax"], max(below, key=lambda r: _num(r[6]))[6])
    rga = [r for r in _rows((gen / "rga.tex").read_text()) if r[1] == "this study"]
    assert _close(m["MaxRgaDiff"], max((r[6] for r in rga), key=_num))

    runs = [line.rsplit(r"\\", 1)[0].split(" & ") for line in (gen / "runs.tex").read_text().splitlines()
            if line.split(" & ")[0] in PLANTS]
    assert m["NumUnits"] == str(len(runs))
    assert m["NumStable"] == str(sum(DAGGER not in r[4] for r in runs))
    assert m["NumStableEA"] == str(sum(DAGGER not in r[3] for r in runs))
    status = [r[6].replace(r"\_\allowbreak ", "_").replace(r"\_", "_") for r in runs]
    assert m["PolishConverged"] == str(sum(s in ("Solve_Succeeded", "Solved_To_Acceptable_Level") for s in status))
    listed = dict((s.replace(r"\_\allowbreak ", "_").replace(r"\_", "_"), int(k)) for k, s in
                  re.findall(r"(\d+) \\texttt\{([^}]*)\}", m["PolishStatuses"]))
    assert listed == {s: status.count(s) for s in set(status)}
    assert m["PolishSamePrinted"] == str(sum(r[3].replace(DAGGER, "") == r[4].replace(DAGGER, "") for r in runs))
    for p in PLANTS:
        assert m["Units" + p] == str(sum(r[0] == p for r in runs))
    plants = {r[0].split("(")[-1].rstrip(")"): r for r in _rows((gen / "plants.tex").read_text())}
    for p in PLANTS:
        assert m["Horizon" + p] == plants[p][5].strip()

    rob = [r for r in _rows((gen / "robustness.tex").read_text())]
    paper_rows = [r for r in rob if r[1].startswith("Paper")]
    assert m["NumPaperSetsChecked"] == str(len(paper_rows))
    assert m["NumPaperSetsStable"] == str(sum(r[3] == "yes" for r in paper_rows))
    assert m["NumSlowControllers"] == str(sum(r"\mathbf" in r[5] and r[3] == "yes" for r in rob))
    by_plant = _by_plant(rob)
    for p in PLANTS:  # the optimum's robustness read: unstable corners, stable-only worst J and its rise
        pol = next(r for r in by_plant[p] if r[1] == "Polished")
        assert m["UnstCornersOpt" + p] == pol[12]
        assert m["JworstOpt" + p] == pol[11] if pol[11] == r"\textemdash" else _close(m["JworstOpt" + p], pol[11])
        if pol[11] != r"\textemdash":  # the factor over the nominal J, to its three printed digits
            assert math.isclose(_num(m["JworstFactorOpt" + p]), _num(pol[11]) / _num(pol[2]), rel_tol=6e-3)


@pytest.mark.slow
def test_settings_table_prints_the_settings_the_runs_used(generated):
    """The polish row says require_stable = True for a study run with stability required, and the
    recorded Ipopt options (max_iter = 3 here), not the function's defaults."""
    _, gen, _ = generated
    tex = (gen / "settings.tex").read_text()
    pol = next(line for line in tex.splitlines() if line.startswith("Ipopt polish"))
    assert r"require\_stable = True" in pol and r"max\_iter = 3" in pol and "decay = 0" in pol
    ga = next(line for line in tex.splitlines() if line.startswith("GA &"))
    m = _macros(gen)
    assert f"crossover = {m['GACrossover']}" in ga and f"mutation = {m['GAMutation']}" in ga


@pytest.mark.slow
def test_engineering_numbers_match_their_tables(generated):
    """The controllable part of J, the load recoveries and the unstable baselines the prose quotes
    are the values of Tables costparts and disturbance; each new table is written, captioned."""
    _, gen, _ = generated
    m = _macros(gen)
    for name, cap in (("costparts.tex", "The controllable part of $J$"),
                      ("metrics.tex", "Time-domain metrics per loop"),
                      ("interaction.tex", "Interaction:"), ("disturbance.tex", "Load disturbances:"),
                      ("frequency.tex", "Frequency domain:")):
        assert cap in (gen / name).read_text(), name
    parts = _by_plant(_rows((gen / "costparts.tex").read_text()))
    dist = _by_plant(_rows((gen / "disturbance.tex").read_text()))
    daggers = []
    for p in PLANTS:
        rows = {r[1].replace(DAGGER, ""): r for r in parts[p]}
        daggers += [f"{r[1].replace(DAGGER, '')}/{p}" for r in parts[p] if DAGGER in r[1]]
        opt = rows["Optimum"]
        assert _close(m["SsShare" + p], opt[4])
        assert abs(_num(opt[5]) - (_num(opt[2]) - _num(opt[3]))) <= 3 * _half_ulp(opt[2])
        assert _close(m["ElastOpt" + p], opt[7])
        best = min((r for k, r in rows.items() if k.startswith("Paper")), key=lambda r: _num(r[2]))
        assert m["PaperBestSet" + p] == best[1].replace(DAGGER, "")
        ctrl = 100 * (_num(opt[5]) - _num(best[5])) / _num(best[5])
        assert math.isclose(_num(m["CtrlVsPaper" + p]), ctrl, rel_tol=0.02, abs_tol=2e-3)
        d = {r[1].replace(DAGGER, ""): r for r in dist[p]}["Optimum"]
        assert m["NumLoadUnsettledOpt" + p] == str(sum(">" in c for c in (d[5], d[9])))
    assert m["NumBaselineUnstable"] == str(len(daggers))
    assert m["BaselineUnstable"] == (", ".join(daggers) or "none")


@pytest.mark.slow
def test_algorithm_comparison_numbers_match_the_speed_table(generated):
    """The fastest algorithm per plant (fewest median evaluations to 0.1 % of J*, every run there)
    is the one the prose counts; the table is the stored histories' (not the final costs')."""
    base, gen, _ = generated
    m = _macros(gen)
    tex = (gen / "speed.tex").read_text()
    assert "Evaluations to reach the optimum" in tex
    rows = _by_plant(_rows(tex))
    fastest = {}
    for p in PLANTS:
        med = {r[1]: _num(r[3]) for r in rows[p] if r"\rlap" not in r[3] and r[3] != r"\textemdash"}
        lo = [a for a, v in med.items() if v == min(med.values())] if med else []
        fastest[p] = lo[0] if len(lo) == 1 else "tie"
        assert m["FastestAlg" + p] == fastest[p]
    for a in ("GA", "ES", "CA"):
        assert m["CountFastest" + a] == str(sum(v == a for v in fastest.values()))
    from toolkit.analysis.statistics import evaluations_to
    recs = [r for r in load_results(base / "results") if r["plant"] == "WB" and r["algorithm"] == "ca"]
    opt = min(r["J_polished"] for r in recs if r["stable"]) if any(r["stable"] for r in recs) else None
    if opt is not None:  # one cell recomputed from the histories
        ev = [evaluations_to(r["history"], opt * 1.001) for r in recs]
        ca = next(r for r in rows["WB"] if r[1] == "CA")
        if all(e is not None for e in ev):
            assert _num(ca[3]) == np.median(ev)
