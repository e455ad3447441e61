"""The study stores: atomic JSON files, the one JSON codec, keyed files."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from toolkit.study.store import (KeyedFile, as_float, atomic_write_json, decode, dumps, encode, read_unit,
                                 remove_stale_tmp, roundtrip)


def test_atomic_write_json_roundtrip_and_no_tmp(tmp_path):
    path = tmp_path / "a" / "x.json"
    atomic_write_json(path, {"v": np.float64(1.5), "arr": np.arange(3), "inf": float("inf")})
    assert json.loads(path.read_text()) == {"v": 1.5, "arr": [0, 1, 2], "inf": None}
    assert [p.name for p in path.parent.iterdir()] == ["x.json"]


def test_atomic_write_json_failure_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "x.json"
    atomic_write_json(path, {"v": 1})

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_json(path, {"v": 2})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_read_unit_rejects_garbage(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"plant": "WW", "J": 1')  # truncated
    assert read_unit(p) is None
    assert read_unit(tmp_path / "missing.json") is None
    (tmp_path / "list.json").write_text("[1, 2]")
    assert read_unit(tmp_path / "list.json") is None


def test_codec_nonfinite_null_or_string():
    v = {"a": math.inf, "b": [-math.inf, 1.5, np.float64(2.0)], "c": np.array([1.0, np.inf]), "d": "x",
         "e": None, "f": np.bool_(True), "g": (np.int64(3), math.nan)}
    assert encode(v) == {"a": None, "b": [None, 1.5, 2.0], "c": [1.0, None], "d": "x", "e": None, "f": True,
                         "g": [3, None]}
    s = encode(v, "string")
    assert s["a"] == "inf" and s["b"][0] == "-inf" and s["g"][1] == "nan"
    back = decode(json.loads(json.dumps(s, allow_nan=False)))
    assert back["a"] == math.inf and back["b"] == [-math.inf, 1.5, 2.0] and math.isnan(back["g"][1])
    assert roundtrip(v)["c"] == [1.0, None] and roundtrip(v, "string")["c"] == [1.0, math.inf]


def test_atomic_write_json_string_mode(tmp_path):
    atomic_write_json(tmp_path / "x.json", {"J": math.inf}, nonfinite="string")
    assert read_unit(tmp_path / "x.json") == {"J": "inf"}


def test_as_float():
    assert as_float("1.5") == 1.5 and math.isnan(as_float(None)) and as_float("x", math.inf) == math.inf


def test_keyed_file(tmp_path):
    path = tmp_path / "k.json"
    kf = KeyedFile(path, "s-1", nonfinite="string")
    k = KeyedFile.key("a", 0.1, [1.0, 2.0])
    assert k == KeyedFile.key("a", 0.1, (1.0, 2.0)) and k != KeyedFile.key("a", 0.1000000000000001, [1.0, 2.0])
    kf.put(k, {"v": math.inf})
    assert KeyedFile(path, "s-1", nonfinite="string").get(k) == {"v": math.inf}
    assert KeyedFile(path, "s-2").entries == {}  # another schema: not read
    assert kf.computed == 1 and [p.name for p in tmp_path.iterdir()] == ["k.json"]


def test_remove_stale_tmp(tmp_path):
    (tmp_path / "WW").mkdir()
    dead = tmp_path / "WW" / ".ga-0.json.999999999.tmp"
    mine = tmp_path / "WW" / f".ga-1.json.{os.getpid()}.tmp"
    other = tmp_path / "WW" / f".ga-2.json.{os.getppid()}.tmp"
    for p in (dead, mine, other):
        p.write_text("{")
    remove_stale_tmp(tmp_path)
    assert not dead.exists() and not mine.exists() and other.exists()


#: Data of every shape the stores hold: nested dicts and lists, arrays with and without
#: non-finite entries, numpy scalars, escaped strings, empty containers, extreme floats.
CODEC_CASES = [
    [], {}, [[]], [{}], {"a": [], "b": {}}, [1, 2.5, True, None, "x\n\u00e9\"q"],
    [1.0, 1e300, -0.0, 5e-324, 0.1], {"k": [[1.0, 2.0], [3, 4]], "s": "t"}, np.array([1.0, np.nan, -np.inf]),
    np.arange(3), np.zeros((2, 0)), np.eye(2), (1.0, 2.0), [np.float64(1.5), np.int64(3), np.bool_(True)],
    {1: 2.0, "n": None}, [10 ** 30, -1], [[1.0, float("inf")], [2.0, 3.0]], np.array([[1, 2], [3, 4]], dtype=np.int32),
]


@pytest.mark.parametrize("nonfinite", ["null", "string"])
@pytest.mark.parametrize("case", range(len(CODEC_CASES)))
def test_dumps_is_the_standard_indented_json(case, nonfinite):
    data = CODEC_CASES[case]
    assert dumps(data, nonfinite) == json.dumps(encode(data, nonfinite), indent=1, allow_nan=False)


def test_dumps_refuses_what_json_refuses():
    with pytest.raises(TypeError, match="not JSON serializable"):
        dumps([object()])


def test_keyed_file_text_is_the_whole_file_dumped(tmp_path):
    path = tmp_path / "k.json"
    f = KeyedFile(path, "s/1", nonfinite="string")
    assert f.text() == json.dumps({"schema": "s/1", "entries": {}}, indent=1)
    f.put("a", {"x": np.array([1.0, np.inf]), "y": [1, 2]})
    f.put("b", {"z": {"w": [0.5, -0.0]}})
    f.put("a", {"x": np.array([2.0])})  # replaced: its text is made again
    want = {"schema": "s/1", "entries": {"a": {"x": [2.0]}, "b": {"z": {"w": [0.5, -0.0]}}}}
    assert path.read_text() == json.dumps(want, indent=1) + "\n"
    g = KeyedFile(path, "s/1", nonfinite="string")  # entries read back are written back unchanged
    g.put("c", {"v": "inf"})
    want["entries"]["c"] = {"v": "inf"}
    assert path.read_text() == json.dumps(want, indent=1) + "\n"
