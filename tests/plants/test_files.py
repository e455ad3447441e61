"""Plant files: reading, the round-trip writer, and one-line errors for malformed files."""

import pathlib
import tempfile

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import toolkit
import toolkit.plants.nxn  # noqa: F401  (registers OLMR, TY, A1)
from toolkit import Element, Plant, PlantError
from toolkit.plants.files import plant_to_toml, read_plant_file


def _write(tmp_path, text, name="plant.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _roundtrip(plant, tmp_path):
    return read_plant_file(_write(tmp_path, plant_to_toml(plant)))


@pytest.mark.parametrize("key", ["WB", "VL", "WW", "OR", "OLMR", "TY", "A1"])
def test_catalogue_roundtrip(key, tmp_path):
    plant = toolkit.load_plant(key)
    assert _roundtrip(plant, tmp_path) == plant


def test_roundtrip_writes_lags_for_factored_elements():
    text = plant_to_toml(toolkit.load_plant("A1"))
    assert "lags = [" in text and "leads = [" in text and "num = [" not in text


def test_rational_element_roundtrip(tmp_path):
    under = Element(0.5, (1.0,), (100.0, 6.0, 1.0), 2.0)           # underdamped, zeta = 0.3
    odd = Element(-1.3, (2.0, 1.0), (3.0, 7.0, 1.0), 0.25)          # real poles, den(0) != 1
    plant = Plant(((under, Element.from_lags(1.0, [3.0, 3.0, 2.0], [1.5])),
                   (Element(0.0), odd)),
                  name='quote " backslash \\ unicode é 😀', time_unit="h", horizon=12.5,
                  key="X", reference="ref", inputs=("a", "b"), outputs=("c", "d"), aliases=("x1",))
    text = plant_to_toml(plant)
    assert "num = [" in text and "den = [" in text
    assert _roundtrip(plant, tmp_path) == plant


def test_minimal_file_defaults(tmp_path):
    plant = read_plant_file(_write(tmp_path, "gain = [[2.0, 0], [1, -3]]\n", "mini.toml"))
    assert plant.name == "mini" and plant.time_unit == "s" and plant.horizon is None
    assert plant.shape == (2, 2) and plant[0, 1].is_zero
    assert plant[1, 1] == Element(-3.0) and plant.inputs == ("u1", "u2")


def test_scalar_lag_equals_list(tmp_path):
    head = "gain = [[1.5]]\ndelay = [[1]]\n"
    a = read_plant_file(_write(tmp_path, head + "lags = [[4.0]]\n", "a.toml"))
    b = read_plant_file(_write(tmp_path, head + "lags = [[[4.0]]]\n", "b.toml"))
    assert a.elements == b.elements == ((Element.from_lags(1.5, [4.0], [], 1.0),),)


def test_general_rational_syntax(tmp_path):
    text = """
name = "rational"
gain = [[0.5, 2.0]]
delay = [[2.0, 0.0]]
lags = [[[], 3.0]]
den = [[[100.0, 6.0, 1.0], []]]
num = [[[-4.0, 1.0], []]]
"""
    plant = read_plant_file(_write(tmp_path, text))
    assert plant[0, 0] == Element(0.5, (-4.0, 1.0), (100.0, 6.0, 1.0), 2.0)
    assert plant[0, 1] == Element.from_lags(2.0, [3.0])
    w = np.array([0.0, 0.1, 1.0])
    s = 1j * w
    expect = 0.5 * (-4 * s + 1) / (100 * s**2 + 6 * s + 1) * np.exp(-2 * s)
    assert np.allclose(plant.freqresp(w)[:, 0, 0], expect)


def test_den_only_means_unit_numerator(tmp_path):
    plant = read_plant_file(_write(tmp_path, "gain = [[1.0]]\nden = [[[4.0, 4.0, 1.0]]]\n"))
    assert plant[0, 0] == Element(1.0, (1.0,), (4.0, 4.0, 1.0), 0.0)


_OK = "gain = [[1, 2], [3, 4]]\n"

BAD = {
    "syntax": ("gain = [[1, 2], [3, 4]\nname = 'x'\n", None, "TOML syntax error"),
    "missing gain": ("name = 'x'\n", "gain", "missing"),
    "gain not a matrix": ("gain = 3.0\n", "gain", "matrix"),
    "gain flat list": ("gain = [1.0, 2.0]\n", "gain", "matrix"),
    "gain empty": ("gain = []\n", "gain", "matrix"),
    "ragged gain": ("gain = [[1, 2], [3]]\n", "gain", "ragged"),
    "ragged delay": (_OK + "delay = [[1, 2], [3]]\n", "delay", "ragged"),
    "delay wrong size": ("gain = [[1, 2, 3], [1, 2, 3], [1, 2, 4]]\n"
                         "delay = [[1, 2], [1, 2], [1, 2]]\n", "delay", "3x2 but gain is 3x3"),
    "lags wrong size": (_OK + "lags = [[1, 2]]\n", "lags", "1x2 but gain is 2x2"),
    "negative lag": (_OK + "lags = [[1, [2, -3]], [1, 1]]\n", "lags", "negative time constant"),
    "negative lead": (_OK + "leads = [[[], []], [[-1], []]]\n", "leads", "negative time constant"),
    "negative delay": (_OK + "delay = [[0, -0.5], [0, 0]]\n", "delay", "negative delay"),
    "string gain": ("gain = [[1, 'two'], [3, 4]]\n", "gain", "not a number"),
    "bool delay": (_OK + "delay = [[true, 0], [0, 0]]\n", "delay", "not a number"),
    "string lag": (_OK + "lags = [[['x'], 1], [1, 1]]\n", "lags", "not a number"),
    "nested lag": (_OK + "lags = [[[[1]], 1], [1, 1]]\n", "lags", "not a number"),
    "infinite gain": ("gain = [[inf, 1], [1, 1]]\n", "gain", "not finite"),
    "nan delay": (_OK + "delay = [[nan, 0], [0, 0]]\n", "delay", "not finite"),
    "typo key": (_OK + "lag = [[1, 1], [1, 1]]\n", "lag", "did you mean 'lags'"),
    "unknown key": (_OK + "colour = 'red'\n", "colour", "unknown key"),
    "unknown table": (_OK + "[extra]\nx = 1\n", "extra", "unknown key"),
    "inputs count": (_OK + "inputs = ['a']\n", "inputs", "1 names for 2 inputs"),
    "outputs type": (_OK + "outputs = 'y'\n", "outputs", "list of strings"),
    "name type": (_OK + "name = 3\n", "name", "must be a string"),
    "horizon negative": (_OK + "horizon = -5.0\n", "horizon", "positive"),
    "horizon string": (_OK + "horizon = 'long'\n", "horizon", "not a number"),
    "lags and den": (_OK + "lags = [[1, 1], [1, 1]]\nden = [[[2, 1], []], [[], []]]\n",
                     "den", "not both"),
    "den scalar": (_OK + "den = [[2.0, []], [[], []]]\n", "den", "list of coefficients"),
    "unstable den": (_OK + "den = [[[1.0, -1.0], []], [[], []]]\n", "den", "unstable"),
    "improper num": (_OK + "num = [[[1.0, 0.0, 1.0], []], [[], []]]\n", "num", "not proper"),
    "integrating den": (_OK + "den = [[[1.0, 0.0], []], [[], []]]\n", "den", "D(0) = 0"),
    "integer beyond the floats": ("gain = [[1, 2], [3, 1" + "0" * 400 + "]]\n", "gain", "out of range"),
    "deeply nested value": ("gain = [[1.0]]\nname = " + "[" * 100 + "1" + "]" * 100 + "\n", "name",
                            "must be a string"),
    "too many lags": ("gain = [[1.0]]\nlags = [[" + str([1.0] * 21) + "]]\n", "lags", "MAX_ORDER"),
    "too large a plant": ("gain = [" + ", ".join(["[" + ", ".join(["1.0"] * 101) + "]"] * 2) + "]\n", "gain",
                          "MAX_PLANT_SIZE"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_file(case, tmp_path):
    text, key, what = BAD[case]
    path = _write(tmp_path, text, "bad_plant.toml")
    with pytest.raises(PlantError) as info:
        read_plant_file(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg and what in msg
    if key is not None:
        assert f"key {key!r}" in msg
    assert info.value.__cause__ is None and info.value.__suppress_context__
    with pytest.raises(PlantError, match="bad_plant.toml"):   # the same through load_plant
        toolkit.load_plant(str(path))


@pytest.mark.parametrize("text, line", [("name = 'x'\ngain = [[1, 2]\n", 2),
                                        ("gain = [[1]]\nname = \ntime_unit = 's'\n", 2)])
def test_syntax_error_names_line(text, line, tmp_path):
    with pytest.raises(PlantError, match=rf"TOML syntax error: .*line {line}\b"):
        read_plant_file(_write(tmp_path, text))


@pytest.mark.parametrize("make, what", [
    (lambda d: d / "missing.toml", "no such file"),
    (lambda d: d, "cannot read"),
    (lambda d: (d / "latin1.toml", (d / "latin1.toml").write_bytes(b"name = '\xe9'\n"))[0],
     "not UTF-8"),
])
def test_unreadable_file(make, what, tmp_path):
    path = make(tmp_path)
    with pytest.raises(PlantError) as info:
        read_plant_file(path)
    assert str(path) in str(info.value) and what in str(info.value)


@pytest.mark.parametrize("make, what", [
    (lambda d: (d / "deep.toml", (d / "deep.toml").write_text("gain = " + "[" * 100000 + "]" * 100000))[0],
     "nested too deeply"),
    (lambda d: (d / "big.toml", (d / "big.toml").write_bytes(b"#" * (16 * 2**20 + 1)))[0], "MAX_FILE_BYTES"),
    (lambda d: str(d / "nul\0.toml"), "cannot read"),
    (lambda d: (d / "bin.toml", (d / "bin.toml").write_bytes(bytes(range(256))))[0], "not UTF-8"),
    (lambda d: (d / "empty.toml", (d / "empty.toml").write_bytes(b""))[0], "missing"),
])
def test_extreme_files_get_one_line(make, what, tmp_path):
    path = make(tmp_path)
    with pytest.raises(PlantError) as info:
        read_plant_file(path)
    assert what in str(info.value) and "\n" not in str(info.value)



def test_load_plant_missing_toml(tmp_path):
    with pytest.raises(PlantError, match="no such file"):
        toolkit.load_plant(str(tmp_path / "nope.toml"))


_tau = st.sampled_from([0.0, 0.5, 1.0, 2.38, 3.89, 7.14, 18.8, 66.67, 400.0])
_element = st.one_of(
    st.just(Element(0.0)),
    st.builds(lambda g, lags, leads, d: Element.from_lags(g, lags, leads[:sum(map(bool, lags))], d),
              st.floats(-50, 50, allow_nan=False).filter(lambda g: g != 0),
              st.lists(_tau, max_size=3), st.lists(_tau, max_size=1),
              st.floats(0, 60, allow_nan=False)),
    st.builds(lambda g, a, b: Element(g, (1.0,), (a, b, 1.0)),
              st.floats(0.1, 5), st.floats(1, 100), st.floats(0.1, 10)),
)


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(st.integers(1, 3).flatmap(lambda n: st.integers(1, 3).flatmap(
    lambda m: st.lists(st.lists(_element, min_size=m, max_size=m), min_size=n, max_size=n))))
def test_roundtrip_property(rows):
    plant = Plant(tuple(tuple(r) for r in rows), name="random", horizon=10.0)
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "p.toml"
        path.write_text(plant_to_toml(plant), encoding="utf-8")
        assert read_plant_file(path) == plant
