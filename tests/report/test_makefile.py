"""report/Makefile: a section a study adds or removes reaches the next build (latexmk -g)."""

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

MAKEFILE = Path(__file__).resolve().parents[2] / "report" / "Makefile"

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


@pytest.fixture
def report_dir(tmp_path):
    """The Makefile in a folder with a generated/ and a latexmk that logs its arguments."""
    shutil.copy(MAKEFILE, tmp_path / "Makefile")
    (tmp_path / "install-tex.sh").write_text("exit 0\n")
    (tmp_path / "report.tex").write_text("\\input{generated/numbers.tex}\n")
    (tmp_path / "generated").mkdir()
    for name in ("numbers.tex", "table1.tex"):
        (tmp_path / "generated" / name).write_text("%\n")
    fake = tmp_path / "fake-latexmk"
    # like latexmk on unchanged contents: without -g it leaves an existing PDF alone
    fake.write_text('#!/bin/sh\necho "$*" >> latexmk.log\n'
                    '[ "$1" = -g ] || [ ! -e report.pdf ] && touch report.pdf\nexit 0\n')
    fake.chmod(0o755)
    return tmp_path


def build(d: Path) -> list[str]:
    """Run ``make all``; the latexmk calls it made (their arguments)."""
    log = d / "latexmk.log"
    log.unlink(missing_ok=True)
    subprocess.run(["make", "-s", "all", f"LATEXMK={d / 'fake-latexmk'}", "PYTHON=false"], cwd=d, check=True,
                   capture_output=True, text=True)
    return log.read_text().splitlines() if log.exists() else []


def age(path: Path, seconds: float):
    t = time.time() - seconds
    os.utime(path, (t, t))


@pytest.mark.slow
def test_a_section_that_appears_or_goes_forces_latexmk(report_dir):
    d = report_dir
    assert len(build(d)) == 1
    assert build(d) == []                      # nothing changed: no LaTeX run
    section = d / "generated" / "analysis"
    section.mkdir()
    (section / "macros.tex").write_text("%\n")
    age(section / "macros.tex", 3600)         # older than the PDF: only the new file list tells
    calls = build(d)
    assert len(calls) == 1 and calls[0].startswith("-g ")
    assert build(d) == []
    (d / "generated" / "table1.tex").write_text("%\n")
    calls = build(d)                           # a rewritten file: latexmk decides (no -g) ...
    assert len(calls) == 1 and not calls[0].startswith("-g")
    assert build(d) == []                      # ... and is not asked again
    shutil.rmtree(section)
    calls = build(d)
    assert len(calls) == 1 and calls[0].startswith("-g ")
    assert build(d) == []
