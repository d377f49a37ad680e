"""Twist-bend coupling (Eq. 20): beam2d-twistbend, beam3d-twistbend and the actin presets."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse.linalg as spla
from hypothesis import given
from hypothesis import strategies as st

import femld
from femld.elements.beam2d import Beam2D
from femld.elements.beam2d_twistbend import Beam2DTwistBend, effective_rigidity
from femld.elements.beam3d import Beam3D
from femld.elements.beam3d_twistbend import Beam3DTwistBend
from femld.materials import reduced_twist_bend, twist_bend_material
from femld.static import solve_static
from femld.timestep import time_scales

#: tangents that exercise both branches of beam3d's frame rule, including exactly vertical ones
AWKWARD = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0], [0.3, 0.1, 0.95], [0.5, 0.5, 0.7]]
#: a strong coupling (EI_eff = EI / 2) so that every twist effect is far above round-off
STRONG = {"EI": 2.0, "GJ": 1.5, "twist_bend": float(np.sqrt(0.5 * 2.0 * 1.5))}


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def batch3(
    n=4, EA=None, seed=0, membrane="averaged", directions=None, frac=0.7, axis="e2", frame=None
):
    """``n`` random beam3d-twistbend elements with |g| = frac sqrt(EI GJ)."""
    rng = np.random.default_rng(seed)
    t = unit(rng.standard_normal((n, 3)) if directions is None else directions)
    n = len(t)
    X1 = rng.uniform(-1, 1, (n, 3))
    h = rng.uniform(0.1, 0.5, n)
    EI, GJ = rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    g = frac * np.sqrt(EI * GJ) * rng.choice([-1.0, 1.0], n)
    ea = None if EA is None else EA * rng.uniform(0.5, 2.0, n)
    opts = {"membrane": membrane, "coupling_axis": axis}
    if frame is not None:
        opts["frame"] = frame
    return Beam3DTwistBend(X1, X1 + h[:, None] * t, EI, ea, opts, {"GJ": GJ, "twist_bend": g})


def rigid_modes(el):
    """Global element vectors of the 3 translations and 3 small rotations (n_el, 6, 12)."""
    I, out = np.eye(3), []
    for e in range(el.n_el):
        d = el.X2[e] - el.X1[e]
        modes = [np.concatenate([I[a], 0 * I[a], I[a], 0 * I[a]]) for a in range(3)]
        modes += [np.concatenate([0 * I[a], I[a], np.cross(I[a], d), I[a]]) for a in range(3)]
        out.append(np.stack(modes))
    return np.array(out)


def scene(
    element="beam3d-twistbend",
    n=4,
    material=None,
    points=((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    bcs=("clamp", None),
    loads=(),
    options=None,
    bath=False,
    integrator=None,
):
    mat = dict(STRONG if material is None else material)
    sup = [
        {"type": t, "filament": "f1", "at": at}
        for at, t in zip(("start", "end"), bcs, strict=True)
        if t is not None
    ]
    d = {
        "model": {
            "dimension": len(points[0]),
            "element": element,
            "element_options": dict(options or {}),
            "filaments": [
                {"id": "f1", "points": [list(p) for p in points], "n_elements": n, "material": mat}
            ],
            "supports": sup,
            "loads": list(loads),
        },
        "observe": ["end_to_end"],
    }
    if bath:
        d["model"]["bath"] = {"kT": 1.0, "xi": 1.0, "xi_axial": 0.0, "noise": "consistent"}
    if integrator is not None:
        d["integrator"] = integrator
        d["run"] = {"t_end": 150 * integrator["dt"], "sample_every": 50, "ensemble": 6, "seed": 3}
    return femld.Scene.model_validate(d)


# -- presets -------------------------------------------------------------------------------------
def test_actin_twist_bend_preset_gives_the_papers_100_and_101():
    m = twist_bend_material("F-ATP-actin", 120e-9)
    assert isinstance(m, femld.Material)
    assert m.GJ == pytest.approx(1.4e-6 / 120e-9) and m.twist_bend == pytest.approx(0.4e-6 / 120e-9)
    free = float(effective_rigidity(m.EI, m.GJ, m.twist_bend, "free"))
    assert free == pytest.approx(100.0, rel=1e-12)  # the measured L_p / L is the twist-free value
    assert m.EI == pytest.approx(100.95, abs=0.01)  # Fig. 10's "twist + bending" 101
    assert m.EI / free == pytest.approx((12.0 + 0.4**2 / 1.4) / 12.0, rel=1e-12)  # 1.0095
    bare = reduced_twist_bend("F-ATP-actin", 120e-9, persistence="bare")
    assert bare["EI"] == pytest.approx(100.0, rel=1e-12)  # L_B = 12 um: free twist softens it
    free_bare = effective_rigidity(bare["EI"], bare["GJ"], bare["twist_bend"])
    assert bare["EI"] / free_bare == pytest.approx(12.0 / (12.0 - 0.4**2 / 1.4), rel=1e-12)
    assert twist_bend_material("F-ATP-actin", 1e-6, extensible=False).EA is None
    # the rigidities are kT0 L at the preset temperature, like EI: all scale as 1/T
    hot = reduced_twist_bend("F-ATP-actin", 120e-9, temperature_K=2 * 298.0)
    assert hot["GJ"] == pytest.approx(m.GJ / 2) and hot["EI"] == pytest.approx(m.EI / 2)
    with pytest.raises(ValueError, match="no twist-bend data"):
        twist_bend_material("F-ADP-actin", 1e-6)
    with pytest.raises(ValueError, match="persistence"):
        reduced_twist_bend("F-ATP-actin", 1e-6, persistence="measured")


# -- beam2d-twistbend ----------------------------------------------------------------------------
def test_beam2d_twistbend_rigidity_options_and_errors():
    X1, X2 = np.zeros((2, 2)), np.array([[1.0, 0.0], [0.0, 0.5]])
    mat = {"GJ": np.array([1.4, 1.4]), "twist_bend": np.array([0.4, -0.4])}
    free = Beam2DTwistBend(X1, X2, 12.0, None, {}, mat)
    assert np.allclose(free.EI, 12.0 - 0.16 / 1.4) and np.allclose(free.EI_bare, 12.0)
    locked = Beam2DTwistBend(X1, X2, 12.0, 1e3, {"twist": "locked", "membrane": "full"}, mat)
    assert np.allclose(locked.EI, 12.0) and locked.membrane == "full"
    assert np.allclose(free.bending_stiffness() * 12.0, locked.bending_stiffness() * free.EI[0])
    assert set(Beam2D.option_names) | {"twist"} == set(Beam2DTwistBend.option_names)
    with pytest.raises(ValueError, match="twist"):
        Beam2DTwistBend(X1, X2, 12.0, None, {"twist": "half"}, mat)
    with pytest.raises(ValueError, match=r"material\.GJ and material\.twist_bend"):
        Beam2DTwistBend(X1, X2, 12.0, None, {}, {})
    with pytest.raises(ValueError, match="indefinite"):
        Beam2DTwistBend(X1, X2, 0.1, None, {}, mat)
    # through a scene: the model error names the missing field and the fix
    with pytest.raises(femld.ModelError, match=r"material\.twist_bend.*twist_bend_material"):
        scene(
            "beam2d-twistbend", material={"EI": 1.0, "GJ": 1.0}, points=((0, 0), (1, 0))
        ).compile()


@pytest.mark.parametrize(
    "bcs,n,at,coef",
    [
        (("clamp", None), 1, "end", 1 / 3),  # cantilever tip load: P L^3 / (3 EI)
        (("clamp", None), 5, "end", 1 / 3),
        (("hinge", "hinge"), 2, 1, 1 / 48),  # hinged-hinged midspan load: P L^3 / (48 EI)
        (("hinge", "hinge"), 6, 3, 1 / 48),
    ],
)
def test_beam2d_twistbend_static_deflection_scales_by_the_rigidity_ratio(bcs, n, at, coef):
    mat = twist_bend_material("F-ATP-actin", 1e-6, extensible=False).model_dump(exclude_none=True)
    EI_eff = mat["EI"] - mat["twist_bend"] ** 2 / mat["GJ"]
    P = 0.01
    load = [{"type": "point", "filament": "f1", "at": at, "force": [0.0, P]}]
    w = {}
    for twist in ("free", "locked"):
        s = scene("beam2d-twistbend", n, mat, ((0, 0), (1, 0)), bcs, load, {"twist": twist})
        m = s.compile()
        q, _ = femld.solve_scene(s, model=m)
        node = m.filaments[0].nodes[-1 if at == "end" else at]
        w[twist] = m.full(q[None])[0][node * 3 + 1]
    assert w["free"] == pytest.approx(coef * P / EI_eff, rel=1e-10)
    assert w["locked"] == pytest.approx(coef * P / mat["EI"], rel=1e-10)
    assert w["free"] / w["locked"] == pytest.approx(mat["EI"] / EI_eff, rel=1e-12)  # 1.0095


@pytest.mark.skipif("frame" not in Beam2D.option_names, reason="beam2d has no frame option")
def test_frame_options_are_inherited_corotational_2d_uses_EI_eff_3d_rejects_it():
    out = {}
    for twist in ("free", "locked"):
        load = [{"type": "point", "filament": "f1", "at": "end", "force": [0.0, 1e-4]}]
        opts = {"twist": twist, "frame": "corotational"}
        s = scene(
            "beam2d-twistbend", 4, {**STRONG, "EA": 1e3}, ((0, 0), (1, 0)), loads=load, options=opts
        )
        m = s.compile()
        out[twist] = m.full(solve_static(m).q[None])[0][-2]
    assert out["free"] / out["locked"] == pytest.approx(2.0, rel=1e-5)  # EI / EI_eff = 2
    with pytest.raises(ValueError, match="fixed reference frame"):
        batch3(EA=10.0, frame="corotational")
    assert batch3(EA=10.0, frame="fixed").frame == "fixed"


def test_beam2d_twistbend_nonlinear_path_small_load_scales_too():
    mat = {**STRONG, "EA": 1e6}
    out = {}
    for twist in ("free", "locked"):
        load = [{"type": "point", "filament": "f1", "at": "end", "force": [0.0, 1e-5]}]
        s = scene(
            "beam2d-twistbend", 6, mat, ((0, 0), (1, 0)), loads=load, options={"twist": twist}
        )
        m = s.compile()
        out[twist] = m.full(solve_static(m).q[None])[0][-2]
    assert out["free"] / out["locked"] == pytest.approx(2.0, rel=1e-6)  # EI / EI_eff = 2


# -- beam3d-twistbend element ----------------------------------------------------------------------
def test_beam3d_twistbend_frame_directions_and_options():
    el = batch3(directions=AWKWARD)
    assert np.allclose(el.bending_rotation_directions(), el.R)  # e1 (twist), e2, e3
    assert set(Beam3D.option_names) | {"coupling_axis"} == set(Beam3DTwistBend.option_names)
    with pytest.raises(ValueError, match="coupling_axis"):
        batch3(axis="e1")
    with pytest.raises(ValueError, match=r"material\.GJ"):
        Beam3DTwistBend(np.zeros((1, 3)), np.ones((1, 3)), 1.0, None, {}, {})
    # d1 = e2: the coupling pairs the twist with the rotation about e2 (the w plane, w' = -theta_2)
    z = np.zeros((el.n_el, 3))
    phi = 0.1 * el.R[:, 0]
    xe = np.concatenate([z, z, z, phi], axis=1)  # pure twist: torsion energy GJ h k3^2 / 2
    k3 = 0.1 / el.length
    assert np.allclose(el.twist_rate(xe), k3)
    assert np.allclose(el.energy(xe), 0.5 * el.GJ * el.length * k3**2)
    th = 0.05 * el.R[:, 1]  # rotation about e2 at node 2, plus the twist: coupling g k3 dtheta
    xb = np.concatenate([z, z, z, phi + th], axis=1)
    Ub = el.energy(np.concatenate([z, z, z, th], axis=1))
    assert np.allclose(el.energy(xb) - el.energy(xe) - Ub, el.twist_bend * k3 * 0.05)
    assert np.allclose(el.coupled_curvature(xb), 0.05 / el.length)
    # the same rotation about e3 does not couple (unless coupling_axis: e3)
    t3 = np.concatenate([z, z, z, phi + 0.05 * el.R[:, 2]], axis=1)
    U3 = el.energy(np.concatenate([z, z, z, 0.05 * el.R[:, 2]], axis=1))
    assert np.allclose(el.energy(t3), el.energy(xe) + U3)
    el3 = batch3(directions=AWKWARD, axis="e3")
    assert np.allclose(el3.energy(t3) - el3.energy(xe) - U3, el3.twist_bend * k3 * 0.05)


@pytest.mark.parametrize("EA,membrane", [(None, "averaged"), (50.0, "averaged"), (50.0, "full")])
def test_beam3d_twistbend_finite_differences(EA, membrane):
    el = batch3(n=6, EA=EA, seed=3, membrane=membrane, directions=AWKWARD)
    rng = np.random.default_rng(11)
    xe = 0.05 * rng.standard_normal((el.n_el, 12))
    f = el.internal_force(xe)
    K = el.tangent_stiffness(xe)
    eps = 1e-6
    fd_f = np.zeros_like(xe)
    fd_K = np.zeros_like(K)
    for i in range(12):
        d = np.zeros_like(xe)
        d[:, i] = eps
        fd_f[:, i] = (el.energy(xe + d) - el.energy(xe - d)) / (2 * eps)
        fd_K[:, :, i] = (el.internal_force(xe + d) - el.internal_force(xe - d)) / (2 * eps)
    assert np.abs(fd_f - f).max() <= 1e-9 * np.abs(f).max()  # observed <= 7e-12
    assert np.abs(fd_K - K).max() <= 1e-9 * np.abs(K).max()
    # the constant matrices the linear path uses are the tangent at the undeformed state
    K0 = el.tangent_stiffness(np.zeros_like(xe))
    assert np.allclose(
        K0, el.bending_stiffness() + el.axial_stiffness(), atol=1e-12 * abs(K0).max()
    )
    if EA is None:  # linear path: energy exactly quadratic with the bending stiffness
        assert np.allclose(el.energy(xe), 0.5 * np.einsum("ei,eij,ej->e", xe, K0, xe))
    # the torsion + coupling part is constant: independent of the state
    assert np.allclose(K - Beam3D.tangent_stiffness(el, xe), el.torsion_stiffness())
    # friction has no twist part: a relative twist of node 2 meets no drag
    twist = np.concatenate([np.zeros((el.n_el, 9)), el.tangent], axis=1)
    assert np.abs(np.einsum("eij,ej->ei", el.friction(1.0, 0.5), twist)).max() < 1e-14


@given(
    st.floats(-1, 1),
    st.floats(-1, 1),
    st.floats(-1, 1),
    st.floats(0.05, 3.0),
    st.floats(0.1, 10.0),
    st.floats(0.1, 10.0),
    st.floats(-0.999, 0.999),
    st.booleans(),
    st.sampled_from(["e2", "e3"]),
)
def test_beam3d_twistbend_stiffness_symmetric_psd_with_rigid_null_space(
    tx, ty, tz, h, EI, GJ, frac, extensible, axis
):
    t = np.array([tx, ty, tz])
    if np.linalg.norm(t) < 1e-2:
        t = np.array([0.0, 0.0, 1.0])
    t = unit(t)
    g = frac * np.sqrt(EI * GJ)
    EA = 100.0 if extensible else None
    el = Beam3DTwistBend(
        np.zeros((1, 3)),
        h * t[None],
        EI,
        EA,
        {"coupling_axis": axis},
        {"GJ": GJ, "twist_bend": g},
    )
    K = (el.bending_stiffness() + el.axial_stiffness())[0]
    scale = np.abs(K).max()
    assert np.allclose(K, K.T, atol=1e-12 * scale)
    w = np.linalg.eigvalsh(K)
    assert w.min() >= -1e-10 * scale
    R = rigid_modes(el)[0]
    assert np.abs(K @ R.T).max() <= 1e-10 * scale * max(1.0, h)
    # the 6 rigid modes are the whole null space (twist is resisted), + axial stretch if linear
    n_null = int(np.sum(w < 1e-9 * scale * min(1.0, 1 - abs(frac))))
    assert n_null == (6 if extensible else 7)


def test_beam3d_twistbend_psd_iff_coupling_below_sqrt_EI_GJ():
    """The block of bending about d1 (w, theta_2) and twist (phi) is PSD iff g^2 <= EI GJ."""
    el = batch3(n=3, seed=5, directions=[[1, 0, 0], [0.3, 0.4, 0.5], [0, 0, 1]])
    idx = [2, 4, 8, 10, 3, 9]  # local w1, theta2_1, w2, theta2_2, phi1, phi2
    crit = np.sqrt(el.EI * el.GJ)
    mins = {}
    for ratio in (0.0, 0.5, 0.99, 1.0, 1.01, 1.5):
        el.twist_bend = ratio * crit  # bypass the constructor's check on purpose
        el._build_torsion()
        Kl = np.einsum("eij,ejk,elk->eil", el.T, el.bending_stiffness(), el.T)
        block = Kl[:, idx][:, :, idx]
        w = np.linalg.eigvalsh(block)
        mins[ratio] = w[:, 0] / w[:, -1]
        if ratio <= 1.0:
            assert np.all(mins[ratio] >= -1e-12), ratio
            # null space: rigid w-plane translation and rotation and rigid twist (3), and at
            # g^2 = EI GJ one more: the uniform bend + twist mode
            assert np.all(np.sum(np.abs(w) < 1e-10 * w[:, -1:], axis=1) == (4 if ratio == 1 else 3))
        else:
            assert np.all(mins[ratio] < -1e-9), ratio  # far beyond round-off (1e-15)


# -- beam3d-twistbend in a model (linear path, statics) ----------------------------------------
def _solve(model, f_full, lock_twist=False):
    """``x = P q`` with ``P^T K_full P q = P^T f``; optionally with every node's twist held."""
    K = model.K.toarray()
    f = model.P.T @ f_full
    Q = np.eye(model.n_red)
    if lock_twist:
        el, nd = model.elements, model.node_dofs
        tw = np.zeros((len(model.X), model.n_full))
        for e, (a, b) in enumerate(model.element_nodes):
            for node in (a, b):
                tw[node, node * nd + 3 : node * nd + 6] = el.tangent[e]
        Q = sla.null_space((model.P.T @ tw.T).T)
    q = Q @ np.linalg.solve(Q.T @ K @ Q, Q.T @ f)
    return model.P @ q


@pytest.mark.parametrize("n", [1, 3, 8])
@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.6, 0.48, 0.64), (0.0, 0.0, 1.0)])
def test_tip_moment_about_d1_bends_with_EI_eff_free_and_EI_locked(n, direction):
    L = 1.3
    m = scene(n=n, points=((0, 0, 0), tuple(L * np.array(direction)))).compile()
    el, nd, tip = m.elements, m.node_dofs, m.filaments[0].nodes[-1]
    d1 = el.R[-1, 1]
    M = 0.02
    f = np.zeros(m.n_full)
    f[tip * nd + 3 : tip * nd + 6] = M * d1
    EI, GJ, g = STRONG["EI"], STRONG["GJ"], STRONG["twist_bend"]
    EI_eff = EI - g**2 / GJ
    x = _solve(m, f)
    assert x[tip * nd + 3 : tip * nd + 6] @ d1 == pytest.approx(M * L / EI_eff, rel=1e-10)
    # uniform curvature k1 = M / EI_eff, and the induced twist rate k3 = -g k1 / GJ everywhere
    xe = m.element_dofs(x)
    k1 = M / EI_eff
    assert np.allclose(el.coupled_curvature(xe), k1, rtol=1e-10)
    assert np.allclose(el.twist_rate(xe), -g * k1 / GJ, rtol=1e-10)
    # no deflection out of the d1 bending plane
    assert np.abs(x[tip * nd + 3 : tip * nd + 6] @ el.R[-1, 2]) < 1e-12
    xl = _solve(m, f, lock_twist=True)
    assert xl[tip * nd + 3 : tip * nd + 6] @ d1 == pytest.approx(M * L / EI, rel=1e-10)
    assert np.allclose(el.twist_rate(m.element_dofs(xl)), 0.0, atol=1e-12)


def test_coupling_axis_e3_reduces_to_beam2d_twistbend_in_plane():
    """An xy filament with d1 = e3 = z under an in-plane tip moment bends as beam2d-twistbend."""
    n, L, M = 4, 1.0, 0.03
    m3 = scene(n=n, options={"coupling_axis": "e3"}).compile()
    nd, tip = m3.node_dofs, m3.filaments[0].nodes[-1]
    f = np.zeros(m3.n_full)
    f[tip * nd + 5] = M
    x3 = _solve(m3, f)
    load = [{"type": "point", "filament": "f1", "at": "end", "force": [0.0, 0.0], "moment": M}]
    s2 = scene("beam2d-twistbend", n=n, points=((0, 0), (1, 0)), loads=load)
    m2 = s2.compile()
    x2 = m2.full(femld.solve_scene(s2, model=m2)[0][None])[0]
    EI_eff = STRONG["EI"] - STRONG["twist_bend"] ** 2 / STRONG["GJ"]
    assert x3[tip * nd + 5] == pytest.approx(M * L / EI_eff, rel=1e-10)
    assert np.allclose(x3[1::nd], x2[1::3], rtol=1e-10, atol=1e-14)  # same in-plane deflection


def test_tip_load_converges_to_EI_eff_under_refinement():
    """Linear moment: the element-mean curvature bends with EI_eff, its variation with EI.

    By complementary energy (the cantilever's moment is statically determinate and the Hermite
    element represents its linear curvature exactly) the tip deflection is
    ``P L^3/(3 EI_eff) - P L^3 (1/EI_eff - 1/EI)/(12 n^2)``: relative error
    ``-(g^2 / (EI GJ)) / (4 n^2)``, i.e. -1/(8 n^2) here and -0.0024/n^2 for F-ATP-actin.
    """
    EI, GJ, g = STRONG["EI"], STRONG["GJ"], STRONG["twist_bend"]
    EI_eff = EI - g**2 / GJ
    P, L = 1e-3, 1.0
    err = []
    for n in (2, 4, 8, 16):
        m = scene(n=n).compile()
        nd, tip = m.node_dofs, m.filaments[0].nodes[-1]
        f = np.zeros(m.n_full)
        f[tip * nd + 2] = P  # along e3 = z: bending about d1 = e2 = y
        w = _solve(m, f)[tip * nd + 2]
        err.append(w / (P * L**3 / (3 * EI_eff)) - 1.0)
        if n == 2:  # with the twist held, Hermite bending is nodally exact with EI
            wl = _solve(m, f, lock_twist=True)[tip * nd + 2]
            assert wl == pytest.approx(P * L**3 / (3 * EI), rel=1e-10)
    err = np.array(err)
    assert np.all(err < 0)  # stiffer than EI_eff
    c = g**2 / (EI * GJ)
    assert np.allclose(err, -c / (4 * np.array([2, 4, 8, 16]) ** 2), rtol=1e-8)
    assert np.allclose(err[:-1] / err[1:], 4.0, rtol=1e-6)  # second order


# -- thermal runs ---------------------------------------------------------------------------------
OBLIQUE = (0.6, 0.48, 0.64)


def _thermal_scene(direction, dt=None, integrator_type="euler-maruyama"):
    return scene(
        n=4,
        material={**STRONG, "EA": 1e4},
        points=((0.0, 0.0, 0.0), tuple(direction)),
        bcs=("clamp", "hinge"),
        bath=True,
        integrator=None if dt is None else {"type": integrator_type, "dt": dt},
    )


def _twist_vectors(m):
    """Reduced-coordinate twist direction of every node (n_red, n_nodes): rotation about e1."""
    nd, E = m.node_dofs, np.zeros((m.n_full, len(m.X)))
    for node in range(len(m.X)):
        E[node * nd + 3 : node * nd + 6, node] = m.elements.tangent[0]  # straight filament
    return np.asarray(m.P.T @ E)


def _twist_is_fast(m):
    """Every node's twist is spanned by drag-free reduced DOFs of the fast set."""
    V = _twist_vectors(m)
    mask = np.zeros(m.n_red, bool)
    mask[m.fast_axial] = True
    return np.abs(V[~mask]).max() < 1e-12 and np.abs(V).max() > 0.5


def _check_thermal_state(m, q):
    assert np.all(np.isfinite(q)) and np.abs(q).max() > 0
    r = femld.assembly.ForceEvaluator(m).residual(q)
    V = _twist_vectors(m)
    # the twist is in equilibrium with the fluctuating bending: zero torque about every tangent
    assert np.abs(r @ V).max() <= 1e-8 * np.abs(r).max()
    assert np.abs(q @ V).max() > 0  # ... and it does follow the bending


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), OBLIQUE])
def test_thermal_run_euler_maruyama_fast_axial_and_twist_stays_finite(direction):
    m = _thermal_scene(direction).compile()
    assert _twist_is_fast(m), "the twist of every node must be a drag-free DOF of its own"
    dt = 0.3 * time_scales(m).explicit_limit
    res = femld.run_scene(_thermal_scene(direction, dt), model=m)
    _check_thermal_state(m, res.state.q)


def test_thermal_run_implicit_nonlinear_stays_finite():
    m = _thermal_scene((1.0, 0.0, 0.0)).compile()
    assert _twist_is_fast(m) and set(m.frictionless_dofs) <= set(m.fast_axial)
    dt = 3.0 * time_scales(m).explicit_limit
    res = femld.run_scene(_thermal_scene((1.0, 0.0, 0.0), dt, "implicit"), model=m)
    _check_thermal_state(m, res.state.q)


def test_linear_path_keeps_the_twist_and_solves_statics():
    """No EA: axial translations are eliminated, the twist rotation is kept and resisted."""
    m = scene(n=3, bcs=("clamp", "hinge")).compile()
    assert m.linear
    V = _twist_vectors(m)
    assert np.linalg.matrix_rank(V) == 3  # nodes 1, 2 and the hinged end
    assert np.all(np.einsum("ik,ij,jk->k", V, m.K.toarray(), V)[np.abs(V).max(0) > 0] > 0)
    assert spla.splu(m.K.tocsc()) is not None  # no zero-energy mechanism
