"""beam3d: frame, symmetry, null spaces, signs, finite differences, invariance, beam2d limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from femld.elements.beam2d import Beam2D
from femld.elements.beam3d import Beam3D, frame

#: global 3D DOFs of a planar (xy) node pair that beam2d carries: ux, uy, rz at both nodes
PLANAR = np.array([0, 1, 5, 6, 7, 11])


def unit_vectors(rng, n):
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_rotation(rng):
    Q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(r))
    return Q if np.linalg.det(Q) > 0 else -Q


def batch(n=3, EA=None, seed=0, membrane="averaged", directions=None):
    """``n`` random elements, or one per given tangent direction."""
    rng = np.random.default_rng(seed)
    if directions is not None:
        t = np.asarray(directions, float)
        t = t / np.linalg.norm(t, axis=1, keepdims=True)
        n = len(t)
    X1 = rng.uniform(-1, 1, (n, 3))
    if directions is None:
        t = unit_vectors(rng, n)
    h = rng.uniform(0.1, 0.5, n)
    X2 = X1 + h[:, None] * t
    EI = rng.uniform(0.5, 2.0, n)
    ea = None if EA is None else EA * rng.uniform(0.5, 2.0, n)
    return Beam3D(X1, X2, EI, ea, {"membrane": membrane})


#: tangents that exercise both branches of the frame rule, including exactly vertical ones
AWKWARD = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0], [0.3, 0.1, 0.95], [0.5, 0.5, 0.7]]


def node_pair(t1, r1, t2, r2):
    return np.concatenate([t1, r1, t2, r2])


def rigid_modes(el):
    """Global element vectors of the 3 translations and the 3 small rotations about node 1."""
    out = []
    I = np.eye(3)
    for e in range(el.n_el):
        d = el.X2[e] - el.X1[e]
        modes = [node_pair(I[a], 0 * I[a], I[a], 0 * I[a]) for a in range(3)]
        modes += [node_pair(0 * I[a], I[a], np.cross(I[a], d), I[a]) for a in range(3)]
        out.append(np.stack(modes))
    return np.array(out)  # (n_el, 6, 12)


def twist_and_stretch(el):
    """Relative twist about e1 (zero stiffness: torsion is not modelled) and axial stretch."""
    z = np.zeros(3)
    t = el.tangent
    twist = np.array([node_pair(z, z, z, t[e]) for e in range(el.n_el)])
    stretch = np.array([node_pair(z, z, t[e], z) for e in range(el.n_el)])
    return twist, stretch


def test_frame_is_right_handed_orthonormal_and_matches_beam2d_in_plane():
    rng = np.random.default_rng(0)
    t = np.concatenate([unit_vectors(rng, 50), np.array(AWKWARD, float)])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    R = frame(t)
    assert np.allclose(np.einsum("eij,ekj->eik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 0], t)
    # xy-plane filaments: e2 is beam2d's normal (-t_y, t_x), e3 = z_hat
    a = rng.uniform(0, 2 * np.pi, 20)
    Rp = frame(np.stack([np.cos(a), np.sin(a), 0 * a], 1))
    assert np.allclose(Rp[:, 1], np.stack([-np.sin(a), np.cos(a), 0 * a], 1))
    assert np.allclose(Rp[:, 2], [0, 0, 1])
    el = batch(directions=AWKWARD)
    assert np.allclose(el.transverse_directions(), el.R[:, 1:])
    assert np.allclose(el.bending_rotation_directions(), el.R[:, 1:])
    assert el.transverse_directions().shape == (len(AWKWARD), 2, 3)


def test_unknown_membrane_option_is_rejected():
    with pytest.raises(ValueError, match="membrane"):
        batch(EA=1.0, membrane="exact")
    with pytest.raises(ValueError, match="not understood"):
        Beam3D(np.zeros((1, 3)), np.ones((1, 3)), 1.0, None, {"torsion": 1.0})


@pytest.mark.parametrize("EA", [None, 1e3])
def test_linear_stiffness_symmetric_psd_with_rigid_and_twist_null_space(EA):
    el = batch(n=4, EA=EA)
    K = el.bending_stiffness() + el.axial_stiffness()
    assert np.allclose(K, np.swapaxes(K, 1, 2), atol=1e-12 * np.abs(K).max())
    R = rigid_modes(el)
    twist, stretch = twist_and_stretch(el)
    for e in range(el.n_el):
        w, V = np.linalg.eigh(K[e])
        tol = 1e-10 * w.max()
        assert w.min() > -tol, "stiffness must be positive semi-definite"
        null = [*R[e], twist[e]] + ([] if EA is not None else [stretch[e]])
        N = np.array(null)
        assert np.linalg.matrix_rank(N) == len(null)
        # the 6 rigid motions (with coupled rotations) and the twist are in the null space ...
        assert np.allclose(K[e] @ N.T, 0.0, atol=1e-9 * w.max())
        # ... and the null space is exactly them: 7 with EA, 8 without (+ axial stretch)
        assert np.sum(np.abs(w) < tol) == (7 if EA is not None else 8) == len(null)


def test_signs_of_both_bending_planes_on_a_parabola():
    """v = x^2 along e2 (v' = theta_3) and w = x^2 along e3 (w' = -theta_2) in global DOFs."""
    el = batch(n=5, EA=None, seed=2, directions=unit_vectors(np.random.default_rng(7), 5))
    h = el.length
    e2, e3 = el.R[:, 1], el.R[:, 2]
    z = np.zeros((el.n_el, 3))
    # v(x) = x^2: v1 = 0, v'(0) = 0, v2 = h^2, v'(h) = 2h; rotation vector theta_3 e3
    xv = np.concatenate([z, z, (h**2)[:, None] * e2, (2 * h)[:, None] * e3], axis=1)
    # w(x) = x^2: rotation vector theta_2 e2 with theta_2 = -w'
    xw = np.concatenate([z, z, (h**2)[:, None] * e3, -(2 * h)[:, None] * e2], axis=1)
    for xe, n in ((xv, e2), (xw, e3)):
        # curvature 2: U = EI/2 * 4 * h
        assert np.allclose(el.energy(xe), 2.0 * el.EI * h)
        # work of a uniform load q n equals int q x^2 dx = q h^3 / 3
        f = el.distributed_load(1.7 * n)
        assert np.allclose(np.einsum("ei,ei->e", f, xe), 1.7 * h**3 / 3)
        # drag: int xi (x^2)^2 dx = xi h^5 / 5
        C = el.friction(0.8, 0.3)
        assert np.allclose(np.einsum("ei,eij,ej->e", xe, C, xe), 0.8 * h**5 / 5)
    # the two planes do not couple
    K = el.bending_stiffness()
    assert np.allclose(np.einsum("ei,eij,ej->e", xv, K, xw), 0.0, atol=1e-12)


def test_friction_symmetric_psd_rigid_translations_and_rotations():
    el = batch(n=4, directions=None, seed=4)
    xi, xi_ax = 1.3, 0.4
    C = el.friction(xi, xi_ax)
    twist, _ = twist_and_stretch(el)
    z = np.zeros(3)
    for e in range(el.n_el):
        assert np.allclose(C[e], C[e].T)
        w = np.linalg.eigvalsh(C[e])
        assert w.min() > -1e-12 * w.max()
        assert np.sum(w < 1e-10 * w.max()) == 2, "only the two twists are drag-free"
        assert C[e] @ twist[e] == pytest.approx(np.zeros(12), abs=1e-12)
        h = el.length[e]
        e1, e2, e3 = el.R[e]
        for n, expected in ((e1, xi_ax * h), (e2, xi * h), (e3, xi * h)):
            v = node_pair(n, z, n, z)
            assert v @ C[e] @ v == pytest.approx(expected)
        # rigid rotation about e2 / e3 through node 1: int xi x^2 dx = xi h^3 / 3
        for axis in (e2, e3):
            v = node_pair(z, axis, np.cross(axis, h * e1), axis)
            assert v @ C[e] @ v == pytest.approx(xi * h**3 / 3)


def test_uniform_loads_sum_to_total_force_and_unit_loads_agree():
    el = batch(n=5, seed=1, directions=None)
    q = np.array([0.3, -1.2, 0.7])
    f = el.distributed_load(q)
    assert np.allclose(f[:, 0:3] + f[:, 6:9], el.length[:, None] * q)
    # moments about node 1 balance: h e1 x f2 + m1 + m2 = h^2/2 e1 x q
    d = el.X2 - el.X1
    M = np.cross(d, f[:, 6:9]) + f[:, 3:6] + f[:, 9:12]
    assert np.allclose(M, 0.5 * np.cross(d, el.length[:, None] * q))
    g = el.uniform_transverse_unit_loads()
    ga = el.uniform_axial_unit_loads()
    assert g.shape == (el.n_el, 2, 12) and ga.shape == (el.n_el, 1, 12)
    for k in range(2):
        assert np.allclose(g[:, k], el.distributed_load(el.R[:, k + 1]))
    assert np.allclose(ga[:, 0], el.distributed_load(el.tangent))
    # per-element load arrays broadcast
    qe = np.random.default_rng(0).standard_normal((el.n_el, 3))
    fe = el.distributed_load(qe)
    assert np.allclose(fe[2], el.distributed_load(qe[2])[2])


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
    dirs = np.concatenate([unit_vectors(np.random.default_rng(9), 3), [[0, 0, 1.0]]])
    el = batch(n=4, EA=EA, membrane=membrane, seed=3, directions=dirs)
    rng = np.random.default_rng(5)
    xe = 0.05 * rng.standard_normal((el.n_el, 12))
    f = el.internal_force(xe)
    f_fd = fd_gradient(lambda x: el.energy(x), xe)
    assert np.allclose(f, f_fd, rtol=1e-6, atol=1e-7 * np.abs(f).max()), "force != dU/dx"
    Kt = el.tangent_stiffness(xe)
    for j in range(12):
        xp, xm = xe.copy(), xe.copy()
        xp[:, j] += 1e-6
        xm[:, j] -= 1e-6
        col = (el.internal_force(xp) - el.internal_force(xm)) / 2e-6
        assert np.allclose(Kt[:, :, j], col, rtol=1e-5, atol=1e-6 * np.abs(Kt).max()), (
            f"tangent column {j} != d force / dx"
        )
    assert np.allclose(Kt, np.swapaxes(Kt, -1, -2))
    # at zero displacement the tangent is the linear stiffness
    K0 = el.bending_stiffness() + el.axial_stiffness()
    assert np.allclose(el.tangent_stiffness(np.zeros_like(xe)), K0)
    # the averaged strain is the Gauss mean of the pointwise one (full) / the strain (averaged)
    q = el._q(xe)
    eps, _ = el._strain(q, el._M)
    assert np.allclose(el.axial_strain(xe), eps @ el._w)


@pytest.mark.parametrize("membrane", ["averaged", "full"])
def test_ensemble_axes_match_per_sample_evaluation(membrane):
    el = batch(n=3, EA=20.0, membrane=membrane, seed=6)
    xe = 0.05 * np.random.default_rng(2).standard_normal((2, 3, el.n_el, 12))
    U, f, K, eps = (
        el.energy(xe),
        el.internal_force(xe),
        el.tangent_stiffness(xe),
        el.axial_strain(xe),
    )
    assert U.shape == (2, 3, el.n_el) and eps.shape == (2, 3, el.n_el)
    assert f.shape == xe.shape and K.shape == (2, 3, el.n_el, 12, 12)
    for idx in np.ndindex(2, 3):
        assert np.allclose(U[idx], el.energy(xe[idx]))
        assert np.allclose(f[idx], el.internal_force(xe[idx]))
        assert np.allclose(K[idx], el.tangent_stiffness(xe[idx]))
        assert np.allclose(eps[idx], el.axial_strain(xe[idx]))


def test_linear_energy_is_quadratic_form():
    el = batch(n=4)
    xe = np.random.default_rng(1).standard_normal((2, el.n_el, 12))
    K = el.bending_stiffness()
    assert np.allclose(el.energy(xe), 0.5 * np.einsum("bei,eij,bej->be", xe, K, xe))
    assert np.allclose(el.internal_force(xe), np.einsum("eij,bej->bei", K, xe))
    assert np.allclose(el.tangent_stiffness(xe), np.broadcast_to(K, (2, *K.shape)))
    assert np.allclose(el.axial_stiffness(), 0.0)


@given(psi=st.floats(0, 2 * np.pi), seed=st.integers(0, 2**16))
def test_element_is_invariant_to_a_twist_of_its_frame_about_the_tangent(psi, seed):
    """e2 is an arbitrary choice: turning (e2, e3) about e1 changes no energy, force, drag."""
    rng = np.random.default_rng(seed)
    dirs = np.concatenate([unit_vectors(rng, 2), [[0, 0, 1.0]]])
    for ea, membrane in ((None, "averaged"), (40.0, "averaged"), (40.0, "full")):
        a = batch(n=3, EA=ea, membrane=membrane, seed=seed, directions=dirs)
        b = batch(n=3, EA=ea, membrane=membrane, seed=seed, directions=dirs)
        e2, e3 = a.R[:, 1], a.R[:, 2]
        b._set_frame(np.cos(psi) * e2 + np.sin(psi) * e3)
        xe = 0.05 * rng.standard_normal((a.n_el, 12))
        assert np.allclose(a.energy(xe), b.energy(xe), rtol=1e-10, atol=1e-14)
        assert np.allclose(a.internal_force(xe), b.internal_force(xe), atol=1e-10)
        assert np.allclose(a.tangent_stiffness(xe), b.tangent_stiffness(xe), atol=1e-8)
        assert np.allclose(a.friction(1.0, 0.3), b.friction(1.0, 0.3), atol=1e-12)
        assert np.allclose(
            a.distributed_load([0.2, -0.4, 1.0]), b.distributed_load([0.2, -0.4, 1.0])
        )
        assert np.allclose(a.axial_strain(xe), b.axial_strain(xe))


@given(
    seed=st.integers(0, 2**16),
    shift=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10)),
)
def test_energy_invariant_under_rotation_and_translation_of_reference(seed, shift):
    """Rotating element, displacements and rotation vectors together (and translating) changes
    nothing, although the rotated element generally picks a differently twisted e2."""
    rng = np.random.default_rng(seed)
    Q = random_rotation(rng)
    X1 = rng.uniform(-1, 1, (3, 3))
    X2 = X1 + rng.uniform(0.2, 1.0, (3, 1)) * np.concatenate([unit_vectors(rng, 2), [[0, 0, 1]]])
    EI = np.array([1.0, 2.0, 0.7])
    EA = np.array([30.0, 10.0, 20.0])
    xe = 0.05 * rng.standard_normal((3, 12))
    Qn = np.kron(np.eye(4), Q)  # acts on each of t1, r1, t2, r2
    X1r = X1 @ Q.T + np.array(shift)
    X2r = X2 @ Q.T + np.array(shift)
    for ea in (None, EA):
        for membrane in ("averaged", "full"):
            a = Beam3D(X1, X2, EI, ea, {"membrane": membrane})
            b = Beam3D(X1r, X2r, EI, ea, {"membrane": membrane})
            xr = xe @ Qn.T
            assert np.allclose(a.energy(xe), b.energy(xr), rtol=1e-9, atol=1e-14)
            fa = a.internal_force(xe)
            assert np.allclose(fa @ Qn.T, b.internal_force(xr), atol=1e-9 * max(1.0, abs(fa).max()))
            Ka = a.tangent_stiffness(xe)
            KaR = np.einsum("ij,ejk,lk->eil", Qn, Ka, Qn)
            assert np.allclose(KaR, b.tangent_stiffness(xr), atol=1e-9 * max(1.0, abs(Ka).max()))
            assert np.allclose(a.axial_strain(xe), b.axial_strain(xr), atol=1e-12)


def test_rotated_element_picks_a_twisted_frame():
    """The invariance above is not trivial: the frame of a rotated element is not Q R."""
    rng = np.random.default_rng(3)
    Q = random_rotation(rng)
    a = batch(n=4, seed=1)
    b = Beam3D(a.X1 @ Q.T, a.X2 @ Q.T, a.EI, None)
    assert np.allclose(b.R[:, 0], a.R[:, 0] @ Q.T)
    assert not np.allclose(b.R[:, 1], a.R[:, 1] @ Q.T, atol=1e-3)


@pytest.mark.parametrize("membrane", ["averaged", "full"])
@pytest.mark.parametrize("EA", [None, 40.0])
def test_planar_filament_is_beam2d(EA, membrane):
    """In the xy plane with out-of-plane DOFs zero, beam3d restricted to (ux, uy, rz) = beam2d."""
    rng = np.random.default_rng(11)
    n = 5
    X1 = rng.uniform(-1, 1, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)
    h = rng.uniform(0.1, 0.5, n)
    X2 = X1 + h[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    EI = rng.uniform(0.5, 2.0, n)
    ea = None if EA is None else EA * rng.uniform(0.5, 2.0, n)
    opts = {"membrane": membrane}
    b2 = Beam2D(X1, X2, EI, ea, opts)
    pad = np.zeros((n, 1))
    b3 = Beam3D(np.hstack([X1, pad]), np.hstack([X2, pad]), EI, ea, opts)
    x2 = 0.08 * rng.standard_normal((2, n, 6))
    x3 = np.zeros((2, n, 12))
    x3[..., PLANAR] = x2
    assert np.allclose(b3.energy(x3), b2.energy(x2), rtol=1e-12, atol=1e-15)
    f3 = b3.internal_force(x3)
    assert np.allclose(f3[..., PLANAR], b2.internal_force(x2), atol=1e-12)
    out = np.setdiff1d(np.arange(12), PLANAR)
    assert np.allclose(f3[..., out], 0.0, atol=1e-12), "no out-of-plane force"
    K3 = b3.tangent_stiffness(x3)
    assert np.allclose(K3[..., PLANAR[:, None], PLANAR], b2.tangent_stiffness(x2), atol=1e-10)
    assert np.allclose(K3[..., PLANAR[:, None], out], 0.0, atol=1e-10), "planes decouple"
    assert np.allclose(b3.axial_strain(x3), b2.axial_strain(x2))
    sub = np.ix_(range(n), PLANAR, PLANAR)
    assert np.allclose(b3.friction(1.0, 0.3)[sub], b2.friction(1.0, 0.3))
    assert np.allclose(b3.bending_stiffness()[sub], b2.bending_stiffness())
    assert np.allclose(b3.axial_stiffness()[sub], b2.axial_stiffness())
    g3 = b3.uniform_transverse_unit_loads()
    assert np.allclose(g3[:, 0][:, PLANAR], b2.uniform_transverse_unit_loads()[:, 0])
    assert np.allclose(
        b3.distributed_load([0.3, -0.2, 0.0])[:, PLANAR], b2.distributed_load([0.3, -0.2])
    )


@given(t=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), seed=st.integers(0, 1000))
def test_rigid_translation_costs_no_energy(t, seed):
    el = batch(n=3, EA=100.0, seed=seed, membrane="full")
    xe = np.tile(node_pair(t, np.zeros(3), t, np.zeros(3)), (el.n_el, 1))
    assert np.allclose(el.energy(xe), 0.0, atol=1e-20)
    assert np.allclose(el.internal_force(xe), 0.0, atol=1e-12)


@given(
    phi=st.floats(-1e-3, 1e-3),
    axis=st.sampled_from([0, 1, 2]),
    seed=st.integers(0, 1000),
)
def test_small_rigid_rotation_costs_energy_of_order_phi4_only(phi, axis, seed):
    """The fixed-frame von Karman element pays O(phi^4) for a rigid rotation (not O(phi^2))."""
    el = batch(n=3, EA=100.0, seed=seed)
    R = rigid_modes(el)[:, 3 + axis, :] * phi
    U = el.energy(R)
    scale = (el.EA * el.length).max()
    assert np.all(np.abs(U) <= scale * (phi**4 + 1e-24)), "rounding floor 1e-24"
    K = el.bending_stiffness() + el.axial_stiffness()
    assert np.allclose(np.einsum("ei,eij,ej->e", R, K, R), 0.0, atol=1e-12 * scale * phi**2)
