"""Compiling generated code (compiled.py): which compiler, and the switch that turns it off."""

from __future__ import annotations

import shutil

import pytest

from pursuit_nlp.compiled import compiler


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
