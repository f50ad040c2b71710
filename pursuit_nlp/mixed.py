"""A fleet whose pursuers follow different models (``pursuers.list[i].dynamics``).

Every part of the planner works on the fleet's states as one array ``(..., n, d)``.  A
mixed fleet keeps that shape by padding: each pursuer's model is embedded in the largest
state and input sizes, with zero rows and columns for what it does not have and inputs
fixed at zero there.  The padded model is exact, not an approximation: from a padded start
(zeros) the padded coordinates stay zero under every admissible input, so every plan of
the padded fleet is a plan of the real one and back.  The NLP then carries a few variables
fixed by its constraints, and each pursuer's own coordinates are its first ``d_i`` state
and ``r_i`` input coordinates (:func:`fleet_sizes`).

Safety with inertia (:mod:`pursuit_nlp.safety`) is worked out model by model: the fleet's
braking horizon is its models' longest, each pursuer's braking plans and rows of rest are
its own model's (:meth:`MixedDynamics.rest_equations`, on the padded coordinates), and the
precomputed braking sets, which are per model, are not used (a mixed fleet's windows
carry a braking tail).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .scenario import PursuerDynamics, Scenario
from .values import Value, frozen_array

__all__ = ["MixedDynamics", "fleet_dynamics", "fleet_sizes"]


@dataclass(frozen=True, eq=False)
class MixedDynamics(Value):
    """Per-pursuer models (``models[i]`` for pursuer ``i``), seen as one padded fleet.

    ``A`` ``(n, d, d)``, ``B`` ``(n, d, r)``, ``C`` ``(n, m, d)``, ``u_lower`` and
    ``u_upper`` ``(n, r)``, with ``d`` and ``r`` the largest sizes; the same names as a
    :class:`~pursuit_nlp.scenario.PursuerDynamics`, with a pursuer axis first.
    """

    models: tuple[PursuerDynamics, ...]
    #: The padded state and input sizes, when not the largest of ``models`` (a part of a
    #: fleet, :meth:`part`, keeps the fleet's).
    sizes: tuple[int, int] | None = None

    mixed = True

    @cached_property
    def state_dim(self) -> int:
        """The largest state size: that of the padded states."""
        return self.sizes[0] if self.sizes else max(md.state_dim for md in self.models)

    @cached_property
    def input_dim(self) -> int:
        """The largest input size: that of the padded inputs."""
        return self.sizes[1] if self.sizes else max(md.input_dim for md in self.models)

    def part(self, who: list[int]) -> MixedDynamics:
        """The models of the pursuers ``who``, padded as this fleet's."""
        return MixedDynamics(tuple(self.models[i] for i in who), (self.state_dim, self.input_dim))

    def _padded(self, name: str, rows: str, cols: str) -> np.ndarray:
        sizes = {"d": self.state_dim, "r": self.input_dim, "m": self.models[0].C.shape[0]}
        out = np.zeros((len(self.models), sizes[rows], sizes[cols]))
        for i, md in enumerate(self.models):
            a = getattr(md, name)
            out[i, : a.shape[0], : a.shape[1]] = a
        return frozen_array(out)

    @cached_property
    def A(self) -> np.ndarray:
        return self._padded("A", "d", "d")

    @cached_property
    def B(self) -> np.ndarray:
        return self._padded("B", "d", "r")

    @cached_property
    def C(self) -> np.ndarray:
        return self._padded("C", "m", "d")

    def _bound(self, name: str) -> np.ndarray:
        out = np.zeros((len(self.models), self.input_dim))
        for i, md in enumerate(self.models):
            out[i, : md.input_dim] = getattr(md, name)
        return frozen_array(out)

    @cached_property
    def u_lower(self) -> np.ndarray:
        """Lower input bounds ``(n, r)``; 0 for the inputs a pursuer does not have."""
        return self._bound("u_lower")

    @cached_property
    def u_upper(self) -> np.ndarray:
        """Upper input bounds ``(n, r)``; 0 for the inputs a pursuer does not have."""
        return self._bound("u_upper")

    @property
    def coast_input(self) -> np.ndarray:
        """Each pursuer's input of coasting and holding still ``(n, r)``."""
        return np.clip(0.0, self.u_lower, self.u_upper)

    def step(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States ``A_i s_i + B_i u_i`` after one step (states ``(..., n, d)``, inputs ``(..., n, r)``)."""
        return np.einsum("nij,...nj->...ni", self.A, s) + np.einsum("nij,...nj->...ni", self.B, u)

    def position(self, s: np.ndarray) -> np.ndarray:
        """Positions ``C_i s_i`` ``(..., n, m)`` of padded states ``(..., n, d)``."""
        return np.einsum("nij,...nj->...ni", self.C, s)

    def model(self, i: int) -> PursuerDynamics:
        """Pursuer ``i``'s own model."""
        return self.models[i]

    def matrices(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pursuer ``i``'s ``A``, ``B`` and ``C``, padded to the fleet's sizes."""
        return self.A[i], self.B[i], self.C[i]

    def rest_equations(self, i: int) -> np.ndarray:
        """Pursuer ``i``'s rows of rest (:func:`~pursuit_nlp.linear_models.rest_equations`
        of its own model) on the padded ``[s; u]``: none for the padding, which the
        dynamics already hold at zero (rows for it would only repeat them)."""
        from .linear_models import rest_equations

        md, d = self.models[i], self.state_dim
        E = rest_equations(md.A, md.B, md.C)
        out = np.zeros((E.shape[0], d + self.input_dim))
        out[:, : md.state_dim] = E[:, : md.state_dim]
        out[:, d : d + md.input_dim] = E[:, md.state_dim :]
        return out

    def groups(self, n: int) -> list[tuple[PursuerDynamics, list[int]]]:
        """The distinct models, each with the pursuers that follow it (in order)."""
        out: dict[str, tuple[PursuerDynamics, list[int]]] = {}
        for i, md in enumerate(self.models[:n]):
            out.setdefault(md.fingerprint, (md, []))[1].append(i)
        return list(out.values())


def fleet_dynamics(models: list[PursuerDynamics]) -> PursuerDynamics | MixedDynamics:
    """The fleet's dynamics: the one model when every pursuer follows it, else mixed."""
    first = models[0]
    if all(md == first for md in models[1:]):
        return first
    return MixedDynamics(tuple(models))


def fleet_sizes(scenario: Scenario) -> dict[str, list[int]]:
    """A result's ``state_sizes`` and ``input_sizes``: each pursuer's own, for a mixed fleet
    (whose result files hold each pursuer's coordinates at its size); none for the others."""
    dyn = scenario.dynamics
    if not dyn.mixed:
        return {}
    return {
        "state_sizes": [md.state_dim for md in dyn.models],
        "input_sizes": [md.input_dim for md in dyn.models],
    }
