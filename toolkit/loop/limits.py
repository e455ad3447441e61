"""Documented limits of the sampled loop, and the work estimate checked against them.

A :class:`~toolkit.loop.problem.Problem` estimates, before anything is allocated,
built or compiled, what its closed loop will cost (:func:`estimate_work`): the
number of steps ``N = T/h``, the delay-line history ``sum_j H_j`` (the longest
delay on each input over the step), the SX operations of one unrolled block
(steps per block x arithmetic per step, which grows with the number of elements
and their order), and the time to build and compile it: as the toolkit's own
kernels do (the cost's :mod:`toolkit.codegen.kernel`, the gradient's
:mod:`toolkit.codegen.adjoint`: short blocks in a loop, so their C does not grow
with ``N``), and as CasADi's C of the whole chain, which grows with ``N`` and is
what the cost falls back to where the kernel cannot emit its block (and what a
set of models compiles, :mod:`toolkit.loop.parametric`).
:func:`check_work` turns an estimate above a limit into a one-line
:class:`LimitError` naming the limit and the way around it, and one near a
limit into a :class:`LimitWarning`.

A step is also checked against the plant (:func:`significant_times`): longer than
``COARSE_STEP_LIMIT`` times the shortest significant delay or lag time constant
it is refused (the sampled loop no longer resolves that element and J is off by
percent to orders of magnitude); longer than ``COARSE_STEP_NOTICE`` times it, a
warning says so.

The time constants of the estimate (``*_SECONDS_PER_*``) were fitted to builds and
gcc runs of the catalogue plants on the 2-core development machine; they are
estimates for the decision "about to take long or not", good to a factor of two.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..plants.model import Plant

__all__ = ["LimitError", "LimitWarning", "Work", "estimate_work", "check_work", "significant_times",
           "MAX_STEPS", "MAX_HISTORY", "MAX_BLOCK_OPS", "MAX_COMPILE_SECONDS", "NOTICE_SECONDS",
           "COARSE_STEP_LIMIT", "COARSE_STEP_NOTICE"]

#: Most steps ``N = T/h`` over the horizon.
MAX_STEPS = 1_000_000
#: Most samples in the delay lines, ``sum_j H_j`` (``H_j``: the longest delay on input ``j`` over the step).
MAX_HISTORY = 100_000
#: Most SX operations in one unrolled block of steps (about 35 s to build in Python).
MAX_BLOCK_OPS = 1_000_000
#: Most estimated seconds to compile CasADi's C of the cost's chain (``backend="vm"`` does not compile).
MAX_COMPILE_SECONDS = 600.0
#: An estimated build and compile time above this gives a :class:`LimitWarning`.
NOTICE_SECONDS = 60.0
#: A step longer than this times the shortest significant delay or lag is refused.
COARSE_STEP_LIMIT = 1.0
#: A step longer than this times the shortest significant delay or lag gives a :class:`LimitWarning`.
COARSE_STEP_NOTICE = 0.5

# Fitted to the block of the catalogue plants (CasADi instructions per step).
_OPS_PER_LOOP = 17
# Building the block and its adjoint in Python (CPU seconds per SX operation of the block).
_BUILD_SECONDS_PER_OP = 3.4e-5
# The kernels, fitted to CPU seconds of WB, OR, OLMR, TY and A1 at their default step: reading the
# adjoint block into a program (per operation of the block); building and emitting a short block and
# compiling it, per operation of the short blocks: the cost kernel's block and tail (KERNEL_BLOCK steps
# each, -O2) and the gradient's forward block (FORWARD_BLOCK steps, -O0); the interpreter, once.
_PROGRAM_SECONDS_PER_OP = 1.7e-5
_SHORT_BUILD_SECONDS_PER_OP = 4.5e-5
_KERNEL_COMPILE_SECONDS_PER_OP = 3e-4
_FORWARD_COMPILE_SECONDS_PER_OP = 1e-4
_INTERPRETER_SECONDS = 0.6
_KERNEL_STEPS = 16   # toolkit.codegen.kernel: a block of KERNEL_BLOCK = 8 steps and a tail of fewer
_FORWARD_STEPS = 10  # toolkit.codegen.adjoint.FORWARD_BLOCK
_BUILD_SECONDS_PER_SEGMENT = 2e-4
_COMPILE_SECONDS_PER_OP = 2.5e-4
_COMPILE_SECONDS_PER_BYTE = 3e-6
# gcc's time grows with the cube of the code's size beyond a few MB (one C function holds the
# whole chain of blocks): TY's cost took 12 s at 2.7 MB of C, 80 s at 5.7 MB, over 6 min at 11 MB.
_COMPILE_SECONDS_PER_MB_CUBED = 0.3
_BYTES_PER_OP = 21
_BYTES_PER_WEIGHT = 25
_BYTES_PER_SEGMENT = 800

# The blocks of toolkit.loop.graph (kept equal to its MIN_BLOCK / MAX_BLOCK).
_MIN_BLOCK, _MAX_BLOCK = 25, 100

#: How the Python API spells each option a message can name; a command line passes its own.
API_SPELLING = {"step": "step=", "horizon": "horizon=", "backend_vm": "backend='vm'",
                "weights": "weights=", "setpoints": "setpoints="}
_OPTION = re.compile("\x00(\\w+)\x00")


def option(name: str) -> str:
    """A placeholder for option ``name`` in a :class:`LimitError` message (see :meth:`LimitError.spelled`)."""
    return f"\x00{name}\x00"


class LimitError(ValueError):
    """Bad, missing or too large input; the message names the limit and the way around it.

    ``str()`` spells the options the way the Python API does (``horizon=``);
    :meth:`spelled` the way a caller does (``--horizon`` on the command line).

    Parameters
    ----------
    template : str
        The message, with options written as :func:`option` placeholders.
    """

    def __init__(self, template: str):
        self.template = template
        super().__init__(self.spelled(API_SPELLING))

    def spelled(self, spelling: dict) -> str:
        """The message with each option in ``spelling`` (name -> text; unknown names stay bare)."""
        return _OPTION.sub(lambda m: spelling.get(m[1], m[1]), self.template)


class LimitWarning(UserWarning):
    """Input near a documented limit: a long build or compile, or a coarse step."""


def significant_times(plant: Plant) -> tuple[list[float], list[float]]:
    """The delays and lag time constants that set the step (of :func:`toolkit.default_step`).

    A delay is negligible when it is below 1 % of its own element's shortest lag.

    Parameters
    ----------
    plant : Plant

    Returns
    -------
    (list of float, list of float)
        The significant delays and every lag time constant ``1/|p|`` of the
        nonzero elements, in the plant's time unit.
    """
    delays, lags_all = [], []
    for row in plant.elements:
        for el in row:
            if el.is_zero:
                continue
            roots = np.roots(el.den) if len(el.den) > 1 else []
            lags = [1.0 / abs(p) for p in roots if abs(p) > 0]
            lags_all += lags
            if el.delay > 0 and not (lags and el.delay < 0.01 * min(lags)):
                delays.append(el.delay)
    return delays, lags_all


@dataclass(frozen=True)
class Work:
    """The estimated size of one sampled loop's cost.

    Attributes
    ----------
    steps : float
        ``N = T/h``.
    elements : int
        Nonzero plant elements.
    history : float
        Delay-line samples ``sum_j H_j``.
    longest_delay : tuple
        ``(delay, (i, j))`` of the longest delay (counting from 1), or ``(0.0, None)``.
    block : int
        Steps per unrolled block.
    block_ops : float
        SX operations of one block.
    blocks : float
        Blocks in the chain.
    code_bytes : float
        Estimated size of CasADi's C of the cost's chain.
    build_seconds, compile_seconds : float
        Estimated time to build the graph in Python and to compile CasADi's C of the chain with gcc.
    kernel_seconds : float
        Estimated time (CPU seconds) to build and compile the cost kernel and the gradient, the
        compiled backend's first ``cost`` and ``gradient``.
    """

    steps: float
    elements: int
    history: float
    longest_delay: tuple
    block: int
    block_ops: float
    blocks: float
    code_bytes: float
    build_seconds: float
    compile_seconds: float
    kernel_seconds: float = 0.0


def estimate_work(plant: Plant, step: float, horizon: float) -> Work:
    """Estimate the work of the sampled loop of a (paired, square) plant, allocating nothing.

    Parameters
    ----------
    plant : Plant
        The plant as the loop sees it (input ``i`` driven by loop ``i``).
    step, horizon : float
        ``h`` and ``T``, positive, in the plant's time unit.

    Returns
    -------
    Work
    """
    n = plant.shape[0]
    steps = max(1.0, horizon / step)
    H = [1.0] * plant.shape[1]
    per_step = _OPS_PER_LOOP * n
    elements, longest = 0, (0.0, None)
    for i, row in enumerate(plant.elements):
        for j, el in enumerate(row):
            if el.is_zero:
                continue
            elements += 1
            k = el.order
            per_step += 14 + 4 * k + k * k
            d = math.floor(el.delay / step + 1e-9)  # as sampling.split_delay
            H[j] = max(H[j], d + 1.0 if d >= 1 else 1.0)
            if el.delay > longest[0]:
                longest = (el.delay, (i + 1, j + 1))
    history = float(sum(H))
    L = int(min(max(max(H), _MIN_BLOCK), _MAX_BLOCK, steps + 1))
    blocks = math.ceil((steps + 1) / L)
    block_ops = float(L * per_step)
    segments = 2 * n
    chain_bytes = blocks * (_BYTES_PER_WEIGHT * 5 * L + _BYTES_PER_SEGMENT * segments)
    code = _BYTES_PER_OP * block_ops + chain_bytes
    kernel_steps, forward_steps = min(_KERNEL_STEPS, steps + 1), min(_FORWARD_STEPS, L)
    kernels = ((_BUILD_SECONDS_PER_OP + _PROGRAM_SECONDS_PER_OP) * block_ops
               + (_SHORT_BUILD_SECONDS_PER_OP * (kernel_steps + forward_steps)
                  + _KERNEL_COMPILE_SECONDS_PER_OP * kernel_steps
                  + _FORWARD_COMPILE_SECONDS_PER_OP * forward_steps) * per_step + _INTERPRETER_SECONDS)
    return Work(steps=steps, elements=elements, history=history, longest_delay=longest, block=L,
                block_ops=block_ops, blocks=float(blocks), code_bytes=code,
                build_seconds=_BUILD_SECONDS_PER_OP * block_ops + _BUILD_SECONDS_PER_SEGMENT * segments * blocks,
                compile_seconds=(_COMPILE_SECONDS_PER_OP * block_ops + _COMPILE_SECONDS_PER_BYTE * code
                                 + _COMPILE_SECONDS_PER_MB_CUBED * (code / 1e6) ** 3),
                kernel_seconds=kernels)


def check_work(plant: Plant, step: float, horizon: float, *, compiled: bool,
               default_step: bool = False) -> tuple[Work, list[str]]:
    """Refuse a loop beyond a limit, before it is built; list the notices of one near a limit.

    Parameters
    ----------
    plant : Plant
        The paired, square plant.
    step, horizon : float
        ``h`` and ``T``, positive and finite.
    compiled : bool
        Whether the cost will be compiled to C (the compile-time limit applies).
    default_step : bool
        Whether ``step`` was chosen by :func:`toolkit.default_step` (the messages say so).

    Returns
    -------
    (Work, list of str)
        The estimate and the notices (each one line) for a :class:`LimitWarning`.

    Raises
    ------
    LimitError
        A step too coarse for the plant, or steps, history, block or compile time above its limit.
    """
    name = f"plant {plant.name!r}"
    which = "the default step" if default_step else "step"
    ratio = horizon / step
    if not math.isfinite(ratio) or ratio > MAX_STEPS:
        raise LimitError(f"{which} {step:g} gives {ratio:.3g} steps over the horizon {horizon:g} (limit "
                         f"MAX_STEPS = {MAX_STEPS}): use a longer step ({option('step')}) or a shorter "
                         f"horizon ({option('horizon')})")
    notices = []
    delays, lags = significant_times(plant)
    times = delays + lags
    if times:
        shortest = min(times)
        kind = "delay" if shortest in delays else "lag time constant"
        if step > COARSE_STEP_LIMIT * shortest * (1 + 1e-12):
            cause = (f" (set by the cap of {round(ratio)} steps over the horizon {horizon:g})"
                     if default_step else "")
            raise LimitError(f"{which} {step:g}{cause} is longer than {COARSE_STEP_LIMIT:g} x the shortest "
                             f"{kind} {shortest:g} of {name}, so J would be meaningless: use a step of at "
                             f"most {COARSE_STEP_LIMIT * shortest:g} ({option('step')})"
                             + (f" or a shorter horizon ({option('horizon')})" if default_step else ""))
        if step > COARSE_STEP_NOTICE * shortest * (1 + 1e-12):
            notices.append(f"{which} {step:g} is longer than {COARSE_STEP_NOTICE:g} x the shortest {kind} "
                           f"{shortest:g} of {name}: J may be off by a percent or more (check it with "
                           f"toolkit.convergence_rows or `python -m toolkit convergence`)")
    w = estimate_work(plant, step, horizon)
    if w.history > MAX_HISTORY:
        delay, at = w.longest_delay
        beyond = (f"; the delay {delay:g} of element {at} is longer than the horizon {horizon:g} and never "
                  f"reaches the output" if delay > horizon else "")
        raise LimitError(f"the delay lines need {w.history:.3g} samples at {which} {step:g} (longest delay "
                         f"{delay:g}; limit MAX_HISTORY = {MAX_HISTORY}): use a longer step "
                         f"({option('step')}){beyond}")
    if w.block_ops > MAX_BLOCK_OPS:
        # the block is at least _MIN_BLOCK steps: beyond that no step helps
        way = (f"a smaller plant (at any step a block of {_MIN_BLOCK} steps is beyond the limit)"
               if w.block_ops / w.block * _MIN_BLOCK > MAX_BLOCK_OPS else
               f"a longer step ({option('step')}; shorter delay lines give shorter blocks) or a smaller plant")
        raise LimitError(f"{name} ({w.elements} elements) needs about {w.block_ops:.3g} operations per block of "
                         f"{w.block} steps (limit MAX_BLOCK_OPS = {MAX_BLOCK_OPS:.0e}), about "
                         f"{w.build_seconds / 60:.0f} min to build: use {way}")
    # Refused on the estimate of CasADi's C, whose size grows with the steps: where a kernel cannot be
    # emitted the cost falls back to it, and a set of models (toolkit.loop.parametric) compiles it.
    if compiled and w.compile_seconds > MAX_COMPILE_SECONDS:
        raise LimitError(f"compiling the cost ({w.steps:.0f} steps, about {w.code_bytes / 1e6:.0f} MB of C) "
                         f"would take about {w.compile_seconds / 60:.0f} min (limit MAX_COMPILE_SECONDS = "
                         f"{MAX_COMPILE_SECONDS:g} s): use {option('backend_vm')}, a longer step "
                         f"({option('step')}) or a shorter horizon ({option('horizon')})")
    # compiled: the kernels (the first cost and gradient); on the VM, the MX chain of blocks
    total = w.kernel_seconds if compiled else w.build_seconds
    if total > NOTICE_SECONDS:
        notices.append(f"{name} at step {step:g} ({w.steps:.0f} steps, {w.elements} elements): building "
                       + ("and compiling " if compiled else "")
                       + ("the cost and its gradient" if compiled else "the cost") + " will take about "
                       + f"{total:.0f} s" + (" (compiled once, then cached)" if compiled else ""))
    return w, notices
