"""Fixtures of the stability stage's tests."""

import json
import math
from pathlib import Path

import pytest

import toolkit
from toolkit import Element, Plant
from toolkit.stability import (STABILITY_TOL, neutral_check, nyquist_decay, nyquist_stable,
                               sampled_spectral_radius)

PAPER = ("WB", "VL", "WW", "OR")


@pytest.fixture(scope="session")
def problems():
    # backend="vm": nothing here evaluates J through the compiled path
    return {k: toolkit.Problem(k, backend="vm") for k in PAPER}


def _siso(gain=2.0, lag=5.0, delay=1.0):
    return Plant(((Element.from_lags(gain, [lag], [], delay),),), name="siso", horizon=50.0)


@pytest.fixture(scope="session")
def siso():
    """``siso(gain, lag, delay)``: a first-order plant with a delay."""
    return _siso


def _reference_is_stable(problem, g, decay=0.0):
    """``is_stable`` as it was computed before the guard was made cheap: the roots of the neutral
    polynomial, the Nyquist count on the full contour, the sampled radius when unresolved."""
    loop = problem.loop
    plant, Tf = loop.plant, loop.derivative_filter
    neu = neutral_check(plant, g, Tf)                  # abscissa=True: numpy.roots
    if decay:
        r = nyquist_decay(plant, g, decay, Tf)
        ok = (not neu["neutral"]) or (not neu["improper"] and (neu["abscissa"] < -decay if neu["abscissa"]
                                                               is not None else neu["stable"]))
        if r["unresolved"] == 0:
            return bool(r["encirclements"] == 0 and ok)
        return sampled_spectral_radius(loop, g) < math.exp(-decay * loop.h)
    r = nyquist_stable(plant, g, Tf)
    if r["unresolved"] == 0:
        return bool(r["encirclements"] == 0 and neu["stable"])
    return sampled_spectral_radius(loop, g) < 1.0 - STABILITY_TOL


@pytest.fixture(scope="session")
def reference_is_stable():
    """The straightforward verdict (roots, whole contour) the guard must reproduce."""
    return _reference_is_stable


@pytest.fixture(scope="module")
def recorded_verdicts():
    return json.loads((Path(__file__).parent / "data" / "guard_verdicts.json").read_text())["plants"]
