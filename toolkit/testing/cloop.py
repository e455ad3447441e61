"""A hand-written-style plain C loop of the sampled closed loop, with ring-buffer delay lines.

This is the hardware-limit proxy that ``bench`` measures the CasADi graph
against, and a fast independent implementation for fine-step reference runs in
the tests. It shares only the sampled element data with the graph (the
equations are re-emitted here as C statements, one time loop, ring buffers of
a power-of-two length indexed with a mask). It is compiled on demand with the
system C compiler (by default ``-O3 -march=native -ffp-contract=off``: the
CPU's instructions, and IEEE arithmetic without fused multiply-adds, like the
toolkit's own kernel) and called through ctypes; it is not cached. A call holds
its own delay lines, so threads can run it in parallel (ctypes releases the GIL).
"""

from __future__ import annotations

import ctypes
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..loop.graph import SampledLoop
from ..codegen import find_compiler
from ..loop.sampling import MINUS, PLUS, foh_integrals

__all__ = ["CLoop", "C_LOOP_FLAGS"]

#: The reference build: -O3 for this CPU, the IEEE arithmetic of the cost (no contraction into FMA).
C_LOOP_FLAGS = ("-O3", "-march=native", "-ffp-contract=off")


def _f(x) -> str:
    return repr(float(x))


def _terms(terms, j) -> str:
    parts = [f"{_f(c)}*RB({j},{0 if s == PLUS else 1},k-{lag})" for s, lag, c in terms]
    return " + ".join(parts) if parts else "0.0"


def c_source(loop: SampledLoop) -> str:
    """C source of ``double cloop(const double *gains, const double *r, double *itse, double *isco)``."""
    n, h, N, Tf = loop.n, loop.h, loop.N, loop.derivative_filter
    R = 1
    while R <= max(loop.history) + 1:
        R *= 2
    L = [
        "#include <stdlib.h>",
        "#include <string.h>",
        f"#define R {R}",
        "#define RB(j,s,idx) rb[j][s][(idx) & (R-1)]",
        "double cloop(const double *g, const double *r, double *itse, double *isco) {",
        f"  double (*rb)[2][R] = calloc({n}, sizeof *rb);",
        "  if (!rb) return -1.0;",
    ]
    els = loop.elements
    for (i, j), de in els.items():
        if de.order:
            L.append(f"  double x{i}_{j}[{de.order}] = {{0}};")
    L += [f"  double I[{n}], ep[{n}], xi[{n}];",
          f"  for (int i = 0; i < {n}; ++i) {{ I[i] = {_f(-h)}*r[i]; ep[i] = r[i]; xi[i] = r[i]; "
          "itse[i] = 0; isco[i] = 0; }",
          f"  for (int k = 0; k <= {N}; ++k) {{",
          f"    double yp[{n}] = {{0}}, ym[{n}] = {{0}}, dp[{n}] = {{0}}, dm[{n}] = {{0}};",
          f"    const double t = k*{_f(h)};"]
    for (i, j), de in els.items():
        x = f"x{i}_{j}"
        cx = " + ".join(f"{_f(c)}*{x}[{a}]" for a, c in enumerate(de.C)) or "0.0"
        cax = " + ".join(f"{_f(c)}*{x}[{a}]" for a, c in enumerate(de.CA)) or "0.0"
        L += [f"    {{ const double cx = {cx}, cax = {cax};",
              f"      const double vp = {_terms(de.v_terms[PLUS], j)}, vm = {_terms(de.v_terms[MINUS], j)};",
              f"      const double sp = {_terms(de.s_terms[PLUS], j)}, sm = {_terms(de.s_terms[MINUS], j)};",
              f"      yp[{i}] += cx + {_f(de.D)}*vp; ym[{i}] += cx + {_f(de.D)}*vm;",
              f"      dp[{i}] += cax + {_f(de.CB)}*vp + {_f(de.D)}*sp; "
              f"dm[{i}] += cax + {_f(de.CB)}*vm + {_f(de.D)}*sm; }}"]
    if Tf:
        fE, fF1, fF2 = foh_integrals(np.array([[-1 / Tf]]), np.array([[1 / Tf]]), h)
        fa, fb = fF1[0] - fF2[0] / h, fF2[0] / h
    L.append(f"    for (int i = 0; i < {n}; ++i) {{")
    L.append("      const double em = r[i] - ym[i], epl = r[i] - yp[i];")
    L.append(f"      I[i] += {_f(h / 2)}*(ep[i] + em);")
    if Tf:
        L.append(f"      xi[i] = {_f(fE[0, 0])}*xi[i] + {_f(fa)}*ep[i] + {_f(fb)}*em;")
        L.append(f"      const double Dm = g[3*i+2]*(em - xi[i])/{_f(Tf)}, Dp = g[3*i+2]*(epl - xi[i])/{_f(Tf)};")
    else:
        L.append("      const double Dm = -g[3*i+2]*dm[i], Dp = -g[3*i+2]*dp[i];")
    L += ["      const double base = g[3*i+1]*I[i];",
          "      const double um = k ? g[3*i]*em + base + Dm : 0.0;",
          "      const double up = g[3*i]*epl + base + Dp;",
          "      ep[i] = epl;",
          f"      if (k < {N}) {{ itse[i] += {_f(h / 2)}*t*epl*epl; isco[i] += {_f(h / 2)}*up*up; }}",
          f"      if (k >= 1) {{ itse[i] += {_f(h / 2)}*t*em*em; isco[i] += {_f(h / 2)}*um*um; }}",
          "      RB(i,0,k) = up; RB(i,1,k) = um;",
          "    }"]
    for (i, j), de in els.items():
        if not de.order:
            continue
        x = f"x{i}_{j}"
        L.append(f"    {{ double nx[{de.order}];")
        for a in range(de.order):
            rhs = [f"{_f(c)}*{x}[{b}]" for b, c in enumerate(de.Phi[a]) if c != 0.0]
            rhs += [f"{_f(c[a])}*RB({j},{0 if s == PLUS else 1},k-{lag})" for s, lag, c in de.x_terms]
            L.append(f"      nx[{a}] = {' + '.join(rhs) or '0.0'};")
        L.append(f"      memcpy({x}, nx, sizeof nx); }}")
    L += ["  }", "  free(rb);", "  double J = 0;",
          f"  for (int i = 0; i < {n}; ++i) J += itse[i] + isco[i];",
          "  return J;", "}"]
    return "\n".join(L) + "\n"


class CLoop:
    """The compiled plain C loop for ``loop``; ``CLoop(loop)(gains) -> (J, itse, isco)``.

    ``J`` uses weights ``(1, 1)``; raises RuntimeError without a C compiler.
    """

    def __init__(self, loop: SampledLoop, flags=C_LOOP_FLAGS):
        cc = find_compiler()
        if cc is None:
            raise RuntimeError("no C compiler found for the plain C loop")
        self.loop = loop
        self.flags = tuple(flags)
        self._tmp = tempfile.TemporaryDirectory()
        src = Path(self._tmp.name) / "cloop.c"
        lib = Path(self._tmp.name) / "cloop.so"
        src.write_text(c_source(loop))
        obj = Path(self._tmp.name) / "cloop.o"
        # Compiled and linked apart: linked with -ffast-math, gcc adds crtfastmath.o, whose
        # constructor sets flush-to-zero for the whole process on load and so would change every
        # later result of the process (subnormals flushed to zero).
        for cmd in ([cc, *flags, "-fPIC", "-c", str(src), "-o", str(obj)], [cc, "-shared", str(obj), "-o", str(lib)]):
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode:
                raise RuntimeError(f"compiling the plain C loop failed: {proc.stderr.strip()[:500]}")
        self._lib = ctypes.CDLL(str(lib))
        self._fn = self._lib.cloop
        dp = ctypes.POINTER(ctypes.c_double)
        self._fn.argtypes = [dp, dp, dp, dp]
        self._fn.restype = ctypes.c_double

    def __call__(self, gains, r=None):
        n = self.loop.n
        g = np.ascontiguousarray(gains, dtype=float)
        r = np.ones(n) if r is None else np.ascontiguousarray(r, dtype=float)
        itse, isco = np.zeros(n), np.zeros(n)
        dp = ctypes.POINTER(ctypes.c_double)
        J = self._fn(g.ctypes.data_as(dp), r.ctypes.data_as(dp), itse.ctypes.data_as(dp),
                     isco.ctypes.data_as(dp))
        return float(J), itse, isco
