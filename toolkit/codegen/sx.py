"""The SX instructions the code generator reads, and the C of each operation: one walk for every emitter.

A CasADi SX function is a list of instructions on numbered work slots; each
emitter of this stage (the kernels' straight-line C, :mod:`.kernel`; the
gradient's adjoint program, :mod:`.adjoint`; the External's programs of runs,
:mod:`.external`) reads it through :func:`instructions`, which decodes every
instruction into one form and refuses an operation none of them emits, and
writes an operation's arithmetic with :func:`c_expr`, from the one table of
:data:`BINARY` and :data:`UNARY`.

Every operation in the table is an exact IEEE operation (``x * x`` for the
square, ``x + x`` for twice: the same bits as CasADi's ``2. * x``), applied to
the instruction's own operands, so the C computes what the SX virtual machine
does, bit for bit, when compiled without contraction (``-ffp-contract=off``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["BINARY", "UNARY", "UnsupportedGraph", "c_expr", "check_dense", "instructions", "jump_table", "literal",
           "narrow"]

#: SX operations of two operands and their C (``{0}``, ``{1}`` the operands' expressions).
BINARY = {ca.OP_ADD: "{0} + {1}", ca.OP_SUB: "{0} - {1}", ca.OP_MUL: "{0} * {1}", ca.OP_DIV: "{0} / {1}"}
#: SX operations of one operand that are exact IEEE operations, and their C.
UNARY = {ca.OP_SQ: "{0} * {0}", ca.OP_NEG: "-{0}", ca.OP_TWICE: "{0} + {0}", ca.OP_ASSIGN: "{0}"}


class UnsupportedGraph(ValueError):
    """The SX function uses an operation the code generator does not emit (the caller falls back to CasADi)."""


def literal(x: float) -> str:
    """``x`` as a C hexadecimal floating literal: exact, whatever the compiler's decimal conversion."""
    return float(x).hex()


def c_expr(op: int, *operands: str) -> str:
    """The C expression of the SX arithmetic ``op`` (a key of :data:`BINARY` or :data:`UNARY`) on ``operands``."""
    return (BINARY.get(op) or UNARY[op]).format(*operands)


def check_dense(f: ca.Function) -> None:
    """Raise :class:`UnsupportedGraph` unless every input of ``f`` is dense or empty and every output dense."""
    for i in range(f.n_in()):
        if not (f.sparsity_in(i).is_dense() or f.sparsity_in(i).nnz() == 0):
            raise UnsupportedGraph(f"input {i} of {f.name()} is sparse")
    for i in range(f.n_out()):
        if not f.sparsity_out(i).is_dense():
            raise UnsupportedGraph(f"output {i} of {f.name()} is sparse")


def instructions(f: ca.Function):
    """``(op, out, ins)`` per SX instruction of ``f``, in its order (the slots are ``f``'s work slots).

    * ``ca.OP_CONST``: ``out`` the slot, ``ins`` the constant (float);
    * ``ca.OP_INPUT``: ``out`` the slot, ``ins`` ``(input, nonzero)``;
    * ``ca.OP_OUTPUT``: ``out`` ``(output, nonzero)``, ``ins`` ``(slot,)``;
    * an arithmetic ``op`` of :data:`BINARY` or :data:`UNARY`: ``out`` the slot,
      ``ins`` the operands' slots (two or one).

    Raises
    ------
    UnsupportedGraph
        ``f`` has a sparse input or output, or an operation outside the table
        (raised when the walk reaches it).
    """
    check_dense(f)
    iid, iin, iout = f.instruction_id, f.instruction_input, f.instruction_output   # looked up once
    for k in range(f.n_instructions()):
        op = iid(k)
        if op == ca.OP_CONST:
            yield op, iout(k)[0], f.instruction_constant(k)
        elif op == ca.OP_INPUT:
            yield op, iout(k)[0], tuple(iin(k))
        elif op == ca.OP_OUTPUT:
            yield op, tuple(iout(k)), (iin(k)[0],)
        elif op in BINARY:
            yield op, iout(k)[0], tuple(iin(k)[:2])
        elif op in UNARY:
            yield op, iout(k)[0], (iin(k)[0],)
        else:
            raise UnsupportedGraph(f"SX operation {op} is not emitted by the code generator")


def jump_table(name: str, count: int, indent: str = "  ") -> str:
    """C of an interpreter's dispatch table ``name``: the addresses of its labels ``L0 .. L<count-1>`` (GNU C)."""
    return f"{indent}static const void *const {name}[] = {{" + ", ".join(f"&&L{k}" for k in range(count)) + "};"


def narrow(code: np.ndarray) -> np.ndarray:
    """An interpreter's program ``code`` (non-negative integers) in 16-bit fields where all fit, else 32-bit.

    Raises
    ------
    UnsupportedGraph
        A field does not fit in 32 bits.
    """
    top = int(code.max()) if code.size else 0
    if top >= 2 ** 31:
        raise UnsupportedGraph("the program does not fit 32-bit fields")
    return np.ascontiguousarray(code.astype(np.uint16 if top < 2 ** 16 else np.int32))
