"""toolkit.report.records: float coercion and the run statistics, on small hand-written records."""

from __future__ import annotations

import math

from toolkit.report.records import cost_float, rel_pct, run_statistics, slowest_tau


def _rec(alg, run, J, Jp, stable=True, stable_ea=True, plant="WB"):
    return {"plant": plant, "algorithm": alg, "run": run, "J": J, "J_polished": Jp, "gains": [float(run)] * 6,
            "polished_gains": [run + 0.5] * 6, "stable": stable, "stable_ea": stable_ea, "step": 0.1,
            "horizon": 100.0, "polish": {"success": True}}


def test_numbers():
    assert cost_float(None) == math.inf and cost_float(2) == 2.0 and cost_float("x") == math.inf
    assert rel_pct(11.0, 10.0) == 10.0 and rel_pct(1.0, None) is None and rel_pct(1.0, 0.0) is None
    assert slowest_tau(1.0, 0.1) is None and abs(slowest_tau(math.exp(-0.1), 0.1) - 1.0) < 1e-12


def test_run_statistics_best_is_stable():
    recs = [_rec("ga", 0, 5.0, 4.0), _rec("ga", 1, 3.0, 2.0, stable=False, stable_ea=False),
            _rec("ca", 0, 6.0, 4.5), _rec("ca", 1, None, 4.2)]
    s = run_statistics(recs, stable_best=True)
    assert s["order"] == ["WB"]
    e = s["plants"]["WB"]
    ga, ca = e["algorithms"]["ga"], e["algorithms"]["ca"]
    assert ga["mean"] == 4.0 and ga["min"] == 5.0 and ga["best_run"] == 0  # the unstable run is no best
    assert ca["mean"] == math.inf and ca["std"] is None  # a run with no finite J
    assert e["optimum"]["J"] == 4.0 and e["optimum"]["algorithm"] == "ga" and e["optimum"]["stable"] is True
    assert e["lowest_mean"] == "ga" and e["highest_mean"] == "ca"
    assert e["stable_runs"] == 3 and e["units"] == 4
    plain = run_statistics(recs)
    assert plain["plants"]["WB"]["optimum"]["J"] == 2.0  # without stable_best the unstable run counts
