"""P1 over one window with the patch coverage: the window NLP of large fleets.

:class:`PatchWindowProblem` is the :class:`~pursuit_nlp.nlp.WindowProblem` (same decision
vector, dynamics, input bounds, region, solver settings, buffers and IPOPT warm-start
twin, the same :class:`~pursuit_nlp.stepping.Stepper` loop) with two changes:

- the coverage is the patch coverage (:mod:`pursuit_nlp.patches`,
  :mod:`pursuit_nlp.patch_coverage`): each step's patches are index ranges appended to
  the parameters, so one NLP serves every step, and the objective's Hessian has a block
  only for pursuers whose patches may share a node;
- the NLP is built for a :class:`~pursuit_nlp.patches.Structure`: the Hessian's pairs and
  the collision pairs (pursuers whose reach boxes can come closer than ``r_min``).  Both
  are taken with a margin (patches grown by ``margin``, the collision distance by twice
  it), and the NLP is rebuilt, at the start of a solve, only when the window needs a pair
  that it lacks.  A rebuild drops the multipliers a warm start would begin from.  Every
  run starts from the first structure again (:meth:`PatchWindowProblem.restart`): the
  structures a run passes through, and so its answers, depend on that run alone (an NLP
  built once is kept for the next run that needs it).

Collision pairs left out of the NLP cannot collide within the window (their reach boxes
are apart), and every applied step is checked against every pair by
:class:`~pursuit_nlp.fallbacks.Fallbacks` all the same.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .nlp import WindowProblem
from .nlp_functions import derivative_functions
from .objective import CoverageObjective
from .patch_coverage import CoverageCallback, PatchKernel
from .patches import (
    EPS,
    Structure,
    close_pairs,
    overlapping_pairs,
    patch_ranges,
    reach_boxes,
    truncation_radius,
)
from .records import WindowSolution
from .scenario import Planner, Scenario

__all__ = ["MARGIN", "PatchWindowProblem"]

#: How far (in region units) the pairs of a patch NLP look beyond what its first window
#: needs: a fleet moves on for several steps before it needs a rebuild.
MARGIN = 1.0


class PatchWindowProblem(WindowProblem):
    """P1 over a window of ``length`` steps with the patch coverage (truncated at ``eps``),
    rebuilt when its pairs no longer cover the window (looked for ``margin`` ahead).

    Other parameters as :class:`~pursuit_nlp.nlp.WindowProblem`.

    Attributes
    ----------
    rebuilds
        How many times the NLP was built again for new pairs.
    """

    #: What :meth:`_build` makes: kept per structure, so that a run can go back to one.
    BUILT = ("structure", "pairs", "_callbacks", "compiled", "solver", "_cold", "_warm",
             "normalise", "_bounds_cache")  # fmt: skip

    def __init__(
        self,
        scenario: Scenario,
        planner: Planner,
        objective: CoverageObjective,
        length: int,
        verbose: bool = False,
        *,
        eps: float = EPS,
        margin: float = MARGIN,
    ) -> None:
        self.eps, self.margin = eps, margin
        self.axes = objective.quad.axes
        self.kernel = PatchKernel(self.axes)
        self._planner, self._objective = planner, objective
        self._ranges = np.zeros(0)
        self.rebuilds = 0
        self.dynamics, self.region = scenario.dynamics, scenario.region
        self.radius, self.length = scenario.collision_radius, length
        sensing = (scenario.lambdas, scenario.f0s)
        _, hessian, collision = self.needs(scenario.initial_states, sensing, margin)
        self.structure = Structure.of(hessian, collision)
        super().__init__(scenario, planner, objective, length, verbose)
        self._first = self._key()
        self._built = {self._first: self._snapshot()}

    def _key(self) -> tuple[bytes, bytes]:
        return self.structure.hessian.tobytes(), self.structure.collision.tobytes()

    def _snapshot(self) -> dict:
        return {name: getattr(self, name) for name in self.BUILT}

    def _use(self, key: tuple[bytes, bytes]) -> None:
        """Switch to the NLP built for structure ``key``."""
        for name, value in self._built[key].items():
            setattr(self, name, value)
        self._last = self._cold

    def restart(self) -> None:
        """Begin a new run from the structure of the first window (see the module)."""
        if self._key() != self._first:
            self._use(self._first)

    def collision_pairs(self) -> list[tuple[int, int]]:
        """The collision pairs of the structure."""
        return [(int(i), int(j)) for i, j in self.structure.collision]

    def needs(
        self, s_prev: np.ndarray, sensing: tuple[np.ndarray, np.ndarray], margin: float = 0.0
    ) -> tuple[np.ndarray, set[tuple[int, int]], set[tuple[int, int]]]:
        """The window's patch ranges from states ``s_prev`` (``6 n`` per step: ``first``, then
        ``last``), and the Hessian and collision pairs it needs, looking ``margin`` further."""
        lo, hi = reach_boxes(self.dynamics, s_prev, self.region, self.length)
        radius = truncation_radius(*sensing, self.eps)
        ranges, hessian, collision = [], set(), set()
        for t in range(self.length):
            first, last = patch_ranges(self.axes, lo[t], hi[t], radius)
            ranges.append(np.concatenate([first.ravel(), last.ravel()]))
            if margin:
                first, last = patch_ranges(self.axes, lo[t], hi[t], radius, margin)
            hessian |= overlapping_pairs(first, last)
            if self.radius > 0:
                collision |= close_pairs(lo[t], hi[t], self.radius + 2 * margin)
        return np.concatenate(ranges).astype(float), hessian, collision

    def _formulate(
        self, objective: CoverageObjective
    ) -> tuple[dict[str, ca.MX], dict[str, ca.Function], bool]:
        """The NLP of the current structure: the constraints in SX (cheap Jacobian and
        Hessian for a large fleet), the patch coverage's callbacks per step."""
        L, n, d, r = self.length, self.n, self.d, self.r
        K = objective.quad.size
        xs, sp = ca.SX.sym("x", L * n * (d + r)), ca.SX.sym("s_prev", n * d)
        S, U = self._split(xs)
        rows = L * n * len(self.zones)  # keep-out rows, their coefficients parameters (as dense)
        zones_sx = (ca.SX.sym("zone_a", self.m, rows), ca.SX.sym("zone_b", rows))
        g_sx, _ = self._constraints(S, U, sp, zones_sx)
        lam_sx = ca.SX.sym("lam_g", g_sx.numel())
        g_fun = ca.Function("g_patch", [xs, sp, *zones_sx], [g_sx])
        hg_fun = ca.Function("hg_patch", [xs, lam_sx], [ca.hessian(ca.dot(lam_sx, g_sx), xs)[0]])

        x, s_prev = ca.MX.sym("x", xs.numel()), ca.MX.sym("s_prev", n * d)
        W = ca.MX.sym("W", K, L)
        lam, f0 = ca.MX.sym("lam", n), ca.MX.sym("f0", n)
        ranges = ca.MX.sym("ranges", 6 * n, L)
        zone_a, zone_b = ca.MX.sym("zone_a", self.m, rows), ca.MX.sym("zone_b", rows)
        # the dense window's parameters first (the zones' rows are filled there), the ranges last
        p = ca.vertcat(s_prev, ca.vec(W), lam, f0, ca.vec(zone_a), zone_b, ca.vec(ranges))
        pairs = self.structure.hessian
        C = self.matrices()[2]
        S_mx, _ = self._split(x)
        f, f_g = ca.MX(0), ca.MX(0)
        grad, hess_f = ca.MX(x.numel(), 1), ca.MX(x.numel(), x.numel())
        kernel = self.kernel
        for t in range(L):
            grad_fn = CoverageCallback(f"patch_grad_{t}", kernel, n, pairs, "grad", step=t)
            val_fn = CoverageCallback(
                f"patch_val_{t}", kernel, n, pairs, "val", gradient=grad_fn, step=t
            )
            hess_fn = CoverageCallback(f"patch_hess_{t}", kernel, n, pairs, "hess", step=t)
            self._callbacks += [val_fn, grad_fn, hess_fn]
            Pt = ca.horzcat(*[ca.mtimes(C[i], S_mx[t][i]) for i in range(n)])
            Mt = ca.DM(ca.Function("M", [x], [ca.jacobian(ca.vec(Pt), x)])(0))
            args = (Pt, W[:, t], lam, f0, ranges[:, t])
            f = f - val_fn(*args)
            h_t, dh_t = grad_fn(*args)
            f_g = f_g - h_t
            grad = grad - ca.mtimes(Mt.T, dh_t)
            hess_f = hess_f - ca.mtimes([Mt.T, hess_fn(*args), Mt])
        g = g_fun(x, s_prev, zone_a, zone_b)
        lam_g = ca.MX.sym("lam_g", g.numel())
        nlp, funcs = derivative_functions(x, p, g, (f, f_g, grad, hess_f), lam_g, hg_fun(x, lam_g))
        return nlp, funcs, True

    def _split(self, x: ca.SX | ca.MX) -> tuple[list[list], list[list]]:
        """States ``S[t][i]`` and inputs ``U[t][i]`` of a decision vector."""
        L, n, d, r = self.length, self.n, self.d, self.r
        ns = L * n * d
        S = [[x[(t * n + i) * d : (t * n + i + 1) * d] for i in range(n)] for t in range(L)]
        U = [
            [x[ns + (t * n + i) * r : ns + (t * n + i + 1) * r] for i in range(n)] for t in range(L)
        ]
        return S, U

    def fill_parameters(self, io: dict[str, np.ndarray]) -> None:
        """This solve's patch ranges, into the end of the parameters."""
        io["p"][io["p"].size - self._ranges.size :] = self._ranges

    def solve(
        self,
        s_prev: np.ndarray,
        weights: np.ndarray,
        active: int,
        x0: np.ndarray,
        sensing: tuple[np.ndarray, np.ndarray],
        warm: tuple[np.ndarray, np.ndarray] | None = None,
        positions: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> WindowSolution:
        """As :meth:`WindowProblem.solve`, rebuilt first if the window needs pairs this NLP
        lacks (and then without ``warm``: its multipliers are of the old constraints)."""
        self._ranges, hessian, collision = self.needs(s_prev, sensing)
        if not self.structure.covers(hessian, collision):
            _, more_h, more_c = self.needs(s_prev, sensing, self.margin)
            self.structure = Structure.of(hessian | more_h, collision | more_c)
            key = self._key()
            if key in self._built:
                self._use(key)
            else:
                self.pairs = self.collision_pairs()
                self._build(self._planner, self._objective)
                self._built[key] = self._snapshot()
                self.rebuilds += 1
            warm = None
        self.kernel.invalidate()  # the weights are written in place
        return super().solve(s_prev, weights, active, x0, sensing, warm, positions)
