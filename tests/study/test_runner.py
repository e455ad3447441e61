"""The one study runner: units, stores, resume, executors, the thread decision, interruption."""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolkit.study.runner import (FileStore, KeyedStore, MemoryStore, Phase, Runner, Unit, counting, run_phase, run_units,
                                  worker_threads)
from toolkit.study.store import read_unit
from toolkit.study.runner import ORPHAN_POLL

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def square(spec, threads=1):
    """A unit: the record of ``spec["x"]`` (non-finite for x < 0), with the threads it got."""
    x = spec["x"]
    return {"x": x, "y": x * x if x >= 0 else math.inf, "threads": threads}


def _units(tmp_path, xs, store=None, matches=None):
    store = store or FileStore()
    return [Unit(("u", x), square, {"x": x}, store,
                 tmp_path / f"{x}.json" if isinstance(store, FileStore) else str(x), matches) for x in xs]


def test_serial_records_in_unit_order_and_files_written(tmp_path):
    events = []
    recs = run_units(_units(tmp_path, [3, 1, 2]), progress=events.append, order=lambda u: u.spec["x"])
    assert [r["x"] for r in recs] == [3, 1, 2]  # results in unit order
    assert [e.unit.spec["x"] for e in events] == [1, 2, 3]  # computed in submission order
    assert [e.done for e in events] == [1, 2, 3] and events[-1].remaining == 0.0
    assert all(not e.skipped and e.total == 3 for e in events)
    assert read_unit(tmp_path / "2.json") == {"x": 2, "y": 4, "threads": worker_threads(1)}


def test_resume_matches_and_fresh(tmp_path):
    run_units(_units(tmp_path, [1, 2]))
    before = {p: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    events = []
    again = run_units(_units(tmp_path, [1, 2, 3]), progress=events.append)
    assert [e.skipped for e in events] == [True, True, False] and [r["y"] for r in again] == [1, 4, 9]
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())
    # a stored record that does not match the unit's identity is recomputed
    events = []
    run_units(_units(tmp_path, [1, 2], matches=lambda rec: rec["x"] != 2), progress=events.append)
    assert [e.skipped for e in events] == [True, False]
    events = []
    run_units(_units(tmp_path, [1, 2]), fresh=True, progress=events.append)
    assert not any(e.skipped for e in events)


def test_stores_and_their_codecs(tmp_path):
    keyed = KeyedStore(tmp_path / "k.json", "test-1", nonfinite="string")
    recs = run_units(_units(tmp_path, [-1, 2], keyed))
    assert recs[0]["y"] == math.inf  # what the store gives back
    data = json.loads((tmp_path / "k.json").read_text())
    assert data["schema"] == "test-1" and data["entries"]["-1"]["y"] == "inf"
    events = []
    again = run_units(_units(tmp_path, [-1, 2], KeyedStore(tmp_path / "k.json", "test-1", nonfinite="string")),
                      progress=events.append)
    assert all(e.skipped for e in events) and again == recs
    # a file store writes null for inf; a memory store keeps nothing
    assert run_units(_units(tmp_path, [-1]))[0]["y"] is None
    mem = MemoryStore()
    assert run_units(_units(tmp_path, [-2], mem))[0]["y"] == math.inf
    assert not (tmp_path / "-2.json").exists()


def test_passed_executor_is_used_and_left_open(tmp_path):
    with cf.ThreadPoolExecutor(2) as ex:
        recs = run_units(_units(tmp_path, [1, 2, 3]), runner=Runner(ex, 2))
        assert ex.submit(int, 7).result() == 7
    assert [r["y"] for r in recs] == [1, 4, 9]
    # the thread decision: the CPU count of the machine over the workers sharing it
    assert {r["threads"] for r in recs} == {max(1, (os.cpu_count() or 1) // 2)}
    assert [read_unit(tmp_path / f"{x}.json")["y"] for x in (1, 2, 3)] == [1, 4, 9]  # the parent wrote them


def pid(spec, threads=1):
    """A unit: the process it ran in."""
    return {"x": spec["x"], "pid": os.getpid()}


@pytest.mark.slow
def test_a_passed_runner_keeps_its_pool_from_phase_to_phase(tmp_path):
    """Phases run on a runner passed to them share its pool (started once), which stays open
    between them and closes with the runner."""
    store = MemoryStore()
    with Runner(jobs=2) as runner:
        first = run_units([Unit(("a", x), pid, {"x": x}, store, f"a{x}") for x in range(4)], runner=runner)
        pool = runner._own
        second = run_units([Unit(("b", x), pid, {"x": x}, store, f"b{x}") for x in range(4)], runner=runner)
        assert pool is not None and runner._own is pool
        ran = {r["pid"] for r in first + second}
        assert os.getpid() not in ran and ran <= set(pool._processes)  # the one pool's workers ran both
    assert runner._own is None


def test_a_phase_is_data_run_by_the_runner_it_is_handed(tmp_path):
    """A :class:`Phase` names its store, unit and locations; the runner it is handed runs it,
    except a local phase, which runs in this process whatever the runner's pool."""
    phase = Phase("squares", FileStore(), square, location=lambda key, spec: tmp_path / f"{key[1]}.json",
                  matches=lambda rec, spec: rec["x"] == spec["x"])
    specs = {("u", x): {"x": x} for x in (1, 2)}
    assert [r["y"] for r in run_phase(phase, specs)] == [1, 4]
    assert read_unit(tmp_path / "2.json")["y"] == 4
    events = []
    run_phase(phase, specs, progress=events.append)
    assert [(e.skipped, e.phase) for e in events] == [(True, "squares"), (True, "squares")]
    here = Phase("pids", MemoryStore(), pid, local=True)
    with Runner(jobs=2) as runner:
        recs = runner.run_phase(here, {("p", x): {"x": x} for x in range(3)})
        assert runner._own is None and {r["pid"] for r in recs} == {os.getpid()}
        count, report = counting()
        runner.run_phase(Phase("pids", MemoryStore(), pid), {("q", x): {"x": x} for x in range(3)}, progress=report)
        assert count == [3] and runner._own is not None


def test_worker_threads():
    cpus = os.cpu_count() or 1
    assert worker_threads() == cpus and worker_threads(1) == cpus
    assert worker_threads(2) == max(1, cpus // 2) and worker_threads(10 * cpus) == 1


def test_a_failing_unit_stops_the_run_and_keeps_the_finished(tmp_path):
    units = _units(tmp_path, [1, 2]) + [Unit(("u", "bad"), square, {"x": None}, FileStore(), tmp_path / "bad.json")]
    with Runner() as runner, pytest.raises(TypeError):
        runner.run(units)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["1.json", "2.json"]


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_study_stops_its_pool_and_says_how_to_resume(tmp_path, sig):
    """Ctrl-C or SIGTERM of a study on the default pool: exit 130, one line on how to resume,
    every finished unit kept whole, the pool's workers gone."""
    out = tmp_path / "res"
    cmd = [PY, str(ROOT / "studies" / "reproduce.py"), "--plants", "WW", "--algorithms", "ga", "--runs", "12",
           "--budget", "60", "--jobs", "2", "--out", str(out), "--no-report"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while not list(out.glob("WW/*.json")):
            assert proc.poll() is None and time.time() < deadline
            time.sleep(0.05)
        workers = [c for c in _children(proc.pid)]
        assert workers, "the study runs no pool"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].endswith("run the same command again to resume")
    assert "Traceback" not in err
    kept = sorted(out.glob("WW/*.json"))
    assert 1 <= len(kept) < 12 and all(read_unit(p)["J_polished"] is not None for p in kept)
    deadline = time.time() + 10
    while any(_running(w) for w in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_running(w) for w in workers), "the pool's workers kept running"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_pool_workers_of_a_killed_study_leave(tmp_path, start_study):
    """SIGKILL of the parent (no chance to stop its pool): the workers notice and exit."""
    proc = start_study(tmp_path / "orphans", 1, jobs=2)
    try:
        workers = [c for c in _children(proc.pid) if _running(c)]
        assert workers, "the study runs no pool"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.time() + 10 * ORPHAN_POLL + 10
    while any(_running(w) for w in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_running(w) for w in workers), "orphaned workers kept running"




def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False
