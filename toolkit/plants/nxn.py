"""Larger benchmark plants (3x3 and 4x4 distillation columns) and the study-horizon rule.

Importing this module registers ``OLMR``, ``TY`` and ``A1`` in the catalogue.
The values are those commonly reproduced from Luyben (1986), Table I, the common
source of these benchmarks. They were first written from memory (no copy of the
papers was at hand) and then checked element by element against the public
copies that could be found (see the comment by each matrix):

* OLMR: checked against two public transcriptions (gains, lags and lead all
  agree except one gain and one lag; delays of rows 1-2 and of ``(3, 3)``
  agree; those of ``(3, 1)`` and ``(3, 2)`` differ), and then against Luyben's
  own BLT and ZN tuning of the plant, which settles the disagreements: the
  matrix is *verified by fingerprint* (:mod:`toolkit.plants.published`).
* TY and A1: **no public copy was found**; their values remain unverified
  (from memory of the literature only), and every result of theirs carries
  that label (:func:`toolkit.plants.registry.verification`).

Times are in minutes. Element ``(i, j)``
(input ``j`` to output ``i``) is
``gain * prod(lead*s + 1) / prod(lag*s + 1) * exp(-delay*s)``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .registry import register
from .model import Element, Plant

__all__ = ["study_horizon", "settling_time", "HORIZON_MULTIPLE"]

#: The study horizon is this multiple of the slowest diagonal settling time. The paper's own
#: horizons are 1.5 (WB), 2.75 (VL), 2.1 (WW) and 5.5 (OR) times that settling time
#: (``settling_time`` of its diagonal elements); 2.5 is about their median.
HORIZON_MULTIPLE = 2.5

_LUYBEN = ("Luyben, 'Simple method for tuning SISO controllers in multivariable systems', "
           "Ind. Eng. Chem. Process Des. Dev. 25 (1986) 654-660, Table I")


def settling_time(element: Element, band: float = 0.02) -> float:
    """Open-loop settling time of one element's unit step response.

    Parameters
    ----------
    element : Element
        A stable element.
    band : float
        Relative band: the response stays within ``band * |G(0)|`` of its final
        value ``G(0)`` after the returned time (default 2 %, i.e. 98 % settling).

    Returns
    -------
    float
        Delay plus the last time the delay-free step response is outside the
        band; 0 for a zero element.
    """
    if element.is_zero:
        return 0.0
    poles = np.roots(element.den) if len(element.den) > 1 else np.array([])
    if poles.size == 0:
        return element.delay
    t_end = 15.0 * float(np.sum(1.0 / np.abs(poles.real)))
    t = np.linspace(0.0, t_end, 20001)
    from scipy import signal  # here, not at import: scipy.signal alone takes about a second to import
    _, y = signal.step((np.multiply(element.gain, element.num), element.den), T=t)
    final = element.dcgain
    outside = np.flatnonzero(np.abs(y - final) > band * abs(final))
    return element.delay + (t[min(outside[-1] + 1, t.size - 1)] if outside.size else 0.0)


def _round_up(x: float) -> float:
    """Round up to two significant figures: 152 -> 160, 654 -> 660 (at most 10 % more)."""
    unit = 10.0 ** (math.floor(math.log10(x)) - 1)
    return unit * math.ceil(x / unit - 1e-9)


def study_horizon(plant: Plant, multiple: float = HORIZON_MULTIPLE) -> float:
    """Study horizon ``T`` of a plant by the catalogue's rule.

    Rule: ``multiple`` (default :data:`HORIZON_MULTIPLE`) times the largest 98 %-settling time of the
    open-loop unit step responses of the diagonal elements ``G_ii`` (delay
    included, computed from the step response), rounded up to two significant
    figures (e.g. 152 -> 160, 654 -> 660, 39.1 -> 40).

    Parameters
    ----------
    plant : Plant
        The plant, with inputs already in loop order (see :meth:`Plant.paired`).
    multiple : float
        Multiple of the slowest diagonal settling time.

    Returns
    -------
    float
        The horizon, in the plant's time unit.
    """
    n = min(plant.shape)
    slowest = max(settling_time(plant[i, i]) for i in range(n))
    if slowest <= 0:
        raise ValueError(f"plant {plant.name!r}: diagonal elements have no dynamics to settle")
    return _round_up(multiple * slowest)


def _matrix(gain, lags, delay, leads=None):
    n, m = len(gain), len(gain[0])
    return tuple(tuple(Element.from_lags(gain[i][j], lags[i][j], leads[i][j] if leads else (),
                                         delay[i][j], where=f"element ({i + 1},{j + 1})")
                       for j in range(m)) for i in range(n))


def _with_horizon(elements, **kw) -> Plant:
    plant = Plant(elements, **kw)
    return Plant(elements, horizon=study_horizon(plant), **kw)


@lru_cache(maxsize=None)
def _olmr() -> Plant:
    # Ogunnaike, B. A., Lemaire, J. P., Morari, M. and Ray, W. H., "Advanced multivariable
    # control of a pilot-plant distillation column", AIChE J. 29 (1983) 632-640; as in Luyben,
    # Ind. Eng. Chem. Process Des. Dev. 25 (1986) 654-660, Table I. Time in min.
    # Ethanol-water pilot column. Inputs: reflux flow, side-stream draw rate, reboiler steam
    # pressure; outputs: overhead and side-stream ethanol mole fractions, tray-19 temperature
    # (variable names: medium confidence, not checked against a source).
    #
    # Checked against two public transcriptions (neither is the paper itself):
    #   [S1] github.com/alchemyst/Skogestad-Python, tf2ss_test.py (commit 229ec0c2): the
    #        delay-free matrix (gains, lags, lead; no delays);
    #   [S2] github.com/dkl5m/control-systems-studies,
    #        CS_classes/dead_time_process_introduction-ufc/final_project/example2/g2.m
    #        (commit 6a078a3c), "Ogunnaike-Ray column (3x3)" reproduced from a paper on
    #        centralized PI design by frequency-response approximation: full matrix.
    # Per element (gain / lag(s) / lead / delay):
    #   (1,1) (1,2) (1,3) (2,1) (2,2): gain, lag and delay agree with S2, gain and lag with S1.
    #   (2,3): lag 7.09 and delay 1.2 agree; gain: S1 -0.012, S2 -0.01.
    #   (3,1): gain -34.68 agrees with S1 and S2; lag 8.15 agrees with S1 (S2: 8.1);
    #          delay: S2 has 7 (S1 has no delays), the values usually quoted are 9.2.
    #   (3,2): gain 46.2 and lag 10.9 agree with S1 and S2; delay: S2 7, usually quoted 9.4.
    #   (3,3): gain 0.87, lead 11.61, lags 3.89 and 18.8 and delay 1.0 agree with S1/S2.
    # Luyben's own tuning of this plant, as quoted in the literature (toolkit.plants.published:
    # BLT F = 2.15, Kc = 1.51, -0.295, 2.63, tauI = 16.4, 18.0, 6.61; ZN Kc = 3.24, -0.63, 5.66,
    # tauI = 7.62, 8.36, 3.08), settles both doubts. `python -m toolkit baseline --method blt`
    # on the three candidate matrices (issue 15):
    #   (2,3) gain -0.01,  delays 9.2, 9.4: F = 2.137, Kc 1.517 -0.296 2.648, tauI 16.30 17.85 6.58
    #   (2,3) gain -0.012, delays 9.2, 9.4: F = 2.150, Kc 1.508 -0.295 2.632, tauI 16.40 17.96 6.62
    #   (2,3) gain -0.012, delays 7, 7:     F = 2.116, Kc 1.532 -0.299 2.675, tauI 16.14 17.68 6.51
    # Only the second gives F = 2.15 and tauI1 = 16.4, so (2,3) is -0.012 (S1; until issue 15
    # this catalogue had S2's -0.01) and the delays are 9.2 and 9.4 (not S2's 7 and 7); ZN
    # depends on the diagonal only and matches all three. tests/plants/test_fingerprints.py
    # keeps the catalogue on Luyben's figures; toolkit/plants/olmr.toml must equal this matrix
    # (tests/plants/test_nxn.py).
    gain = [[0.66, -0.61, -0.0049],
            [1.11, -2.36, -0.012],
            [-34.68, 46.2, 0.87]]
    delay = [[2.6, 3.5, 1.0],
             [6.5, 3.0, 1.2],
             [9.2, 9.4, 1.0]]
    lags = [[[6.7], [8.64], [9.06]],
            [[3.25], [5.0], [7.09]],
            [[8.15], [10.9], [3.89, 18.8]]]
    leads = [[[], [], []],
             [[], [], []],
             [[], [], [11.61]]]
    return _with_horizon(
        _matrix(gain, lags, delay, leads), name="Ogunnaike-Lemaire-Morari-Ray 3x3 column",
        key="OLMR", time_unit="min", aliases=("ogunnaike-lemaire-morari-ray",),
        inputs=("reflux", "side draw", "steam"), outputs=("x_D", "x_S", "T_19"),
        reference="Ogunnaike, Lemaire, Morari and Ray, 'Advanced multivariable control of a "
                  "pilot-plant distillation column', AIChE J. 29 (1983) 632-640; " + _LUYBEN)


@lru_cache(maxsize=None)
def _tyreus() -> Plant:
    # Tyreus stabilizer ("TS") as tabulated in Luyben, "Simple method for tuning SISO
    # controllers in multivariable systems", Ind. Eng. Chem. Process Des. Dev. 25 (1986)
    # 654-660, Table I; original: Tyreus, B. D., "Multivariable control system design for an
    # industrial distillation column", Ind. Eng. Chem. Process Des. Dev. 18 (1979) 177-182.
    # Time in min.
    #
    # UNVERIFIED: no public copy of this matrix was found (searched public GitHub code for
    # "Tyreus", for the distinctive numbers -1.986, 5.984, -9.811 and for expressions such
    # as "-1.986*exp", "5.24*exp(-60", "66.67*s+1", "21.74*s"; searched stored web pages
    # for the paper titles and the matrix). Every gain, lag and delay below is from memory
    # of the literature only and must be checked against Luyben (1986) Table I before the
    # TY results are cited. Known doubts: the signs of some elements of rows 2 and 3 differ
    # between reproductions (negating a whole row changes loop signs, not the RGA or NI),
    # and with these values the RGA pairs y2-u3 and y3-u2 (lambda_22 = 0.10), so inputs 2
    # and 3 may be swapped relative to the original table.
    gain = [[-1.986, 5.24, 5.984],
            [0.0204, -0.33, 2.38],
            [0.374, -11.3, -9.811]]
    delay = [[0.71, 60.0, 2.24],
             [0.59, 0.68, 0.42],
             [7.75, 3.79, 1.59]]
    lags = [[[66.67], [400.0], [14.29]],
            [[7.14, 7.14], [2.38, 2.38], [1.43, 1.43]],
            [[22.22], [21.74, 21.74], [11.36]]]
    return _with_horizon(
        _matrix(gain, lags, delay), name="Tyreus 3x3 stabilizer", key="TY", time_unit="min",
        aliases=("tyreus",),
        reference="Tyreus, 'Multivariable control system design for an industrial distillation "
                  "column', Ind. Eng. Chem. Process Des. Dev. 18 (1979) 177-182; " + _LUYBEN)


@lru_cache(maxsize=None)
def _alatiqi_a1() -> Plant:
    # Alatiqi, I. M. and Luyben, W. L., "Control of a complex sidestream column/stripper
    # distillation configuration", Ind. Eng. Chem. Process Des. Dev. 25 (1986) 762-767, case
    # A1; as in Luyben, Ind. Eng. Chem. Process Des. Dev. 25 (1986) 654-660, Table I. Time in
    # min. As tabulated here every denominator is a product of real first-order lags (no
    # underdamped element).
    #
    # UNVERIFIED: no public copy of this matrix was found (searched public GitHub code for
    # "Alatiqi", for the gain 3.511 and for expressions such as "23.7*s+1", "4.09*exp",
    # "-11.18"; searched stored web pages for the paper titles and the matrix). All 16
    # elements (gains, lags, leads, delays) are from memory only; the gains are the part
    # recalled with most confidence, individual lags and delays less so. Also unresolved: a
    # different 4x4 matrix (element (1,1) = 4.09 exp(-1.3 s)/((33 s + 1)(8.3 s + 1))) is
    # also remembered in connection with Alatiqi/Luyben columns, so which table case this
    # matrix is cannot be settled from memory. Check against Luyben (1986) Table I (and
    # Alatiqi and Luyben 1986) before the A1 results are cited.
    gain = [[2.22, -2.94, 0.017, -0.64],
            [-2.33, 3.46, -0.51, 1.68],
            [-1.06, 3.511, 4.41, -5.38],
            [-5.73, 4.32, -1.25, 4.78]]
    delay = [[2.5, 0.05, 0.2, 20.0],
             [5.0, 1.01, 7.5, 2.0],
             [22.0, 13.0, 1.01, 0.5],
             [2.5, 0.01, 2.8, 1.15]]
    lags = [[[36.0, 25.0], [23.7, 23.7], [31.6, 7.0], [29.0, 29.0]],
            [[35.0, 35.0], [32.0], [32.0, 32.0], [28.0, 28.0]],
            [[17.0, 17.0], [12.0, 12.0], [16.2], [17.0]],
            [[8.0, 50.0], [50.0, 5.0], [43.6, 9.0], [48.0]]]
    leads = [[[], [7.9], [], []],
             [[], [], [], []],
             [[], [], [], []],
             [[], [25.0], [], []]]
    return _with_horizon(
        _matrix(gain, lags, delay, leads), name="Alatiqi case A1 4x4 column", key="A1",
        time_unit="min", aliases=("alatiqi",),
        reference="Alatiqi and Luyben, 'Control of a complex sidestream column/stripper "
                  "distillation configuration', Ind. Eng. Chem. Process Des. Dev. 25 (1986) "
                  "762-767; " + _LUYBEN)


register("OLMR", _olmr, ("ogunnaike-lemaire-morari-ray",))
register("TY", _tyreus, ("tyreus",),
         unverified="no public copy of the matrix (Luyben 1986, Table I; Tyreus 1979) was found: "
                    "its values are from memory of the literature")
register("A1", _alatiqi_a1, ("alatiqi",),
         unverified="no public copy of the matrix (Luyben 1986, Table I; Alatiqi and Luyben 1986) was "
                    "found: its values are from memory of the literature")
