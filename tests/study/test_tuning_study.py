"""The tuning study (run_study): seeds, result files, resume, determinism, executors, interruption, CLI."""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from toolkit.optimize.ipopt_options import ipopt_info
from toolkit.study import (SCHEMA, Runner, load_results, read_unit, run_study, unit_path,
                            unit_seed)

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
# tiny units: Wardle-Wood (cheapest to load), 60 evaluations, 3 Ipopt iterations
TINY = dict(plants=["WW"], algorithms=["ga", "ca"], runs=2, budget=60, polish_options={"max_iter": 3})


def _strip(rec: dict) -> dict:
    """A record without what legitimately differs between two identical runs."""
    rec = dict(rec)
    rec.pop("wall_time", None)
    rec.pop("breakdown", None)  # seconds by phase (its verdict counts are deterministic, its seconds not)
    return rec


def _files(out) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in sorted(Path(out).glob("*/*.json"))}


# ------------------------------------------------------------------ seeds and files
def test_unit_seed_depends_only_on_identity():
    s = unit_seed(0, "WB", "ga", 0)
    assert s == unit_seed(0, "WB", "ga", 0)
    assert isinstance(s, int) and 0 <= s < 2**63
    others = {unit_seed(0, "WB", "ga", 1), unit_seed(0, "WB", "es", 0), unit_seed(0, "VL", "ga", 0),
              unit_seed(1, "WB", "ga", 0)}
    assert s not in others and len(others) == 4


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError):
        run_study(tmp_path, ["WW"], ["pso"], runs=1, budget=10)
    with pytest.raises(ValueError):
        run_study(tmp_path, ["WW"], ["ga"], runs=0, budget=10)
    with pytest.raises(ValueError):
        run_study(tmp_path, ["WW"], ["ga"], runs=1, budget=0)
    with pytest.raises(Exception):
        run_study(tmp_path, ["NOPE"], ["ga"], runs=1, budget=10)
    with pytest.raises(ValueError, match="linear_solver: 'nope' is not a valid setting"):
        run_study(tmp_path, ["WW"], ["ga"], runs=1, budget=10, polish_options={"linear_solver": "nope"})
    assert list(tmp_path.rglob("*.json")) == []


# ------------------------------------------------------------------ one small study
@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    events = []
    recs = run_study(out, seed0=7, progress=events.append, **TINY)
    return out, recs, events


def test_files_and_fields(study):
    out, recs, _ = study
    assert len(recs) == 4
    assert sorted(p.relative_to(out).as_posix() for p in _files(out)) == [
        "WW/ca-0.json", "WW/ca-1.json", "WW/ga-0.json", "WW/ga-1.json"]
    for r in recs:
        assert r == read_unit(unit_path(out, r["plant"], r["algorithm"], r["run"]))
        assert r["schema"] == SCHEMA and r["budget"] == 60 and r["nfev"] <= 60
        assert r["seed"] == unit_seed(7, r["plant"], r["algorithm"], r["run"]) and r["seed0"] == 7
        assert len(r["gains"]) == 6 and len(r["polished_gains"]) == 6
        assert r["J_polished"] <= r["J"]
        assert r["history"][-1][0] == r["nfev"]
        # the EA's best is J unless nothing stable was found (then it is the guard's penalty)
        assert r["history"][-1][1] == pytest.approx(r["J"] if r["stable_ea"] else r["history"][-1][1])
        assert r["stability"] == "require" and isinstance(r["stable"], bool)
        assert r["guard"]["checks"] >= r["guard"]["rejected"] >= 0
        assert r["spectral_radius"] > 0
        assert r["step"] > 0 and r["horizon"] == 500
        assert {"status", "iterations", "success"} <= set(r["polish"])
        assert {"ea", "polish", "total"} <= set(r["wall_time"])
        # where the unit's time went: the EA's phases add up, the guard's verdicts are its checks
        b = r["breakdown"]
        ea = b["ea"]
        assert ea["seconds"] == pytest.approx(r["wall_time"]["ea"])
        assert ea["cost"]["evaluations"] == r["nfev"]
        assert ea["cost"]["seconds"] + ea["guard"]["seconds"] + ea["other_seconds"] == pytest.approx(ea["seconds"])
        assert ea["guard"]["verdicts"] == r["guard"]["checks"]
        assert ea["guard"]["unstable"] == r["guard"]["rejected"]
        assert sum(v["count"] for v in ea["guard"]["by_step"].values()) == ea["guard"]["verdicts"]
        assert b["polish"]["seconds"] == pytest.approx(r["wall_time"]["polish"])
        assert b["checks"]["verdicts"]["verdicts"] >= 1 and b["checks"]["seconds"] >= b["checks"]["spectral_radius_seconds"] > 0
        assert sum(b["shares"].values()) == pytest.approx(1.0)
        # the whole unit: it contains the EA, the polish and the record's checks
        assert b["unit"]["seconds"] >= r["wall_time"]["total"] + b["checks"]["spectral_radius_seconds"]
        assert b["unit"]["cpu_seconds"] > 0
        assert {"python", "numpy", "scipy", "casadi", "toolkit", "platform"} <= set(r["versions"])
        # the Ipopt that ran, as it names itself, and the linear solver of this record's polish
        assert r["versions"]["ipopt"] == ipopt_info()["version"]
        assert r["versions"]["ipopt_linear_solver"] == r["polish"]["linear_solver"] == ipopt_info()["linear_solver"]
    assert not list(Path(out).glob("*/.*.tmp"))


def test_costliest_plants_start_first():
    from toolkit import load_plant
    from toolkit.study.tuning_study import unit_weight
    w = {k: unit_weight(load_plant(k), h) for k, h in (("A1", 0.1), ("TY", 0.1), ("OLMR", 0.05), ("WB", None))}
    assert w["A1"] > w["TY"] > w["OLMR"] > w["WB"]


def test_progress(study):
    _, recs, events = study
    assert [e.done for e in events] == [1, 2, 3, 4]
    assert all(e.total == 4 and not e.skipped for e in events)
    best = np.minimum.accumulate([e.J for e in events])
    assert [e.best for e in events] == pytest.approx(list(best))
    assert events[-1].remaining == 0.0
    assert all(e.elapsed >= 0 for e in events)


def test_resume_recomputes_nothing(study):
    out, recs, _ = study
    before = _files(out)
    events = []
    again = run_study(out, seed0=7, progress=events.append, **TINY)
    assert _files(out) == before
    assert all(e.skipped for e in events)
    assert again == recs


@pytest.mark.slow
def test_changed_budget_or_corrupt_file_is_recomputed(tmp_path):
    out = tmp_path / "r"
    run_study(out, seed0=1, **TINY)
    before = _files(out)
    bad = unit_path(out, "WW", "ga", 1)
    bad.write_text(bad.read_text()[:50])  # a torn file (not one we would write, but be safe)
    stale = bad.parent / ".ga-0.json.999999999.tmp"
    stale.write_text("{")
    events = []
    run_study(out, seed0=1, progress=events.append, **TINY)
    assert [(e.algorithm, e.run) for e in events if not e.skipped] == [("ga", 1)]
    after = _files(out)
    assert {p for p in after if after[p] != before[p]} == {bad}
    assert not stale.exists()
    # another budget: everything is recomputed
    events = []
    run_study(out, seed0=1, progress=events.append, **dict(TINY, budget=61))
    assert not any(e.skipped for e in events)


def test_fresh_recomputes_identically(study):
    out, recs, _ = study
    before = _files(out)
    events = []
    again = run_study(out, seed0=7, fresh=True, progress=events.append, **TINY)
    assert not any(e.skipped for e in events)
    after = _files(out)
    assert all(after[p] != before[p] for p in before)
    assert [_strip(r) for r in again] == [_strip(r) for r in recs]


def test_same_seed_identical_files_other_dir(study, tmp_path):
    out, recs, _ = study
    other = run_study(tmp_path, seed0=7, **TINY)
    assert [_strip(r) for r in other] == [_strip(r) for r in recs]
    for p in _files(out):
        a = json.loads(p.read_text())
        b = json.loads((tmp_path / p.relative_to(out)).read_text())
        assert _strip(a) == _strip(b)
    different = run_study(tmp_path / "s8", seed0=8, **dict(TINY, algorithms=["ga"], runs=1))
    assert different[0]["seed"] != recs[0]["seed"]


@pytest.mark.slow
def test_process_pool_executor_matches_default_pool_and_serial(study, tmp_path):
    """An explicit ProcessPoolExecutor gives the records of the default pool (threads included:
    the thread decision is cpu_count // workers on the machine) and, but for threads, of the
    serial study."""
    out, recs, _ = study
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(2, mp_context=ctx) as ex:
        par = run_study(tmp_path / "passed", seed0=7, runner=Runner(ex, 2), **TINY)
    with Runner(jobs=2) as runner:
        pool = run_study(tmp_path / "default", seed0=7, runner=runner, **TINY)
    assert all(r["threads"] == max(1, (os.cpu_count() or 1) // 2) for r in par)
    assert [_strip(r) for r in par] == [_strip(r) for r in pool]
    strip = lambda r: {k: v for k, v in _strip(r).items() if k != "threads"}
    assert [strip(r) for r in par] == [strip(r) for r in recs]


def test_thread_pool_executor_matches_serial(study, tmp_path):
    """Any concurrent.futures.Executor serves (the seam a Dask executor uses); the parent writes the files."""
    out, recs, _ = study
    with cf.ThreadPoolExecutor(1) as ex:
        got = run_study(tmp_path, seed0=7, runner=Runner(ex, 1), **TINY)
        assert ex.submit(int, 1).result() == 1  # a passed executor is not shut down by the study
    assert [_strip(r) for r in got] == [_strip(r) for r in recs]
    assert [_strip(read_unit(unit_path(tmp_path, r["plant"], r["algorithm"], r["run"]))) for r in got] == \
        [_strip(r) for r in recs]


# ------------------------------------------------------------------ interruption
@pytest.mark.slow
def test_killed_study_keeps_finished_units_and_resumes(tmp_path, start_study):
    out = tmp_path / "killed"
    proc = start_study(out, 2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept = _files(out)
    assert 2 <= len(kept) < 12
    for p in kept:  # every file there is complete
        assert read_unit(p)["J_polished"] is not None
    events = []
    recs = run_study(out, ["WW"], ["ga"], runs=12, budget=60, seed0=3, polish_options={"max_iter": 3},
                     progress=events.append)
    after = _files(out)
    assert all(after[p] == kept[p] for p in kept), "a finished unit was recomputed"
    assert sum(e.skipped for e in events) == len(kept)
    assert len(after) == 12 and not list(out.glob("WW/.*.tmp"))
    clean = run_study(tmp_path / "clean", ["WW"], ["ga"], runs=12, budget=60, seed0=3,
                      polish_options={"max_iter": 3})
    assert [_strip(r) for r in recs] == [_strip(r) for r in clean]


def test_interrupt_swallowed_inside_polish_writes_nothing(tmp_path, monkeypatch):
    """CasADi turns a Ctrl-C during Ipopt into a failed solve; the unit must not be recorded."""
    import toolkit.optimize.ipopt_polish as polish_module
    real = polish_module.polish

    def interrupted_polish(problem, x0, **kw):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
        except KeyboardInterrupt:
            pass  # swallowed, as CasADi/Ipopt do
        return real(problem, x0, **kw)

    monkeypatch.setattr(polish_module, "polish", interrupted_polish)
    with pytest.raises(KeyboardInterrupt):
        run_study(tmp_path, ["WW"], ["ga"], runs=2, budget=60, polish_options={"max_iter": 3})
    assert list(tmp_path.rglob("*.json")) == [] and list(tmp_path.rglob(".*.tmp")) == []
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


# ------------------------------------------------------------------ CLI
@pytest.mark.slow
@pytest.mark.parametrize("args", [["--runs", "0"], ["--plants", "WB,XX"], ["--algorithms", "ga,pso"],
                                  ["--nonsense"], ["--linear-solver", "nope"], ["--ipopt", "tool=1"]])
def test_cli_bad_arguments_one_line_exit_2(args):
    r = subprocess.run([PY, str(ROOT / "studies" / "reproduce.py"), *args], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "error" in r.stderr
    assert r.stdout == ""


@pytest.mark.slow
def test_cli_runs_and_resumes(tmp_path):
    cmd = [PY, str(ROOT / "studies" / "reproduce.py"), "--plants", "WW", "--algorithms", "ca", "--runs", "1",
           "--budget", "60", "--jobs", "1", "--out", str(tmp_path / "res"), "--no-report"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "[1/1] WW ca run 0: J = " in r.stdout and "total wall time" in r.stdout
    meta = json.loads((tmp_path / "res" / "study.json").read_text())
    assert meta["units"] == 1 and meta["computed_units"] == 1 and meta["wall_time"] > 0
    r2 = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r2.returncode == 0 and "already done" in r2.stdout
    meta2 = json.loads((tmp_path / "res" / "study.json").read_text())
    assert meta2["wall_time"] == meta["wall_time"]  # a pure resume keeps the computing run's time
    assert len(load_results(tmp_path / "res")) == 1


@pytest.mark.slow
def test_stability_mode_is_recorded_and_part_of_a_finished_unit(study, tmp_path):
    """The paper's plain cost (stability="ignore") gives records of their own: a study asked in
    the other mode recomputes them, and a bad mode is refused."""
    out, recs, _ = study
    plain = run_study(tmp_path, seed0=7, stability="ignore", **TINY)
    assert all(r["stability"] == "ignore" and r["guard"] is None for r in plain)
    assert all(isinstance(r["stable"], bool) and isinstance(r["stable_ea"], bool) for r in plain)
    again = run_study(tmp_path, seed0=7, **TINY)                       # stability="require"
    assert all(r["stability"] == "require" for r in again)
    assert [r["J_polished"] for r in again] == [r["J_polished"] for r in recs]
    with pytest.raises(ValueError, match="stability"):
        run_study(tmp_path, seed0=7, stability="maybe", **TINY)


def test_write_study_meta_keeps_the_timing_of_the_computing_run(tmp_path):
    from toolkit.study import write_study_meta
    path = tmp_path / "study.json"
    first = write_study_meta(path, {"plants": ["WB"], "wall_time": 120.0, "jobs": 2}, ("plants",), computed=5)
    assert read_unit(path) == first
    resumed = write_study_meta(path, {"plants": ["WB"], "wall_time": 0.1, "jobs": 1}, ("plants",), computed=0)
    assert resumed["wall_time"] == 120.0 and resumed["jobs"] == 2
    other = write_study_meta(path, {"plants": ["VL"], "wall_time": 0.2, "jobs": 1}, ("plants",), computed=0)
    assert other["wall_time"] == 0.2                       # a different study: its own timing
    again = write_study_meta(path, {"plants": ["VL"], "wall_time": 9.0, "jobs": 1}, ("plants",), computed=3)
    assert again["wall_time"] == 9.0                       # computed something: the new timing
