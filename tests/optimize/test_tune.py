import json

import pytest

from toolkit.cli.commands import main
from toolkit.optimize.tune import tune


def test_tune_polish_lowers_and_is_reproducible():
    a = tune("OR", "ca", seed=3, budget=400, polish=True)
    b = tune("OR", "ca", seed=3, budget=400, polish=True)
    assert a["gains"] == b["gains"] and a["J"] == b["J"] and a["J_polished"] == b["J_polished"]
    assert a["nfev"] <= 400 and a["J_polished"] <= a["J"]
    assert a["paper_mean"] > 2


def test_tune_cli_json(capsys):
    assert main(["tune", "--plant", "WB", "--algorithm", "es", "--budget", "200", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"gains", "J", "polished_gains", "J_polished", "nfev", "status", "seed"} <= set(out)
    assert out["seed"] == 1 and out["status"] == "not polished"


@pytest.mark.parametrize("kw, msg", [(dict(algorithm="pso"), "unknown algorithm"), (dict(budget=0), "budget")])
def test_tune_bad_input(kw, msg):
    args = dict(algorithm="ga", budget=100) | kw
    with pytest.raises(ValueError, match=msg):
        tune("WB", args.pop("algorithm"), **args)
