"""toolkit.report.latex: the formatter family, names and the one macro writer."""

from __future__ import annotations

import math

from toolkit.report.latex import (DAGGER, DASH, Macros, dagger, fmt, fmt_exact, fmt_g, fmt_p, fmt_sig, fmt_text,
                                  j_decimals, macro_name, macro_suffix, sci, table, tex_escape)


def test_fmt():
    assert fmt(-1.23456, 3) == "$-1.235$"
    assert fmt(float("inf")) == r"$\infty$"
    assert fmt(None) == DASH and fmt(math.nan) == DASH
    assert fmt(2.5e50, 3) == r"$2.50\times 10^{50}$"
    assert fmt(-0.00001, 2) == "$0.00$"
    assert fmt(1.5, 1, math_mode=False) == fmt_text(1.5, 1) == r"\ensuremath{1.5}"


def test_variants_share_missing_and_infinity():
    for f in (fmt_sig, fmt_g, fmt_p):
        assert f(None) == DASH and f(math.nan) == DASH
    for f in (fmt_sig, fmt_g):
        assert f(-math.inf) == r"$-\infty$"
        assert f(0.0) == "$0$"


def test_fmt_sig_and_fmt_g():
    assert fmt_sig(123.456789, 6) == "$123.457$"
    assert fmt_sig(2.5e6, 6, sci_digits=3) == r"$2.50\times 10^{6}$"
    assert fmt_sig(5e-5, 3, math_mode=False, sci_above=1e7, sci_below=1e-4) == r"\ensuremath{5.00\times 10^{-5}}"
    assert fmt_g(0.1234) == "$0.12$" and fmt_g(1e-5) == r"$1.0\times 10^{-5}$"
    assert fmt_p(0.5) == "$0.500$" and fmt_p(1e-4) == r"$1.0\times 10^{-4}$"
    assert sci(12345.0, 2) == r"1.2\times 10^{4}"


def test_exact_and_dagger():
    assert fmt_exact(0.5, 3) == r"$0.5$\phantom{00}"
    assert dagger("$1$", False) == "$1$" + DAGGER and dagger("$1$", None) == "$1$"
    assert j_decimals([1234.5]) == 3 and j_decimals([]) == 4


def test_names():
    assert tex_escape("a_b%") == r"a\_b\%"
    assert macro_name("W_B", 1) == "WB"
    assert macro_suffix("A1") == "AOne" and macro_suffix("my_3x3") == "myThreexThree"


def test_macros_one_writer():
    m = Macros("An")
    m["Runs"] = 3
    m.define("Runs", 4)  # the first value stays
    m.flag("Quick", True)
    assert m["Runs"] == "3"
    assert m.lines() == [r"\providecommand{\AnRuns}{}\renewcommand{\AnRuns}{3}", r"\newif\ifAnQuick\AnQuicktrue"]


def test_table():
    t = table("Cap.", "tab:x", "lr", ["a & b \\\\"], ["1 & 2 \\\\"], note="N.")
    assert t.splitlines()[0].startswith("% generated") and r"\label{tab:x}" in t and r"\footnotesize N." in t
