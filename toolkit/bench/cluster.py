"""``python -m toolkit.bench.cluster``: a study on a Dask cluster against the local process pool.

In one run, on this machine:

* **Overhead.** ``studies/reproduce.py`` (the full study, or ``--quick``; ``--no-report``,
  ``--fresh``) on the local process pool of ``workers`` processes and on a
  ``--local-cluster`` of as many single-threaded Dask workers: the wall times of the whole
  script (cluster start included) and their ratio, and the per-unit scheduling overhead,
  both from the two studies (extra wall time x workers / units) and from no-op units
  (one round trip each through the runner: submit, run on a worker, return, progress).
  The records of the two studies are compared (all fields but timings and versions).
* **Scaling.** The same study on a cluster of 1 worker, and the projected wall time of the
  30-run analysis (``studies/analysis.py``: 4 plants x 5 optimizers x 30 runs of the EA
  alone, then the robustness analyses of up to 9 methods per plant with 64 corners) on 8,
  32 and 128 single-core workers, by list scheduling (each free worker takes the next
  unit, in the runner's order) of per-unit times taken from the measured study: an EA
  unit the mean EA time of its plant and optimizer (DE and CMA-ES, which the paper study
  does not run, the mean over its plant's EAs), a robustness unit the measured mean of its
  plant at 32 corners times 2. Two bounds are printed with each projection: the longest
  unit (no number of workers goes below it) and the scheduling bound (units x the no-op
  overhead per unit: the parent and the scheduler handle units one at a time).

Run it alone on the machine (``flock /work/timing.lock`` where machines are shared); it
takes several times the study's wall time.
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..study.analysis_study import ALGORITHMS as ANALYSIS_ALGORITHMS  # the analysis study's optimizers

__all__ = ["run_cluster_bench", "format_cluster_bench", "project_wall", "noop_overhead", "analysis_unit_times",
           "ANALYSIS_RUNS", "ANALYSIS_ALGORITHMS", "ANALYSIS_METHODS", "PROJECTED_WORKERS"]

ROOT = Path(__file__).resolve().parents[2]
#: The 30-run analysis (``studies/analysis.py`` defaults) that is projected.
ANALYSIS_RUNS = 30
#: Robustness units per plant (at most: :data:`toolkit.study.analysis_study.METHODS`) and their corners.
ANALYSIS_METHODS = 9
ANALYSIS_CORNERS_OVER_PAPER = 64 / 32
PROJECTED_WORKERS = (8, 32, 128)
NOOP_UNITS = 200
VOLATILE = ("wall_time", "versions", "seconds", "breakdown")


def _noop(spec, threads=1):
    """A unit that computes nothing (top level: executors pickle it)."""
    return {"i": spec}


def noop_overhead(executor=None, jobs: int = 2, n: int = NOOP_UNITS) -> float:
    """Seconds per unit of ``n`` no-op units through :class:`toolkit.study.Runner`.

    Parameters
    ----------
    executor : concurrent.futures.Executor, optional
        Default: the runner's local process pool of ``jobs`` workers (started before timing).
    jobs : int
    n : int

    Returns
    -------
    float
        Wall time over ``n``: the round trip of one unit when units follow each other.
    """
    from ..study.runner import MemoryStore, Runner, Unit
    store = MemoryStore()
    units = [Unit(i, _noop, i, store, None) for i in range(n)]
    with Runner(executor, jobs=jobs) as runner:
        runner.run(units[: 2 * jobs])  # start the pool's workers, warm the connections
        t0 = time.perf_counter()
        runner.run(units)
        return (time.perf_counter() - t0) / n


def project_wall(times, workers: int, overhead: float = 0.0) -> dict:
    """Projected wall time of units of the given durations on ``workers`` single-core workers.

    Parameters
    ----------
    times : sequence of float
        Seconds per unit, in the order the units are submitted.
    workers : int
    overhead : float
        Seconds of scheduling per unit (added to each unit, and the scheduling bound).

    Returns
    -------
    dict
        ``wall`` (list schedule: each free worker takes the next unit), ``longest_unit``,
        ``work_bound`` (total / workers) and ``scheduling_bound`` (units x overhead).
    """
    free = [0.0] * max(1, int(workers))
    for t in times:
        heapq.heapreplace(free, free[0] + float(t) + overhead)
    return {"workers": int(workers), "wall": max(max(free), len(times) * overhead),
            "longest_unit": max(times, default=0.0), "work_bound": sum(times) / max(1, int(workers)),
            "scheduling_bound": len(times) * overhead}


def _reproduce(out: Path, extra: list, quick: bool) -> float:
    cmd = [sys.executable, str(ROOT / "studies" / "reproduce.py"), "--out", str(out), "--no-report", "--fresh",
           *(["--quick"] if quick else []), *extra]
    print("  $ " + " ".join(cmd[1:]), flush=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[1:3])} ... exited with {proc.returncode}:\n{proc.stdout[-2000:]}")
    print(f"    {wall:.1f} s", flush=True)
    return wall


def _records(out: Path) -> dict:
    """Every stored file of a study, without its volatile fields."""
    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in VOLATILE}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x
    return {str(p.relative_to(out)): strip(json.loads(p.read_text())) for p in sorted(out.rglob("*.json"))
            if p.name != "study.json"}


def _unit_times(out: Path) -> tuple[dict, dict]:
    """Mean EA seconds per (plant, algorithm) and mean robustness seconds per plant of a study."""
    from ..study.tuning_study import load_results
    ea: dict = {}
    for r in load_results(out):
        ea.setdefault((r["plant"], r["algorithm"]), []).append(r["wall_time"]["ea"])
    rob: dict = {}
    entries = json.loads((out / "report-robustness.json").read_text())["entries"]
    for e in entries.values():
        rob.setdefault(e["plant"], []).append(e["seconds"])
    mean = lambda v: sum(v) / len(v)  # noqa: E731
    return {k: mean(v) for k, v in ea.items()}, {k: mean(v) for k, v in rob.items()}


def analysis_unit_times(ea: dict, rob: dict) -> list[float]:
    """Per-unit seconds of the 30-run analysis, in the order its runner submits them (see the module notes).

    Parameters
    ----------
    ea : dict
        Mean EA seconds per ``(plant, algorithm)``.
    rob : dict
        Mean robustness seconds per plant at the paper study's corners.

    Returns
    -------
    list of float
    """
    plants = list(dict.fromkeys(p for p, _ in ea))
    per_plant = {p: sum(t for (q, _), t in ea.items() if q == p) / sum(q == p for q, _ in ea) for p in plants}
    times = [ea.get((p, a), per_plant[p]) for r in range(ANALYSIS_RUNS) for a in ANALYSIS_ALGORITHMS for p in plants]
    times += [rob[p] * ANALYSIS_CORNERS_OVER_PAPER for p in plants for _ in range(ANALYSIS_METHODS)]
    return times


def run_cluster_bench(workers: int = 2, quick: bool = False, keep: Path | None = None) -> dict:
    """Run the measurements of the module notes and return them.

    Parameters
    ----------
    workers : int
        Local pool processes and cluster workers of the overhead comparison.
    quick : bool
        ``studies/reproduce.py --quick`` instead of the full study (to try the benchmark).
    keep : path, optional
        Folder for the studies' results (default: a temporary folder, removed).

    Returns
    -------
    dict
        ``pool``, ``cluster``, ``cluster_1`` (script wall times, s), ``ratio``, ``units``,
        ``overhead_study``, ``overhead_noop_cluster``, ``overhead_noop_pool`` (s per unit),
        ``identical`` (records of pool and cluster), ``projection`` (list of
        :func:`project_wall` results for :data:`PROJECTED_WORKERS`), ``analysis_units``.
    """
    from ..study.cluster import cluster_executor
    tmp = None if keep is not None else tempfile.TemporaryDirectory(prefix="bench-cluster-")
    base = Path(keep) if keep is not None else Path(tmp.name)
    try:
        print(f"bench cluster: studies/reproduce.py{' --quick' if quick else ''} on {workers} local processes, "
              f"then on a local Dask cluster of {workers} and of 1 worker", flush=True)
        pool = _reproduce(base / "pool", ["--jobs", str(workers)], quick)
        cluster = _reproduce(base / "cluster", ["--local-cluster", str(workers)], quick)
        one = _reproduce(base / "cluster-1", ["--local-cluster", "1"], quick)
        a, b = _records(base / "pool"), _records(base / "cluster")
        identical = a == b
        ea, rob = _unit_times(base / "pool")
        n_units = len([k for k in a if k.count("/") == 1 and not k.startswith("report-")])
        print(f"  no-op units: {NOOP_UNITS} on each executor", flush=True)
        noop_pool = noop_overhead(None, jobs=workers)
        with cluster_executor(local_workers=workers) as ex:
            noop_cluster = noop_overhead(ex, jobs=workers)
    finally:
        if tmp is not None:
            tmp.cleanup()
    times = analysis_unit_times(ea, rob)
    return {"workers": workers, "quick": quick, "pool": pool, "cluster": cluster, "cluster_1": one,
            "ratio": cluster / pool, "units": n_units, "identical": identical,
            "overhead_study": (cluster - pool) * workers / max(1, n_units),
            "overhead_noop_cluster": noop_cluster, "overhead_noop_pool": noop_pool,
            "analysis_units": len(times), "analysis_cpu": sum(times),
            "projection": [project_wall(times, w, noop_cluster) for w in PROJECTED_WORKERS]}


def format_cluster_bench(res: dict) -> str:
    """The printed table of :func:`run_cluster_bench`'s result.

    Parameters
    ----------
    res : dict

    Returns
    -------
    str
    """
    w = res["workers"]
    study = "studies/reproduce.py" + (" --quick" if res["quick"] else "") + f" ({res['units']} tuning units)"
    lines = [
        f"overhead, {study}, whole script:",
        f"  local process pool, {w} processes   {res['pool']:8.1f} s",
        f"  local Dask cluster, {w} workers     {res['cluster']:8.1f} s   ratio {res['ratio']:.3f} (target <= 1.15)",
        f"  records identical (all fields but timings and versions): {'yes' if res['identical'] else 'NO'}",
        f"  scheduling overhead per unit: {res['overhead_study']:+.3f} s from the two studies; "
        f"no-op round trip {1e3 * res['overhead_noop_cluster']:.2f} ms on the cluster, "
        f"{1e3 * res['overhead_noop_pool']:.2f} ms on the pool",
        "scaling, the same study:",
        f"  local Dask cluster, 1 worker       {res['cluster_1']:8.1f} s",
        f"  local Dask cluster, {w} workers     {res['cluster']:8.1f} s   speed-up {res['cluster_1'] / res['cluster']:.2f}",
        f"projected 30-run analysis (studies/analysis.py): {res['analysis_units']} units, "
        f"{res['analysis_cpu'] / 60:.1f} min of single-core work (per-unit times measured above):",
        "  workers   projected wall   longest-unit bound   work bound   scheduling bound",
    ]
    for p in res["projection"]:
        lines.append(f"  {p['workers']:7d}   {p['wall']:12.1f} s   {p['longest_unit']:16.1f} s   "
                     f"{p['work_bound']:8.1f} s   {p['scheduling_bound']:14.2f} s")
    return "\n".join(lines)


class _Parser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit status 2 (the bench stage comes before ``toolkit.cli``)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return int(text)


def main(argv=None) -> int:
    """``python -m toolkit.bench.cluster [--quick] [--workers N] [--keep DIR] [--json]``.

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
        Exit status.
    """
    ap = _Parser(prog="python -m toolkit.bench.cluster", description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=_positive, default=2, help="pool processes and cluster workers (default 2)")
    ap.add_argument("--quick", action="store_true", help="the quick study (to try the benchmark)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the studies' results in this folder")
    ap.add_argument("--json", action="store_true", help="print the measurements as JSON")
    args = ap.parse_args(argv)
    res = run_cluster_bench(args.workers, args.quick, args.keep)
    print(json.dumps(res, indent=1) if args.json else format_cluster_bench(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
