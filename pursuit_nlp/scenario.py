"""The scenario as a value: the frozen dataclasses every later module trusts.

A scenario is read and checked once (:mod:`pursuit_nlp.loading`) and then held in these
immutable dataclasses.  Each is a :class:`~pursuit_nlp.values.Value`: its arrays are
read-only, its option mappings frozen, and it compares and hashes by its content's
fingerprint, which names it in every cache.  The problem (region, targets, pursuers) and
the method that solves it (:class:`Planner`) are separate fields, as independent choices.
The file format is documented in ``docs/scenario.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .values import FrozenDict, Value, frozen_array

if TYPE_CHECKING:
    from .mixed import MixedDynamics

__all__ = [
    "AGGREGATES",
    "COVERAGES",
    "DEFAULT_MEASUREMENT_VAR",
    "FILTERS",
    "GAUSS_LEGENDRE_ORDER",
    "MAX_GRID_BYTES",
    "RULES",
    "SOLVERS",
    "STRATEGIES",
    "ZONE_SHAPES",
    "Grid",
    "KeepOut",
    "Planner",
    "PriorMap",
    "Pursuer",
    "PursuerDynamics",
    "Region",
    "Scenario",
    "Sensing",
    "Target",
    "Tracking",
]

STRATEGIES = ("greedy", "receding", "full")
#: ``auto``: sqpmethod, with IPOPT for a window it does not converge on (:mod:`~pursuit_nlp.planner`).
SOLVERS = ("auto", "ipopt", "sqpmethod")
#: How P1's coverage objective is evaluated: chosen by the rule of
#: :func:`~pursuit_nlp.planner.coverage_form`, every node (eq. 13 as it stands), or each
#: sensor on its patch (:mod:`pursuit_nlp.patches`).
COVERAGES = ("auto", "dense", "patches")
RULES = ("midpoint", "gauss-legendre")
AGGREGATES = ("sum", "union")
#: Belief representations offered by ``tracking.filter``.
FILTERS = ("point-mass",)
#: Gauss-Legendre nodes per cell and axis for ``grid.rule: gauss-legendre``.
GAUSS_LEGENDRE_ORDER = 2
#: Largest memory the integration grid's weights may take (bytes); larger grids are refused.
MAX_GRID_BYTES = 2 * 1024**3
#: ``tracking.measurement_cov`` when the section or the key is left out: ``R = 0.01 I``.
DEFAULT_MEASUREMENT_VAR = 0.01


#: The shapes a keep-out zone may have.
ZONE_SHAPES = ("disc", "box", "polygon")


@dataclass(frozen=True, eq=False)
class KeepOut(Value):
    """A convex zone no pursuer position may enter, nor come within ``margin`` of.

    ``points``: a disc's (ball's) centre ``(1, m)``, a box's lower and upper corners
    ``(2, m)``, or a polygon's vertices counter-clockwise ``(k, 2)``; ``radius``: a disc's.
    ``blocks_view``: the grid's nodes inside count for no coverage.  The geometry is in
    :mod:`pursuit_nlp.zones`.
    """

    shape: str
    points: np.ndarray
    radius: float = 0.0
    margin: float = 0.0
    blocks_view: bool = False


@dataclass(frozen=True, eq=False)
class Region(Value):
    """The box ``Q = [lower, upper]`` of dimension ``m`` (1, 2 or 3), and the zones inside
    it that pursuers keep out of."""

    lower: np.ndarray
    upper: np.ndarray
    keep_out: tuple[KeepOut, ...] = ()

    @property
    def dim(self) -> int:
        """Dimension ``m`` of the region."""
        return int(self.lower.size)

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Whether each point (last axis of length ``m``) lies in Q, up to ``tol``."""
        p = np.asarray(points, dtype=float)
        return np.all((p >= self.lower - tol) & (p <= self.upper + tol), axis=-1)


@dataclass(frozen=True, eq=False)
class Grid(Value):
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


@dataclass(frozen=True, eq=False)
class Target(Value):
    """One target of eq. 1, ``x_{t+1} = A x_t + B w_t`` with ``w_t ~ N(w_mean, w_cov)``."""

    x0: np.ndarray
    w_mean: np.ndarray
    w_cov: np.ndarray
    A: np.ndarray
    B: np.ndarray


@dataclass(frozen=True, eq=False)
class PriorMap(Value):
    """A prior heat map (``targets.maps``): ``expected`` targets whose initial position is
    distributed by a piecewise-constant density over the box ``region``.

    Attributes
    ----------
    file
        The raster's file as the scenario names it (for messages and figures).
    masses
        Each pixel's probability (they sum to 1), one array axis per coordinate axis,
        index 0 at ``region.lower`` (``masses[i, j]`` is the pixel ``i``-th along x and
        ``j``-th along y), whatever the file's own orientation.
    region
        The box the raster covers (inside the scenario's region).
    expected
        The expected number of targets the map stands for (``> 0``).
    diffusion_cov
        ``D`` (``m x m``, symmetric PSD): each step, a target of the map moves by eq. 1 with
        ``A = I``, ``B = I``, ``w ~ N(0, D)``.
    """

    file: str
    masses: np.ndarray
    region: Region
    expected: float
    diffusion_cov: np.ndarray

    @property
    def pixel_width(self) -> np.ndarray:
        """Width of one pixel along each axis."""
        return (self.region.upper - self.region.lower) / np.asarray(self.masses.shape)

    @property
    def density(self) -> np.ndarray:
        """The expected number of targets per unit area, per pixel (``expected * masses /
        pixel area``)."""
        return self.expected * self.masses / float(np.prod(self.pixel_width))


@dataclass(frozen=True, eq=False)
class Sensing(Value):
    """The range sensor of eq. 6, ``f(d) = f0 exp(-lambda d^2)``."""

    lam: float
    f0: float = 1.0


@dataclass(frozen=True, eq=False)
class PursuerDynamics(Value):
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

    @property
    def coast_input(self) -> np.ndarray:
        """The input of coasting and holding still: zero, clipped into U."""
        return np.clip(0.0, self.u_lower, self.u_upper)

    #: Whether pursuers follow different models (:class:`~pursuit_nlp.mixed.MixedDynamics`).
    mixed = False

    def step(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States ``A s + B u`` after one step, for states ``(..., n, d)`` and inputs ``(..., n, r)``."""
        return s @ self.A.T + u @ self.B.T

    def position(self, s: np.ndarray) -> np.ndarray:
        """Positions ``C s`` ``(..., n, m)`` of states ``(..., n, d)``."""
        return s @ self.C.T

    def model(self, i: int) -> PursuerDynamics:
        """Pursuer ``i``'s model: the fleet's."""
        return self

    def matrices(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pursuer ``i``'s ``A``, ``B`` and ``C`` in the fleet's sizes: the fleet's."""
        return self.A, self.B, self.C

    def rest_equations(self, i: int) -> np.ndarray:
        """Pursuer ``i``'s rows of rest on ``[s; u]``
        (:func:`~pursuit_nlp.linear_models.rest_equations`)."""
        from .linear_models import rest_equations

        return rest_equations(self.A, self.B, self.C)

    def groups(self, n: int) -> list[tuple[PursuerDynamics, list[int]]]:
        """The fleet's models, each with the pursuers (of ``n``) that follow it."""
        return [(self, list(range(n)))]


@dataclass(frozen=True, eq=False)
class Pursuer(Value):
    """One pursuer: its initial state, its sensor and, optionally, its home.

    ``home``: the position ``(m,)`` it must be at, within ``home_tolerance`` along each
    axis, from step ``return_by`` (None: the run's last step) to the end of the run
    (:mod:`pursuit_nlp.homes`); None: it has none.  ``dynamics``: its own model, when it
    overrides the fleet's (the scenario's ``dynamics`` then holds every pursuer's).
    """

    s0: np.ndarray
    sensing: Sensing
    home: np.ndarray | None = None
    return_by: int | None = None
    home_tolerance: float = 1e-3
    dynamics: PursuerDynamics | None = None


@dataclass(frozen=True, eq=False)
class Planner(Value):
    """How P1 is solved: the strategy and the solver are independent choices.

    ``options`` are passed to CasADi's solver (read-only; see
    :func:`~pursuit_nlp.values.thaw` for the plain dict CasADi takes).
    """

    strategy: str = "greedy"
    horizon: int = 1
    solver: str = "auto"
    max_iter: int = 200
    options: Mapping[str, Any] = field(default_factory=FrozenDict)
    coverage: str = "auto"

    def window(self, steps: int) -> int:
        """Steps that one solve plans ahead, for a run of ``steps`` steps.

        ``greedy``: 1, as in the paper; ``receding``: ``horizon`` (at most ``steps``);
        ``full``: all ``steps``.  The one rule the open loop, the closed loop, the result
        and the command line apply.
        """
        return {"greedy": 1, "receding": min(self.horizon, steps), "full": steps}[self.strategy]


@dataclass(frozen=True, eq=False)
class Tracking(Value):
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


@dataclass(frozen=True, eq=False)
class Scenario(Value):
    """A whole validated scenario (the file format of ``docs/scenario.md``).

    ``source`` (the file it was read from) is not part of its content: the same scenario
    read from two files is one value.
    """

    name: str
    region: Region
    steps: int
    grid: Grid
    targets: tuple[Target, ...]
    dynamics: PursuerDynamics | MixedDynamics
    pursuers: tuple[Pursuer, ...]
    collision_radius: float
    aggregate: str = "sum"
    planner: Planner = field(default_factory=Planner)
    control_weight: np.ndarray = field(default_factory=lambda: frozen_array(np.eye(1)))
    seed: int = 0
    description: str = ""
    source: str | None = field(default=None, compare=False)
    tracking: Tracking | None = None
    maps: tuple[PriorMap, ...] = ()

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
    def n_tracked(self) -> int:
        """Number of targets of a simulated episode: the Gaussian targets and each map's
        ``expected`` (a whole number there, checked by
        :func:`~pursuit_nlp.targets.map_target_counts`)."""
        return self.n_targets + sum(round(p.expected) for p in self.maps)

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
        """Initial pursuer states, shape ``(n, state_dim)`` (a mixed fleet's padded with zeros)."""
        d = self.dynamics.state_dim
        return np.array([np.pad(p.s0, (0, d - p.s0.size)) for p in self.pursuers])

    @property
    def initial_positions(self) -> np.ndarray:
        """Initial pursuer positions ``C s0``, shape ``(n, m)``."""
        return self.dynamics.position(self.initial_states)

    @property
    def measurement_cov(self) -> np.ndarray:
        """``R`` of the ``tracking`` section (``0.01 I`` when it is left out)."""
        if self.tracking is None:
            return DEFAULT_MEASUREMENT_VAR * np.eye(self.dim)
        return np.asarray(self.tracking.measurement_cov, dtype=float)
