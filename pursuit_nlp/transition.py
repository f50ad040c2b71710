"""The one-step transition of a density on the grid: eq. 1's Gaussian kernel on node masses.

The mass of node ``q`` moves to the node masses of ``N(A q + B mu_w, B Sigma_w B^T)``,
computed with :func:`~pursuit_nlp.masses.gaussian_masses` (so singular noise is handled
the same way the planner's weights handle it).  With ``A = I`` on a midpoint grid the
kernel is the same stencil for every node and a step is a convolution (by FFT);
otherwise a sparse ``K x K`` matrix is built once.  Mass the kernel carries out of Q is
dropped (the caller books it).  The tracking filter's prediction
(:mod:`pursuit_nlp.beliefs`) and the diffusion of prior heat maps
(:mod:`pursuit_nlp.heat_maps`) are this one kernel.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.fft import fftn, ifftn, irfft, next_fast_len, rfft, rfftn

from .masses import gaussian_masses
from .quadrature import Quadrature, integration_grid
from .scenario import Grid, Region, Target

__all__ = ["TransitionKernel", "convolve_stencils", "stencil_spectra"]

#: Node masses below this (in absolute value) are dropped from a sparse kernel.
_SPARSE_TOL = 1e-15


class TransitionKernel:
    """The one-step transition of one target's density (eq. 1) on a grid.

    Parameters
    ----------
    target
        The target (its ``A``, ``B``, ``w_mean``, ``w_cov``).
    quad, region, grid
        The integration grid, the box Q and the grid's settings.
    """

    def __init__(self, target: Target, quad: Quadrature, region: Region, grid: Grid) -> None:
        A, B = np.asarray(target.A, dtype=float), np.asarray(target.B, dtype=float)
        self.quad = quad
        drift = B @ target.w_mean
        noise = B @ target.w_cov @ B.T
        noise = 0.5 * (noise + noise.T)
        m = quad.dim
        self.stencil: np.ndarray | None = None
        self.matrix: sparse.csr_matrix | None = None
        self._spectra: tuple[np.ndarray, tuple[int, ...]] | None = None
        if np.array_equal(A, np.eye(m)) and grid.rule == "midpoint":
            h = quad.cell_width
            sd = np.sqrt(np.clip(np.diag(noise), 0.0, None))
            r = np.ceil((6.5 * sd + np.abs(drift)) / h).astype(int) + 2
            local = Region(-(r + 0.5) * h, (r + 0.5) * h)
            lgrid = Grid(tuple(int(k) for k in 2 * r + 1), "midpoint")
            lquad = integration_grid(local, lgrid)
            S = gaussian_masses(lquad, local, drift[None], noise[None])[0]
            self.stencil = S.reshape(lquad.shape)
            self.radius = r
        else:
            K = quad.size
            means = quad.nodes @ A.T + drift
            rows = []
            chunk = 256
            for k in range(0, K, chunk):
                blk = gaussian_masses(
                    quad,
                    region,
                    means[k : k + chunk],
                    np.broadcast_to(noise, (min(chunk, K - k), m, m)).copy(),
                )
                blk[np.abs(blk) < _SPARSE_TOL] = 0.0
                rows.append(sparse.csr_matrix(blk))
            self.matrix = sparse.vstack(rows).tocsr()  # (source, destination)

    def predict(self, masses: np.ndarray) -> np.ndarray:
        """Node masses one step on (mass leaving Q is dropped: the caller books it outside)."""
        if self.stencil is not None:
            if self._spectra is None:  # made once: a map's weights predict every step
                self._spectra = stencil_spectra([self], self.radius)
            spectra, fshape = self._spectra
            return convolve_stencils(masses[None], self.quad.shape, spectra, fshape, self.radius)[0]
        assert self.matrix is not None
        return np.asarray(self.matrix.T @ masses).ravel()


def stencil_spectra(
    kernels: list[TransitionKernel], radius: np.ndarray
) -> tuple[np.ndarray, tuple[int, ...]]:
    """The stencils' spectra, each padded into a box of half-width ``radius`` and to the
    FFT size of the grid plus that box, for :func:`convolve_stencils`."""
    shape = np.array(kernels[0].quad.shape)
    # a circular convolution of length L >= n + r agrees with the linear one on the n
    # cropped nodes (what wraps around lands in the r padding nodes beyond them); of those
    # lengths, the fast ones (small primes)
    fshape = tuple(next_fast_len(int(v), real=True) for v in shape + radius)
    spectra = []
    for k in kernels:
        assert k.stencil is not None
        box = np.zeros(tuple(int(v) for v in 2 * radius + 1))
        box[
            tuple(slice(int(a - b), int(a + b) + 1) for a, b in zip(radius, k.radius, strict=True))
        ] = k.stencil
        spectra.append(rfftn(box, fshape, axes=tuple(range(box.ndim))))
    return np.stack(spectra), fshape


def convolve_stencils(
    masses: np.ndarray,
    shape: tuple[int, ...],
    spectra: np.ndarray,
    fshape: tuple[int, ...],
    radius: np.ndarray,
) -> np.ndarray:
    """Node masses ``(b, K)`` convolved with the stencils of ``spectra``, cropped to the grid."""
    axes = tuple(range(1, len(shape) + 1))
    grids = masses.reshape((masses.shape[0], *shape))
    # both transforms axis by axis, so that the last axis's real transform runs on the
    # grid's rows only, not on the padding's: forward, it comes first (before the leading
    # axes are padded); inverse, last (after they are cropped)
    spectrum = rfft(grids, fshape[-1], axis=-1)
    if len(axes) > 1:
        spectrum = fftn(spectrum, fshape[:-1], axes=axes[:-1], overwrite_x=True)
    spectrum *= spectra
    crop = tuple(slice(int(r), int(r) + n) for r, n in zip(radius, shape, strict=True))
    if len(axes) > 1:
        spectrum = ifftn(spectrum, axes=axes[:-1], overwrite_x=True)[(slice(None), *crop[:-1])]
    full = irfft(spectrum, fshape[-1], axis=-1)
    return full[..., crop[-1]].reshape(masses.shape[0], -1)
