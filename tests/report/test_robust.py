"""The robust study's report section: read the store, summarize, render (toolkit.report.robust)."""

import json
import math

import pytest

from toolkit.report.robust import generate, summarize
from toolkit.study.robust_study import SCHEMA, load_robust_records, unit_file
from toolkit.study.store import atomic_write_json

SEEDS = {"tuning": 11, "validation": 12}


def _validation(controller, J, stable, gains):
    ok = [s and math.isfinite(j) for j, s in zip(J, stable)]
    good = [j for j, s in zip(J, ok) if s]
    worst = max(good) if good else math.nan
    return {"schema": SCHEMA, "unit": f"validation-{controller}", "controller": controller, "gains": gains,
            "analysis": {"J": J[0] * 0.9, "stable": True, "Lcm_db": 3.5, "margins": [
                {"gain_margin_db": 6.0, "phase_margin_deg": 50.0}, {"gain_margin_db": 4.0, "phase_margin_deg": 60.0}]},
            "settled_nominal": controller == "robust",
            "validation": {"unstable": len(J) - sum(ok), "evaluated": len(J), "excluded": 1, "drawn": len(J) + 1,
                           "worst_J": worst, "median_J": sorted(good)[len(good) // 2] if good else math.nan,
                           "worst_model": {"label": "gain(1,1) x1.2"} if good else None, "J": J, "stable": ok,
                           "seed": SEEDS["validation"], "sizes": {"gain": 0.2, "delay": 0.2},
                           "seconds_per_model": 0.05},
            "band": None if controller == "nominal" else {
                "t": [0.0, 1.0, 2.0], "nominal": [[0, 0.8, 1.0], [0, 0.5, 1.0]], "low": [[0, 0.6, 0.9], [0, 0.4, 0.9]],
                "high": [[0, 1.1, 1.1], [0, 0.7, 1.1]], "models": 3, "setpoints": [1.0, 1.0]}}


#: A refinement record as the study writes it (toolkit.refine_robust through robust_unit): two searches.
REFINE = {"rounds": [
    {"round": 0, "search_seed": 99, "search_evaluated": 64, "set_size": 15, "set_worst_J": 38.0, "search_worst_J": 44.5,
     "unstable": 1, "worse": 3, "added": [{"index": 15, "drawn_index": 7, "label": "gain(1,1) x0.81", "J": 1e4,
                                           "stable": False},
                                          {"index": 16, "drawn_index": 3, "label": "delay(2,1) x1.19", "J": 44.5,
                                           "stable": True}],
     "J_set": 40.0, "J_nominal": 12.0, "stable_on_all": True, "kept": "retuned"},
    {"round": 1, "search_seed": 98, "search_evaluated": 64, "set_size": 17, "set_worst_J": 40.0, "search_worst_J": 39.0,
     "unstable": 0, "worse": 0, "added": []}],
    "added": [{"index": 15}, {"index": 16}], "seeds": [11, 99, 98], "converged": True, "J_set_initial": 38.0}


def _write_store(out, plant, nominal_J, robust_J, robust_stable, size=0.2, refine=None):
    recs = {
        "nominal": {"schema": SCHEMA, "unit": "nominal", "gains": [0.1] * 6, "J": 10.0, "source": "a fresh tune"},
        "robust": {"schema": SCHEMA, "unit": "robust", "gains": [0.2] * 6, "size": size, "settle": False,
                   "tuning_seed": SEEDS["tuning"], "set": {"size": 15, "excluded": 2, "seed": SEEDS["tuning"]},
                   "attempts": [{"size": size, "J_set": 40.0, "stable_on_all": size is not None, "J_nominal": 12.0,
                                 "wall_time": 3.0, "set": {"size": 15, "excluded": 2},
                                 **({} if refine is None else {"refine": refine})}]},
        "validation-nominal": _validation("nominal", nominal_J, [True, True, False], [0.1] * 6),
        "validation-robust": _validation("robust", robust_J, robust_stable, [0.2] * 6),
    }
    for unit, rec in recs.items():
        atomic_write_json(unit_file(out, plant, unit), rec, nonfinite="string")


@pytest.fixture
def store(tmp_path):
    out = tmp_path / "results-robust"
    _write_store(out, "WB", [11.0, 30.0, 5e6], [12.0, 20.0, 25.0], [True, True, True], refine=REFINE)
    _write_store(out, "VL", [35.0, 40.0, 1e3], [36.0, 38.0, 1e9], [True, True, False])
    _write_store(out, "OR", [2.0, 3.0, 4.0], [2.0, 3.0, 4.0], [True, True, True])  # unfinished: no meta order
    (out / "OR" / "validation-robust.json").unlink()
    atomic_write_json(out / "robust.json", {"plants": ["WB", "VL", "OR"], "quick": False, "tuning_models": 16,
                                            "validation_models": 3, "robust_budget": 3000, "wall_time": 120.0,
                                            "jobs": 2, "tuning_sample": "lhs",
                                            "guard_models": {"sample": "corners", "n": 16},
                                            "refine": {"rounds": 3, "n_search": 64, "add": 4, "budget": 600}})
    return out


def test_summary_criteria(store):
    from toolkit.study.robust_study import load_robust_records
    s = summarize(load_robust_records(store), json.loads((store / "robust.json").read_text()))
    assert s["plants"] == ["WB", "VL"]                      # OR lacks a unit: left out
    wb, vl = s["rows"]["WB"], s["rows"]["VL"]
    assert wb["criteria"]["stable_on_all"] and wb["criteria"]["worst_below_nominal"]   # nominal unstable on one
    assert not vl["criteria"]["stable_on_all"] and not vl["criteria"]["worst_below_nominal"]
    assert wb["nominal"]["unstable"] == 1 and wb["robust"]["worst_J"] == 25.0
    assert wb["criteria"]["price_pct"] == pytest.approx(100 * (12.0 * 0.9 / (11.0 * 0.9) - 1))
    assert wb["nominal"]["gm_db"] == 4.0 and wb["nominal"]["pm_deg"] == 50.0


@pytest.mark.slow
def test_render_reads_only(store, tmp_path, forbid_computing):
    res = generate(store, tmp_path / "gen" / "robust")
    gen = tmp_path / "gen" / "robust"
    assert set(res["files"]) == {"macros.tex", "compare.tex", "criteria.tex", "attempts.tex", "figures.tex",
                                 "refine.tex", "summary.json", "WB-robust.pdf", "VL-robust.pdf"}
    for name in res["files"]:
        assert (gen / name).stat().st_size > 0
    macros = (gen / "macros.tex").read_text()
    for text in (r"{\RobNumPlants}{2}", r"{\RobNumStableAll}{1}", r"{\RobNumWorstBelow}{1}",
                 r"\newif\ifRobQuick\RobQuickfalse", r"{\RobStoreName}{\texttt{results-robust}}",
                 r"\newif\ifRobRefined\RobRefinedtrue", r"\newif\ifRobTuningLHS\RobTuningLHStrue",
                 r"{\RobRefineRounds}{3}", r"{\RobSearchModels}{64}", r"{\RobAddedRange}{0--2}",
                 r"\newif\ifRobGuardCorners\RobGuardCornerstrue", r"{\RobGuardModels}{16}"):
        assert text in macros
    crit = (gen / "criteria.tex").read_text()
    assert crit.count(r"\\") >= 3 and r"\textbf{no}" in crit
    # the refinement: WB's two searches, the models added, VL (no refinement) left out
    refine = (gen / "refine.tex").read_text()
    assert "gain(1,1) x0.81; delay(2,1) x1.19" in refine and "VL" not in refine and refine.count(r"\\") == 3
    attempts = (gen / "attempts.tex").read_text()
    assert "& 1/2 & 2 &" in attempts and "$38.000$" in attempts   # WB: 1 retune of 2 searches, 38 before
    compare = (gen / "compare.tex").read_text()
    assert "1/3" in compare and "0/3" in compare
    json.loads((gen / "summary.json").read_text())


def test_quick_store_says_so(store, tmp_path):
    meta = json.loads((store / "robust.json").read_text())
    atomic_write_json(store / "robust.json", dict(meta, quick=True))
    generate(store, tmp_path / "robust", figures=False)
    macros = (tmp_path / "robust" / "macros.tex").read_text()
    assert r"\newif\ifRobQuick\RobQuicktrue" in macros and "results-robust-quick" in macros


def test_nothing_to_report(tmp_path):
    assert generate(tmp_path / "none", tmp_path / "gen") is None
    (tmp_path / "empty").mkdir()
    atomic_write_json(tmp_path / "empty" / "robust.json", {"plants": ["WB"]})
    assert generate(tmp_path / "empty", tmp_path / "gen") is None and not (tmp_path / "gen").exists()


def test_markdown_table_one_row_per_finished_plant(store):
    from toolkit.report.robust import markdown_table
    s = summarize(load_robust_records(store), json.loads((store / "robust.json").read_text()))
    rows = markdown_table(s).splitlines()
    assert len(rows) == 2 + len(s["plants"]) and rows[0].startswith("| plant | kept size, guard")
    wb = next(r for r in rows if r.startswith("| WB |"))
    # WB: the nominal optimum unstable on one of three held-out models (its worst J over the stable two is
    # 30), the robust controller stable on all three with worst J 25
    assert "| 1/3 / 0/3 | 30 / 25 |" in wb and wb.endswith("| yes | yes | yes |")
    vl = next(r for r in rows if r.startswith("| VL |"))
    assert "| **no** |" in vl
