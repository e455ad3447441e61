"""The folder tree is the pipeline: each stage imports only the stages before it, and no module imports
itself back through another (no import cycle), counting imports inside functions too."""

import ast
from pathlib import Path

import toolkit

PKG = Path(toolkit.__file__).parent

#: Pipeline order. A module may import its own stage and earlier ones only. The references
#: (``testing``) check the sampled loop; the benchmark and the CLI use everything.
RANK = {"plants": 0, "codegen": 0.5, "loop": 1, "stability": 1.2, "testing": 1.5, "optimize": 2, "analysis": 3,
        "study": 4, "report": 5, "bench": 5.5, "cli": 6}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every toolkit module ``path`` imports (module level and inside functions)."""
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "toolkit"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "toolkit":
                continue
            out.add(mod)
            for a in node.names:  # "from . import x" imports the module x
                if (PKG.parent / (mod + "." + a.name).replace(".", "/")).with_suffix(".py").exists():
                    out.add(mod + "." + a.name)
    return out


def _graph():
    return {_module_name(p): _imports(p) for p in PKG.rglob("*.py")}


def _stage(mod: str):
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in RANK else None


def test_no_flat_private_modules_left():
    assert sorted(p.name for p in PKG.glob("_*.py")) == ["__init__.py", "__main__.py"]


def test_imports_only_go_downstream():
    bad = []
    for mod, deps in _graph().items():
        s = _stage(mod)
        if s is None:
            continue
        for d in deps:
            t = _stage(d)
            if t is not None and RANK[t] > RANK[s]:
                bad.append(f"{mod} imports {d}")
            if t == "testing" and s not in ("testing", "bench"):
                bad.append(f"{mod} imports the test reference {d}")
            if d == "toolkit" and s != "cli":  # the CLI is a user of the public API
                bad.append(f"{mod} imports the top-level toolkit namespace (import the stage instead)")
    assert not bad, "\n".join(sorted(bad))


def test_no_import_cycle():
    graph = _graph()
    # a package's __init__ re-exports its modules: only edges between modules count
    edges = {m: {d for d in deps if d in graph and not _is_package(d)} for m, deps in graph.items()
             if not _is_package(m)}
    state, cycle = {}, []

    def visit(m, stack):
        state[m] = "open"
        for d in sorted(edges.get(m, ())):
            if state.get(d) == "open":
                cycle.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack + [d])
        state[m] = "done"

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    assert not cycle, "import cycles: " + "; ".join(" -> ".join(c) for c in cycle)


def _is_package(mod: str) -> bool:
    return (PKG.parent / mod.replace(".", "/") / "__init__.py").exists()
