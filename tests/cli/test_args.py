"""The study scripts' shared argument parsing (toolkit.cli.args)."""

import argparse

import pytest

from toolkit.cli.args import Parser, names, nonneg_int, positive_int

ALLOWED = {"wb": "WB", "wood-berry": "WB", "vl": "VL"}


def test_names_canonical_dedup_and_order():
    assert names("vl, Wood-Berry,WB,,vl", "plant", ALLOWED) == ["VL", "WB"]


@pytest.mark.parametrize("text, needle", [("WB,XX", "unknown plant 'XX'"), (" , ", "no plant given")])
def test_names_errors_name_the_problem(text, needle):
    with pytest.raises(argparse.ArgumentTypeError, match=needle):
        names(text, "plant", ALLOWED)


@pytest.mark.parametrize("fn, good, bad", [(positive_int, ["1", "12"], ["0", "-3", "x", "1.5"]),
                                           (nonneg_int, ["0", "7"], ["-1", "two", ""])])
def test_integers(fn, good, bad):
    assert [fn(t) for t in good] == [int(t) for t in good]
    for t in bad:
        with pytest.raises(argparse.ArgumentTypeError, match="expected a"):
            fn(t)


def test_parser_error_is_one_line_exit_2(capsys):
    ap = Parser(prog="study.py")
    ap.add_argument("--runs", type=positive_int)
    with pytest.raises(SystemExit) as e:
        ap.parse_args(["--runs", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("study.py: error: argument --runs")


def test_stability_flags(capsys):
    from toolkit.cli.args import add_stability_flags, stability_mode
    ap = Parser(prog="study.py")
    add_stability_flags(ap)
    assert stability_mode(ap.parse_args([])) == "require"
    assert stability_mode(ap.parse_args(["--settle"])) == "settle"
    assert stability_mode(ap.parse_args(["--allow-unstable"])) == "ignore"
    with pytest.raises(SystemExit) as e:
        ap.parse_args(["--settle", "--allow-unstable"])
    assert e.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_polish_flags(capsys):
    import argparse

    from toolkit.cli.args import add_polish_flags, polish_options
    ap = Parser(prog="study.py")
    add_polish_flags(ap)
    assert polish_options(ap.parse_args([])) == {}
    got = polish_options(ap.parse_args(["--linear-solver", "ma57", "--ipopt", "acceptable_tol=1e-8",
                                        "--ipopt", "max_iter=50", "--ipopt", "hsllib=/opt/libcoinhsl.so"]))
    assert got == {"acceptable_tol": 1e-8, "max_iter": 50, "hsllib": "/opt/libcoinhsl.so", "linear_solver": "ma57"}
    assert type(got["max_iter"]) is int
    with pytest.raises(argparse.ArgumentTypeError, match="NAME=VALUE"):
        polish_options(ap.parse_args(["--ipopt", "=3"]))


# ------------------------------------------------------------------ the shared checks
from toolkit.cli import args as cli_args  # noqa: E402


@pytest.mark.parametrize("fn, good, bad", [
    (cli_args.seed_int, ["0", "7", str(2**64 - 1)], ["-1", str(2**64), "1" + "0" * 400, "1.5", "x"]),
    (cli_args.budget_int, ["1", str(10**8)], ["0", str(10**8 + 1), "1e3"]),
    (cli_args.runs_int, ["1", "10000"], ["0", "10001"]),
    (cli_args.jobs_int, ["1", "256"], ["0", "257", "-4"]),
    (cli_args.count_int, ["1", "1000000"], ["0", "1000001"]),
])
def test_bounded_integers(fn, good, bad):
    assert [fn(t) for t in good] == [int(t) for t in good]
    for t in bad:
        with pytest.raises(argparse.ArgumentTypeError) as e:
            fn(t)
        assert len(str(e.value)) < 100


def test_numbers_and_lists():
    assert cli_args.positive_float("1e-3") == 1e-3
    for t in ["0", "-1", "nan", "inf", "1e999", "x", ""]:
        with pytest.raises(argparse.ArgumentTypeError, match="expected a positive number"):
            cli_args.positive_float(t)
    assert cli_args.float_list("1, -2.5,3e2") == [1.0, -2.5, 300.0]
    for t, msg in [("1,,2", "'' is not a number"), ("1,nan", "'nan' is not finite"), ("1,1e999", "not finite")]:
        with pytest.raises(argparse.ArgumentTypeError, match=msg):
            cli_args.float_list(t)


def test_plant_arg(tmp_path):
    assert cli_args.plant_arg("wood-berry").key == "WB"
    (tmp_path / "bad.toml").write_text("gain = [[1, 2], [3]]\n")
    for spec, msg in [("XX", "unknown plant 'XX'"), (str(tmp_path / "bad.toml"), "ragged matrix")]:
        with pytest.raises(argparse.ArgumentTypeError, match=msg):
            cli_args.plant_arg(spec)


def test_check_loop_spells_the_command_line(tmp_path):
    import toolkit
    wb = toolkit.load_plant("WB")
    assert cli_args.check_loop(wb, None, None) == (None, [])
    error, _ = cli_args.check_loop(wb, 1e-9, None)
    assert "(--step)" in error and "(--horizon)" in error and "step=" not in error
    error, _ = cli_args.check_loop(wb, 1.0, 1e6)
    assert "use --backend vm" in error
    error, notices = cli_args.check_loop(wb, 0.7, None)
    assert error is None and len(notices) == 1 and "J may be off" in notices[0]
    nohorizon = toolkit.Plant(wb.elements, name="nh")
    error, _ = cli_args.check_loop(nohorizon, None, None, spelling={"horizon": "the file's horizon"})
    assert error.endswith("pass the file's horizon")


def test_one_line_warnings(capsys):
    import warnings
    with cli_args.one_line_warnings():
        warnings.warn("first line\nsecond", UserWarning)
    assert capsys.readouterr().err == "note: first line\n"


def _study(name):
    import importlib
    return importlib.import_module(f"toolkit.cli.studies.{name}")


@pytest.mark.parametrize("script", ["reproduce", "analysis", "nxn", "convergence"])
@pytest.mark.parametrize("argv, needle", [(["--seed", "-1"], "argument --seed: expected a non-negative integer"),
                                          (["--jobs", "100000"], "argument --jobs: 100000 is above the limit 256"),
                                          (["--budget", "0"], "argument --budget: expected a positive integer"),
                                          (["--runs", "1e9"], "argument --runs: expected a positive integer")])
def test_every_study_script_shares_the_checks(script, argv, needle, capsys):
    with pytest.raises(SystemExit) as e:
        _study(script).main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and needle in err


def test_robust_argument_checks():
    from toolkit.cli.args import fraction, models_spec, perturb_kinds
    assert fraction("0.2") == 0.2
    for bad in ("0", "1", "-0.1", "nan", "inf", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="between 0 and 1"):
            fraction(bad)
    assert perturb_kinds("lag,gain,lag") == ["lag", "gain"]
    with pytest.raises(argparse.ArgumentTypeError, match="unknown perturbation 'gains'"):
        perturb_kinds("gains")
    assert models_spec("corners") == ("corners", None)
    assert models_spec("corners:16") == ("corners", 16) and models_spec("lhs:200") == ("lhs", 200)
    kind, plants = models_spec("VL,WB")
    assert kind == "list" and [p.key for p in plants] == ["VL", "WB"]
    for bad, msg in (("lhs", "needs its size"), ("lhs:0", "positive integer"), ("corners:10001", "above the limit"),
                     ("WB,,VL", "empty plant file name"), ("nope.toml", "nope.toml")):
        with pytest.raises(argparse.ArgumentTypeError, match=msg):
            models_spec(bad)
    from toolkit.cli.args import guard_models_spec
    assert guard_models_spec("corners:8") == ("corners", 8)
    with pytest.raises(argparse.ArgumentTypeError, match="--guard-models draws from the box"):
        guard_models_spec("WB,VL")
