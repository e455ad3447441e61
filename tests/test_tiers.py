"""The two test tiers: `make test` runs everything, `make test-fast` deselects the tests marked ``slow``.

A test is slow when it runs a study, a subprocess or a cluster; these tests check that every test doing
so carries the mark (directly, through a helper or fixture of its module or of a conftest, or through
the module's ``pytestmark``), and that the fast tier still holds at least half of the suite."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).parent

#: Names whose use means "starts another process or a cluster".
SPAWNERS = {"subprocess", "Popen", "check_output", "LocalCluster", "SpecCluster", "run_script"}


def _uses_spawner(node: ast.AST) -> bool:
    for n in ast.walk(node):
        if isinstance(n, ast.Name) and n.id in SPAWNERS:
            return True
        if isinstance(n, ast.Attribute) and (n.attr in SPAWNERS or (
                n.attr == "executable" and isinstance(n.value, ast.Name) and n.value.id == "sys")):
            return True
    return False


def _called_names(node: ast.AST) -> set[str]:
    return {n.func.id for n in ast.walk(node) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}


def _is_slow_mark(dec: ast.AST) -> bool:
    return isinstance(dec, ast.Attribute) and dec.attr == "slow"


def _module_marked_slow(tree: ast.Module) -> bool:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "pytestmark" for t in node.targets):
            return any(isinstance(n, ast.Attribute) and n.attr == "slow" for n in ast.walk(node.value))
    return False


def _spawning_functions(tree: ast.Module, inherited: set[str]) -> set[str]:
    """Module-level functions (helpers and fixtures) that start a process, directly or through another
    such function of the module or an inherited (conftest) fixture, to a fixed point."""
    funcs = {n.name: n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
    spawning = set(inherited)
    changed = True
    while changed:
        changed = False
        for name, fn in funcs.items():
            if name in spawning:
                continue
            params = {a.arg for a in fn.args.args}
            if _uses_spawner(fn) or (_called_names(fn) | params) & spawning:
                spawning.add(name)
                changed = True
    return spawning


def _conftest_spawners(path: Path) -> set[str]:
    """Spawning fixtures of every conftest.py from tests/ down to ``path``'s folder."""
    out: set[str] = set()
    folder = path.parent
    chain = [folder, *folder.parents]
    for d in reversed([d for d in chain if d == TESTS or TESTS in d.parents]):
        conf = d / "conftest.py"
        if conf.exists():
            out |= _spawning_functions(ast.parse(conf.read_text()), out)
    return out


def _unmarked_spawning_tests() -> list[str]:
    bad = []
    for path in sorted(TESTS.rglob("test_*.py")):
        tree = ast.parse(path.read_text(), str(path))
        if _module_marked_slow(tree):
            continue
        spawning = _spawning_functions(tree, _conftest_spawners(path))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or not node.name.startswith("test"):
                continue
            if any(_is_slow_mark(d) or (isinstance(d, ast.Call) and _is_slow_mark(d.func))
                   for d in node.decorator_list):
                continue
            params = {a.arg for a in node.args.args}
            if _uses_spawner(node) or (_called_names(node) | params) & spawning:
                bad.append(f"{path.relative_to(TESTS)}::{node.name}")
    return bad


def test_every_spawning_test_is_marked_slow():
    assert _unmarked_spawning_tests() == []


def test_the_rule_finds_an_unmarked_spawning_test(tmp_path, monkeypatch):
    # The rule itself must be able to fail: a helper that runs a subprocess, used by an unmarked test.
    monkeypatch.setattr(sys.modules[__name__], "TESTS", tmp_path)
    (tmp_path / "test_probe.py").write_text(
        "import subprocess, sys\n"
        "def run(*a):\n    return subprocess.run([sys.executable, *a])\n"
        "def test_unmarked():\n    run('-c', 'pass')\n"
        "import pytest\n@pytest.mark.slow\ndef test_marked():\n    run('-c', 'pass')\n"
        "def test_pure():\n    assert 1 + 1 == 2\n")
    assert _unmarked_spawning_tests() == ["test_probe.py::test_unmarked"]


def _collected() -> tuple[int, int]:
    """(tests in the fast tier, tests in all), as pytest collects them."""
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-p", "no:cacheprovider",
                           "-m", "not slow", str(TESTS)], capture_output=True, text=True, cwd=TESTS.parent)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    # "907/1197 tests collected (290 deselected) in 4.28s"
    m = re.search(r"(\d+)/(\d+) tests? collected", proc.stdout)
    assert m, proc.stdout[-2000:]
    return int(m.group(1)), int(m.group(2))


@pytest.mark.slow
def test_the_fast_tier_holds_at_least_half_of_the_tests():
    fast, total = _collected()
    assert total > 1000
    assert 2 * fast >= total, f"make test-fast runs {fast} of {total} tests"
