"""Reading a scenario: from a YAML file or a mapping to a validated :class:`~pursuit_nlp.scenario.Scenario`.

Each section of the file has its reader here, built from the value readers of
:mod:`pursuit_nlp.fields`; every bad value raises a
:class:`~pursuit_nlp.exceptions.ScenarioError` whose message starts with the field's
path (``targets.list[4].w_cov: ...``).  :func:`with_planner`, :func:`with_targets` and
:func:`with_pursuers` make changed copies, checked by the same rules as the file.
The file format is documented in ``docs/scenario.md``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ScenarioError
from .fields import (
    big,
    choice,
    integer,
    kind,
    mapping,
    matrix,
    number,
    psd,
    show,
    vector,
)
from .fleet import check_start, pursuers_section
from .keep_out import keep_out_section
from .limits import MAX_STEPS, check_limits
from .map_files import maps_section
from .mixed import MixedDynamics
from .planner_options import check_options
from .reading import read_yaml
from .scenario import (
    AGGREGATES,
    COVERAGES,
    DEFAULT_MEASUREMENT_VAR,
    FILTERS,
    MAX_GRID_BYTES,
    RULES,
    SOLVERS,
    STRATEGIES,
    Grid,
    Planner,
    PriorMap,
    Pursuer,
    PursuerDynamics,
    Region,
    Scenario,
    Target,
    Tracking,
)
from .values import freeze, frozen_array, thaw

__all__ = [
    "load_scenario",
    "planner_section",
    "with_planner",
    "with_pursuers",
    "with_targets",
]

_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
#: Longest scenario name: it names the output folder, and its staging folder next to it.
MAX_NAME = 100
#: Most iterations a solve may be given (the solvers count them in a C int; no window
#: that needs more converges).
MAX_ITER = 1_000_000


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
        data = read_yaml(path)
    else:
        raise ScenarioError(
            "",
            f"the scenario must be a mapping of keys to values (or a file path), not {kind(source)}",
        )
    if not isinstance(data, Mapping):
        what = "nothing (the file is empty)" if data is None else kind(data)
        raise ScenarioError("", f"the scenario must be a mapping of keys to values, not {what}")
    default_name = Path(path).stem if path else "scenario"
    return _scenario(data, default_name, path)


def _scenario(data: Mapping[str, Any], default_name: str, source: str | None) -> Scenario:
    data = mapping(
        data,
        "",
        ("region", "steps", "grid", "targets", "pursuers"),
        ("name", "description", "aggregate", "planner", "control", "seed", "tracking"),
    )
    name = data.get("name", default_name)
    if isinstance(name, str) and len(name) > MAX_NAME:
        raise ScenarioError(
            "name", f"has {len(name)} characters; at most {MAX_NAME} (it names files and folders)"
        )
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        rule = "a word of letters, digits, '.', '_' or '-' (it names the output folder)"
        if "name" not in data:
            raise ScenarioError(
                "name",
                f"is not given, and the file name {show(name)} cannot stand in for it: set name to {rule}",
            )
        raise ScenarioError("name", f"must be {rule}, not {show(name)}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError("description", f"must be a string, not {kind(description)}")
    region = _region(data["region"])
    m = region.dim
    # steps' own limit first: the grid's memory, checked next, grows with them
    steps = integer(data["steps"], "steps", 1, MAX_STEPS)
    grid = _grid(data["grid"], m, steps)
    aggregate = choice(data.get("aggregate", "sum"), "aggregate", AGGREGATES)
    base = Path(source).parent if source is not None else Path(".")
    targets, maps = _targets(data["targets"], region, base)
    with np.errstate(over="ignore"):  # a width that overflows is refused by check_limits
        finest = float(np.min((region.upper - region.lower) / np.asarray(grid.cells)))
    dynamics, pursuers, radius = pursuers_section(data["pursuers"], m, finest)
    planner = planner_section(data.get("planner", {}), steps)
    weight = _control(data.get("control", {}), dynamics, len(pursuers))
    seed = integer(data.get("seed", 0), "seed", 0)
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
        maps=maps,
    )
    check_limits(sc)
    check_start(sc)
    return sc


def _region(data: Any) -> Region:
    data = mapping(data, "region", ("lower", "upper"), ("keep_out",))
    lower = vector(data["lower"], "region.lower")
    if lower.size > 3:
        raise ScenarioError("region.lower", f"the region has dimension 1, 2 or 3, not {lower.size}")
    upper = vector(data["upper"], "region.upper", lower.size, "the length of region.lower")
    bad = np.flatnonzero(upper <= lower)
    if bad.size:
        i = int(bad[0])
        raise ScenarioError(
            f"region.upper[{i}]", f"must exceed region.lower[{i}] ({upper[i]:g} <= {lower[i]:g})"
        )
    return Region(lower, upper, keep_out_section(data.get("keep_out"), lower.size))


def _grid(data: Any, m: int, steps: int) -> Grid:
    data = mapping(data, "grid", ("cells",), ("rule",))
    cells = data["cells"]
    if isinstance(cells, int) and not isinstance(cells, bool):
        counts = (integer(cells, "grid.cells", 1),) * m
    else:
        if not isinstance(cells, (list, tuple)):
            raise ScenarioError("grid.cells", f"must be a list of {m} integers, not {kind(cells)}")
        if len(cells) != m:
            raise ScenarioError(
                "grid.cells", f"must have one entry per dimension ({m}), not {len(cells)}"
            )
        counts = tuple(integer(c, f"grid.cells[{i}]", 1) for i, c in enumerate(cells))
    grid = Grid(counts, choice(data.get("rule", "midpoint"), "grid.rule", RULES))
    need = 8 * grid.n_nodes * (steps + m + 4)  # exact integers: no overflow, nothing allocated
    if need > MAX_GRID_BYTES:
        gib = f"{need / 1024**3:.1f}" if need < 10**18 else big(need // 1024**3)
        raise ScenarioError(
            "grid.cells",
            f"{big(grid.n_nodes)} nodes over {big(steps)} steps need about {gib} GiB "
            f"(limit {MAX_GRID_BYTES / 1024**3:.0f} GiB); use fewer cells or steps",
        )
    return grid


def _targets(
    data: Any, region: Region, base: Path
) -> tuple[tuple[Target, ...], tuple[PriorMap, ...]]:
    """The Gaussian targets of ``targets.list`` and the prior maps of ``targets.maps``
    (their files relative to ``base``); ``list`` may be empty or left out when there are maps."""
    data = mapping(data, "targets", (), ("list", "dynamics", "maps"))
    if "list" not in data and "maps" not in data:
        raise ScenarioError("targets.list", "is required")
    m = region.dim
    maps = maps_section(data["maps"], region, base) if "maps" in data else ()
    default_A: np.ndarray = frozen_array(np.eye(m))
    default_B: np.ndarray | None = None
    if "dynamics" in data:
        dyn = mapping(data["dynamics"], "targets.dynamics", (), ("A", "B"))
        if "A" in dyn:
            default_A = matrix(dyn["A"], "targets.dynamics.A", (m, m), "the region's dimension")
        if "B" in dyn:
            default_B = matrix(dyn["B"], "targets.dynamics.B", (m, None), "the region's dimension")
    items = data.get("list", [])
    if not isinstance(items, list) or not (items or maps):
        got = "an empty list" if isinstance(items, list) else kind(items)
        raise ScenarioError("targets.list", f"must be a non-empty list of targets, not {got}")
    targets = []
    for i, item in enumerate(items):
        path = f"targets.list[{i}]"
        item = mapping(item, path, ("x0", "w_mean", "w_cov"), ("A", "B"))
        A = (
            matrix(item["A"], f"{path}.A", (m, m), "the region's dimension")
            if "A" in item
            else default_A
        )
        if "B" in item:
            B = matrix(item["B"], f"{path}.B", (m, None), "the region's dimension")
        elif default_B is not None:
            B = default_B
        else:
            raise ScenarioError(f"{path}.B", "is required when targets.dynamics.B is not given")
        p = B.shape[1]
        x0 = vector(item["x0"], f"{path}.x0", m, "the region's dimension")
        w_mean = vector(item["w_mean"], f"{path}.w_mean", p, "the columns of B")
        w_cov = psd(item["w_cov"], f"{path}.w_cov", p, "the columns of B")
        targets.append(Target(x0=x0, w_mean=w_mean, w_cov=w_cov, A=A, B=B))
    return tuple(targets), maps


def planner_section(data: Any, steps: int) -> Planner:
    """The ``planner`` section; a horizon is only for the receding strategy."""
    data = {} if data is None else data  # an empty section means the defaults
    data = mapping(
        data, "planner", (), ("strategy", "horizon", "solver", "max_iter", "options", "coverage")
    )
    strategy = choice(data.get("strategy", "greedy"), "planner.strategy", STRATEGIES)
    horizon = integer(data.get("horizon", 1), "planner.horizon", 1)
    if horizon > steps:
        raise ScenarioError(
            "planner.horizon", f"must not exceed steps ({steps}), not {show(horizon)}"
        )
    if strategy != "receding":
        window = Planner(strategy).window(steps)
        if "horizon" in data and horizon != window:
            raise ScenarioError(
                "planner.horizon",
                f"is used by the receding strategy only ({strategy} plans {window} "
                f"step{'s' if window > 1 else ''} at a time); remove it or use strategy receding",
            )
        horizon = 1
    solver = choice(data.get("solver", "auto"), "planner.solver", SOLVERS)
    max_iter = integer(data.get("max_iter", 200), "planner.max_iter", 1, MAX_ITER)
    options = data.get("options", {})
    if options is None:
        options = {}
    if not isinstance(options, Mapping):
        raise ScenarioError(
            "planner.options", f"must be a mapping of option names to values, not {kind(options)}"
        )
    for key in options:
        if not isinstance(key, str):
            raise ScenarioError("planner.options", f"option names must be strings, not {show(key)}")
    coverage = choice(data.get("coverage", "auto"), "planner.coverage", COVERAGES)
    options = freeze(check_options(solver, options))
    return Planner(strategy, horizon, solver, max_iter, options, coverage)


def _control(data: Any, dynamics: PursuerDynamics | MixedDynamics, n: int) -> np.ndarray:
    data = {} if data is None else data  # an empty section means the defaults
    data = mapping(data, "control", (), ("weight",))
    w = data.get("weight", 1.0)
    r = dynamics.input_dim
    if isinstance(w, (list, tuple)):
        sizes = sorted({md.input_dim for md, _ in dynamics.groups(n)})
        if len(sizes) > 1:
            shown = ", ".join(map(str, sizes))
            raise ScenarioError(
                "control.weight",
                f"must be a number when pursuers have inputs of different sizes ({shown})",
            )
        W = psd(w, "control.weight", r, "the input dimension")
    else:
        x = number(w, "control.weight")
        if x < 0:
            raise ScenarioError("control.weight", f"must be at least 0, not {x:g}")
        W = frozen_array(x * np.eye(r))
    return W


def _tracking(data: Any, m: int) -> Tracking:
    data = {} if data is None else data  # an empty section means the defaults
    data = mapping(data, "tracking", (), ("measurement_cov", "filter"))
    if "measurement_cov" in data:
        R = psd(data["measurement_cov"], "tracking.measurement_cov", m, "the region's dimension")
    else:
        R = frozen_array(DEFAULT_MEASUREMENT_VAR * np.eye(m))
    filter_kind = choice(data.get("filter", "point-mass"), "tracking.filter", FILTERS)
    return Tracking(R, filter_kind)


# ---------------------------------------------------------------------------
# Changed copies, checked like the file


def with_planner(scenario: Scenario, **changes: Any) -> Scenario:
    """A copy with some planner settings changed (``None`` leaves a setting as it is),
    validated like the file's ``planner`` section.

    Changing the strategy to one without a horizon (``greedy``, ``full``) drops the
    current horizon; giving one with such a strategy is a
    :class:`~pursuit_nlp.exceptions.ScenarioError` for ``planner.horizon``, as in a file.
    """
    pl = scenario.planner
    data: dict[str, Any] = {
        "strategy": pl.strategy,
        "solver": pl.solver,
        "max_iter": pl.max_iter,
        "options": thaw(pl.options),
        "coverage": pl.coverage,
    }
    given = {k: v for k, v in changes.items() if v is not None}
    if pl.strategy == "receding" and given.get("strategy", "receding") == "receding":
        data["horizon"] = pl.horizon  # kept only while the strategy has a horizon
    data.update(given)
    planner = planner_section(data, scenario.steps)
    # the same settings give the same scenario back, with what it has kept (its digest)
    return scenario if planner == pl else replace(scenario, planner=planner)


def with_targets(scenario: Scenario, targets: tuple[Target, ...]) -> Scenario:
    """A copy with another list of targets (which may be empty when the scenario has maps)."""
    if not targets and not scenario.maps:
        raise ScenarioError("targets.list", "must hold at least one target")
    sc = replace(scenario, targets=tuple(targets))
    check_limits(sc)
    return sc


def with_pursuers(scenario: Scenario, pursuers: tuple[Pursuer, ...]) -> Scenario:
    """A copy with another list of pursuers, re-checked for region and spacing."""
    if not pursuers:
        raise ScenarioError("pursuers.list", "must hold at least one pursuer")
    sc = replace(scenario, pursuers=tuple(pursuers))
    check_limits(sc)
    check_start(sc)
    return sc
