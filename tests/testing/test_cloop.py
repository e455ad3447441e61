import numpy as np
import pytest

import toolkit
from toolkit.loop.graph import SampledLoop
from toolkit.testing.cloop import CLoop, c_source
from toolkit.testing.reference import simulate_reference


@pytest.mark.parametrize("key", ["WB", "VL", "WW", "OR"])
def test_c_loop_equals_numpy_reference(key, paper_gains):
    p = toolkit.load_plant(key)
    loop = SampledLoop(p, 0.1 if key != "OR" else 0.02, p.horizon / 5)
    g = paper_gains[key]["es"]
    J, itse, isco = CLoop(loop)(g)
    ref = simulate_reference(loop, g)
    assert J == pytest.approx(ref["J"], rel=1e-12)
    np.testing.assert_allclose(isco, ref["isco"], rtol=1e-12)


def test_source_has_ring_buffers():
    src = c_source(SampledLoop(toolkit.load_plant("WB"), 0.05, 10.0))
    assert "& (R-1)" in src and "for (int k = 0;" in src


def test_threads_run_it_in_parallel(paper_gains):
    """Each call holds its own delay lines: concurrent calls give the single-thread result."""
    from concurrent.futures import ThreadPoolExecutor
    loop = SampledLoop(toolkit.load_plant("WB"), 0.1, 50.0)
    c = CLoop(loop)
    g = paper_gains["WB"]["ca"]
    with ThreadPoolExecutor(4) as ex:
        Js = list(ex.map(lambda _: c(g)[0], range(16)))
    assert Js == [c(g)[0]] * 16


def test_fast_math_build_leaves_the_process_ieee():
    """Loading the -ffast-math build must not switch the process to flush-to-zero."""
    tiny = float.fromhex("0x1p-1060")
    CLoop(SampledLoop(toolkit.load_plant("WB"), 0.5, 5.0), ("-O3", "-march=native", "-ffast-math"))
    assert tiny * 0.5 > 0.0
