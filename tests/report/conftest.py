import pytest


@pytest.fixture
def forbid_computing(monkeypatch):
    """Make every cost, simulation, Problem construction and stability check fail: a report
    section that only reads the study's stores runs unchanged."""
    import toolkit.analysis.controller
    import toolkit.loop.problem
    import toolkit.stability.verdict
    import toolkit.stability.nyquist

    def fail(*a, **k):
        pytest.fail("the report computed")

    for owner, name in ((toolkit.loop.problem.Problem, "__init__"), (toolkit.loop.problem.Problem, "simulate"),
                        (toolkit.loop.problem.Problem, "cost"), (toolkit.stability.verdict, "is_stable"),
                        (toolkit.stability.nyquist, "nyquist_stable"), (toolkit.stability.verdict, "closed_loop_stable"),
                        (toolkit.analysis.controller, "analyze")):
        monkeypatch.setattr(owner, name, fail)
