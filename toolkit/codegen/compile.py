"""Compile CasADi functions to shared libraries, cached on disk by content hash.

The C source CasADi generates is hashed together with the compiler flags
and the CasADi version; the library is stored as ``<cache>/<hash>.so``. A
second process regenerates the (cheap) source, finds the library and loads it
without running the compiler. Without a working C compiler the functions run
on CasADi's virtual machine, with a warning.

Concurrent processes on one machine (a study's workers) share the cache safely:
a library is compiled in a private temporary folder and published by an atomic
rename, so no process ever loads a partial file, and while one process compiles a
key the others wait for it on a lock file (``<hash>.lock``, POSIX ``flock``) and
then load its library, so each graph is compiled once per machine. Compiling and
loading are logged (logger ``toolkit.codegen.compile``, INFO; a Dask worker passes
them to its log, :mod:`toolkit.study.cluster`).

The cache directory is ``$TOOLKIT_CACHE``, else ``$XDG_CACHE_HOME/toolkit``,
else ``~/.cache/toolkit``.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["cache_dir", "build_library", "compile_functions", "cpu_tag", "find_compiler", "CompilerWarning"]

#: -O1 keeps gcc's compile time of long straight-line SX code short; -O2 buys little speed here.
CFLAGS = ("-O1", "-fPIC", "-shared", "-fno-math-errno")
#: The population kernel (:mod:`toolkit.codegen.kernel`) is short: -O2 and the CPU's vector width.
#: -ffp-contract=off keeps gcc from fusing a*b+c into one rounding (FMA), which -march=native allows
#: by default: every operation stays the IEEE operation of the SX graph, so the bits do not change.
KERNEL_CFLAGS = ("-O2", "-march=native", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared")
#: The gradient's forward pass (:mod:`toolkit.codegen.adjoint`): a block of up to 10 steps, thousands of
#: operations on the 4x4 plants, which -O0 compiles several times faster than -O1; the same build for
#: every CPU.
GRADIENT_CFLAGS = ("-O0", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared")
#: The gradient's adjoint interpreter (:data:`toolkit.codegen.adjoint.ADJOINT_SOURCE`): one short loop for
#: every plant, so -O2; no contraction, and the same build for every CPU.
ADJOINT_CFLAGS = ("-O2", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared")


#: Cuts a C source into a header and translation units that :func:`build_library` compiles in parallel.
UNIT_SEPARATOR = "\n/* ---- translation unit ---- */\n"

#: A compile still running after this many seconds says so on stderr, and again every NOTICE_EVERY s.
NOTICE_AFTER = 5.0
NOTICE_EVERY = 30.0
_log = logging.getLogger(__name__)


class CompilerWarning(RuntimeWarning):
    """No usable C compiler: falling back to CasADi's virtual machine."""


def cache_dir() -> Path:
    """The folder of the compiled libraries (and of the stability tables stored beside them).

    Returns
    -------
    Path
        ``$TOOLKIT_CACHE``, else ``$XDG_CACHE_HOME/toolkit``, else ``~/.cache/toolkit`` (not created here).
    """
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


@contextlib.contextmanager
def _key_lock(path: Path):
    """Hold an exclusive lock on ``path`` (created if missing); no lock where ``fcntl`` is absent."""
    try:
        import fcntl
    except ImportError:  # not POSIX: concurrent compiles of one key still publish atomically
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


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


def cpu_tag(flags) -> str:
    """What a library built with ``flags`` depends on beyond its source: the CPU for ``-march=native``.

    Parameters
    ----------
    flags : sequence of str
        Compiler flags.

    Returns
    -------
    str
        ``""`` without ``-march=native``; else the CPU's feature line of ``/proc/cpuinfo`` (or the
        processor's name where that file is absent), part of a cache key.
    """
    if "-march=native" not in flags:
        return ""
    try:
        with open("/proc/cpuinfo") as fh:
            return next((line for line in fh if line.startswith(("flags", "Features"))), platform.processor())
    except OSError:
        return platform.processor() or platform.machine()


def build_library(src: str, flags=CFLAGS, *, cache: Path | None = None, compiler: str | None = None,
                  what: str = "the cost") -> tuple[Path | None, str]:
    """The shared library of the C source ``src`` built with ``flags``, from the cache or compiled into it.

    Parameters
    ----------
    src : str
        C source.
    flags : sequence of str
        Compiler flags (part of the cache key).
    cache : path, optional
        The cache folder (default :func:`cache_dir`).
    compiler : str, optional
        The C compiler (default :func:`find_compiler`).
    what : str
        What the library computes, for the warning that falls back.

    Returns
    -------
    (Path or None, str)
        The library and ``"compiled"`` or ``"cached"``; ``(None, "vm")`` after a
        :class:`CompilerWarning` when there is no compiler or compiling failed.
    """
    cc = compiler or find_compiler()
    # The key leaves out which compiler built the library, so that a process
    # without one (or with another) still finds it; -march=native adds the CPU.
    key = hashlib.sha256("\0".join([src, " ".join(flags), ca.__version__, sys.platform, cpu_tag(flags)]
                                    ).encode()).hexdigest()[:24]
    cache = Path(cache) if cache is not None else cache_dir()
    lib = cache / f"{key}.so"
    how = "cached"
    if not lib.exists():
        if cc is None:
            warnings.warn(f"no C compiler found (set $CC); {what} runs on CasADi's virtual "
                          "machine, several times slower", CompilerWarning, stacklevel=3)
            return None, "vm"
        try:
            cache.mkdir(parents=True, exist_ok=True)
            with _key_lock(cache / f"{key}.lock"):
                if not lib.exists():  # else another process compiled it while this one waited
                    t0 = time.perf_counter()
                    _build(src, key, cache, cc, lib, flags)
                    _log.info("compiled %s (%s) with %s in %.1f s", lib.name, what, cc, time.perf_counter() - t0)
                    how = "compiled"
        except (OSError, RuntimeError) as exc:
            warnings.warn(f"compiling with {cc} failed ({exc}); {what} runs on CasADi's virtual "
                          "machine, several times slower", CompilerWarning, stacklevel=3)
            return None, "vm"
    if how == "cached":
        _log.debug("loaded %s (%s) from the cache %s", lib.name, what, cache)
    return lib, how


def compile_functions(functions: list[ca.Function], *, cache: Path | None = None,
                      compiler: str | None = None) -> tuple[list[ca.Function], str]:
    """Compiled versions of ``functions`` (same names and signatures).

    Parameters
    ----------
    functions : list of casadi.Function
        The functions, generated into one C file.
    cache : path, optional
        The cache folder (default :func:`cache_dir`).
    compiler : str, optional
        The C compiler (default :func:`find_compiler`).

    Returns
    -------
    (list of Function, str)
        The functions, and how they run: ``"compiled"``, ``"cached"`` or
        ``"vm"`` (fallback, after a :class:`CompilerWarning`).
    """
    src = _source(functions, "toolkit_fn")
    names = ", ".join(f.name() for f in functions)
    lib, how = build_library(src, CFLAGS, cache=cache, compiler=compiler, what=names)
    if lib is None:
        return functions, "vm"
    return [ca.external(f.name(), str(lib)) for f in functions], how


class _CompileNotice:
    """While a compile runs: one line on stderr after NOTICE_AFTER s, then every NOTICE_EVERY s.

    A thread, so that a long compile says what it does whatever its size; a
    quick one (or a cache hit, which never compiles) prints nothing.
    """

    def __init__(self, size: int, where: Path):
        self.size, self.where = size, where
        self.done = threading.Event()
        self.spoke = False

    def _watch(self):
        wait = NOTICE_AFTER
        while not self.done.wait(wait):
            s = time.perf_counter() - self.t0
            what = (f"compiling the generated C ({self.size / 1e6:.1f} MB) with gcc, once; it is cached in "
                    f"{self.where}" if not self.spoke else "still compiling")
            print(f"note: {what} ({s:.0f} s so far)", file=sys.stderr, flush=True)
            self.spoke, wait = True, NOTICE_EVERY

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.thread = threading.Thread(target=self._watch, name="compile-notice", daemon=True)
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.done.set()
        self.thread.join()
        if self.spoke:
            print(f"note: compiled in {time.perf_counter() - self.t0:.0f} s", file=sys.stderr, flush=True)
        return False


def _build(src: str, key: str, cache: Path, cc: str, lib: Path, flags) -> None:
    """Compile ``src`` in a private folder of ``cache`` and publish it as ``lib`` by an atomic rename.

    A source cut by :data:`UNIT_SEPARATOR` is a common header and translation
    units, compiled in parallel (each with the header) and then linked.
    """
    header, *units = src.split(UNIT_SEPARATOR)
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        out = Path(tmp) / f"{key}.so"
        with _CompileNotice(len(src), cache):
            if not units:
                c_file = Path(tmp) / f"{key}.c"
                c_file.write_text(src)
                _run([[cc, *flags, str(c_file), "-o", str(out), "-lm"]], cc)
            else:
                objs, cmds = [], []
                for i, unit in enumerate(units):
                    c_file = Path(tmp) / f"{key}_{i}.c"
                    c_file.write_text(header + unit)
                    objs.append(str(c_file.with_suffix(".o")))
                    cmds.append([cc, *(f for f in flags if f != "-shared"), "-c", str(c_file), "-o", objs[-1]])
                _run(cmds, cc)
                _run([[cc, "-shared", *objs, "-o", str(out), "-lm"]], cc)
        os.replace(out, lib)  # atomic: a concurrent process sees all or nothing


def _run(cmds, cc: str) -> None:
    """Run the compiler commands ``cmds`` side by side; RuntimeError with the last line of the first failure."""
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cmds]
    outs = [p.communicate() for p in procs]
    for p, (_, err) in zip(procs, outs):
        if p.returncode != 0:
            raise RuntimeError(err.strip().splitlines()[-1] if err.strip() else f"{cc} exited with {p.returncode}")
