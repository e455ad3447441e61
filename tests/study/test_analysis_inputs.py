"""The analysis study's report-inputs phase: Nyquist checks of the paper's sets and of the paper
study's runs, the det G(0) sign flips; stored and resumed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit import Problem, nyquist_stable
from toolkit.plants import paper
from toolkit.study import atomic_write_json, read_unit, run_study
from toolkit.study.analysis_inputs import (INPUTS_FILE, det_flip_corners, paper_candidates, read_inputs,
                                           run_analysis_inputs, statistics_steps)
from toolkit.study.analysis_study import paper_study_records


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    base = tmp_path_factory.mktemp("ainputs")
    theirs = base / "paper"
    run_study(theirs, ["WW"], ["ga"], runs=2, budget=60, seed0=1, polish_options={"max_iter": 3})
    step = Problem("WW").step
    ours = base / "analysis"  # two hand-written statistics records: the phase needs only their plant and step
    for run in (0, 1):
        atomic_write_json(ours / "WW" / f"ga-{run}.json", {"kind": "statistics", "plant": "WW", "step": step})
    return ours, theirs, step


def _stable(g):
    loop = Problem("WW").loop
    return nyquist_stable(loop.plant, np.asarray(g, float), loop.derivative_filter)["stable"]


def test_phase_stores_resumes_and_reads(folders):
    ours, theirs, step = folders
    assert statistics_steps(ours) == {"WW": step}
    first = run_analysis_inputs(ours, theirs, 0.2)
    assert first["computed"] == first["checks"] == 3
    got = read_inputs(ours, ["WW"], {"WW": step}, theirs, 0.2)
    assert got["paper_sets"] == {"WW": {a: bool(_stable(paper.gains("WW", a))) for a in paper.ALGORITHMS}}
    cands = paper_candidates(paper_study_records(theirs, "WW", step))
    assert len(cands) == 4 and [c[0] for c in cands] == sorted(c[0] for c in cands)
    assert got["paper_best"]["WW"] == next((J for J, g in cands if _stable(g)), math.inf)
    assert got["det_flips"]["WW"] == det_flip_corners("WW", 0.2)
    mtime = (ours / INPUTS_FILE).stat().st_mtime_ns
    assert run_analysis_inputs(ours, theirs, 0.2)["computed"] == 0
    assert (ours / INPUTS_FILE).stat().st_mtime_ns == mtime
    # another paper study (none) and another rel are other entries
    assert run_analysis_inputs(ours, None, 0.1)["computed"] == 2
    assert read_inputs(ours, ["WW"], {"WW": step}, None, 0.1)["paper_best"] == {"WW": math.inf}
    assert len(read_unit(ours / INPUTS_FILE)["entries"]) == 5
    with pytest.raises(FileNotFoundError, match="run the study again"):
        read_inputs(ours, ["WW"], {"WW": step}, theirs, 0.3)


def test_det_flip_corners_of_wood_berry():
    # WB: 4 nonzero gains and 4 delays, 2^8 corners; det G(0) changes sign where g11 g22 < g12 g21
    import itertools
    (a, b), (c, d) = (12.8, -18.9), (6.6, -19.4)
    flips = sum(a * (1 + .2 * s1) * d * (1 + .2 * s4) - b * (1 + .2 * s2) * c * (1 + .2 * s3) > 0
                for s1, s2, s3, s4 in itertools.product((-1, 1), repeat=4))
    assert det_flip_corners("WB", 0.2) == (flips * 2 ** 4, 256) and flips == 1
