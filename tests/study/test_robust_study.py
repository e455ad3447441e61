"""The robust study's three phases on the runner: nominal, robust, validation (toolkit.study.robust_study)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolkit.stability import stable_on_all
from toolkit.study import Runner
from toolkit.study.robust_study import (SCHEMA, load_robust_records, run_robust_study, study_seeds, unit_file)
from toolkit.study.store import atomic_write_json
from toolkit.study.tuning_study import SCHEMA as TUNING_SCHEMA

ROOT = Path(__file__).resolve().parents[2]
#: The polished optimum of WB (README), stored as a tuning study's record would hold it.
WB_OPT = [0.269159, 0.0018056, 0.254824, -0.258006, -0.0119598, -0.549329]
TINY = dict(robust_budget=40, sizes=(0.2, 0.1), tuning_models=2, validation_models=4, band_models=2,
            backend="vm", guard_models=None, refine={"rounds": 1, "n_search": 4, "add": 2, "budget": 20, "sigma0": 0.1})


def _tuning_records(root: Path) -> Path:
    """A tuning-study folder with one WB record (and one at another step, which must be ignored)."""
    for run, (step, J) in enumerate(((0.05, 14.6405), (0.1, 1.0))):
        atomic_write_json(root / "WB" / f"ca-{run}.json", {
            "schema": TUNING_SCHEMA, "plant": "WB", "algorithm": "ca", "run": run, "budget": 8000, "step": step,
            "stability": "require", "stable": True, "J_polished": J, "polished_gains": WB_OPT})
    return root


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    out, seen = tmp / "out", []
    with Runner(jobs=1) as runner:
        recs = run_robust_study(out, ["WB"], {"WB": 0.05}, seed0=3, runner=runner,
                                nominal_results=[str(_tuning_records(tmp / "results"))], **TINY,
                                progress=lambda p: seen.append((p.unit.key, p.skipped)))
    return out, recs["WB"], seen


@pytest.mark.slow
def test_three_phases_stored_with_seeds_and_versions(study):
    out, recs, seen = study
    assert [k for k, skipped in seen] == [("WB", u) for u in ("nominal", "robust", "validation-nominal",
                                                               "validation-robust")]
    assert not any(skipped for _, skipped in seen)
    for unit, rec in recs.items():
        assert unit_file(out, "WB", unit).is_file()
        assert rec["schema"] == SCHEMA and rec["unit"] == unit and "numpy" in rec["versions"]
    seeds = study_seeds(3, "WB")
    assert seeds["validation"] != seeds["tuning"]
    assert recs["robust"]["tuning_seed"] == seeds["tuning"] and recs["robust"]["set"]["seed"] == seeds["tuning"]
    for c in ("nominal", "robust"):
        v = recs[f"validation-{c}"]["validation"]
        assert v["seed"] == seeds["validation"] and v["drawn"] == 4
    # the nominal optimum came from the tuning record at the study's step, not a fresh tune
    assert recs["nominal"]["gains"] == WB_OPT and "ca run 0" in recs["nominal"]["source"]
    assert recs["nominal"]["J"] == pytest.approx(14.6405, abs=1e-3)


@pytest.mark.slow
def test_robust_sizes_tried_largest_first(study):
    rob = study[1]["robust"]
    sizes = [a["size"] for a in rob["attempts"]]
    assert list(dict.fromkeys(sizes)) == [0.2, 0.1][:len(set(sizes))]   # each size: settle, then stable
    ok = [a["stable_on_all"] for a in rob["attempts"]]
    # every size but the last failed; the kept size is the first that succeeded (or none)
    assert not any(ok[:-1])
    assert rob["size"] == (sizes[-1] if ok[-1] else None) and rob["stable_on_all"] is ok[-1]
    first = rob["attempts"][0]
    assert first["set"]["size"] - len(first["set"].get("added", ())) + first["set"]["excluded"] == 3
    assert "guard_set" not in first and rob["guard_set"] is None
    # both controllers validated on the kept size's box (the smallest tried when none was kept)
    size = rob["size"] or 0.1
    for c in ("nominal", "robust"):
        assert study[1][f"validation-{c}"]["validation"]["sizes"] == {"gain": size, "delay": size}


@pytest.mark.slow
def test_refinement_recorded_and_its_seeds_kept_out_of_the_validation(study):
    from toolkit.optimize.refine import search_seed
    recs = study[1]
    rob = recs["robust"]
    seeds = study_seeds(3, "WB")
    assert rob["set"]["kind"] == "lhs"                       # the initial set: a Latin-hypercube sample
    refined = [a for a in rob["attempts"] if "refine" in a]
    # a size whose tuning is stable on its set is refined: its rounds, added models and search seeds
    assert refined or not any(a["J_set"] < float("inf") for a in rob["attempts"])
    for a in refined:
        ref = a["refine"]
        assert 1 <= len(ref["rounds"]) <= 2
        assert [e["search_seed"] for e in ref["rounds"]] == [search_seed(seeds["tuning"], r)
                                                            for r in range(len(ref["rounds"]))]
        assert ref["seeds"] == [seeds["tuning"], *(e["search_seed"] for e in ref["rounds"])] == a["seeds"]
        assert a["set"]["size"] == a["set"].get("size") and len(a["J_models"]) == a["set"]["size"]
        assert len(ref["added"]) == sum(len(e["added"]) for e in ref["rounds"]) == len(a["set"].get("added", ()))
        assert ref["J_set_initial"] >= 0 and a["J_set"] == max(a["J_models"])
    assert set(rob["seeds"]) == {seeds["tuning"], *(s for a in refined for s in a["refine"]["seeds"])}
    for c in ("nominal", "robust"):
        v = recs[f"validation-{c}"]
        assert v["key"]["tuning_seeds"] == rob["seeds"] and v["validation"]["seed"] not in rob["seeds"]


@pytest.mark.slow
def test_guard_models_outside_the_cost():
    from toolkit import ModelSet, RobustProblem, load_plant
    from toolkit.study.robust_study import robust_unit
    spec = dict(unit="robust", plant="WB", step=0.05, x0=WB_OPT, sizes=[0.05], perturb=["gain", "delay"],
                tuning_models=2, tuning_seed=11, seed=5, budget=20, guards=["stable"], polish_options={"max_iter": 3},
                tuning_sample="lhs", refine=None, backend="vm", guard_models={"sample": "corners", "n": 3})
    rec = robust_unit(spec)
    att = rec["attempts"][0]
    g = rec["guard_set"]
    assert g == att["guard_set"] and g["kind"] == "corners" and g["seed"] == 11 and g["size"] + g["excluded"] == 4
    assert len(att["J_models"]) == att["set"]["size"] == 3          # the cost: the nominal and the 2 LHS models
    # the record's verdict is stability on the LHS models and on the guard's corners
    wb = load_plant("WB")
    rp = RobustProblem(ModelSet.box(wb, 0.05, sample="lhs", n=2, seed=11), backend="vm",
                       guard_models=ModelSet.box(wb, 0.05, sample="corners", n=3, seed=11))
    assert rec["stable_on_all"] is stable_on_all(rp, rec["gains"]) is True


@pytest.mark.slow
def test_validation_records(study):
    recs = study[1]
    rob = recs["validation-robust"]
    assert rob["gains"] == recs["robust"]["gains"]
    assert {"Lcm_db", "margins", "stable", "J"} <= set(rob["analysis"])
    band = rob["band"]
    assert band["models"] <= 2 and len(band["nominal"]) == len(band["low"]) == len(band["high"]) == 2
    lo, hi = np.array(band["low"]), np.array(band["high"])
    assert np.all(lo <= hi) and len(band["t"]) == lo.shape[1] <= 401
    assert recs["validation-nominal"]["band"] is None


@pytest.mark.slow
def test_resume_computes_nothing_and_a_changed_setting_recomputes(study, tmp_path):
    out, recs, _ = study
    seen = []
    results = _tuning_records(tmp_path / "results")
    with Runner(jobs=1) as runner:
        again = run_robust_study(out, ["WB"], {"WB": 0.05}, seed0=3, runner=runner, nominal_results=[str(results)],
                                 **TINY, progress=lambda p: seen.append(p.skipped))
    assert all(seen) and len(seen) == 4
    assert again["WB"]["robust"]["gains"] == recs["robust"]["gains"]
    assert set(load_robust_records(out)["WB"]) == set(recs)
    # another validation size of the sample: only the validation units are recomputed
    seen.clear()
    with Runner(jobs=1) as runner:
        run_robust_study(out, ["WB"], {"WB": 0.05}, seed0=3, runner=runner, nominal_results=[str(results)],
                         **{**TINY, "validation_models": 3}, progress=lambda p: seen.append((p.unit.key[1], p.skipped)))
    assert seen == [("nominal", True), ("robust", True), ("validation-nominal", False), ("validation-robust", False)]


@pytest.mark.slow
def test_script_bad_input_and_report_only(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, str(ROOT / "studies" / "robust.py"), *a],  # noqa: E731
                                    capture_output=True, text=True, timeout=120)
    p = run("--plants", "WB,nope")
    assert p.returncode == 2 and "unknown plant 'nope'" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    p = run("--report-only", "--out", str(tmp_path / "none"), "--report-dir", str(tmp_path / "gen"))
    assert p.returncode == 0 and "no finished robust study" in p.stdout and not (tmp_path / "gen").exists()
