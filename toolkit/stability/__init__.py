"""Stage 1.2, closed-loop stability: is the decentralized PID loop stable at given gains?

Two independent tests of the same question, and the guard built on them:

=========================================  ==============================================================
:mod:`~toolkit.stability.sampled`          spectral radius of the sampled loop's one-step map
:mod:`~toolkit.stability.frequency`        ``G(s)``, ``C(s)``, ``det(I + G C)``, the frequency grid
:mod:`~toolkit.stability.neutral`          the neutral-type (high-frequency difference operator) test
:mod:`~toolkit.stability.real_axis`        the real-axis screen (a real right-half-plane pole)
:mod:`~toolkit.stability.nyquist`          the Nyquist count, exact delays, plain and shifted
:mod:`~toolkit.stability.contour`          the contour's gain-independent tables (compiled pass:
                                           :mod:`~toolkit.stability.contour_kernel`, on disk:
                                           :mod:`~toolkit.stability.table_store`)
:mod:`~toolkit.stability.tables`           :data:`cache`, the one cache of every plant's tables
:mod:`~toolkit.stability.verdict`          :func:`is_stable` (the guard), :func:`closed_loop_stable`
=========================================  ==============================================================

Every table a verdict computes once per plant (the contour's minors, the screen's samples, the
one-step Jacobian, ...) is kept in :data:`cache`, a :class:`TableCache`: bounded (:data:`CACHE_BYTES`,
:data:`CACHE_ENTRIES`), least recently used dropped first, thread-safe; ``cache.clear()`` empties it
and ``cache.stats()`` gives its hits, misses, entries and bytes. What it keeps changes no verdict.

Imports only :mod:`toolkit.plants` and :mod:`toolkit.loop`.

Examples
--------
>>> import toolkit
>>> p = toolkit.Problem("WB")
>>> toolkit.is_stable(p, [0.5, 0.05, 0.0, -0.1, -0.01, 0.0])      # doctest: +SKIP
"""

from .frequency import (controller_response, default_w_max, delay_rate, dynamic_time_scale, frequency_grid,
                        plant_response, return_difference, time_scales)
from .neutral import (PERRON_STEPS, REAL_SEGMENT_MAX_DEGREE, REAL_SEGMENT_POINTS, WINDING_PASSES, neutral_check,
                      neutral_stable, neutral_verdict, zeros_inside_circle)
from .nyquist import (STEP_RANGE, contour_samples, contour_values, nyquist_decay, nyquist_stable,
                      winding_count)
from .real_axis import REAL_AXIS_POINTS, real_axis_ends_differ, real_axis_root
from .sampled import (DENSE_LIMIT, STABILITY_TOL, one_step_function, sampled_closed_loop_matrix,
                      sampled_spectral_radius)
from .tables import CACHE_BYTES, CACHE_ENTRIES, TableCache, cache
from .verdict import VerdictLog, closed_loop_stable, is_stable, prepare, stable_on_all, verdict_log

__all__ = ["sampled_closed_loop_matrix", "sampled_spectral_radius", "nyquist_stable", "nyquist_decay",
           "closed_loop_stable", "neutral_check", "neutral_stable", "neutral_verdict", "zeros_inside_circle",
           "return_difference", "plant_response", "controller_response", "frequency_grid", "time_scales",
           "dynamic_time_scale", "default_w_max", "delay_rate", "one_step_function", "DENSE_LIMIT",
           "STABILITY_TOL", "is_stable", "stable_on_all", "real_axis_root", "real_axis_ends_differ",
           "verdict_log", "VerdictLog", "WINDING_PASSES", "PERRON_STEPS", "REAL_SEGMENT_POINTS",
           "REAL_SEGMENT_MAX_DEGREE", "REAL_AXIS_POINTS", "prepare",
           "winding_count", "contour_samples", "contour_values", "STEP_RANGE",
           "cache", "TableCache", "CACHE_BYTES", "CACHE_ENTRIES"]
