"""Scenario files: reading, validating and the frozen dataclasses that hold them.

A scenario is read once, checked field by field, and turned into immutable
dataclasses; every later module trusts it.  Each bad value raises a
:class:`~pursuit_nlp.exceptions.ScenarioError` whose message starts with the
field's path (``targets.list[4].w_cov: ...``).  The file format is documented in
``docs/scenario.md``.
"""

from __future__ import annotations

import datetime
import difflib
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .exceptions import ScenarioError

__all__ = [
    "AGGREGATES",
    "MAX_GRID_BYTES",
    "RULES",
    "SOLVERS",
    "STRATEGIES",
    "Grid",
    "Planner",
    "Pursuer",
    "PursuerDynamics",
    "Region",
    "Scenario",
    "Sensing",
    "Target",
    "Tracking",
    "load_scenario",
]

STRATEGIES = ("greedy", "receding", "full")
SOLVERS = ("ipopt", "sqpmethod")
RULES = ("midpoint", "gauss-legendre")
AGGREGATES = ("sum", "union")
#: Gauss-Legendre nodes per cell and axis for ``grid.rule: gauss-legendre``.
GAUSS_LEGENDRE_ORDER = 2
#: Largest memory the integration grid's weights may take (bytes); larger grids are refused.
MAX_GRID_BYTES = 2 * 1024**3
#: Tolerance of the symmetry check (relative to the matrix's largest entry).
_SYM_TOL = 1e-9
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
#: Longest text quoted back in an error message.
_SHOW_MAX = 40
#: Numbers such as ``1e-3`` that YAML 1.1 (PyYAML) reads as strings.
_YAML11_EXP_RE = re.compile(r"[-+]?[0-9]+[eE][-+]?[0-9]+")
_TAG_RE = re.compile(r"constructor for the tag '([^']*)'")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Region:
    """The box ``Q = [lower, upper]`` of dimension ``m`` (1, 2 or 3)."""

    lower: np.ndarray
    upper: np.ndarray

    @property
    def dim(self) -> int:
        """Dimension ``m`` of the region."""
        return int(self.lower.size)

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Whether each point (last axis of length ``m``) lies in Q, up to ``tol``."""
        p = np.asarray(points, dtype=float)
        return np.all((p >= self.lower - tol) & (p <= self.upper + tol), axis=-1)


@dataclass(frozen=True)
class Grid:
    """The integration grid: ``cells`` per axis and the quadrature ``rule``."""

    cells: tuple[int, ...]
    rule: str = "midpoint"

    @property
    def nodes_per_cell(self) -> int:
        """Quadrature nodes per cell and axis."""
        return GAUSS_LEGENDRE_ORDER if self.rule == "gauss-legendre" else 1

    @property
    def n_nodes(self) -> int:
        """Total number of quadrature nodes."""
        # math.prod: exact for any size (np.prod wraps around silently past int64).
        return int(math.prod(self.cells) * self.nodes_per_cell ** len(self.cells))


@dataclass(frozen=True)
class Target:
    """One target of eq. 1, ``x_{t+1} = A x_t + B w_t`` with ``w_t ~ N(w_mean, w_cov)``."""

    x0: np.ndarray
    w_mean: np.ndarray
    w_cov: np.ndarray
    A: np.ndarray
    B: np.ndarray


@dataclass(frozen=True)
class Sensing:
    """The range sensor of eq. 6, ``f(d) = f0 exp(-lambda d^2)``."""

    lam: float
    f0: float = 1.0


@dataclass(frozen=True)
class PursuerDynamics:
    """Pursuer dynamics of eq. 4, ``s_{t+1} = A s_t + B u_t``, ``p = C s``, ``u in [u_lower, u_upper]``."""

    A: np.ndarray
    B: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    C: np.ndarray

    @property
    def state_dim(self) -> int:
        """Dimension of the state ``s``."""
        return int(self.A.shape[0])

    @property
    def input_dim(self) -> int:
        """Dimension ``r`` of the input ``u``."""
        return int(self.B.shape[1])


@dataclass(frozen=True)
class Pursuer:
    """One pursuer: its initial state and its sensor."""

    s0: np.ndarray
    sensing: Sensing


@dataclass(frozen=True)
class Planner:
    """How P1 is solved: the strategy and the solver are independent choices."""

    strategy: str = "greedy"
    horizon: int = 1
    solver: str = "ipopt"
    max_iter: int = 200
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Tracking:
    """The measurement model and belief filter of closed-loop tracking (``tracking:`` section).

    Attributes
    ----------
    measurement_cov
        ``R`` (``m x m``, symmetric PSD): a detection of a target at ``x`` yields
        ``z = x + v`` with ``v ~ N(0, R)``.
    filter
        The belief representation; ``point-mass`` (masses on the integration grid).
    """

    measurement_cov: np.ndarray
    filter: str = "point-mass"


#: Belief representations offered by ``tracking.filter``.
FILTERS = ("point-mass",)

#: ``tracking.measurement_cov`` when the section or the key is left out: ``R = 0.01 I``.
DEFAULT_MEASUREMENT_VAR = 0.01


@dataclass(frozen=True)
class Scenario:
    """A whole validated scenario (SPEC section 2)."""

    name: str
    region: Region
    steps: int
    grid: Grid
    targets: tuple[Target, ...]
    dynamics: PursuerDynamics
    pursuers: tuple[Pursuer, ...]
    collision_radius: float
    aggregate: str = "sum"
    planner: Planner = field(default_factory=Planner)
    control_weight: np.ndarray = field(default_factory=lambda: _frozen(np.eye(1)))
    seed: int = 0
    description: str = ""
    source: str | None = None
    tracking: Tracking | None = None

    @property
    def dim(self) -> int:
        """Dimension ``m`` of the region and of positions."""
        return self.region.dim

    @property
    def n_pursuers(self) -> int:
        """Number of pursuers ``n``."""
        return len(self.pursuers)

    @property
    def n_targets(self) -> int:
        """Number of targets ``N``."""
        return len(self.targets)

    @property
    def lambdas(self) -> np.ndarray:
        """Sensing decay rates, one per pursuer."""
        return np.array([p.sensing.lam for p in self.pursuers])

    @property
    def f0s(self) -> np.ndarray:
        """Sensing peak probabilities, one per pursuer."""
        return np.array([p.sensing.f0 for p in self.pursuers])

    @property
    def initial_states(self) -> np.ndarray:
        """Initial pursuer states, shape ``(n, state_dim)``."""
        return np.array([p.s0 for p in self.pursuers])

    @property
    def initial_positions(self) -> np.ndarray:
        """Initial pursuer positions ``C s0``, shape ``(n, m)``."""
        return self.initial_states @ self.dynamics.C.T

    def with_planner(self, **changes: Any) -> Scenario:
        """A copy with some planner settings changed, validated like the file's."""
        data = {
            "strategy": self.planner.strategy,
            "horizon": self.planner.horizon,
            "solver": self.planner.solver,
            "max_iter": self.planner.max_iter,
            "options": dict(self.planner.options),
        }
        data.update({k: v for k, v in changes.items() if v is not None})
        return replace(self, planner=_planner(data, self.steps))

    def with_targets(self, targets: tuple[Target, ...]) -> Scenario:
        """A copy with another list of targets (for the benchmarks and studies)."""
        if not targets:
            raise ScenarioError("targets.list", "must hold at least one target")
        return replace(self, targets=tuple(targets))

    def with_pursuers(self, pursuers: tuple[Pursuer, ...]) -> Scenario:
        """A copy with another list of pursuers, re-checked for region and spacing."""
        if not pursuers:
            raise ScenarioError("pursuers.list", "must hold at least one pursuer")
        sc = replace(self, pursuers=tuple(pursuers))
        _check_start(sc)
        return sc


# ---------------------------------------------------------------------------
# Reading


def load_scenario(source: str | os.PathLike[str] | Mapping[str, Any]) -> Scenario:
    """Read and validate a scenario.

    Parameters
    ----------
    source
        Path of a YAML file (read with ``yaml.safe_load``), or an already parsed mapping.
        Anything else (a list, ``None``, ...) is a ``ScenarioError`` like a file holding it.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        If the file cannot be read or parsed, or any value is invalid; the message
        names the field by its path.
    """
    path: str | None = None
    if isinstance(source, Mapping):
        data: Any = source
    elif isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        data = _read_yaml(path)
    else:
        raise ScenarioError(
            "",
            f"the scenario must be a mapping of keys to values (or a file path), not {_kind(source)}",
        )
    if not isinstance(data, Mapping):
        kind = "nothing (the file is empty)" if data is None else _kind(data)
        raise ScenarioError("", f"the scenario must be a mapping of keys to values, not {kind}")
    default_name = Path(path).stem if path else "scenario"
    return _scenario(data, default_name, path)


def _read_yaml(path: str) -> Any:
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise ScenarioError("", "no such file") from None
    except IsADirectoryError:
        raise ScenarioError("", "is a directory, not a scenario file") from None
    except OSError as exc:
        raise ScenarioError("", f"cannot be read ({exc.strerror})") from None
    if b"\x00" in raw:
        raise ScenarioError("", "is not a text file (it contains NUL bytes)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError("", "is not a UTF-8 text file") from None
    try:
        return yaml.safe_load(text)
    except yaml.constructor.ConstructorError as exc:
        where = _where(exc, column=False)
        tag = _TAG_RE.search(exc.problem or "")
        if tag is not None:
            shown = re.sub(r"^tag:yaml\.org,2002:", "!!", tag.group(1))
            raise ScenarioError(
                "", f"{where}YAML tag {shown} not allowed (only plain YAML is read)"
            ) from None
        raise ScenarioError(
            "", f"YAML error: {where}{_one_line(exc.problem or str(exc))}"
        ) from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        raise ScenarioError(
            "", f"YAML syntax error: line {line}: {_one_line(str(exc).splitlines()[0])}"
        ) from None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError("", f"YAML syntax error: {_where(exc)}{_one_line(problem)}") from None
    except (ValueError, TypeError, LookupError, AttributeError):
        # PyYAML's own constructors fail like this on explicit tags such as ``!!int abc``,
        # ``!!float x``, ``!!bool maybe`` or ``!!timestamp foo``, and on integers that
        # Python refuses to convert (more than 4300 digits).
        raise ScenarioError(
            "",
            "YAML error: a value cannot be converted (a number of more than 4300 digits, "
            "or a value that does not fit its tag such as !!int, !!float, !!bool or !!timestamp)",
        ) from None
    except RecursionError:
        raise ScenarioError("", "YAML error: the document is nested too deeply") from None


def _where(exc: yaml.YAMLError, column: bool = True) -> str:
    """``"line L, column C: "`` of a PyYAML error, or ``""`` when it has no position."""
    mark = getattr(exc, "problem_mark", None)
    if mark is None:
        return ""
    return (
        f"line {mark.line + 1}, column {mark.column + 1}: " if column else f"line {mark.line + 1}: "
    )


def _one_line(text: str) -> str:
    """Text on one line, its runs of white space collapsed."""
    return " ".join(str(text).split())


# ---------------------------------------------------------------------------
# Field readers: each takes the raw value and its path, and returns a checked value.


def _keys(
    data: Any, path: str, required: tuple[str, ...], optional: tuple[str, ...]
) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ScenarioError(path, f"must be a mapping, not {_kind(data)}")
    valid = required + optional
    for key in data:
        if not isinstance(key, str):
            what = "keys" if path else "top-level keys"
            raise ScenarioError(path, f"{what} must be strings, not {_show(key)}")
        if key not in valid:
            listed = ", ".join(sorted(valid)) if valid else "none"
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ScenarioError(
                _join(path, _one_line(key)[:_SHOW_MAX]), f"unknown key ({hint}valid keys: {listed})"
            )
    for key in required:
        if key not in data:
            raise ScenarioError(_join(path, key), "is required")
    return data


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _kind(value: Any) -> str:
    """What a value is, in words (``"a string"``, ``"a list"``, ``"null"``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (bytes, bytearray)):
        return "binary data"
    if isinstance(value, (datetime.date, datetime.datetime)):
        return "a date"
    return type(value).__name__


def _show(value: Any) -> str:
    """A value quoted back in a message: scalars as written (shortened), others by kind."""
    if isinstance(value, str):
        text = value if len(value) <= _SHOW_MAX else value[: _SHOW_MAX - 3] + "..."
        return repr(text)
    if isinstance(value, bool) or value is None:
        return _kind(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        digits = _digits(value)
        return str(value) if digits <= _SHOW_MAX else f"an integer of {digits} digits"
    return _kind(value)


def _digits(n: int) -> int:
    """Decimal digits of ``n`` without ``str(n)``, which Python refuses past 4300 digits."""
    n = abs(n)
    if n < 10**_SHOW_MAX:
        return len(str(n))
    estimate = int(n.bit_length() * math.log10(2))  # the digit count is estimate or estimate + 1
    return estimate + 1 if n >= 10**estimate else estimate


def _number(value: Any, path: str) -> float:
    if isinstance(value, str) and _looks_numeric(value):
        if _YAML11_EXP_RE.fullmatch(value.strip()):
            hint = "YAML reads an exponent without a '.', such as 1e-3, as text: write 1.0e-3"
        else:
            hint = "remove the quotes"
        raise ScenarioError(path, f"must be a number, not the string {_show(value)} ({hint})")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(path, f"must be a number, not {_kind(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise ScenarioError(path, f"must be finite, not {_show(value)}") from None
    if not math.isfinite(x):
        raise ScenarioError(path, f"must be finite, not {x}")
    return x


def _looks_numeric(text: str) -> bool:
    """Whether a string spells a finite number (the user quoted it, or YAML 1.1 read it as text)."""
    try:
        x = float(text)
    except ValueError:
        return False
    return math.isfinite(x)


def _integer(value: Any, path: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        shown = _show(value) if isinstance(value, float) else _kind(value)
        raise ScenarioError(path, f"must be an integer, not {shown}")
    if value < minimum:
        raise ScenarioError(path, f"must be at least {minimum}, not {_show(value)}")
    return int(value)


def _choice(value: Any, path: str, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ScenarioError(path, f"must be one of {', '.join(choices)}, not {_show(value)}")
    return value


def _vector(value: Any, path: str, length: int | None = None, why: str = "") -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(path, f"must be a list of numbers, not {_kind(value)}")
    if not value:
        raise ScenarioError(path, "must not be empty")
    v = np.array([_number(x, f"{path}[{i}]") for i, x in enumerate(value)])
    if length is not None and v.size != length:
        because = f" ({why})" if why else ""
        raise ScenarioError(path, f"must have length {length}{because}, not {v.size}")
    return _frozen(v)


def _matrix(
    value: Any, path: str, shape: tuple[int | None, int | None] = (None, None), why: str = ""
) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(path, f"must be a matrix (a list of rows), not {_kind(value)}")
    if not value:
        raise ScenarioError(path, "must not be empty")
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, (list, tuple)):
            raise ScenarioError(
                f"{path}[{i}]", f"must be a row (a list of numbers), not {_kind(row)}"
            )
        if not row:
            raise ScenarioError(f"{path}[{i}]", "must not be empty")
        rows.append([_number(x, f"{path}[{i}][{j}]") for j, x in enumerate(row)])
        if len(rows[i]) != len(rows[0]):
            raise ScenarioError(
                f"{path}[{i}]",
                f"has {len(rows[i])} entries but row 0 has {len(rows[0])} (rows must be of one length)",
            )
    M = np.array(rows)
    because = f" ({why})" if why else ""
    n_rows, n_cols = shape
    if n_cols is None and n_rows is not None and M.shape[0] != n_rows:
        raise ScenarioError(path, f"must have {n_rows} rows{because}, not {M.shape[0]}")
    want = tuple(M.shape[k] if s is None else s for k, s in enumerate(shape))
    if M.shape != want:
        raise ScenarioError(
            path, f"must be {want[0]} x {want[1]}{because}, not {M.shape[0]} x {M.shape[1]}"
        )
    return _frozen(M)


def _psd(value: Any, path: str, size: int, why: str = "") -> np.ndarray:
    M = _matrix(value, path, (size, size), why)
    # Work on M / scale: its entries lie in [-1, 1], so nothing overflows however large M is.
    scale = max(1.0, float(np.max(np.abs(M))))
    S = M / scale
    if not np.allclose(S, S.T, rtol=0.0, atol=_SYM_TOL):
        i, j = np.unravel_index(int(np.argmax(np.abs(S - S.T))), S.shape)
        raise ScenarioError(
            path, f"not symmetric (entry [{i}][{j}] is {M[i, j]:g} but [{j}][{i}] is {M[j, i]:g})"
        )
    S = 0.5 * (S + S.T)
    try:
        eig = np.linalg.eigvalsh(S)
    except np.linalg.LinAlgError:
        raise ScenarioError(path, "eigenvalues cannot be computed") from None
    if eig[0] < -1e-9:
        shown = ", ".join(f"{e * scale:.3g}" for e in eig)
        raise ScenarioError(path, f"not positive semidefinite (eigenvalues {shown})")
    return _frozen(0.5 * M + 0.5 * M.T)


# ---------------------------------------------------------------------------
# Sections


def _scenario(data: Mapping[str, Any], default_name: str, source: str | None) -> Scenario:
    data = _keys(
        data,
        "",
        ("region", "steps", "grid", "targets", "pursuers"),
        ("name", "description", "aggregate", "planner", "control", "seed", "tracking"),
    )
    name = data.get("name", default_name)
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        rule = "a word of letters, digits, '.', '_' or '-' (it names the output folder)"
        if "name" not in data:
            raise ScenarioError(
                "name",
                f"is not given, and the file name {_show(name)} cannot stand in for it: set name to {rule}",
            )
        raise ScenarioError("name", f"must be {rule}, not {_show(name)}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError("description", f"must be a string, not {_kind(description)}")
    region = _region(data["region"])
    m = region.dim
    steps = _integer(data["steps"], "steps", 1)
    grid = _grid(data["grid"], m, steps)
    aggregate = _choice(data.get("aggregate", "sum"), "aggregate", AGGREGATES)
    targets = _targets(data["targets"], m)
    dynamics, pursuers, radius = _pursuers(data["pursuers"], m)
    planner = _planner(data.get("planner", {}), steps)
    weight = _control(data.get("control", {}), dynamics.input_dim)
    seed = _integer(data.get("seed", 0), "seed", 0)
    tracking = _tracking(data["tracking"], m) if "tracking" in data else None
    sc = Scenario(
        name=name,
        description=description,
        region=region,
        steps=steps,
        grid=grid,
        aggregate=aggregate,
        targets=targets,
        dynamics=dynamics,
        pursuers=pursuers,
        collision_radius=radius,
        planner=planner,
        control_weight=weight,
        seed=seed,
        source=source,
        tracking=tracking,
    )
    _check_start(sc)
    return sc


def _region(data: Any) -> Region:
    data = _keys(data, "region", ("lower", "upper"), ())
    lower = _vector(data["lower"], "region.lower")
    if lower.size > 3:
        raise ScenarioError("region.lower", f"the region has dimension 1, 2 or 3, not {lower.size}")
    upper = _vector(data["upper"], "region.upper", lower.size, "the length of region.lower")
    bad = np.flatnonzero(upper <= lower)
    if bad.size:
        i = int(bad[0])
        raise ScenarioError(
            f"region.upper[{i}]", f"must exceed region.lower[{i}] ({upper[i]:g} <= {lower[i]:g})"
        )
    return Region(lower, upper)


def _grid(data: Any, m: int, steps: int) -> Grid:
    data = _keys(data, "grid", ("cells",), ("rule",))
    cells = data["cells"]
    if isinstance(cells, int) and not isinstance(cells, bool):
        counts = (_integer(cells, "grid.cells", 1),) * m
    else:
        if not isinstance(cells, (list, tuple)):
            raise ScenarioError("grid.cells", f"must be a list of {m} integers, not {_kind(cells)}")
        if len(cells) != m:
            raise ScenarioError(
                "grid.cells", f"must have one entry per dimension ({m}), not {len(cells)}"
            )
        counts = tuple(_integer(c, f"grid.cells[{i}]", 1) for i, c in enumerate(cells))
    grid = Grid(counts, _choice(data.get("rule", "midpoint"), "grid.rule", RULES))
    need = 8 * grid.n_nodes * (steps + m + 4)  # exact integers: no overflow, nothing allocated
    if need > MAX_GRID_BYTES:
        gib = f"{need / 1024**3:.1f}" if need < 10**18 else _big(need // 1024**3)
        raise ScenarioError(
            "grid.cells",
            f"{_big(grid.n_nodes)} nodes over {_big(steps)} steps need about {gib} GiB "
            f"(limit {MAX_GRID_BYTES / 1024**3:.0f} GiB); use fewer cells or steps",
        )
    return grid


def _big(n: int) -> str:
    """A count for a message: ``1,234,567``, or ``1e+42`` past fifteen digits."""
    return f"{n:,}" if n < 10**15 else f"1e+{_digits(n) - 1}"


def _targets(data: Any, m: int) -> tuple[Target, ...]:
    data = _keys(data, "targets", ("list",), ("dynamics",))
    default_A: np.ndarray = _frozen(np.eye(m))
    default_B: np.ndarray | None = None
    if "dynamics" in data:
        dyn = _keys(data["dynamics"], "targets.dynamics", (), ("A", "B"))
        if "A" in dyn:
            default_A = _matrix(dyn["A"], "targets.dynamics.A", (m, m), "the region's dimension")
        if "B" in dyn:
            default_B = _matrix(dyn["B"], "targets.dynamics.B", (m, None), "the region's dimension")
    items = data["list"]
    if not isinstance(items, list) or not items:
        got = "an empty list" if isinstance(items, list) else _kind(items)
        raise ScenarioError("targets.list", f"must be a non-empty list of targets, not {got}")
    targets = []
    for i, item in enumerate(items):
        path = f"targets.list[{i}]"
        item = _keys(item, path, ("x0", "w_mean", "w_cov"), ("A", "B"))
        A = (
            _matrix(item["A"], f"{path}.A", (m, m), "the region's dimension")
            if "A" in item
            else default_A
        )
        if "B" in item:
            B = _matrix(item["B"], f"{path}.B", (m, None), "the region's dimension")
        elif default_B is not None:
            B = default_B
        else:
            raise ScenarioError(f"{path}.B", "is required when targets.dynamics.B is not given")
        p = B.shape[1]
        x0 = _vector(item["x0"], f"{path}.x0", m, "the region's dimension")
        w_mean = _vector(item["w_mean"], f"{path}.w_mean", p, "the columns of B")
        w_cov = _psd(item["w_cov"], f"{path}.w_cov", p, "the columns of B")
        targets.append(Target(x0=x0, w_mean=w_mean, w_cov=w_cov, A=A, B=B))
    return tuple(targets)


def _sensing(data: Any, path: str, default: Sensing | None) -> Sensing:
    data = _keys(data, path, (), ("lambda", "f0"))
    if "lambda" in data:
        lam = _number(data["lambda"], f"{path}.lambda")
        if lam <= 0:
            raise ScenarioError(f"{path}.lambda", f"must be positive, not {lam:g}")
    elif default is not None:
        lam = default.lam
    else:
        raise ScenarioError(f"{path}.lambda", "is required")
    f0 = _number(data["f0"], f"{path}.f0") if "f0" in data else (default.f0 if default else 1.0)
    if not 0.0 < f0 <= 1.0:
        raise ScenarioError(f"{path}.f0", f"must lie in (0, 1], not {f0:g}")
    return Sensing(lam, f0)


def _pursuers(data: Any, m: int) -> tuple[PursuerDynamics, tuple[Pursuer, ...], float]:
    data = _keys(data, "pursuers", ("dynamics", "list"), ("sensing", "collision_radius"))
    dyn = _keys(
        data["dynamics"], "pursuers.dynamics", ("A", "B", "u_lower", "u_upper"), ("position",)
    )
    A = _matrix(dyn["A"], "pursuers.dynamics.A")
    d = A.shape[0]
    if A.shape[1] != d:
        raise ScenarioError(
            "pursuers.dynamics.A", f"must be square, not {A.shape[0]} x {A.shape[1]}"
        )
    B = _matrix(dyn["B"], "pursuers.dynamics.B", (d, None), "the rows of A")
    r = B.shape[1]
    lo = _vector(dyn["u_lower"], "pursuers.dynamics.u_lower", r, "the columns of B")
    hi = _vector(dyn["u_upper"], "pursuers.dynamics.u_upper", r, "the columns of B")
    bad = np.flatnonzero(hi < lo)
    if bad.size:
        i = int(bad[0])
        raise ScenarioError(
            f"pursuers.dynamics.u_upper[{i}]",
            f"must not be below u_lower[{i}] ({hi[i]:g} < {lo[i]:g})",
        )
    if dyn.get("position") is None:
        if d != m:
            raise ScenarioError(
                "pursuers.dynamics.position",
                f"is required when the state dimension ({d}) differs from the region's ({m})",
            )
        C = _frozen(np.eye(m))
    else:
        C = _matrix(
            dyn["position"],
            "pursuers.dynamics.position",
            (m, d),
            "region dimension x state dimension",
        )
    dynamics = PursuerDynamics(A=A, B=B, u_lower=lo, u_upper=hi, C=C)
    default = _sensing(data["sensing"], "pursuers.sensing", None) if "sensing" in data else None
    radius = _number(data.get("collision_radius", 0.0), "pursuers.collision_radius")
    if radius < 0:
        raise ScenarioError("pursuers.collision_radius", f"must be at least 0, not {radius:g}")
    items = data["list"]
    if not isinstance(items, list) or not items:
        got = "an empty list" if isinstance(items, list) else _kind(items)
        raise ScenarioError("pursuers.list", f"must be a non-empty list of pursuers, not {got}")
    pursuers = []
    for i, item in enumerate(items):
        path = f"pursuers.list[{i}]"
        item = _keys(item, path, ("s0",), ("sensing",))
        s0 = _vector(item["s0"], f"{path}.s0", d, "the state dimension")
        if "sensing" in item:
            sensing = _sensing(item["sensing"], f"{path}.sensing", default)
        elif default is not None:
            sensing = default
        else:
            raise ScenarioError(f"{path}.sensing", "is required when pursuers.sensing is not given")
        pursuers.append(Pursuer(s0=s0, sensing=sensing))
    return dynamics, tuple(pursuers), radius


def _check_start(sc: Scenario) -> None:
    """Initial positions must lie in Q and keep the collision radius (a planned
    trajectory could not otherwise satisfy the constraints from the start)."""
    with np.errstate(
        over="ignore", invalid="ignore"
    ):  # huge finite entries give inf or nan: outside
        pos = sc.initial_positions
    for i, p in enumerate(pos):
        if not sc.region.contains(p, tol=1e-12):
            shown = ", ".join(f"{x:g}" for x in p)
            raise ScenarioError(
                f"pursuers.list[{i}].s0", f"starts outside the region (position {shown})"
            )
    r = sc.collision_radius
    for i in range(len(pos)):
        for j in range(i):
            with np.errstate(over="ignore"):
                dist = float(np.linalg.norm(pos[i] - pos[j]))
            if dist < r - 1e-12:
                raise ScenarioError(
                    f"pursuers.list[{i}].s0",
                    f"starts {dist:.3g} from pursuer {j}, closer than collision_radius {r:g}",
                )


def _planner(data: Any, steps: int) -> Planner:
    data = {} if data is None else data  # an empty section means the defaults
    data = _keys(data, "planner", (), ("strategy", "horizon", "solver", "max_iter", "options"))
    strategy = _choice(data.get("strategy", "greedy"), "planner.strategy", STRATEGIES)
    horizon = _integer(data.get("horizon", 1), "planner.horizon", 1)
    if horizon > steps:
        raise ScenarioError(
            "planner.horizon", f"must not exceed steps ({steps}), not {_show(horizon)}"
        )
    solver = _choice(data.get("solver", "ipopt"), "planner.solver", SOLVERS)
    max_iter = _integer(data.get("max_iter", 200), "planner.max_iter", 1)
    options = data.get("options", {})
    if options is None:
        options = {}
    if not isinstance(options, Mapping):
        raise ScenarioError(
            "planner.options", f"must be a mapping of option names to values, not {_kind(options)}"
        )
    for key in options:
        if not isinstance(key, str):
            raise ScenarioError(
                "planner.options", f"option names must be strings, not {_show(key)}"
            )
    return Planner(strategy, horizon, solver, max_iter, dict(options))


def _control(data: Any, r: int) -> np.ndarray:
    data = {} if data is None else data  # an empty section means the defaults
    data = _keys(data, "control", (), ("weight",))
    w = data.get("weight", 1.0)
    if isinstance(w, (list, tuple)):
        W = _psd(w, "control.weight", r, "the input dimension")
    else:
        x = _number(w, "control.weight")
        if x < 0:
            raise ScenarioError("control.weight", f"must be at least 0, not {x:g}")
        W = _frozen(x * np.eye(r))
    return W


def _tracking(data: Any, m: int) -> Tracking:
    data = {} if data is None else data  # an empty section means the defaults
    data = _keys(data, "tracking", (), ("measurement_cov", "filter"))
    if "measurement_cov" in data:
        R = _psd(data["measurement_cov"], "tracking.measurement_cov", m, "the region's dimension")
    else:
        R = _frozen(DEFAULT_MEASUREMENT_VAR * np.eye(m))
    kind = _choice(data.get("filter", "point-mass"), "tracking.filter", FILTERS)
    return Tracking(R, kind)
