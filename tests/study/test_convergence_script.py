"""The convergence study (studies/convergence.py, toolkit.cli.studies.convergence) on the one runner:
a small run, every unit with the seed of its identity."""

import json

import pytest

import toolkit
from toolkit.cli.studies import convergence


def _script():
    return convergence


@pytest.mark.slow
def test_small_run_records_every_unit_with_its_seed(tmp_path, capsys):
    mod = _script()
    args = ["--runs", "2", "--budget", "300", "--plants", "WB", "--algorithms", "ga,ca", "--jobs", "1",
            "--out", str(tmp_path)]
    assert mod.main(args) == 0
    data = json.loads((tmp_path / "convergence.json").read_text())
    units = data["units"]
    assert sorted((u["algorithm"], u["run"]) for u in units) == [("ca", 0), ("ca", 1), ("ga", 0), ("ga", 1)]
    for u in units:
        assert u["nfev"] == 300 and u["improvements"][-1][1] == u["J"]
        assert u["seed"] == toolkit.study.unit_seed(0, "WB", u["algorithm"], u["run"])
    assert mod.ALGORITHMS == toolkit.PAPER_ALGORITHMS
