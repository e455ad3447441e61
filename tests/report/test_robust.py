"""The robust study's report section: read the store, summarize, render (toolkit.report.robust)."""

import json
import math

import pytest

from toolkit.report.robust import generate, summarize
from toolkit.study.robust_study import SCHEMA, unit_file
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


def _write_store(out, plant, nominal_J, robust_J, robust_stable, size=0.2):
    recs = {
        "nominal": {"schema": SCHEMA, "unit": "nominal", "gains": [0.1] * 6, "J": 10.0, "source": "a fresh tune"},
        "robust": {"schema": SCHEMA, "unit": "robust", "gains": [0.2] * 6, "size": size, "settle": False,
                   "tuning_seed": SEEDS["tuning"], "set": {"size": 15, "excluded": 2, "seed": SEEDS["tuning"]},
                   "attempts": [{"size": size, "J_set": 40.0, "stable_on_all": size is not None, "J_nominal": 12.0,
                                 "wall_time": 3.0, "set": {"size": 15, "excluded": 2}}]},
        "validation-nominal": _validation("nominal", nominal_J, [True, True, False], [0.1] * 6),
        "validation-robust": _validation("robust", robust_J, robust_stable, [0.2] * 6),
    }
    for unit, rec in recs.items():
        atomic_write_json(unit_file(out, plant, unit), rec, nonfinite="string")


@pytest.fixture
def store(tmp_path):
    out = tmp_path / "results-robust"
    _write_store(out, "WB", [11.0, 30.0, 5e6], [12.0, 20.0, 25.0], [True, True, True])
    _write_store(out, "VL", [35.0, 40.0, 1e3], [36.0, 38.0, 1e9], [True, True, False])
    _write_store(out, "OR", [2.0, 3.0, 4.0], [2.0, 3.0, 4.0], [True, True, True])  # unfinished: no meta order
    (out / "OR" / "validation-robust.json").unlink()
    atomic_write_json(out / "robust.json", {"plants": ["WB", "VL", "OR"], "quick": False, "tuning_models": 16,
                                            "validation_models": 3, "robust_budget": 3000, "wall_time": 120.0,
                                            "jobs": 2})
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


def test_render_reads_only(store, tmp_path, forbid_computing):
    res = generate(store, tmp_path / "gen" / "robust")
    gen = tmp_path / "gen" / "robust"
    assert set(res["files"]) == {"macros.tex", "compare.tex", "criteria.tex", "attempts.tex", "figures.tex",
                                 "summary.json", "WB-robust.pdf", "VL-robust.pdf"}
    for name in res["files"]:
        assert (gen / name).stat().st_size > 0
    macros = (gen / "macros.tex").read_text()
    for text in (r"{\RobNumPlants}{2}", r"{\RobNumStableAll}{1}", r"{\RobNumWorstBelow}{1}",
                 r"\newif\ifRobQuick\RobQuickfalse", r"{\RobStoreName}{\texttt{results-robust}}"):
        assert text in macros
    crit = (gen / "criteria.tex").read_text()
    assert crit.count(r"\\") >= 3 and r"\textbf{no}" in crit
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
