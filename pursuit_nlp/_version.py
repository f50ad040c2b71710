"""The installed version of pursuit-nlp, and those of the software it solves with."""

from __future__ import annotations

import platform
import re
from importlib import util
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

try:
    __version__ = version("pursuit-nlp")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"


def installed_version(package: str) -> str:
    """The installed version of ``package``, from its metadata (nothing is imported)."""
    try:
        return version(package)
    except PackageNotFoundError:
        return "not installed"


def ipopt_version() -> str:
    """The version of the IPOPT library inside CasADi's package, read from its file name
    (without loading CasADi)."""
    spec = util.find_spec("casadi")
    if spec is None or spec.origin is None:
        return "not installed"
    for lib in sorted(Path(spec.origin).parent.glob("libipopt*")):
        found = re.search(r"ipopt[^0-9]*(\d+\.\d+\.\d+)", lib.name)
        if found:
            return found.group(1)
    return "unknown"


def describe_versions() -> str:
    """One line: pursuit-nlp and the versions of CasADi, IPOPT, OSQP, NumPy and Python."""
    parts = [
        f"CasADi {installed_version('casadi')}",
        f"IPOPT {ipopt_version()}",
        f"OSQP {installed_version('osqp')}",
        f"NumPy {installed_version('numpy')}",
        f"Python {platform.python_version()}",
    ]
    return f"pursuit-nlp {__version__} ({', '.join(parts)})"
