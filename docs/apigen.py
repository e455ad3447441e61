"""Generate the API reference page (``api.rst``) from ``toolkit.__all__``.

``conf.py`` calls :func:`write` before every build, so a name added to ``toolkit.__all__`` appears
in the reference without anyone editing a page; ``tests/test_docs.py`` checks that every exported name
is there. Names are grouped by the stage they come from (``toolkit.<stage>``, the package of the
module that defines them), stages in the order in which ``toolkit.__all__`` first names them.
"""

from __future__ import annotations

import ast
import inspect
import re
import sys
from pathlib import Path

PAGE = "api.rst"
_TITLE = "API reference"


def _defining_module(name: str, obj) -> tuple[str, str]:
    """The module that defines ``obj`` (exported as ``toolkit.<name>``) and its name there.

    Classes and functions carry the module in ``__module__``. Constants do not: the defining module is
    the imported ``toolkit`` module whose source assigns the same object at top level, under ``name``
    or, for a constant re-exported under another name (``import X as Y``), under its own.
    """
    if inspect.ismodule(obj):
        return obj.__name__, name
    if inspect.isclass(obj) or inspect.isroutine(obj):
        return obj.__module__, obj.__name__
    modules = [m for m in sorted(sys.modules) if m.startswith("toolkit.")]
    aliases = [name] + sorted({var for m in modules for var, value in vars(sys.modules[m]).items()
                               if value is obj and var != name})
    for var in aliases:
        pattern = re.compile(rf"^{re.escape(var)}\s*(:[^=\n]*)?=", re.MULTILINE)
        for modname in modules:
            if getattr(sys.modules[modname], var, None) is not obj:
                continue
            try:
                source = inspect.getsource(sys.modules[modname])
            except (OSError, TypeError):
                continue
            if pattern.search(source):
                return modname, var
    return "toolkit", name


def _stage(modname: str) -> str:
    """``toolkit.loop.problem`` -> ``toolkit.loop``."""
    return ".".join(modname.split(".")[:2])


def _comment_doc(modname: str, name: str) -> list[str]:
    """The ``#:`` comment (above or after the assignment) or the string after it documenting ``name``.

    Read as Sphinx's autodoc reads them, without importing Sphinx (the tests run without it).
    """
    try:
        source = inspect.getsource(sys.modules[modname])
    except (KeyError, OSError, TypeError):
        return []
    lines = source.splitlines()
    body = ast.parse(source).body
    for k, node in enumerate(body):
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        if not any(isinstance(t, ast.Name) and t.id == name for t in targets):
            continue
        comment = []
        row = node.lineno - 2
        while row >= 0 and lines[row].lstrip().startswith("#:"):
            comment.insert(0, lines[row].lstrip()[2:].strip())
            row -= 1
        if not comment and "#:" in lines[node.end_lineno - 1]:
            comment = [lines[node.end_lineno - 1].split("#:", 1)[1].strip()]
        following = body[k + 1] if k + 1 < len(body) else None
        if (not comment and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)):
            comment = inspect.cleandoc(following.value.value).splitlines()
        return comment
    return []


def _value(obj) -> str | None:
    """A short rendering of a constant's value, or None where its repr says nothing useful."""
    if isinstance(obj, dict):
        return "{" + ", ".join(repr(k) + ": ..." for k in obj) + "}"
    text = repr(obj)
    if "<" in text or len(text) > 200:
        return None
    return text


def _entry(name: str, obj, modname: str, var: str) -> list[str]:
    target = f"toolkit.{name}"
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        return [f".. autoexception:: {target}", ""]
    if inspect.isclass(obj):
        return [f".. autoclass:: {target}", "   :members:", ""]
    if inspect.isroutine(obj):
        return [f".. autofunction:: {target}", ""]
    lines = [f".. py:data:: {target}"]
    if inspect.ismodule(obj):   # a module re-exported by name: its summary, and where to read on
        summary = (inspect.getdoc(obj) or "").strip().split("\n\n")[0]
        return lines + ["", *(f"   {line}" for line in summary.splitlines()), "",
                        f"   The module ``{obj.__name__}``.", ""]
    value = _value(obj)
    if value is not None:
        lines.append(f"   :value: {value}")
    lines.append("")
    doc = _comment_doc(modname, var)
    for line in doc or [f"A constant of type ``{type(obj).__name__}``."]:
        lines.append(f"   {line}" if line.strip() else "")
    where = f"``{modname}``" + ("" if var == name else f" as ``{var}``")
    lines += ["", f"   Defined in {where}.", ""]
    return lines


def _stage_summary(stage: str) -> str:
    doc = inspect.getdoc(sys.modules.get(stage)) or ""
    return doc.strip().split("\n\n")[0].replace("\n", " ")


def api_rst() -> str:
    """The text of the API reference page: one autodoc entry per name of ``toolkit.__all__``."""
    import toolkit

    groups: dict[str, list[tuple[str, object, str, str]]] = {}
    for name in toolkit.__all__:
        obj = getattr(toolkit, name)
        modname, var = _defining_module(name, obj)
        groups.setdefault(_stage(modname), []).append((name, obj, modname, var))
    lines = [_TITLE, "=" * len(_TITLE), "",
             "Every public name of the toolkit, as ``toolkit.<name>`` (``toolkit.__all__``), grouped by",
             "the stage that defines it. This page is generated by ``docs/apigen.py`` at every build.", ""]
    for stage, entries in groups.items():
        title = f"``{stage}``"
        lines += [title, "-" * len(title), ""]
        summary = _stage_summary(stage)
        if summary:
            lines += [summary, ""]
        lines += [".. currentmodule:: toolkit", ""]
        for name, obj, modname, var in entries:
            lines += _entry(name, obj, modname, var)
    return "\n".join(lines).rstrip() + "\n"


def write(docs_dir: Path) -> Path:
    """Write :func:`api_rst` to ``docs_dir/api.rst`` if its text changed (Sphinx rebuilds on mtime)."""
    path = Path(docs_dir) / PAGE
    text = api_rst()
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")
    return path
