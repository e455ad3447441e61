"""Compile CasADi functions to shared libraries, cached on disk by content hash.

The C source CasADi generates is hashed together with the compiler flags
and the CasADi version; the library is stored as ``<cache>/<hash>.so``. A
second process regenerates the (cheap) source, finds the library and loads it
without running the compiler. Without a working C compiler the functions run
on CasADi's virtual machine, with a warning.

The cache directory is ``$TOOLKIT_CACHE``, else ``$XDG_CACHE_HOME/toolkit``,
else ``~/.cache/toolkit``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["cache_dir", "compile_functions", "find_compiler", "CompilerWarning"]

#: -O1 keeps gcc's compile time of long straight-line SX code short; -O2 buys little speed here.
CFLAGS = ("-O1", "-fPIC", "-shared", "-fno-math-errno")


class CompilerWarning(RuntimeWarning):
    """No usable C compiler: falling back to CasADi's virtual machine."""


def cache_dir() -> Path:
    env = os.environ.get("TOOLKIT_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "toolkit"


def find_compiler() -> str | None:
    """Path of the C compiler (``$CC``, else cc/gcc/clang), or ``None``."""
    cands = [os.environ["CC"]] if os.environ.get("CC") else []
    cands += ["cc", "gcc", "clang"]
    for c in cands:
        path = shutil.which(c)
        if path:
            return path
    return None


def _source(functions: list[ca.Function], stem: str) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            cg = ca.CodeGenerator(stem + ".c", {"with_header": False})
            for f in functions:
                cg.add(f)
            cg.generate()
        finally:
            os.chdir(cwd)
        return (Path(tmp) / (stem + ".c")).read_text()


def compile_functions(functions: list[ca.Function], *, cache: Path | None = None,
                      compiler: str | None = None) -> tuple[list[ca.Function], str]:
    """Compiled versions of ``functions`` (same names and signatures).

    Returns
    -------
    (list of Function, str)
        The functions, and how they run: ``"compiled"``, ``"cached"`` or
        ``"vm"`` (fallback, after a :class:`CompilerWarning`).
    """
    src = _source(functions, "toolkit_fn")
    cc = compiler or find_compiler()
    # The key leaves out which compiler built the library, so that a process
    # without one (or with another) still finds it.
    key = hashlib.sha256("\0".join([src, " ".join(CFLAGS), ca.__version__, sys.platform]).encode()
                         ).hexdigest()[:24]
    cache = Path(cache) if cache is not None else cache_dir()
    lib = cache / f"{key}.so"
    how = "cached"
    if not lib.exists():
        if cc is None:
            warnings.warn("no C compiler found (set $CC); the cost runs on CasADi's virtual "
                          "machine, several times slower", CompilerWarning, stacklevel=3)
            return functions, "vm"
        try:
            cache.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=cache) as tmp:
                c_file = Path(tmp) / f"{key}.c"
                c_file.write_text(src)
                out = Path(tmp) / f"{key}.so"
                proc = subprocess.run([cc, *CFLAGS, str(c_file), "-o", str(out), "-lm"],
                                      capture_output=True, text=True)
                if proc.returncode != 0:
                    raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr else
                                       f"{cc} exited with {proc.returncode}")
                os.replace(out, lib)  # atomic: a concurrent process sees all or nothing
        except (OSError, RuntimeError) as exc:
            warnings.warn(f"compiling with {cc} failed ({exc}); the cost runs on CasADi's virtual "
                          "machine, several times slower", CompilerWarning, stacklevel=3)
            return functions, "vm"
        how = "compiled"
    return [ca.external(f.name(), str(lib)) for f in functions], how
