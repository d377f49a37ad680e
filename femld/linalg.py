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


# -- backends -------------------------------------------------------------------------------------
#: the factorisation backends: ``sparse-lu`` (SuperLU through :func:`sparse_lu`, always there)
#: and ``pardiso`` (Intel MKL PARDISO through the ``pypardiso`` package, the extra
#: ``femld[mkl]``).  On the 23 382-DOF 3D network of ``benchmarks/bench_periodic.py`` (5035
#: elements, ``C + dt K_t``, one thread) SuperLU took 104 ms per factorisation and PARDISO 70 ms
#: with its analysis, 31 ms for the numeric refactorisation alone, which a run with one
#: sparsity pattern needs after its first step.
BACKENDS = ("auto", "sparse-lu", "pardiso")
#: ``auto`` uses PARDISO, where installed, from this many unknowns on: below it SuperLU was as
#: fast or faster per member-step (48.7 against 49.5 ms at 9924 DOFs, 4.2 against 9.6 ms at
#: 694; ``benchmarks/bench_solver.py``), above it PARDISO pays (126 against 156 ms at 23 382)
PARDISO_MIN = 10_000


def pardiso_available() -> bool:
    """True when ``pypardiso`` and its MKL library load."""
    try:
        import pypardiso  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def resolve_backend(backend: str, n: int) -> str:
    """The backend ``backend`` names for a system of ``n`` unknowns: ``auto`` is ``pardiso``
    where it is installed and ``n >= PARDISO_MIN``, else ``sparse-lu``.  Raises ValueError
    for an unknown name or ``pardiso`` where it is not installed."""
    if backend not in BACKENDS:
        raise ValueError(f"solver backend {backend!r}: use one of {', '.join(BACKENDS)}")
    if backend == "auto":
        return "pardiso" if n >= PARDISO_MIN and pardiso_available() else "sparse-lu"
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
    steps of iterative refinement), and a failed one is replaced by :func:`sparse_lu`.
    """

    def __init__(self, backend: str = "auto"):
        self.requested = backend
        self._solver = None
        self._pattern = None
        self.backend: str | None = None
        #: factorisations by phase: ``analysed`` (with the symbolic analysis), ``numeric``
        self.counts = {"analysed": 0, "numeric": 0, "fallback": 0}

    def factor(self, A):
        A = sp.csr_matrix(A)
        if self.backend is None:
            self.backend = resolve_backend(self.requested, A.shape[0])
        if self.backend == "sparse-lu":
            self.counts["numeric"] += 1
            return sparse_lu(A.tocsc())
        return self._pardiso(A)

    def _pardiso(self, A: sp.csr_matrix):
        import pypardiso

        A.sort_indices()
        same = (
            self._pattern is not None
            and self._pattern[0].shape == A.indptr.shape
            and self._pattern[1].shape == A.indices.shape
            and np.array_equal(self._pattern[0], A.indptr)
            and np.array_equal(self._pattern[1], A.indices)
        )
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


class _PardisoFactor:
    """``solve(b)`` with a factorised PARDISO handle (phase 33)."""

    def __init__(self, solver, A: sp.csr_matrix):
        self._s, self._A = solver, A

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, float)
        x = self._s.solve(self._A, b)
        return x.reshape(b.shape)
