"""The numbers of Saha et al. (the paper this package reproduces), as data.

Copied verbatim from the paper's Table I (first loop), Table II (second loop),
Table III (mean and standard deviation of the best cost over five runs) and
its equations (7)-(10) (relative gain arrays). Nothing here is computed.

Gains are ``(Kp1, Ki1, Kd1, Kp2, Ki2, Kd2)``, the order of
:class:`toolkit.Problem`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PLANTS", "PLANT_NAMES", "ALGORITHMS", "ALGORITHM_NAMES", "RUNS", "GAINS", "TABLE1",
           "TABLE2", "TABLE3", "RGA", "BOUNDS", "WEIGHTS", "gains", "j_mean", "j_std", "rga"]

#: The paper's plants, in its order, and the names its tables use.
PLANTS = ("WB", "VL", "WW", "OR")
PLANT_NAMES = {"WB": "Wood and Berry", "VL": "Vinante and Luyben", "WW": "Wardle and Wood",
               "OR": "Ogunnaike and Ray"}

#: The paper's algorithms, in its order.
ALGORITHMS = ("ga", "es", "ca")
ALGORITHM_NAMES = {"ga": "GA", "es": "ES", "ca": "CA"}

#: Independent runs per algorithm behind Table III ("five independent runs").
RUNS = 5
#: Search box of every gain and cost weights (w1, w2), section II-A.
BOUNDS = (-6.0, 6.0)
WEIGHTS = (1.0, 1.0)

#: Table I: tuned (Kp1, Ki1, Kd1) of the first loop.
TABLE1 = {
    "WB": {"ga": (0.252294, 0.001602, 0.252587),
           "es": (0.25363, 0.001868, 0.280028),
           "ca": (0.273853, 0.001801, 0.25349)},
    "VL": {"ga": (-1.20453, -0.15561, -0.33433),
           "es": (-1.26164, -0.16466, -0.41223),
           "ca": (-1.21045, -0.15963, -0.41414)},
    "WW": {"ga": (4.874161, 0.047187, 0.009791),
           "es": (5.067988, 0.045413, 0.009664),
           "ca": (4.917404, 0.045597, 0.010642)},
    "OR": {"ga": (0.642728, 0.287408, -0.02641),
           "es": (0.584019, 0.210688, -0.03858),
           "ca": (0.65208, 0.241827, -0.01971)},
}

#: Table II: tuned (Kp2, Ki2, Kd2) of the second loop.
TABLE2 = {
    "WB": {"ga": (-0.25612, -0.01075, -0.52361),
           "es": (-0.26353, -0.01248, -0.53572),
           "ca": (-0.25855, -0.01177, -0.5521)},
    "VL": {"ga": (1.886448, 0.154075, 0.713463),
           "es": (1.660539, 0.155043, 0.544667),
           "ca": (1.648765, 0.16293, 0.572449)},
    "WW": {"ga": (-5.37666, -0.05618, 0.003258),
           "es": (-5.58605, -0.05802, 0.002066),
           "ca": (-5.54188, -0.05698, 0.002082)},
    "OR": {"ga": (0.249743, 0.148489, 0.043295),
           "es": (0.223773, 0.142789, 0.036895),
           "ca": (0.25331, 0.144433, 0.053634)},
}

#: Table I + II: the 12 gain sets (Kp1, Ki1, Kd1, Kp2, Ki2, Kd2).
GAINS = {p: {a: TABLE1[p][a] + TABLE2[p][a] for a in ALGORITHMS} for p in PLANTS}

#: Table III: (mean, standard deviation) of J_min over the runs.
TABLE3 = {
    "WB": {"ga": (14.99845738, 0.081435328),
           "es": (14.88321436, 0.100647197),
           "ca": (14.72939843, 0.031005916)},
    "VL": {"ga": (34.97645399, 0.017734663),
           "es": (34.93504378, 0.02309397),
           "ca": (34.90486417, 0.003799923)},
    "WW": {"ga": (22386.76045, 27.45458538),
           "es": (22369.29554, 3.637316428),
           "ca": (22363.25092, 0.237556354)},
    "OR": {"ga": (2.18127584, 0.001161726),
           "es": (2.180784464, 0.00223164),
           "ca": (2.178030194, 0.001346768)},
}

#: Equations (7)-(10): the relative gain arrays, as printed (4 decimals).
RGA = {
    "WB": ((2.0094, -1.0094), (-1.0094, 2.0094)),
    "VL": ((1.6254, -0.6254), (-0.6254, 1.6254)),
    "WW": ((2.6875, -1.6875), (-1.6875, 2.6875)),
    "OR": ((0.7087, 0.2913), (0.2913, 0.7087)),
}

#: Equation number of each RGA in the paper.
RGA_EQUATION = {"WB": 7, "VL": 8, "WW": 9, "OR": 10}


def gains(plant: str, algorithm: str) -> np.ndarray:
    """The paper's gain vector (Tables I and II) of ``plant`` tuned by ``algorithm``."""
    return np.array(GAINS[plant][algorithm], dtype=float)


def j_mean(plant: str, algorithm: str) -> float:
    """Table III mean of J."""
    return TABLE3[plant][algorithm][0]


def j_std(plant: str, algorithm: str) -> float:
    """Table III standard deviation of J."""
    return TABLE3[plant][algorithm][1]


def rga(plant: str) -> np.ndarray:
    """The paper's RGA of ``plant`` (equations (7)-(10)) as a 2 x 2 array."""
    return np.array(RGA[plant], dtype=float)
