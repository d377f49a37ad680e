"""The sparse LU of femld.linalg: accurate on every matrix, diagonal pivots only where stable."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import given, settings
from hypothesis import strategies as st

from femld.linalg import BACKWARD_TOL, SMALL, sparse_lu, sparse_solve


def _spd(n: int, seed: int, density: float = 0.01) -> sp.csc_matrix:
    R = sp.random(n, n, density=density, random_state=seed, format="csr")
    return (R @ R.T + sp.identity(n)).tocsc()


def _symmetric_mode(lu) -> bool:
    """A diagonal-pivot factor of a symmetric-mode ordering has ``perm_r == perm_c``."""
    return bool(np.array_equal(lu.perm_r, lu.perm_c))


@settings(max_examples=20, deadline=None)
@given(
    n=st.integers(SMALL, 600),
    seed=st.integers(0, 2**31 - 1),
    scale_exp=st.floats(-8, 8),
)
def test_row_scaled_spd_is_solved_to_round_off(n, seed, scale_exp):
    # C + diag(w) K: a positive row scaling of a symmetric positive definite matrix, with the
    # scales of the integrators' rows (theta dt on slow rows, 1 on the algebraic axial ones)
    rng = np.random.default_rng(seed)
    A0 = _spd(n, seed % 2**32)
    w = np.where(rng.random(n) < 0.3, 1.0, 10.0**scale_exp)
    A = (sp.diags(w) @ A0).tocsc()
    x = rng.standard_normal(n)
    lu = sparse_lu(A)
    xh = lu.solve(A @ x)
    backward = np.abs(A @ xh - A @ x).max() / (abs(A).sum(axis=1).max() * np.abs(xh).max())
    assert backward < 1e-14, f"backward error {backward:.3g} (stable LU: ~1e-16)"
    assert _symmetric_mode(lu), "a row-scaled SPD matrix needs no pivoting"


def test_matrix_that_needs_pivots_falls_back_to_partial_pivoting():
    # a zero diagonal: the symmetric mode meets a zero pivot, the default factor is used
    n = 2 * SMALL
    rng = np.random.default_rng(3)
    offd = sp.diags(rng.uniform(1.0, 2.0, n // 2))
    Z = sp.csr_matrix((n // 2, n // 2))
    A = sp.bmat([[Z, offd], [offd, Z]]).tocsc()
    x = rng.standard_normal(n)
    xh = sparse_solve(A, A @ x)
    assert np.allclose(xh, x, rtol=1e-12, atol=1e-12)
    # a tiny diagonal: no zero pivot, but diagonal pivots would grow the factors by 1e12
    A2 = (A + 1e-12 * sp.identity(n)).tocsc()
    lu = sparse_lu(A2)
    xh = lu.solve(A2 @ x)
    assert np.allclose(xh, x, rtol=1e-9, atol=1e-9)
    assert not _symmetric_mode(lu), "the unstable diagonal-pivot factor must be replaced"


def test_singular_matrix_raises():
    A = _spd(SMALL + 10, 1).tolil()
    A[5, :] = 0.0
    A[:, 5] = 0.0
    with pytest.raises(RuntimeError):
        sparse_lu(A.tocsc())


def test_complex_and_multiple_right_hand_sides():
    A = (_spd(300, 7) + 0.3j * sp.identity(300)).tocsc()
    rng = np.random.default_rng(2)
    X = rng.standard_normal((300, 3)) + 1j * rng.standard_normal((300, 3))
    assert np.allclose(sparse_solve(A, A @ X), X, rtol=1e-12, atol=1e-12)


def test_fill_of_a_filament_network_tangent_is_below_colamd():
    # the reason for the module: on a crosslinked network the minimum-degree ordering of
    # A + A^T keeps far fewer factor entries than SuperLU's default column ordering
    from femld.model import Model
    from femld.networks import random_network_3d
    from femld.scene import ThermalBath

    spec = random_network_3d(
        density=50.0, box=1.25, seed=0, bath=ThermalBath(kT=1.0, xi=1.0, noise="consistent")
    )
    model = Model.from_spec(spec)
    A = (model.C + 1e-6 * model.K).tocsc()
    lu, ref = sparse_lu(A), spla.splu(A)
    assert _symmetric_mode(lu)
    nnz, nnz_ref = lu.L.nnz + lu.U.nnz, ref.L.nnz + ref.U.nnz
    assert nnz < 0.6 * nnz_ref, f"nnz(L+U) {nnz} against COLAMD's {nnz_ref}"
    assert BACKWARD_TOL <= 1e-12
