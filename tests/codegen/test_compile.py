import json
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from toolkit.codegen.compile import CompilerWarning, compile_functions

SNIPPET = """
import json, toolkit
p = toolkit.Problem("OR", step=0.02)
J = p.cost([0.65208, 0.241827, -0.01971, 0.25331, 0.144433, 0.053634])
print(json.dumps({"how": p.how, "J": J}))
"""


def _f():
    x = ca.SX.sym("x", 3)
    return ca.Function("sq", [x], [ca.sumsqr(x) + ca.sin(x[0])])


def test_compiled_equals_vm_and_is_cached(tmp_path):
    (fc,), how = compile_functions([_f()], cache=tmp_path)
    assert how == "compiled"
    x = [0.3, -1.0, 2.0]
    assert float(fc(x)) == pytest.approx(float(_f()(x)), rel=1e-15)
    (fc2,), how2 = compile_functions([_f()], cache=tmp_path)
    assert how2 == "cached" and len(list(tmp_path.glob("*.so"))) == 1


@pytest.mark.slow
def test_second_process_does_not_recompile(tmp_path):
    env = dict(os.environ, TOOLKIT_CACHE=str(tmp_path))
    first = json.loads(subprocess.check_output([sys.executable, "-c", SNIPPET], env=env))
    # no compiler on the second run: it must still load the library from the cache
    env2 = dict(env, CC="/nonexistent/cc", PATH="/nonexistent")
    second = json.loads(subprocess.check_output([sys.executable, "-c", SNIPPET], env=env2))
    assert first["how"] == "compiled" and second["how"] == "cached"
    assert first["J"] == second["J"]


def test_falls_back_to_vm_with_warning(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.warns(CompilerWarning, match="virtual machine"):
        (f,), how = compile_functions([_f()], cache=tmp_path)
    assert how == "vm" and float(f([1, 2, 3])) == pytest.approx(14 + np.sin(1))


@pytest.mark.slow
def test_concurrent_processes_compile_once(tmp_path):
    """Two processes that need the same library at the same time: one compiles it, the other waits
    for it (lock file) and loads it; neither sees a partial file."""
    env = dict(os.environ, TOOLKIT_CACHE=str(tmp_path))
    procs = [subprocess.Popen([sys.executable, "-c", SNIPPET], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [json.loads(p.communicate(timeout=600)[0]) for p in procs]
    assert sorted(o["how"] for o in outs) == ["cached", "compiled"]
    assert outs[0]["J"] == outs[1]["J"]
    assert len(list(tmp_path.glob("*.so"))) == 1 and not [p for p in tmp_path.iterdir() if p.is_dir()]


def test_compile_is_logged(tmp_path, caplog):
    with caplog.at_level("INFO", logger="toolkit.codegen.compile"):
        compile_functions([_f()], cache=tmp_path)
    assert any(r.getMessage().startswith("compiled ") and "sq" in r.getMessage() for r in caplog.records)


def test_native_builds_are_keyed_by_the_cpu(tmp_path):
    from toolkit.codegen import build_library, cpu_tag
    assert cpu_tag(("-O1",)) == "" and cpu_tag(("-O2", "-march=native"))
    src = "double one(void) { return 1.0; }\n"
    a, how = build_library(src, ("-O1", "-fPIC", "-shared"), cache=tmp_path)
    b, how2 = build_library(src, ("-O1", "-march=native", "-fPIC", "-shared"), cache=tmp_path)
    assert how == how2 == "compiled" and a != b
    assert build_library(src, ("-O1", "-fPIC", "-shared"), cache=tmp_path) == (a, "cached")
