"""The n x n check phase: a unit record's spectral radius is reused, not recomputed."""

from __future__ import annotations

import numpy as np

from toolkit.stability import sampled_spectral_radius
from toolkit.study import nxn_checks
from toolkit.study.runner import cached_problem


def test_stability_with_the_records_radius_is_the_same_check(paper_gains):
    prob = cached_problem("WB")
    g = paper_gains["WB"]["ca"]
    full = nxn_checks.stability(prob, g)
    given = nxn_checks.stability(prob, g, spectral_radius=sampled_spectral_radius(prob, g))
    full.pop("seconds"), given.pop("seconds")
    assert given == full


def test_plan_passes_the_polished_records_radius(paper_gains):
    from toolkit import load_plant
    plant = load_plant("WB")
    g = [float(x) for x in paper_gains["WB"]["ca"]]
    other = [x * 1.1 for x in g]
    recs = [{"algorithm": "ga", "run": 0, "polished_gains": g, "J_polished": 14.6, "gains": g, "J": 14.7,
             "spectral_radius": 0.987},
            {"algorithm": "es", "run": 0, "polished_gains": other, "J_polished": 15.0, "gains": other, "J": 15.1,
             "spectral_radius": None}]
    entry = {"step": 0.05, "horizon": 100.0, "optimum": {"algorithm": "ga", "run": 0, "gains": g}}
    plan, ctrls = nxn_checks._plan("WB", plant, entry, recs)
    stab = [spec for _, spec, _ in plan if spec["kind"] == "stability"]
    assert [s.get("spectral_radius") for s in stab] == [0.987, None]
    assert all("rho" not in c and "spectral_radius" not in c for c in ctrls)  # the report's data unchanged
    assert np.array_equal(stab[0]["gains"], g)
