"""The real-axis screen (toolkit.stability.real_axis): a sign change of det(I + G C) on sigma > 0."""

import numpy as np
import pytest

from toolkit.plants.registry import load_plant
from toolkit.stability import cache, nyquist_stable, real_axis, real_axis_ends_differ, real_axis_root

PAPER = ("WB", "VL", "WW", "OR")


def test_real_axis_screen_finds_the_real_pole_and_nothing_else(problems, paper_gains):
    for key in PAPER:
        plant = problems[key].loop.plant
        g = np.asarray(paper_gains[key]["ca"], dtype=float)
        assert not real_axis_root(plant, g)             # stable: no real zero
        flip = g.copy()
        flip[:3] *= -1.0                                # one loop's signs: det(G(0) K_I) changes sign
        assert real_axis_root(plant, flip)
        assert nyquist_stable(plant, flip)["encirclements"] != 0


@pytest.mark.parametrize("Tf", [0.0, 0.1])
def test_real_axis_ends_are_the_screen_on_its_two_ends(siso, monkeypatch, Tf):
    """The ends test (plain floats up to 3 x 3, numpy on two samples above) decides as the screen
    itself on a screen of two samples, its ends (geomspace keeps them exactly): signed zeros,
    infinities and NaN included, 1 x 1 to 4 x 4; and a sign change between them is one the full
    screen finds."""
    rng = np.random.default_rng(2)
    plants = [load_plant(k) for k in ("WB", "OLMR", "A1")] + [siso()]
    found = 0
    for plant in plants:
        n = plant.shape[0]
        gains = []
        for k in range(300):
            g = rng.standard_normal(3 * n) * 10.0 ** rng.uniform(-4, 4, 3 * n)
            if k % 5 == 0:
                g[rng.integers(3 * n)] = rng.choice([0.0, -0.0, 1e300, -1e300, 1e155])
            gains.append(g)
        ends = [real_axis_ends_differ(plant, g, Tf) for g in gains]
        for g, differ in zip(gains, ends):
            if differ:
                found += 1
                assert real_axis_root(plant, g, Tf)
        with monkeypatch.context() as m:
            m.setattr(real_axis, "REAL_AXIS_POINTS", 2)
            cache.clear()
            assert [real_axis_root(plant, g, Tf) for g in gains] == ends, plant.name
        cache.clear()
    assert found > 100
