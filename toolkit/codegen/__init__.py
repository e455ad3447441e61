"""The code generator (after the plants, before the loop): C from CasADi SX functions, compiled with a
disk cache and loaded.

The stage works on CasADi SX functions (read through one walk of their
instructions, :mod:`.sx`) and on what its callers pass in: a kernel reads a
loop through its layout attributes and its ``block_of(length)`` (the SX block
of another length) only. It imports only CasADi and numpy,
nothing of :mod:`toolkit.loop` or a later stage.

* :func:`build_library`, :func:`compile_functions`: C source (or CasADi's
  generated C of functions) to a shared library, cached on disk by content
  hash and compiled once per machine under a lock (:mod:`.compile`);
  :func:`find_compiler`, :func:`cache_dir` and :func:`cpu_tag` are its
  compiler, its folder and the CPU part of its keys.
* :class:`CostKernel`: the population cost of one sampled loop as one SIMD
  kernel (:mod:`.kernel`); :class:`ParametricKernel` the same for a set of
  models (:mod:`.parametric_kernel`).
* :class:`GradientKernel`: the cost and its gradient, the forward pass compiled
  and the adjoint block run by one interpreter (:mod:`.adjoint`).
* :class:`BlockLibrary`: a block and its derivatives as a CasADi External run
  by a compiled interpreter, for the polish's exact Hessian (:mod:`.external`).
* :class:`UnsupportedGraph`: a function uses an SX operation the code
  generator does not emit (:mod:`.sx`; the caller falls back to CasADi).

Every emitted operation is the SX instruction's own IEEE operation, so the
values are CasADi's, bit for bit.
"""

from .adjoint import GradientKernel
from .compile import CompilerWarning, build_library, cache_dir, compile_functions, cpu_tag, find_compiler
from .external import BlockLibrary
from .kernel import CostKernel
from .parametric_kernel import ParametricKernel
from .sx import UnsupportedGraph

__all__ = ["BlockLibrary", "CompilerWarning", "CostKernel", "GradientKernel", "ParametricKernel", "UnsupportedGraph",
           "build_library", "cache_dir", "compile_functions", "cpu_tag", "find_compiler"]
