import subprocess
import sys
import textwrap
import time

import pytest

#: A tiny reproduce study (one plant, two algorithms, two runs): the input of the phase tests.
TINY = dict(plants=["WW"], algorithms=["ga", "ca"], runs=2, budget=60, polish_options={"max_iter": 3})


@pytest.fixture
def start_study(tmp_path):
    """``start_study(out, n, jobs=1)``: a 12-unit study in a subprocess (slowed by its progress
    callback), returned once ``n`` of its unit files exist; the caller ends it."""
    procs = []

    def start(out, n: int, jobs: int = 1):
        script = tmp_path / f"run-{len(procs)}.py"
        script.write_text(textwrap.dedent(f"""
            import sys, time
            from toolkit.study import Runner, run_study
            if __name__ == "__main__":
                with Runner(jobs={jobs}) as runner:
                    run_study(sys.argv[1], ["WW"], ["ga"], runs=12, budget=60, seed0=3, runner=runner,
                              polish_options={{"max_iter": 3}}, progress=lambda p: time.sleep(0.3))
        """))
        proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        procs.append(proc)
        deadline = time.time() + 120
        while len(list(out.glob("WW/*.json"))) < n:
            assert proc.poll() is None, "the study ended before it could be stopped"
            assert time.time() < deadline
            time.sleep(0.02)
        return proc

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="session")
def tiny_results(tmp_path_factory):
    """The results folder of the tiny study (seed0 5); copy it before writing to it."""
    from toolkit.study import run_study
    out = tmp_path_factory.mktemp("tiny") / "res"
    run_study(out, seed0=5, **TINY)
    return out
