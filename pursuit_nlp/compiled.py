"""Compile CasADi functions to C once and keep the shared library on disk.

CasADi's virtual machine evaluates the coverage objective node by node; the same
functions as generated C run several times faster.  :func:`compile_functions`
generates C for a set of functions, compiles it with the system's C compiler into a
cache folder keyed by a hash of the code, the flags and CasADi's version (so a problem
of the same shape is compiled once per machine), and returns the compiled functions.
A library built for this machine's processor (:data:`NATIVE`) is keyed by what the
compiler makes of it here, so a cache shared by machines never hands one another's.
Without a compiler, or with ``PURSUIT_NLP_COMPILE=0``, the functions are returned
unchanged and no library is built: compiled code is never required.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

__all__ = [
    "FLAGS",
    "NATIVE",
    "build_library",
    "cache_dir",
    "compile_functions",
    "compiler",
    "native_target",
]

#: Compiler flags of the generated code: calls about as fast as -O3's at -O1's compile time, on
#: fig4's objective (``python -m benchmarks.kernel_flags``; there the vectoriser adds little).
FLAGS = ("-O1", "-ftree-vectorize")


def cache_dir() -> Path:
    """Where compiled libraries are kept (``$PURSUIT_NLP_CACHE``, else ``~/.cache/pursuit-nlp``)."""
    env = os.environ.get("PURSUIT_NLP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pursuit-nlp"


def compiler() -> str | None:
    """The C compiler to use, or None when compiling is off or impossible."""
    env = os.environ
    return _find_compiler(env.get("PURSUIT_NLP_COMPILE", "1"), env.get("CC", "cc"), env.get("PATH"))


@functools.lru_cache(maxsize=8)
def _find_compiler(switch: str, cc: str, path: str | None) -> str | None:
    """The compiler for these settings (looked up once: every NLP key names it)."""
    if switch.strip().lower() in ("0", "false", "no", "off"):
        return None
    return shutil.which(cc, path=path) or shutil.which("gcc", path=path)


#: What ``build_library(..., native=True)`` adds: the instructions of this machine's processor.
NATIVE = ("-march=native",)


@functools.lru_cache(maxsize=8)
def native_target(cc: str) -> str | None:
    """What :data:`NATIVE` means to compiler ``cc`` on this machine: the macros it predefines
    with it (the instruction sets, the processor's model, the compiler's version), or None
    when it refuses the flag.  Asked once per compiler and process (about 10 ms)."""
    try:
        out = subprocess.run(
            [cc, *NATIVE, "-E", "-dM", "-x", "c", os.devnull],
            check=True,
            capture_output=True,
            text=True,
            timeout=60,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return "\n".join(sorted(out.stdout.splitlines()))


def build_library(
    code: bytes, prefix: str, flags: tuple[str, ...], native: bool = False
) -> Path | None:
    """The shared library compiled from C source ``code``, kept in :func:`cache_dir`.

    The file is keyed by a hash of the code, the flags and CasADi's version, so the same
    source is compiled once per machine.  ``native``: built with :data:`NATIVE` too, and
    keyed by what the compiler makes of it here (:func:`native_target`), so that a cache
    shared by machines never hands one a library with instructions it lacks.  Returns None
    (nothing written) when compiling is off or impossible, the compiler refuses
    :data:`NATIVE` (for ``native``), or the compiler fails.
    """
    cc = compiler()
    if cc is None:
        return None
    target = native_target(cc) if native else ""
    if target is None:
        return None
    flags = (*flags, *NATIVE) if native else flags
    try:
        key = hashlib.sha256(
            code
            + " ".join(flags).encode()
            + str(getattr(ca, "__version__", "")).encode()
            + target.encode()
        )
        folder = cache_dir()
        lib = folder / f"{prefix}_{key.hexdigest()[:20]}.so"
        if lib.exists():
            return lib
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp) / f"{prefix}.c"
            src.write_bytes(code)
            part = Path(tmp) / "lib.so"
            subprocess.run(
                [cc, *flags, "-fPIC", "-shared", str(src), "-o", str(part), "-lm"],
                check=True,
                capture_output=True,
                timeout=300,
            )
            staged = folder / f".{lib.name}.{os.getpid()}.part"
            shutil.copyfile(part, staged)
            os.replace(staged, lib)  # atomic: concurrent runs never load half a library
        return lib
    except (OSError, subprocess.SubprocessError):
        return None


def compile_functions(functions: list[ca.Function], prefix: str) -> tuple[list[ca.Function], bool]:
    """Compiled versions of ``functions`` (same names and signatures), and whether it worked.

    Any failure (no compiler, a compiler error, an unwritable cache) falls back to the
    functions as given.
    """
    if compiler() is None:
        return functions, False
    try:
        gen = ca.CodeGenerator(f"{prefix}.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        with tempfile.TemporaryDirectory() as tmp:
            gen.generate(str(tmp) + os.sep)
            code = (Path(tmp) / f"{prefix}.c").read_bytes()
        lib = build_library(code, prefix, FLAGS)
        if lib is None:
            return functions, False
        return [ca.external(f.name(), str(lib)) for f in functions], True
    except (OSError, RuntimeError):
        return functions, False
