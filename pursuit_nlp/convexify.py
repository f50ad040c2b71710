"""sqpmethod's convexification of the Lagrangian's Hessian, by LAPACK.

sqpmethod's QP needs a positive definite Hessian; CasADi's ``convexify_strategy:
eigen-clip`` clips the eigenvalues below a margin to the margin, block by block, with its
own Schur iteration.  On the coupled blocks of a fleet of about 30 pursuers or more that
iteration runs out of steps and sqpmethod stops at iteration 0
("Failure in convexification"); a limit large enough makes building the solver slow.
:class:`ClippedHessian` does the same clipping with LAPACK's symmetric eigensolver
(``dsyevd``, which wastes less of a busy machine on threads than NumPy's default for
these small blocks) on each connected block of the Hessian's pattern, and the
solver is then built with CasADi's convexification off (:func:`clipped_options`), where a
block of the Hessian has more than :data:`CASADI_BLOCK` rows.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg import eigh
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["CASADI_BLOCK", "MARGIN", "ClippedHessian", "clipped_options", "hessian_blocks"]

#: The smallest eigenvalue kept (CasADi's ``convexify_margin`` default).
MARGIN = 1e-7
#: The largest Hessian block left to CasADi's own eigen-clip.  Its iteration converges on
#: blocks of this size (the fleets of the paper, whose numbers it keeps bit for bit); above
#: it, LAPACK's.
CASADI_BLOCK = 40


def hessian_blocks(sp: ca.Sparsity) -> tuple[list[np.ndarray], np.ndarray]:
    """The connected blocks of a symmetric pattern (rows of each, rows it never touches left
    out), and each row's block label."""
    N = sp.size1()
    rows, cols = (np.array(v, dtype=np.intp) for v in sp.get_triplet())
    graph = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(N, N))
    count, label = connected_components(graph, directed=False)
    used = np.zeros(N, dtype=bool)
    used[rows] = True
    blocks = [b for b in (np.flatnonzero((label == c) & used) for c in range(count)) if b.size]
    return blocks, label


class ClippedHessian(ca.Callback):
    """The Lagrangian's Hessian ``hess_l(x, p, lam_f, lam_g)`` with its eigenvalues below
    ``margin`` set to ``margin``, on each connected block of its pattern (as
    ``eigen-clip``).  The output is dense on each block; rows the pattern never touches stay
    empty."""

    def __init__(self, name: str, hess_l: ca.Function, margin: float = MARGIN) -> None:
        ca.Callback.__init__(self)
        self.inner, self.margin = hess_l, margin
        self._buffer, self._trigger = hess_l.buffer()
        sp = hess_l.sparsity_out(0)
        N = sp.size1()
        rows, cols = (np.array(v, dtype=np.intp) for v in sp.get_triplet())
        self._nz = np.zeros(sp.nnz())
        self._buffer.set_res(0, memoryview(self._nz))  # type: ignore[call-arg, arg-type]
        blocks, label = hessian_blocks(sp)
        # each input nonzero's block and its place in the block's dense matrix
        local = np.empty(N, dtype=np.intp)
        for b in blocks:
            local[b] = np.arange(b.size)
        which = label[rows]
        self._blocks = []
        for b in blocks:
            mine = np.flatnonzero(which == label[b[0]])
            self._blocks.append((b.size, mine, local[rows[mine]] * b.size + local[cols[mine]]))
        r = np.concatenate([np.repeat(b, b.size) for b in blocks])
        c = np.concatenate([np.tile(b, b.size) for b in blocks])
        order = np.lexsort((r, c))
        self.sp_out = ca.Sparsity.triplet(N, N, r[order].tolist(), c[order].tolist())
        slot = np.empty(len(order), dtype=np.intp)
        slot[order] = np.arange(len(order))  # output nonzero of each block entry (row-major)
        self._slots, start = [], 0
        for b in blocks:
            self._slots.append(slot[start : start + b.size**2])
            start += b.size**2
        self.construct(name, {})

    def get_n_in(self) -> int:
        return self.inner.n_in()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return self.inner.name_in(i)

    def get_name_out(self, i: int) -> str:
        return self.inner.name_out(i)

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self.inner.sparsity_in(i)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self.sp_out

    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg: list, res: list) -> int:
        for i in range(self.inner.n_in()):
            self._buffer.set_arg(i, arg[i])  # type: ignore[call-arg, arg-type]
        self._trigger()
        out = np.frombuffer(res[0], dtype=float)
        for (size, mine, where), slots in zip(self._blocks, self._slots, strict=True):
            dense = np.zeros(size * size)
            dense[where] = self._nz[mine]
            w, V = eigh(dense.reshape(size, size), driver="evd", check_finite=False)
            out[slots] = ((V * np.maximum(w, self.margin)) @ V.T).ravel()
        return 0


def clipped_options(opts: dict[str, Any], hess_l: ca.Function) -> tuple[dict[str, Any], list]:
    """sqpmethod's options ``opts`` with CasADi's eigen-clip replaced by :class:`ClippedHessian`
    of ``hess_l`` (when they ask for eigen-clip; else as they are), and the callbacks to
    keep alive as long as the solver."""
    if opts.get("convexify_strategy") != "eigen-clip":
        return opts, []
    blocks, _ = hessian_blocks(hess_l.sparsity_out(0))
    if max((b.size for b in blocks), default=0) <= CASADI_BLOCK:
        return opts, []
    margin = float(opts.get("convexify_margin", MARGIN))
    clip = ClippedHessian(f"{hess_l.name()}_clipped", hess_l, margin)
    names = [hess_l.name_in(i) for i in range(hess_l.n_in())]
    ins = [ca.MX.sym(nm, hess_l.sparsity_in(i)) for i, nm in enumerate(names)]
    wrapped = ca.Function(hess_l.name(), ins, [clip(*ins)], names, [hess_l.name_out(0)])
    out = {k: v for k, v in opts.items() if k not in ("max_iter_eig", "convexify_margin")}
    out.update(convexify_strategy="none", hess_lag=wrapped)
    return out, [clip]
