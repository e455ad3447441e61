"""The closed-loop block and its derivatives as a CasADi External, run by a compiled interpreter.

The polish (:mod:`toolkit.optimize.ipopt_polish`) hands Ipopt the MX chain of
:meth:`SampledLoop.cost_function`, whose exact Hessian CasADi builds by
forward-over-reverse AD: every block call of the chain becomes calls of four SX
functions, ``block``, its adjoint ``adj1_block`` (``block.reverse(1)``) and their
tangents ``fwd<N>_block`` and ``fwd<N>_adj1_block`` (``N`` directions, one per
gain). On CasADi's virtual machine those SX functions are nearly all of the
polish's time, and CasADi's C for them (hundreds of thousands of instructions)
takes gcc minutes. This module keeps the MX chain and replaces only the four
SX functions: a CasADi External (:func:`casadi.external`) whose library
exports them under CasADi's names, so that CasADi's AD of the chain finds
``adj1_block`` and ``fwd<N>_...`` in the same library, and whose entry points
run each SX function's instructions as data on one small interpreter:

* ``block`` and ``adj1_block``: their instructions on scalars;
* ``fwd<N>_G`` (``G`` = ``block``, ``adj1_block``): the instructions of the
  one-direction tangent ``G.forward(1)``, the ones that do not depend on the
  seeds on scalars and the others on a vector of :data:`LANES` directions at
  once (directions beyond ``LANES`` rerun the program on the next lanes).

A program is the function's dataflow graph regrouped into *runs*: the
instructions whose operands are all computed are independent of one another,
and those of one operation become one run, which the interpreter dispatches
once (a dispatch per instruction, as on CasADi's VM, costs about as much as the
arithmetic it dispatches); the work slots are reassigned accordingly, and the
fields are 16-bit where they fit.

Every instruction is the SX VM's IEEE operation on the same operands, in the
C of the code generator's one table (:mod:`toolkit.codegen.sx`; twice ``x`` as
``x + x``, the VM's ``2. * x`` exactly), compiled with ``-ffp-contract=off``
(no fused multiply-add). A direction of ``G.forward(N)``
is the same expression graph as ``G.forward(1)`` with that direction's seeds
(its operations do not depend on the other directions), and a value depends on
its graph, not on the order of evaluation, so every output is the VM's, bit for
bit (checked by ``tests/codegen/test_external.py``).

CasADi's External serves a tangent of ``N`` directions with its library's
``fwd<N>_...`` only for ``N`` a power of two (else a serial map of ``fwd1``),
so the External is created with ``max_num_dir`` :data:`MAX_DIRECTIONS`: the
Hessian's six directions reach each block call as one call of four and one of
two.

The interpreter and the signatures' tables are a short C source per block
(compiled once per machine by :func:`toolkit.codegen.compile.build_library`);
the programs are handed to the loaded library at run time, and cached on disk
next to it (keyed by the serialized block).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
import threading
from pathlib import Path

import casadi as ca
import numpy as np

from .compile import KERNEL_CFLAGS, build_library
from .sx import BINARY, UNARY, c_expr, check_dense, instructions, jump_table, narrow

__all__ = ["BlockLibrary", "library_source", "program", "LANES", "DIRECTIONS", "MAX_DIRECTIONS"]

#: Directions evaluated by one pass of a tangent program (the C vector's width).
LANES = 4
#: Bumped when the programs' format or the source changes, so that cached programs are not reused.
FORMAT = 3

# Instruction codes (op, out, a, b): scalar S_*, tangent-vector V_* (VS_: vector op scalar, SV_: scalar op vector).
(S_CONST, S_IN, S_ADD, S_SUB, S_MUL, S_DIV, S_SQ, S_NEG, S_TWICE, S_ASSIGN,
 V_IN, V_ADD, V_SUB, V_MUL, V_DIV, VS_ADD, VS_SUB, VS_MUL, VS_DIV, SV_ADD, SV_SUB, SV_MUL, SV_DIV,
 V_SQ, V_NEG, V_TWICE, V_ASSIGN, S_OUT, V_OUT, END) = range(30)
#: The SX arithmetic -> its code's offset from S_ADD, V_ADD, VS_ADD, SV_ADD (two operands) or S_SQ, V_SQ (one).
_BIN = {op: k for k, op in enumerate(BINARY)}
_UN = {op: k for k, op in enumerate(UNARY)}


def _arith(out: str, a: str, b: str, table: dict, first: int) -> dict:
    """The codes ``first + k`` of ``table``'s operations (``a``, ``b`` the operands): ``out = expr;``."""
    return {first + k: f"{out}[o] = {c_expr(op, f'{a}[a]', f'{b}[b]')};" for op, k in table.items()}


# Each code's C, on the fields o, a, b of one instruction of a run (the SX VM's operation, in the
# code generator's one table of toolkit.codegen.sx, lane-wise for vectors). v: the scalar slots, T: the
# vector slots, nl: the valid lanes of this pass, c0 its first lane; sin/sout: the lane strides of the
# inputs/outputs.
_C = {
    S_CONST: "v[o] = K[a];",
    S_IN: "v[o] = arg[a] ? arg[a][b] : 0;",
    **_arith("v", "v", "v", _BIN, S_ADD), **_arith("v", "v", "v", _UN, S_SQ),
    V_IN: ("const double *x = arg[a]; cint st = sin[a]; V t; for (int l = 0; l < LANES; ++l) "
           "t[l] = (x && l < nl) ? x[b + (c0 + l) * st] : 0; T[o] = t;"),
    **_arith("T", "T", "T", _BIN, V_ADD), **_arith("T", "T", "v", _BIN, VS_ADD), **_arith("T", "v", "T", _BIN, SV_ADD),
    **_arith("T", "T", "T", _UN, V_SQ),
    S_OUT: "double *x = res[o]; if (x) { cint st = sout[o]; for (int l = 0; l < nl; ++l) x[b + (c0 + l) * st] = v[a]; }",
    V_OUT: ("double *x = res[o]; if (x) { cint st = sout[o]; "
            "for (int l = 0; l < nl; ++l) x[b + (c0 + l) * st] = T[a][l]; }"),
}


def _runner(name: str, index: str) -> list[str]:
    """C of ``name``: the runs of a program whose fields are of C type ``index``."""
    lines = [
        f"static int {name}(const prog_t *pr, const double **arg, double **res, double *w, int nd) {{",
        "  const double *restrict K = pr->K; const cint *sin = pr->sin, *sout = pr->sout;",
        "  double *restrict v = w;",
        "  V *restrict T = (V *) (((uintptr_t) (w + pr->nv) + sizeof(V) - 1) & ~(uintptr_t) (sizeof(V) - 1));",
        jump_table("J", END + 1),
        "  for (int c0 = 0; c0 < (nd > 0 ? nd : 1); c0 += LANES) {",
        "    int nl = nd <= 0 ? 1 : (nd - c0 < LANES ? nd - c0 : LANES);",
        f"    const {index} *c = (const {index} *) pr->code;",
        "    (void) T; (void) sin; (void) nl; (void) K;",
        "    goto *J[c[0]];",
    ]
    for code, stmt in _C.items():
        body = stmt.replace("[o]", "[q[0]]").replace("[a]", "[q[1]]").replace("[b]", "[q[2]]")
        body = body.replace("x[b + (c0", "x[q[2] + (c0")
        lines.append(f"    L{code}: {{ const {index} *q = c + 2, *e = q + 3 * c[1]; "
                     f"for (; q < e; q += 3) {{ {body} }} c = e; }} goto *J[c[0]];")
    lines += [f"    L{END}: ;", "  }", "  return 0;", "}"]
    return lines


def _interpreter() -> str:
    """C of ``tk_run``: a program of runs ``(op, n, then n x (o, a, b))``, one dispatch per run.

    The fields are 16-bit where every one fits (half the program's bytes to stream
    from the cache on every call), else 32-bit.
    """
    lines = [
        "#include <stdint.h>",
        "typedef long long cint;",
        f"#define LANES {LANES}",
        "typedef double V __attribute__((vector_size(LANES * sizeof(double))));",
        "typedef struct { const void *code; int wide; const double *K; cint nv, nt; const cint *sin, *sout; } prog_t;",
        "static prog_t P[4];",
        "/* program p: code (16-bit fields, or 32-bit if wide), constants K, nv scalar and nt vector slots, the",
        "   lanes' strides of inputs and outputs */",
        "void tk_set(int p, const void *code, int wide, const double *K, cint nv, cint nt, const cint *sin, "
        "const cint *sout) {",
        "  P[p].code = code; P[p].wide = wide; P[p].K = K; P[p].nv = nv; P[p].nt = nt; P[p].sin = sin; "
        "P[p].sout = sout;",
        "}",
        "/* the work: nv scalar slots, then nt vectors (aligned) */",
        "static cint tk_work(int p) { return P[p].nv + (P[p].nt > 0 ? (P[p].nt + 1) * LANES : 0); }",
        *_runner("tk_run16", "uint16_t"),
        *_runner("tk_run32", "int32_t"),
        "static int tk_run(int p, const double **arg, double **res, double *w, int nd) {",
        "  return P[p].wide ? tk_run32(&P[p], arg, res, w, nd) : tk_run16(&P[p], arg, res, w, nd);",
        "}",
    ]
    return "\n".join(lines) + "\n"


def _nodes(F: ca.Function, seeds):
    """``F``'s instructions as a dataflow graph: ``(op, deps, a, b)`` per node (:func:`program`'s codes).

    ``deps`` are the nodes whose values the instruction reads (through CasADi's
    work slots, which it reuses); ``a``, ``b`` the fields that are not slots (an
    input's index and nonzero, a constant's index, an output's index and nonzero).
    """
    seeds = set(seeds)
    last = {}     # slot -> the node that wrote it last
    vec = []      # node -> does it hold a per-lane value?
    nodes, consts = [], []
    for op, o, ins in instructions(F):
        if op == ca.OP_CONST:
            nodes.append((S_CONST, (), len(consts), 0))
            consts.append(ins)
            vec.append(False)
        elif op == ca.OP_INPUT:
            i, nz = ins
            vec.append(i in seeds)
            nodes.append((V_IN if vec[-1] else S_IN, (), i, nz))
        elif op == ca.OP_OUTPUT:
            d = last[ins[0]]
            i, nz = o
            nodes.append((V_OUT if vec[d] else S_OUT, (d,), i, nz))
            vec.append(False)
            continue
        elif op in _BIN:
            a, b = (last[x] for x in ins)
            va, vb = vec[a], vec[b]
            nodes.append(((V_ADD if va and vb else VS_ADD if va else SV_ADD if vb else S_ADD) + _BIN[op],
                          (a, b), 0, 0))
            vec.append(va or vb)
        else:
            a = last[ins[0]]
            nodes.append(((V_SQ if vec[a] else S_SQ) + _UN[op], (a,), 0, 0))
            vec.append(vec[a])
        last[o] = len(nodes) - 1
    return nodes, vec, np.array(consts, dtype=float)


def program(F: ca.Function, seeds=()) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The SX function ``F`` as a program of the interpreter: ``(code, K, nv, nt)``.

    The instructions are regrouped into runs of one operation each (a run is
    instructions whose operands are all computed: independent of one another),
    so that the interpreter dispatches once per run; each keeps its operation and
    its operands, so every value is ``F``'s. Slots are reassigned (a slot is
    reused only after the run that read its value last).

    Parameters
    ----------
    F : casadi.Function
        SX function with dense (or empty) inputs and outputs.
    seeds : collection of int
        The inputs read per lane (a tangent's seeds): their instructions, and
        every one that depends on them, run on vectors of :data:`LANES`.

    Returns
    -------
    (ndarray of uint16 or int32, ndarray of float, int, int)
        The runs ``op, n, then n x (o, a, b)``, ending with ``END`` (16-bit
        where every field fits); the constants; the scalar and vector slots used.

    Raises
    ------
    UnsupportedGraph
        An SX operation the interpreter does not run.
    """
    nodes, vec, K = _nodes(F, seeds)
    n = len(nodes)
    # plain lists, not arrays: this runs once per instruction, and a numpy scalar's
    # indexing and arithmetic cost several times a list's
    udeps = [tuple(set(deps)) for _, deps, _, _ in nodes]   # each node's distinct operands
    users = [[] for _ in range(n)]
    for k, ud in enumerate(udeps):
        for d in ud:
            users[d].append(k)
    indeg = [len(ud) for ud in udeps]
    uses = [len(u) for u in users]
    ready: dict[int, list[int]] = {}
    for k in range(n):
        if indeg[k] == 0:
            ready.setdefault(nodes[k][0], []).append(k)
    free = ([], [])            # free scalar, vector slots
    top = [0, 0]
    slot = [-1] * n
    out = []
    done = 0
    while done < n:
        op = max(ready, key=lambda o: (len(ready[o]), -o))   # the longest run, ties by code
        run = ready.pop(op)
        rows = []
        for k in run:    # outputs first, so that no slot read in this run is overwritten by it
            _, deps, a, b = nodes[k]
            if op in (S_OUT, V_OUT):
                rows.append((a, slot[deps[0]], b))
                continue
            pool = 1 if vec[k] else 0
            if free[pool]:
                slot[k] = free[pool].pop()
            else:
                slot[k], top[pool] = top[pool], top[pool] + 1
            if op in (S_CONST, S_IN, V_IN):
                rows.append((slot[k], a, b))
            else:
                rows.append((slot[k], slot[deps[0]], slot[deps[-1]]))
        out.append(np.array([op, len(run)], dtype=np.int64))
        out.append(np.array(rows, dtype=np.int64).ravel())
        for k in run:
            for d in udeps[k]:
                uses[d] -= 1
                if uses[d] == 0:
                    free[1 if vec[d] else 0].append(slot[d])
            if uses[k] == 0 and slot[k] >= 0:      # never read (an output's value only)
                free[1 if vec[k] else 0].append(slot[k])
                uses[k] = -1
            for u in users[k]:
                indeg[u] -= 1
                if indeg[u] == 0:
                    ready.setdefault(nodes[u][0], []).append(u)
        done += len(run)
    out.append(np.array([END, 0], dtype=np.int64))
    return narrow(np.concatenate(out)), K, max(1, top[0]), top[1]


def _sparsity(sp: ca.Sparsity) -> list[int]:
    return [int(x) for x in sp.compress()]


def _signature(F: ca.Function, N: int | None = None, n_base: int = 0):
    """Names and sparsities of ``F``'s inputs and outputs; for ``N`` directions, those of ``fwd<N>``
    (``F`` then is ``G.forward(1)`` and its inputs from ``n_base`` on and all its outputs get N columns)."""
    def sp(s, rep):
        return ca.repmat(s, 1, N) if rep and N is not None else s
    ins = [(F.name_in(i), _sparsity(sp(F.sparsity_in(i), i >= n_base))) for i in range(F.n_in())]
    outs = [(F.name_out(i), _sparsity(sp(F.sparsity_out(i), True))) for i in range(F.n_out())]
    return ins, outs


def _entry(name: str, p: int, nd: int, ins, outs, tables: list) -> list[str]:
    """C of the External API of ``name``: program ``p`` on ``nd`` directions (0: a scalar program)."""
    def table(vals):
        tables.append(f"static const cint tk_s{len(tables)}[{len(vals)}] = {{{', '.join(map(str, vals))}}};")
        return f"tk_s{len(tables) - 1}"

    def switch(fn, items, rtype, default="0"):
        cases = " ".join(f"case {i}: return {v};" for i, v in enumerate(items))
        return f"{rtype} {name}_{fn}(cint i) {{ switch (i) {{ {cases} default: return {default}; }} }}"

    sin = [table(s) for _, s in ins]
    sout = [table(s) for _, s in outs]
    return [
        f"int {name}(const double **arg, double **res, cint *iw, double *w, int mem) "
        f"{{ (void) iw; (void) mem; return tk_run({p}, arg, res, w, {nd}); }}",
        f"int {name}_checkout(void) {{ return 0; }}",
        f"void {name}_release(int mem) {{ (void) mem; }}",
        f"void {name}_incref(void) {{}}",
        f"void {name}_decref(void) {{}}",
        f"cint {name}_n_in(void) {{ return {len(ins)}; }}",
        f"cint {name}_n_out(void) {{ return {len(outs)}; }}",
        f"double {name}_default_in(cint i) {{ (void) i; return 0; }}",
        switch("name_in", [f'"{n}"' for n, _ in ins], "const char *"),
        switch("name_out", [f'"{n}"' for n, _ in outs], "const char *"),
        switch("sparsity_in", sin, "const cint *"),
        switch("sparsity_out", sout, "const cint *"),
        f"int {name}_work(cint *sz_arg, cint *sz_res, cint *sz_iw, cint *sz_w) {{",
        f"  if (sz_arg) *sz_arg = {len(ins)}; if (sz_res) *sz_res = {len(outs)}; if (sz_iw) *sz_iw = 0;",
        f"  if (sz_w) *sz_w = tk_work({p}); return 0;",
        "}",
    ]


#: Tangent directions exported: CasADi's External serves only powers of two natively (another count is a
#: serial map of one-direction calls); :data:`MAX_DIRECTIONS` is the most one call is given (its max_num_dir).
DIRECTIONS = (1, 2, 4)
MAX_DIRECTIONS = 4

#: Loaded libraries (path -> (ctypes handle, programs)): loaded once per process and kept, since CasADi's
#: handles of the same file share the programs handed to it.
_LOADED: dict = {}
_LOCK = threading.Lock()


def library_source(block: ca.Function) -> tuple[str, list[ca.Function], list[int]]:
    """C source of the External of ``block``, and the four SX functions it runs with their tangents' first seed.

    The source holds the interpreter and, per exported function (``block``,
    ``adj1_block``, ``fwd<N>_block``, ``fwd<N>_adj1_block`` for ``N`` in
    :data:`DIRECTIONS`), its signature and entry point; not the programs.
    """
    adj = block.reverse(1)
    fwd = [block.forward(1), adj.forward(1)]
    bases = [block.n_in() + block.n_out(), adj.n_in() + adj.n_out()]
    tables, entries = [], []
    entries += _entry(block.name(), 0, 0, *_signature(block), tables)
    entries += _entry(adj.name(), 1, 0, *_signature(adj), tables)
    for N in DIRECTIONS:
        for p, base in ((2, block.name()), (3, adj.name())):
            entries += _entry(f"fwd{N}_{base}", p, N, *_signature(fwd[p - 2], N, bases[p - 2]), tables)
    src = _interpreter() + "\n".join(tables) + "\n" + "\n".join(entries) + "\n"
    return src, [block, adj, *fwd], bases


class BlockLibrary:
    """``block`` (the SX block of :meth:`SampledLoop.block_function`) and its derivatives as a CasADi External.

    Parameters
    ----------
    block : casadi.Function
        The SX block. Its name becomes the External's, and CasADi's AD names
        the derivatives after it (``adj1_<name>``, ``fwd<N>_<name>``, ...).
    cache, compiler
        As for :func:`toolkit.codegen.compile.build_library`.

    Attributes
    ----------
    function : casadi.Function
        The External: the same signature and values as ``block``, its reverse
        and forward derivatives (up to second order, forward over reverse) too.
    how : str
        ``"compiled"`` or ``"cached"``.

    Raises
    ------
    UnsupportedGraph
        An SX operation the interpreter does not run.
    RuntimeError
        No C compiler, or compiling failed (after a :class:`CompilerWarning`).
    """

    def __init__(self, block: ca.Function, *, cache=None, compiler=None):
        src, fns, bases = library_source(block)
        for f in fns:   # before compiling: UnsupportedGraph falls back without a compile
            check_dense(f)
        lib, self.how = build_library(src, KERNEL_CFLAGS, cache=cache, compiler=compiler,
                                      what="the polish's block and its derivatives")
        if lib is None:
            raise RuntimeError("the block's library could not be compiled")
        with _LOCK:
            if str(lib) not in _LOADED:
                programs = _programs(fns, bases, block, lib)
                handle = ctypes.CDLL(str(lib))
                vp, ll = ctypes.c_void_p, ctypes.c_longlong
                handle.tk_set.argtypes = [ctypes.c_int, vp, ctypes.c_int, vp, ll, ll, vp, vp]
                for p, (code, K, nv, nt, sin, sout) in enumerate(programs):
                    handle.tk_set(p, code.ctypes.data, int(code.dtype == np.int32), K.ctypes.data, nv, nt,
                                  sin.ctypes.data, sout.ctypes.data)
                _LOADED[str(lib)] = (handle, programs)
        self.path = lib
        # CasADi splits a tangent call of more directions than max_num_dir into calls of at most that many
        # (4 + 2 for the Hessian's six): powers of two, which the library serves as one call each
        self.function = ca.external(block.name(), str(lib), {"max_num_dir": MAX_DIRECTIONS})


def _programs(fns, bases, block, lib: Path) -> list[tuple]:
    """``(code, K, nv, nt, sin, sout)`` of each of ``fns``: from ``<lib>-<key>.npz`` or computed and stored there.

    ``sin``/``sout`` are the inputs' and outputs' nonzeros per direction (the
    lanes' strides). The key is the serialized block's (its programs are a
    function of it), the program format and CasADi's version.
    """
    key = hashlib.sha256(block.serialize().encode() + f"\0{FORMAT}\0{ca.__version__}".encode()).hexdigest()[:24]
    path = lib.with_name(f"{lib.stem}-{key}.npz")
    fields = ("code", "K", "nv", "nt", "sin", "sout")
    out = None
    if path.exists():
        try:
            with np.load(path) as z:
                out = [tuple(z[f"{f}{p}"] for f in fields) for p in range(len(fns))]
        except (OSError, ValueError, KeyError):
            out = None
    if out is None:
        out = []
        for p, f in enumerate(fns):
            seeds = range(bases[p - 2], f.n_in()) if p >= 2 else ()
            sin = np.array([f.nnz_in(i) for i in range(f.n_in())], dtype=np.int64)
            sout = np.array([f.nnz_out(i) for i in range(f.n_out())], dtype=np.int64)
            out.append((*program(f, seeds), sin, sout))
        try:  # published by an atomic rename, like the libraries
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **{f"{f}{p}": np.asarray(v) for p, row in enumerate(out) for f, v in zip(fields, row)})
            os.replace(tmp, path)
        except OSError:
            pass
    return [(np.ascontiguousarray(c), np.ascontiguousarray(K, dtype=float), int(nv), int(nt),
             np.ascontiguousarray(si, dtype=np.int64), np.ascontiguousarray(so, dtype=np.int64))
            for c, K, nv, nt, si, so in out]
