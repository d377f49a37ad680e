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
    if sp.isspmatrix_csc(A) or sp.isspmatrix_csr(A):  # the largest absolute row sum
        rows = (
            A.indices
            if sp.isspmatrix_csc(A)
            else np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        )
        norm_a = float(np.bincount(rows, weights=np.abs(A.data), minlength=A.shape[0]).max())
    else:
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


# -- backends -------------------------------------------------------------------------------------
#: the factorisation backends: ``sparse-lu`` (SuperLU through :func:`sparse_lu`, always there),
#: ``qdldl`` (the LDL^T factorisation of OSQP, a core dependency: AMD ordering and elimination
#: tree kept between the matrices of one pattern, numeric refactorisation after that, on the
#: symmetric form ``diag(w)^-1 (C + diag(w) K_t)``) and ``pardiso`` (Intel MKL PARDISO through
#: the ``pypardiso`` package, the extra ``femld[mkl]``).  On the 3D welded networks of
#: ``benchmarks/bench_periodic.py`` (``C + dt K_t``, one thread) a numeric refactorisation took
#: 4.9 / 20.0 / 78.7 ms with SuperLU and 1.6 / 9.6 / 64.8 ms with qdldl at 2 940 / 9 924 /
#: 23 382 DOFs, and 48.6 ms with PARDISO at 23 382 (``benchmarks/bench_solver.csv``).
BACKENDS = ("auto", "sparse-lu", "qdldl", "pardiso")
#: ``auto`` uses PARDISO, where installed, from this many unknowns on: below it SuperLU was as
#: fast or faster per member-step (48.7 against 49.5 ms at 9924 DOFs, 4.2 against 9.6 ms at
#: 694; ``benchmarks/bench_solver.py``), above it PARDISO pays (126 against 156 ms at 23 382)
PARDISO_MIN = 10_000


def qdldl_available() -> bool:
    """True when the ``qdldl`` package imports."""
    try:
        import qdldl  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def pardiso_available() -> bool:
    """True when ``pypardiso`` and its MKL library load."""
    try:
        import pypardiso  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def resolve_backend(backend: str, n: int) -> str:
    """The backend ``backend`` names for a system of ``n`` unknowns: ``auto`` is ``pardiso``
    where it is installed and ``n >= PARDISO_MIN``, else ``qdldl`` where it is installed and
    ``n >= SMALL``, else ``sparse-lu``.  Raises ValueError for an unknown name or a backend
    that is not installed."""
    if backend not in BACKENDS:
        raise ValueError(f"solver backend {backend!r}: use one of {', '.join(BACKENDS)}")
    if backend == "auto":
        if n >= PARDISO_MIN and pardiso_available():
            return "pardiso"
        return "qdldl" if n >= SMALL and qdldl_available() else "sparse-lu"
    if backend == "qdldl" and not qdldl_available():
        raise ValueError(
            "solver backend 'qdldl' needs the qdldl package (`pip install qdldl`), or use "
            "backend: auto (SuperLU without it)"
        )
    if backend == "pardiso" and not pardiso_available():
        raise ValueError(
            "solver backend 'pardiso' needs the pypardiso package and Intel MKL: "
            "`pip install femld[mkl]` (about 1 GB), or use backend: auto (SuperLU without it)"
        )
    return backend


class PatternSolver:
    """Factorisations of a sequence of matrices that share one sparsity pattern (``C + W K_t``
    over a run, for every member and step): the backend's symbolic analysis (ordering, elimination
    tree) is done for the first and kept, later matrices get the numeric factorisation only.

    ``factor(A)`` returns an object with ``solve(b)``, valid until the next ``factor``.  With
    ``sparse-lu`` every call is :func:`sparse_lu` (SuperLU keeps no analysis between
    factorisations; reusing its ordering saved 1-2 % there).  With ``pardiso`` the first matrix,
    or one whose pattern differs, runs PARDISO's phase 12 (analysis and factorisation), the
    others phase 22; each factor is checked on a fixed right-hand side like the symmetric-mode
    SuperLU factors (normwise backward error <= :data:`BACKWARD_TOL`, with PARDISO's two
    steps of iterative refinement), and a failed one is replaced by :func:`sparse_lu`.  With
    ``qdldl`` the first matrix of a pattern is ordered and analysed (``qdldl.Solver``), the
    others refactorised (``update``), each checked the same way.
    """

    def __init__(self, backend: str = "auto"):
        self.requested = backend
        self._solver = None
        self._pattern = None
        self.backend: str | None = None
        #: factorisations by phase: ``analysed`` (with the symbolic analysis), ``numeric``
        self.counts = {"analysed": 0, "numeric": 0, "fallback": 0}

    def factor(self, A, row_scale: np.ndarray | None = None):
        """A factor of ``A`` with ``solve(b)``; ``row_scale`` (n,), positive, where ``A`` is
        ``diag(row_scale)`` times a symmetric matrix (``C + diag(w) K_t`` with ``C`` zero on
        the rows where ``w`` differs: the fast-axial rows), which ``qdldl`` factors."""
        if self.backend is None:
            self.backend = resolve_backend(self.requested, A.shape[0])
        if self.backend == "sparse-lu":
            self.counts["numeric"] += 1
            return sparse_lu(sp.csc_matrix(A))
        if self.backend == "qdldl":
            return self._qdldl(A, row_scale)
        return self._pardiso(sp.csr_matrix(A))

    def _same_pattern(self, A) -> bool:
        return (
            self._pattern is not None
            and self._pattern[0].shape == A.indptr.shape
            and self._pattern[1].shape == A.indices.shape
            and np.array_equal(self._pattern[0], A.indptr)
            and np.array_equal(self._pattern[1], A.indices)
        )

    def _qdldl(self, A, row_scale: np.ndarray | None):
        """LDL^T of ``S = diag(row_scale)^-1 A`` (symmetric): the ordering and elimination
        tree of the first matrix of a pattern kept (``qdldl.Solver.update``), the upper
        triangle of ``S`` gathered through indices kept per pattern.  ``S`` is not pivoted,
        and qdldl reads its upper triangle only, so each factor is checked like PARDISO's
        (backward error of ``A`` on a fixed right-hand side): an asymmetric ``S`` or an
        unstable factor goes to :func:`sparse_lu`."""
        import qdldl

        A = sp.csc_matrix(A)
        A.sort_indices()
        n = A.shape[0]
        w = np.ones(n) if row_scale is None else np.asarray(row_scale, float)
        same = self._solver is not None and self._same_pattern(A)
        if not same:
            col = np.repeat(np.arange(n), np.diff(A.indptr))
            keep = A.indices <= col  # the upper triangle, diagonal included
            ptr = np.concatenate([[0], np.cumsum(np.bincount(col[keep], minlength=n))])
            self._triu = (keep, A.indices[keep], ptr)
        keep, ind, ptr = self._triu
        U = sp.csc_matrix(((A.data / w[A.indices])[keep], ind, ptr), shape=A.shape)
        try:
            if same:
                self._solver.update(U, upper=True)
                self.counts["numeric"] += 1
            else:
                self._solver = qdldl.Solver(U, upper=True)
                self._pattern = (A.indptr.copy(), A.indices.copy())
                self.counts["analysed"] += 1
        except (ValueError, RuntimeError):  # a zero pivot, a pattern without its diagonal
            self._solver = self._pattern = None
            self.counts["fallback"] += 1
            return sparse_lu(A)
        fac = _QdldlFactor(self._solver, w)
        if _backward_error(A, fac) > BACKWARD_TOL:
            self.counts["fallback"] += 1
            return sparse_lu(A)
        return fac

    def _pardiso(self, A: sp.csr_matrix):
        import pypardiso

        A.sort_indices()
        same = self._same_pattern(A)
        if self._solver is None:
            self._solver = pypardiso.PyPardisoSolver(mtype=11)  # real, structurally symmetric
        s = self._solver
        zero = np.zeros((A.shape[0], 1))
        if same and hasattr(s, "_call_pardiso"):
            # numeric factorisation with the kept analysis (phase 22): pypardiso has no public
            # call for it, so its internal one is used where it exists, phase 12 otherwise
            s.set_phase(22)
            s._call_pardiso(A, zero)
            s.factorized_A = A.copy()
            self.counts["numeric"] += 1
        else:
            s.factorize(A)  # phase 12: analysis and numeric factorisation
            self._pattern = (A.indptr.copy(), A.indices.copy())
            self.counts["analysed"] += 1
        fac = _PardisoFactor(s, A)
        if _backward_error(A.tocsc(), fac) > BACKWARD_TOL:
            self.counts["fallback"] += 1
            return sparse_lu(A.tocsc())
        return fac


class _QdldlFactor:
    """``solve(b)`` with a qdldl factor of ``diag(w)^-1 A``: ``x = S^-1 (b / w)`` (b of shape
    (n,) or (n, k))."""

    def __init__(self, solver, w: np.ndarray):
        self._s, self._w = solver, w

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, float)
        if b.ndim == 1:
            return np.asarray(self._s.solve(b / self._w))
        out = np.empty_like(b)
        for k in range(b.shape[1]):
            out[:, k] = self._s.solve(b[:, k] / self._w)
        return out


class _PardisoFactor:
    """``solve(b)`` with a factorised PARDISO handle (phase 33)."""

    def __init__(self, solver, A: sp.csr_matrix):
        self._s, self._A = solver, A

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, float)
        x = self._s.solve(self._A, b)
        return x.reshape(b.shape)
