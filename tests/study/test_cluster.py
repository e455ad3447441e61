"""Studies on a real Dask LocalCluster (worker processes): same records as the local pool, a killed
worker's unit rerun elsewhere, an unreachable scheduler as one line, a worker without a compiler."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

from toolkit.study import Runner, load_results, run_study  # noqa: E402
from toolkit.study.cluster import ClusterError, cluster_executor, worker_count  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
#: A small tuning study (WW: the cheapest cost), 6 units of a few seconds each.
STUDY = dict(plants=["WW"], algorithms=["ga", "ca"], runs=3, budget=150, seed0=7, polish_options={"max_iter": 4})
#: Fields that differ between runs by nature (timings, the software and platform).
VOLATILE = {"wall_time", "versions", "breakdown"}  # breakdown: seconds by phase


def _strip(recs):
    """The records without their volatile fields, in plant/algorithm/run order."""
    recs = sorted(recs, key=lambda r: (r["plant"], r["algorithm"], r["run"]))
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in recs]


@pytest.fixture(scope="module")
def local_records(tmp_path_factory):
    """The study on the local process pool of 2 workers (the reference)."""
    out = tmp_path_factory.mktemp("local") / "res"
    with Runner(jobs=2) as runner:
        run_study(out, runner=runner, **STUDY)
    return _strip(load_results(out))


@pytest.fixture(scope="module")
def executor():
    with cluster_executor(local_workers=2) as ex:
        yield ex


@pytest.mark.slow
def test_records_identical_to_local_pool(executor, local_records, tmp_path):
    events, held = [], []

    def progress(p):
        events.append(p)
        held.append(len(executor._client.futures))

    recs = run_study(tmp_path / "res", runner=Runner(executor, worker_count(executor)), progress=progress,
                     **STUDY)
    assert _strip(recs) == local_records == _strip(load_results(tmp_path / "res"))
    assert all(r["threads"] == 1 for r in recs)  # a --nthreads 1 worker: one thread per unit
    # every unit names its worker, and the per-worker counts add up
    workers = set(executor._client.scheduler_info()["workers"])
    assert {e.worker for e in events} <= workers
    assert sum(n for _, n in events[-1].workers) == len(events) == 6
    # stored units release their results on the cluster (a dying worker does not take them along)
    assert held[-1] < len(events)
    # a re-run resumes: nothing is submitted
    again = []
    run_study(tmp_path / "res", runner=Runner(executor), progress=again.append, **STUDY)
    assert all(e.skipped and e.worker is None for e in again)


@pytest.mark.slow
def test_killed_worker_unit_reruns_elsewhere(executor, local_records, tmp_path):
    client = executor._client
    pids = client.run(os.getpid)
    killed = []

    def progress(p):
        if killed:
            return
        busy = [w for w, tasks in client.processing().items() if tasks and w in pids]
        if busy:  # SIGKILL a worker in the middle of a unit; its nanny starts a new one
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])

    recs = run_study(tmp_path / "res", runner=Runner(executor), progress=progress, **STUDY)
    assert killed, "no worker was busy to be killed"
    assert _strip(recs) == local_records
    deadline = time.time() + 60  # the nanny restores the worker for the next test
    while worker_count(executor) < 2:
        assert time.time() < deadline
        time.sleep(0.2)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line_error_in_bounded_time(tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.perf_counter()
    with pytest.raises(ClusterError, match=f"cannot reach the Dask scheduler at {address} within 1 s$"):
        with cluster_executor(address, timeout=1):
            pass
    assert time.perf_counter() - t0 < 10
    # the script: one line on stderr, exit status 2, nothing computed
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, str(ROOT / "studies" / "reproduce.py"), "--quick", "--plants", "WB",
                           "--scheduler", address, "--out", str(tmp_path / "res"), "--no-report"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and address in err[0] and err[0].startswith("reproduce.py: error: cannot reach")
    assert time.perf_counter() - t0 < 60
    assert not list((tmp_path / "res").glob("*/*.json"))


@pytest.mark.slow
def test_jobs_and_cluster_flags_are_exclusive(tmp_path):
    for extra in (["--jobs", "2", "--local-cluster", "2"], ["--scheduler", "tcp://127.0.0.1:1", "--local-cluster", "2"]):
        proc = subprocess.run([sys.executable, str(ROOT / "studies" / "nxn.py"), "--quick", *extra,
                               "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


#: One tuning unit, its record (without timings) as JSON on stdout, and how its cost ran.
UNIT = """
import json, sys
from toolkit.study.runner import cached_problem
from toolkit.study.tuning_study import tuning_unit, unit_seed
spec = dict(plant="WW", algorithm="ca", run=0, seed=unit_seed(7, "WW", "ca", 0), seed0=7, budget=150, step=None,
            polish_options={"max_iter": 4}, stability="require")
rec = tuning_unit(spec, threads=1)
print(json.dumps({"how": cached_problem("WW").how, "rec": {k: v for k, v in rec.items() if k not in %r}}))
""" % (VOLATILE,)


@pytest.mark.slow
def test_worker_without_compiler_gives_identical_record(tmp_path):
    """A machine without a C compiler (and an empty cache) runs the unit on CasADi's VM, says so, and
    gives the same record as the compiled cost."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), TOOLKIT_CACHE=str(tmp_path / "cache"))
    compiled = subprocess.run([sys.executable, "-c", UNIT], env=env, capture_output=True, text=True, timeout=300)
    bare = dict(env, PATH=str(Path(sys.executable).parent), TOOLKIT_CACHE=str(tmp_path / "empty"))
    bare.pop("CC", None)
    vm = subprocess.run([sys.executable, "-c", UNIT], env=bare, capture_output=True, text=True, timeout=300)
    a, b = json.loads(compiled.stdout), json.loads(vm.stdout)
    assert a["how"] in ("compiled", "cached") and b["how"] == "vm"
    assert "CompilerWarning" in vm.stderr and "virtual machine" in vm.stderr
    assert a["rec"] == b["rec"]
