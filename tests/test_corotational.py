"""Co-rotational frame (``element_options: {frame: corotational}``) of beam2d and beam3d.

Element derivatives against finite differences at large rotations, exact rigid-body invariance
(and the fixed frame's lack of it), agreement with the fixed frame for small DOFs, the
classical elastica of a cantilever, and the solvers (static Newton, the condensed fast-axial
Euler-Maruyama step, finite axial drag, implicit) on the non-quadratic path.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import filament_scene

import femld
from femld.assembly import CondensedForce, FastEquilibrium, ForceEvaluator, internal_force
from femld.elements.beam2d import Beam2D
from femld.elements.beam3d import Beam3D, _angle_factor
from femld.integrators.base import State
from femld.integrators.euler_maruyama import EulerMaruyama
from femld.integrators.implicit import Implicit
from femld.model import ModelError
from femld.static import ConvergenceError, solve_static

CR = {"frame": "corotational"}
#: global 3D DOFs of a planar (xy) node pair that beam2d carries: ux, uy, rz at both nodes
PLANAR = np.array([0, 1, 5, 6, 7, 11])


# -- helpers -------------------------------------------------------------------------------------
def rot2(b):
    c, s = np.cos(b), np.sin(b)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rot3(w):
    """Rotation matrices of rotation vectors ``w`` (..., 3) (Rodrigues)."""
    w = np.asarray(w, float)
    t = np.linalg.norm(w, axis=-1)[..., None, None]
    k = w / np.where(t[..., 0] > 0, t[..., 0], 1.0)
    Kx = np.zeros(w.shape[:-1] + (3, 3))
    Kx[..., 0, 1], Kx[..., 0, 2], Kx[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    Kx = Kx - np.swapaxes(Kx, -1, -2)
    return np.eye(3) + np.sin(t) * Kx + (1 - np.cos(t)) * (Kx @ Kx)


def elements_2d(rng, n=4, EA=1e3, options=CR):
    X1 = rng.uniform(-1, 1, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)
    h = rng.uniform(0.1, 0.5, n)
    X2 = X1 + h[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    EI = rng.uniform(0.5, 2.0, n)
    return Beam2D(X1, X2, EI, EA * rng.uniform(0.5, 2.0, n), dict(options))


def elements_3d(rng, n=4, EA=1e3, options=CR):
    X1 = rng.uniform(-1, 1, (n, 3))
    t = rng.standard_normal((n, 3))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    X2 = X1 + rng.uniform(0.1, 0.5, n)[:, None] * t
    EI = rng.uniform(0.5, 2.0, n)
    return Beam3D(X1, X2, EI, EA * rng.uniform(0.5, 2.0, n), dict(options))


def state_2d(el, rng, max_angle, local=0.3, B=3):
    """Chords rotated by up to ``max_angle`` and stretched by ~2 %, node rotations near them."""
    beta = rng.uniform(-max_angle, max_angle, (B, el.n_el))
    c0 = el.X2 - el.X1
    c = np.einsum("bnij,nj->bni", rot2(beta), c0) * (
        1 + 0.02 * rng.standard_normal((B, el.n_el, 1))
    )
    xe = np.zeros((B, el.n_el, 6))
    xe[..., 0:2] = 0.1 * rng.standard_normal((B, el.n_el, 2))
    xe[..., 3:5] = xe[..., 0:2] + c - c0
    xe[..., 2] = beta + local * rng.uniform(-1, 1, (B, el.n_el))
    xe[..., 5] = beta + local * rng.uniform(-1, 1, (B, el.n_el))
    return xe


def state_3d(el, rng, max_angle, local=0.3, B=3):
    w = rng.standard_normal((B, el.n_el, 3))
    w *= (rng.uniform(0, max_angle, (B, el.n_el)) / np.linalg.norm(w, axis=-1))[..., None]
    c0 = el.X2 - el.X1
    c = np.einsum("bnij,nj->bni", rot3(w), c0) * (1 + 0.02 * rng.standard_normal((B, el.n_el, 1)))
    xe = np.zeros((B, el.n_el, 12))
    xe[..., 0:3] = 0.1 * rng.standard_normal((B, el.n_el, 3))
    xe[..., 6:9] = xe[..., 0:3] + c - c0
    xe[..., 3:6] = w + local * rng.uniform(-1, 1, (B, el.n_el, 3))
    xe[..., 9:12] = w + local * rng.uniform(-1, 1, (B, el.n_el, 3))
    return xe


def fd_errors(el, xe, h=1e-6):
    """Relative max errors of force vs central differences of the energy, and of the tangent
    vs central differences of the force."""
    k = xe.shape[-1]
    f, K = el.internal_force(xe), el.tangent_stiffness(xe)
    f_fd, K_fd = np.zeros_like(f), np.zeros_like(K)
    for i in range(k):
        d = np.zeros(k)
        d[i] = h
        f_fd[..., i] = (el.energy(xe + d) - el.energy(xe - d)) / (2 * h)
        K_fd[..., :, i] = (el.internal_force(xe + d) - el.internal_force(xe - d)) / (2 * h)
    ef = np.abs(f - f_fd).max() / np.abs(f).max()
    eK = np.abs(K - K_fd).max() / np.abs(K).max()
    return ef, eK, np.abs(K - np.swapaxes(K, -1, -2)).max() / np.abs(K).max()


def scene(frame="corotational", **kw):
    d = filament_scene(**kw)
    d["model"]["element_options"] = {"frame": frame}
    return d


def compile_(d):
    return femld.Scene.model_validate(d).compile()


# -- element derivatives ---------------------------------------------------------------------------
@settings(max_examples=15)
@given(seed=st.integers(0, 2**16), deg=st.floats(1.0, 60.0))
def test_2d_force_and_tangent_match_finite_differences_at_large_rotations(seed, deg):
    rng = np.random.default_rng(seed)
    el = elements_2d(rng)
    ef, eK, asym = fd_errors(el, state_2d(el, rng, np.radians(deg)))
    assert ef < 1e-7 and eK < 1e-7 and asym < 1e-12


@settings(max_examples=10)
@given(
    seed=st.integers(0, 2**16), deg=st.floats(1.0, 60.0), local=st.sampled_from([0.02, 0.3, 1.0])
)
def test_3d_force_and_tangent_match_finite_differences_at_large_rotations(seed, deg, local):
    # local = 1.0 puts local rotations beyond 45 degrees: the far branch of the angle factor
    rng = np.random.default_rng(seed)
    el = elements_3d(rng)
    ef, eK, asym = fd_errors(el, state_3d(el, rng, np.radians(deg), local=local))
    assert ef < 1e-7 and eK < 1e-7 and asym < 1e-12


@pytest.mark.parametrize("cols", [[0], [6, 7], [3, 10], [0, 1, 2, 6, 7, 8], [2, 4, 9]])
def test_3d_tangent_columns_match_the_full_tangent(cols):
    # the solvers ask only for the fast block's columns (three complex steps for translations)
    rng = np.random.default_rng(15)
    el = elements_3d(rng)
    xe = state_3d(el, rng, np.radians(60))
    K, Kc, c = el.tangent_stiffness(xe), el.tangent_stiffness_columns(xe, cols), np.array(cols)
    tol = 1e-13 * np.abs(K).max()
    assert np.abs(Kc[..., :, c] - K[..., :, c]).max() < tol
    assert np.abs(Kc[..., c, :] - K[..., c, :]).max() < tol


def test_3d_angle_factor_is_angle_over_sine_on_both_branches_and_smooth_at_the_switch():
    ang = np.concatenate([[1e-9, 1e-4, 0.099], np.linspace(0.01, 3.0, 200)])
    ang = np.concatenate([ang, np.pi / 4 + np.array([-1e-9, 1e-9])])
    sig, a = 1.01 * np.sin(ang) ** 2, 0.99 * np.cos(ang)  # off the unit circle, too
    psi, dpsi_s, dpsi_a = _angle_factor(sig, a)
    assert np.allclose(psi, np.arctan2(np.sqrt(sig), a) / np.sqrt(sig), rtol=1e-14)
    # derivatives by complex step of psi itself (both forms are complex-analytic)
    cs_s = _angle_factor(sig + 1e-30j, a)[0].imag / 1e-30
    cs_a = _angle_factor(sig, a + 1e-30j)[0].imag / 1e-30
    assert np.allclose(dpsi_s, cs_s, rtol=1e-12, atol=1e-13)
    assert np.allclose(dpsi_a, cs_a, rtol=1e-12, atol=1e-13)
    sw = slice(-2, None)  # continuity across the 45-degree switch
    assert np.ptp(psi[sw]) < 1e-8 and np.ptp(dpsi_s[sw]) < 1e-7 and np.ptp(dpsi_a[sw]) < 1e-7


@pytest.mark.parametrize("make", [elements_2d, elements_3d])
def test_reference_tangent_is_the_fixed_frame_linear_stiffness(make):
    el = make(np.random.default_rng(3), n=6)
    fixed = make(np.random.default_rng(3), n=6, options={})
    K0 = el.tangent_stiffness(np.zeros((el.n_el, 2 * el.node_dofs)))
    Kl = fixed.bending_stiffness() + fixed.axial_stiffness()
    assert np.abs(K0 - Kl).max() <= 1e-13 * np.abs(Kl).max()
    # and the constant matrices the model assembles are the fixed frame's
    assert np.array_equal(el.bending_stiffness(), fixed.bending_stiffness())
    assert np.array_equal(el.friction(1.0, 0.3), fixed.friction(1.0, 0.3))


@pytest.mark.parametrize("make", [elements_2d, elements_3d])
def test_small_dofs_energy_agrees_with_fixed_frame_to_third_order(make):
    el = make(np.random.default_rng(4), n=6)
    fixed = make(np.random.default_rng(4), n=6, options={})
    x = np.random.default_rng(5).standard_normal((el.n_el, 2 * el.node_dofs))
    s = np.array([2e-3, 1e-3, 5e-4])
    diff = np.array([np.abs(el.energy(si * x) - fixed.energy(si * x)).max() for si in s])
    U = np.array([np.abs(fixed.energy(si * x)).max() for si in s])
    assert np.all(diff < 1e-2 * U)  # the second-order parts are identical ...
    ratio = diff[:-1] / diff[1:]  # ... and the difference scales as s^3
    assert np.all((ratio > 6.5) & (ratio < 9.5)), ratio


def test_3d_planar_motion_reproduces_beam2d():
    rng = np.random.default_rng(6)
    el2 = elements_2d(rng, n=5)
    X1 = np.c_[el2.X1, np.zeros(5)]
    X2 = np.c_[el2.X2, np.zeros(5)]
    el3 = Beam3D(X1, X2, el2.EI, el2.EA, dict(CR))
    x2 = state_2d(el2, rng, np.radians(60), local=0.5)
    x3 = np.zeros(x2.shape[:-1] + (12,))
    x3[..., PLANAR] = x2
    U2 = el2.energy(x2)
    assert np.allclose(el3.energy(x3), U2, rtol=1e-11, atol=1e-14 * np.abs(U2).max())
    f2, f3 = el2.internal_force(x2), el3.internal_force(x3)
    assert np.allclose(f3[..., PLANAR], f2, rtol=1e-10, atol=1e-10 * np.abs(f2).max())
    K2, K3 = el2.tangent_stiffness(x2), el3.tangent_stiffness(x3)
    assert np.allclose(K3[..., PLANAR[:, None], PLANAR], K2, atol=1e-9 * np.abs(K2).max())


# -- rigid-body motions ----------------------------------------------------------------------------
def polyline_2d(n=6):
    """A kinked filament: node coordinates (n + 1, 2) and its elements."""
    rng = np.random.default_rng(7)
    ang = np.cumsum(rng.uniform(-0.6, 0.6, n))
    X = np.concatenate([[[0.0, 0.0]], np.cumsum(0.2 * np.c_[np.cos(ang), np.sin(ang)], 0)])
    return X


@pytest.mark.parametrize("deg", [40.0, 90.0, 170.0])
def test_2d_rigid_rotation_of_a_whole_filament_costs_nothing_unlike_the_fixed_frame(deg):
    X = polyline_2d()
    a = np.radians(deg)
    u = (X - X.mean(0)) @ rot2(a).T - (X - X.mean(0)) + np.array([0.3, -0.2])
    x = np.c_[u, np.full(len(X), a)]  # node DOFs (ux, uy, theta)
    xe = np.concatenate([x[:-1], x[1:]], axis=1)
    n = len(X) - 1
    args = (X[:-1], X[1:], np.ones(n), 1e4 * np.ones(n))
    el, fixed = Beam2D(*args, dict(CR)), Beam2D(*args, {})
    assert np.abs(el.energy(xe)).max() < 1e-20
    assert np.abs(el.internal_force(xe)).max() < 1e-9
    assert np.abs(el.axial_strain(xe)).max() < 1e-14
    # the fixed frame's strain of a rigid rotation is cos a - 1 + sin^2 a / 2 + (terms of the
    # rotation DOFs), not zero
    assert np.abs(fixed.axial_strain(xe)).min() > 1e-2
    assert fixed.energy(xe).sum() > 1.0


@pytest.mark.parametrize("deg", [40.0, 90.0, 150.0])
def test_3d_rigid_rotation_about_any_axis_costs_nothing_unlike_the_fixed_frame(deg):
    rng = np.random.default_rng(8)
    el = elements_3d(rng, n=6, EA=1e4)
    fixed = elements_3d(np.random.default_rng(8), n=6, EA=1e4, options={})
    for _ in range(3):
        w = rng.standard_normal(3)
        w *= np.radians(deg) / np.linalg.norm(w)
        R = rot3(w)
        xe = np.zeros((el.n_el, 12))
        xe[:, 0:3], xe[:, 6:9] = el.X1 @ R.T - el.X1, el.X2 @ R.T - el.X2
        xe[:, 3:6] = xe[:, 9:12] = w
        assert np.abs(el.energy(xe)).max() < 1e-20
        assert np.abs(el.internal_force(xe)).max() < 1e-8
        assert fixed.energy(xe).sum() > 1.0


def test_2d_static_rotation_of_a_clamp_by_90_degrees_is_a_rigid_rotation():
    def solve(frame):
        d = scene(frame, n=8, EI=1.0, EA=1e4, bcs=(None, None), bath=False)
        d["model"]["supports"] = [
            {
                "type": "prescribed",
                "filament": "f1",
                "at": "start",
                "displacement": [0.0, 0.0],
                "rotation": float(np.pi / 2),
            }
        ]
        m = compile_(d)
        x = m.full(solve_static(m).q[None])[0].reshape(-1, 3)
        return m.X + x[:, :2], x[:, 2]

    pos, theta = solve("corotational")
    assert np.allclose(pos, np.c_[np.zeros(9), np.linspace(0, 1, 9)], atol=1e-10)
    assert np.allclose(theta, np.pi / 2, atol=1e-10)
    pos_fixed, _ = solve("fixed")  # the fixed frame stretches the filament instead
    assert np.linalg.norm(pos_fixed[-1] - pos_fixed[0]) > 1.5


# -- options ---------------------------------------------------------------------------------------
def test_options_are_validated_with_clear_messages():
    rng = np.random.default_rng(9)
    X1, X2 = rng.uniform(size=(2, 2)), rng.uniform(size=(2, 2)) + 2
    with pytest.raises(ValueError, match="frame = corotational needs material.EA"):
        Beam2D(X1, X2, np.ones(2), None, dict(CR))
    with pytest.raises(ValueError, match="membrane = full cannot be combined"):
        Beam2D(X1, X2, np.ones(2), np.ones(2), {"frame": "corotational", "membrane": "full"})
    with pytest.raises(ValueError, match="use 'fixed' or 'corotational'"):
        Beam2D(X1, X2, np.ones(2), np.ones(2), {"frame": "rotating"})
    with pytest.raises(ModelError, match="needs material.EA"):
        compile_(scene(n=4, points=((0, 0, 0), (1, 0, 0))))
    assert not Beam2D(X1, X2, np.ones(2), np.ones(2), dict(CR)).quadratic_strain
    assert Beam2D(X1, X2, np.ones(2), np.ones(2), {}).quadratic_strain


@pytest.mark.parametrize("make", [elements_2d, elements_3d])
def test_explicit_fixed_frame_is_the_default_bit_for_bit(make):
    a = make(np.random.default_rng(10), options={})
    b = make(np.random.default_rng(10), options={"frame": "fixed"})
    xe = 0.05 * np.random.default_rng(11).standard_normal((2, a.n_el, 2 * a.node_dofs))
    for name in ("energy", "internal_force", "tangent_stiffness", "axial_strain"):
        assert np.array_equal(getattr(a, name)(xe), getattr(b, name)(xe))


# -- static: the elastica --------------------------------------------------------------------------
@functools.lru_cache
def elastica(alpha, EA=np.inf):
    """Tip (deflection, shortening, rotation) of a clamped unit cantilever (EI = 1) under a
    fixed transverse tip force ``alpha = P L^2 / EI``, extensible with axial force
    ``N = P sin(theta)``: shooting on ``EI theta' = P (x_L - x)``."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    def end(k):  # k = P x_L
        def rhs(s, y):
            th, x, _ = y
            stretch = 1 + alpha * np.sin(th) / EA
            return [k - alpha * x, stretch * np.cos(th), stretch * np.sin(th)]

        return solve_ivp(rhs, [0, 1], [0, 0, 0], rtol=1e-13, atol=1e-14).y[:, -1]

    k = brentq(lambda k: k - alpha * end(k)[1], 0, 2 * alpha, xtol=1e-15)
    th, x, y = end(k)
    return y, 1 - x, th


def cantilever_tip(alpha, n, frame="corotational", EA=1e4, direction=None):
    dim = 2 if direction is None else 3
    nv = np.array([0.0, 1.0]) if direction is None else np.asarray(direction, float)
    d = scene(
        frame,
        n=n,
        EI=1.0,
        EA=EA,
        bcs=("clamp", None),
        bath=False,
        points=((0.0,) * dim, (1.0,) + (0.0,) * (dim - 1)),
        loads=[{"type": "point", "filament": "f1", "at": "end", "force": list(alpha * nv)}],
    )
    m = compile_(d)
    res = solve_static(m)
    nd = m.node_dofs
    tip = m.full(res.q[None])[0][m.filaments[0].nodes[-1] * nd :][:nd]
    rot = tip[2] if dim == 2 else np.linalg.norm(tip[3:])
    return np.array([tip[:dim] @ nv, -tip[0], rot]), res


# Bisshopp & Drucker (1945), P L^2 / EI = 1: deflection 0.30172 L, shortening 0.05643 L
BISSHOPP_DRUCKER_1 = (0.30172, 0.05643)


@pytest.mark.parametrize("alpha", [1.0, 2.0])
@pytest.mark.parametrize("n", [10, 20, 40])
def test_cantilever_large_tip_load_converges_to_the_elastica(alpha, n):
    got, res = cantilever_tip(alpha, n)
    exact = np.array(elastica(alpha, 1e4))  # the same extensible filament, EA L^2 / EI = 1e4
    assert np.abs(got - exact).max() < 2e-6
    inext = np.array(elastica(alpha))
    assert np.abs(got - inext).max() < 1e-4  # EA is large: near the inextensible elastica
    if alpha == 1.0:
        assert np.abs(got[:2] - BISSHOPP_DRUCKER_1).max() < 1e-4
        assert got[2] == pytest.approx(0.46135, abs=1e-4)


def test_cantilever_fixed_frame_misses_the_elastica():
    got, _ = cantilever_tip(1.0, 20, frame="fixed")
    assert got[0] == pytest.approx(1 / 3, rel=1e-6)  # the linear answer P L^3 / 3 EI
    assert abs(got[0] - elastica(1.0)[0]) > 0.03


def test_3d_cantilever_oblique_tip_load_is_the_planar_elastica():
    nv = np.array([0.0, 0.6, 0.8])
    got, _ = cantilever_tip(1.0, 20, direction=nv)
    assert np.abs(got - np.array(elastica(1.0, 1e4))).max() < 2e-6


@pytest.mark.parametrize("dim", [2, 3])
def test_small_load_static_solution_equals_fixed_frame_and_linear(dim):
    P = 1e-6
    nv = None if dim == 2 else (0.0, 0.0, 1.0)
    cr, res = cantilever_tip(P, 10, direction=nv)
    fx, _ = cantilever_tip(P, 10, frame="fixed", direction=nv)
    # the strain is computed from the chord change, not as |c| - l0, so a tiny load is
    # resolved to full relative accuracy (no force floor of ~1e-16 EA) in a couple of steps
    assert res.iterations <= 3
    # nonlinear corrections are O((P L^2 / EI)^2) = 1e-12 relative
    assert cr[0] == pytest.approx(P / 3, rel=1e-9)  # linear: P L^3 / (3 EI)
    assert cr[2] == pytest.approx(P / 2, rel=1e-9)  # P L^2 / (2 EI)
    assert np.allclose(cr[[0, 2]], fx[[0, 2]], rtol=1e-9)


# -- solvers ---------------------------------------------------------------------------------------
def hinged(frame="corotational", n=6, dim=2, xi_axial=0.0, shorten=-0.002):
    pts = ((0.0,) * dim, (1.0,) + (0.0,) * (dim - 1))
    d = scene(frame, n=n, EI=100.0, EA=1e4, noise="consistent", xi_axial=xi_axial, points=pts)
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [shorten] + [0.0] * (dim - 1),
    }
    return compile_(d)


def rotated(deg=40.0, EA=1e4, n=6):
    """Hinged filament whose far end is held at a rotation of ``deg`` (slightly compressed)."""
    a = np.radians(deg)
    d = scene(n=n, EI=100.0, EA=EA, noise="consistent")
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [np.cos(a) - 1 - 0.001, np.sin(a)],
    }
    return compile_(d)


def test_force_evaluator_takes_the_element_path_and_matches_assembly():
    m = hinged()
    fe = ForceEvaluator(m)
    assert not fe.quadratic
    q = 0.05 * np.random.default_rng(12).standard_normal((5, m.n_red))
    r = fe.residual(q)
    ref = m.f - internal_force(m, q)
    assert np.allclose(r, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_fast_equilibrium_newton_converges_and_is_idempotent(dim):
    m = hinged(dim=dim)
    fast = m.fast_axial
    eq = FastEquilibrium(m, fast)
    q = 0.05 * np.random.default_rng(13).standard_normal((4, m.n_red))  # rotations ~ 0.1
    q_eq, r = eq.solve(q)
    slow = np.setdiff1d(np.arange(m.n_red), fast)
    assert np.array_equal(q_eq[:, slow], q[:, slow])  # only the fast DOFs move
    assert eq.tol == pytest.approx(1e-12 * 1e4)  # strain_tol * EA
    assert np.abs(r[:, fast]).max() <= eq.tol
    assert np.array_equal(r, ForceEvaluator(m).residual(q_eq))
    q_again, r_again = eq.solve(q_eq)  # already in equilibrium: returned bit for bit
    assert eq.iterations == 0 and np.array_equal(q_again, q_eq)
    with pytest.raises(ConvergenceError, match="fast-DOF equilibrium"):
        FastEquilibrium(m, fast, max_iter=1).solve(q)


def test_fast_equilibrium_converges_from_far_off_a_40_degree_rotation():
    m = rotated()
    eq = FastEquilibrium(m, m.fast_axial)
    q = np.zeros((2, m.n_red))  # straight interior, far end rotated by 40 degrees
    r0 = ForceEvaluator(m).residual(q)[:, m.fast_axial]
    q_eq, r = eq.solve(q)
    assert np.abs(r0).max() > 1e3 and np.abs(r[:, m.fast_axial]).max() <= eq.tol
    assert 3 <= eq.iterations <= 15


@pytest.mark.parametrize("seed", [1, 5])
def test_fast_equilibrium_converges_where_the_fast_tangent_is_indefinite(seed):
    # wild slow DOFs (rotations of order 1 rad) make K_FF indefinite at the start, so the
    # Newton direction is no descent direction and the shifted one takes over
    m = rotated()
    eq = FastEquilibrium(m, m.fast_axial)
    shifted = []
    descent = eq._descent
    eq._descent = lambda *a: shifted.append(1) or descent(*a)
    slow = np.setdiff1d(np.arange(m.n_red), m.fast_axial)
    q = np.zeros((1, m.n_red))
    q[:, slow] = np.random.default_rng(seed).uniform(-0.5, 0.5, (1, len(slow)))
    _, r = eq.solve(q)
    assert shifted and np.abs(r[:, m.fast_axial]).max() <= eq.tol


def test_condensed_force_generic_path_equals_equilibrated_residual():
    m = hinged()
    cond = CondensedForce(m, m.fast_axial)
    assert cond.generic
    s = 0.05 * np.random.default_rng(14).standard_normal((3, len(cond.slow)))
    r, a = cond.slow_residual(s)
    q = np.zeros((3, m.n_red))
    q[:, cond.slow], q[:, cond.fast] = s, cond.fast_dofs(a)
    full = ForceEvaluator(m).residual(q)
    assert np.array_equal(r, full[:, cond.slow])
    assert np.abs(full[:, cond.fast]).max() <= 1e-12 * 1e4


def em_run(m, steps, B=6, seed=1, split=None):
    limit = EulerMaruyama(m, 1e-30).stability_limit()
    integ = EulerMaruyama(m, 0.5 * limit)
    state = State.initial(m, B, seed)
    for k in split or [steps]:
        state = integ.advance(state, k)
    return state, integ


def test_euler_maruyama_fast_axial_thermal_run_stays_in_axial_equilibrium():
    m = hinged()
    st_, integ = em_run(m, 1500)
    assert integ._cond is not None and integ._cond.generic
    assert np.all(np.isfinite(st_.q))
    fast = m.fast_axial
    r = ForceEvaluator(m).residual(st_.q)
    assert np.abs(r[:, fast]).max() <= 1e-12 * 1e4  # strain error below 1e-12
    # thermal deflections are resolved: the transverse DOFs moved
    assert np.abs(st_.q[:, integ._slow]).max() > 1e-4
    # and a run split in two repeats the uninterrupted run exactly
    split, _ = em_run(m, 1500, split=[700, 800])
    assert np.array_equal(split.q, st_.q)


def test_euler_maruyama_relaxes_a_filament_rotated_by_40_degrees():
    m = rotated(EA=1e6)
    st_, integ = em_run(m, 800, B=3)
    assert np.all(np.isfinite(st_.q))
    assert np.abs(ForceEvaluator(m).residual(st_.q)[:, m.fast_axial]).max() <= 1e-12 * 1e6
    # the interior moves from the x axis towards the rotated line, the far end first
    y = m.full(st_.q).reshape(3, -1, 3)[:, 1:-1, 1]
    assert np.all(np.diff(y.mean(0)) > 0) and np.all(y[:, -1] > 0.3)


def test_euler_maruyama_finite_axial_drag_and_3d_runs_are_finite():
    st2, integ2 = em_run(hinged(xi_axial=0.5), 1500)
    assert integ2._cond is None and np.all(np.isfinite(st2.q))
    m3 = hinged(dim=3, n=4)
    st3, integ3 = em_run(m3, 300, B=4)
    assert integ3._cond.generic and np.all(np.isfinite(st3.q))
    r = ForceEvaluator(m3).residual(st3.q)
    assert np.abs(r[:, m3.fast_axial]).max() <= 1e-12 * 1e4


def test_implicit_runs_on_the_corotational_frame():
    m = hinged()
    integ = Implicit(m, 1e-6, theta=0.5)
    st_ = integ.advance(State.initial(m, 4, 2), 100)
    assert np.all(np.isfinite(st_.q))
    r = ForceEvaluator(m).residual(st_.q)[:, m.fast_axial]
    # one linearised projection per step: near, not exactly at, axial equilibrium
    assert np.abs(r).max() < 1e-6 * 1e4


def test_implicit_keeps_a_40_degree_rotated_filament_in_axial_equilibrium():
    m = rotated(EA=1e4)
    q0 = solve_static(m).q
    st_ = Implicit(m, 1e-5, theta=0.5).advance(State.initial(m, 4, 3, q0=q0), 100)
    r = ForceEvaluator(m).residual(st_.q)[:, m.fast_axial]
    assert np.abs(st_.q - q0).max() < 1.0  # thermal excursions about the static state
    # FastEquilibrium's accepted floor: 1e3 x its tolerance strain_tol EA = 1e-12 x 1e4 (the
    # rounding of the co-rotational chord arithmetic; 2.7e-6 with numpy 2.4)
    assert np.abs(r).max() <= 1e3 * 1e-12 * 1e4
