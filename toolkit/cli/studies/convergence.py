"""Convergence of the GA, ES and CA on the paper's plants: best J against evaluations.

Every (plant, algorithm, run) unit runs the evolutionary algorithm alone (no
polish) on ``Problem(plant).cost_batch`` for ``--budget`` evaluations, with the
seed that ``studies/reproduce.py`` gives the same unit (``toolkit.study.unit_seed``
with ``--seed`` as seed0), so runs 0-4 are exactly the EA runs of the paper
study. Each evaluation's cost is recorded, so the best cost after ``n``
evaluations is known exactly for every ``n``. All three algorithms are budget
independent (no schedule depends on the budget), so the best after ``n``
evaluations of a long run is what a run with budget ``n`` returns, except for
the random draws of its final, truncated generation.

Output (``--out``, default ``results/convergence/``):

* ``convergence.json``: settings, every unit (seed, time, improvements of the
  best cost ``[(evaluations, J)]``, best gains at every grid budget) and the
  summary: per plant and algorithm the median, min, max and mean of the best
  J over the runs at every grid budget, the budgets at which the median, the
  mean and the worst run get within 1 % of the paper's Table III mean, the
  chosen default budget and the table at it (with the closed-loop stability
  of every run's best gains);
* ``convergence.pdf``: best J / paper mean against evaluations, median line and
  min-max band over the runs, one panel per plant.

The default budget is the smallest round number (``ROUND_BUDGETS``) at which,
for every plant and algorithm, both the median and the mean over all runs of
the best J are ``<= 1.01`` times the paper's mean for that algorithm.

Examples::

    .venv/bin/python studies/convergence.py                      # 10 runs, budget 20000, all plants
    .venv/bin/python studies/convergence.py --runs 3 --budget 5000 --plants WB
    .venv/bin/python studies/convergence.py --replot             # summary + figure from the JSON
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from . import ROOT

import toolkit
from toolkit.cli.args import Parser, budget_int, jobs_int, names, runs_int, seed_int

#: Candidate values of DEFAULT_BUDGET.
ROUND_BUDGETS = (1000, 1500, 2000, 2500, 3000, 4000, 5000, 6000, 7000, 8000, 9000, 10000,
                 12000, 15000, 20000, 25000, 30000, 40000, 50000)
#: Grid of budgets at which the curves are tabulated (step; the round budgets are added).
GRID_STEP = 250
#: Relative tolerance of the criterion: best J <= (1 + TOL) * paper mean.
TOL = 0.01
ALGORITHMS = toolkit.PAPER_ALGORITHMS
PLANTS = toolkit.PAPER_PLANTS

def _problem(plant: str):
    """The plant's Problem on one CasADi thread (the per-evaluation times are one thread's)."""
    from toolkit.study.runner import cached_problem
    return cached_problem(plant, workers=1)


def grid(budget: int) -> list[int]:
    """Budgets at which the curves are tabulated: multiples of GRID_STEP, the round
    budgets, and ``budget`` itself, up to ``budget``."""
    g = set(range(GRID_STEP, budget + 1, GRID_STEP)) | {b for b in ROUND_BUDGETS if b <= budget}
    return sorted(g | {budget})


def run_unit(spec: dict, threads: int = 1) -> dict:
    """Run one EA for the whole budget and record the best cost after every evaluation
    (on one CasADi thread whatever ``threads`` the runner offers: the timings are per thread)."""
    from toolkit import OPTIMIZERS
    from toolkit.optimize.common import clean_costs

    problem = _problem(spec["plant"])
    costs, rows, t_fun = [], [], [0.0]

    def fun(X):
        t = time.perf_counter()
        J = problem.cost_batch(X)
        t_fun[0] += time.perf_counter() - t
        costs.append(clean_costs(J, X.shape[0]))
        rows.append(np.array(X, dtype=float))
        return J

    t0, c0 = time.perf_counter(), time.process_time()
    res = OPTIMIZERS[spec["algorithm"]](fun, problem.bounds, budget=spec["budget"], seed=spec["seed"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    f = np.concatenate(costs)
    X = np.vstack(rows)
    best = np.minimum.accumulate(f)
    improved = np.flatnonzero(np.r_[True, best[1:] < best[:-1]])
    # best gains after n evaluations: the first argmin among the first n costs
    x_at = {}
    for n in grid(spec["budget"]):
        k = improved[np.searchsorted(improved, n, side="right") - 1]
        x_at[str(n)] = X[k].tolist()
    assert res.nfev == f.size == spec["budget"] and best[-1] == res.fun
    return {**spec, "nfev": int(res.nfev), "J": float(res.fun), "x": np.asarray(res.x).tolist(),
            "improvements": [[int(k + 1), float(best[k])] for k in improved],
            "x_at": x_at, "time": wall, "cpu": cpu, "time_cost": t_fun[0],
            "options": res.options}


def best_at(unit: dict, n: int) -> float:
    """Best cost of ``unit`` after ``n`` evaluations."""
    imp = unit["improvements"]
    ks = [k for k, _ in imp]
    i = int(np.searchsorted(ks, n, side="right")) - 1
    return imp[i][1] if i >= 0 else math.inf


def _first(budgets, ok) -> int | None:
    """First budget from which ``ok`` stays true (``ok`` is monotone here anyway)."""
    for i, b in enumerate(budgets):
        if all(ok[i:]):
            return b
    return None


def summarise(units: list[dict], budget: int, tol: float = TOL) -> dict:
    """Curves, budgets to the criterion and the chosen default budget."""
    from toolkit.plants import paper

    budgets = grid(budget)
    plants = [p for p in PLANTS if any(u["plant"] == p for u in units)]
    out = {"grid": budgets, "tol": tol, "plants": {}}
    for p in plants:
        out["plants"][p] = {}
        for a in ALGORITHMS:
            us = sorted((u for u in units if u["plant"] == p and u["algorithm"] == a),
                        key=lambda u: u["run"])
            if not us:
                continue
            ref = paper.TABLE3[p][a][0]
            B = np.array([[best_at(u, n) for n in budgets] for u in us])  # runs x grid
            with np.errstate(invalid="ignore"):
                mean = B.mean(axis=0)
            entry = {
                "paper_mean": ref, "runs": [u["run"] for u in us],
                "median": np.median(B, axis=0).tolist(), "min": B.min(axis=0).tolist(),
                "max": B.max(axis=0).tolist(), "mean": mean.tolist(),
                "budget_median": _first(budgets, np.median(B, axis=0) <= (1 + tol) * ref),
                "budget_mean": _first(budgets, mean <= (1 + tol) * ref),
                "budget_worst": _first(budgets, B.max(axis=0) <= (1 + tol) * ref),
            }
            out["plants"][p][a] = entry

    def all_ok(b, keys):
        i = budgets.index(b)
        return all(e[k][i] <= (1 + tol) * e["paper_mean"]
                   for pe in out["plants"].values() for e in pe.values() for k in keys)

    rounds = [b for b in ROUND_BUDGETS if b in budgets]
    out["default_budget_median"] = next((b for b in rounds if all_ok(b, ("median",))), None)
    out["default_budget"] = next((b for b in rounds if all_ok(b, ("median", "mean"))), None)
    return out


def table(units: list[dict], n: int, runs: int | None = None) -> dict:
    """Mean, std (ddof=1, as Table III), min, max of the best J after ``n``
    evaluations over runs ``0..runs-1`` (all runs if None)."""
    from toolkit.plants import paper

    out = {}
    for p in PLANTS:
        for a in ALGORITHMS:
            us = [u for u in units if u["plant"] == p and u["algorithm"] == a
                  and (runs is None or u["run"] < runs)]
            if not us:
                continue
            v = np.array([best_at(u, n) for u in us])
            ref = paper.TABLE3[p][a][0]
            with np.errstate(invalid="ignore"):
                out[f"{p}/{a}"] = {"n_runs": len(v), "mean": float(v.mean()),
                                   "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                                   "min": float(v.min()), "max": float(v.max()),
                                   "paper_mean": ref, "ratio": float(v.mean() / ref),
                                   "ok": bool(v.mean() <= (1 + TOL) * ref)}
    return out


def stability(units: list[dict], n: int) -> dict:
    """Sampled spectral radius of every run's best gains after ``n`` evaluations."""
    from toolkit import sampled_spectral_radius
    from toolkit.stability import STABILITY_TOL

    out, cache = {}, {}
    for u in units:
        x = tuple(u["x_at"][str(n)])
        key = (u["plant"], x)
        if key not in cache:
            cache[key] = float(sampled_spectral_radius(_problem(u["plant"]), np.array(x)))
        rho = cache[key]
        out[f"{u['plant']}/{u['algorithm']}/{u['run']}"] = {
            "spectral_radius": rho, "stable": bool(rho < 1 - STABILITY_TOL),
            "J": best_at(u, n)}
    return out


def figure(summary: dict, path: Path, default_budget: int | None) -> None:
    """Top row: best J / paper mean on log-log axes; bottom row: the same near 1,
    linear, with the 1.01 criterion. Median line and min-max band over the runs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from toolkit.plants import paper

    plants = list(summary["plants"])
    fig, axes = plt.subplots(2, len(plants), figsize=(3.6 * len(plants), 6.4), squeeze=False)
    colors = {"ga": "tab:blue", "es": "tab:orange", "ca": "tab:green"}
    x = np.array(summary["grid"])
    tol = summary["tol"]
    for col, p in enumerate(plants):
        for row, ax in enumerate(axes[:, col]):
            for a, e in summary["plants"][p].items():
                ref = e["paper_mean"]
                lo, hi = np.array(e["min"]) / ref, np.array(e["max"]) / ref
                med = np.array(e["median"]) / ref
                if row == 0:  # keep inf and 1e300 off the log axis
                    lo, hi, med = (np.minimum(v, 1e6) for v in (lo, hi, med))
                ax.plot(x, med, color=colors[a], linewidth=1.3,
                        label=f"{paper.ALGORITHM_NAMES[a]}: median")
                ax.fill_between(x, lo, hi, color=colors[a], alpha=0.15, linewidth=0)
            ax.axhline(1 + tol, color="k", linestyle="--", linewidth=0.8,
                       label=f"{1 + tol:g} x paper mean")
            ax.axhline(1.0, color="k", linewidth=0.5)
            if default_budget:
                ax.axvline(default_budget, color="gray", linestyle=":", linewidth=1.2,
                           label=f"DEFAULT_BUDGET = {default_budget}")
            ax.set_xscale("log")
            ax.set_xlim(x[0], x[-1])
            ax.grid(True, which="both", alpha=0.3)
            if row == 0:
                ax.set_yscale("log")
                ax.set_ylim(0.9, 1e6)
                ax.set_title(f"{paper.PLANT_NAMES.get(p, p)} ({p})", fontsize=10)
            else:
                ax.set_ylim(0.95, 1.06)
                ax.set_xlabel("cost evaluations")
            if col == 0:
                ax.set_ylabel("best J / paper mean" + (" (zoom)" if row else ""))
    axes[1, 0].legend(fontsize=7, loc="upper right")
    n_runs = max(len(e["runs"]) for pe in summary["plants"].values() for e in pe.values())
    fig.suptitle(f"Best J after n evaluations / Table III mean of the same algorithm: "
                 f"median (line) and min-max (band) over {n_runs} runs", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def report(data: dict) -> str:
    s, lines = data["summary"], []
    lines.append(f"budgets at which the best J gets within {100 * s['tol']:g} % of the paper mean "
                 f"({len(next(iter(next(iter(s['plants'].values())).values()))['runs'])} runs):")
    lines.append(f"  {'plant':5s} {'alg':3s} {'median':>8s} {'mean':>8s} {'worst':>8s}")
    for p, pe in s["plants"].items():
        for a, e in pe.items():
            f = lambda b: f"{b:8d}" if b is not None else f"{'>' + str(s['grid'][-1]):>8s}"
            lines.append(f"  {p:5s} {a:3s} {f(e['budget_median'])} {f(e['budget_mean'])} "
                         f"{f(e['budget_worst'])}")
    lines.append(f"smallest round budget with every median within 1 %: {s['default_budget_median']}")
    lines.append(f"smallest round budget with every median and mean within 1 %: "
                 f"{s['default_budget']}")
    for key, title in (("table_5", "runs 0-4 (the paper study's seeds)"), ("table_all", "all runs")):
        if key not in data:
            continue
        lines.append(f"best J at {data['table_budget']} evaluations, {title}:")
        lines.append(f"  {'':8s} {'mean':>12s} {'std':>10s} {'worst':>12s} {'paper':>12s} "
                     f"{'ratio':>7s}")
        for k, t in data[key].items():
            lines.append(f"  {k:8s} {t['mean']:12.6g} {t['std']:10.3g} {t['max']:12.6g} "
                         f"{t['paper_mean']:12.6g} {t['ratio']:7.4g}{'' if t['ok'] else '  > 1.01'}")
    if "stability" in data:
        bad = {k: v for k, v in data["stability"].items() if not v["stable"]}
        lines.append(f"closed-loop stability of the best gains at {data['table_budget']} "
                     f"evaluations: {len(data['stability']) - len(bad)} of "
                     f"{len(data['stability'])} stable")
        for k, v in bad.items():
            lines.append(f"  UNSTABLE {k}: J = {v['J']:.6g}, spectral radius {v['spectral_radius']:.6f}")
    t = data.get("timing")
    if t:
        lines.append(f"time: {t['wall']:.0f} s wall with {t['jobs']} processes; per evaluation "
                     f"(cost + EA, wall): " + ", ".join(f"{p} {1e3 * v:.3f} ms"
                                                       for p, v in t["per_eval"].items()))
        if "cpu" in t:
            lines.append(f"      {t['cpu']:.0f} s CPU in the runs (load average at the end "
                         f"{t['load_average'][0]:.1f}); per evaluation (CPU): "
                         + ", ".join(f"{p} {1e3 * v:.3f} ms" for p, v in t["cpu_per_eval"].items()))
    return "\n".join(lines)


def main(argv=None) -> int:
    from toolkit.cli.args import add_cluster_flags, study_executor
    from toolkit.study.console import worker_note
    from toolkit.study import MemoryStore, Runner, Unit, unit_seed

    ap = Parser(prog="convergence.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget", type=budget_int, default=20000, help="evaluations per run (default 20000)")
    ap.add_argument("--runs", type=runs_int, default=10, help="runs per plant and algorithm (default 10)")
    ap.add_argument("--plants", type=lambda s: names(s, "plant", {k.lower(): k for k in PLANTS}),
                    default=list(PLANTS), help="comma-separated (default WB,VL,WW,OR)")
    ap.add_argument("--algorithms", type=lambda s: names(s, "algorithm", {a: a for a in ALGORITHMS}),
                    default=list(ALGORITHMS), help="default ga,es,ca")
    ap.add_argument("--seed", type=seed_int, default=0, help="seed0 of the unit seeds (default 0)")
    ap.add_argument("--jobs", type=jobs_int, default=None,
                    help=f"worker processes of the local pool (default: the CPU count, {os.cpu_count() or 1})")
    add_cluster_flags(ap)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "convergence")
    ap.add_argument("--table-budget", type=budget_int, default=None,
                    help="budget of the printed table and stability check (default: the chosen "
                         "default budget, or DEFAULT_BUDGET if none qualifies)")
    ap.add_argument("--no-stability", action="store_true", help="skip the stability check")
    ap.add_argument("--replot", action="store_true",
                    help="recompute the summary and figure from convergence.json")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "convergence.json"

    if args.replot:
        data = json.loads(path.read_text())
        units, budget = data["units"], data["settings"]["budget"]
    else:
        plants, algs = args.plants, args.algorithms
        specs = [dict(plant=p, algorithm=a, run=r, seed=unit_seed(args.seed, p, a, r),
                      budget=args.budget) for p in plants for a in algs for r in range(args.runs)]
        # the slow plants first, so that the pool ends together
        order = {"VL": 0, "OR": 1, "WW": 2, "WB": 3}
        specs.sort(key=lambda s: (order.get(s["plant"], 9), s["algorithm"], s["run"]))
        # compile (or load) each plant's cost here, once, so that the pool's workers load it
        # from the disk cache instead of compiling it side by side
        for p in plants:
            _problem(p).cost_batch(np.zeros((1, _problem(p).n_gains)))
        t0 = time.perf_counter()

        def progress(p):
            u = p.record
            print(f"[{p.done}/{p.total}] {u['plant']} {u['algorithm']} run {u['run']}: "
                  f"J = {u['J']:.6g} in {u['time']:.1f} s" + worker_note(p), flush=True)

        store = MemoryStore()
        with study_executor(args, ap) as (executor, jobs), Runner(executor, jobs) as runner:
            units = runner.run([Unit(k, run_unit, s, store, None) for k, s in enumerate(specs)], progress=progress)
        wall = time.perf_counter() - t0
        budget = args.budget
        def per_eval(key):
            return {p: sum(u[key] for u in units if u["plant"] == p)
                    / sum(u["nfev"] for u in units if u["plant"] == p) for p in plants}

        cpu_total = sum(u["cpu"] for u in units)
        data = {"settings": {"budget": budget, "runs": args.runs, "plants": plants,
                             "algorithms": algs, "seed0": args.seed, "grid_step": GRID_STEP,
                             "round_budgets": list(ROUND_BUDGETS), "tol": TOL},
                "timing": {"wall": wall, "jobs": jobs, "cpu": cpu_total,
                           "per_eval": per_eval("time"), "cpu_per_eval": per_eval("cpu"),
                           "load_average": list(os.getloadavg())},
                "units": sorted(units, key=lambda u: (u["plant"], u["algorithm"], u["run"]))}

    from toolkit.optimize.common import DEFAULT_BUDGET
    summary = summarise(units, budget)
    data["summary"] = summary
    n = args.table_budget or summary["default_budget"] or DEFAULT_BUDGET
    n = min(n, budget)
    data["table_budget"] = n
    data["table_5"] = table(units, n, runs=5)
    data["table_all"] = table(units, n)
    if not args.no_stability:
        data["stability"] = stability(units, n)
    path.write_text(json.dumps(data, indent=1))
    figure(summary, args.out / "convergence.pdf", summary["default_budget"])
    print(report(data))
    print(f"wrote {path} and {args.out / 'convergence.pdf'}")
    return 0
