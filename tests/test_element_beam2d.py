"""beam2d: symmetry, definiteness, null spaces, finite-difference checks, frame invariance."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from femld.elements.beam2d import Beam2D


def batch(n=3, EA=None, seed=0, membrane="averaged"):
    rng = np.random.default_rng(seed)
    X1 = rng.uniform(-1, 1, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)
    h = rng.uniform(0.1, 0.5, n)
    X2 = X1 + h[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    EI = rng.uniform(0.5, 2.0, n)
    ea = None if EA is None else EA * rng.uniform(0.5, 2.0, n)
    return Beam2D(X1, X2, EI, ea, {"membrane": membrane})


def rigid_modes(el):
    """Global element vectors of translation x, y and small rotation about node 1."""
    out = []
    for e in range(el.n_el):
        d = el.X2[e] - el.X1[e]
        tx = np.array([1, 0, 0, 1, 0, 0.0])
        ty = np.array([0, 1, 0, 0, 1, 0.0])
        rot = np.array([0, 0, 1, -d[1], d[0], 1.0])
        out.append(np.stack([tx, ty, rot]))
    return np.array(out)  # (n_el, 3, 6)


@pytest.mark.parametrize("EA", [None, 1e3])
def test_linear_stiffness_symmetric_psd_with_rigid_null_space(EA):
    el = batch(EA=EA)
    K = el.bending_stiffness() + el.axial_stiffness()
    assert np.allclose(K, np.swapaxes(K, 1, 2), atol=1e-12 * np.abs(K).max())
    R = rigid_modes(el)
    for e in range(el.n_el):
        w, V = np.linalg.eigh(K[e])
        tol = 1e-10 * w.max()
        assert w.min() > -tol, "stiffness must be positive semi-definite"
        # rigid-body motions are in the null space ...
        assert np.allclose(K[e] @ R[e].T, 0.0, atol=1e-9 * w.max())
        # ... and the null space is exactly them (+ axial stretch when EA is absent)
        expected = 3 if EA is not None else 4
        assert np.sum(np.abs(w) < tol) == expected


def test_bending_only_local_null_space_is_transverse_rigid_motion():
    el = batch(n=1)
    K = el.bending_stiffness()[0]
    # local transverse block (w1, t1, w2, t2)
    Kl = el.T[0] @ K @ el.T[0].T
    sub = Kl[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])]
    w = np.linalg.eigvalsh(sub)
    assert np.sum(np.abs(w) < 1e-10 * w.max()) == 2


def test_friction_symmetric_positive_definite():
    el = batch()
    C = el.friction(1.0, 0.3)
    for e in range(el.n_el):
        assert np.allclose(C[e], C[e].T)
        assert np.linalg.eigvalsh(C[e]).min() > 0
    # total transverse friction of a rigid translation = xi * length
    nrm = el.transverse_directions()[:, 0]
    for e in range(el.n_el):
        v = np.array([nrm[e, 0], nrm[e, 1], 0, nrm[e, 0], nrm[e, 1], 0])
        assert v @ C[e] @ v == pytest.approx(el.length[e])


def test_uniform_load_vector_sums_to_total_force():
    el = batch()
    f = el.distributed_load(np.array([0.3, -1.2]))
    assert np.allclose(f[:, [0, 1]] + f[:, [3, 4]], el.length[:, None] * [0.3, -1.2])


def fd_gradient(fun, x, h=1e-6):
    g = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        xp, xm = x.copy(), x.copy()
        xp[idx] += h
        xm[idx] -= h
        g[idx] = (fun(xp) - fun(xm)).sum() / (2 * h)
    return g


@pytest.mark.parametrize("EA", [None, 50.0])
@pytest.mark.parametrize("membrane", ["averaged", "full"])
def test_internal_force_and_tangent_match_finite_differences(EA, membrane):
    el = batch(n=3, EA=EA, membrane=membrane, seed=3)
    rng = np.random.default_rng(5)
    xe = 0.05 * rng.standard_normal((el.n_el, 6))
    f = el.internal_force(xe)
    f_fd = fd_gradient(lambda x: el.energy(x), xe)
    assert np.allclose(f, f_fd, rtol=1e-6, atol=1e-7 * np.abs(f).max()), "force != dU/dx"
    Kt = el.tangent_stiffness(xe)
    for j in range(6):
        xp, xm = xe.copy(), xe.copy()
        xp[:, j] += 1e-6
        xm[:, j] -= 1e-6
        col = (el.internal_force(xp) - el.internal_force(xm)) / 2e-6
        assert np.allclose(Kt[:, :, j], col, rtol=1e-5, atol=1e-6 * np.abs(Kt).max()), (
            f"tangent column {j} != d force / dx"
        )
    assert np.allclose(Kt, np.swapaxes(Kt, -1, -2))


def test_linear_energy_is_quadratic_form():
    el = batch(n=4)
    rng = np.random.default_rng(1)
    xe = rng.standard_normal((2, el.n_el, 6))
    K = el.bending_stiffness()
    U = 0.5 * np.einsum("bei,eij,bej->be", xe, K, xe)
    assert np.allclose(el.energy(xe), U)
    assert np.allclose(el.internal_force(xe), np.einsum("eij,bej->bei", K, xe))


@given(
    angle=st.floats(0, 2 * np.pi),
    shift=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    seed=st.integers(0, 2**16),
)
def test_energy_invariant_under_rotation_and_translation_of_reference(angle, shift, seed):
    """Rotating the element and its displacements together (and translating) changes nothing."""
    rng = np.random.default_rng(seed)
    X1 = rng.uniform(-1, 1, (2, 2))
    X2 = X1 + rng.uniform(0.2, 1.0, (2, 2))
    EI = np.array([1.0, 2.0])
    EA = np.array([30.0, 10.0])
    xe = 0.05 * rng.standard_normal((2, 6))
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    Rn = np.eye(6)
    Rn[:2, :2] = Rn[3:5, 3:5] = R
    X1r = X1 @ R.T + np.array(shift)
    X2r = X2 @ R.T + np.array(shift)
    for ea in (None, EA):
        a = Beam2D(X1, X2, EI, ea)
        b = Beam2D(X1r, X2r, EI, ea)
        Ua = a.energy(xe)
        Ub = b.energy(xe @ Rn.T)
        assert np.allclose(Ua, Ub, rtol=1e-9, atol=1e-14)
        fa = a.internal_force(xe)
        fb = b.internal_force(xe @ Rn.T)
        assert np.allclose(fa @ Rn.T, fb, atol=1e-9 * max(1.0, np.abs(fa).max()))


@given(t=st.tuples(st.floats(-1, 1), st.floats(-1, 1)), seed=st.integers(0, 1000))
def test_rigid_translation_costs_no_energy(t, seed):
    el = batch(n=3, EA=100.0, seed=seed)
    xe = np.tile([t[0], t[1], 0.0, t[0], t[1], 0.0], (el.n_el, 1))
    assert np.allclose(el.energy(xe), 0.0, atol=1e-20)


@given(phi=st.floats(-1e-3, 1e-3), seed=st.integers(0, 1000))
def test_small_rigid_rotation_costs_energy_of_order_phi4_only(phi, seed):
    """The fixed-frame von Karman element pays O(phi^4) for a rigid rotation (not O(phi^2))."""
    el = batch(n=3, EA=100.0, seed=seed)
    R = rigid_modes(el)[:, 2, :] * phi
    U = el.energy(R)
    scale = (el.EA * el.length).max()
    assert np.all(np.abs(U) <= scale * (phi**4 + 1e-24)), "rounding floor 1e-24"
    K = el.bending_stiffness() + el.axial_stiffness()
    assert np.allclose(np.einsum("ei,eij,ej->e", R, K, R), 0.0, atol=1e-12 * scale * phi**2)
