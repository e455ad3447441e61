"""The documentation: the README is a short front door, the API page covers ``toolkit.__all__``, and
the examples of the README and of the tutorial run as written."""

import importlib.util
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import toolkit

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
TUTORIAL = DOCS / "tutorial.md"
#: The README's budget: a front door, not a log.
MAX_README_LINES = 600

#: A commit hash as a document would quote one: 7-40 hex digits in backticks or after "commit".
_HASH = re.compile(r"`([0-9a-fA-F]{7,40})`|\bcommits?\s+([0-9a-fA-F]{7,40})\b")
#: A path on the machine where the document was written.
_LOCAL_PATH = re.compile(r"(?<![\w.~-])/(?:work|tmp)(?:/|\b)")


def _documents():
    return [README, *sorted(DOCS.glob("*.md")), *sorted(DOCS.glob("*.rst"))]


def _hashes(text):
    found = []
    for match in _HASH.finditer(text):
        token = match.group(1) or match.group(2)
        if re.search(r"[0-9]", token) and re.search(r"[a-fA-F]", token):
            found.append(token)
    return found


def _blocks(text, language):
    return re.findall(rf"^```{language}\n(.*?)^```", text, re.S | re.M)


def test_hash_pattern_finds_hashes_only():
    assert _hashes("at `9a8b2ca`, see commit 7ef37c7f") == ["9a8b2ca", "7ef37c7f"]
    assert _hashes("`1000000` steps, `deadbeef` is not a hash, `cost_batch`") == []
    assert _LOCAL_PATH.search("flock /work/timing.lock") and _LOCAL_PATH.search("in /tmp/x")
    assert not _LOCAL_PATH.search("~/.cache/toolkit and toolkit/work/x")


def test_readme_is_short():
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines (at most {MAX_README_LINES})"


@pytest.mark.parametrize("path", _documents(), ids=lambda p: p.name)
def test_no_commit_hash_or_local_path(path):
    text = path.read_text(encoding="utf-8")
    assert not _hashes(text), f"{path.name} quotes commit hashes: {_hashes(text)}"
    local = sorted({m.group(0) for m in _LOCAL_PATH.finditer(text)})
    assert not local, f"{path.name} names machine-local paths: {local}"


def _apigen():
    spec = importlib.util.spec_from_file_location("apigen", DOCS / "apigen.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_api_page_documents_every_public_name():
    text = _apigen().api_rst()
    documented = re.findall(r"^\.\. (?:autofunction|autoclass|autoexception|py:data):: toolkit\.(\w+)$",
                            text, re.M)
    assert sorted(documented) == sorted(toolkit.__all__)
    assert len(documented) == len(set(documented)), "a name is documented twice"


def test_api_page_groups_by_defining_stage():
    text = _apigen().api_rst()
    sections = re.split(r"^``(toolkit\.\w+)``\n-+$", text, flags=re.M)
    stage_of = {}
    for stage, body in zip(sections[1::2], sections[2::2]):
        for name in re.findall(r":: toolkit\.(\w+)$", body, re.M):
            stage_of[name] = stage
    assert stage_of["Problem"] == "toolkit.loop"
    assert stage_of["tune"] == "toolkit.optimize"
    assert stage_of["DEFAULT_BUDGET"] == "toolkit.optimize"      # a constant: found by its assignment
    assert stage_of["load_plant"] == "toolkit.plants"


@pytest.mark.slow
def test_readme_example_runs():
    code = _blocks(README.read_text(encoding="utf-8"), "python")[0]
    namespace = {"__name__": "__readme__"}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["res"].stable
    assert namespace["res"].fun < namespace["p"].cost(namespace["paper"])


def _tutorial_commands():
    """The tutorial's ``python -m toolkit`` lines, each with the first line of the ``text`` block that
    follows its ``sh`` block (the output the page shows), or None."""
    blocks = re.findall(r"^```([^\n]*)\n(.*?)^```", TUTORIAL.read_text(encoding="utf-8"), re.S | re.M)
    commands = []
    for k, (language, body) in enumerate(blocks):
        if language != "sh":
            continue
        lines = [line for line in body.splitlines() if line.startswith("python -m toolkit ")]
        after = blocks[k + 1] if k + 1 < len(blocks) else ("", "")
        shown = after[1].splitlines()[0] if after[0] == "text" else None
        commands += [(line, shown if line == lines[-1] else None) for line in lines]
    return commands


def test_tutorial_has_commands_and_example_files():
    commands = _tutorial_commands()
    assert len(commands) >= 4
    assert sum(shown is not None for _, shown in commands) >= 3
    for command, _ in commands:
        for word in shlex.split(command):
            if word.endswith(".toml"):
                assert (ROOT / word).is_file(), word


@pytest.mark.slow
@pytest.mark.parametrize("command, shown", _tutorial_commands(), ids=[c for c, _ in _tutorial_commands()])
def test_tutorial_command_runs(command, shown):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, *shlex.split(command)[1:]], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    if " tune " in command:
        assert "stable" in done.stdout and "unstable" not in done.stdout, done.stdout
    if shown is not None:   # the output the page shows is the output the command prints
        assert done.stdout.splitlines()[0] == shown, done.stdout


@pytest.mark.slow
def test_tutorial_python_example_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    code = _blocks(TUTORIAL.read_text(encoding="utf-8"), "python")[0]
    namespace = {"__name__": "__tutorial__"}
    exec(compile(code, "tutorial.md", "exec"), namespace)
    assert namespace["res"].stable
