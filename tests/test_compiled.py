"""Compiling generated code (compiled.py): which compiler, and the switch that turns it off."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from references import outputs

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
def test_a_library_for_the_processor_is_kept_per_processor(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The cached file's name changes with the flags, and a library built for the processor
    (``native``) with what the compiler makes of ``-march=native`` there: a cache shared by
    machines of other processors never hands one a library with instructions it lacks.  A
    portable library does not depend on it.  The same inputs find the same file."""
    import pursuit_nlp.compiled as compiled

    if compiled.native_target(compiler()) is None:
        pytest.skip("this compiler refuses -march=native")
    monkeypatch.setenv("PURSUIT_NLP_CACHE", str(tmp_path))
    code = b"double twice(double x) { return 2.0 * x; }\n"
    portable = build_library(code, "toy", ("-O1",))
    here = build_library(code, "toy", ("-O1",), native=True)
    assert None not in (portable, here) and portable != here
    assert here == build_library(code, "toy", ("-O1",), native=True)
    assert build_library(code, "toy", ("-O2",)) not in (None, portable)
    monkeypatch.setattr(compiled, "native_target", lambda cc: "another processor")
    elsewhere = build_library(code, "toy", ("-O1",), native=True)
    assert elsewhere not in (None, here)
    assert build_library(code, "toy", ("-O1",)) == portable
    assert len(list(tmp_path.glob("toy_*.so"))) == 4


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_the_kernel_is_portable_when_the_compiler_refuses_the_processor_flag(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A compiler that refuses ``-march=native`` (here: a flag no compiler has in its place)
    is asked once, nothing is built with it, and the kernel is built with the portable
    flags, with the processor build's values (to rounding: the sums' order differs)."""
    import numpy as np

    import pursuit_nlp.compiled as compiled
    import pursuit_nlp.patch_coverage as pc

    axes = [np.linspace(-1.0, 1.0, 7), np.linspace(-2.0, 2.0, 9)]
    P, W, lam = np.array([[0.1, -0.3], [0.4, 0.5]]).T, np.linspace(0.0, 1.0, 63), [1.0, 2.0]
    f0 = np.array([0.9, 1.0])
    monkeypatch.setenv("PURSUIT_NLP_CACHE", str(tmp_path / "native"))
    native = pc.dense_functions(axes, 2)
    assert native is not None
    monkeypatch.setenv("PURSUIT_NLP_CACHE", str(tmp_path / "portable"))
    compiled.native_target.cache_clear()
    monkeypatch.setattr(compiled, "NATIVE", ("-mno-such-flag-anywhere",))
    try:
        portable = pc.dense_functions(axes, 2)
        assert compiled.native_target(compiler()) is None
    finally:
        compiled.native_target.cache_clear()
    assert portable is not None
    assert len(list((tmp_path / "portable").glob("coverage_kernel_*.so"))) == 1
    for a, b in zip(native, portable, strict=True):
        for u, v in zip(outputs(a, P, W, lam, f0), outputs(b, P, W, lam, f0), strict=True):
            np.testing.assert_allclose(u, v, rtol=1e-13, atol=1e-14)
