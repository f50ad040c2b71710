"""The patch coverage: eq. 13 with each sensor cut to its patch, in C, as CasADi functions.

``patch_kernel.c`` computes, in one pass over each pursuer's patch, the value ``H``, its
gradient and the Hessian's diagonal blocks (``d2H / dp_j dp_j``), and in one pass over the
overlap of each listed pair's patches the cross blocks (``d2H / dp_j dp_k``): its work grows
with the pursuers times their patch cells plus the overlaps, not with pursuers x grid.
Sizes and structure are arguments, so one library serves every grid and fleet; it is
compiled once per machine (:func:`~pursuit_nlp.compiled.build_library`, cached by the hash
of its source).  The truncation and its error bound are :mod:`pursuit_nlp.patches`'.

:class:`CoverageCallback` brings the kernel to CasADi: inputs ``(P, W, lam, f0, ranges)``
(the patches' index ranges are an input, so one NLP serves every step whose pairs it
holds), a block-sparse Hessian, and zero-copy buffers.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .compiled import build_library

__all__ = [
    "CoverageCallback",
    "PatchKernel",
    "dense_functions",
    "hessian_sparsity",
    "kernel_available",
    "load_kernel",
]

SOURCE = Path(__file__).with_name("patch_kernel.c")
#: CasADi's external-function interface to the kernel on the whole grid.
EXTERNAL = Path(__file__).with_name("coverage_external.c")
#: The kernel's loops are plain C over contiguous arrays: -O3 vectorises them, and with
#: its sums free to be reordered (nothing else of IEEE arithmetic given up: no NaN or
#: infinity assumptions) it vectorises the reductions too, which are most of its work;
#: the instructions of this machine's processor then widen the vectors (4 doubles with
#: AVX2): ``python -m benchmarks.kernel_flags`` times a whole evaluation with each.
FLAGS = ("-O3", "-fno-math-errno", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math")

_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)


def _build(code: bytes, prefix: str) -> Path | None:
    """The kernel's library: for this processor, else (a compiler that refuses the flag, as
    some do on some processors) portable."""
    return build_library(code, prefix, FLAGS, native=True) or build_library(code, prefix, FLAGS)


@cache
def _library() -> ctypes.CDLL | None:
    path = _build(SOURCE.read_bytes(), "patch_coverage")
    return None if path is None else load_kernel(path)


def load_kernel(path: Path) -> ctypes.CDLL:
    """The kernel's library at ``path`` (built from :data:`SOURCE`), its entry point typed."""
    lib = ctypes.CDLL(str(path))
    lib.patch_coverage.restype = None
    lib.patch_coverage.argtypes = [
        ctypes.c_int,
        ctypes.c_int,
        _ip,
        *[_dp] * 7,
        _ip,
        _ip,
        ctypes.c_int,
        _ip,
        *[_dp] * 9,
        _ip,
        ctypes.POINTER(ctypes.c_long),
        _ip,
    ]
    return lib


def kernel_available() -> bool:
    """Whether the patch kernel can be used (a C compiler, compiling not switched off)."""
    from .compiled import compiler

    return compiler() is not None and _library() is not None


#: At most this many doubles of work per thread for the kernel on the whole grid (1 GiB).
DENSE_VALUES = 1 << 27


def dense_functions(axes: Sequence[np.ndarray], n: int) -> list[ca.Function] | None:
    """``coverage_val``, ``coverage_grad`` and ``coverage_hess`` of ``(P, W, lam, f0)`` on the
    whole grid, by the kernel, as CasADi external functions; None without a compiler.

    They have the signatures of :func:`~pursuit_nlp.objective.coverage_derivatives` and the
    same values, to rounding (the tests compare them).  Every patch is the whole grid and
    every pair is listed, so the kernel's work is that of the dense objective, but in loops
    over contiguous arrays instead of CasADi's mapped call per node: about three times
    faster on the paper's grids, and called by CasADi directly, without Python in between.
    The grid and the fleet's size are compiled in (one library per shape, kept on disk).
    Each thread that calls them keeps ``n + 5`` grids of doubles (:data:`DENSE_VALUES` at
    most: beyond, None, and the generated functions, which need no such arrays).
    """
    sizes = [int(np.asarray(a).size) for a in axes]
    if len(axes) > 3 or n < 1 or (n + 5) * int(np.prod(sizes)) > DENSE_VALUES:
        return None
    pad = 3 - len(axes)
    internal = [np.zeros(1)] * pad + [np.asarray(a, dtype=float).ravel() for a in axes]
    lines = [f"#define CK_M {len(axes)}", f"#define CK_N {int(n)}"]
    for A, ax in enumerate(internal):
        lines.append(f"#define CK_S{A} {ax.size}")
        # repr gives the shortest string that reads back as the same double
        lines.append(f"static const double ck_ax{A}[] = {{{', '.join(map(repr, ax.tolist()))}}};")
    code = "\n".join(lines).encode() + b"\n" + SOURCE.read_bytes() + EXTERNAL.read_bytes()
    path = _build(code, "coverage_kernel")
    if path is None:
        return None
    return [ca.external(f"coverage_{name}", str(path)) for name in ("val", "grad", "hess")]


def _ptr(a: np.ndarray | None, kind: Any = _dp) -> Any:
    return None if a is None else a.ctypes.data_as(kind)


class PatchKernel:
    """Value, gradient and Hessian blocks of the patch coverage on one tensor grid.

    ``axes``: node coordinates per axis (``m <= 3``, nodes in C order).  Work arrays are
    allocated once per grid and grown with the patches.

    Raises
    ------
    RuntimeError
        Without a C compiler (see :func:`kernel_available`).
    """

    def __init__(self, axes: Sequence[np.ndarray]) -> None:
        lib = _library()
        if lib is None:
            raise RuntimeError("the patch coverage needs a C compiler (none found, or disabled)")
        self.lib = lib
        self.m = len(axes)
        pad = 3 - self.m  # the kernel's internal axes: one-node axes first, the real ones last
        self.shape = np.array([1] * pad + [a.size for a in axes], dtype=np.int32)
        self.axes = [np.zeros(1)] * pad + [np.ascontiguousarray(a, dtype=float) for a in axes]
        self.size = int(np.prod(self.shape))
        self.G, self.Z = np.empty(self.size), np.empty(self.size)
        self.E = self.D = self.R = np.empty(0)
        self.off = np.empty(0, dtype=np.int32)
        self.roff = np.empty(0, dtype=np.int64)
        self._stage = np.zeros(1, dtype=np.int32)
        self._H = np.zeros(1)
        self._grad, self._hdiag = np.empty(0), np.empty(0)  # of the kept point (own pass)
        self._key: tuple | None = None

    def _grow(self, first: np.ndarray, last: np.ndarray) -> None:
        """Work arrays large enough for these patches (grown, never shrunk)."""
        first, last = first.reshape(-1, 3), last.reshape(-1, 3)
        need = int(np.sum(last - first))
        if self.E.size < need:
            self.E, self.D = np.empty(2 * need), np.empty(2 * need)
        n = first.shape[0]
        if self.off.size < 3 * n:
            self.off = np.empty(3 * n, dtype=np.int32)
            self.roff = np.empty(n, dtype=np.int64)
        cells = int(np.sum(np.prod(last - first, axis=1)))
        if self.R.size < cells:
            self.R = np.empty(int(1.5 * cells))

    def invalidate(self) -> None:
        """Forget the kept misses (call when the weights change in place)."""
        self._key = None

    def evaluate(
        self,
        positions: np.ndarray,
        W: np.ndarray,
        lams: np.ndarray,
        f0s: np.ndarray,
        first: np.ndarray,
        last: np.ndarray,
        pairs: np.ndarray | Sequence[tuple[int, int]] = (),
        hessian: bool = True,
    ) -> dict[str, Any]:
        """``H``, its gradient ``(n, m)`` and Hessian blocks at ``positions`` ``(n, m)``.

        Returns a dict with ``H``, ``grad`` (``(n, m)``), ``hdiag`` (``(n, m, m)``) and
        ``hcross`` (``(p, m, m)``, ``d2H / dp_j dp_k`` of ``pairs[p] = (j, k)``).
        """
        P = np.ascontiguousarray(np.asarray(positions, dtype=float).ravel())  # vec of m x n
        n, m = P.size // self.m, self.m
        first = np.ascontiguousarray(first, dtype=np.int32)
        last = np.ascontiguousarray(last, dtype=np.int32)
        pairs = np.ascontiguousarray(np.asarray(pairs, dtype=np.int32).reshape(-1, 2))
        H, grad = np.zeros(1), np.zeros(m * n)
        hdiag = np.zeros((n, m, m)) if hessian else None
        hcross = np.zeros((len(pairs), m, m)) if hessian else None
        self.invalidate()
        args = (np.ascontiguousarray(W, dtype=float), lams, f0s)
        self.call(P, *(np.ascontiguousarray(a, dtype=float) for a in args), first, last, pairs,
                  H, grad, hdiag, hcross)  # fmt: skip
        return {"H": float(H[0]), "grad": grad.reshape(n, m), "hdiag": hdiag, "hcross": hcross}

    def value(
        self, positions: np.ndarray, W: np.ndarray, lams: np.ndarray, f0s: np.ndarray,
        first: np.ndarray, last: np.ndarray,
    ) -> float:  # fmt: skip
        """``H`` alone at ``positions`` ``(n, m)``."""
        P = np.ascontiguousarray(np.asarray(positions, dtype=float).ravel())
        H = np.zeros(1)
        self.invalidate()
        self.call(P, np.ascontiguousarray(W, dtype=float), np.asarray(lams, dtype=float),
                  np.asarray(f0s, dtype=float), np.ascontiguousarray(first, dtype=np.int32),
                  np.ascontiguousarray(last, dtype=np.int32), np.zeros((0, 2), np.int32),
                  H, None, None, None)  # fmt: skip
        return float(H[0])

    def call(
        self,
        P: np.ndarray,
        W: np.ndarray,
        lams: np.ndarray,
        f0s: np.ndarray,
        first: np.ndarray,
        last: np.ndarray,
        pairs: np.ndarray,
        H: np.ndarray | None,
        grad: np.ndarray | None,
        hdiag: np.ndarray | None,
        hcross: np.ndarray | None,
        tag: int = 0,
    ) -> None:
        """The raw call: every array contiguous (float64; int32 ranges and pairs).

        The kernel's work of the last point is kept, with its stage (the misses, the odds,
        the gradient pass, which makes the diagonal blocks too): the solvers ask for the
        value, gradient and Hessian at one point in turn, and each call skips what an
        earlier one did, so a Hessian after the gradient adds only the overlaps.  What is
        kept is of a point (positions, ranges, sensors), of the weights' buffer and of
        ``tag``, the window's step: the weights are not compared (they are large), so the
        caller calls :meth:`invalidate` when it writes new ones, and a window's steps,
        whose weights CasADi may pass in one buffer, each have their own tag (two steps
        with the same positions and ranges, coasting past the last step, differ in it).
        """
        n = P.size // self.m
        key = (P.tobytes(), first.tobytes(), last.tobytes(), lams.tobytes(), f0s.tobytes(),
               W.ctypes.data, tag)  # fmt: skip
        if key != self._key:
            self._key, self._stage[0] = key, 0
            self._grow(first, last)
            if self._grad.size != self.m * n:
                self._grad, self._hdiag = np.empty(self.m * n), np.empty(self.m * self.m * n)
        own = grad is not None or hdiag is not None  # (the pass makes both, kept for the point)
        self.lib.patch_coverage(
            self.m, n, _ptr(self.shape, _ip), *[_ptr(a) for a in self.axes],
            _ptr(W), _ptr(P), _ptr(lams), _ptr(f0s), _ptr(first, _ip), _ptr(last, _ip),
            len(pairs), _ptr(pairs, _ip),
            _ptr(self._H), _ptr(self._grad if own else None),
            _ptr(self._hdiag if own else None), _ptr(hcross),
            _ptr(self.G), _ptr(self.Z), _ptr(self.E), _ptr(self.D), _ptr(self.R),
            _ptr(self.off, _ip), self.roff.ctypes.data_as(ctypes.POINTER(ctypes.c_long)),
            _ptr(self._stage, _ip),
        )  # fmt: skip
        if H is not None:
            H[0] = self._H[0]
        if grad is not None:
            grad.ravel()[:] = self._grad
        if hdiag is not None:
            hdiag.ravel()[:] = self._hdiag


def hessian_sparsity(n: int, m: int, pairs: np.ndarray) -> tuple[ca.Sparsity, np.ndarray]:
    """The Hessian's pattern (diagonal blocks and both triangles of the pairs' blocks) and,
    per nonzero in CasADi's column-major order, its index in the kernel's ``hdiag, hcross``."""
    a, b = (v.ravel() for v in np.meshgrid(np.arange(m), np.arange(m), indexing="ij"))
    j = np.arange(n)[:, None]
    rows, cols = [(a + m * j).ravel()], [(b + m * j).ravel()]
    src = [(m * m * j + m * a + b).ravel()]
    if len(pairs):
        pj, pk = pairs[:, 0:1], pairs[:, 1:2]
        s = (n * m * m + m * m * np.arange(len(pairs))[:, None] + m * a + b).ravel()
        rows += [(a + m * pj).ravel(), (b + m * pk).ravel()]
        cols += [(b + m * pk).ravel(), (a + m * pj).ravel()]
        src += [s, s]
    r, c, s = (np.concatenate(v) for v in (rows, cols, src))
    order = np.lexsort((r, c))
    sp = ca.Sparsity.triplet(m * n, m * n, r[order].tolist(), c[order].tolist())
    return sp, s[order].astype(np.intp)


class CoverageCallback(ca.Callback):
    """``H(P, W, lam, f0, ranges)`` from the kernel, as a CasADi function.

    ``kind``: ``val`` -> ``H``; ``grad`` -> ``(H, dH/dvec(P))``; ``hess`` ->
    ``d2H/dvec(P)^2`` with the block pattern of ``pairs`` (:func:`hessian_sparsity`).
    ``ranges``: each pursuer's first and last node index per internal axis (``6 n``
    numbers: ``first`` then ``last``, C order).  A ``val`` callback given its ``gradient``
    callback has that as its Jacobian (CasADi's NLP asks for one).  ``step``: the window's
    step the callback serves (each step has its own callbacks, see :meth:`PatchKernel.call`).
    """

    def __init__(
        self,
        name: str,
        kernel: PatchKernel,
        n: int,
        pairs: np.ndarray,
        kind: str,
        gradient: CoverageCallback | None = None,
        step: int = 0,
    ) -> None:
        ca.Callback.__init__(self)
        self.kernel, self.n, self.m, self.kind, self.gradient = kernel, n, kernel.m, kind, gradient
        self.step = step  # the window's step it serves: the kernel's tag of what it keeps
        self.pairs = np.ascontiguousarray(np.asarray(pairs, dtype=np.int32).reshape(-1, 2))
        self.sp_hess, self.nz_src = hessian_sparsity(n, self.m, self.pairs)
        self.H, self.grad = np.zeros(1), np.zeros(self.m * n)
        self.blocks = np.zeros((n + len(self.pairs)) * self.m * self.m)  # hdiag, then hcross
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 5

    def get_n_out(self) -> int:
        return {"val": 1, "grad": 2, "hess": 1}[self.kind]

    def get_name_in(self, i: int) -> str:
        return ["P", "W", "lam", "f0", "ranges"][i]

    def get_name_out(self, i: int) -> str:
        return {"val": ["H"], "grad": ["H", "dH"], "hess": ["d2H"]}[self.kind][i]

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        m, n = self.m, self.n
        shapes = [(m, n), (self.kernel.size, 1), (n, 1), (n, 1), (6 * n, 1)]
        return ca.Sparsity.dense(*shapes[i])

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        if self.kind == "hess":
            return self.sp_hess
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(self.m * self.n, 1)

    def has_eval_buffer(self) -> bool:
        return True

    def has_jacobian(self) -> bool:
        return self.kind == "val" and self.gradient is not None

    def get_jacobian(self, name: str, inames: list, onames: list, opts: dict) -> ca.Function:
        """``dH / d inputs`` from the gradient callback (only ``P`` is differentiable)."""
        if self.gradient is None:  # has_jacobian() said no
            raise RuntimeError(f"{self.name()}: no gradient to differentiate by")
        ins = [ca.MX.sym(inames[i], self.get_sparsity_in(i)) for i in range(5)]
        out = ca.MX.sym(inames[5], 1, 1)  # the inputs' names, then the outputs'
        zeros = [ca.MX(1, self.get_sparsity_in(i).nnz()) for i in range(1, 5)]
        dH = self.gradient(*ins)[1].T
        return ca.Function(name, [*ins, out], [dH, *zeros], list(inames), list(onames), opts)

    def eval_buffer(self, arg: list, res: list) -> int:
        P, W, lam, f0, rng = (np.frombuffer(a, dtype=float) for a in arg)
        ranges = rng.astype(np.int32)
        n, mm = self.n, self.m * self.m
        first, last = ranges[: 3 * n], ranges[3 * n :]
        if self.kind == "hess":
            diag, cross = self.blocks[: n * mm], self.blocks[n * mm :]
            self.kernel.call(P, W, lam, f0, first, last, self.pairs, None, None, diag, cross,
                             self.step)  # fmt: skip
            np.take(self.blocks, self.nz_src, out=np.frombuffer(res[0], dtype=float))
            return 0
        grad = self.grad if self.kind == "grad" else None
        self.kernel.call(P, W, lam, f0, first, last, self.pairs, self.H, grad, None, None,
                         self.step)  # fmt: skip
        np.frombuffer(res[0], dtype=float)[:] = self.H
        if grad is not None:
            np.frombuffer(res[1], dtype=float)[:] = grad
        return 0
