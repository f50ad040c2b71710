"""The one result type, :class:`RunResult`, and its files (JSON and NPZ, never pickle).

The file formats are documented in ``docs/result.md``.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import status as st
from .constraints import TOL, trajectory_violations
from .exceptions import ResultError, SolverWarning
from .files import write_file
from .objective import coverage_value
from .quadrature import integration_grid
from .result_io import check_fields, load_json, load_npz
from .scenario import Scenario
from .weights import coverage_weights

__all__ = [
    "RunResult",
    "check_result",
    "objective_error",
    "read_result",
    "shape_problems",
    "verify",
]

_ARRAYS = ("states", "positions", "controls", "plan_controls", "objective", "iterations")
#: Arrays a result may lack (files of earlier versions; the weights are not in JSON).
_OPTIONAL = ("target_means", "target_covs")
_LISTS = ("solver_status", "status", "fallback")


@dataclass
class RunResult:
    """Everything one planning run produced.

    Attributes
    ----------
    scenario, strategy, solver, horizon
        What was solved and how.
    states : ndarray (T+1, n, d)
        Pursuer states, row 0 the initial states.
    positions : ndarray (T+1, n, m)
        Pursuer positions ``C s``.
    controls : ndarray (T, n, r)
        Inputs from P2 (the control QP).
    plan_controls : ndarray (T, n, r)
        Inputs found by P1 (they agree with ``controls`` when P2 has a unique answer).
    objective : ndarray (T,)
        ``H_bar_t(p_t)`` for ``t = 1..T`` on the scenario's grid.
    solver_status : list of str
        The solver's own return code of each applied step.
    status : list of str
        The same in pursuit-nlp's vocabulary (:mod:`pursuit_nlp.status`).
    fallback : list of str
        ``""`` when the solver's step was applied, else which feasible fallback was used
        (``iterate_feasible``, ``previous_plan``, ``hold``, ``repair``, ``none_feasible``,
        or ``warm_start``: a ``full`` window kept the greedy plan it started from).
    solved_by : list of str
        The solver whose answer each applied step comes from (``ipopt`` or ``sqpmethod``;
        with ``solver`` ``auto`` either); empty for files of earlier versions.
    iterations : ndarray (T,)
        Solver iterations of each applied step (0 for steps of a ``full`` plan after the first).
    control_residual : float
        ``max |B u_t - (s_t - A s_{t-1})|`` of P2's inputs.
    control_found : bool
        Whether P2's QP was solved.
    timings : dict
        Seconds spent: ``weights_s``, ``build_s``, ``solve_s``, ``control_s``, ``total_s``.
    versions : dict
        Versions of pursuit-nlp, CasADi, NumPy and Python.
    target_means : ndarray (T+1, N, m), optional
        The targets' means at each step (Lemma 2), what the figures draw.
    target_covs : ndarray (T+1, N, m, m), optional
        Their covariances.
    weights : ndarray (T+1, K), optional
        The coverage weights of each step (``result.npz`` holds them, ``result.json`` not).
    violations : dict
        The largest violation of each constraint, as :func:`verify` found it when the result
        was made (empty for a result that was not checked).
    """

    scenario: str
    strategy: str
    solver: str
    horizon: int
    states: np.ndarray
    positions: np.ndarray
    controls: np.ndarray
    plan_controls: np.ndarray
    objective: np.ndarray
    solver_status: list[str]
    status: list[str]
    fallback: list[str]
    iterations: np.ndarray
    control_residual: float = 0.0
    control_found: bool = True
    timings: dict[str, float] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=dict)
    target_means: np.ndarray | None = None
    target_covs: np.ndarray | None = None
    weights: np.ndarray | None = None
    violations: dict[str, float] = field(default_factory=dict)
    solved_by: list[str] = field(default_factory=list)
    state_sizes: list[int] = field(default_factory=list)
    input_sizes: list[int] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        """True unless the result was found to violate a constraint by more than
        :data:`~pursuit_nlp.constraints.TOL` (:attr:`violations`)."""
        return not self.violations or max(self.violations.values()) <= TOL

    @property
    def success(self) -> bool:
        """True when every solve converged, P2 was solved and no constraint is violated."""
        converged = all(s in st.CONVERGED for s in self.status)
        return self.control_found and converged and self.feasible

    @property
    def objective_total(self) -> float:
        """``sum_t H_bar_t(p_t)``."""
        return float(np.sum(self.objective))

    @property
    def failed_steps(self) -> list[int]:
        """Steps (1-based) whose solve did not converge."""
        return [t + 1 for t, s in enumerate(self.status) if s not in st.CONVERGED]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary (arrays as nested lists)."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "strategy": self.strategy,
            "solver": self.solver,
            "horizon": self.horizon,
        }
        for name in _ARRAYS:
            out[name] = np.asarray(getattr(self, name)).tolist()
        if self.state_sizes:  # a mixed fleet: each pursuer's own coordinates, not the padding
            for name, sizes in _RAGGED.items():
                own = getattr(self, sizes)
                out[name] = [[row[i][: own[i]] for i in range(len(own))] for row in out[name]]
            out.update(state_sizes=list(self.state_sizes), input_sizes=list(self.input_sizes))
        for name in _OPTIONAL:
            if getattr(self, name) is not None:
                out[name] = np.asarray(getattr(self, name)).tolist()
        out["objective_total"] = self.objective_total
        for name in _LISTS:
            out[name] = list(getattr(self, name))
        out["solved_by"] = list(self.solved_by)
        out.update(
            success=self.success,
            failed_steps=self.failed_steps,
            control_residual=self.control_residual,
            control_found=self.control_found,
            timings=dict(self.timings),
            versions=dict(self.versions),
            violations=dict(self.violations),
        )
        return out

    def to_json(self, path: str | os.PathLike[str]) -> None:
        """Write ``result.json`` (atomically; standard JSON, non-finite numbers as ``null``)."""
        text = json.dumps(_json_safe(self.to_dict()), allow_nan=False)
        write_file(path, lambda f: f.write(text.encode()))

    def to_npz(self, path: str | os.PathLike[str]) -> None:
        """Write the arrays and metadata to an ``.npz`` file (atomically, no pickle)."""
        arrays = {name: np.asarray(getattr(self, name)) for name in _ARRAYS}
        for name in (*_OPTIONAL, "weights"):
            if getattr(self, name) is not None:
                arrays[name] = np.asarray(getattr(self, name))
        meta = {k: v for k, v in self.to_dict().items() if k not in arrays}
        write_file(path, lambda f: np.savez(f, meta=np.array(json.dumps(meta)), **arrays))  # type: ignore[arg-type]

    @classmethod
    def from_npz(cls, path: str | os.PathLike[str]) -> RunResult:
        """Read a result written by :meth:`to_npz`.

        Raises
        ------
        ResultError
            If the file is not a pursuit-nlp result.
        """
        meta, arrays = load_npz(path, (*_ARRAYS, *_OPTIONAL, "weights"))
        return cls._from_parts(meta, arrays)

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> RunResult:
        """Read a ``result.json`` written by :meth:`to_json`.

        Raises
        ------
        ResultError
            If the file is not a pursuit-nlp result.
        """
        meta = load_json(path)
        arrays = {}
        for name in (*_ARRAYS, *(k for k in _OPTIONAL if k in meta)):
            try:
                arrays[name] = np.array(_padded(meta, name), dtype=float)
            except KeyError:
                raise ResultError(f"not a result file: the field {name!r} is missing") from None
            except (ValueError, TypeError, RecursionError, OverflowError):
                raise ResultError(f"not a result file: {name} is not an array of numbers") from None
        return cls._from_parts(meta, arrays)

    @classmethod
    def _from_parts(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> RunResult:
        check_fields(meta)
        for name in _ARRAYS:
            if name not in arrays:
                raise ResultError(f"not a result file: the array {name!r} is missing")
            if arrays[name].dtype.kind not in "fiub":
                raise ResultError(f"not a result file: {name} is not an array of numbers")
        residual = meta.get("control_residual", 0.0)
        violations = _violations(meta.get("violations", {}))
        try:
            return cls(
                scenario=str(meta["scenario"]),
                strategy=str(meta["strategy"]),
                solver=str(meta["solver"]),
                horizon=int(meta["horizon"]),
                solver_status=[str(s) for s in meta["solver_status"]],
                status=[str(s) for s in meta["status"]],
                fallback=[str(s) for s in meta["fallback"]],
                solved_by=[str(s) for s in meta.get("solved_by", [])],
                control_residual=float("inf") if residual is None else float(residual),
                control_found=bool(meta.get("control_found", True)),
                timings={k: float(v) for k, v in meta.get("timings", {}).items()},
                versions={k: str(v) for k, v in meta.get("versions", {}).items()},
                violations=violations,
                state_sizes=[int(k) for k in meta.get("state_sizes", [])],
                input_sizes=[int(k) for k in meta.get("input_sizes", [])],
                **{k: v for k, v in arrays.items() if k != "iterations"},
                iterations=np.nan_to_num(arrays["iterations"]).astype(int),
            )
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ResultError(f"not a result file: a bad field ({exc})") from None


#: The arrays a mixed fleet's result file holds per pursuer, each at its own size.
_RAGGED = {"states": "state_sizes", "controls": "input_sizes", "plan_controls": "input_sizes"}


def _padded(meta: dict[str, Any], name: str) -> Any:
    """A result file's array ``name``, a mixed fleet's rows padded back with zeros to the
    largest size (as the planner holds them)."""
    value = meta[name]
    if name not in _RAGGED or not meta.get("state_sizes"):
        return value
    try:
        width = max(len(v) for row in value for v in row)
        return [[[*v, *[0.0] * (width - len(v))] for v in row] for row in value]
    except TypeError:
        raise ResultError(f"not a result file: {name} is not an array of numbers") from None


def _violations(value: Any) -> dict[str, float]:
    """The ``violations`` of a result file (``null`` for a violation that was not finite)."""
    numbers = (int, float, type(None))
    if not isinstance(value, dict) or not all(
        isinstance(v, numbers) and not isinstance(v, bool) for v in value.values()
    ):
        raise ResultError("not a result file: violations is not an object of numbers")
    return {str(k): float("inf") if v is None else float(v) for k, v in value.items()}


def _json_safe(value: Any) -> Any:
    """``value`` with NaN and infinities replaced by None (JSON has no such numbers)."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def read_result(path: str | os.PathLike[str]) -> RunResult:
    """A result file, ``result.npz`` or (any other name) ``result.json``.

    Raises
    ------
    ResultError
        If there is no such file, or it is not a pursuit-nlp result.
    """
    file = Path(path)
    if not file.is_file():
        raise ResultError("no such file" if not file.exists() else "is not a file")
    return RunResult.from_npz(file) if file.suffix == ".npz" else RunResult.from_json(file)


def shape_problems(scenario: Scenario, result: RunResult) -> list[str]:
    """Every way the result's arrays and lists do not have the shapes the scenario implies
    (another number of steps, pursuers or dimensions); empty when they all fit."""
    T, n, m = scenario.steps, scenario.n_pursuers, scenario.dim
    d, r = scenario.dynamics.state_dim, scenario.dynamics.input_dim
    want = {
        "states": (T + 1, n, d),
        "positions": (T + 1, n, m),
        "controls": (T, n, r),
        "plan_controls": (T, n, r),
        "objective": (T,),
    }
    out = [
        f"{name} has shape {tuple(np.shape(getattr(result, name)))}, the scenario needs {shape}"
        for name, shape in want.items()
        if np.shape(getattr(result, name)) != shape
    ]
    out += [
        f"{name} has {len(getattr(result, name))} entries, the scenario has {T} steps"
        for name in ("status", "solver_status")
        if len(getattr(result, name)) != T
    ]
    if result.solved_by and len(result.solved_by) != T:  # empty: a file of an earlier version
        out.append(f"solved_by has {len(result.solved_by)} entries, the scenario has {T} steps")
    return out


def verify(scenario: Scenario, result: RunResult) -> dict[str, float]:
    """Re-check a result against its scenario, independently of the planner.

    Returns the largest violation of each constraint (``initial``, ``dynamics``
    of the planned inputs, ``input``, ``region``, ``collision``, ``keep_out`` when the
    region has zones, and ``home`` when pursuers have homes: how far a position is outside
    the box from which its home is still reachable in time, :mod:`pursuit_nlp.homes`), plus
    ``control_dynamics`` and ``control_input`` for P2's inputs and ``positions`` (``C s``
    against the stored positions).  A result is feasible when every value is at most
    :data:`pursuit_nlp.constraints.TOL`; a value that cannot be computed (NaN in the
    result) is reported as ``inf``, so that ``max(verify(...).values())`` is meaningful.

    Raises
    ------
    ResultError
        If the result's arrays do not have the shapes the scenario implies
        (:func:`shape_problems`): such a result is not checked at all.
    """
    problems = shape_problems(scenario, result)
    if problems:
        raise ResultError(problems[0])
    with np.errstate(invalid="ignore", over="ignore"):
        viol = trajectory_violations(scenario, result.states, result.plan_controls)
        ctrl = trajectory_violations(scenario, result.states, result.controls)
        viol["control_dynamics"] = ctrl["dynamics"]
        viol["control_input"] = ctrl["input"]
        viol["positions"] = float(
            np.max(np.abs(scenario.dynamics.position(result.states) - result.positions))
        )
    return {k: (float("inf") if np.isnan(v) else v) for k, v in viol.items()}


def objective_error(scenario: Scenario, result: RunResult) -> float:
    """Largest relative difference between the stored and the recomputed ``H_bar_t(p_t)``,
    recomputed by eq. 8 node by node (not the factorised form the planner reports with)."""
    if not np.all(np.isfinite(result.objective)):
        return float("inf")
    quad = integration_grid(scenario.region, scenario.grid)
    W = coverage_weights(scenario, quad)
    sc = scenario
    H = np.array(
        [
            coverage_value(quad.nodes, W[t], result.positions[t], sc.lambdas, sc.f0s)
            for t in range(1, sc.steps + 1)
        ]
    )
    return float(np.max(np.abs(H - result.objective) / np.maximum(1.0, np.abs(H)), initial=0.0))


def check_result(scenario: Scenario, result: RunResult, stacklevel: int = 2) -> dict[str, float]:
    """Keep :func:`verify`'s violations in ``result`` (so that its ``success`` and its files
    say them) and warn, with a :class:`~pursuit_nlp.exceptions.SolverWarning`, of every one
    beyond :data:`~pursuit_nlp.constraints.TOL`; returns them."""
    result.violations = verify(scenario, result)
    worst = {k: v for k, v in result.violations.items() if not v <= TOL}
    if worst:
        shown = ", ".join(f"{k} {v:.2g}" for k, v in worst.items())
        warnings.warn(
            f"the result violates its constraints by more than {TOL:g}: {shown}",
            SolverWarning,
            stacklevel=stacklevel,
        )
    return result.violations
