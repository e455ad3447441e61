"""The tests reach the stability stage through its public names: at most 10 private references
remain in tests/, each with a one-line reason."""

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
#: Private references from tests/ into toolkit.stability allowed (issue 27).
LIMIT = 10
STAGE = "toolkit.stability"


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _dotted(node):
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return None


def _in_stage(name: str) -> bool:
    return name == STAGE or name.startswith(STAGE + ".")


def private_references(path: Path) -> list[tuple[int, str]]:
    """``(line, name)`` of every private name of the stability stage that ``path`` imports, reads as an
    attribute of one of its modules or objects (``module._name``, ``cache._name``, also
    ``toolkit.stability.x._name``) or names as a string to ``setattr``/``monkeypatch.setattr``/``setitem``
    on one."""
    tree = ast.parse(path.read_text(), str(path))
    aliases = {}                          # local name -> what of the stage it is
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _in_stage(a.name) and a.asname:
                    aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and _in_stage(node.module):
            for a in node.names:
                aliases[a.asname or a.name] = f"{node.module}.{a.name}"

    def resolve(dotted):
        head, _, rest = dotted.partition(".")
        return aliases.get(head, head) + ("." + rest if rest else "")
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and _in_stage(node.module):
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names if _private(a.name)]
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            base = _dotted(node.value)
            if base is not None and _in_stage(resolve(base)):
                out.append((node.lineno, f"{resolve(base)}.{node.attr}"))
        elif isinstance(node, ast.Call) and len(node.args) >= 2:
            func = _dotted(node.func) or ""
            target, name = node.args[0], node.args[1]
            if (func.split(".")[-1] in ("setattr", "setitem", "delattr") and isinstance(name, ast.Constant)
                    and isinstance(name.value, str) and _private(name.value)):
                base = _dotted(target)
                if base is not None and _in_stage(resolve(base)):
                    out.append((node.lineno, f"{resolve(base)}.{name.value}"))
    return sorted(set(out))


def _all_references():
    refs = []
    for path in sorted(TESTS.rglob("*.py")):
        refs += [(path, line, name) for line, name in private_references(path)]
    return refs


def test_at_most_ten_private_references_each_with_a_reason():
    refs = _all_references()
    listing = "\n".join(f"{p.relative_to(TESTS)}:{line}: {name}" for p, line, name in refs)
    assert len(refs) <= LIMIT, f"{len(refs)} private references into {STAGE} (at most {LIMIT}):\n{listing}"
    missing = []
    for path, line, name in refs:
        lines = path.read_text().splitlines()
        here, above = lines[line - 1], lines[line - 2] if line > 1 else ""
        if "# private:" not in here and not above.strip().startswith("# private:"):
            missing.append(f"{path.relative_to(TESTS)}:{line}: {name}")
    assert not missing, "private references without a '# private: <reason>' comment:\n" + "\n".join(missing)


def test_the_count_sees_every_kind_of_reference(tmp_path):
    """Imports, attributes of the stage's modules and objects (aliased or dotted) and setattr by name all
    count; public names do not."""
    f = tmp_path / "t.py"
    f.write_text("import toolkit.stability.nyquist as ny\n"
                 "from toolkit.stability import contour, cache\n"
                 "from toolkit.stability.neutral import _perron_side, neutral_stable\n"
                 "import toolkit.stability\n"
                 "ny._refine\n"
                 "contour._contour\n"
                 "toolkit.stability.verdict._verdict\n"
                 "cache._entries\n"
                 "def t(monkeypatch):\n"
                 "    monkeypatch.setattr(contour, '_build_stack', None)\n"
                 "    monkeypatch.setattr(contour, 'STORE_SECONDS', 0.0)\n"
                 "ny.nyquist_stable\n")
    names = [n for _, n in private_references(f)]
    assert names == ["toolkit.stability.neutral._perron_side", "toolkit.stability.nyquist._refine",
                     "toolkit.stability.contour._contour", "toolkit.stability.verdict._verdict",
                     "toolkit.stability.cache._entries", "toolkit.stability.contour._build_stack"]
