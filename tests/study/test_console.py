"""A study on the console (toolkit.study.console): progress lines, SIGTERM, exit statuses."""

import math
import signal
from types import SimpleNamespace

import pytest

from toolkit.study.console import clock, raise_interrupt, run_with_progress


def test_clock():
    assert clock(0) == "0:00"
    assert clock(61.4) == "1:01"
    assert clock(3600 + 125) == "1:02:05"
    assert clock(None) == "?" and clock(math.nan) == "?" and clock(math.inf) == "?"


def test_raise_interrupt():
    with pytest.raises(KeyboardInterrupt, match=str(int(signal.SIGTERM))):
        raise_interrupt(signal.SIGTERM, None)


def test_run_with_progress_counts_and_times(capsys):
    def run(progress):
        for k, skipped in enumerate([True, False, False], start=1):
            progress(SimpleNamespace(done=k, total=3, plant="WB", algorithm="ga", run=k - 1, J=14.64,
                                     best=14.64, elapsed=1.0, remaining=2.0, skipped=skipped))

    rc, wall, state = run_with_progress(3, run)
    out = capsys.readouterr().out
    assert rc == 0 and wall >= 0 and state == {"computed": 2, "skipped": 1}
    assert out.count("\n") == 4 and "[1/3] WB ga run 0: already done" in out
    assert "for 2 computed and 1 already finished units" in out


def test_run_with_progress_interrupted_says_how_to_resume(capsys):
    before = signal.getsignal(signal.SIGTERM)

    def run(progress):
        raise_interrupt(signal.SIGTERM, None)

    rc, _, state = run_with_progress(5, run)
    err = capsys.readouterr().err
    assert rc == 130 and state == {"computed": 0, "skipped": 0}
    assert "0 of 5 units finished and kept; run the same command again to resume" in err
    assert signal.getsignal(signal.SIGTERM) is before
