"""The study stores: atomic JSON files and the one JSON codec of their records.

Strict JSON has no ``inf`` or ``nan``. :func:`encode` writes a non-finite float
either as ``null`` (``nonfinite="null"``: the unit records of the tuning study,
whose readers take a missing J as infinitely bad) or as the string ``"inf"``,
``"-inf"`` or ``"nan"`` (``nonfinite="string"``, lossless: :func:`decode` gives the
float back). A store is written only by the process that runs the study (workers
return records), one whole file at a time (:func:`atomic_write_json`), so a file
either does not exist or is complete.

Imports only numpy.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

__all__ = ["NONFINITE", "encode", "dumps", "decode", "as_float", "roundtrip", "atomic_write_json", "read_unit", "KeyedFile",
           "remove_stale_tmp"]

#: How :func:`encode` writes a non-finite float: JSON ``null``, or a string that :func:`decode` reads back.
NONFINITE = ("null", "string")


def encode(v, nonfinite: str = "null"):
    """``v`` as plain JSON data: arrays and tuples to lists, numpy scalars to Python numbers.

    Parameters
    ----------
    v : object
        Dicts (keys become strings), lists, tuples, arrays, numbers, strings, None.
    nonfinite : {"null", "string"}
        A non-finite float becomes None, or ``"inf"``, ``"-inf"``, ``"nan"``.

    Returns
    -------
    object
        What :func:`json.dumps` writes with ``allow_nan=False``.
    """
    if isinstance(v, dict):
        return {str(k): encode(x, nonfinite) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        # a float or integer array without non-finite entries is its tolist() (Python floats and
        # ints): one C call where the element-wise recursion costs microseconds per number
        if v.dtype.kind in "iu" or (v.dtype.kind == "f" and np.isfinite(v).all()):
            return v.tolist()
        return encode(v.tolist(), nonfinite)
    if isinstance(v, (list, tuple)):
        if _finite_numbers(v):
            return list(v)
        return [encode(x, nonfinite) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isfinite(v):
            return v
        if nonfinite == "null":
            return None
        return "nan" if math.isnan(v) else "inf" if v > 0 else "-inf"
    return v


def _finite_numbers(v) -> bool:
    """Is ``v`` a non-empty list or tuple of finite Python floats, or of Python ints (no bools): its own encoding?"""
    if not v:
        return False
    types = set(map(type, v))
    if types == _FLOAT:
        return all(map(math.isfinite, v))
    return types == _INT


_FLOAT, _INT = {float}, {int}
_FLOAT_REPR = float.__repr__
_INT_REPR = int.__repr__
_STR = json.encoder.encode_basestring_ascii


def _dump(v, level: int) -> str:
    """``v`` (plain JSON data) as ``json.dumps(v, indent=1, allow_nan=False)`` writes it at nesting ``level``.

    The same text, byte for byte, as the standard encoder's (its pure-Python indenting
    path costs microseconds per number; records hold millions of samples): one item per
    line, ``level + 1`` spaces before an item, ``level`` before the closing bracket.
    """
    if isinstance(v, str):
        return _STR(v)
    if v is None:
        return "null"
    if v is True:
        return "true"
    if v is False:
        return "false"
    t = type(v)
    if t is float:
        if not math.isfinite(v):
            raise ValueError(f"Out of range float values are not JSON compliant: {v!r}")
        return _FLOAT_REPR(v)
    if t is int:
        return _INT_REPR(v)
    inner = "\n" + " " * (level + 1)
    close = "\n" + " " * level
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = []
        for k, x in v.items():
            if not isinstance(k, str):
                raise TypeError(f"keys must be str, not {type(k).__name__}")
            items.append(_STR(k) + ": " + _dump(x, level + 1))
        return "{" + inner + ("," + inner).join(items) + close + "}"
    if isinstance(v, (list, tuple)):
        if not v:
            return "[]"
        if set(map(type, v)) == _FLOAT:
            if not all(map(math.isfinite, v)):
                raise ValueError("Out of range float values are not JSON compliant")
            parts = map(_FLOAT_REPR, v)
        else:
            parts = (_dump(x, level + 1) for x in v)
        return "[" + inner + ("," + inner).join(parts) + close + "]"
    if isinstance(v, float):  # a float subclass, as json writes it
        return _dump(float(v), level)
    if isinstance(v, int):
        return _INT_REPR(int(v))
    raise TypeError(f"Object of type {type(v).__name__} is not JSON serializable")


def dumps(data, nonfinite: str = "null") -> str:
    """The text :func:`atomic_write_json` writes for ``data`` (without its final newline).

    Parameters
    ----------
    data : object
        Anything :func:`encode` takes.
    nonfinite : {"null", "string"}
        How non-finite floats are written (see :func:`encode`).

    Returns
    -------
    str
        ``json.dumps(encode(data, nonfinite), indent=1, allow_nan=False)``, byte for byte.
    """
    return _dump(encode(data, nonfinite), 0)


def decode(v):
    """Inverse of ``encode(v, nonfinite="string")``: ``"inf"``, ``"-inf"``, ``"nan"`` back to floats.

    Parameters
    ----------
    v : object
        JSON data.

    Returns
    -------
    object
        ``v`` with those strings replaced by floats, at any depth.
    """
    if isinstance(v, dict):
        return {k: decode(x) for k, x in v.items()}
    if isinstance(v, list):
        return [decode(x) for x in v]
    if isinstance(v, str) and v in ("inf", "-inf", "nan"):
        return float(v)
    return v


def as_float(v, default: float = math.nan) -> float:
    """``float(v)``, or ``default`` when ``v`` is None or not a number.

    Parameters
    ----------
    v : object
        A number, a numeric string, None, ...
    default : float
        The value for None and non-numbers.

    Returns
    -------
    float
    """
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


def roundtrip(data, nonfinite: str = "null"):
    """What reading back ``atomic_write_json(path, data, nonfinite=nonfinite)`` gives.

    Parameters
    ----------
    data : object
    nonfinite : {"null", "string"}

    Returns
    -------
    object
    """
    back = json.loads(json.dumps(encode(data, nonfinite), allow_nan=False))
    return decode(back) if nonfinite == "string" else back


def atomic_write_json(path, data, *, nonfinite: str = "null") -> None:
    """Write ``data`` as JSON to ``path`` so that ``path`` is never seen half written.

    The text goes to a temporary file in the same folder (named after this
    process), is flushed and fsynced, then renamed over ``path`` with
    :func:`os.replace` (atomic on POSIX); the folder is fsynced too. On any
    error the temporary file is removed and ``path`` keeps its old content.

    Parameters
    ----------
    path : path
        The file; its folder is created if needed.
    data : object
        Anything :func:`encode` takes.
    nonfinite : {"null", "string"}
        How non-finite floats are written (see :func:`encode`).

    Returns
    -------
    None
    """
    _write_text(Path(path), dumps(data, nonfinite) + "\n")


def _write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (the mechanics of :func:`atomic_write_json`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}.tmp"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    try:
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # some filesystems cannot fsync a directory
        pass


def read_unit(path) -> dict | None:
    """The JSON object in ``path``, or None when it is missing or does not parse.

    Parameters
    ----------
    path : path

    Returns
    -------
    dict or None
        As written (non-finite floats as :func:`atomic_write_json` wrote them).
    """
    try:
        with open(path, encoding="utf-8") as fh:
            rec = json.load(fh)
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def remove_stale_tmp(root, pattern: str = "*/.*.tmp") -> None:
    """Remove the temporary files under ``root`` left by processes that no longer exist.

    Parameters
    ----------
    root : path
    pattern : str
        Glob of the temporary files (:func:`atomic_write_json` names them ``.<name>.<pid>.tmp``).

    Returns
    -------
    None
    """
    for tmp in Path(root).glob(pattern):
        try:
            pid = int(tmp.name.rsplit(".", 2)[-2])
        except (ValueError, IndexError):
            continue
        if pid == os.getpid() or not _alive(pid):
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class KeyedFile:
    """One JSON file of records by key, ``{schema_field: schema, "entries": {key: record}}``.

    Rewritten atomically after each :meth:`put`, so an interrupted phase loses only the
    records in flight; a file of another schema is ignored (and replaced at the first put).

    Parameters
    ----------
    path : path
        The file.
    schema : str
        Its layout's name and version; entries of another schema are not read.
    schema_field : str
        The top-level field holding ``schema``.
    nonfinite : {"null", "string"}
        How non-finite floats are written (:func:`encode`); with ``"string"`` the
        entries are read back decoded.
    """

    def __init__(self, path, schema: str, schema_field: str = "schema", nonfinite: str = "null"):
        self.path, self.schema, self.field, self.nonfinite = Path(path), schema, schema_field, nonfinite
        data = read_unit(self.path) or {}
        self.entries = data.get("entries", {}) if data.get(schema_field) == schema else {}
        self.computed = 0
        # each entry's text as it sits in the file (nesting level 2), made once: the file is
        # rewritten after every put, and re-encoding the entries before it made a phase quadratic
        self._texts: dict = {}

    @staticmethod
    def key(*parts) -> str:
        """A short hash of ``parts`` (floats by their ``repr``, so equal keys mean equal inputs)."""
        def plain(v):
            if isinstance(v, (list, tuple, np.ndarray)):
                return [plain(x) for x in v]
            return repr(float(v)) if isinstance(v, (float, np.floating)) else v
        return hashlib.sha256(json.dumps(plain(list(parts))).encode()).hexdigest()[:24]

    def get(self, key):
        """The record stored under ``key`` (decoded), or None."""
        rec = self.entries.get(key)
        return decode(rec) if rec is not None and self.nonfinite == "string" else rec

    def put(self, key, record) -> None:
        """Store ``record`` under ``key`` and rewrite the file."""
        self.entries[key] = encode(record, self.nonfinite)
        self._texts.pop(key, None)
        self.computed += 1
        _write_text(self.path, self.text() + "\n")

    def text(self) -> str:
        """The file's JSON text (without the final newline): ``dumps({schema_field: schema, "entries": entries})``."""
        if not self.entries:
            entries = "{}"
        else:
            items = []
            for k, rec in self.entries.items():
                t = self._texts.get(k)
                if t is None:
                    t = self._texts[k] = _dump(rec, 2)
                items.append(_STR(str(k)) + ": " + t)
            entries = "{\n  " + ",\n  ".join(items) + "\n }"
        return "{\n " + _STR(self.field) + ": " + _dump(self.schema, 1) + ",\n " + _STR("entries") + ": " + entries + "\n}"
