"""Sparse LU factorisation for the matrices of a finite element model.

Every matrix femld factorises (``K``, ``C``, ``C + w K_t``, their blocks) has a symmetric
sparsity pattern and is, up to a positive row scaling, symmetric and positive definite or close
to it: ``C + diag(w) K_t = diag(w) (diag(w)^-1 C + K_t)``.  SuperLU's default (COLAMD column
ordering with partial pivoting) ignores both.  A minimum-degree ordering of ``A + A^T`` kept by
diagonal pivots (SuperLU's symmetric mode) fills far less: on a 9827-element 3D network
(45938 DOFs) it gives nnz(L + U) = 2.9e6 against 1.3e7, a factorisation of 0.27 s against
2.1 s and a solve of 6.5 ms against 19 ms, with a backward error of 4e-17 for both.

Diagonal pivots are stable for the row-scaled positive definite matrices above (no element
growth), but not for every matrix.  So each symmetric-mode factor is checked once on a
deterministic right-hand side and replaced by the default, pivoting factorisation where its
normwise backward error exceeds :data:`BACKWARD_TOL` or a pivot is zero.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: normwise backward error ``|A x - b| / (|A| |x|)`` (infinity norms) above which a
#: symmetric-mode factor is not trusted; stable factorisations give ~1e-16
BACKWARD_TOL = 1e-12
#: below this size the ordering does not matter and SuperLU's default is used
SMALL = 200


def _backward_error(A: sp.csc_matrix, lu: spla.SuperLU) -> float:
    x = np.cos(np.arange(A.shape[0]) * 0.7548776662466927)  # fixed, sign-mixing vector
    b = A @ x
    xh = lu.solve(b)
    if not np.isfinite(xh).all():
        return np.inf
    norm_a = float(abs(A).sum(axis=1).max())
    return float(np.abs(A @ xh - b).max() / max(norm_a * np.abs(xh).max(), np.finfo(float).tiny))


def sparse_lu(A) -> spla.SuperLU:
    """LU factors of a square sparse matrix with a (nearly) symmetric sparsity pattern.

    Parameters
    ----------
    A : scipy.sparse matrix (n, n)
        Real or complex.  Its pattern is symmetrised for the ordering; the values need not be.

    Returns
    -------
    scipy.sparse.linalg.SuperLU
        Factors with ``solve``; minimum-degree ordering on ``A + A^T`` with diagonal pivots
        where that is accurate (backward error <= :data:`BACKWARD_TOL`), otherwise SuperLU's
        default COLAMD ordering with partial pivoting.

    Raises
    ------
    RuntimeError
        From SuperLU, when ``A`` is singular (the default factorisation is the one that
        decides).
    """
    A = sp.csc_matrix(A)
    if A.shape[0] >= SMALL:
        try:
            lu = spla.splu(
                A,
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError:  # a zero pivot on the diagonal: pivoting decides below
            pass
        else:
            if _backward_error(A, lu) <= BACKWARD_TOL:
                return lu
    return spla.splu(A)


def sparse_solve(A, b: np.ndarray) -> np.ndarray:
    """``A^-1 b`` through :func:`sparse_lu` (``b`` of shape (n,) or (n, k))."""
    return sparse_lu(A).solve(np.asarray(b))
