"""The unit breakdown (toolkit.bench.breakdown): phases that add up, verdicts by step, the CLI hook."""

import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.bench.breakdown import breakdown_rows, format_breakdown, main, study_steps
from toolkit.study.tuning_study import unit_seed

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def rows():
    return breakdown_rows(["WW"], ("ga",), budget=60, polish_options={"max_iter": 3})


def test_rows_are_one_unit_timed_by_phase(rows):
    (r,) = rows
    assert r["plant"] == "WW" and r["algorithm"] == "ga" and r["budget"] == 60 and r["evaluations"] == 60
    assert r["seed"] == unit_seed(0, "WW", "ga", 0)                 # the study's run 0
    assert r["steps"] == round(500 / r["step"])
    assert r["cost"] + r["guard"] + r["other"] == pytest.approx(r["ea"])
    assert r["ea"] + r["polish"] + r["checks"] <= r["total"] * 1.0001
    assert r["verdicts"] == sum(s["count"] for s in r["by_step"].values())
    assert r["guard"] == pytest.approx(sum(s["seconds"] for s in r["by_step"].values()))
    assert 0 < r["cost_share"] <= 1 and 0 <= r["guard_share"] <= 1
    assert isinstance(r["stable"], bool) and r["J"] > 0


def test_format_prints_a_line_per_unit_and_the_largest_ratio(rows):
    text = format_breakdown(rows)
    lines = text.splitlines()
    assert len(lines) == 3 and lines[1].startswith("WW    ga")
    assert "guard / cost" in lines[-1]


def test_the_nxn_plants_run_at_the_study_steps():
    from toolkit.cli.studies import nxn
    assert study_steps() == nxn.STUDY_STEPS


@pytest.mark.slow
def test_bad_arguments_are_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--plants", "NOPE"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NOPE" in err[0]
    r = subprocess.run([sys.executable, "-m", "toolkit", "bench", "--breakdown", "--algorithms", "xx"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "'xx'" in r.stderr
    for argv, needle in ((["--replay", "no-such-stability.py"], "--replay: no file 'no-such-stability.py'"),
                         (["--replay", "no-such-stability.py", "--plants", "NOPE"], "'NOPE'")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1 and needle in err[0]


def test_guard_replay_times_both_versions_on_the_recorded_verdicts():
    from toolkit.bench.breakdown import format_guard_replay, guard_replay_rows, load_reference_stability
    ref = load_reference_stability(ROOT / "toolkit" / "stability")
    (r,) = guard_replay_rows(ref, ["WW"], ("ga",), budget=200, repeats=1)
    assert r["plant"] == "WW" and r["calls"] == sum(r["by_step"].values()) > 0
    assert r["mismatches"] == 0 and r["reference"] > 0 and r["current"] > 0
    assert format_guard_replay([r]).splitlines()[1].startswith("WW")


def test_record_shares_sum_a_study_s_records(tmp_path, capsys):
    """--records sums every unit record's breakdown.ea per plant (what docs/design.md's table shows) and
    refuses a folder without one, in one line."""
    import json

    from toolkit.study.tuning_study import SCHEMA
    recs = {"WB/ga-0.json": (0.25, 0.5), "WB/es-0.json": (0.25, 0.0), "VL/ga-0.json": (1.0, 0.125)}
    for name, (cost, guard) in recs.items():
        path = tmp_path / name
        path.parent.mkdir(exist_ok=True)
        algorithm, run = path.stem.split("-")
        path.write_text(json.dumps({"schema": SCHEMA, "plant": path.parent.name, "algorithm": algorithm, "run": int(run),
                                    "breakdown": {"ea": {"cost": {"seconds": cost}, "guard": {"seconds": guard}}}}))
    (tmp_path / "WB" / "old.json").write_text(json.dumps({"schema": SCHEMA, "plant": "WB", "algorithm": "ca",
                                                          "run": 0}))   # no breakdown: skipped
    assert main(["--records", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2:] == ["| VL | 1.00 | 0.12 | 0.12 |", "| WB | 0.50 | 0.50 | 1.00 |"]
    empty = tmp_path / "empty"
    empty.mkdir()
    for bad, what in ((tmp_path / "none", "no folder"), (empty, "no unit record")):
        with pytest.raises(SystemExit) as e:
            main(["--records", str(bad)])
        assert e.value.code == 2 and what in capsys.readouterr().err
