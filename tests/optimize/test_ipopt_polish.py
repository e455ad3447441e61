"""Ipopt polish (toolkit.optimize.ipopt_polish)."""

import concurrent.futures as cf
import math
import multiprocessing

import casadi as ca
import numpy as np
import pytest

import toolkit
from toolkit.optimize.ipopt_polish import build_solver, minimize_bounded, polish, polish_many, variable_scale

# The paper's Table I/II gains (Kp1, Ki1, Kd1, Kp2, Ki2, Kd2).
PAPER_GAINS = {
    "WB": [0.273853, 0.001801, 0.25349, -0.25855, -0.01177, -0.5521],
    "VL": [-1.21045, -0.15963, -0.41414, 1.648765, 0.16293, 0.572449],
    "WW": [4.917404, 0.045597, 0.010642, -5.54188, -0.05698, 0.002082],
    "OR": [0.65208, 0.241827, -0.01971, 0.25331, 0.144433, 0.053634],
}

_PROBLEMS = {}


def problem(key):
    if key not in _PROBLEMS:
        _PROBLEMS[key] = toolkit.Problem(key)
    return _PROBLEMS[key]


# --------------------------------------------------------------- generic builder
# A convex quadratic 0.5 x'Qx - c'x with badly mixed scales (x2 ~ 100x smaller
# than x0) and the box x0 <= 0.5, whose bound is active at the minimum.
Q = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 20.0], [0.0, 20.0, 1e4]])
C = np.array([3.0, 1.0, 5.0])
LB = np.array([-6.0, -6.0, -6.0])
UB = np.array([0.5, 6.0, 6.0])


def quadratic():
    x = ca.MX.sym("x", 3)
    return ca.Function("q", [x], [0.5 * ca.bilin(ca.DM(Q), x, x) - ca.dot(ca.DM(C), x)])


def quadratic_solution():
    # x0 = 0.5 on its upper bound; the free (x1, x2) solve Q[1:,1:] y = c[1:] - Q[1:,0] * 0.5
    y = np.linalg.solve(Q[1:, 1:], C[1:] - Q[1:, 0] * 0.5)
    x = np.concatenate([[0.5], y])
    assert (Q @ x - C)[0] < 0  # the bound really is active (J decreases outward)
    return x


@pytest.mark.parametrize("hessian", ["exact", "limited-memory"])
def test_quadratic_reaches_the_kkt_point(hessian):
    xs = quadratic_solution()
    r = minimize_bounded(quadratic(), [0.1, 0.2, 0.003], LB, UB, hessian=hessian)
    assert r.success, r.message
    assert r.status == "Solve_Succeeded"
    np.testing.assert_allclose(r.x, xs, rtol=1e-7, atol=1e-9)
    assert r.x[0] <= UB[0]  # bound_relax_factor 0: never outside
    # KKT: grad J + lam_x = 0, lam_x > 0 on the active upper bound, 0 on free variables
    grad = Q @ r.x - C
    np.testing.assert_allclose(grad + r.lam_x, 0.0, atol=1e-6)
    assert r.lam_x[0] > 0 and abs(r.lam_x[0] + grad[0]) < 1e-6
    np.testing.assert_allclose(grad[1:], 0.0, atol=1e-6)
    assert r.fun == pytest.approx(0.5 * xs @ Q @ xs - C @ xs, rel=1e-10)
    assert r.nit > 0 and r.nfev > 0 and r.wall_time > 0


def test_exact_hessian_converges_in_fewer_iterations_on_the_quadratic():
    x0 = [0.1, 0.2, 0.003]
    ex = minimize_bounded(quadratic(), x0, LB, UB, hessian="exact")
    lm = minimize_bounded(quadratic(), x0, LB, UB, hessian="limited-memory")
    assert ex.nhev > 0 and lm.nhev == 0
    assert ex.nit <= lm.nit


def test_builder_solver_is_reusable():
    f = quadratic()
    solver = build_solver(f)
    xs = quadratic_solution()
    for x0 in ([0.0, 0.0, 0.0], [-3.0, 4.0, 1.0]):
        r = minimize_bounded(f, x0, LB, UB, solver=solver)
        np.testing.assert_allclose(r.x, xs, rtol=1e-7, atol=1e-9)


def test_variable_scale_rule():
    s = variable_scale([0.27, 0.0018, 0.0, -5.5], [-6] * 4, [6] * 4)
    np.testing.assert_allclose(s, [0.27, 0.012, 0.012, 5.5])
    np.testing.assert_allclose(variable_scale([0.0], [-np.inf], [np.inf]), [1e-3])


def test_start_outside_the_box_is_clipped():
    r = minimize_bounded(quadratic(), [9.0, 0.0, 0.0], LB, UB)
    np.testing.assert_allclose(r.x, quadratic_solution(), rtol=1e-7, atol=1e-9)


def test_bad_hessian_option_is_refused():
    with pytest.raises(ValueError, match="hessian"):
        polish(problem("WB"), PAPER_GAINS["WB"], hessian="newton")


# --------------------------------------------------------------- fake problems
class _Loop:
    def __init__(self, fun):
        self.fun = fun

    def cost_function(self, name="cost"):
        return self.fun(name)


class FakeProblem:
    """The attributes polish uses, around J = sum((g - 1)^2 * w1) + w2 * 0 on [-6, 6]^2."""

    n_gains = 2
    setpoints = np.ones(1)
    weights = np.array([1.0, 1.0])

    def __init__(self, cost_offset=lambda g: 0.0, fun=None):
        self.cost_offset = cost_offset
        self.loop = _Loop(fun or self._graph)

    @property
    def bounds(self):
        return np.full(2, -6.0), np.full(2, 6.0)

    @staticmethod
    def _graph(name):
        g, r, w = ca.MX.sym("g", 2), ca.MX.sym("r", 1), ca.MX.sym("w", 2)
        J = w[0] * ca.sumsqr(g - r)
        return ca.Function(name, [g, r, w], [J, J, ca.MX(0)])

    def cost(self, g):
        g = np.asarray(g, float)
        return float(np.sum((g - 1.0) ** 2)) + self.cost_offset(g)


def test_fake_problem_is_polished_to_its_minimum():
    r = polish(FakeProblem(), [3.0, -2.0])
    assert r.success and r.status == "Solve_Succeeded", r.message
    np.testing.assert_allclose(r.x, [1.0, 1.0], atol=1e-8)
    assert r.fun0 == 13.0 and r.fun < 1e-12


def test_never_worse_when_the_compiled_cost_disagrees():
    # problem.cost (the judge) penalizes anything but the start: Ipopt's point must be refused
    x0 = np.array([3.0, -2.0])
    p = FakeProblem(cost_offset=lambda g: 0.0 if np.array_equal(g, x0) else 100.0)
    r = polish(p, x0)
    assert not r.success
    np.testing.assert_array_equal(r.x, x0)
    assert r.fun == r.fun0 == 13.0
    assert "returning x0" in r.message


def test_casadi_errors_are_reported_not_raised():
    def broken(name):
        raise RuntimeError("graph exploded")

    r = polish(FakeProblem(fun=broken), [3.0, -2.0])
    assert not r.success and r.status == "exception"
    assert "graph exploded" in r.message
    np.testing.assert_array_equal(r.x, [3.0, -2.0])
    assert r.fun == r.fun0 == 13.0


def test_ipopt_errors_in_the_builder_are_reported():
    # a function with a non-column input: refused by build_solver, reported by minimize_bounded
    x = ca.MX.sym("x", 2, 2)
    f = ca.Function("f", [x], [ca.sumsqr(x)])
    r = minimize_bounded(f, [1.0, 2.0, 3.0, 4.0], -1.0, 1.0)
    assert r.status == "exception" and not r.success and "column" in r.message
    np.testing.assert_array_equal(r.x, [1.0, 2.0, 3.0, 4.0])


# --------------------------------------------------------------- the paper's plants
def vm_gradient(p, x):
    """dJ/dgains by reverse mode on the VM (compiling the gradient would cost ~10 s per plant)."""
    g = ca.MX.sym("g", p.n_gains)
    J = p.loop.cost_function()(g, ca.DM(p.setpoints), ca.DM(p.weights))[0]
    return np.array(ca.Function("grad", [g], [ca.gradient(J, g)])(x)).ravel()


@pytest.mark.slow
@pytest.mark.parametrize("key", list(PAPER_GAINS))
def test_polish_lowers_j_from_the_paper_gains(key):
    p = problem(key)
    x0 = np.array(PAPER_GAINS[key])
    r = polish(p, x0)
    assert r.fun0 == pytest.approx(p.cost(x0), rel=0, abs=0)
    assert r.success, r.message
    assert r.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert r.fun < r.fun0
    assert r.fun == p.cost(r.x)  # the compiled cost, as the EAs see it
    lb, ub = p.bounds
    assert np.all((r.x >= lb) & (r.x <= ub))
    # KKT (first order, box): the gradient, in units of the variable and cost
    # scales, vanishes on free variables and points into the box on active ones
    grad = vm_gradient(p, r.x) * variable_scale(r.x, lb, ub) / r.fun
    active_up, active_lo = r.x == ub, r.x == lb
    free = ~(active_up | active_lo)
    assert np.max(np.abs(grad[free])) < 1e-6, grad
    assert np.all(grad[active_up] < 0) and np.all(grad[active_lo] > 0)
    assert r.nit > 0 and r.nfev > 0 and r.wall_time > 0


def test_polishing_a_polished_point_is_never_worse():
    p = problem("WB")
    first = polish(p, PAPER_GAINS["WB"])
    again = polish(p, first.x)
    assert again.fun0 == first.fun
    assert again.fun <= again.fun0
    np.testing.assert_allclose(again.x, first.x, rtol=1e-5, atol=1e-7)


def test_limited_memory_reaches_the_same_point():
    p = problem("WB")
    ex = polish(p, PAPER_GAINS["WB"], hessian="exact")
    lm = polish(p, PAPER_GAINS["WB"], hessian="limited-memory")
    assert lm.hessian == "limited-memory" and lm.nhev == 0
    assert lm.fun == pytest.approx(ex.fun, rel=1e-9)


@pytest.mark.parametrize("key, x0", [("OR", [6.0] * 6), ("VL", [-6.0] * 6)])
def test_unstable_start_returns_cleanly(key, x0):
    p = problem(key)
    assert math.isinf(p.cost(x0))
    r = polish(p, x0)
    assert r.status == "unstable start" and not r.success and r.nit == 0
    assert math.isinf(r.fun) and math.isinf(r.fun0)
    np.testing.assert_array_equal(r.x, x0)
    assert "not finite" in r.message


def test_non_finite_start_returns_cleanly():
    r = polish(problem("WB"), [np.nan, 0, 0, 0, 0, 0])
    assert r.status == "invalid start" and not r.success and "non-finite" in r.message
    r = polish(problem("WB"), [0.1, 0.2])
    assert r.status == "invalid start" and "expected 6 gains" in r.message


@pytest.mark.slow
def test_polish_many_serial_and_on_processes():
    p = problem("WB")
    starts = np.array([PAPER_GAINS["WB"], np.array(PAPER_GAINS["WB"]) * 1.1])
    serial = polish_many(p, starts)
    assert [r.fun <= r.fun0 for r in serial] == [True, True]
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as ex:
        par = polish_many(p, starts, executor=ex, chunks=2)
    for a, b in zip(serial, par):
        assert b.fun == pytest.approx(a.fun, rel=1e-12)
        np.testing.assert_allclose(b.x, a.x, rtol=1e-8, atol=1e-10)


@pytest.mark.slow
def test_astronomical_but_finite_start_is_restarted_rescaled():
    # [6]*6 destabilizes Wood-Berry; J stays finite (~7e144) over the horizon.
    # One pass on J / J0 "converges" at J ~ 1e131; the rescaled restarts go on.
    p = problem("WB")
    r = polish(p, [6.0] * 6)
    assert 1e100 < r.fun0 < math.inf
    assert r.restarts >= 1 and "restart" in r.message
    assert r.fun <= r.fun0 and r.fun < 1e3


#: Stable gains on the 3 x 3 OLMR plant (J = 31878; a guarded GA's best before issue 15 corrected
#: the plant): Ipopt on the plain cost walks from here to a slowly unstable point, J = 20574.
OLMR_STABLE = [-0.878693, 0.000117, 3.384623, -0.773806, -0.018389, -0.059701, 2.245666, 1.308257, -0.750782]


@pytest.mark.slow
def test_require_stable_keeps_the_polish_stable():
    from toolkit.stability import is_stable
    p = toolkit.Problem("OLMR", step=0.05)
    J0 = p.cost(OLMR_STABLE)
    assert is_stable(p, OLMR_STABLE)
    plain = polish(p, OLMR_STABLE)
    assert plain.fun < J0 and not is_stable(p, plain.x) and plain.stable is None
    guarded = polish(p, OLMR_STABLE, require_stable=True)
    assert guarded.stable is True and is_stable(p, guarded.x)
    assert plain.fun < guarded.fun < J0
    assert guarded.fun == pytest.approx(p.cost(guarded.x), rel=1e-12)
    # the kept point lies on the segment from the start towards Ipopt's unstable end
    d, e = np.subtract(guarded.x, OLMR_STABLE), np.subtract(plain.x, OLMR_STABLE)
    t = float(d @ e / (e @ e))
    assert 0 < t < 1 and np.allclose(d, t * e, atol=1e-9)
    assert "unstable" in guarded.message


@pytest.mark.slow
def test_require_stable_from_an_unstable_start_says_so():
    p = toolkit.Problem("VL")
    unstable = [-1.35749, -0.17572, -0.707481, 1.599109, -0.071907, 0.794382]
    res = polish(p, unstable, require_stable=True, max_iter=5)
    assert res.stable is False and "start is closed-loop unstable" in res.message


# --------------------------------------------------------------- Ipopt options and linear solver
def test_polish_records_the_linear_solver_it_used():
    from toolkit.optimize.ipopt_options import check_linear_solver, ipopt_info
    p = problem("WB")
    default = polish(p, PAPER_GAINS["WB"])
    assert (default.ipopt_version, default.linear_solver) == (ipopt_info()["version"],
                                                               ipopt_info()["linear_solver"])
    try:
        check_linear_solver("spral")
    except ValueError:
        pytest.skip("this Ipopt has no SPRAL")
    other = polish(p, PAPER_GAINS["WB"], linear_solver="spral", acceptable_tol=1e-9)
    assert other.linear_solver.lower().startswith("spral") and other.success, other.message
    assert other.fun == pytest.approx(default.fun, rel=1e-9)


@pytest.mark.parametrize("kw, needle", [
    (dict(linear_solver="nope"), "linear_solver: 'nope' is not a valid setting"),
    (dict(linear_solver="custom"), "'custom' is not available"),
    (dict(acceptable_toll=1e-6), "unknown Ipopt option 'acceptable_toll'"),
    (dict(max_iter=-1), "max_iter"),
    (dict(hessian_approximation="exact"), "with hessian="),
])
def test_polish_refuses_bad_ipopt_options_in_one_line(kw, needle):
    from toolkit.optimize.ipopt_polish import check_polish_options
    for call in (lambda: polish(problem("WB"), PAPER_GAINS["WB"], **kw), lambda: check_polish_options(kw)):
        with pytest.raises(ValueError) as e:
            call()
        assert needle in str(e.value) and len(str(e.value).splitlines()) == 1


@pytest.mark.slow
def test_ipopt_options_reach_ipopt():
    p = problem("WB")
    r = polish(p, PAPER_GAINS["WB"], max_iter=2)
    assert r.status == "Maximum_Iterations_Exceeded" and r.nit == 2
    # acceptable_* stop the exact-Hessian polish earlier than tol = 1e-10 does
    loose = polish(p, PAPER_GAINS["WB"], acceptable_tol=1e-2, acceptable_iter=1)
    assert loose.status == "Solved_To_Acceptable_Level"


# --------------------------------------------------------------- a set of models: the epigraph and the mean
from toolkit.optimize.ipopt_polish import ACTIVE_TOL, minimize_epigraph  # noqa: E402


def three_bowls():
    """F(x) = (|x - a|^2, |x - b|^2, |x - c|^2): the max is least at the midpoint of a and b, (0, 0),
    where both are 1 and the third, 0.05^2 + 0.1^2, is inactive."""
    x = ca.MX.sym("x", 2)
    pts = [(1.0, 0.0), (-1.0, 0.0), (0.05, 0.1)]
    return ca.Function("bowls", [x], [ca.vertcat(*[ca.sumsqr(x - ca.DM(p)) for p in pts])])


@pytest.mark.parametrize("hessian", ["exact", "limited-memory"])
def test_epigraph_reaches_the_minimax_point(hessian):
    r = minimize_epigraph(three_bowls(), [0.7, -0.4], [-2.0, -2.0], [2.0, 2.0], hessian=hessian)
    assert r.success, r.message
    np.testing.assert_allclose(r.x, [0.0, 0.0], atol=1e-6)
    assert r.fun == pytest.approx(1.0, rel=1e-9) and r.t == pytest.approx(1.0, rel=1e-8)
    np.testing.assert_allclose(r.model_fun, [1.0, 1.0, 0.0125], rtol=1e-6, atol=1e-6)
    # KKT of the epigraph: the multipliers are a convex combination of the active models' gradients
    np.testing.assert_allclose(r.multipliers, [0.5, 0.5, 0.0], atol=1e-6)
    assert r.multipliers.sum() == pytest.approx(1.0, abs=1e-8)


def test_epigraph_with_an_active_bound():
    # x0 <= -0.5 moves the minimax point to the bound; there the first bowl alone is the max
    r = minimize_epigraph(three_bowls(), [-1.0, 0.5], [-2.0, -2.0], [-0.5, 2.0])
    assert r.success, r.message
    np.testing.assert_allclose(r.x, [-0.5, 0.0], atol=1e-7)
    assert r.x[0] == -0.5                                   # snapped onto the bound
    assert r.fun == pytest.approx(2.25, rel=1e-9)
    np.testing.assert_allclose(r.multipliers, [1.0, 0.0, 0.0], atol=1e-6)
    assert r.lam_x[0] > 0                                   # the upper bound pushes back


def test_epigraph_refuses_a_scalar_or_matrix_function():
    x = ca.MX.sym("x", 2)
    bad = ca.Function("m", [x], [ca.repmat(x, 1, 2)])
    r = minimize_epigraph(bad, [0.1, 0.2], -1.0, 1.0)
    assert r.status == "exception" and not r.success and "dense column" in r.message
    np.testing.assert_array_equal(r.x, [0.1, 0.2])


@pytest.fixture(scope="module")
def wb_models():
    """WB and two perturbed models, and the polished nominal optimum (the start of a robust polish)."""
    from toolkit.plants.model_set import perturbed
    wb = toolkit.load_plant("WB")
    models = [perturbed(wb, {(0, 0, "gain"): 1.2, (1, 0, "delay"): 1.2, (0, 1, "gain"): 0.8}),
              perturbed(wb, {(1, 1, "gain"): 0.8, (0, 1, "delay"): 0.8, (1, 0, "gain"): 1.2})]
    ms = toolkit.ModelSet.from_plants(wb, models)
    x_nom = polish(problem("WB"), PAPER_GAINS["WB"]).x
    return ms, x_nom


def model_gradients_vm(rp, x):
    """Every model's dJ/dgains by reverse mode on the VM, independently of the polish's graph."""
    g = ca.MX.sym("g", rp.n_gains)
    rows = [ca.gradient(loop.cost_function()(g, ca.DM(rp.setpoints), ca.DM(rp.weights))[0], g)
            for loop in rp.loops]
    return np.array(ca.Function("grads", [g], [ca.horzcat(*rows).T])(x))


@pytest.mark.slow
def test_robust_polish_worst_case_is_the_epigraph_kkt_point(wb_models):
    from toolkit.stability import is_stable
    ms, x_nom = wb_models
    rp = toolkit.RobustProblem(ms)
    J0 = rp.model_costs(x_nom)
    r = polish(rp, x_nom, require_stable=True)
    assert r.success, r.message
    assert r.fun0 == J0.max() and r.fun < r.fun0 and r.fun == rp.cost(r.x)
    assert r.aggregate == "max" and r.stable is True and is_stable(rp, r.x)
    np.testing.assert_array_equal(r.model_fun, rp.model_costs(r.x))
    assert r.worst_model == int(np.argmax(r.model_fun)) and r.worst_fun == r.fun
    # the active models tie at the max, the others are below it
    assert len(r.active) >= 2 and r.worst_model in r.active
    top = r.model_fun.max()
    assert all((r.model_fun[k] >= (1 - ACTIVE_TOL) * top) == (k in r.active) for k in range(rp.K))
    # multipliers: a convex combination of the active models' gradients vanishes on free gains
    lam = r.multipliers
    assert lam.shape == (rp.K,) and np.all(lam > -1e-9) and lam.sum() == pytest.approx(1.0, abs=1e-6)
    assert set(np.flatnonzero(lam > 1e-4)) <= set(r.active)
    lb, ub = rp.bounds
    grad = lam @ model_gradients_vm(rp, r.x) * variable_scale(r.x, lb, ub) / r.fun
    free = (r.x > lb) & (r.x < ub)
    assert np.max(np.abs(grad[free])) < 1e-5, grad
    # the nominal optimum is not the robust one: its worst model costs more, its nominal J less
    assert r.model_fun[0] > J0[0]


@pytest.mark.slow
def test_robust_polish_mean(wb_models):
    ms, x_nom = wb_models
    rp = toolkit.RobustProblem(ms, aggregate="mean")
    r = polish(rp, x_nom, require_stable=True)
    assert r.success, r.message
    assert r.aggregate == "mean" and r.active is None and r.multipliers is None
    assert r.fun0 == pytest.approx(rp.model_costs(x_nom).mean(), rel=1e-15)
    assert r.fun < r.fun0 and r.fun == rp.cost(r.x) and r.stable is True
    lb, ub = rp.bounds
    grad = model_gradients_vm(rp, r.x).mean(axis=0) * variable_scale(r.x, lb, ub) / r.fun
    free = (r.x > lb) & (r.x < ub)
    assert np.max(np.abs(grad[free])) < 1e-6, grad


@pytest.mark.slow
def test_robust_polish_of_bad_starts(wb_models):
    ms, _ = wb_models
    rp = toolkit.RobustProblem(ms)
    r = polish(rp, [0.1, 0.2])
    assert r.status == "invalid start" and r.model_fun is None and r.aggregate == "max"
    r = polish(rp, [6.0, 6.0, 6.0, 6.0, 6.0, 6.0], max_iter=1)
    assert r.model_fun.shape == (3,) and r.worst_model == int(np.argmax(r.model_fun))
