"""Periodic cells with Lees--Edwards shear: exact moduli, the virial stress, invariances, the
explicit-image geometry, spring crosslinks and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from femld.assembly import internal_force, total_energy
from femld.model import Model, ModelError
from femld.networks.lattice import periodic_triangular_lattice, triangular_lattice_modulus
from femld.networks.periodic import linear_spectrum, periodic_modulus, strain_direction
from femld.observables import stress_tensor
from femld.scene import Material, ModelSpec, SceneError
from femld.static import solve_static

MAT = Material(EI=0.01, EA=10.0)
FRAMES = [{}, {"frame": "corotational"}]


def lattice(nx=4, ny=4, **kw):
    return Model.from_spec(periodic_triangular_lattice(1.0, nx, ny, material=MAT, **kw))


# -- exact linear modulus ------------------------------------------------------------------------
@pytest.mark.parametrize("opts", FRAMES, ids=["fixed", "corotational"])
@pytest.mark.parametrize("nx,ny", [(3, 4), (4, 2 * 3), (7, 8), (12, 12)])
def test_triangular_lattice_modulus_is_exact_for_any_cell(opts, nx, ny):
    m = lattice(nx, ny, element_options=opts)
    G = periodic_modulus(m)
    Gth = triangular_lattice_modulus(MAT.EA, MAT.EI, 1.0)
    assert abs(G / Gth - 1) < 1e-8, (nx, ny, G, Gth)


def test_spectrum_limits():
    """G* -> G0 as omega -> 0 with G'' ~ omega; G* -> the affine modulus as omega -> inf."""
    m = lattice(4, 4, jitter=0.2, seed=1)
    G0 = periodic_modulus(m)
    w = np.array([1e-6, 1e-5])
    Gs = linear_spectrum(m, w)
    assert np.all(np.abs(Gs.real / G0 - 1) < 1e-6)
    slope = np.log(Gs.imag[1] / Gs.imag[0]) / np.log(w[1] / w[0])
    assert abs(slope - 1) < 1e-4, slope
    b = strain_direction(m)
    from femld.assembly import _block_diag

    Kb = _block_diag(m.elements.tangent_stiffness(m.element_dofs(m.full(np.zeros(m.n_red)))))
    G_aff = float(b @ (Kb @ b)) / m.periodic.volume
    assert abs(linear_spectrum(m, [1e12])[0].real / G_aff - 1) < 1e-6
    assert G_aff > G0  # a disordered lattice relaxes non-affinely


# -- virial stress against the energy derivative --------------------------------------------------
@pytest.mark.parametrize("opts", FRAMES, ids=["fixed", "corotational"])
def test_virial_shear_stress_equals_energy_derivative_at_equilibrium(opts):
    gamma = 0.04
    m = lattice(5, 6, jitter=0.25, seed=3, gamma=gamma, element_options=opts)
    q = solve_static(m, tol=1e-13).q
    x = m.full(q)
    V = m.periodic.volume
    sigma = stress_tensor(m, x[None])[0]
    # dU/dgamma at fixed q: the element forces along d x_e / d gamma
    fe = m.elements.internal_force(m.element_dofs(x))
    dU = float(fe.ravel() @ strain_direction(m))
    assert abs(sigma[0, 1] * V - dU) < 1e-10 * abs(dU), (sigma[0, 1] * V, dU)
    # and the relaxed energy's derivative by central differences (O(h^2))
    h = 1e-4

    def relaxed(g):
        mg = lattice(5, 6, jitter=0.25, seed=3, gamma=g, element_options=opts)
        return float(total_energy(mg, solve_static(mg, q0=q, tol=1e-13).q[None])[0])

    dfd = (relaxed(gamma + h) - relaxed(gamma - h)) / (2 * h)
    assert abs(dfd - dU) < 1e-6 * abs(dU), (dfd, dU)
    assert np.linalg.norm(internal_force(m, q[None])) < 1e-9 * np.abs(fe).max()


def test_stress_vanishes_unstrained_and_is_linear_at_small_strain():
    m0 = lattice(4, 4, jitter=0.2, seed=5)
    x0 = m0.full(np.zeros(m0.n_red))
    assert np.abs(stress_tensor(m0, x0[None])).max() < 1e-14
    g = 1e-6
    mg = lattice(4, 4, jitter=0.2, seed=5, gamma=g)
    sig = stress_tensor(mg, mg.full(solve_static(mg, tol=1e-14).q)[None])[0]
    assert abs(sig[0, 1] / (g * periodic_modulus(m0)) - 1) < 1e-4


# -- invariances ----------------------------------------------------------------------------------
def _translated(spec: ModelSpec, v) -> ModelSpec:
    v = np.asarray(v, float)
    fils = [
        f.model_copy(update={"points": (np.asarray(f.points) + v).tolist()}) for f in spec.filaments
    ]
    pc = spec.periodic
    pc = pc.model_copy(update={"origin": (np.asarray(pc.origin_point) + v).tolist()})
    return spec.model_copy(update={"filaments": fils, "periodic": pc})


@settings(max_examples=15, deadline=None)
@given(
    v=st.tuples(st.floats(-7.0, 7.0), st.floats(-7.0, 7.0)),
    seed=st.integers(0, 2**16),
)
def test_translation_changes_no_energy_force_or_stress(v, seed):
    spec = periodic_triangular_lattice(1.0, 4, 4, material=MAT, jitter=0.2, seed=3, gamma=0.03)
    a, b = Model.from_spec(spec), Model.from_spec(_translated(spec, v))
    assert a.n_red == b.n_red
    rng = np.random.default_rng(seed)
    q = 0.01 * rng.standard_normal((2, a.n_red))
    for m_ in (a, b):
        assert m_.periodic.pinned.tolist() == [0]
    np.testing.assert_allclose(total_energy(a, q), total_energy(b, q), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(internal_force(a, q), internal_force(b, q), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(
        stress_tensor(a, a.full(q)), stress_tensor(b, b.full(q)), rtol=1e-8, atol=1e-10
    )


@settings(max_examples=10, deadline=None)
@given(o=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 0.866)))
def test_recutting_the_cell_changes_no_relaxed_energy_or_stress(o):
    """Shifting the lattice against the cell boundary (a different cut) at gamma = 0.03."""
    ref = lattice(4, 4, gamma=0.03)
    cut = lattice(4, 4, gamma=0.03, origin=o)
    qa, qb = (solve_static(m_, tol=1e-13).q for m_ in (ref, cut))
    Ua = total_energy(ref, qa[None])[0]
    Ub = total_energy(cut, qb[None])[0]
    assert abs(Ua - Ub) < 1e-9 * abs(Ua)
    sa = stress_tensor(ref, ref.full(qa)[None])[0]
    sb = stress_tensor(cut, cut.full(qb)[None])[0]
    np.testing.assert_allclose(sa, sb, rtol=1e-8, atol=1e-10 * np.abs(sa).max())


# -- Lees-Edwards against explicit images ---------------------------------------------------------
def test_lees_edwards_equals_an_explicitly_tiled_network():
    """Energy per element of the sheared periodic model at its relaxed state equals that of a
    3 x 3 tiling of the cell, built at gamma = 0 without periodicity and given the affine
    displacement gamma y e_x plus the periodic non-affine part."""
    gamma = 0.05
    spec = periodic_triangular_lattice(1.0, 4, 4, material=MAT, jitter=0.2, seed=7, gamma=gamma)
    m = Model.from_spec(spec)
    q = solve_static(m, tol=1e-13).q
    x = m.full(q)
    Lx, Ly = m.periodic.box
    w_node = x.reshape(len(m.X), -1)[:, :2] - m.periodic.affine(m.X)  # non-affine part
    # tiled copy: filaments translated by (i Lx, j Ly); each tile node maps back to a cell node
    from femld.scene import Clamp, Filament

    fils = []
    for i in (-1, 0, 1):
        for j in (-1, 0, 1):
            for f in spec.filaments:
                P = np.asarray(f.points) + [i * Lx, j * Ly]
                fils.append(
                    Filament(id=f"{f.id}@{i}{j}", points=P.tolist(), n_elements=1, material=MAT)
                )
    # one clamp per (separate) bond keeps the model constrained; supports do not enter the
    # element energies compared below
    tiled = ModelSpec(
        dimension=2,
        element="beam2d",
        filaments=fils,
        supports=[Clamp(type="clamp", filament=f.id, at=0) for f in fils],
    )
    mt = Model.from_spec(tiled)
    # displacement of each tile node: the cell node it images, plus the affine field
    k = 0
    xt = np.zeros(mt.n_full)
    nd = mt.node_dofs
    for _ in range(9):
        if True:
            for fi in range(len(spec.filaments)):
                mesh = mt.filaments[k]
                R = mt.X[mesh.nodes]
                src = m.filaments[fi].nodes
                for jn, node in enumerate(mesh.nodes):
                    u = w_node[src[jn]] + [gamma * R[jn, 1], 0.0]
                    xt[node * nd : node * nd + 2] = u
                    xt[node * nd + 2] = x[src[jn] * m.node_dofs + 2]
                k += 1
    Ue_t = mt.elements.energy(mt.element_dofs(xt))
    Ue_p = m.elements.energy(m.element_dofs(x))
    n = len(spec.filaments)
    middle = Ue_t.reshape(9, n)[4]  # tile (0, 0)
    np.testing.assert_allclose(middle, Ue_p, rtol=1e-9, atol=1e-14 * Ue_p.max())
    for t in range(9):  # every tile is the same network
        np.testing.assert_allclose(Ue_t.reshape(9, n)[t], Ue_p, rtol=1e-9, atol=1e-14 * Ue_p.max())


# -- spring crosslinks ----------------------------------------------------------------------------
def _two_rods(k=3.0, rest=None, k_bend=0.0, periodic=None):
    from femld.scene import Filament, SpringCrosslink

    f1 = Filament(id="a", points=[[0, 0], [1, 0]], n_elements=2, material=MAT)
    f2 = Filament(id="b", points=[[0, 0.2], [1, 0.2]], n_elements=2, material=MAT)
    from femld.scene import Clamp

    return ModelSpec(
        filaments=[f1, f2],
        crosslinks=[
            SpringCrosslink(
                type="spring", nodes=[("a", 1), ("b", 1)], k=k, rest_length=rest, k_bend=k_bend
            )
        ],
        supports=[Clamp(type="clamp", filament="a", at=0), Clamp(type="clamp", filament="b", at=0)],
        element_options={"frame": "corotational"},
    )


def test_spring_crosslink_energy_is_k_stretch_squared_over_two():
    m = Model.from_spec(_two_rods(k=3.0))
    assert m.n_elements == 5 and m.linker_elements.tolist() == [4]
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = 0.02 * rng.standard_normal(m.n_full)
        xe = m.element_dofs(x)
        U = m.elements.energy(xe)[4]
        ends = m.element_end_positions(x)[4]
        l = np.linalg.norm(ends[1] - ends[0])
        assert abs(U - 0.5 * 3.0 * (l - 0.2) ** 2) < 1e-12
    # no drag on the linker
    Ce = m.C_full.toarray()
    assert np.allclose(
        Ce, Model.from_spec(_two_rods().model_copy(update={"crosslinks": []})).C_full.toarray()
    )


def test_spring_rest_length_prestresses():
    m = Model.from_spec(_two_rods(k=3.0, rest=0.1))
    x = np.zeros(m.n_full)
    U = m.elements.energy(m.element_dofs(x))[4]
    assert abs(U - 0.5 * 3.0 * 0.1**2) < 1e-13
    q = solve_static(m, tol=1e-12).q
    ends = m.element_end_positions(m.full(q))[4]
    l = np.linalg.norm(ends[1] - ends[0])
    assert 0.1 < l < 0.2  # pulled together against the bending of the rods


def test_forces_and_tangents_match_finite_differences_with_springs_and_images():
    from femld.assembly import tangent_stiffness

    m = lattice(4, 4, jitter=0.2, seed=2, gamma=0.02, element_options={"frame": "corotational"})
    rng = np.random.default_rng(1)
    q = 0.01 * rng.standard_normal(m.n_red)
    g = internal_force(m, q[None])[0]
    K = tangent_stiffness(m, q).toarray()
    h = 1e-6
    for i in rng.choice(m.n_red, 8, replace=False):
        e = np.zeros(m.n_red)
        e[i] = h
        fd = (total_energy(m, (q + e)[None])[0] - total_energy(m, (q - e)[None])[0]) / (2 * h)
        assert abs(fd - g[i]) < 1e-6 * max(1.0, np.abs(g).max())
        kd = (internal_force(m, (q + e)[None])[0] - internal_force(m, (q - e)[None])[0]) / (2 * h)
        assert np.abs(kd - K[:, i]).max() < 1e-5 * np.abs(K).max()


# -- bad input ------------------------------------------------------------------------------------
def test_periodic_bad_input():
    spec = periodic_triangular_lattice(1.0, 4, 4, material=MAT)
    d = spec.model_dump()
    with pytest.raises((SceneError, ValueError), match="exclude each other"):
        ModelSpec.model_validate({**d, "shear": {"gamma": 0.1}})
    with pytest.raises((SceneError, ValueError), match="one cell length per axis"):
        ModelSpec.model_validate({**d, "periodic": {"box": [4.0, 3.0, 1.0]}})
    with pytest.raises(ModelError, match="twice the longest element"):
        Model.from_spec(ModelSpec.model_validate({**d, "periodic": {"box": [1.5, 1.5]}}))
    sup = [{"type": "hinge", "filament": spec.filaments[0].id, "at": 0}]  # at the origin corner
    with pytest.raises(ModelError, match="on a face of the periodic cell"):
        Model.from_spec(ModelSpec.model_validate({**d, "supports": sup}))
    lin = {**d, "filaments": [{**f, "material": {"EI": 1.0}} for f in d["filaments"]]}
    with pytest.raises(ModelError, match="needs material.EA"):
        Model.from_spec(ModelSpec.model_validate({**lin, "crosslinks": []}))


# -- thermal runs ---------------------------------------------------------------------------------
def _thermal_scene(integrator, frame="corotational", t_end=2.0, ensemble=64, xi_axial=0.0):
    from femld.scene import Scene, ThermalBath

    spec = periodic_triangular_lattice(
        1.0,
        3,
        4,
        material=MAT,
        jitter=0.25,
        seed=1,
        element_options={"frame": frame},
        bath=ThermalBath(kT=1e-4, xi=1.0, xi_axial=xi_axial, noise="consistent"),
    )
    return Scene.model_validate(
        {
            "model": spec.model_dump(),
            "integrator": integrator,
            "run": {"t_end": t_end, "ensemble": ensemble, "seed": 1},
            "observe": [
                {"name": "energy"},
                {"name": "stress_xy"},
                {"name": "stress_xy", "estimator": "zero-variance"},
                {"name": "pressure"},
            ],
        }
    )


def test_exact_sampler_gives_equipartition_in_a_periodic_cell():
    """Near-harmonic periodic network (kT / (EA a) = 1e-5): metropolis gives <U> = n_slow kT/2
    (anharmonic corrections ~ 1e-5 relative) from the equilibrium start, and the zero-variance
    stress agrees with the raw virial stress with a far smaller error bar."""
    from femld.api import build_simulation

    sim = build_simulation(_thermal_scene({"type": "metropolis", "dt": 0.01}))
    s = sim.run().summary
    m = sim.model
    n_slow = m.n_red - len(m.fast_axial)
    U, se = s["observables"]["energy"]["mean"], s["observables"]["energy"]["sem"]
    exact = 0.5 * n_slow * 1e-4
    assert se < 0.02 * exact, f"standard error {se:.3g} too wide to test equipartition"
    assert abs(U - exact) < 3 * se, f"<U> = {U:.6g} +- {se:.2g} vs n_slow kT/2 = {exact:.6g} (3 SE)"
    raw, zv = s["observables"]["stress_xy"], s["observables"]["stress_xy:zv"]
    assert zv["sem"] < 0.1 * raw["sem"]
    assert abs(raw["mean"] - zv["mean"]) < 3 * math.hypot(raw["sem"], zv["sem"])
    assert s["acceptance"] > 0.9


@pytest.mark.parametrize(
    "integrator",
    [
        {"type": "implicit", "dt": 0.002, "theta": 0.5},
        {"type": "euler-maruyama", "dt": 1e-4},
        {"type": "finite-axial-drag", "dt": 1e-5},
    ],
    ids=["implicit", "euler-maruyama", "finite-axial-drag"],
)
@pytest.mark.parametrize("frame", ["fixed", "corotational"])
def test_every_integrator_runs_a_periodic_cell(integrator, frame):
    from femld.api import build_simulation

    xa = 1.0 if integrator["type"] == "finite-axial-drag" else 0.0
    t_end = 0.005 if xa else 0.05
    sim = build_simulation(_thermal_scene(integrator, frame, t_end, ensemble=8, xi_axial=xa))
    s = sim.run().summary
    assert "error" not in s
    assert all(math.isfinite(v["mean"]) for v in s["observables"].values())


def test_recording_and_vtu_of_a_periodic_cell(tmp_path):
    from femld.api import build_simulation
    from femld.recording.replay import load
    from femld.reporters.rerun import RerunReporter
    from femld.reporters.vtu import write_vtu_frame

    sc = _thermal_scene({"type": "metropolis", "dt": 0.01}, t_end=0.2, ensemble=2)
    rrd = tmp_path / "p.rrd"
    sim = build_simulation(sc, reporters=[RerunReporter(rrd, every=5)])
    st = sim.run()
    rec = load(rrd)
    assert rec.complete and rec.n_frames >= 4
    m = sim.model
    # unwrapped drawing: consecutive nodes of a filament are one element length apart (a node
    # welded to an image is drawn at the image, not across the cell)
    for i, f in enumerate(m.filaments):
        R = m.filament_reference(i)
        np.testing.assert_allclose(
            np.linalg.norm(np.diff(R, axis=0), axis=1), m.elements.length[f.elements], rtol=1e-9
        )
    import meshio

    out = write_vtu_frame(m, m.full(st.state.q)[0], tmp_path / "p.vtu")
    mesh = meshio.read(out)
    seg = np.diff(mesh.points[mesh.cells[0].data], axis=1)[:, 0]
    assert np.all(np.linalg.norm(seg, axis=1) < 1.6)  # no element spans the cell
    wrapped = m.wrap(mesh.points[mesh.cells[0].data[:, 0], :2])
    np.testing.assert_allclose(wrapped, mesh.points[mesh.cells[0].data[:, 0], :2], atol=1e-12)


def test_stress_gradients_match_finite_differences():
    from femld.observables import stress_gradient

    m = lattice(4, 4, jitter=0.2, seed=4, gamma=0.03, element_options={"frame": "corotational"})
    rng = np.random.default_rng(2)
    q = 0.01 * rng.standard_normal(m.n_red)
    h = 1e-6
    for a, b in ((0, 1), (0, 0), (1, 1)):
        g = stress_gradient(m, q, a, b)
        for i in rng.choice(m.n_red, 6, replace=False):
            e = np.zeros(m.n_red)
            e[i] = h
            sp_, sm = (stress_tensor(m, m.full(q + s * e)[None])[0, a, b] for s in (1, -1))
            assert abs((sp_ - sm) / (2 * h) - g[i]) < 1e-6 * max(1.0, np.abs(g).max())


def test_modulus_at_a_strained_state_is_the_differential_one():
    """At gamma != 0 the default expansion point is the relaxed state: G = d sigma / d gamma."""
    g, h = 0.02, 1e-5
    m = lattice(4, 4, jitter=0.2, seed=6, gamma=g, element_options={"frame": "corotational"})
    G = periodic_modulus(m)

    def sigma(gg):
        mg = lattice(4, 4, jitter=0.2, seed=6, gamma=gg, element_options={"frame": "corotational"})
        return stress_tensor(mg, mg.full(solve_static(mg, tol=1e-13).q)[None])[0, 0, 1]

    assert abs((sigma(g + h) - sigma(g - h)) / (2 * h) / G - 1) < 1e-5


@pytest.mark.parametrize(
    "change, words",
    [
        ({"periodic": {"box": [1.5, 1.5]}}, "twice the longest element"),
        ({"supports": [{"type": "hinge", "filament": "b0_0", "at": 0}]}, "face of the periodic"),
        ({"shear": {"gamma": 0.01}}, "exclude each other"),
        ({"periodic": {"box": [4.0, 3.4, 2.0]}}, "one cell length per axis"),
        (
            {"periodic": {"box": [4.0, 3.4641016151377544], "rigid_modes": "brownian"}},
            "bath.xi_axial",
        ),
    ],
    ids=["small-box", "support-on-face", "with-shear", "box-dimension", "brownian-no-drag"],
)
def test_bad_periodic_scenes_exit_2_with_one_message(tmp_path, capsys, change, words):
    from femld.cli import main as femld_cli
    from femld.scene import Scene

    spec = periodic_triangular_lattice(1.0, 4, 4, material=MAT)
    d = Scene(model=spec).model_dump()
    d["model"].update(change)
    p = tmp_path / "bad.yaml"
    import yaml

    p.write_text(yaml.safe_dump(d))
    for cmd in (["validate", str(p)], ["solve", str(p), "--out", str(tmp_path / "o")]):
        assert femld_cli(cmd) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err, err


def test_wrapped_view_folds_each_filament_into_the_cell():
    from femld.networks import mikado
    from femld.reporters.rerun import _fold

    spec = mikado(9, length=2.5, box=(2.0, 2.0), seed=1, element_size=0.3, periodic=True)
    spec = spec.model_copy(update={"periodic": spec.periodic.model_copy(update={"gamma": 0.1})})
    m = Model.from_spec(spec)
    x = m.full(solve_static(m, tol=1e-10).q)
    nd = m.node_dofs
    crossed = 0
    for i, f in enumerate(m.filaments):
        P = m.filament_reference(i) + x.reshape(-1, nd)[f.nodes, :2]
        pieces = _fold(m.wrap, P)
        crossed += len(pieces) > 1
        for piece in pieces:  # every piece starts in the cell
            np.testing.assert_allclose(piece[0], m.wrap(piece[:1])[0], atol=1e-12)
        # the pieces are the unwrapped polyline cut at the crossings, each moved rigidly
        steps = np.concatenate([np.diff(piece, axis=0) for piece in pieces])
        np.testing.assert_allclose(steps, np.diff(P, axis=0), atol=1e-12)
    assert crossed > 0  # some filaments cross the cell boundary


def test_end_to_end_uses_the_unwrapped_filament():
    from femld.networks import mikado
    from femld.observables import compile_observables, evaluate
    from femld.scene import ObservableSpec

    spec = mikado(9, length=2.5, box=(2.0, 2.0), seed=1, element_size=0.3, periodic=True)
    m = Model.from_spec(spec)
    x = m.full(np.zeros(m.n_red))[None]
    for f in spec.filaments:
        b = compile_observables(m, [ObservableSpec(name="end_to_end", filament=f.id)])
        v = evaluate(m, b, x)[f"end_to_end[{f.id}]"][0]
        P = np.asarray(f.points)
        assert abs(v - np.linalg.norm(P[-1] - P[0])) < 1e-12


def test_a_model_at_another_strain_is_a_new_model_and_evaluators_follow_it():
    """Model.at_strain leaves the model alone and equals the model compiled at that gamma
    (x0, image offsets, geometry); a ForceEvaluator rebound to it gives that model's force; the
    condensed fixed-frame force, whose constants are built once, refuses instead of going
    stale."""
    from femld.assembly import CondensedForce, ForceEvaluator
    from femld.networks import mikado

    spec = mikado(9, length=2.5, box=(2.0, 2.0), seed=1, element_size=0.3, periodic=True)
    m = Model.from_spec(spec)
    x0, off = m.x0.copy(), m.element_offset.copy()
    fe = ForceEvaluator(m)
    q = 0.001 * np.random.default_rng(0).standard_normal((2, m.n_red))
    r0 = fe.residual(q)
    cond = CondensedForce(m, m.fast_axial)
    mg = m.at_strain(0.01)
    assert m.at_strain(m.imposed_strain) is m
    np.testing.assert_array_equal(m.x0, x0)  # the model itself is unchanged
    np.testing.assert_array_equal(m.element_offset, off)
    assert m.imposed_strain == 0.0 and mg.imposed_strain == 0.01
    assert mg.K is m.K and mg.element_gather is m.element_gather  # strain-free parts shared
    fresh = Model.from_spec(
        spec.model_copy(update={"periodic": spec.periodic.model_copy(update={"gamma": 0.01})})
    )
    np.testing.assert_allclose(mg.x0, fresh.x0, atol=1e-15)
    np.testing.assert_allclose(mg.element_offset, fresh.element_offset, atol=1e-15)
    fe.rebind(mg)
    np.testing.assert_allclose(fe.residual(q), ForceEvaluator(fresh).residual(q), atol=1e-9)
    fe.rebind(m)
    np.testing.assert_array_equal(fe.residual(q), r0)
    with pytest.raises(ModelError, match="imposed strain"):
        cond.rebind(mg)


def test_a_stuck_metropolis_chain_is_warned_about():
    from scenes import small_thermal_cell

    from femld.api import build_simulation
    from femld.scene import Scene

    spec = small_thermal_cell()
    sc = Scene.model_validate(
        {
            "model": spec.model_dump(),
            "integrator": {"type": "metropolis", "dt": 1e-2, "theta": 0.5},  # far too large
            "run": {"t_end": 0.2, "ensemble": 2},
            "observe": ["energy"],
        }
    )
    sim = build_simulation(sc)
    s = sim.run().summary
    assert s["acceptance"] < 0.05
    assert any(w.startswith("acceptance ") and "lower integrator.dt" in w for w in s["warnings"])


# -- rigid_modes: brownian ------------------------------------------------------------------------
def test_brownian_rigid_modes_change_no_static_result():
    """Without the pinned node the model keeps its translations (two more DOFs in 2D); the
    regularised Newton solve reaches the same sheared equilibrium: energy and stress agree with
    the pinned model to 1e-8."""
    from femld.scene import ThermalBath

    bath = ThermalBath(kT=1e-3, xi=1.0, xi_axial=1.0)
    pin = lattice(5, 6, jitter=0.25, seed=3, gamma=0.04, bath=bath)
    spec = periodic_triangular_lattice(
        1.0, 5, 6, material=MAT, jitter=0.25, seed=3, gamma=0.04, bath=bath
    )
    d = spec.model_dump()
    d["periodic"]["rigid_modes"] = "brownian"
    free = Model.from_spec(ModelSpec.model_validate(d))
    assert free.brownian and not pin.brownian and len(free.periodic.pinned) == 0
    assert free.n_red == pin.n_red + 2
    assert any("Brownian rigid modes" in t for t in free.terms)
    qa, qb = solve_static(pin, tol=1e-13).q, solve_static(free, tol=1e-13).q
    Ea = float(total_energy(pin, qa[None])[0])
    Eb = float(total_energy(free, qb[None])[0])
    sa = stress_tensor(pin, pin.full(qa)[None])[0]
    sb = stress_tensor(free, free.full(qb)[None])[0]
    assert abs(Eb / Ea - 1) < 1e-8, (Ea, Eb)
    assert np.abs(sb - sa).max() < 1e-8 * np.abs(sa).max(), (sa, sb)


def _free_filament(modes: str, kT=0.01, ensemble=256):
    from femld.scene import Scene

    return Scene.model_validate(
        {
            "model": {
                "dimension": 2,
                "element_options": {"frame": "corotational"},
                "bath": {"kT": kT, "xi": 1.0, "xi_axial": 1.0, "noise": "consistent"},
                "filaments": [
                    {
                        "id": "f",
                        "points": [[0.2, 0.3], [0.9, 1.0]],
                        "n_elements": 4,
                        "material": {"EI": 1.0, "EA": 1e4},
                    }
                ],
                "periodic": {"box": [1.0, 1.0], "rigid_modes": modes},
            },
            "integrator": {"type": "implicit", "dt": 0.01, "theta": 0.5},
            "run": {"t_end": 0.5, "ensemble": ensemble, "seed": 11, "start": "reference"},
        }
    )


def test_a_free_filament_diffuses_with_its_total_drag():
    """rigid_modes: brownian on a free filament: the drag-weighted centre ``a = t^T C u / t^T C
    t`` (t a unit translation) is the translation mode, C-orthogonal to every other mode, so it
    diffuses exactly with ``<a^2> = 2 kT t / (xi L)`` per direction (isotropic drag).  256
    members, both directions: within 3 SE (SE 6 %, capped at 8 %)."""
    from femld.api import build_integrator
    from femld.integrators.base import State

    sc = _free_filament("brownian")
    m = sc.compile()
    integ = build_integrator(m, sc.integrator)
    # the fast-axial shortcut (axial relaxation far below dt) must not apply: sliding is free
    el = m.elements
    assert np.min(el.length**2 / (4 * el.EA)) < 1e-3 * sc.integrator.dt  # it would otherwise
    assert len(integ.algebraic_axial) == 0
    B, steps = sc.run.ensemble, 50
    st = State.initial(m, B, 11)
    for _ in range(steps):
        st = integ.step(st)
    nd = m.node_dofs
    C = m.C
    L = float(np.hypot(0.7, 0.7))
    msd = []
    for axis in (0, 1):
        e = np.zeros(m.n_full)
        e[np.arange(len(m.X)) * nd + axis] = 1.0
        t = m.P.T @ e
        a = (st.q @ (C @ t)) / float(t @ (C @ t))
        msd.append(a**2)
    msd = np.concatenate(msd)
    expect = 2 * m.bath.kT * steps * sc.integrator.dt / (1.0 * L)
    se = msd.std(ddof=1) / math.sqrt(len(msd))
    assert se < 0.08 * expect, (se, expect)  # upper bound on the error bar
    assert abs(msd.mean() - expect) < 3 * se, (
        f"<a^2> = {msd.mean():.4g} +- {se:.2g}, expected 2 kT t / (xi L) = {expect:.4g}"
    )
