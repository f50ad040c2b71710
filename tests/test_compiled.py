"""Compiling generated code (compiled.py): which compiler, and the switch that turns it off."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pursuit_nlp.compiled import build_library, compiler


def test_the_compiler_follows_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """Looked up once per setting, the answer still follows the switch, ``CC`` and ``PATH``
    as they are at each call."""
    monkeypatch.delenv("PURSUIT_NLP_COMPILE", raising=False)
    monkeypatch.delenv("CC", raising=False)
    found = compiler()
    assert found == (shutil.which("cc") or shutil.which("gcc"))
    for off in ("0", "off", "No"):
        monkeypatch.setenv("PURSUIT_NLP_COMPILE", off)
        assert compiler() is None
    monkeypatch.setenv("PURSUIT_NLP_COMPILE", "1")
    assert compiler() == found
    monkeypatch.setenv("CC", "no-such-compiler-here")
    assert compiler() == shutil.which("gcc")
    monkeypatch.setenv("PATH", "/nonexistent")
    assert compiler() is None


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_a_library_is_kept_per_processor_and_flags(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The cached file's name changes with the processor (a cache shared by machines of
    other processors never hands one a library built with ``-march=native`` for another) and
    with the flags; the same inputs find the same file."""
    import pursuit_nlp.compiled as compiled

    monkeypatch.setenv("PURSUIT_NLP_CACHE", str(tmp_path))
    code = b"double twice(double x) { return 2.0 * x; }\n"
    here = build_library(code, "toy", ("-O1",))
    assert here is not None and here == build_library(code, "toy", ("-O1",))
    assert build_library(code, "toy", ("-O2",)) not in (None, here)
    monkeypatch.setattr(compiled, "processor", lambda: "another processor")
    assert build_library(code, "toy", ("-O1",)) not in (None, here)
    assert len(list(tmp_path.glob("toy_*.so"))) == 3


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_the_kernel_builds_without_the_processor_flags_when_the_compiler_refuses_them(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A compiler that rejects the processor's flags (here: a flag no compiler has) still
    gives a kernel, built with the portable flags, whose values are the native one's."""
    import numpy as np

    import pursuit_nlp.patch_coverage as pc

    axes = [np.linspace(-1.0, 1.0, 7), np.linspace(-2.0, 2.0, 9)]
    args = (np.array([[0.1, -0.3], [0.4, 0.5]]), np.linspace(0.0, 1.0, 63), np.array([1.0, 2.0]))
    native = pc.dense_functions(axes, 2)
    assert native is not None
    monkeypatch.setenv("PURSUIT_NLP_CACHE", str(tmp_path))
    monkeypatch.setattr(pc, "NATIVE", ("-mno-such-flag-anywhere",))
    portable = pc.dense_functions(axes, 2)
    assert portable is not None
    assert len(list(tmp_path.glob("coverage_kernel_*.so"))) == 1  # the portable one
    f0 = np.array([0.9, 1.0])
    for a, b in zip(native, portable, strict=True):
        got = [a(args[0].T, args[1], args[2], f0), b(args[0].T, args[1], args[2], f0)]
        x, y = ([np.asarray(v) for v in (g if isinstance(g, tuple) else (g,))] for g in got)
        assert len(x) == len(y)
        for u, v in zip(x, y, strict=True):
            np.testing.assert_allclose(u, v, rtol=1e-13, atol=1e-14)
