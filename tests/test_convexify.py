"""The LAPACK eigenvalue clip of sqpmethod's Hessian (pursuit_nlp.convexify)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from pursuit_nlp.convexify import CASADI_BLOCK, ClippedHessian, clipped_options, hessian_blocks


def _function(blocks: list[np.ndarray], N: int) -> ca.Function:
    """``H(x, p, lam_f, lam_g)``: constant symmetric blocks on the given rows, scaled by lam_f."""
    M = np.zeros((N, N))
    for rows, B in blocks:
        M[np.ix_(rows, rows)] = B
    x, p, lf, lg = ca.MX.sym("x", N), ca.MX.sym("p", 1), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 1)
    H = lf * ca.DM(ca.sparsify(ca.DM(M)))
    return ca.Function(
        "nlp_hess_l", [x, p, lf, lg], [H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]
    )


def test_clipped_equals_the_eigen_clip_block_by_block():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4))
    B = rng.normal(size=(3, 3))
    blocks = [(np.array([0, 2, 5, 6]), A + A.T), (np.array([1, 3, 7]), B @ B.T + np.eye(3))]
    f = _function(blocks, 9)
    found, _ = hessian_blocks(f.sparsity_out(0))
    assert sorted(map(tuple, found)) == [(0, 2, 5, 6), (1, 3, 7)]
    clip = ClippedHessian("clip", f, 1e-7)
    out = np.array(clip(np.zeros(9), 0, 1.0, 0))
    for rows, M in blocks:
        w, V = np.linalg.eigh(M)
        np.testing.assert_allclose(
            out[np.ix_(rows, rows)], (V * np.maximum(w, 1e-7)) @ V.T, atol=1e-12
        )
    assert np.all(out[4] == 0) and np.all(out[:, 8] == 0)  # rows the pattern never touches
    assert np.linalg.eigvalsh(out[np.ix_([0, 2, 5, 6], [0, 2, 5, 6])]).min() >= 1e-7 * (1 - 1e-6)
    np.testing.assert_allclose(out[np.ix_([1, 3, 7], [1, 3, 7])], blocks[1][1], atol=1e-12)


def test_small_blocks_keep_casadis_clip():
    small = _function([(np.arange(4), np.eye(4))], 4)
    opts = {"convexify_strategy": "eigen-clip", "max_iter_eig": 10, "hess_lag": small}
    assert clipped_options(opts, small) == (opts, [])
    N = CASADI_BLOCK + 2
    big = _function([(np.arange(N), np.ones((N, N)))], N)
    opts = {"convexify_strategy": "eigen-clip", "max_iter_eig": 10, "hess_lag": big}
    out, keep = clipped_options(opts, big)
    assert out["convexify_strategy"] == "none" and "max_iter_eig" not in out and len(keep) == 1
    assert clipped_options({"convexify_strategy": "regularize"}, big)[1] == []
