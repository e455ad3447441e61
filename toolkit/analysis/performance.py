"""What a control engineer reads off a tuned loop besides J: the part of J no controller
changes, time-domain metrics per loop, responses to one set-point at a time and to load
disturbances, and the closed loop's frequency response.

* :func:`cost_parts`: the cost integrates ``u^2``, not ``(u - u_ss)^2``; with integral action
  every stable loop ends at ``u_ss = G(0)^-1 r``, so ``J`` contains ``w2 T |G(0)^-1 r|^2``, which
  no controller changes. It gives that constant, ``J`` minus it, and ``dJ/dT`` (the integrand
  at the horizon).
* :func:`step_metrics`: overshoot, 2 % settling time, IAE, peak ``|u|`` and total variation of
  ``u`` per loop of a simulated response.
* :func:`disturbance_plant`, :func:`load_problem` and :func:`load_response`: a load disturbance as an extra input of
  the plant, driven by an extra proportional loop of gain one on a zero output, so that the
  same sampled closed loop (:class:`toolkit.Problem`) simulates it exactly.
* :func:`frequency_response`: ``det(I + G C)``, ``sigma_max(S)`` and ``sigma_max(T)`` on a
  frequency grid, and their peaks.

Imports only upstream stages (plants, loop).
"""

from __future__ import annotations

import math

import numpy as np

from ..loop.problem import Problem
from ..stability import controller_response, frequency_grid, plant_response
from ..plants.model import Element, Plant

__all__ = ["SETTLE_BAND", "cost_parts", "step_metrics", "disturbance_plant", "input_disturbance",
           "load_problem", "load_response", "frequency_response"]

#: The settling band: a loop has settled once its error stays within this fraction of the step.
SETTLE_BAND = 0.02


def cost_parts(problem: Problem, gains, sim=None) -> dict:
    """J split into the part no controller changes and the rest, and J's sensitivity to ``T``.

    The cost integrates ``u^2``, not ``(u - u_ss)^2``: every stable loop with integral action
    ends at ``u_ss = G(0)^-1 r``, so ``J`` holds ``w2 T |u_ss|^2`` whatever the controller.

    Parameters
    ----------
    problem : Problem
        The cost (plant, pairing, horizon ``T`` in the plant's time unit, weights, set-points).
    gains : sequence of float
        ``3 n`` PID gains ``(Kp, Ki, Kd)`` per loop (``Ki`` per time unit, ``Kd`` in time units).
    sim : Simulation, optional
        ``problem.simulate(gains)``, if already computed (default: simulated here).

    Returns
    -------
    dict
        ``J`` (the cost, in its own units); ``u_ss`` (``G(0)^-1 r`` of the paired plant, one entry
        per loop, in the inputs' units); ``J_ss = w2 T |u_ss|^2`` (the steady-state control effort
        over the horizon); ``J_ctrl = J - J_ss``; ``ss_share`` (``J_ss / J``, a fraction; None
        unless ``J`` is finite and positive); ``dJ_dT`` (the integrand ``w1 T |e(T)|^2 + w2
        |u(T)|^2`` at the horizon: how much J grows per unit of horizon, cost per time unit);
        ``dJss_dT = w2 |u_ss|^2``; ``dJctrl_dT`` (their difference) and ``elasticity`` (``T/J
        dJ/dT``: the relative change of J per relative change of ``T``, dimensionless; None
        unless ``J`` is finite and positive).

    Raises
    ------
    numpy.linalg.LinAlgError
        When the paired plant's steady-state gain ``G(0)`` is singular (no steady state
        ``u_ss`` reaches every set-point).

    Examples
    --------
    >>> import toolkit
    >>> from toolkit.plants import paper
    >>> p = toolkit.Problem("WB", backend="vm")
    >>> c = toolkit.cost_parts(p, paper.gains("WB", "ca"))
    >>> round(c["J"], 5), round(c["J_ss"], 5), round(100 * c["ss_share"], 1)
    (14.64624, 0.25334, 1.7)
    """
    sim = problem.simulate(gains) if sim is None else sim
    K = problem.loop.plant.dcgain()
    u_ss = np.linalg.solve(K, problem.setpoints)
    w1, w2 = (float(w) for w in problem.weights)
    T = float(problem.horizon)
    J = float(sim.J)
    J_ss = w2 * T * float(u_ss @ u_ss)
    e_T, u_T = np.asarray(sim.e)[:, -1], np.asarray(sim.u)[:, -1]
    dJ = w1 * T * float(e_T @ e_T) + w2 * float(u_T @ u_T)
    dss = w2 * float(u_ss @ u_ss)
    return {"J": J, "u_ss": u_ss.tolist(), "J_ss": J_ss, "J_ctrl": J - J_ss,
            "ss_share": J_ss / J if math.isfinite(J) and J > 0 else None,
            "dJ_dT": dJ, "dJss_dT": dss, "dJctrl_dT": dJ - dss,
            "elasticity": T * dJ / J if math.isfinite(J) and J > 0 else None}


def _last_outside(t, dev, band) -> float | None:
    """The time after which ``|dev|`` stays within ``band`` (0 if always; None if it has not by the end)."""
    out = np.nonzero(np.abs(dev) > band)[0]
    if out.size == 0:
        return 0.0
    k = int(out[-1])
    return None if k + 1 >= t.size else float(t[k + 1])


def step_metrics(t, y, u, r, band: float = SETTLE_BAND) -> list[dict]:
    """Time-domain metrics of each loop of a simulated response.

    Parameters
    ----------
    t : array, shape (N+1,)
        Sample times (plant time unit), increasing.
    y : array, shape (n, N+1)
        Process variables, one row per loop (output units).
    u : array, shape (n, N+1)
        Manipulated variables, one row per loop (input units).
    r : sequence of float
        The ``n`` set-points (steps at ``t = 0``, output units); a loop with ``r_i = 0`` is
        disturbed only (by the other loops or a load).
    band : float
        Settling band, a fraction of the step ``|r_i|`` (of the peak deviation for a loop whose
        set-point is zero); default :data:`SETTLE_BAND` (2 %).

    Returns
    -------
    list of dict
        Per loop: ``overshoot_pct`` (peak of ``y_i`` beyond ``r_i``, percent of ``|r_i|``; None for
        ``r_i = 0``), ``peak_dev`` (largest ``|y_i - r_i|`` after ``y_i`` first reaches ``r_i``, or
        over the whole response for ``r_i = 0``; output units), ``settling_time`` (from which
        ``|y_i - r_i|`` stays within the band, plant time unit; None if not within the horizon),
        ``iae`` (``int |r_i - y_i| dt``, output units times time unit), ``peak_u`` (``max |u_i|``)
        and ``tv_u`` (total variation ``sum |u_i[k+1] - u_i[k]|``, the controller's movement;
        input units).

    Raises
    ------
    ValueError
        When ``y`` or ``u`` is not ``(len(r), len(t))``.

    Examples
    --------
    A first-order response of time constant 4 settles within 2 % at ``4 ln 50 = 15.65``:

    >>> import numpy as np
    >>> import toolkit
    >>> t = np.linspace(0.0, 50.0, 5001)
    >>> y, u = 1 - np.exp(-t / 4), np.exp(-t / 4)
    >>> m, = toolkit.step_metrics(t, y[None], u[None], [1.0])
    >>> m["overshoot_pct"], round(m["settling_time"], 2), round(m["iae"], 3), m["peak_u"]
    (0.0, 15.65, 4.0, 1.0)
    """
    t = np.asarray(t, dtype=float)
    y, u = np.atleast_2d(np.asarray(y, dtype=float)), np.atleast_2d(np.asarray(u, dtype=float))
    shape = (np.size(r), t.size)
    if y.shape != shape or u.shape != shape:
        raise ValueError(f"y and u must be {shape} (loops, samples), got {y.shape} and {u.shape}")
    out = []
    for i, ri in enumerate(np.asarray(r, dtype=float)):
        e = ri - y[i]
        iae = float(np.trapezoid(np.abs(e), t))
        if ri != 0:
            s = math.copysign(1.0, ri)
            reached = np.nonzero(s * (y[i] - ri) >= 0)[0]
            over = max(0.0, float(np.max(s * (y[i] - ri)))) / abs(ri)
            peak = float(np.max(np.abs(e[reached[0]:]))) if reached.size else float(np.max(np.abs(e)))
            settle = _last_outside(t, e, band * abs(ri))
            ov = float(100.0 * over)
        else:
            peak = float(np.max(np.abs(e)))
            settle = _last_outside(t, e, band * peak) if peak > 0 else 0.0
            ov = None
        out.append({"overshoot_pct": ov, "peak_dev": peak, "settling_time": settle, "iae": iae,
                    "peak_u": float(np.max(np.abs(u[i]))), "tv_u": float(np.sum(np.abs(np.diff(u[i]))))})
    return out


def input_disturbance(plant: Plant, j: int) -> list[Element]:
    """The path of a load at plant input ``j`` to every output: column ``j`` of ``plant``.

    Parameters
    ----------
    plant : Plant
        The plant (its inputs' units are the load's).
    j : int
        The input the load enters at, from 0.

    Returns
    -------
    list of Element
        ``G_ij(s)`` for every output ``i``: the disturbance path of :func:`disturbance_plant` and
        :func:`load_problem`.

    Raises
    ------
    IndexError
        When ``j`` is not an input of ``plant`` (``0 <= j < n_inputs``).

    Examples
    --------
    >>> import toolkit
    >>> wb = toolkit.load_plant("WB")
    >>> [e.dcgain for e in toolkit.input_disturbance(wb, 0)]
    [12.8, 6.6]
    """
    if not 0 <= j < plant.shape[1]:
        raise IndexError(f"plant {plant.name!r} has inputs 0..{plant.shape[1] - 1}, not {j}")
    return [plant[i, j] for i in range(plant.shape[0])]


def disturbance_plant(plant: Plant, path) -> Plant:
    """``plant`` with one more input, the disturbance, and one more output, always zero.

    Parameters
    ----------
    plant : Plant
        An n x n plant (loop ``i`` pairs output ``i`` with input ``i``).
    path : sequence of Element
        The disturbance's transfer function to each of the ``n`` outputs.

    Returns
    -------
    Plant
        ``(n+1) x (n+1)``: column ``n`` is ``path`` (zero on the extra output), row ``n`` is zero.
        Closed with the extra loop's gains ``(1, 0, 0)`` and set-point ``d``, the extra input is
        the step ``d`` (its error is ``d`` throughout), so the first ``n`` loops see a load step.

    Raises
    ------
    ValueError
        When ``path`` has not one element per output of ``plant``.

    Examples
    --------
    >>> import toolkit
    >>> wb = toolkit.load_plant("WB")
    >>> toolkit.disturbance_plant(wb, toolkit.input_disturbance(wb, 1)).shape
    (3, 3)
    """
    n = plant.shape[0]
    if len(path) != n:
        raise ValueError(f"a disturbance path needs {n} elements (one per output), got {len(path)}")
    zero = Element(0.0)
    rows = [tuple(plant.elements[i]) + (path[i],) for i in range(n)]
    rows.append(tuple(zero for _ in range(n + 1)))
    return Plant(tuple(rows), name=plant.name + " (load)", horizon=plant.horizon, time_unit=plant.time_unit,
                 inputs=tuple(plant.inputs) + ("d",), outputs=tuple(plant.outputs) + ("-",))


def load_problem(plant: Plant, path, step: float, horizon: float | None = None, size: float = 1.0) -> Problem:
    """The :class:`toolkit.Problem` of a load step of ``size`` through ``path``, set-points at zero
    (:func:`disturbance_plant`; CasADi VM). Simulate it with :func:`load_response`.

    Parameters
    ----------
    plant : Plant
        n x n, diagonal pairing.
    path : sequence of Element
        The disturbance's path to each output (:func:`input_disturbance` for a load at an input).
    step : float
        Sample step (plant time unit).
    horizon : float, optional
        Horizon ``T`` of the cost integral (plant time unit); default the plant's.
    size : float
        The step of the disturbance (the disturbed input's units).

    Returns
    -------
    Problem
        Of the ``(n+1) x (n+1)`` :func:`disturbance_plant`, set-points ``(0, ..., 0, size)``.

    Raises
    ------
    ValueError
        As :func:`disturbance_plant`, or when ``step`` or ``horizon`` is not positive.

    Examples
    --------
    A load of 0.5 at the second input of WB (:func:`load_response` simulates it):

    >>> import toolkit
    >>> plant = toolkit.load_plant("WB")
    >>> toolkit.load_problem(plant, toolkit.input_disturbance(plant, 1), 0.05, size=0.5).setpoints.tolist()
    [0.0, 0.0, 0.5]
    """
    n = plant.shape[0]
    return Problem(disturbance_plant(plant, path), step=step, horizon=horizon,
                   setpoints=[0.0] * n + [float(size)], backend="vm")


def load_response(problem: Problem, gains):
    """The response of a :func:`load_problem` to the load step, for the ``3 n`` PID gains ``gains``.

    Parameters
    ----------
    problem : Problem
        From :func:`load_problem`.
    gains : sequence of float
        ``3 n`` PID gains ``(Kp, Ki, Kd)`` of the plant's loops (the extra loop's ``(1, 0, 0)``
        is appended here).

    Returns
    -------
    Simulation
        Of the first ``n`` loops only (``t`` in the plant's time unit, ``y``, ``u``, ``e``, ``r``
        zero; ``J`` of those loops, ``inf`` if it is not finite).

    Raises
    ------
    ValueError
        When ``gains`` has not ``3 n`` entries (from :meth:`toolkit.Problem.simulate`).

    Examples
    --------
    The paper's CA gains on WB, a unit load at input 1; :func:`step_metrics` reads the response:

    >>> import toolkit
    >>> from toolkit.plants import paper
    >>> wb = toolkit.load_plant("WB")
    >>> prob = toolkit.load_problem(wb, toolkit.input_disturbance(wb, 0), step=0.05)
    >>> sim = toolkit.load_response(prob, paper.gains("WB", "ca"))
    >>> sim.y.shape[0], sim.J > 0
    (2, True)
    """
    from ..loop.problem import Simulation
    n = problem.n - 1
    sim = problem.simulate(list(np.asarray(gains, dtype=float)) + [1.0, 0.0, 0.0])
    k = slice(0, n)
    w1, w2 = problem.weights
    J = float(w1 * sim.itse[k].sum() + w2 * sim.isco[k].sum())
    return Simulation(t=sim.t, y=sim.y[k], u=sim.u[k], e=sim.e[k], r=sim.r[k], itse=sim.itse[k], isco=sim.isco[k],
                      J=J if math.isfinite(J) else math.inf)


def frequency_response(plant: Plant, gains, w=None, derivative_filter: float = 0.0) -> dict:
    """``det(I + G C)``, ``sigma_max(S)`` and ``sigma_max(T)`` of the closed loop over frequency.

    Parameters
    ----------
    plant : Plant
        n x n, diagonal pairing.
    gains : sequence of float
        ``3 n`` PID gains ``(Kp, Ki, Kd)`` per loop (``Ki`` per time unit, ``Kd`` in time units).
    w : array, optional
        Angular frequencies (rad per plant time unit), positive; default 400 log-spaced points
        over the plant's :func:`toolkit.stability.frequency_grid` range.
    derivative_filter : float
        Derivative filter time constant (plant time unit; 0: ideal derivative).

    Returns
    -------
    dict
        ``w`` (rad per time unit); ``det_re``, ``det_im`` (``det(I + G(jw) C(jw))``); ``sigma_S``,
        ``sigma_T`` (largest singular values of ``S = (I + GC)^-1`` and ``T = GC (I + GC)^-1``,
        absolute); ``Ms``, ``w_Ms``, ``Mt``, ``w_Mt`` (their peaks, absolute, and where, rad per
        time unit; in dB as ``Ms_db``, ``Mt_db``) and ``min_det`` (the closest approach of
        ``det(I + GC)`` to the origin: the MIMO Nyquist plot's distance to the critical point).
        The lists have one entry per frequency of ``w``.

    Raises
    ------
    ValueError
        When ``gains`` has not ``3 n`` entries or ``w`` is empty.

    Examples
    --------
    The paper's CA gains on WB (the report's frequency table prints 14.43 dB at 3.146 rad/min):

    >>> import toolkit
    >>> from toolkit.plants import paper
    >>> f = toolkit.frequency_response(toolkit.load_plant("WB"), paper.gains("WB", "ca"))
    >>> round(f["Ms_db"], 2), round(f["w_Ms"], 3), round(f["Mt_db"], 2), round(f["min_det"], 3)
    (14.43, 3.146, 13.36, 0.187)
    """
    n = plant.shape[0]
    if np.size(gains) != 3 * n:
        raise ValueError(f"{plant.name!r} has {n} loops: 3 n = {3 * n} gains, got {np.size(gains)}")
    if w is None:
        g = frequency_grid(plant)
        w = np.geomspace(g[0] * 10, g[-1], 400)
    w = np.asarray(w, dtype=float)
    if w.size == 0:
        raise ValueError("no frequency given (w is empty)")
    s = 1j * w
    G = plant_response(plant, s)
    c = controller_response(gains, s, derivative_filter)
    L = G * c[:, None, :]
    eye = np.eye(n)
    with np.errstate(all="ignore"):
        S = np.linalg.inv(eye + L)
        T = L @ S
        det = np.linalg.det(eye + L)
        sS = np.linalg.svd(S, compute_uv=False)[:, 0]
        sT = np.linalg.svd(T, compute_uv=False)[:, 0]
    kS, kT = int(np.nanargmax(sS)), int(np.nanargmax(sT))
    return {"w": w.tolist(), "det_re": det.real.tolist(), "det_im": det.imag.tolist(),
            "sigma_S": sS.tolist(), "sigma_T": sT.tolist(),
            "Ms": float(sS[kS]), "w_Ms": float(w[kS]), "Ms_db": 20 * math.log10(float(sS[kS])),
            "Mt": float(sT[kT]), "w_Mt": float(w[kT]), "Mt_db": 20 * math.log10(float(sT[kT])),
            "min_det": float(np.nanmin(np.abs(det)))}
